"""The in-memory record writes vehicles.csv and events.csv with the streamed record's
formatter (record/sinks.py: sample_text, event_text): the same bytes as fileio.to_csv
(pandas' to_csv of the rounded columns) of their frames, with NaN, infinities, -0.0, tiny and huge values and ids that need
quoting."""

from __future__ import annotations

import io

import numpy as np

from sumo_formation import fileio
from sumo_formation.record import sinks


class _NoMetrics:
    def fold_samples(self, *a):
        pass

    def fold_events(self, *a):
        pass


SPECIAL = [np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-300, 5e-324, 1e16, 1.0 / 3, -2.5e-7, 123456789.0]


def test_samples_written_as_pandas_writes_them(tmp_path):
    rng = np.random.default_rng(3)
    ids = ("AV1", 'we,ird "id"', "AV3")
    mem = sinks.MemorySamples(7, ids, _NoMetrics())
    for k in range(7):
        arrs = [rng.normal(size=(3, 2)) * 10.0 ** rng.integers(-8, 8) for _ in range(7)]
        arrs[k % 7][k % 3, k % 2] = SPECIAL[k]
        arrs[(k + 3) % 7][0, 1] = SPECIAL[k + 4]
        mem.record(k, k * 0.1 + 1e-12, *arrs)
    mem.write(tmp_path)
    buf = io.StringIO()
    fileio.to_csv(mem.frame(), buf)
    assert (tmp_path / "vehicles.csv").read_text(encoding="utf-8") == buf.getvalue()


def test_events_written_as_pandas_writes_them(tmp_path):
    ids = ("AV1", "a,b")
    ev = sinks.MemoryEvents(ids, 0.001, _NoMetrics())
    ev.write(tmp_path)  # no trigger: the header only
    buf = io.StringIO()
    fileio.to_csv(ev.frame(), buf)
    assert (tmp_path / "events.csv").read_text() == buf.getvalue()
    ev.add([0, 0, 3, 7], np.array([0, 1, 1, 0]), np.array([0, 1, 0, 1]),
           np.array([1.5, np.nan, -0.0, 1e-300]))
    ev.add([9], np.array([1]), np.array([1]), np.array([np.inf]))
    ev.write(tmp_path)
    buf = io.StringIO()
    fileio.to_csv(ev.frame(), buf)
    assert (tmp_path / "events.csv").read_text() == buf.getvalue()


def test_streamed_record_without_a_sample_reads_back_empty(tmp_path):
    """A streamed run stopped before its first sample (an interrupt in the first
    formation steps) has vehicles.csv's header only: reading it back gives no chunk (not
    pandas' empty object columns), so what reads the record (the switch completion of a
    co-simulation's summary) sees no sample rather than failing."""
    from sumo_formation import load
    from sumo_formation.record.result import RunResult

    sc = load("scenarios/paper-standalone.toml")
    ids = tuple(v.id for v in sc.vehicles)
    run = RunResult.open(sc, ids, tmp_path)
    assert list(run.sample_chunks()) == []
    run.samples.record(0, 0.0, *(np.zeros((len(ids), 2)) for _ in range(7)))
    run.samples.flush()
    (times, x), = list(run.sample_chunks())
    assert times.dtype == np.float64 and x.dtype == np.float64 and x.shape == (1, len(ids), 2)
