"""Recording that does not grow with the simulated time: a RunResult that streams.

:class:`StreamedResult` is a :class:`~sumo_formation.results.RunResult` whose samples and
trigger events go to disk as they are recorded, in the formats of ``vehicles.csv`` and
``events.csv`` (the same columns, the same number formatting as pandas' ``to_csv`` of
``RunResult.to_frame()`` / ``events()``), and whose headline metrics (errors at the
requested times, settling times, the minimum footprint gap, trigger intervals, barrier
onsets) are kept as running values. Memory is one buffer of ``flush_rows`` rows and the
per-vehicle counters, whatever the run's duration.

While the run goes on the files are ``.vehicles.csv.part`` and ``.events.csv.part`` in
the output folder and hold complete lines only (rows are written in whole chunks and
flushed); :meth:`StreamedResult.write` appends the last rows, renames them into place
(so a ``vehicles.csv`` that exists is complete) and writes ``triggers.csv`` and, last,
``summary.json``, the run's completion marker.

Decimation is the scenario's own ``simulation.record_interval_s``: a long run may record
every 0.1 s instead of every 10 ms.

Use: ``Simulation(scenario, stream_to="runs/long")`` and ``sim.run().write("runs/long")``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from .kernel import njit
from .results import (AXES, PAPER_SAMPLE_S, TRIGGER_COLUMNS, VEHICLE_COLUMNS, RunResult,
                      _per_vehicle_axis, _rate)
from .fileio import atomic_write

if TYPE_CHECKING:  # pragma: no cover
    from .scenario import Scenario

EVENT_COLUMNS = ("time_s", "vehicle", "axis", "value")
#: Rows of vehicles.csv held in memory before they are written [rows].
FLUSH_ROWS = 50_000
#: Barrier onsets kept for summary.json (the count is kept in full).
MAX_ONSETS = 1000


def _num(v: float) -> str:
    """A float as pandas' to_csv writes it: the shortest repr, NaN as an empty field."""
    return "" if v != v else repr(v)


def _field(text: str) -> str:
    """A string field as the csv module quotes it (minimal quoting)."""
    if any(c in text for c in ',"\r\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


class _OnsetList(list):
    """``_onsets`` of a StreamedResult: ``extend`` keeps the first MAX_ONSETS and counts
    them all (``owner.onsets_total``)."""

    def __init__(self, owner: "StreamedResult"):
        super().__init__()
        self._owner = owner

    def extend(self, items) -> None:  # noqa: D102
        items = list(items)
        room = MAX_ONSETS - len(self)
        if room > 0:
            super().extend(items[:room])
        self._owner.onsets_total += len(items)


class StreamedResult(RunResult):
    """A RunResult that writes its samples and events to ``out_dir`` as they come.

    Build it with :meth:`open` (``Simulation(..., stream_to=out_dir)`` does). The
    ``times``, ``x`` ... ``a`` arrays hold only the rows not yet written (``base`` is
    the sample index of their first row); ``to_frame`` and ``events`` read the files
    back, for runs small enough to hold.
    """

    # -- construction ----------------------------------------------------------------

    @classmethod
    def open(cls, sc: "Scenario", ids: tuple[str, ...], out_dir: str | Path, *,
             flush_rows: int | None = None) -> "StreamedResult":
        n = len(ids)
        rows = max((FLUSH_ROWS if flush_rows is None else flush_rows) // max(n, 1), 1)
        arr = lambda: np.full((rows, n, 2), np.nan)  # noqa: E731
        self = cls(sc, tuple(ids), sc.record_every, sc.dt_s, np.full(rows, np.nan), arr(), arr(),
                   arr(), arr(), arr(), arr(), arr(), np.zeros((n, 2), dtype=np.int64),
                   np.zeros(n, dtype=np.int64), np.zeros((n, 2)), np.zeros((n, 2)),
                   np.zeros((n, 2), dtype=np.int64), _prev_violated=np.zeros((n, 2), dtype=bool))
        self._init_stream(Path(out_dir))
        self._rows = rows
        return self

    def _init_stream(self, out: Path) -> None:
        sc, n = self.scenario, len(self.ids)
        out.mkdir(parents=True, exist_ok=True)
        self.out_dir = out
        self.base = 0
        self.rows_written = 0
        self.events_written = 0
        self.onsets_total = 0
        self._onsets = _OnsetList(self)  # kernel.py extends it directly
        self._id_fields = [_field(v) for v in self.ids]
        self._id_axis_fields = [f"{v},{a}" for v in self._id_fields for a in AXES]
        self._veh_part = out / ".vehicles.csv.part"
        self._ev_part = out / ".events.csv.part"
        self._veh = open(self._veh_part, "w", encoding="utf-8", newline="")
        self._ev = open(self._ev_part, "w", encoding="utf-8", newline="")
        self._veh.write(",".join(VEHICLE_COLUMNS) + "\n")
        self._ev.write(",".join(EVENT_COLUMNS) + "\n")
        self._veh.flush()
        self._ev.flush()
        # running metrics
        self._err_at = {}  # f"{t:g}" -> {vid: norm}
        self._err_idx = {int(round(t / sc.record_interval_s)): f"{t:g}"
                         for t in sc.metrics.error_times_s}
        self._starts = np.array([f.t_s for f in sc.formation], dtype=float)
        n_ph = len(self._starts)
        self._ph_first = np.full(n_ph, -1, dtype=np.int64)
        self._ph_last = np.full(n_ph, -1, dtype=np.int64)
        self._ph_bad = np.full((n_ph, n, 2), -1, dtype=np.int64)
        self._gap = (math.inf, -1, -1, -1)  # gap, sample index, i, j
        # trigger intervals, per vehicle and axis and per vehicle ('both')
        self._tr_last = np.full((n, 2), -1, dtype=np.int64)
        self._tr_first = np.full((n, 2), -1, dtype=np.int64)
        self._tr_min = np.full((n, 2), np.iinfo(np.int64).max, dtype=np.int64)
        self._tr_count = np.zeros((n, 2), dtype=np.int64)
        self._up_last = np.full(n, -1, dtype=np.int64)
        self._up_first = np.full(n, -1, dtype=np.int64)
        self._up_min = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        self._up_count = np.zeros(n, dtype=np.int64)
        self._closed = False

    # -- filled by the simulation (NumPy path) ---------------------------------------

    def record(self, idx: int, t: float, x, v, ref, err, w, u, a) -> None:
        if idx - self.base >= self.times.shape[0]:
            self.flush()
        r = idx - self.base
        self.times[r] = t
        self.x[r], self.v[r], self.ref[r], self.err[r] = x, v, ref, err
        self.w[r], self.u[r], self.a[r] = w, u, a
        self.n_recorded = idx + 1

    # -- filled by the compiled kernel (kernel.record_views & co) ----------------------

    def record_buffers(self, first: int, n_rec: int) -> tuple[np.ndarray, ...]:
        if first - self.base + n_rec > self.times.shape[0]:
            self.flush()
        if first != self.base + (self.n_recorded - self.base):  # pragma: no cover
            raise ValueError("samples must be recorded in order")
        if n_rec > self.times.shape[0]:  # a long kernel block: grow to it (bounded)
            n = len(self.ids)
            self.times = np.full(n_rec, np.nan)
            for name in ("x", "v", "ref", "err", "w", "u", "a"):
                setattr(self, name, np.full((n_rec, n, 2), np.nan))
        sl = slice(first - self.base, first - self.base + n_rec)
        return (self.times[sl], self.x[sl], self.v[sl], self.ref[sl], self.err[sl], self.w[sl],
                self.u[sl], self.a[sl])

    def commit_records(self, first: int, n_rec: int, views) -> None:
        self.n_recorded = first + n_rec
        if self.n_recorded - self.base >= self._rows:
            self.flush()

    def add_events(self, k, i, j, values) -> None:
        """Triggers in (step, vehicle, axis) order: to events.csv, and the intervals."""
        if not len(k):
            return
        k = np.asarray(k, dtype=np.int64)
        ids, ax = self._id_fields, AXES
        # a step's time is formatted once for all its triggers (1000 vehicles: ~10 a step)
        steps, at = np.unique(k, return_inverse=True)
        times = [repr(tt) + "," for tt in np.round(steps * self.dt, 9).tolist()]
        id_axis = self._id_axis_fields
        g = (np.asarray(i, dtype=np.int64) * 2 + np.asarray(j, dtype=np.int64)).tolist()
        text = "".join([f"{times[a]}{id_axis[b]},{val!r}\n" for a, b, val in
                        zip(at.tolist(), g, np.asarray(values).tolist())])
        if "nan" in text:  # NaN is an empty field, as pandas writes it
            t = np.round(k * self.dt, 9).tolist()
            text = "".join(f"{_num(tt)},{ids[a]},{ax[b]},{_num(val)}\n" for tt, a, b, val in
                           zip(t, i.tolist(), j.tolist(), np.asarray(values).tolist()))
        self._ev.write(text)
        self.events_written += len(k)
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        _intervals(k, i * 2 + j, False, self._tr_first.reshape(-1), self._tr_last.reshape(-1),
                   self._tr_min.reshape(-1), self._tr_count.reshape(-1))
        # 'both': steps at which the vehicle updated (either axis), once per step
        _intervals(k, i, True, self._up_first, self._up_last, self._up_min, self._up_count)

    def add_onsets(self, onsets) -> None:
        """Barrier onsets (time, vehicle, axis): the first MAX_ONSETS kept, all counted."""
        self._onsets.extend(onsets)

    # -- writing -----------------------------------------------------------------------

    def flush(self) -> None:
        """Write the buffered samples (complete lines), fold them into the metrics."""
        m = self.n_recorded - self.base
        if m <= 0:
            return
        times = np.round(self.times[:m], 9)
        x, v, ref, err = self.x[:m], self.v[:m], self.ref[:m], self.err[:m]
        w, u, a = self.w[:m], self.u[:m], self.a[:m]
        self._fold_metrics(self.base, times, x, err)
        cols = np.stack([x[..., 0], x[..., 1], v[..., 0], v[..., 1], ref[..., 0], ref[..., 1],
                         err[..., 0], err[..., 1], w[..., 0], w[..., 1], u[..., 0], u[..., 1],
                         a[..., 0], a[..., 1]], axis=-1).tolist()  # (m, n, 14)
        ids = self._id_fields
        fmt = "%s,%s," + ",".join(["%r"] * 14) + "\n"
        lines = []
        for tt, rows in zip(times.tolist(), cols):
            ts = _num(tt)
            lines.extend([fmt % (ts, vid, *row) for vid, row in zip(ids, rows)])
        text = "".join(lines)
        if "nan" in text:  # NaN is an empty field, as pandas writes it
            text = "".join(ts_ + "," + vid + "," + ",".join(map(_num, row)) + "\n"
                           for ts_, rows in zip(map(_num, times.tolist()), cols)
                           for vid, row in zip(ids, rows))
        self._veh.write(text)
        self._veh.flush()
        self._ev.flush()
        self.rows_written += m * len(ids)
        self.base = self.n_recorded

    def _fold_metrics(self, base: int, times: np.ndarray, x: np.ndarray, err: np.ndarray) -> None:
        m = len(times)
        idx = base + np.arange(m)
        for i_glob, key in self._err_idx.items():
            if base <= i_glob < base + m:
                e = err[i_glob - base]
                norm = np.hypot(e[:, 0], e[:, 1])
                self._err_at[key] = {vid: float(norm[i]) for i, vid in enumerate(self.ids)}
        # settling: per phase, the last sample outside the band
        band = self.scenario.metrics.settle_band_m
        phase = np.searchsorted(self._starts, times, side="right") - 1
        outside = np.abs(err) > band
        for p in np.unique(phase[phase >= 0]):
            sel = phase == p
            rows = idx[sel]
            if self._ph_first[p] < 0:
                self._ph_first[p] = rows[0]
            self._ph_last[p] = rows[-1]
            bad = np.where(outside[sel], rows[:, None, None], -1).max(axis=0)
            np.maximum(self._ph_bad[p], bad, out=self._ph_bad[p])
        # minimum footprint gap
        if len(self.ids) >= 2:
            length, width = self.scenario.metrics.footprint_m
            g, t, i, j = _min_gap(np.ascontiguousarray(x, dtype=np.float64), float(length),
                                  float(width))
            if t >= 0 and g < self._gap[0]:
                self._gap = (g, base + t, i, j)

    def _close(self) -> None:
        if not self._closed:
            self.flush()
            self._veh.close()
            self._ev.close()
            self._closed = True

    def write(self, out_dir: str | Path | None = None) -> Path:
        """Finish the files: vehicles.csv, events.csv, triggers.csv, summary.json (last).

        ``out_dir`` defaults to the folder streamed into; another one gets the files
        moved there."""
        out = Path(out_dir) if out_dir is not None else self.out_dir
        out.mkdir(parents=True, exist_ok=True)
        self._close()
        for attr, name in (("_veh_part", "vehicles.csv"), ("_ev_part", "events.csv")):
            path = getattr(self, attr)
            if path != out / name:
                os.replace(path, out / name)
                setattr(self, attr, out / name)
        atomic_write(out / "triggers.csv", lambda f: self.trigger_table().to_csv(f, index=False))
        summary = self.summary()
        atomic_write(out / "summary.json",
                     lambda f: f.write(json.dumps(summary, indent=2, allow_nan=False) + "\n"))
        return out

    # -- derived tables ----------------------------------------------------------------

    def to_frame(self) -> pd.DataFrame:
        """vehicles.csv read back (everything recorded so far)."""
        if not self._closed:
            self.flush()
        return pd.read_csv(self._veh_part)

    def events(self) -> pd.DataFrame:
        """events.csv read back."""
        if not self._closed:
            self._ev.flush()
        return pd.read_csv(self._ev_part)

    def trigger_table(self) -> pd.DataFrame:
        steps = self.steps
        samples_10ms = int(round(steps * self.dt / PAPER_SAMPLE_S))
        rows = []
        for vi, vid in enumerate(self.ids):
            for axis in ("x", "y", "both"):
                if axis == "both":
                    trig, mult = int(self.trigger_counts[vi].sum()), 2
                    cnt, first, last, mn = (self._up_count[vi], self._up_first[vi],
                                            self._up_last[vi], self._up_min[vi])
                else:
                    j = AXES.index(axis)
                    trig, mult = int(self.trigger_counts[vi, j]), 1
                    cnt, first, last, mn = (self._tr_count[vi, j], self._tr_first[vi, j],
                                            self._tr_last[vi, j], self._tr_min[vi, j])
                gaps = cnt - 1
                rows.append({
                    "vehicle": vid, "axis": axis, "samples": steps * mult, "triggers": trig,
                    "rate_pct": _rate(steps * mult, trig),
                    "rate_10ms_pct": _rate(samples_10ms * mult, trig),
                    "min_interval_s": round(float(mn * self.dt), 9) if gaps > 0 else math.nan,
                    "mean_interval_s": (round(float((last - first) * self.dt / gaps), 9)
                                        if gaps > 0 else math.nan),
                })
        return pd.DataFrame(rows, columns=TRIGGER_COLUMNS)

    def metrics(self) -> dict[str, Any]:
        if not self._closed:
            self.flush()
        out: dict[str, Any] = {"position_error_norm_m": dict(self._err_at)}
        out["settling_time_s"] = self._settling()
        out["max_abs_applied_mps2"] = _per_vehicle_axis(self.ids, self.max_abs_a)
        out["max_abs_law_mps2"] = _per_vehicle_axis(self.ids, self.max_abs_w)
        gap, t, i, j = self._gap
        has = len(self.ids) >= 2 and t >= 0
        out["min_footprint_gap_m"] = {
            "gap_m": gap if has else None,
            "pair": [self.ids[i], self.ids[j]] if has else None,
            "time_s": float(np.round(t * self.every * self.dt, 9)) if has else None,
            "overlap": bool(gap < 0) if has else False,
        }
        out["barrier_violations"] = {
            "steps": int(self.barrier_counts.sum()),
            "onsets": [{"time_s": round(t, 9), "vehicle": self.ids[i], "axis": AXES[j]}
                       for t, i, j in self._onsets[:MAX_ONSETS]],
            "onsets_total": self.onsets_total,
        }
        out["triggers"] = self._trigger_metrics()
        return out

    def _settling(self) -> list[dict[str, Any]]:
        sc = self.scenario
        band = sc.metrics.settle_band_m
        phases = []
        for p, start in enumerate(self._starts.tolist()):
            if self._ph_first[p] < 0:
                continue
            entry = {"phase_start_s": start, "band_m": band, "vehicles": {}}
            for i, vid in enumerate(self.ids):
                per_axis = {}
                for j, ax in enumerate(AXES):
                    bad = int(self._ph_bad[p, i, j])
                    if bad < 0:
                        per_axis[ax] = 0.0
                    elif bad == self._ph_last[p]:
                        per_axis[ax] = None
                    else:
                        t_next = float(np.round(float((bad + 1) * self.every) * self.dt, 9))
                        per_axis[ax] = round(t_next - start, 9)
                entry["vehicles"][vid] = per_axis
            phases.append(entry)
        return phases

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out["recording"] = {"mode": "streamed", "rows": self.rows_written,
                            "events": self.events_written}
        return out


@njit(cache=True, nogil=True)
def _intervals(k, key, dedupe, first, last, minimum, count):
    """Fold events at steps ``k`` (ascending) of the entries ``key`` into their running
    first / last step, smallest interval and count (in place). With ``dedupe`` an event
    with the same step and key as the one before it is skipped (axis 'both': one update
    per step and vehicle)."""
    prev_k, prev_e = -1, -1
    for q in range(k.shape[0]):
        kk, e = k[q], key[q]
        if dedupe and kk == prev_k and e == prev_e:
            continue
        prev_k, prev_e = kk, e
        if last[e] >= 0:
            gap = kk - last[e]
            if gap < minimum[e]:
                minimum[e] = gap
        else:
            first[e] = kk
        last[e] = kk
        count[e] += 1


@njit(cache=True, nogil=True)
def _min_gap(x, length, width):
    """Smallest footprint gap over the samples of ``x`` (m, n, 2), as
    ``results.min_footprint_gap``: the first minimum in (sample, pair i < j) order.
    Vehicles are swept in order of x; a pair whose longitudinal gap alone exceeds the
    best gap so far cannot improve it. Returns (gap, sample, i, j); sample -1 if none."""
    m, n = x.shape[0], x.shape[1]
    best = np.inf
    bt, bi, bj = -1, -1, -1
    for t in range(m):
        order = np.argsort(x[t, :, 0], kind="mergesort")
        for a in range(n):
            p = order[a]
            for b in range(a + 1, n):
                q = order[b]
                gx = abs(x[t, q, 0] - x[t, p, 0]) - length
                if gx > best:
                    break
                gy = abs(x[t, q, 1] - x[t, p, 1]) - width
                if gx > 0 and gy > 0:
                    g = np.hypot(gx, gy)
                else:
                    g = max(gx, gy)
                if g != g:
                    continue
                i, j = (p, q) if p < q else (q, p)
                if g < best or (g == best and (t < bt or (t == bt and (i < bi or (
                        i == bi and j < bj))))):
                    best, bt, bi, bj = g, t, i, j
    return best, bt, bi, bj
