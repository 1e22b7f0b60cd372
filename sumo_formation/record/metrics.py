"""The run's headline metrics, computed once, as the samples and triggers come.

:class:`RunningMetrics` folds recorded samples in chunks (a streamed record's flushes, or
an in-memory record's whole array at once) and trigger events as they come into running
values: position errors at the requested times, settling times per formation phase, the
smallest footprint gap, trigger intervals, the RMS tracking error. Memory is per vehicle,
whatever the run's duration; an in-memory and a streamed run share every number.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._jit import njit

AXES = ("x", "y")
#: The paper's Rate is counted against 10 ms samples (see docs/paper-fidelity.md) [s].
PAPER_SAMPLE_S = 0.01
TRIGGER_COLUMNS = ("vehicle", "axis", "samples", "triggers", "rate_pct", "rate_10ms_pct",
                   "min_interval_s", "mean_interval_s")


def footprint_gap(dx, dy, footprint: tuple[float, float]):
    """Gap between two road-aligned footprints of (length, width) [m] whose reference
    points are ``dx``, ``dy`` apart [m]: the distance between the rectangles when they are
    apart, minus the penetration depth when they overlap (< 0 means overlap)."""
    gx = np.abs(dx) - footprint[0]
    gy = np.abs(dy) - footprint[1]
    return np.where((gx > 0) & (gy > 0), np.hypot(gx, gy), np.maximum(gx, gy))


def min_footprint_gap(x: np.ndarray, footprint: tuple[float, float]
                      ) -> tuple[float | None, tuple[int, int] | None, int | None]:
    """Smallest gap between two vehicles' footprints over all samples (see
    :func:`footprint_gap`): the first minimum in (sample, pair i < j) order.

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
    if x.shape[1] < 2 or x.shape[0] == 0:
        return None, None, None
    g, t, i, j = _min_gap(np.ascontiguousarray(x, dtype=np.float64), float(footprint[0]),
                          float(footprint[1]))
    if t < 0:
        return None, None, None
    return float(g), (int(i), int(j)), int(t)


def rate(samples: int, triggers: int) -> float:
    """Savings: the share of samples without a trigger [%]."""
    return 100.0 * (samples - triggers) / samples if samples else math.nan


def per_vehicle_axis(ids, arr) -> dict[str, dict[str, float]]:
    return {vid: {"x": float(arr[i, 0]), "y": float(arr[i, 1])} for i, vid in enumerate(ids)}


class RunningMetrics:
    """The running values behind :meth:`sumo_formation.record.RunResult.metrics`.

    Parameters
    ----------
    scenario : Scenario
        For the error times, the settle band, the footprint and the formation phases.
    ids : tuple of str
    every, dt
        Control steps per sample, control step [s].
    """

    def __init__(self, scenario, ids: tuple[str, ...], every: int, dt: float):
        sc, n = scenario, len(ids)
        self.scenario, self.ids, self.every, self.dt = sc, ids, every, dt
        self.err_at: dict[str, dict[str, float]] = {}
        self._err_idx = {int(round(t / sc.record_interval_s)): f"{t:g}"
                         for t in sc.metrics.error_times_s}
        self._starts = np.array([f.t_s for f in sc.formation], dtype=float)
        n_ph = len(self._starts)
        self._ph_first = np.full(n_ph, -1, dtype=np.int64)
        self._ph_last = np.full(n_ph, -1, dtype=np.int64)
        self._ph_bad = np.full((n_ph, n, 2), -1, dtype=np.int64)
        self._gap = (math.inf, -1, -1, -1)  # gap, sample index, i, j
        self._sse = 0.0  # sum over samples and vehicles of |err|^2 [m^2]
        self._sse_count = 0
        # trigger intervals, per vehicle and axis and per vehicle ('both')
        big = np.iinfo(np.int64).max
        self._tr = [np.full((n, 2), -1, dtype=np.int64), np.full((n, 2), -1, dtype=np.int64),
                    np.full((n, 2), big, dtype=np.int64), np.zeros((n, 2), dtype=np.int64)]
        self._up = [np.full(n, -1, dtype=np.int64), np.full(n, -1, dtype=np.int64),
                    np.full(n, big, dtype=np.int64), np.zeros(n, dtype=np.int64)]

    # -- folding ---------------------------------------------------------------------

    def fold_samples(self, base: int, times: np.ndarray, x: np.ndarray, err: np.ndarray) -> None:
        """Fold samples ``base ..`` (times [s] rounded to 1 ns, positions and errors [m],
        (m, n, 2)) into the running values; chunks in order."""
        m = len(times)
        if m == 0:
            return
        idx = base + np.arange(m)
        for i_glob, key in self._err_idx.items():
            if base <= i_glob < base + m:
                e = err[i_glob - base]
                norm = np.hypot(e[:, 0], e[:, 1])
                self.err_at[key] = {vid: float(norm[i]) for i, vid in enumerate(self.ids)}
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
        if len(self.ids) >= 2:
            length, width = self.scenario.metrics.footprint_m
            g, t, i, j = _min_gap(np.ascontiguousarray(x, dtype=np.float64), float(length),
                                  float(width))
            if t >= 0 and g < self._gap[0]:
                self._gap = (g, base + t, i, j)
        self._sse += float(np.sum(np.sum(err ** 2, axis=-1)))
        self._sse_count += err.shape[0] * err.shape[1]

    def fold_events(self, k, i, j) -> None:
        """Fold triggers at steps ``k`` (ascending) of vehicles ``i``, axes ``j``."""
        k = np.asarray(k, dtype=np.int64)
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        _intervals(k, i * 2 + j, False, *(a.reshape(-1) for a in self._tr))
        # 'both': steps at which the vehicle updated (either axis), once per step
        _intervals(k, i, True, *self._up)

    # -- reading ---------------------------------------------------------------------

    def tracking_rms(self) -> float:
        """RMS over every recorded sample and vehicle of the position error's norm [m]."""
        return math.sqrt(self._sse / self._sse_count) if self._sse_count else math.nan

    def trigger_rows(self, steps: int, trigger_counts: np.ndarray) -> list[dict[str, Any]]:
        """triggers.csv: per vehicle and axis (x, y, both) samples, triggers, savings and
        intervals. ``rate_pct`` counts against the run's own control samples,
        ``rate_10ms_pct`` against 10 ms samples over the same time, as the paper does;
        axis ``both`` adds the two axes (the paper's Rate), its intervals are between steps
        at which either axis updated."""
        dt = self.dt
        samples_10ms = int(round(steps * dt / PAPER_SAMPLE_S))
        rows = []
        for vi, vid in enumerate(self.ids):
            for axis in ("x", "y", "both"):
                if axis == "both":
                    trig, mult = int(trigger_counts[vi].sum()), 2
                    first, last, mn, cnt = (a[vi] for a in self._up)
                else:
                    j = AXES.index(axis)
                    trig, mult = int(trigger_counts[vi, j]), 1
                    first, last, mn, cnt = (a[vi, j] for a in self._tr)
                gaps = cnt - 1
                rows.append({
                    "vehicle": vid, "axis": axis, "samples": steps * mult, "triggers": trig,
                    "rate_pct": rate(steps * mult, trig),
                    "rate_10ms_pct": rate(samples_10ms * mult, trig),
                    "min_interval_s": round(float(mn * dt), 9) if gaps > 0 else math.nan,
                    "mean_interval_s": (round(float((last - first) * dt / gaps), 9)
                                        if gaps > 0 else math.nan),
                })
        return rows

    def min_gap(self) -> dict[str, Any]:
        gap, t, i, j = self._gap
        has = len(self.ids) >= 2 and t >= 0
        return {
            "gap_m": gap if has else None,
            "pair": [self.ids[i], self.ids[j]] if has else None,
            "time_s": float(np.round(t * self.every * self.dt, 9)) if has else None,
            "overlap": bool(gap < 0) if has else False,
        }

    def settling(self) -> list[dict[str, Any]]:
        """Per formation phase, vehicle and axis: time from the phase start until |error|
        stays within ``metrics.settle_band_m`` for the rest of the phase (None: never)."""
        band = self.scenario.metrics.settle_band_m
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
    """Smallest footprint gap over the samples of ``x`` (m, n, 2), as :func:`footprint_gap`
    pair by pair: the first minimum in (sample, pair i < j) order. Vehicles are swept in
    order of x; a pair whose longitudinal gap alone exceeds the best gap so far cannot
    improve it. Returns (gap, sample, i, j); sample -1 if none."""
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
