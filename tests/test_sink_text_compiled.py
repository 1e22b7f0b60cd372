"""vehicles.csv's compiled formatter (record/sinks.py: _format_samples, used once numba
is loaded) writes the bytes of the Python formatter, which writes what pandas' to_csv
writes (tests/test_sink_text.py): values of every magnitude, the small ones repr writes
as d.ddde-XX, NaN, -0.0, infinities and huge values (left to repr), ids that need
quoting or are not ASCII."""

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
