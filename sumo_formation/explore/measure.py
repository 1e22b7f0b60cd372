"""What one candidate is measured by: a standalone run on the compiled kernel and one flat
row of numbers (:func:`run_candidate`, :func:`measure`).

Every measure is taken from the run's record (:class:`~sumo_formation.record.RunResult`,
held in memory: samples every ``simulation.record_interval_s``) and its running metrics,
so that a candidate's numbers are those ``sumo-formation run`` reports for the same
scenario. "After settling" means the samples at ``t >= settle_s``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

#: The columns of candidates.csv beside the swept keys and the per-vehicle ones, with
#: their meaning (the report lists them).
COLUMNS_DOC = {
    "savings_min_pct": "lowest Rate (10 ms basis, both axes) over the vehicles [%]",
    "rate_margin_pct": "lowest Rate (10 ms, both axes) minus the [reference] figure of that "
                       "vehicle [percentage points]",
    "err_max_m": "largest position error norm at the scenario's error times [m]",
    "err_rms_settled_m": "RMS of the position error norm after settling [m]",
    "jerk_rms_mps3": "RMS jerk of the applied input after settling (finite differences of the "
                     "recorded samples, every vehicle and axis) [m/s^3]",
    "jerk_peak_mps3": "largest abs jerk of the applied input after settling [m/s^3]",
    "switches_per_s": "changes of the held command per second per vehicle and axis after "
                      "settling (triggers) [1/s]",
    "reversals_per_s": "sign reversals of the applied input per second per vehicle and axis "
                       "after settling [1/s]",
    "peak_applied_mps2": "largest abs applied input (every step) [m/s^2]",
    "peak_law_mps2": "largest abs law before saturation (every step) [m/s^2]",
    "barrier_steps": "control steps with abs z2 >= sigma2",
    "peak_lat_speed_mps": "largest abs lateral speed [m/s]",
    "peak_heading_deg": "largest abs heading atan2(vy, vx) [deg]",
    "min_speed_x_mps": "lowest longitudinal speed of any vehicle [m/s]",
    "max_speed_x_mps": "highest longitudinal speed of any vehicle [m/s]",
    "min_gap_m": "smallest footprint gap (< 0: overlap) [m]",
    "settle_x_s": "longest time to settle longitudinally within the band, over the phases and "
                  "vehicles (NaN: some never settles) [s]",
    "settle_y_s": "the same, laterally [s]",
    "wall_time_s": "the candidate's run and measures [s]",
}

#: The objectives of the Pareto front: (column, 'max' or 'min').
OBJECTIVES = (("savings_min_pct", "max"), ("err_max_m", "min"), ("jerk_rms_mps3", "min"))


def run_candidate(scenario_path: str, overrides: list[str], settle_s: float,
                  reference: dict[str, float] | None = None) -> dict[str, Any]:
    """Load the scenario with ``overrides``, run it standalone on the compiled kernel
    (in memory) and measure it (:func:`measure`)."""
    from ..scenario import load
    from ..simulation import Simulation

    start = time.perf_counter()
    sc = load(scenario_path, [*overrides, "simulation.stream=false"])
    sim = Simulation(sc, backend="numba")
    res = sim.run()
    row = measure(res, settle_s, reference)
    row["status"] = res.status
    row["error"] = res.message if res.status != "finished" else ""
    row["wall_time_s"] = round(time.perf_counter() - start, 4)
    return row


def measure(res, settle_s: float, reference: dict[str, float] | None = None) -> dict[str, Any]:
    """One flat row of a finished (or failed) in-memory run's measures (COLUMNS_DOC and,
    per vehicle, ``rate_pct_<id>_<axis>``, ``rate_10ms_pct_<id>_<axis>``, and per error
    time ``err_<t>_max_m``)."""
    row: dict[str, Any] = {}
    m = res.metrics()
    table = res.trigger_table()
    for r in table.itertuples():
        row[f"rate_pct_{r.vehicle}_{r.axis}"] = float(r.rate_pct)
        row[f"rate_10ms_pct_{r.vehicle}_{r.axis}"] = float(r.rate_10ms_pct)
    both = table[table.axis == "both"]
    rates = dict(zip(both.vehicle, both.rate_10ms_pct.astype(float)))
    row["savings_min_pct"] = min(rates.values()) if rates else math.nan
    if reference:
        row["rate_margin_pct"] = min(rates[v] - ref for v, ref in reference.items()
                                     if v in rates)
    errs = m.get("position_error_norm_m", {})
    for t, per in errs.items():
        row[f"err_{t}_max_m"] = max(per.values())
    row["err_max_m"] = max((max(per.values()) for per in errs.values()), default=math.nan)

    times = np.asarray(res.times)
    n_rec = res.n_recorded
    times = times[:n_rec]
    a = np.asarray(res.a)[:n_rec]
    v = np.asarray(res.v)[:n_rec]
    err = np.asarray(res.err)[:n_rec]
    after = times >= settle_s - 1e-9
    if after.sum() >= 2:
        norm = np.hypot(err[after, :, 0], err[after, :, 1])
        row["err_rms_settled_m"] = float(np.sqrt(np.mean(norm ** 2)))
        dt = float(np.diff(times[after]).mean())
        jerk = np.diff(a[after], axis=0) / dt
        row["jerk_rms_mps3"] = float(np.sqrt(np.mean(jerk ** 2)))
        row["jerk_peak_mps3"] = float(np.abs(jerk).max())
        span = float(times[after][-1] - times[after][0])
        sign = np.sign(a[after])
        flips = (sign[1:] * sign[:-1]) < 0
        row["reversals_per_s"] = float(flips.sum() / span / (a.shape[1] * 2))
        ev = res.events()
        k_after = int((ev.time_s >= settle_s - 1e-9).sum()) if len(ev) else 0
        row["switches_per_s"] = float(k_after / span / (a.shape[1] * 2))
    else:
        for col in ("err_rms_settled_m", "jerk_rms_mps3", "jerk_peak_mps3",
                    "reversals_per_s", "switches_per_s"):
            row[col] = math.nan
    row["peak_applied_mps2"] = float(res.max_abs_a.max())
    row["peak_law_mps2"] = float(res.max_abs_w.max())
    row["barrier_steps"] = int(res.barrier_counts.sum())
    row["peak_lat_speed_mps"] = float(np.abs(v[:, :, 1]).max()) if n_rec else math.nan
    row["peak_heading_deg"] = (float(np.degrees(np.abs(np.arctan2(v[:, :, 1], v[:, :, 0]))).max())
                               if n_rec else math.nan)
    row["min_speed_x_mps"] = float(v[:, :, 0].min()) if n_rec else math.nan
    row["max_speed_x_mps"] = float(v[:, :, 0].max()) if n_rec else math.nan
    gap = m.get("min_footprint_gap_m", {}).get("gap_m")
    row["min_gap_m"] = math.nan if gap is None else float(gap)
    for axis in ("x", "y"):
        worst = 0.0
        for phase in m.get("settling_time_s", []):
            for per in phase["vehicles"].values():
                t = per[axis]
                worst = math.nan if t is None or math.isnan(worst) else max(worst, t)
        row[f"settle_{axis}_s"] = worst
    return row


def run_batch(scenario_path: str, batch: list[dict], settle_s: float,
              reference: dict[str, float] | None = None) -> list[dict]:
    """Run a batch of candidates (``{"id", "overrides", ...}`` each) in this process, one
    after the other on the compiled kernel; a candidate that raises is recorded failed.
    The task of a local worker process or of a Dask worker."""
    out = []
    for cand in batch:
        try:
            row = run_candidate(scenario_path, cand["overrides"], settle_s, reference)
        except Exception as exc:  # recorded; the batch goes on
            row = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"[:500]}
        out.append({**cand, **row})
    return out
