"""vehicles.csv's compiled formatter (record/sinks.py: _format_samples, used once numba
is loaded) writes the bytes of the Python formatter, which writes what pandas' to_csv
writes (tests/test_sink_text.py): values of every magnitude, the small ones repr writes
as d.ddde-XX, NaN, -0.0, infinities and huge values (left to repr), ids that need
quoting or are not ASCII; and events.csv of an in-memory record written in batches of
chunks (MemoryEvents.write), the bytes of pandas' to_csv."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from sumo_formation import _jit
from sumo_formation.record import sinks

pytestmark = pytest.mark.skipif(not _jit.HAVE_NUMBA, reason="needs numba")

EDGES = [0.0, -0.0, 1e-6, -1e-6, 5e-7, 1.5e-5, -5e-5, 0.00009999995, 0.0000995, 1e-4,
         0.00012, 0.1, 1 / 3, 12.5, 5.0, -98.60000000000001, 99999999.9999, -12345678.0,
         np.nan]


def _python_text(*args):
    """sample_text with numba hidden: the Python formatter."""
    nb = sys.modules.pop("numba", None)
    try:
        return sinks.sample_text(*args)
    finally:
        if nb is not None:
            sys.modules["numba"] = nb


@pytest.mark.parametrize("seed", range(6))
def test_compiled_lines_are_the_python_lines(seed):
    _jit.numba()  # loaded, as in a run
    rng = np.random.default_rng(seed)
    m, n = 30, 3
    times = np.round(np.sort(rng.uniform(0, 300, m)) * [1, 1e-5, 1e5][seed % 3], 9)
    arrs = []
    for _ in range(7):
        a = rng.normal(size=(m, n, 2)) * 10.0 ** rng.integers(-9, 7, size=(m, n, 2))
        pick = rng.random((m, n, 2)) < 0.2
        a[pick] = rng.choice(EDGES, int(pick.sum()))
        arrs.append(a)
    fields = [sinks._field(v) for v in ("AV1", 'we,ird "id"', "Straße")]
    compiled = _compiled(times, arrs, fields)
    assert compiled is not None and compiled == _python_text(times, *arrs, fields)
    for huge in (np.inf, -np.inf, 1e8, 1e16):  # left to repr: the Python lines
        arrs[seed % 7][seed % m, 1, 0] = huge
        assert _compiled(times, arrs, fields) is None
        assert sinks.sample_text(times, *arrs, fields) == _python_text(times, *arrs, fields)


def _compiled(times, arrs, fields):
    cols = np.stack([sinks.csv_round(a, d)[..., j] for a, d in zip(arrs, sinks._DECIMALS)
                     for j in (0, 1)], axis=-1)
    return sinks._compiled_text(sinks.csv_round(times, sinks._TIME_DEC), cols, fields)


def test_small_values_as_repr_writes_them():
    _jit.numba()
    vals = np.array([1e-6, 2.5e-5, -7e-5, 0.0001, 1.23e-5, 0.5, 10.0])
    times = np.zeros(1)
    arrs = [np.zeros((1, 1, 2)) for _ in range(7)]
    text = []
    for v in vals:
        arrs[6][0, 0, 0] = v  # a_x_mps2: 6 decimals
        text.append(sinks.sample_text(times, *arrs, ["AV1"]).split(",")[14])
    assert text == ["1e-06", "2.5e-05", "-7e-05", "0.0001", "1.2e-05", "0.5", "10.0"]


@pytest.mark.parametrize("batch", [1, 3, 100_000])
def test_events_written_in_batches_as_pandas_writes_them(tmp_path, monkeypatch, batch):
    import io

    from sumo_formation import fileio

    monkeypatch.setattr(sinks, "WRITE_EVENTS", batch)
    rng = np.random.default_rng(batch)
    ev = sinks.MemoryEvents(("AV1", "a,b", "AV3"), 0.001, None)
    for step in range(40):
        n = int(rng.integers(0, 4))  # steps without a trigger too
        vals = rng.normal(size=n) * 10.0 ** rng.integers(-7, 5, size=n)
        if step == 17 and n:
            vals[0] = np.nan
        ev.add(np.full(n, step * 7, dtype=np.int64), rng.integers(0, 3, n),
               rng.integers(0, 2, n), vals)
    ev.add([], np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    ev.write(tmp_path)
    buf = io.StringIO()
    fileio.to_csv(ev.frame(), buf)
    assert (tmp_path / "events.csv").read_text() == buf.getvalue()
