"""The books of a run's formations as tables: formations.csv (one row per formation),
vehicles.csv (the members' recorded samples) and triggers.csv (per member and axis), each
of a :class:`~.demand.Demand` after its run; :class:`VehicleStream`, vehicles.csv written
as it comes (``simulation.stream = true``)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ...fileio import UMASK, csv_text

from .plan import FORMATION_COLUMNS, TRIGGER_COLUMNS, VEHICLE_COLUMNS


def formations_table(demand) -> pd.DataFrame:
    rows = []
    for f in demand.formations:
        left = f.left_s if f.status == "left" else math.nan
        travel = left - f.entered_s if f.status == "left" else math.nan
        drive_s = f.steps_driven * demand.step_s
        rms = (math.sqrt(float(f.jerk_sq.sum()) / (demand.size * max(f.jerk_n - 1, 1)))
               if f.jerk_sq is not None and f.jerk_n > 1 else math.nan)
        rows.append({
            "formation": f.id, "vehicles": demand.size, "origin": f.origin,
            "due_s": f.due_s, "entered_s": f.entered_s,
            "insert_wait_s": f.entered_s - f.due_s,
            "formed_s": f.formed_s if not f.formed_s > left else math.nan,
            "left_s": left, "status": f.status, "travel_time_s": travel,
            "distance_m": f.distance_m if not demand.native else math.nan,
            "mean_speed_mps": f.distance_m / drive_s if drive_s and not demand.native
            else math.nan,
            "time_loss_s": f.time_loss_s if not demand.native else math.nan,
            "triggers": f.triggers if not demand.native else math.nan,
            "rate_10ms_pct": (100.0 * (1.0 - f.triggers / (2 * demand.size * drive_s / 0.01))
                              if drive_s and not demand.native else math.nan),
            "lane_changes": f.lane_changes, "lane_change_waits": f.waits,
            "lane_change_paused_s": round(f.paused_steps * demand.step_s, 9),
            "governed_s": round(f.governed_steps * demand.step_s, 9),
            "rms_jerk_mps3": rms,
            "peak_jerk_mps3": f.peak_jerk if f.jerk_n > 1 else math.nan,
            "peak_lateral_speed_mps": f.peak_lat if f.steps_driven else math.nan,
            "peak_heading_deg": f.peak_heading if f.steps_driven else math.nan,
            "switches_per_s": (f.triggers / (demand.size * drive_s) if drive_s
                               and not demand.native else math.nan),
            "min_gap_m": f.min_gap if math.isfinite(f.min_gap) else math.nan,
            "held_s": round(f.intrusions * demand.step_s, 9)})
    return pd.DataFrame(rows, columns=list(FORMATION_COLUMNS))

def vehicles_table(demand) -> pd.DataFrame | None:
    """vehicles.csv of a demand's run (None when it streamed them: VehicleStream)."""
    if demand.stream is not None:
        return None
    return vehicle_frame(demand.rows)


def vehicle_frame(rows: list) -> pd.DataFrame:
    """vehicles.csv's rows of recorded samples (Demand._record's tuples) as its table."""
    if not rows:
        return pd.DataFrame(columns=list(VEHICLE_COLUMNS))
    parts = []
    for t, fid, ids, x, v, ref, u, X, Y, ang, lanes in rows:
        n = len(ids)
        parts.append(np.column_stack([np.full(n, t), x, v, ref, u, X, Y, ang, lanes]))
    arr = np.concatenate(parts)
    meta_f = [fid for t, fid, ids, *_ in rows for _ in ids]
    meta_v = [vid for t, fid, ids, *_ in rows for vid in ids]
    df = pd.DataFrame(arr, columns=["time_s", "x_m", "y_m", "vx_mps", "vy_mps", "ref_x_m",
                                    "ref_y_m", "ux_mps2", "uy_mps2", "X_m", "Y_m",
                                    "angle_deg", "lane"])
    df.insert(1, "formation", meta_f)
    df.insert(2, "vehicle", meta_v)
    df["lane"] = df["lane"].astype(int)
    df["time_s"] = df["time_s"].round(9)
    return df[list(VEHICLE_COLUMNS)]


class VehicleStream:
    """vehicles.csv of a demand's run written as its samples come (``simulation.stream =
    true``: memory flat, and a run whose process dies keeps its record): into
    ``.vehicles.csv.part`` in the run folder, a block of rows at every FLUSH_SAMPLES
    samples, each block formatted as the whole table is (the same bytes), renamed into
    place by :meth:`finish`; a run that died keeps it up to its last complete line
    (cli/guard.keep_streamed)."""

    #: Formation samples (one formation at one time) per block written and flushed.
    FLUSH_SAMPLES = 200

    def __init__(self, out: str | Path):
        self.part = Path(out) / ".vehicles.csv.part"
        self.f = open(self.part, "w", encoding="utf-8", newline="")
        self.f.write(",".join(VEHICLE_COLUMNS) + "\n")
        self.f.flush()
        self.pending: list = []
        self.samples = 0

    def add(self, row: tuple) -> None:
        self.pending.append(row)
        self.samples += 1
        if len(self.pending) >= self.FLUSH_SAMPLES:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.f.write(csv_text(vehicle_frame(self.pending), header=False))
            self.pending = []
        self.f.flush()

    def finish(self, path: str | Path) -> None:
        """The last rows written, the file closed and renamed to ``path``."""
        self.flush()
        self.f.close()
        os.chmod(self.part, 0o666 & ~UMASK)
        os.replace(self.part, path)


def triggers_table(demand) -> pd.DataFrame:
    """Per formation vehicle and axis (and ``both``): its triggers over its time under
    control, and the paper's Rate against 10 ms samples of that time."""
    rows = []
    for f in demand.formations:
        if f.counts is None:
            continue
        driven = round(f.steps_driven * demand.step_s, 9)
        n10 = driven / 0.01
        for m, vid in enumerate(f.ids):
            per = {"x": int(f.counts[m, 0]), "y": int(f.counts[m, 1])}
            per["both"] = per["x"] + per["y"]
            for axis, n in per.items():
                samples = n10 * (2 if axis == "both" else 1)
                rows.append({"formation": f.id, "vehicle": vid, "axis": axis, "triggers": n,
                             "driven_s": driven,
                             "rate_10ms_pct": 100.0 * (1.0 - n / samples) if samples
                             else math.nan})
    return pd.DataFrame(rows, columns=list(TRIGGER_COLUMNS))
