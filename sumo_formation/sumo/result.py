"""A co-simulation's record: the controller's RunResult and SUMO's measurements as tables,
written as the run folder's CSV files and the ``sumo`` section of summary.json.

:func:`~sumo_formation.sumo.cosim.run_cosim` fills every table; a formation attached to
someone else's simulation (:func:`~sumo_formation.sumo.listener.attach`) has only what
the listener measured itself: SUMO's own outputs (flow, conflicts, collisions, traffic,
tripinfo) are ``None`` there, not written, and ``null`` in the summary.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..fileio import atomic_write, to_csv
from ..record import RunResult
from .spacing import SpacingRecorder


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
            "collisions": None if col is None else {
                "total": int(len(col)),
                "involving_formation": int((col.collider.isin(ids) | col.victim.isin(ids)).sum())
                if len(col) else 0,
                "list": [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                          for k, v in r.items()} for r in col.to_dict("records")[:200]],
            },
            "conflicts": {"total": None if ttc is None else int(len(self.conflicts)),
                          "min_ttc_s": float(ttc.min()) if ttc is not None and
                          ttc.notna().any() else None,
                          "min_footprint_ttc_s": min_footprint_ttc},
            "background": None if bg is None else {
                "vehicles": int(len(bg)),
                "finished": int(bg.finished.sum()) if len(bg) else 0,
                "mean_time_loss_s": float(bg.time_loss_s.mean()) if len(bg) else None,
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
        out = self.run.write(out_dir)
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
        summary = json.loads((out / "summary.json").read_text())
        summary["sumo"] = self.sumo_summary()
        summary["wall_time_s"] = round(self.wall_time_s, 3)
        summary["timing"] = self.timing
        atomic_write(out / "summary.json",
                     lambda f: f.write(json.dumps(summary, indent=2, allow_nan=False,
                                                  default=_json_default) + "\n"))
        return out


def _min_or_none(series: pd.Series) -> float | None:
    series = series.dropna()
    return float(series.min()) if len(series) else None


def _json_default(obj):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return None if math.isnan(obj) else float(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")
