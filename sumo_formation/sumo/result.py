"""A co-simulation's record: the controller's RunResult and SUMO's measurements as tables,
written as the run folder's CSV files and the ``sumo`` section of summary.json.

:func:`~sumo_formation.sumo.cosim.run_cosim` fills every table; a formation attached to
someone else's simulation (:func:`~sumo_formation.sumo.formations.runtime.attach`) has only what
the listener measured itself: SUMO's own outputs (flow, conflicts, collisions, traffic,
tripinfo) are ``None`` there, not written, and ``null`` in the summary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any
from pathlib import Path

import numpy as np
import pandas as pd

from ..fileio import atomic_write, jsonable, to_csv, versions, write_csv
from ..record.summary import head, write_summary
from ..record import RunResult
from ..scenario import Scenario
from .spacing import SpacingRecorder
from .tables import _r, class_trips, stop_and_go


@dataclass
class CoSimResult:
    """A co-simulation's record: the controller's RunResult and SUMO's measurements."""

    run: RunResult
    sumo_start_s: float
    spacing: "pd.DataFrame | SpacingRecorder"  # a streamed run's recorder (spacing.py)
    flow: pd.DataFrame | None  # None: not measured (a listener in a user's simulation)
    conflicts: pd.DataFrame | None
    collisions: pd.DataFrame | None
    traffic: pd.DataFrame | None
    tripinfo: pd.DataFrame | None
    insertion: dict
    sumo_dir: Path | None
    wall_time_s: float
    supervisor: pd.DataFrame | None = None
    leader: pd.DataFrame | None = None
    #: Wall times [s]: start to the formation's entry (inputs, SUMO start, warm-up), the
    #: SUMO steps with the formation, and the listener's share of those (the coupling).
    timing: dict | None = None
    #: The lane map of the scenario's lateral coordinates (sumo/lanes.py); None: identity.
    lane_mapping: dict | None = None
    #: summary.json's kind: "formation" (the package's run) or "attached" (a user's).
    kind: str = "formation"

    @property
    def status(self) -> str:
        """How the run ended (the controller record's status)."""
        return self.run.status

    def sumo_summary(self) -> dict:
        ids = set(self.run.ids)
        col = self.collisions
        sup = self.supervisor
        min_footprint_ttc = (self.spacing.min_ttc_s if isinstance(self.spacing, SpacingRecorder)
                             else _min_or_none(self.spacing.ttc_s))
        if self.tripinfo is None:  # only what the listener measured itself
            bg = ttc = None
        else:
            bg = self.tripinfo[~self.tripinfo.id.isin(ids)]
            done = bg[bg.finished]
            ttc = (self.conflicts.min_ttc_s if "min_ttc_s" in self.conflicts
                   else pd.Series(dtype=float))
        out = {
            "sumo_start_s": self.sumo_start_s,
            "insertion": self.insertion,
            "supervisor": None if sup is None else {
                "interventions": int(len(sup)),
                "lane_waits": int((sup.kind == "lane_wait").sum()),
                "lane_wait_s": float(sup[sup.kind == "lane_wait"].duration_s.sum()),
                "governed_s": float(sup[sup.kind == "govern"].duration_s.sum()),
                "final_lag_m": float(self.leader.lag_m.iloc[-1]) if len(self.leader) else 0.0,
                "switch": self.switch_completion(),
            },
            "collisions": None if col is None else collision_summary(col, ids),
            "conflicts": {"total": None if ttc is None else int(len(self.conflicts)),
                          "min_ttc_s": float(ttc.min()) if ttc is not None and
                          ttc.notna().any() else None,
                          "min_footprint_ttc_s": min_footprint_ttc},
            "background": None if bg is None else {
                "vehicles": int(len(bg)),
                "finished": int(len(done)),
                "unfinished": int(len(bg) - len(done)),
                # of the finished trips: a trip still driving has lost time so far only
                "mean_time_loss_s": float(done.time_loss_s.mean()) if len(done) else None,
                "total_time_loss_s": float(bg.time_loss_s.sum()) if len(bg) else 0.0,
                "mean_speed_mps": float((bg.route_length_m / bg.duration_s).replace(
                    [np.inf, -np.inf], np.nan).mean()) if len(bg) else None,
            },
        }
        if self.lane_mapping is not None:
            out["lane_mapping"] = self.lane_mapping
        return out

    def switch_completion(self, band_m: float | None = None, chunk_rows: int = 200_000
                          ) -> list[dict]:
        """Per formation phase: the time after its start from which every vehicle stays
        within ``band_m`` of its nominal slot behind the governed leader (None: never).

        Over the recorded samples in order, in chunks (a streamed record is read back
        from vehicles.csv a chunk at a time)."""
        run, sc = self.run, self.run.scenario
        band = sc.metrics.settle_band_m if band_m is None else band_m
        lead = self.leader
        if lead is None or not len(lead):
            return []
        from ..leader import Leader

        leader = Leader.from_scenario(sc)
        lead_t, lead_lag = lead.time_s.to_numpy(), lead.lag_m.to_numpy()
        starts = [f.t_s for f in sc.formation]
        out = [{"phase_start_s": t0, "band_m": band, "completed_after_s": None}
               for t0 in starts]
        seen = [False] * len(starts)
        pending = [False] * len(starts)  # the last sample seen was outside the band
        never = [True] * len(starts)  # no sample outside the band yet
        for times, x in run.sample_chunks(chunk_rows):
            lag = np.interp(times, lead_t, lead_lag)
            for p, t0 in enumerate(starts):
                t1 = starts[p + 1] if p + 1 < len(starts) else np.inf
                sel = np.flatnonzero((times >= t0) & (times < t1))
                if sel.size == 0:
                    continue
                seen[p] = True
                pos = leader.block(times[sel])[0]  # (k, 2): Leader.at's bits, at once
                pos[:, 0] -= lag[sel]
                slot = pos[:, None, :] + np.array(sc.formation[p].offsets_m)[None]
                err = np.abs(x[sel] - slot).max(axis=(1, 2))
                bad = np.flatnonzero(err > band)
                if bad.size:
                    never[p] = False
                    if bad[-1] < sel.size - 1:  # back inside within this chunk
                        out[p]["completed_after_s"] = round(float(times[sel][bad[-1] + 1] - t0), 9)
                        pending[p] = False
                    else:
                        out[p]["completed_after_s"] = None
                        pending[p] = True
                elif pending[p]:  # the first sample of this chunk is back inside
                    out[p]["completed_after_s"] = round(float(times[sel][0] - t0), 9)
                    pending[p] = False
        for p in range(len(starts)):
            if seen[p] and never[p]:
                out[p]["completed_after_s"] = 0.0
        return out

    def write(self, out_dir: str | Path) -> Path:
        out = self.run.write_tables(out_dir)
        frames = [("flow", self.flow), ("conflicts", self.conflicts),
                  ("collisions", self.collisions), ("traffic", self.traffic)]
        if isinstance(self.spacing, SpacingRecorder):  # streamed: moved into place
            self.spacing.finish(out / "spacing.csv")
        else:
            frames.insert(0, ("spacing", self.spacing))
        if self.supervisor is not None:
            frames += [("supervisor", self.supervisor), ("leader", self.leader)]
        for name, frame in frames:
            if frame is None:  # not measured here
                continue
            atomic_write(out / f"{name}.csv", lambda f, fr=frame: to_csv(fr, f))
        summary = self.run.summary(self.kind)
        summary["wall_time_s"] = round(self.wall_time_s, 3)
        summary["sumo"] = self.sumo_summary()
        summary["timing"] = self.timing
        write_summary(out, summary)
        return out


@dataclass
class TrafficRun:
    """What :func:`~.cosim.run_cosim` returns for formations in the demand: the tables and the summary, written by
    :meth:`write`."""

    sc: Scenario
    status: str
    message: str
    formations: pd.DataFrame
    vehicles: pd.DataFrame
    triggers: pd.DataFrame
    trips: pd.DataFrame
    flow: pd.DataFrame
    traffic: pd.DataFrame
    collisions: pd.DataFrame
    sumo_dir: Path
    wall_time_s: float
    timing: dict
    sumo_time_s: float
    sumo_start_s: float = 0.0  # SUMO's time at the formations' t = 0 [s]
    steps: int = 0  # control steps the formations' clock ran
    # vehicle-steps at which the plant held a member at standstill (plant.advance)
    standstill_steps: int = 0
    channel: Any = None  # the slots' V2X channel (sumo_formation/channel), or None
    vehicle_stream: Any = None  # vehicles.csv streamed (formations.books.VehicleStream)

    def summary(self) -> dict:
        fm, trips = self.formations, self.trips
        entered = fm[fm.status != "not entered"]
        done = fm[fm.status == "left"]
        per_class = class_trips(trips)
        form_ids = {f"F{k}.{m}" for k in range(len(fm)) for m in range(int(fm.vehicles.max())
                                                                          if len(fm) else 0)}
        comfort = {}
        for key in ("rms_jerk_mps3", "peak_jerk_mps3", "peak_lateral_speed_mps",
                    "peak_heading_deg", "switches_per_s"):
            vals = entered[key].dropna()
            comfort[key] = {"mean": _r(vals.mean()), "max": _r(vals.max())} if len(vals) else None
        return {
            **head("formations"), "status": self.status, "message": self.message,
            "steps": self.steps, "simulated_time_s": round(self.steps * self.sc.dt_s, 9),
            "wall_time_s": round(self.wall_time_s, 3), "timing": self.timing, "metrics": {},
            "sumo": {"sumo_start_s": self.sumo_start_s, "end_time_s": self.sumo_time_s,
                     "collisions": collision_summary(self.collisions, form_ids),
                     "sumo_dir": "sumo"},
            "formations": {"control": self.sc.formations.control,
                           "due": int(len(fm)), "entered": int(len(entered)),
                           "completed": int(len(done)),
                           "mean_insert_wait_s": _r(entered.insert_wait_s.mean()),
                           "mean_travel_time_s": _r(done.travel_time_s.mean()),
                           "mean_speed_mps": _r(done.mean_speed_mps.mean()),
                           "lane_changes": int(entered.lane_changes.sum()),
                           "lane_change_waits": int(entered.lane_change_waits.sum()),
                           "governed_s": _r(entered.governed_s.sum()),
                           "min_gap_m": _r(entered.min_gap_m.min()),
                           "standstill_s": round(self.standstill_steps * self.sc.dt_s, 9)},
            "comfort": comfort, "classes": per_class,
            "stop_and_go": stop_and_go(self.flow),
            **({"channel": jsonable(self.channel.summary(self.steps))}
               if self.channel is not None else {}),
            "versions": versions(), "scenario": self.sc.to_dict()}

    def write(self, out: str | Path) -> Path:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if self.vehicle_stream is not None:  # streamed as it came: moved into place
            self.vehicle_stream.finish(out / "vehicles.csv")
        for name, frame in (("formations.csv", self.formations),
                            *((("vehicles.csv", self.vehicles),) if self.vehicles is not None
                              else ()), ("triggers.csv", self.triggers),
                            ("trips.csv", self.trips), ("flow.csv", self.flow),
                            ("traffic.csv", self.traffic), ("collisions.csv", self.collisions)):
            write_csv(out / name, frame)
        if self.channel is not None:
            self.channel.write(out, self.steps)
        write_summary(out, self.summary())
        return out


#: The collisions summary.json lists (its count is kept in full).
MAX_COLLISIONS_LISTED = 200


def collision_summary(col: pd.DataFrame, formation_ids: set) -> dict:
    """summary.json's ``sumo.collisions``, in every kind of run: SUMO's collisions in
    total, those with a formation vehicle as collider or victim, and the first
    :data:`MAX_COLLISIONS_LISTED` of them."""
    involving = (int((col.collider.isin(formation_ids) | col.victim.isin(formation_ids)).sum())
                 if len(col) else 0)
    return {"total": int(len(col)), "involving_formation": involving,
            "list": [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                      for k, v in r.items()}
                     for r in col.to_dict("records")[:MAX_COLLISIONS_LISTED]]}


def _min_or_none(series: pd.Series) -> float | None:
    series = series.dropna()
    return float(series.min()) if len(series) else None
