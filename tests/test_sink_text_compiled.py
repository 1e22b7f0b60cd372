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


# -- events.csv: the compiled lines (_format_events) against the Python lines ----------

def _python_events(*args):
    """event_text with numba hidden: the Python lines."""
    nb = sys.modules.pop("numba", None)
    try:
        return sinks.event_text(*args)
    finally:
        if nb is not None:
            sys.modules["numba"] = nb


@pytest.fixture(autouse=True)
def _compiled_events_at_once(monkeypatch):
    """event_text takes the compiled formatter from its first line (a run: after
    COMPILED_EVENTS lines)."""
    monkeypatch.setattr(sinks, "COMPILED_EVENTS", 0)


def test_event_text_takes_the_compiled_formatter_after_enough_lines(monkeypatch):
    _jit.numba()
    calls = []
    real = sinks._compiled_event_text
    monkeypatch.setattr(sinks, "_compiled_event_text", lambda *a: calls.append(1) or real(*a))
    monkeypatch.setattr(sinks, "COMPILED_EVENTS", 5)
    monkeypatch.setattr(sinks, "_EVENT_ROWS", [0])
    k, i, j, v = np.arange(3), np.zeros(3, dtype=np.int64), np.ones(3, dtype=np.int64), np.ones(3)
    texts = [sinks.event_text(k, i, j, v, 0.001, ["AV1"]) for _ in range(3)]
    assert len(set(texts)) == 1 and texts[0].startswith("0.0,AV1,y,1.0\n")
    assert len(calls) == 1  # 3 and 6 lines in Python, then compiled
    assert len(sinks.event_text(np.arange(5), i[:1].repeat(5), j[:1].repeat(5), np.ones(5),
                                0.001, ["AV1"])) and len(calls) == 2


EVENT_IDS = ("AV1", 'we,ird "id"', "Straße", "nan", "F1.2", "x\ny")


def _event_values(rng, size):
    """Values of every kind a trigger holds and more: normal magnitudes, tiny ones (repr's
    d.ddde-XX), short decimals, integers, powers of two and their neighbours (the
    asymmetric bounds), zeros, -0.0, NaN, large ones (>= 1e15: left to repr)."""
    v = rng.normal(size=size) * 10.0 ** rng.integers(-10, 15, size)
    kind = rng.integers(0, 8, size)
    short = np.array([round(x, int(d)) for x, d in
                      zip(rng.normal(size=size) * 100, rng.integers(0, 8, size))])
    two = np.ldexp(1.0, rng.integers(-30, 40, size)) * rng.choice([-1.0, 1.0], size)
    two = two + rng.integers(-2, 3, size) * np.spacing(two)
    v = np.where(kind == 1, short, v)
    v = np.where(kind == 2, two, v)
    v = np.where(kind == 3, rng.integers(-10**6, 10**6, size) / 4.0, v)
    v = np.where(kind == 4, rng.choice([0.0, -0.0, np.nan, 1e-5, -7e-5, 0.0001, 1.0, -0.5],
                                       size), v)
    v[rng.integers(0, size, 10)] = rng.choice([1e15, -3e17, 1e-12, 5e-324], 10)
    return v


@pytest.mark.parametrize("seed", range(8))
def test_compiled_event_lines_are_the_python_lines(seed):
    _jit.numba()  # loaded, as in a run
    rng = np.random.default_rng(100 + seed)
    size = 3000
    k = np.sort(rng.integers(0, [10**4, 10**7, 10**9][seed % 3], size))
    i = rng.integers(0, len(EVENT_IDS), size)
    j = rng.integers(0, 2, size)
    v = _event_values(rng, size)
    if seed % 2:  # no NaN (the Python lines' first form)
        v[np.isnan(v)] = 1.25
    fields = [sinks._field(s) for s in EVENT_IDS]
    dt = [0.001, 0.01, 1e-4, 0.05, 0.002, 0.1, 0.0005, 0.025][seed]
    compiled = sinks._compiled_event_text(k, i, j, v, dt, fields)
    assert compiled is not None  # every value its own, the few left to repr in Python
    assert compiled == _python_events(k, i, j, v, dt, fields)
    assert sinks.event_text(k, i, j, v, dt, fields) == compiled


def test_compiled_shortest_repr_of_many_doubles():
    """The compiled shortest repr writes repr's bytes for random bit patterns in its
    range (checked line by line, not only as a whole)."""
    _jit.numba()
    rng = np.random.default_rng(5)
    lo, hi = np.array([1e-11, 1e15]).view(np.int64)
    v = rng.integers(lo, hi, 20_000).view(np.float64) * rng.choice([-1.0, 1.0], 20_000)
    k = np.zeros(v.size, dtype=np.int64)
    text = sinks._compiled_event_text(k, np.zeros(v.size, dtype=np.int64),
                                      np.zeros(v.size, dtype=np.int64), v, 0.001, ["AV1"])
    assert [line.split(",")[3] for line in text.splitlines()] == [repr(x) for x in v.tolist()]


def test_event_values_left_to_repr():
    """inf, NaN times, huge and subnormal values: their lines by the Python formatter,
    the same bytes; many of them: every line by it."""
    _jit.numba()
    rng = np.random.default_rng(3)
    k = np.arange(50, dtype=np.int64)
    i, j = rng.integers(0, 3, 50), rng.integers(0, 2, 50)
    fields = ["AV1", '"a,b"', "AV3"]
    for bad in (np.inf, -np.inf, 1e300, 5e-324, -2.5e-310, 1e-20):
        v = rng.normal(size=50)
        v[[3, 17]] = bad
        assert sinks.event_text(k, i, j, v, 0.001, fields) == _python_events(
            k, i, j, v, 0.001, fields)
        assert ",inf\n" in sinks.event_text(k, i, j, v, 0.001, fields) or bad != np.inf
    many = sinks._LEFT_TO_REPR + 1
    k, i, j = np.arange(many), np.zeros(many, dtype=np.int64), np.ones(many, dtype=np.int64)
    v = np.full(many, np.inf)
    assert sinks._compiled_event_text(k, i, j, v, 0.001, fields) is None
    assert sinks.event_text(k, i, j, v, 0.001, fields) == _python_events(k, i, j, v, 0.001,
                                                                         fields)
    assert sinks._compiled_event_text(k[1:], i[1:], j[1:], v[1:], 0.001, fields) is not None
    # times too large for the compiled time column, a NaN time step
    for dt in (1e3, np.nan):
        v = rng.normal(size=50)
        assert sinks.event_text(k * 10**6, i, j, v, dt, fields) == _python_events(
            k * 10**6, i, j, v, dt, fields)


def test_event_input_the_compiled_lines_leave_to_python():
    """Indices out of range, lengths that differ, no rows: the Python lines (None)."""
    _jit.numba()
    k = np.array([1, 2, 3], dtype=np.int64)
    v = np.array([1.0, 2.0, 3.0])
    assert sinks._compiled_event_text(k, [0, 1, 5], [0, 1, 0], v, 0.001, ["a", "b"]) is None
    assert sinks._compiled_event_text(k, [0, 1, 1], [0, 2, 0], v, 0.001, ["a", "b"]) is None
    assert sinks._compiled_event_text(k, [0, 1], [0, 1], v, 0.001, ["a", "b"]) is None
    assert sinks._compiled_event_text(k[:0], [], [], v[:0], 0.001, ["a"]) is None
    assert sinks.event_text(k[:0], [], [], v[:0], 0.001, ["a"]) == ""
    assert sinks.event_text(k, [0, 1, 0], [0, 1, 1], v, 0.001, ["a", "b"]) == (
        "0.001,a,x,1.0\n0.002,b,y,2.0\n0.003,a,y,3.0\n")
