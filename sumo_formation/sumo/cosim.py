"""Run a co-simulation scenario: SUMO with background traffic, the formation attached as a
step listener, and SUMO's own measurements turned into CSV files.

Sequence: write the route and detector files into ``OUT/sumo/``; start SUMO; run the
warm-up (background traffic only) for ``sumo.warmup_s``; attach the formation (the
insertion policy clears its footprints); step until the scenario ends; close SUMO, which
flushes its outputs; parse them. Every CSV's ``time_s`` counts from the formation's start
(the paper's t); ``sumo_time_s`` is SUMO's clock.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from ..fileio import atomic_write
from ..record import RunResult
from ..scenario import Scenario
from . import detectors as det
from . import traffic as trf
from . import SumoError
from .session import SumoOptions, SumoSession, stderr_to_file
from .spacing import SpacingRecorder

ROUTES_FILE, DETECTORS_FILE = "routes.rou.xml", "detectors.add.xml"
FLOW_COLUMNS = ("time_s", "sumo_time_s", "station", "station_m", "lane", "begin_s", "end_s",
                "flow_vph", "speed_mps", "occupancy_pct")
TRAFFIC_COLUMNS = ("time_s", "sumo_time_s", "edge", "begin_s", "end_s", "speed_mps",
                   "density_vehpkm", "occupancy_pct", "time_loss_s", "entered", "left",
                   "sampled_s")


@dataclass
class CoSimResult:
    """A co-simulation's record: the controller's RunResult and SUMO's measurements."""

    run: RunResult
    sumo_start_s: float
    spacing: "pd.DataFrame | SpacingRecorder"  # a streamed run's recorder (spacing.py)
    flow: pd.DataFrame
    conflicts: pd.DataFrame
    collisions: pd.DataFrame
    traffic: pd.DataFrame
    tripinfo: pd.DataFrame
    insertion: dict
    sumo_dir: Path
    wall_time_s: float
    supervisor: pd.DataFrame | None = None
    leader: pd.DataFrame | None = None
    #: Wall times [s]: start to the formation's entry (inputs, SUMO start, warm-up), the
    #: SUMO steps with the formation, and the listener's share of those (the coupling).
    timing: dict | None = None

    def sumo_summary(self) -> dict:
        ids = set(self.run.ids)
        col = self.collisions
        bg = self.tripinfo[~self.tripinfo.id.isin(ids)]
        ttc = self.conflicts.min_ttc_s if "min_ttc_s" in self.conflicts else pd.Series(dtype=float)
        sup = self.supervisor
        return {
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
            "collisions": {
                "total": int(len(col)),
                "involving_formation": int((col.collider.isin(ids) | col.victim.isin(ids)).sum())
                if len(col) else 0,
                "list": [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                          for k, v in r.items()} for r in col.to_dict("records")[:200]],
            },
            "conflicts": {"total": int(len(self.conflicts)),
                          "min_ttc_s": float(ttc.min()) if ttc.notna().any() else None,
                          "min_footprint_ttc_s": (self.spacing.min_ttc_s
                                                  if isinstance(self.spacing, SpacingRecorder)
                                                  else _min_or_none(self.spacing.ttc_s))},
            "background": {
                "vehicles": int(len(bg)),
                "finished": int(bg.finished.sum()) if len(bg) else 0,
                "mean_time_loss_s": float(bg.time_loss_s.mean()) if len(bg) else None,
                "total_time_loss_s": float(bg.time_loss_s.sum()) if len(bg) else 0.0,
                "mean_speed_mps": float((bg.route_length_m / bg.duration_s).replace(
                    [np.inf, -np.inf], np.nan).mean()) if len(bg) else None,
            },
        }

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
                pos = np.array([leader.at(t)[0] for t in times[sel]])  # (k, 2)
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
            atomic_write(out / f"{name}.csv", lambda f, fr=frame: fr.to_csv(f, index=False))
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


def sumo_options(sc: Scenario) -> SumoOptions:
    """SUMO settings of a scenario."""
    su = sc.sumo
    return SumoOptions(
        step_length_s=su.step_length_s, seed=sc.seed,
        lateral_resolution_m=su.lateral_resolution_m or None,
        collision_action=su.collision_action,
        collision_check_junctions=su.collision_check_junctions,
        time_to_teleport_s=su.time_to_teleport_s, output_precision=su.output_precision,
        ssm_ttc_s=su.ssm_ttc_s, ssm_drac_mps2=su.ssm_drac_mps2, ssm_pet_s=su.ssm_pet_s,
        extra_args=su.extra_args)


def write_inputs(sc: Scenario, sumo_dir: Path) -> tuple[Path, Path, pd.DataFrame]:
    """The route file (background flows, formation vType and route) and the detector
    file (E1 loops on every lane at each station, edge data) for a scenario."""
    tr, road = sc.traffic, sc.road
    n_lanes = len(det.read_route_lanes(road.network, road.route[:1]))
    flows: tuple = ()
    if tr.enabled:
        kw = {"depart_speed": tr.depart_speed}
        flows = (trf.per_lane_flows(list(tr.lane_demand_vph), **kw) if tr.lane_demand_vph
                 else trf.per_lane_flows(tr.demand_vph / n_lanes, n_lanes, **kw))
    vtypes = trf.default_background_vtypes(tr.car_share, tr.car_following,
                                           tr.lane_change or None, tr.min_gap_lat_m)
    end = sc.sumo.warmup_s + sc.duration_s + 10 * sc.sumo.step_length_s
    routes = trf.write_routes(sumo_dir / ROUTES_FILE, road.route, flows, vtypes, begin_s=0.0,
                              end_s=end)
    layout = det.write_detectors(sumo_dir / DETECTORS_FILE, road.network, road.route,
                                 sc.detectors.stations_m, sumo_dir, sc.detectors.period_s)
    return routes, sumo_dir / DETECTORS_FILE, layout


def run_cosim(sc: Scenario, out_dir: str | Path, *, gui: bool = False,
              progress: Callable[[float], None] | None = None) -> CoSimResult:
    """Run a co-simulation scenario headless (or in sumo-gui) and collect its outputs.

    Parameters
    ----------
    sc : Scenario
        With ``[road]``.
    out_dir : path
        SUMO's raw outputs go to ``out_dir/sumo/``.
    gui : bool
        Run in sumo-gui through traci (the same code path).
    progress : callable, optional
        Called with the fraction done.
    """
    from . import lanes
    from .listener import FormationListener
    from .road import RoadFrame

    start = time.perf_counter()
    road = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                              sc.road.start_m)
    # on the road or refused, before SUMO starts (the listener maps the scenario again:
    # a no-op on a mapped one)
    lanes.check_on_road(lanes.to_network(sc, road), road)
    sumo_dir = Path(out_dir) / "sumo"
    sumo_dir.mkdir(parents=True, exist_ok=True)
    routes, adds, layout = write_inputs(sc, sumo_dir)
    options = sumo_options(sc)
    n_warm = int(round(sc.sumo.warmup_s / sc.sumo.step_length_s))
    n_run = int(round(sc.duration_s / sc.sumo.step_length_s)) + 1
    total = n_warm + n_run
    # SUMO's warnings go to sumo/sumo.log (and, with libsumo, its console to
    # sumo/console.log) rather than over the terminal
    quiet = contextlib.nullcontext() if gui else stderr_to_file(sumo_dir / "console.log")
    listener = None
    t_run = None  # when the formation's SUMO steps began
    status, message = "finished", ""
    with quiet, SumoSession(sc.road.network, [routes], [adds], options, sumo_dir, gui=gui) as sess:
        try:
            for k in range(n_warm):
                sess.step()
                if progress is not None and k % 50 == 0:
                    progress(k / total)
            # a long run streams its record into out_dir as it goes (simulation.stream)
            listener = FormationListener(sc, sess.conn, road,
                                         stream_to=Path(out_dir) if sc.streams else None)
            listener.attach()
            sess.conn.addStepListener(listener)
            t_run = time.perf_counter()
            for k in range(n_run):
                sess.step()
                if progress is not None and k % 20 == 0:
                    progress((n_warm + k) / total)
        except KeyboardInterrupt:
            if listener is None:
                raise
            status = "interrupted"
            message = f"interrupted at t = {listener.sim.k * sc.dt_s:.3f} s"
        except SumoError as exc:
            if listener is None:  # before the formation entered: nothing of it to keep
                raise
            status = "failed"
            message = f"{exc} (at t = {listener.sim.k * sc.dt_s:.3f} s)"
        finally:
            t_end = time.perf_counter()
            if listener is not None:
                t_run = t_end if t_run is None else t_run
                timing = {"warmup_s": round(t_run - start, 3),
                          "formation_steps_s": round(t_end - t_run, 3),
                          "listener_s": round(listener.wall_s, 3)}
            if listener is not None and listener.registered:
                listener.active = False  # libsumo's step listeners are process-global
                with contextlib.suppress(Exception):
                    sess.conn.removeStepListener(listener.getID())
        if status == "finished" and listener.sim.status != "finished":  # pragma: no cover
            status, message = "failed", "the formation did not finish in the scheduled steps"
    if status != "finished":
        listener.sim.status = status
        listener.sim.result.message = message
        listener.sim.result.finalize(status, listener.sim.k, time.perf_counter() - start)
    t0 = listener.sumo_start_s
    return CoSimResult(
        run=listener.sim.result, sumo_start_s=t0,
        spacing=listener._spacing if sc.streams else listener.spacing(),
        flow=flow_table(sumo_dir, layout, t0), conflicts=shifted(det.read_ssm(
            sess.outputs["ssm"], missing_ok=True), t0, ("begin_s", "end_s", "min_ttc_time_s",
                                                        "max_drac_time_s", "pet_time_s")),
        collisions=shifted(det.read_collisions(sess.outputs["collisions"]), t0, ("time_s",)),
        traffic=traffic_table(sumo_dir, t0), tripinfo=det.read_tripinfo(sess.outputs["tripinfo"]),
        insertion=listener.insertion.to_dict(), sumo_dir=sumo_dir,
        wall_time_s=time.perf_counter() - start, timing=timing,
        supervisor=None if listener.supervisor is None else
        listener.supervisor.interventions(sc.duration_s, t0),
        leader=None if listener.supervisor is None else listener.supervisor.leader_frame(t0))


def shifted(frame: pd.DataFrame, t0: float, cols: tuple[str, ...]) -> pd.DataFrame:
    """Add ``time_s`` (from the formation start) and ``sumo_time_s`` as first columns; the
    other time columns are moved to the formation's clock too."""
    frame = frame.copy()
    first = cols[0]
    sumo_t = frame[first].astype(float) if len(frame) else pd.Series(dtype=float)
    for c in cols:
        if c in frame:
            frame[c] = (frame[c].astype(float) - t0).round(9)
    frame.insert(0, "sumo_time_s", sumo_t.to_numpy())
    if "time_s" in frame.columns:
        frame = frame.drop(columns=["time_s"])
    frame.insert(0, "time_s", (sumo_t - t0).round(9).to_numpy())
    return frame


def flow_table(sumo_dir: Path, layout: pd.DataFrame, t0: float) -> pd.DataFrame:
    e1 = det.read_e1(sumo_dir / det.E1_FILE)
    pos = dict(zip(layout.station, layout.station_m)) if "station_m" in layout else {}
    out = pd.DataFrame({
        "time_s": (e1.begin_s - t0).round(9), "sumo_time_s": e1.begin_s,
        "station": e1.station, "station_m": e1.station.map(pos) if pos else np.nan,
        "lane": e1.lane, "begin_s": (e1.begin_s - t0).round(9),
        "end_s": (e1.end_s - t0).round(9), "flow_vph": e1.flow_vph,
        "speed_mps": e1.speed_mps, "occupancy_pct": e1.occupancy_pct})
    return out[list(FLOW_COLUMNS)]


def traffic_table(sumo_dir: Path, t0: float) -> pd.DataFrame:
    ed = det.read_edgedata(sumo_dir / det.EDGEDATA_FILE)
    get = lambda c: ed[c] if c in ed else np.nan  # noqa: E731
    out = pd.DataFrame({
        "time_s": (ed.begin_s - t0).round(9), "sumo_time_s": ed.begin_s, "edge": get("edge"),
        "begin_s": (ed.begin_s - t0).round(9), "end_s": (ed.end_s - t0).round(9),
        "speed_mps": get("speed_mps"), "density_vehpkm": get("density_vpkm"),
        "occupancy_pct": get("occupancy_pct"), "time_loss_s": get("time_loss_s"),
        "entered": get("entered"), "left": get("left"), "sampled_s": get("sampled_seconds")})
    return out[list(TRAFFIC_COLUMNS)]
