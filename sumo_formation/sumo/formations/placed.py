"""One formation on a route, driven by the controller inside a running SUMO simulation:
the paper's formation (its polynomial leader, its switches, the supervisor's governed
leader and lane waits), inserted at once (:meth:`PlacedFormation.enter`).

After every SUMO step (:meth:`PlacedFormation.step`, called by the runtime's step
listener, runtime.py) it reads what SUMO made of the last step (the formation vehicles
and everything around them, through subscriptions, one call each), advances the plant and
the controller by ``step_length / dt`` control steps, and places every formation vehicle
for the coming step through the actuator. It works the same on libsumo and on traci
(``conn`` is either module, or a traci connection); every write to SUMO goes through the
actuator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from traci import constants as tc

from ... import controller as ctl
from ...scenario import Scenario
from ...simulation import Simulation
from ...supervisor import Supervisor, Traffic
from .. import SumoStepError
from .. import lanes
from ..actuator import FormationActuator
from ..road import RoadFrame
from ..spacing import SpacingRecorder
from .frame import HEADING_MIN_SPEED_MPS, roadjit, to_road

if TYPE_CHECKING:
    from ..result import CoSimResult

#: Range of the context subscription around each formation vehicle [m].
CONTEXT_RANGE_M = 200.0
#: Deceleration a background vehicle behind an entering formation vehicle is given room
#: for under the 'clear' insertion policy [m/s^2].
CLEAR_DECEL_MPS2 = 3.0
#: What the subscriptions return every step; a vehicle's length and width are read once
#: (PlacedFormation._dims) and forgotten when it leaves the network.
_VARS = (tc.VAR_POSITION, tc.VAR_SPEED)


@dataclass
class InsertionReport:
    """What the insertion policy did when the formation entered live traffic."""

    policy: str
    sumo_time_s: float = float("nan")
    cleared: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"policy": self.policy, "sumo_time_s": self.sumo_time_s,
                "cleared": len(self.cleared), "cleared_ids": list(self.cleared)}


class PlacedFormation:
    """One formation driven on its route inside a running SUMO simulation.

    Parameters
    ----------
    scenario : Scenario
        A co-simulation scenario (with ``[road]``); its ``[sumo]`` step length must equal
        the running simulation's.
    conn : module or traci connection
        ``libsumo``, ``traci`` or a ``traci.connection.Connection``.
    road : RoadFrame, optional
        Built from ``scenario.road`` when not given.
    measure : bool
        Record spacing to the vehicles around each formation vehicle every step.
    on_finish : {'release', 'remove', 'hold'}
        At the end of the scenario, hand the vehicles back to SUMO's models, remove them,
        or leave them driving at their last speed.
    stream_to : path, optional
        Stream the controller's vehicles.csv and events.csv into this folder as they
        are recorded (``Simulation(stream_to=...)``, memory flat over long runs).

    Attributes
    ----------
    result : RunResult
        The controller's record (vehicles.csv etc.).
    sumo_start_s : float
        SUMO time of the formation's t = 0 [s].
    """

    #: What the run's messages call the formations; the progress bar's cost model.
    #: summary.json's kind of the run (record/summary.py).
    NOUN, PHASE, KIND = "formation", "formation", "formation"

    def __init__(self, scenario: Scenario, conn: Any, road: RoadFrame | None = None, *,
                 measure: bool = True,
                 on_finish: str = "release", type_id: str = "formation",
                 route_id: str = "formation", stream_to: str | None = None):
        if not scenario.cosim:
            raise ValueError("the scenario has no [road]: it runs standalone, not in SUMO")
        if on_finish not in ("release", "remove", "hold"):
            raise ValueError(f"on_finish must be 'release', 'remove' or 'hold', got {on_finish!r}")
        self.conn = conn
        self.road = road or RoadFrame.from_net(scenario.road.network, scenario.road.route,
                                               scenario.road.reference_lane,
                                               scenario.road.start_m)
        # the scenario's lateral coordinates in metres of this road (lanes.py), and on it
        self.lane_map = lanes.lane_map(scenario, self.road)
        scenario = lanes.to_network(scenario, self.road)
        lanes.check_on_road(scenario, self.road)
        self.sim = Simulation(scenario, stream_to=stream_to, coupled=True)
        sc = self.sim.scenario
        self.scenario = sc
        self.ids = self.sim.ids
        self.length_m, self.width_m = sc.metrics.footprint_m
        self.actuator = FormationActuator(conn, self.ids, type_id, route_id)
        delta = float(conn.simulation.getDeltaT())
        self.step_length_s = delta
        per = delta / sc.dt_s
        if abs(per - round(per)) > 1e-9 or round(per) < 1:
            raise ValueError(f"SUMO's step length {delta} s is not a multiple of the control "
                             f"step {sc.dt_s} s")
        self.per_step = int(round(per))
        self.measure = measure
        self.on_finish = on_finish
        self.inserted = False
        self.sumo_start_s = float("nan")
        self.insertion = InsertionReport(sc.insertion.policy if sc.insertion else "none")
        self.sumo_steps = 0
        self._spacing = SpacingRecorder(self.ids, (self.length_m, self.width_m),
                                        stream_to=stream_to, group=len(scenario.vehicles)
                                        if scenario.fleet.copies > 1 else None)
        self.supervisor: Supervisor | None = None
        self.lost: list[str] = []
        self._dims: dict[str, tuple[float, float]] = {}  # vehicle id -> (length, width) [m]

    @staticmethod
    def prepare(sc: Scenario, road: RoadFrame) -> dict:
        """Before SUMO starts: the formation on the road or refused (ScenarioError); the
        run's SUMO inputs need nothing more for it (``cosim.write_inputs``' keywords)."""
        lanes.check_on_road(lanes.to_network(sc, road), road)
        return {}

    # ------------------------------------------------------------------ geometry
    def pose(self) -> tuple[np.ndarray, ...]:
        """SUMO x, y [m], angle [deg] and speed [m/s] of the plant state, shape (n,) each.

        The paper's x is the route position from ``road.start_m``, its y the lateral
        offset from the reference lane; the vehicle's reference point is its front
        bumper, as SUMO's. The heading is the velocity's (the road's below
        ``HEADING_MIN_SPEED_MPS``), the speed the magnitude of the velocity.
        """
        x, v = self.sim.ps.x + self.sim.origin, self.sim.ps.v
        if roadjit is not None:  # the same maps compiled (roadjit.py): 40 NumPy calls less
            return roadjit.pose(self.road, x, v, HEADING_MIN_SPEED_MPS)
        s, d = x[:, 0], x[:, 1]
        X, Y, _ = self.road.to_xy(s, d)
        vx, vy = self.road.velocity_to_xy(s, d, v[:, 0], v[:, 1])
        speed = np.hypot(vx, vy)
        moving = speed > HEADING_MIN_SPEED_MPS
        angle = self.road.vehicle_angle_deg(s, d, np.where(moving, np.abs(v[:, 0]), 1.0),
                                            np.where(moving, v[:, 1], 0.0))
        return np.asarray(X), np.asarray(Y), np.asarray(angle), speed

    # ------------------------------------------------------------------ lifecycle
    def enter(self) -> None:
        """Insert the formation now (at SUMO's current time), clearing its footprints
        of background vehicles first under the 'clear' insertion policy."""
        conn = self.conn
        self.sumo_start_s = float(conn.simulation.getTime())
        self.actuator.define(self.length_m, self.width_m, 70.0, self.scenario.road.route)
        if self.insertion.policy == "clear":
            self.insertion.cleared = self.to_clear()
            self.actuator.clear(self.insertion.cleared)
        self.insertion.sumo_time_s = self.sumo_start_s
        X, Y, ang, v = self.pose()
        lanes = self.road.lane_index_at(self.sim.ps.x[:, 1] + self.sim.origin[:, 1])
        self.actuator.insert(X, Y, ang, v, lane=np.asarray(lanes))
        if self.measure or (self.scenario.supervisor and self.scenario.supervisor.enabled):
            for vid in self.ids:
                self._dims[vid] = (float(conn.vehicle.getLength(vid)),
                                   float(conn.vehicle.getWidth(vid)))
                conn.vehicle.subscribe(vid, _VARS)
                conn.vehicle.subscribeContext(vid, tc.CMD_GET_VEHICLE_VARIABLE,
                                              CONTEXT_RANGE_M, _VARS)
        cfg = self.scenario.supervisor
        if cfg is not None and cfg.enabled:
            self.supervisor = Supervisor(cfg, self.ids, self.sim.origin, self.road.lane_index_at,
                                         self.road.lane_centre_d, self.width_m, self.length_m)
            self.sim.reference_source = self.supervisor
        if self.sim.channel is not None and self.sim.channel.fallback_on:
            from ...channel import sumo_radar  # the fallback sees SUMO's leader

            ids = list(self.ids)
            self.sim.channel.sensing = sumo_radar(conn, lambda: ids,
                                                  self.sim.channel.cfg.radar_range_m)
        self.inserted = True
        self.sim.status = "running"
        self._t_start = time.perf_counter()

    def to_clear(self) -> list[str]:
        """Background vehicles the formation cannot enter beside: those whose footprint
        overlaps a formation vehicle's footprint extended by ``clear_ahead_m`` ahead and,
        behind, by ``clear_behind_m`` plus the distance the background vehicle needs to
        brake to the formation vehicle's speed at ``CLEAR_DECEL_MPS2``, laterally by
        ``clear_lateral_m`` beyond the two half widths."""
        ins = self.scenario.insertion
        veh = self.conn.vehicle
        own = set(self.ids)
        ids = [v for v in veh.getIDList() if v not in own]
        if not ids:
            return []
        xy = np.array([veh.getPosition(v) for v in ids], dtype=float)
        length = np.array([veh.getLength(v) for v in ids])
        width = np.array([veh.getWidth(v) for v in ids])
        speed = np.array([veh.getSpeed(v) for v in ids])
        s, d = (np.asarray(a) for a in self.road.to_road(xy[:, 0], xy[:, 1]))
        fx = self.sim.ps.x + self.sim.origin  # (n, 2): front bumpers, road coordinates
        fv = self.sim.ps.v[:, :1]
        brake = np.maximum(speed[None, :] - fv, 0.0) ** 2 / (2 * CLEAR_DECEL_MPS2)
        # background [s - L_b, s] against formation [s_f - L - behind - brake, s_f + ahead]
        lon = ((s[None, :] > fx[:, :1] - self.length_m - ins.clear_behind_m - brake)
               & (s[None, :] - length[None, :] < fx[:, :1] + ins.clear_ahead_m))
        lat = (np.abs(d[None, :] - fx[:, 1:])
               < (width[None, :] + self.width_m) / 2 + ins.clear_lateral_m)
        hit = (lon & lat).any(axis=0)
        return [v for v, h in zip(ids, hit) if h]

    def step(self) -> bool:
        """After every SUMO step: observe, measure, supervise, advance, place; False
        once the scenario has ended (its final state shown and measured)."""
        conn = self.conn
        self.sumo_steps += 1
        missing = self._check_present()
        if missing:
            self.lost = missing
            raise SumoStepError(f"SUMO removed formation vehicle(s) {', '.join(missing)} at "
                                f"SUMO time {conn.simulation.getTime() - self.step_length_s:g} s")
        snap = self._observe() if (self.measure or self.supervisor is not None) else None
        if self.measure:
            self._measure(snap)
        sim = self.sim
        if sim.k >= sim.n_steps:  # the final state has been shown: done
            self._finish()
            return False
        if self.supervisor is not None:
            self._supervise(snap)
        # the compiled kernel where available (kernel.py); the next SUMO step's control
        # steps are computed while SUMO runs that step (with a supervisor only while it
        # does not intervene: kept if it still does not after its next decision)
        sim.advance(self.per_step, prefetch=True)
        if sim.k >= sim.n_steps:
            sim.finish()
        self._check_on_lanes()
        self.actuator.place(*self.pose())
        return True

    def _check_on_lanes(self) -> None:
        """SumoStepError, naming the vehicle and where, before a position on no lane open
        to it would go to SUMO (lanes.off_lanes: SUMO cannot place a vehicle there, and
        has died trying): the run stops with its record."""
        x = self.sim.ps.x + self.sim.origin
        bad = lanes.off_lanes(self.road, x[:, 0], x[:, 1])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise SumoStepError(
                f"{self.ids[i]} would be placed at route position "
                f"{x[i, 0] + self.scenario.road.start_m:.1f} m, lateral {x[i, 1]:.2f} m: more "
                f"than {lanes.PLACE_MARGIN_M:g} m beyond every lane open to it; the run "
                f"stops before SUMO is asked (t = {self.t:.3f} s)")

    def _supervise(self, snap: dict) -> None:
        """Let the supervisor decide the slots and the governed leader of the coming step."""
        sim, sup = self.sim, self.supervisor
        t = sim.k * sim.dt
        pos, vel = sim.leader.at(t)
        sup.update(t, self.step_length_s, sim.ps.x + sim.origin, sim.ps.v, sim.schedule.at(t),
                   pos, vel, self._traffic(snap))
        if sim.k == 0 and sup.held.any():
            # the filter starts from the reference actually tracked
            x_r, v_r = sim.reference(0.0)
            sim.ctrl = ctl.init_state(sim.ps.x, sim.ps.v, x_r, v_r, len(sim.law.centres), sim.law)
        self.actuator.signals(sup.want_dir > 0, sup.want_dir < 0)
        for what, vid, speed in sup.courtesy:
            self.actuator.courtesy(vid, speed if what == "yield" else None)
        sup.courtesy.clear()

    def _check_present(self) -> list[str]:
        """Formation vehicles SUMO took out in the last step (arrived, i.e. removed after
        a collision, or starting a teleport); one or two SUMO calls."""
        sim = self.conn.simulation
        arrived = sim.getArrivedIDList()
        gone = set(arrived) | set(sim.getStartingTeleportIDList())
        for vid in arrived:  # no longer on the network: its size need not be kept
            self._dims.pop(vid, None)
        return [v for v in self.ids if v in gone]

    @property
    def t(self) -> float:
        """The formation clock [s] (0: its entry)."""
        return self.sim.k * self.sim.dt

    @property
    def result(self):
        """The controller's RunResult (vehicles.csv, triggers.csv, ... via ``write``)."""
        return self.sim.result

    def _finish(self) -> None:
        self.sim.status = "finished"
        self.sim.result.finalize("finished", self.sim.k, time.perf_counter() - self._t_start)
        if self.on_finish == "release":
            self.actuator.release()
        elif self.on_finish == "remove":
            self.actuator.remove()

    # ------------------------------------------------------------------ measurement
    def _observe(self) -> dict:
        """The state SUMO just computed: formation vehicles (own subscription) first, then
        everything within CONTEXT_RANGE_M of them (context subscriptions), in road
        coordinates; two SUMO calls."""
        veh = self.conn.vehicle
        own = veh.getAllSubscriptionResults()
        ctx = veh.getAllContextSubscriptionResults()
        others: dict[str, dict] = {}
        for ego in self.ids:
            others.update(ctx.get(ego, {}))
        for vid in self.ids:
            others.pop(vid, None)
        ids = list(self.ids) + list(others)
        rows = [own[v] for v in self.ids] + list(others.values())
        dims = self._dims
        for vid in others:
            if vid not in dims:  # first seen: its size, once
                dims[vid] = (float(veh.getLength(vid)), float(veh.getWidth(vid)))
        pos, speed = tc.VAR_POSITION, tc.VAR_SPEED
        a = np.array([(*r[pos], r[speed], *dims[v]) for v, r in zip(ids, rows)], dtype=float).T
        s, d = (np.asarray(c) for c in to_road(self.road, a[0], a[1]))
        return {
            "ids": ids, "s": s, "d": d,
            "v": a[2], "length": a[3], "width": a[4],
            "sumo_time_s": round(float(self.conn.simulation.getTime()) - self.step_length_s, 9),
        }

    def _traffic(self, snap: dict) -> Traffic:
        n = len(self.ids)
        return Traffic(snap["ids"][n:], snap["s"][n:], snap["d"][n:], snap["v"][n:],
                       snap["length"][n:], snap["width"][n:])

    def _measure(self, snap: dict) -> None:
        """Spacing of every formation vehicle in the state SUMO just computed
        (spacing.py: one compiled call per step)."""
        sumo_t = snap["sumo_time_s"]
        self._spacing.add(sumo_t, round(sumo_t - self.sumo_start_s, 9), snap["ids"],
                          snap["s"], snap["d"], snap["v"], snap["length"], snap["width"])

    def write(self, out_dir: str | Path, listener_s: float = 0.0) -> Path:
        """The formation's files into ``out_dir``, as ``sumo-formation run`` writes them:
        vehicles.csv, triggers.csv, events.csv, spacing.csv, supervisor.csv and
        leader.csv (with the supervisor), summary.json with its ``sumo`` section.

        SUMO's own outputs (flow, conflicts, collisions, traffic, tripinfo) are the
        simulation's owner's, not the listener's: not written, ``null`` in the summary
        (``collisions``, ``background``, ``conflicts.total``). ``listener_s``: the wall
        time of the steps (the runtime's, summary.json ``timing.listener_s``)."""
        from ..result import CoSimResult

        t0 = self.sumo_start_s
        sup = self.supervisor
        wall = time.perf_counter() - self._t_start if self.inserted else 0.0
        record = CoSimResult(
            run=self.sim.result, sumo_start_s=t0,
            spacing=self._spacing,  # written by finish(), flushed before the summary
            flow=None, conflicts=None, collisions=None, traffic=None, tripinfo=None,
            insertion=self.insertion.to_dict(), sumo_dir=None, wall_time_s=wall,
            timing={"listener_s": round(listener_s, 3)}, lane_mapping=self.lane_map.to_dict(),
            supervisor=None if sup is None else sup.interventions(
                self.scenario.duration_s, t0),
            leader=None if sup is None else sup.leader_frame(t0), kind="attached")
        return record.write(out_dir)

    def closing(self, sess) -> None:
        """Before SUMO closes: nothing to read (SUMO's outputs are read once it closed)."""

    def record(self, sess, layout: pd.DataFrame, *, status: str, message: str,
               start: float, timing: dict) -> "CoSimResult":
        """The run's record once SUMO closed (``cosim.run_cosim``): the controller's and
        SUMO's tables. ``status`` / ``message``: how the run's steps ended; ``start``:
        its ``perf_counter`` at the beginning; ``timing``: its wall times."""
        from .. import detectors as det
        from ..result import CoSimResult
        from ..tables import flow_table, shifted, traffic_table

        sc = self.scenario
        if status == "finished" and self.sim.status != "finished":  # pragma: no cover
            status, message = "failed", "the formation did not finish in the scheduled steps"
        if status != "finished":
            self.sim.status = status
            self.sim.result.message = message
            self.sim.result.finalize(status, self.sim.k, time.perf_counter() - start)
        t0 = self.sumo_start_s
        sumo_dir = sess.out_dir
        return CoSimResult(
            run=self.sim.result, sumo_start_s=t0,
            spacing=self._spacing if sc.streams else self.spacing(),
            flow=flow_table(sumo_dir, layout, t0), conflicts=shifted(det.read_ssm(
                sess.outputs["ssm"], missing_ok=True), t0,
                ("begin_s", "end_s", "min_ttc_time_s", "max_drac_time_s", "pet_time_s")),
            collisions=shifted(det.read_collisions(sess.outputs["collisions"]), t0,
                               ("time_s",)),
            traffic=traffic_table(sumo_dir, t0),
            tripinfo=det.read_tripinfo(sess.outputs["tripinfo"]),
            insertion=self.insertion.to_dict(), sumo_dir=sumo_dir,
            wall_time_s=time.perf_counter() - start, timing=timing,
            lane_mapping=self.lane_map.to_dict(),
            supervisor=None if self.supervisor is None else
            self.supervisor.interventions(sc.duration_s, t0),
            leader=None if self.supervisor is None else self.supervisor.leader_frame(t0))

    def spacing(self) -> pd.DataFrame:
        """Per formation vehicle and SUMO step: the nearest vehicle ahead ('lead') and
        behind ('follow') whose footprint overlaps its lateral extent, with the bumper
        gap [m], time headway [s] (gap / speed of the follower) and time to collision [s]
        (gap / closing speed, NaN when not closing), and every other
        formation vehicle ('formation': footprint gap, negative when overlapping)."""
        return self._spacing.frame()
