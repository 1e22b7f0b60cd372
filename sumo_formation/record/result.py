"""RunResult: what a run measured, with the trigger statistics, the headline metrics and
the writers of the output files; one type, whether its samples are held in memory or
streamed to disk (:mod:`sumo_formation.record.sinks`).

Output files (paper frame, SI units in the column names):

``vehicles.csv``  one row per recorded sample and vehicle
``triggers.csv``  one row per vehicle and axis (x, y, both)
``events.csv``    one row per trigger
``summary.json``  status, resolved scenario, versions, wall time, headline metrics
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..fileio import atomic_write, csv_decimals, csv_round, jsonable, versions
from .metrics import AXES, TRIGGER_COLUMNS, RunningMetrics, per_vehicle_axis
from .summary import head, write_summary
from .sinks import MemoryEvents, MemorySamples, StreamedEvents, StreamedSamples, _field

if TYPE_CHECKING:  # pragma: no cover - pandas is imported where a table is asked for
    import pandas as pd

    from ..scenario import Scenario

#: Barrier onsets kept for summary.json (the count is kept in full).
MAX_ONSETS = 1000
_SAMPLE_FIELDS = ("times", "x", "v", "ref", "err", "w", "u", "a")


class RunResult:
    """Everything one run measured.

    Build it with :meth:`allocate` (in memory) or :meth:`open` (streamed to a folder).

    Attributes
    ----------
    ids : tuple of str
        Vehicle ids, in array order.
    samples : MemorySamples or StreamedSamples
        The recorded samples: ``times`` (n_rec,) [s]; ``x, v, ref, err, w, u, a`` (n_rec,
        n, 2): position [m], velocity [m/s], reference [m], position error x - ref [m],
        law before the trigger, held command, applied (delayed, saturated) input [m/s^2]
        (a streamed record holds only the rows not yet written; ``result.x`` and so on are
        the sink's arrays).
    trigger_counts : ndarray of int, shape (n, 2)
    update_counts : ndarray of int, shape (n,)
        Steps at which at least one axis of the vehicle triggered.
    max_abs_a, max_abs_w : ndarray, shape (n, 2)
        Largest |applied input| and |law| over every control step [m/s^2].
    barrier_counts : ndarray of int, shape (n, 2)
        Control steps with |z2| >= sigma2.
    standstill_counts : ndarray of int, shape (n,)
        Control steps at which the plant held the vehicle at standstill: the applied
        input would have driven it backwards (``plant.advance``).
    prev_violated : ndarray of bool, shape (n, 2)
        Whether |z2| >= sigma2 at the last step (for onsets).
    onsets : list of (time [s], vehicle index, axis index)
        The first MAX_ONSETS barrier-violation onsets; ``onsets_total`` counts them all.
    """

    def __init__(self, sc: "Scenario", ids: tuple[str, ...], out_dir: str | Path | None = None,
                 flush_rows: int | None = None):
        n = len(ids)
        self.scenario, self.ids = sc, tuple(ids)
        self.every, self.dt = sc.record_every, sc.dt_s
        self.trigger_counts = np.zeros((n, 2), dtype=np.int64)
        self.update_counts = np.zeros(n, dtype=np.int64)
        self.max_abs_a = np.zeros((n, 2))
        self.max_abs_w = np.zeros((n, 2))
        self.barrier_counts = np.zeros((n, 2), dtype=np.int64)
        self.standstill_counts = np.zeros(n, dtype=np.int64)
        #: the simulation's V2X channel (sumo_formation/channel), whose record this
        #: result writes beside its own: summary.json's ``channel``, channel.csv and
        #: channel_events.csv; None for the ideal coupling
        self.channel = None
        self.prev_violated = np.zeros((n, 2), dtype=bool)
        self.onsets: list = []
        self.onsets_total = 0
        self.status, self.message = "ready", ""
        self.steps, self.wall_time_s = 0, 0.0
        self.running = RunningMetrics(sc, self.ids, self.every, self.dt)
        if out_dir is None:
            self.out_dir = None
            self.samples = MemorySamples(sc.n_steps // self.every + 1, self.ids, self.running)
            self.event_sink = MemoryEvents(self.ids, self.dt, self.running)
        else:
            self.out_dir = Path(out_dir)
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.samples = StreamedSamples(self.ids, self.running, self.out_dir, flush_rows)
            self.event_sink = StreamedEvents(self.ids, self.dt, self.running, self.out_dir)

    @classmethod
    def allocate(cls, sc: "Scenario", ids: tuple[str, ...]) -> "RunResult":
        """A result holding every sample in memory."""
        return cls(sc, ids)

    @classmethod
    def open(cls, sc: "Scenario", ids: tuple[str, ...], out_dir: str | Path, *,
             flush_rows: int | None = None) -> "RunResult":
        """A result that streams vehicles.csv and events.csv into ``out_dir`` as they come
        (memory: one buffer of ``flush_rows`` rows, whatever the run's duration)."""
        return cls(sc, ids, out_dir, flush_rows)

    @property
    def streamed(self) -> bool:
        return self.samples.streamed

    def __getattr__(self, name: str):
        samples = self.__dict__.get("samples")
        if name in _SAMPLE_FIELDS and samples is not None:  # the sink's arrays
            return getattr(samples, name)
        raise AttributeError(name)

    @property
    def n_recorded(self) -> int:
        return self.samples.n_recorded

    # -- filled by the simulation -------------------------------------------------------

    def accumulators(self) -> tuple[np.ndarray, ...]:
        """The per-step counters the kernel updates in place, in its order."""
        return (self.trigger_counts, self.update_counts, self.max_abs_a, self.max_abs_w,
                self.barrier_counts, self.prev_violated)

    def observe_step(self, k: int, out) -> None:
        """Account for one control step of the NumPy path: triggers, events, extremes,
        barrier violations (what the kernel does in its loop)."""
        mask = out.mask
        if mask.any():
            ii, jj = np.nonzero(mask)
            self.add_events(np.full(ii.size, k, dtype=np.int64), ii, jj, out.law.w[ii, jj])
            self.trigger_counts += mask
            self.update_counts += mask.any(axis=1)
        np.maximum(self.max_abs_a, np.abs(out.applied), out=self.max_abs_a)
        np.maximum(self.max_abs_w, np.abs(out.law.w), out=self.max_abs_w)
        if out.held is not None:
            self.standstill_counts += out.held
        viol = out.law.violated
        if viol.any() or self.prev_violated.any():
            self.barrier_counts += viol
            onset = viol & ~self.prev_violated
            if onset.any():
                ii, jj = np.nonzero(onset)
                self.add_onsets([(k * self.dt, int(i), int(j)) for i, j in zip(ii, jj)])
            np.copyto(self.prev_violated, viol)

    def add_events(self, k, i, j, values) -> None:
        """Triggers in (step, vehicle, axis) order: step indices, vehicle and axis indices,
        new held values [m/s^2]."""
        self.event_sink.add(k, i, j, values)

    def add_onsets(self, onsets) -> None:
        """Barrier-violation onsets (time [s], vehicle index, axis index): the first
        MAX_ONSETS kept, all counted."""
        onsets = list(onsets)
        room = MAX_ONSETS - len(self.onsets)
        if room > 0:
            self.onsets.extend(onsets[:room])
        self.onsets_total += len(onsets)

    def record(self, idx: int, t: float, x, v, ref, err, w, u, a) -> None:
        """Sample ``idx`` (NumPy path)."""
        self.samples.record(idx, t, x, v, ref, err, w, u, a)

    def buffers(self, first: int, n_rec: int) -> tuple[np.ndarray, ...]:
        """Arrays the kernel writes samples ``first .. first + n_rec - 1`` into: times
        (n_rec,) and x ... a (n_rec, n, 2)."""
        return self.samples.buffers(first, n_rec)

    def commit(self, first: int, n_rec: int) -> None:
        """Samples ``first .. first + n_rec - 1`` are written into :meth:`buffers`."""
        self.samples.commit(first, n_rec)

    def finalize(self, status: str, steps: int, wall_time_s: float) -> None:
        self.status, self.steps, self.wall_time_s = status, steps, wall_time_s

    # -- derived tables -----------------------------------------------------------------

    def _folded(self) -> RunningMetrics:
        self.samples.flush()
        self.event_sink.flush()
        return self.running

    def events(self) -> pd.DataFrame:
        """Every trigger: time_s, vehicle, axis, value (the new held command [m/s^2])."""
        return self.event_sink.frame()

    def to_frame(self) -> pd.DataFrame:
        """The recorded samples as a long table, one row per sample and vehicle (as
        vehicles.csv)."""
        return self.samples.frame()

    def sample_chunks(self, rows: int = 200_000):
        """The recorded (times [s], x [m] (k, n, 2)) in order: the in-memory arrays, or a
        streamed record read back ``rows`` lines at a time."""
        return self.samples.chunks(rows)

    def trigger_rows(self) -> list[dict[str, Any]]:
        """:meth:`trigger_table`'s rows (dicts by column)."""
        return self._folded().trigger_rows(self.steps, self.trigger_counts)

    def trigger_table(self) -> pd.DataFrame:
        """Per vehicle and axis (x, y, both): samples, triggers, savings, intervals (see
        :meth:`RunningMetrics.trigger_rows`)."""
        import pandas as pd

        return pd.DataFrame(self.trigger_rows(), columns=TRIGGER_COLUMNS)

    def tracking_rms(self) -> float:
        """RMS over every recorded sample and vehicle of the position error's norm [m]."""
        return self._folded().tracking_rms()

    # -- headline metrics ---------------------------------------------------------------

    def standstill(self) -> dict[str, Any]:
        """The control steps at which the plant held a vehicle at standstill because the
        applied input would have driven it backwards: their total ``steps`` and, per
        vehicle held, the time it was held ``held_s`` [s]."""
        return {"steps": int(self.standstill_counts.sum()),
                "held_s": {self.ids[i]: round(int(c) * self.dt, 9)
                             for i, c in enumerate(self.standstill_counts) if c}}

    def metrics(self) -> dict[str, Any]:
        """Headline metrics of the run (JSON-able)."""
        run = self._folded()
        out: dict[str, Any] = {"position_error_norm_m": dict(run.err_at)}
        out["settling_time_s"] = run.settling()
        out["max_abs_applied_mps2"] = per_vehicle_axis(self.ids, self.max_abs_a)
        out["max_abs_law_mps2"] = per_vehicle_axis(self.ids, self.max_abs_w)
        out["min_footprint_gap_m"] = run.min_gap()
        out["barrier_violations"] = {
            "steps": int(self.barrier_counts.sum()),
            "onsets": [{"time_s": round(t, 9), "vehicle": self.ids[i], "axis": AXES[j]}
                       for t, i, j in self.onsets[:MAX_ONSETS]],
            "onsets_total": self.onsets_total,
        }
        out["standstill"] = self.standstill()
        both = [r for r in self.trigger_rows() if r["axis"] == "both"]
        out["triggers"] = {
            r["vehicle"]: {"x": int(self.trigger_counts[i, 0]),
                           "y": int(self.trigger_counts[i, 1]),
                           "rate_pct": float(r["rate_pct"]),
                           "rate_10ms_pct": float(r["rate_10ms_pct"])}
            for i, r in enumerate(both)
        }
        return out

    # -- writing ------------------------------------------------------------------------

    def summary(self, kind: str = "standalone") -> dict[str, Any]:
        """summary.json's fields of the controller's record (record/summary.py), of a
        run of ``kind``."""
        out = {
            **head(kind),
            "status": self.status,
            "message": self.message,
            "steps": self.steps,
            "simulated_time_s": round(self.steps * self.dt, 9),
            "wall_time_s": round(self.wall_time_s, 3),
            "metrics": jsonable(self.metrics()) if self.n_recorded else {},
            "versions": versions(),
            "scenario": jsonable(self.scenario.to_dict()),
        }
        if self.channel is not None:
            out["channel"] = jsonable(self.channel.summary(self.steps))
        if self.streamed:
            out["recording"] = {"mode": "streamed", "rows": self.samples.rows_written,
                                "events": self.event_sink.count}
        return out

    def close(self) -> None:
        """Write what a streamed record still holds and close its files."""
        self.samples.close()
        self.event_sink.close()

    def write_tables(self, out_dir: str | Path | None = None) -> Path:
        """Write vehicles.csv, events.csv and triggers.csv into ``out_dir`` (default: the
        folder streamed into), each atomically; the folder."""
        out = Path(out_dir) if out_dir is not None else self.out_dir
        out.mkdir(parents=True, exist_ok=True)
        self.close()
        self.samples.write(out)
        self.event_sink.write(out)
        rows = self.trigger_rows()
        atomic_write(out / "triggers.csv", lambda f: f.write(trigger_csv_text(rows)))
        if self.channel is not None:
            self.channel.write(out, self.steps)
        return out

    def write(self, out_dir: str | Path | None = None) -> Path:
        """:meth:`write_tables` and, last, summary.json (the run's completion marker)."""
        out = self.write_tables(out_dir)
        write_summary(out, self.summary())
        return out


def trigger_csv_text(rows: list[dict[str, Any]]) -> str:
    """triggers.csv of :meth:`RunningMetrics.trigger_rows`: the bytes
    :func:`~sumo_formation.fileio.to_csv` writes for their DataFrame (pandas' inference:
    vehicle and axis strings, samples and triggers int64, the rest float64, each rounded
    to its column's decimals, the shortest repr, NaN an empty field), without pandas (a
    standalone run never imports it)."""
    lines = [",".join(TRIGGER_COLUMNS) + "\n"]
    if rows:
        floats = [csv_round([r[c] for r in rows], csv_decimals(c)).tolist()
                  for c in TRIGGER_COLUMNS[4:]]
        for r, *vals in zip(rows, *floats):
            lines.append(f"{_field(str(r['vehicle']))},{_field(str(r['axis']))},"
                         f"{int(r['samples'])},{int(r['triggers'])},"
                         + ",".join("" if v != v else repr(v) for v in vals) + "\n")
    return "".join(lines)


def write_stopped_summary(out_dir: str | Path, scenario: "Scenario", status: str,
                          message: str, wall_time_s: float, *, kind: str,
                          **fields: Any) -> Path:
    """summary.json of a run of ``kind`` that stopped before (or without) a formation
    record: SUMO's warm-up interrupted, the simulation process dead. The keys of every
    summary (record/summary.py), ``metrics`` empty, and ``fields`` (e.g. ``phase``,
    ``sumo_time_s``, ``fault``) beside them."""
    summary = {**head(kind), "status": status, "message": message, "steps": 0,
               "simulated_time_s": 0.0, "wall_time_s": round(wall_time_s, 3), "metrics": {},
               **fields, "versions": versions(), "scenario": scenario.to_dict()}
    return write_summary(out_dir, summary)


def trigger_table_of(scenario: "Scenario", events: pd.DataFrame, steps: int) -> pd.DataFrame:
    """triggers.csv of a record that kept only its events (a run whose process died): the
    table :meth:`RunResult.trigger_table` writes, over the first ``steps`` control steps
    (events at later steps are left out)."""
    import pandas as pd

    sc = scenario.expanded()
    ids = tuple(v.id for v in sc.vehicles)
    running = RunningMetrics(sc, ids, sc.record_every, sc.dt_s)
    k = np.rint(events.time_s.to_numpy(dtype=float) / sc.dt_s).astype(np.int64)
    index = {vid: n for n, vid in enumerate(ids)}
    i = events.vehicle.astype(str).map(index).to_numpy()
    j = events.axis.map({"x": 0, "y": 1}).to_numpy()
    keep = (k < steps) & ~pd.isna(i) & ~pd.isna(j)
    k, i, j = k[keep], i[keep].astype(np.int64), j[keep].astype(np.int64)
    order = np.argsort(k, kind="stable")
    k, i, j = k[order], i[order], j[order]
    counts = np.zeros((len(ids), 2), dtype=np.int64)
    np.add.at(counts, (i, j), 1)
    running.fold_events(k, i, j)
    return pd.DataFrame(running.trigger_rows(steps, counts), columns=TRIGGER_COLUMNS)
