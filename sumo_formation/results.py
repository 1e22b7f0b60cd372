"""RunResult: what a run measured, in preallocated ``(sample, vehicle, axis)`` arrays, with
the trigger statistics, headline metrics and the writers of the output files.

Output files (paper frame, SI units in the column names):

``vehicles.csv``  one row per recorded sample and vehicle
``triggers.csv``  one row per vehicle and axis (x, y, both)
``events.csv``    one row per trigger
``summary.json``  status, resolved scenario, versions, wall time, headline metrics
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from .fileio import atomic_write, jsonable, versions

if TYPE_CHECKING:  # pragma: no cover
    from .scenario import Scenario

AXES = ("x", "y")
#: The paper's Rate is counted against 10 ms samples (see docs/paper-fidelity.md) [s].
PAPER_SAMPLE_S = 0.01
VEHICLE_COLUMNS = ("time_s", "vehicle", "x_m", "y_m", "vx_mps", "vy_mps", "ref_x_m", "ref_y_m",
                   "err_x_m", "err_y_m", "w_x_mps2", "w_y_mps2", "u_x_mps2", "u_y_mps2",
                   "a_x_mps2", "a_y_mps2")
TRIGGER_COLUMNS = ("vehicle", "axis", "samples", "triggers", "rate_pct", "rate_10ms_pct",
                   "min_interval_s", "mean_interval_s")


@dataclass
class RunResult:
    """Everything one run measured.

    Attributes
    ----------
    ids : tuple of str
        Vehicle ids, in array order.
    times : ndarray, shape (n_rec,)
        Recorded sample times [s].
    x, v, ref, err, w, u, a : ndarray, shape (n_rec, n, 2)
        Position [m], velocity [m/s], reference [m], position error x - ref [m], law
        before the trigger, held command, applied (delayed, saturated) input [m/s^2].
    trigger_counts : ndarray of int, shape (n, 2)
    update_counts : ndarray of int, shape (n,)
        Steps at which at least one axis of the vehicle triggered.
    max_abs_a, max_abs_w : ndarray, shape (n, 2)
        Largest |applied input| and |law| over every control step [m/s^2].
    barrier_counts : ndarray of int, shape (n, 2)
        Control steps with |z2| >= sigma2.
    """

    scenario: "Scenario"
    ids: tuple[str, ...]
    every: int
    dt: float
    times: np.ndarray
    x: np.ndarray
    v: np.ndarray
    ref: np.ndarray
    err: np.ndarray
    w: np.ndarray
    u: np.ndarray
    a: np.ndarray
    trigger_counts: np.ndarray
    update_counts: np.ndarray
    max_abs_a: np.ndarray
    max_abs_w: np.ndarray
    barrier_counts: np.ndarray
    _events: list = field(default_factory=list)
    _onsets: list = field(default_factory=list)
    _prev_violated: np.ndarray | None = None
    status: str = "ready"
    message: str = ""
    steps: int = 0
    n_recorded: int = 0
    wall_time_s: float = 0.0

    @classmethod
    def allocate(cls, sc: "Scenario", ids: tuple[str, ...]) -> "RunResult":
        n = len(ids)
        every = sc.record_every
        n_rec = sc.n_steps // every + 1
        arr = lambda: np.full((n_rec, n, 2), np.nan)  # noqa: E731
        return cls(sc, ids, every, sc.dt_s, np.full(n_rec, np.nan), arr(), arr(), arr(), arr(),
                   arr(), arr(), arr(), np.zeros((n, 2), dtype=np.int64), np.zeros(n, dtype=np.int64),
                   np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2), dtype=np.int64),
                   _prev_violated=np.zeros((n, 2), dtype=bool))

    # -- filled by the simulation -------------------------------------------------------

    def observe_step(self, k: int, out) -> None:
        """Account for one control step: triggers, events, extremes, barrier violations."""
        mask = out.mask
        if mask.any():
            ii, jj = np.nonzero(mask)
            self.add_events(np.full(ii.size, k, dtype=np.int64), ii, jj, out.law.w[ii, jj])
            self.trigger_counts += mask
            self.update_counts += mask.any(axis=1)
        np.maximum(self.max_abs_a, np.abs(out.applied), out=self.max_abs_a)
        np.maximum(self.max_abs_w, np.abs(out.law.w), out=self.max_abs_w)
        viol = out.law.violated
        if viol.any() or self._prev_violated.any():
            self.barrier_counts += viol
            onset = viol & ~self._prev_violated
            if onset.any():
                ii, jj = np.nonzero(onset)
                self.add_onsets([(k * self.dt, int(i), int(j)) for i, j in zip(ii, jj)])
            self._prev_violated = viol.copy()

    def add_events(self, k, i, j, values) -> None:
        """Keep triggers: step indices, vehicle and axis indices, new held values."""
        self._events.append((k, i, j, values))

    def add_onsets(self, onsets) -> None:
        """Keep barrier-violation onsets: (time [s], vehicle index, axis index)."""
        self._onsets.extend(onsets)

    def record(self, idx: int, t: float, x, v, ref, err, w, u, a) -> None:
        self.times[idx] = t
        self.x[idx], self.v[idx], self.ref[idx], self.err[idx] = x, v, ref, err
        self.w[idx], self.u[idx], self.a[idx] = w, u, a
        self.n_recorded = idx + 1

    def finalize(self, status: str, steps: int, wall_time_s: float) -> None:
        self.status, self.steps, self.wall_time_s = status, steps, wall_time_s

    # -- derived tables -----------------------------------------------------------------

    def events(self) -> pd.DataFrame:
        """Every trigger: time_s, vehicle, axis, value (the new held command [m/s^2])."""
        if self._events:
            k, i, j, val = (np.concatenate(c) for c in zip(*self._events))
        else:
            k = i = j = np.zeros(0, dtype=np.int64)
            val = np.zeros(0)
        return pd.DataFrame({
            "time_s": np.round(k * self.dt, 9),
            "vehicle": np.asarray(self.ids, dtype=object)[i] if i.size else np.zeros(0, dtype=object),
            "axis": np.asarray(AXES, dtype=object)[j] if j.size else np.zeros(0, dtype=object),
            "value": val,
        })

    def _event_steps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._events:
            z = np.zeros(0, dtype=np.int64)
            return z, z, z
        k, i, j, _ = (np.concatenate(c) for c in zip(*self._events))
        return k, i, j

    def trigger_table(self) -> pd.DataFrame:
        """Per vehicle and axis (x, y, both): samples, triggers, savings, intervals.

        ``rate_pct`` counts against the run's own control samples; ``rate_10ms_pct``
        against 10 ms samples over the same time, as the paper's table does. Axis ``both``
        adds the two axes' samples and triggers (the paper's Rate); its intervals are
        between steps at which either axis updated.
        """
        k, i, j = self._event_steps()
        steps = self.steps
        samples_10ms = int(round(steps * self.dt / PAPER_SAMPLE_S))
        rows = []
        for vi, vid in enumerate(self.ids):
            for axis, sel, mult in (("x", (i == vi) & (j == 0), 1), ("y", (i == vi) & (j == 1), 1),
                                    ("both", i == vi, 2)):
                trig = int(self.trigger_counts[vi].sum() if axis == "both"
                           else self.trigger_counts[vi, AXES.index(axis)])
                ks = np.unique(k[sel])
                gaps = np.diff(ks) * self.dt
                rows.append({
                    "vehicle": vid, "axis": axis, "samples": steps * mult, "triggers": trig,
                    "rate_pct": _rate(steps * mult, trig),
                    "rate_10ms_pct": _rate(samples_10ms * mult, trig),
                    "min_interval_s": round(float(gaps.min()), 9) if gaps.size else math.nan,
                    "mean_interval_s": round(float(gaps.mean()), 9) if gaps.size else math.nan,
                })
        return pd.DataFrame(rows, columns=TRIGGER_COLUMNS)

    def to_frame(self) -> pd.DataFrame:
        """The recorded samples as a long table, one row per sample and vehicle."""
        m = self.n_recorded
        n = len(self.ids)
        err = self.err[:m]
        cols = {
            "time_s": np.repeat(np.round(self.times[:m], 9), n),
            "vehicle": np.tile(np.asarray(self.ids, dtype=object), m),
        }
        for name, arr in (("x_m", self.x), ("vx_mps", self.v), ("ref_x_m", self.ref),
                          ("err_x_m", err), ("w_x_mps2", self.w), ("u_x_mps2", self.u),
                          ("a_x_mps2", self.a)):
            for j, ax in enumerate(AXES):
                cols[name.replace("x", ax, 1) if ax == "y" else name] = arr[:m, :, j].reshape(-1)
        return pd.DataFrame(cols, columns=VEHICLE_COLUMNS)

    # -- headline metrics ---------------------------------------------------------------

    def metrics(self) -> dict[str, Any]:
        """Headline metrics of the run (JSON-able)."""
        sc = self.scenario
        m = self.n_recorded
        times = np.round(self.times[:m], 9)
        err = self.err[:m]
        norm = np.hypot(err[..., 0], err[..., 1])
        out: dict[str, Any] = {}
        errs = {}
        for t in sc.metrics.error_times_s:
            idx = int(round(t / sc.record_interval_s))
            if idx < m:
                errs[f"{t:g}"] = {vid: float(norm[idx, i]) for i, vid in enumerate(self.ids)}
        out["position_error_norm_m"] = errs
        out["settling_time_s"] = self._settling(times, err)
        out["max_abs_applied_mps2"] = _per_vehicle_axis(self.ids, self.max_abs_a)
        out["max_abs_law_mps2"] = _per_vehicle_axis(self.ids, self.max_abs_w)
        gap, pair, when = min_footprint_gap(self.x[:m], sc.metrics.footprint_m)
        out["min_footprint_gap_m"] = {
            "gap_m": gap, "pair": [self.ids[pair[0]], self.ids[pair[1]]] if pair else None,
            "time_s": float(times[when]) if when is not None else None,
            "overlap": bool(gap < 0) if gap is not None else False,
        }
        out["barrier_violations"] = {
            "steps": int(self.barrier_counts.sum()),
            "onsets": [{"time_s": round(t, 9), "vehicle": self.ids[i], "axis": AXES[j]}
                       for t, i, j in self._onsets[:1000]],
            "onsets_total": len(self._onsets),
        }
        out["triggers"] = self._trigger_metrics()
        return out

    def _trigger_metrics(self) -> dict[str, dict[str, Any]]:
        """Per vehicle: triggers per axis and the savings of axis 'both'."""
        both = self.trigger_table().query("axis == 'both'")
        return {
            r.vehicle: {"x": int(self.trigger_counts[i, 0]), "y": int(self.trigger_counts[i, 1]),
                        "rate_pct": float(r.rate_pct), "rate_10ms_pct": float(r.rate_10ms_pct)}
            for i, r in enumerate(both.itertuples())
        }

    def _settling(self, times: np.ndarray, err: np.ndarray) -> list[dict[str, Any]]:
        """Per formation phase, vehicle and axis: time from the phase start until |error|
        stays within ``metrics.settle_band_m`` for the rest of the phase (None: never)."""
        sc = self.scenario
        band = sc.metrics.settle_band_m
        starts = [f.t_s for f in sc.formation] + [math.inf]
        phases = []
        for p in range(len(sc.formation)):
            sel = (times >= starts[p]) & (times < starts[p + 1])
            if p == len(sc.formation) - 1:
                sel = times >= starts[p]
            if not sel.any():
                continue
            t_sel = times[sel]
            outside = np.abs(err[sel]) > band  # (k, n, 2)
            entry = {"phase_start_s": starts[p], "band_m": band, "vehicles": {}}
            for i, vid in enumerate(self.ids):
                per_axis = {}
                for j, ax in enumerate(AXES):
                    bad = np.nonzero(outside[:, i, j])[0]
                    if bad.size == 0:
                        per_axis[ax] = 0.0
                    elif bad[-1] == t_sel.size - 1:
                        per_axis[ax] = None
                    else:
                        per_axis[ax] = round(float(t_sel[bad[-1] + 1] - starts[p]), 9)
                entry["vehicles"][vid] = per_axis
            phases.append(entry)
        return phases

    # -- writing ------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "message": self.message,
            "steps": self.steps,
            "simulated_time_s": round(self.steps * self.dt, 9),
            "wall_time_s": round(self.wall_time_s, 3),
            "metrics": jsonable(self.metrics()) if self.n_recorded else {},
            "versions": versions(),
            "scenario": jsonable(self.scenario.to_dict()),
        }

    def write(self, out_dir: str | Path) -> Path:
        """Write the four output files into ``out_dir`` (created if needed), each atomically."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "vehicles.csv", lambda f: self.to_frame().to_csv(f, index=False))
        atomic_write(out / "triggers.csv", lambda f: self.trigger_table().to_csv(f, index=False))
        atomic_write(out / "events.csv", lambda f: self.events().to_csv(f, index=False))
        summary = self.summary()
        atomic_write(out / "summary.json",
                     lambda f: f.write(json.dumps(summary, indent=2, allow_nan=False) + "\n"))
        return out


def _rate(samples: int, triggers: int) -> float:
    return 100.0 * (samples - triggers) / samples if samples else math.nan


def _per_vehicle_axis(ids, arr) -> dict[str, dict[str, float]]:
    return {vid: {"x": float(arr[i, 0]), "y": float(arr[i, 1])} for i, vid in enumerate(ids)}


def footprint_gap(dx, dy, footprint: tuple[float, float]):
    """Gap between two road-aligned footprints of (length, width) [m] whose reference
    points are ``dx``, ``dy`` apart [m]: the distance between the rectangles when they are
    apart, minus the penetration depth when they overlap (< 0 means overlap)."""
    gx = np.abs(dx) - footprint[0]
    gy = np.abs(dy) - footprint[1]
    return np.where((gx > 0) & (gy > 0), np.hypot(gx, gy), np.maximum(gx, gy))


def min_footprint_gap(x: np.ndarray, footprint: tuple[float, float], chunk: int = 2_000_000
                      ) -> tuple[float | None, tuple[int, int] | None, int | None]:
    """Smallest gap between two vehicles' footprints over all samples.

    Footprints are rectangles of (length, width) aligned with the road, centred on each
    vehicle's reference point. The gap is the distance between the rectangles when they
    are apart and minus the penetration depth when they overlap (< 0 means overlap).

    Parameters
    ----------
    x : ndarray, shape (n_rec, n, 2)
        Positions [m].
    footprint : (float, float)
        Length and width [m].

    Returns
    -------
    gap [m], (i, j) vehicle indices, sample index; Nones for fewer than 2 vehicles.
    """
    n = x.shape[1]
    if n < 2 or x.shape[0] == 0:
        return None, None, None
    ii, jj = np.triu_indices(n, 1)
    per_chunk = max(chunk // ii.size, 1)
    best, best_pair, best_t = math.inf, None, None
    for t0 in range(0, x.shape[0], per_chunk):
        xs = x[t0:t0 + per_chunk]
        d = xs[:, ii, :] - xs[:, jj, :]
        gap = footprint_gap(d[..., 0], d[..., 1], footprint)
        flat = int(np.nanargmin(gap))
        t, p = divmod(flat, ii.size)
        if gap[t, p] < best:
            best, best_pair, best_t = float(gap[t, p]), (int(ii[p]), int(jj[p])), t0 + t
    return best, best_pair, best_t
