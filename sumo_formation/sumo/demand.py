"""Formations in the demand: many formations enter a SUMO road over time, each with its own
cruising virtual leader, controller state, triggers and lane-change decisions, and leave
the controller at the route's end (``[formations]``, README "Formations in the demand").

How it runs, every SUMO step (after SUMO computed it):

1. **Observe**: a context subscription on each formation vehicle (the road within
   :data:`CONTEXT_RANGE_M` around it) gives the traffic around every formation, other
   formations included, in road coordinates.
2. **Decide**, per formation: the leader's speed for the coming step (the supervisor's
   speed governor, :func:`sumo_formation.supervisor.allowed_speed`, over every member,
   capped by the set speed, the road's speed limit and, on an acceleration lane, the
   distance left to its end), and whether a pending lane change may start (the
   supervisor's gap acceptance, :func:`sumo_formation.supervisor.refusing_vehicle`, for
   every member that moves laterally). A lane change moves the offsets along the quintic
   of :func:`sumo_formation.leader.ramp` over ``transition_s``.
3. **Control**: the references of every slot for the coming step's control steps, and
   one call of the compiled kernel (``Simulation.advance``) for all formations at once.
4. **Place** every formation vehicle through ``vehicle.moveToXY`` (the actuator).
5. **Leave / enter**: a formation past ``end_m`` is released to SUMO (or removed) and its
   slot freed; a formation due to enter is inserted at its route's start when its
   footprints and the gaps the supervisor's gap rule asks ahead and behind are free of
   traffic, else it waits (it is never placed on top of traffic).

The kernel holds ``capacity`` slots of ``len([[vehicles]])`` vehicles each; an idle slot
sits at rest at the origin (its arithmetic is kept, its result unused). The formation
vehicles' route coordinates are those of ``road.route``'s frame: an on-ramp
(``traffic.ramp_route``) must run parallel to the main carriageway where formations
enter it (its lane then lies at a negative ``d``, right of lane 0).

``control = "cacc"`` / ``"acc"`` inserts the same vehicles at the same times and places
as SUMO vehicles under SUMO's CACC / ACC model (a penetration study's native variant);
SUMO then drives them and this module only inserts them and keeps their books.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
from traci import constants as tc

from .. import controller as ctl
from .. import safepoint
from .._jit import njit
from ..errors import ScenarioError
from ..fileio import atomic_write, jsonable, versions, write_csv
from ..scenario import (FormationStep, LeaderSegment, Scenario, Vehicle)
from ..supervisor import Traffic, allowed_speed, refusing_vehicle, required_gap
from . import SumoError, SumoStepError
from . import detectors as det
from . import traffic as trf
from .actuator import FormationActuator, place_many
from .road import RoadFrame

from .listener import to_road

try:  # the compiled pose (numba), as the listener's
    from . import roadjit
except ImportError:  # pragma: no cover - without numba
    roadjit = None

#: What a formation sees: every vehicle within this distance of one of its members [m]
#: (SUMO's context rule, _traffic).
CONTEXT_RANGE_M = 250.0
#: SUMO's INVALID_DOUBLE_VALUE: the position of a vehicle that is not on the road.
_OFF_ROAD = -2.0 ** 30
#: The one context subscription of a formation, on its first member, reaches this much
#: (in multiples of it) beyond the member farthest from the first, so that it holds every
#: member's circle [m].
CONTEXT_PAD_STEP_M = 50.0
#: Time constant of the cruising leader's speed control [s].
SPEED_TAU_S = 1.0
#: The kinematic brake asks this much more than matching the leader's speed exactly.
BRAKE_MARGIN = 1.25
#: The most the cruising leader (and a held-back slot) is ever slowed, as a share of the
#: plant's input bound q* (plant.saturation_mps2): a reference braking harder than the
#: vehicle can leaves it ahead of its slot, and the law then drives it backwards.
DECEL_SHARE_OF_QSTAR = 0.9
#: A member's lane change is slow enough that its heading stays within this of the
#: road's at its speed when it starts [deg] (a lane change from standstill creeps).
MAX_HEADING_DEG = 10.0
#: The rearmost slot of an entering formation starts this far past its route's start [m].
ENTRY_CLEAR_M = 30.0
#: A lane change's gaps (lead and lag) also hold this share of the governor's time
#: headway at the member's speed, beyond the supervisor's standstill gap.
LANE_CHANGE_HEADWAY_SHARE = 0.5
#: A member held back less than one ahead of it in its lane catches up over this [s].
LAG_CATCH_S = 1.0
#: How much faster than its slot a held-back member closes up again [m/s].
RELEASE_MPS = 4.0
#: A ramp formation aims to have merged this far before its acceleration lane ends [m].
LANE_END_MARGIN_M = 20.0
#: A member's lane change in progress pauses (its quintic's clock slows to a stop) where
#: the lateral move it has planned over the next GUARD_LOOKAHEAD_S would bring its side
#: within GUARD_LAT_M of a vehicle alongside on the side it moves to, or of one that
#: comes alongside within GUARD_HORIZON_S at its closing speed (longitudinal clearance
#: below GUARD_LONG_M + closing x horizon); it goes on once that vehicle has passed.
#: SUMO's sublane drivers pass a formation vehicle that straddles two lanes keeping
#: their lateral gap to where it is, not to where it goes.
GUARD_LAT_M = 0.8
GUARD_LOOKAHEAD_S = 1.0
GUARD_HORIZON_S = 2.0
GUARD_LONG_M = 2.0
#: How fast a lane change's clock slows to a pause and speeds up again (from full rate
#: to stop) [s]: the lateral reference's velocity stays continuous.
WARP_SLEW_S = 0.5
#: The fastest a lane change's clock runs (a lane change timed at a crawl, the member
#: now faster: at most this many times its planned rate) [-].
MAX_WARP = 20.0
#: Below this speed the heading follows the road [m/s].
HEADING_MIN_SPEED_MPS = 0.5
#: The columns of formations.csv.
FORMATION_COLUMNS = (
    "formation", "vehicles", "origin", "due_s", "entered_s", "insert_wait_s", "formed_s",
    "left_s", "status", "travel_time_s", "distance_m", "mean_speed_mps", "time_loss_s",
    "triggers", "rate_10ms_pct", "lane_changes", "lane_change_waits",
    "lane_change_paused_s", "governed_s",
    "rms_jerk_mps3", "peak_jerk_mps3", "peak_lateral_speed_mps", "peak_heading_deg",
    "switches_per_s", "min_gap_m", "held_s")
#: The columns of vehicles.csv in a run with formations in the demand.
VEHICLE_COLUMNS = ("time_s", "formation", "vehicle", "x_m", "y_m", "vx_mps", "vy_mps",
                   "ref_x_m", "ref_y_m", "ux_mps2", "uy_mps2", "X_m", "Y_m", "angle_deg",
                   "lane")
#: The columns of trips.csv (one row per vehicle that drove, SUMO's tripinfo).
TRIP_COLUMNS = ("vehicle", "class", "formation", "vtype", "depart_s", "arrival_s",
                "travel_time_s", "route_length_m", "time_loss_s", "waiting_time_s",
                "depart_delay_s", "co2_g", "nox_g", "fuel_g")


# --------------------------------------------------------------------------- planning
def entry_times(sc: Scenario) -> list[tuple[float, str]]:
    """When each formation is due (formation clock: 0 = the end of the warm-up) and
    where it enters ('main' or 'ramp'), from ``share`` / ``rate_vph`` / ``at_s``; Poisson
    or uniform arrivals drawn with ``simulation.seed``."""
    fm, tr = sc.formations, sc.traffic
    rng = np.random.default_rng(sc.seed + 7919)
    if fm.control == "none":  # the same demand, every vehicle a background one
        return []
    if fm.at_s:
        times = sorted(fm.at_s)
    else:
        size = len(sc.vehicles)
        rate = fm.rate_vph or fm.share * (tr.demand_vph + tr.ramp_demand_vph) / size
        times = []
        if rate > 0:
            if fm.arrivals == "uniform":
                gap = 3600.0 / rate
                times = list(np.arange(gap / 2, sc.duration_s, gap))
            else:
                t = float(rng.exponential(3600.0 / rate))
                while t < sc.duration_s:
                    times.append(t)
                    t += float(rng.exponential(3600.0 / rate))
    origin = rng.random(len(times)) < fm.ramp_share
    return [(round(float(t), 9), "ramp" if o else "main") for t, o in zip(times, origin)]


def layout_offsets(sc: Scenario, lane_w: float) -> np.ndarray:
    """Each slot's offset from the leader (front bumper) in the final layout [m], (n, 2)."""
    fm, n = sc.formations, len(sc.vehicles)
    k = np.arange(n, dtype=float)
    if fm.layout == "column":
        return np.stack([-k * fm.spacing_m, np.zeros(n)], axis=1)
    return np.stack([-(k // 2) * fm.spacing_m, (k % 2) * lane_w], axis=1)


@dataclass
class Formation:
    """One formation's state and books."""

    index: int
    id: str
    origin: str
    due_s: float
    ids: tuple[str, ...]
    slot: int = -1
    status: str = "waiting"  # waiting, driving, left, not entered
    entered_s: float = math.nan
    formed_s: float = math.nan
    left_s: float = math.nan
    s: float = 0.0  # leader's route position [m] (front bumper of slot 0's reference)
    v: float = 0.0  # leader's speed [m/s]
    a: float = 0.0  # leader's acceleration over the coming step [m/s^2]
    prev: np.ndarray | None = None  # offsets before the transition in progress [m]
    cur: np.ndarray | None = None  # offsets after it [m]
    t0: float = 0.0  # start of the transition [s]
    T: float = 0.0  # its duration [s]
    pending: list = field(default_factory=list)  # (kind, target offsets) still to do
    merge_s: float = math.nan  # ramp: route position from which it may merge [m]
    lane_end_s: float = math.nan  # ramp: where its acceleration lane ends [m]
    lane_changes: int = 0
    waits: int = 0
    governed_steps: int = 0
    distance_m: float = 0.0
    time_loss_s: float = 0.0
    counts0: np.ndarray | None = None  # trigger counts of its slot at entry
    counts: np.ndarray | None = None  # its own, per member and axis, once it left
    actuator: Any = None
    # comfort: per member
    last_acc: np.ndarray | None = None
    jerk_sq: np.ndarray | None = None
    jerk_n: int = 0
    peak_jerk: float = 0.0
    peak_lat: float = 0.0
    peak_heading: float = 0.0
    min_gap: float = math.inf
    triggers: int = 0
    steps_driven: int = 0
    last_v: np.ndarray | None = None
    started: np.ndarray | None = None  # members whose transition of this phase started
    lag: np.ndarray | None = None  # how far each member is held back behind its slot [m]
    lag_rate: np.ndarray | None = None  # and how fast that grows over the coming step [m/s]
    intrusions: int = 0  # SUMO steps with a member held back (a cut-in, a lane's end)
    w: np.ndarray | None = None  # each member's lane-change clock rate now [-] (1: full)
    w_next: np.ndarray | None = None  # ... at the end of the coming step
    paused_steps: int = 0  # SUMO steps with a member's lane change paused
    ctx_pad_m: float = 0.0  # its first member's context circle: CONTEXT_RANGE_M + this [m]
    ctx_own: set = field(default_factory=set)  # members with a context subscription of their own

    @property
    def warped(self) -> bool:
        """Whether a member's lane-change clock runs off its full rate over the coming
        step (a pause, a re-timing): the references then follow the warped clock."""
        return not ((self.w == 1.0).all() and (self.w_next == 1.0).all())


class _References:
    """The kernel's references for all slots (``Simulation.supervisor``): the cruising
    leaders and the offsets of every formation, one block at a time."""

    intervening = True  # never a nominal block: every reference comes from here
    schedule = False

    def __init__(self, demand: "Demand"):
        self.demand = demand

    def adjust(self, t, pos, vel, offsets):
        x, v = self.demand.reference_at(np.array([t]))
        return x[0], v[0], np.zeros_like(x[0])

    def block_reference(self, sim, k0: int, n_steps: int):
        ts = (k0 + np.arange(n_steps)) * sim.dt
        return self.demand.reference_at(ts)


class Demand:
    """The formations of a run with ``[formations]``: insertion, decisions, references,
    placing, leaving and their records (see the module notes)."""

    def __init__(self, sc: Scenario, conn: Any, road: RoadFrame, step_length_s: float):
        from ..simulation import Simulation

        self.sc, self.conn, self.road = sc, conn, road
        fm = self.cfg = sc.formations
        self.sup_cfg = sc.supervisor
        self.size = n = len(sc.vehicles)
        self.step = step_length_s
        self.per_step = int(round(step_length_s / sc.dt_s))
        self.length_m, self.width_m = sc.metrics.footprint_m
        lanes0 = road.lanes_at(0.0)
        self.lane_w = float(lanes0.widths_m[min(fm.lane, len(lanes0.widths_m) - 1)])
        self.final = layout_offsets(sc, self.lane_w)
        if sc.traffic.ramp_route and fm.layout != "column":
            # a ramp formation forms from single file: the layout shifted so that its
            # slots move by as much forwards as backwards (the virtual leader moves,
            # the vehicles least): half the largest longitudinal move
            column = -np.arange(n, dtype=float) * fm.spacing_m
            self.final_ramp = self.final.copy()
            self.final_ramp[:, 0] -= float(np.mean(self.final[:, 0] - column))
        else:
            self.final_ramp = self.final
        self.lane_d = float(road.lane_centre_d(fm.lane))
        self.end_m = fm.end_m or (float(road.path_pos_m[-1]) - road.s_origin_m - 50.0)
        self.speed_limit = _edge_speeds(road)
        self.ramp = self._ramp_geometry() if sc.traffic.ramp_route else None
        # the kernel's vehicles: capacity slots x members, at rest at the origin
        cap = fm.capacity
        ids = [f"slot{j}.{m}" for j in range(cap) for m in range(n)]
        vehicles = tuple(Vehicle(vid, sc.vehicles[m].mass_kg, (0.0, 0.0), (0.0, 0.0))
                         for vid, m in zip(ids, list(range(n)) * cap))
        inner = dataclasses.replace(
            sc, vehicles=vehicles,
            leader=(LeaderSegment(0.0, (0.0,), (0.0,)),),
            formation=(FormationStep(0.0, tuple((0.0, 0.0) for _ in ids), 0.0),),
            record_interval_s=sc.duration_s, stream=False, formations=None,
            fleet=dataclasses.replace(sc.fleet, copies=1))
        self.sim = Simulation(inner, coupled=True)
        self.sim.supervisor = _References(self)
        self.slot_of = -np.ones(cap, dtype=np.int64)  # formation index per slot
        self.formations = [Formation(k, f"F{k}", origin, due,
                                     tuple(f"F{k}.{m}" for m in range(n)))
                           for k, (due, origin) in enumerate(entry_times(sc))]
        self.queue = list(self.formations)  # by due time
        self.t0_sumo = math.nan
        self.rows: list = []  # vehicles.csv rows (lists of arrays)
        self.record_every = max(int(round(sc.record_interval_s / step_length_s)), 1)
        self.sumo_steps = 0
        self.dims: dict[str, tuple[float, float]] = {}
        self.native = fm.control in ("cacc", "acc")
        self.wall_s = 0.0
        self.t_lead = 0.0  # the time of every formation's leader state (s, v) [s]
        self.decel_limit = DECEL_SHARE_OF_QSTAR * sc.plant.saturation_mps2
        self.arrived: set = set()

    # ------------------------------------------------------------------ geometry
    def _ramp_geometry(self) -> dict:
        """Where the on-ramp joins the frame: the first ramp edge on road.route (its
        acceleration lane: index 0 there), the ramp edge before it, the lane's d."""
        road = self.road
        route = ramp_formation_route(self.sc, road)
        entry_edge, merge = route[0], route[1]
        s_merge = road.edge_start_s(merge)
        lanes = road.lanes_at(s_merge + 1.0)
        d_ramp = float(lanes.centres_d[0])
        from .netread import load_net

        net = load_net(road.net_file, [entry_edge, merge])
        entry_len = float(net.getEdge(entry_edge).getLanes()[0].getLength())
        accel_len = float(net.getEdge(merge).getLanes()[0].getLength())
        return {"d": d_ramp, "start_s": s_merge - entry_len, "merge_s": s_merge,
                "end_s": s_merge + accel_len}

    # ------------------------------------------------------------------ references
    def reference_at(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """References of every slot at the times ``ts`` [s] (within the coming SUMO
        step), (K, n, 2) each: the cruising leader (constant acceleration over the step)
        plus each formation's offsets (blended along leader.ramp while a transition
        runs); an idle slot's reference is the origin at rest. Vectorised over the
        formations in one compiled call (:func:`_reference_block`: element by element the
        operations of the NumPy formulation it replaced, kept in tests/sumo/test_demand.py
        and matched bit for bit)."""
        sim = self.sim
        K, n, N = len(ts), sim.n, self.size
        ref_x = np.zeros((K, n, 2))
        ref_v = np.zeros((K, n, 2))
        slots = np.flatnonzero(self.slot_of >= 0)
        if not slots.size:
            return ref_x, ref_v
        fs = [self.formations[int(self.slot_of[j])] for j in slots.tolist()]
        ts = np.ascontiguousarray(ts, dtype=float)
        _reference_block(ts, float(self.t_lead), float(self.step),
                         np.array([(f.s, f.v, f.a) for f in fs], dtype=float),
                         np.array([f.t0 for f in fs], dtype=float),
                         np.array([f.T for f in fs], dtype=float),
                         np.array([f.warped for f in fs], dtype=np.bool_),
                         np.array([f.w for f in fs], dtype=float),
                         np.array([f.w_next for f in fs], dtype=float),
                         np.array([f.prev for f in fs], dtype=float),
                         np.array([f.cur for f in fs], dtype=float),
                         np.array([f.lag for f in fs], dtype=float),
                         np.array([f.lag_rate for f in fs], dtype=float),
                         slots.astype(np.int64), ref_x, ref_v)
        return ref_x, ref_v

    def offsets_at(self, f: Formation, t: float) -> np.ndarray:
        """A formation's offsets at time ``t`` [s], (n, 2) [m]."""
        t = float(t)
        q = np.array([_quintic_q(t, a, b) for a, b in zip(f.t0.tolist(), f.T.tolist())])
        return f.prev + (f.cur - f.prev) * q[:, None]

    @staticmethod
    def _settled(f: Formation, t: float) -> bool:
        """No member's transition is waiting or running at ``t``."""
        return bool(np.all(t >= f.t0 + f.T - 1e-9))

    # ------------------------------------------------------------------ the step
    def start(self) -> None:
        self.t0_sumo = float(self.conn.simulation.getTime())

    @property
    def t(self) -> float:
        """The formation clock [s] (0: the end of the warm-up)."""
        return self.sim.k * self.sim.dt

    def on_step(self) -> None:
        """After every SUMO step: observe, decide, control, place, leave, enter."""
        start = time.perf_counter()
        try:
            self._on_step()
        finally:
            self.wall_s += time.perf_counter() - start

    def _on_step(self) -> None:
        conn, sim = self.conn, self.sim
        self.sumo_steps += 1
        t = self.t
        if self.native:
            self._native_books(t)
            sim.k += self.per_step  # the clock (SUMO drives the vehicles)
        else:
            active = [self.formations[int(j)] for j in self.slot_of[self.slot_of >= 0]]
            if active:
                self._check_present(active)
                ctx = conn.vehicle.getAllContextSubscriptionResults()
                for f in active:
                    self._decide(f, t, self._traffic(f, ctx))
                if self.sumo_steps % self.record_every == 0:
                    self._record(t, active)
            self.t_lead = t
            if sim.k < sim.n_steps:
                sim.advance(min(self.per_step, sim.n_steps - sim.k))
            t = self.t
            for f in active:
                h = t - self.t_lead
                f.s += f.v * h + 0.5 * f.a * h * h
                f.v = max(f.v + f.a * h, 0.0)
                f.lag = np.maximum(f.lag + f.lag_rate * h, 0.0)
                if f.warped:
                    # a paused clock: the transition's effective start moves on
                    dw = f.w_next - f.w
                    with np.errstate(invalid="ignore"):
                        f.t0 = f.t0 + h * (1.0 - f.w) - 0.5 * dw * h * h / self.step
                    if not f.pending and f.started is None:
                        f.formed_s = float((f.t0 + f.T).max())
                f.w = f.w_next
            self.t_lead = t
            self._comfort(active)
            for f in active:
                if f.s >= self.end_m:
                    self._leave(f, t)
            active = [f for f in active if f.status == "driving"]
            if active:
                self._place(active)
        self._enter(self.t)

    # -- observation ----------------------------------------------------------------
    def _dims(self, vid: str) -> tuple[float, float]:
        d = self.dims.get(vid)
        if d is None:
            veh = self.conn.vehicle
            d = self.dims[vid] = (float(veh.getLength(vid)), float(veh.getWidth(vid)))
        return d

    def _traffic(self, f: Formation, ctx: dict) -> Traffic:
        """The vehicles around a formation: every vehicle within CONTEXT_RANGE_M of one of
        its members (a member held back behind a vehicle that cut in may be hundreds of
        metres behind the first), other formations' included, its own not; in the order
        of the members' circles, each one's new vehicles by id.

        That is what one context subscription per member gives (SUMO: the vehicles on the
        lanes near the ego whose position is within the range of the ego's position, by
        id). It is taken from one larger circle around the first member
        (:meth:`_context`), one result for libsumo to convert instead of one per member;
        a member that circle does not list (not on a lane: on a junction in a moveToXY
        step, not yet inserted) has its own subscription while it does not."""
        big, centres = self._context(f, ctx.get(f.ids[0]))
        pos, spd, veh = tc.VAR_POSITION, tc.VAR_SPEED, self.conn.vehicle
        if all(m == f.ids[0] or m in big for m in f.ids):  # the usual case: at once
            return self._traffic_in(f, big, centres)
        names = list(big)  # by id (SUMO's std::map)
        xy = np.array([big[v][pos] for v in names], dtype=float).reshape(-1, 2)
        around: dict = {}
        for m, centre in zip(f.ids, centres):
            if m == f.ids[0] or m in big:
                if m in f.ctx_own:  # back in the circle: its own subscription ends
                    veh.unsubscribeContext(m, tc.CMD_GET_VEHICLE_VARIABLE, CONTEXT_RANGE_M)
                    f.ctx_own.discard(m)
                if centre is None or not names:  # not on the road: no circle
                    continue
                ex, ey = centre
                dx, dy = ex - xy[:, 0], ey - xy[:, 1]
                # SUMO's test: PositionVector::distance2D of the ego's position <= range
                for k in np.flatnonzero(np.sqrt(dx * dx + dy * dy) <= CONTEXT_RANGE_M
                                        ).tolist():
                    around.setdefault(names[k], big[names[k]])
                continue
            if m not in f.ctx_own:  # its own circle, evaluated by SUMO at once
                veh.subscribeContext(m, tc.CMD_GET_VEHICLE_VARIABLE, CONTEXT_RANGE_M,
                                     (tc.VAR_POSITION, tc.VAR_SPEED))
                f.ctx_own.add(m)
                own = veh.getContextSubscriptionResults(m)
            else:
                own = ctx.get(m)
            for v, r in (own or {}).items():
                around.setdefault(v, r)
        own_ids = set(f.ids)
        ids = [v for v in around if v not in own_ids]
        if not ids:
            return Traffic.empty()
        dims, size = self.dims, self._dims
        a = np.array([(*r[pos], r[spd], *(dims.get(v) or size(v)))
                      for v, r in zip(ids, map(around.__getitem__, ids))], dtype=float).T
        s, d = to_road(self.road, a[0], a[1])
        return Traffic(ids, s, d, a[2], a[3], a[4])

    def _traffic_in(self, f: Formation, big: dict, centres: list) -> Traffic:
        """:meth:`_traffic` where the first member's circle lists every member (no member
        has a circle of its own): the same vehicles in the same order, from arrays. A
        vehicle belongs to the first member whose circle holds it (SUMO's test, as there);
        a stable sort by that member keeps each member's vehicles by id."""
        for m in [m for m in f.ids if m in f.ctx_own]:  # back in the circle
            self.conn.vehicle.unsubscribeContext(m, tc.CMD_GET_VEHICLE_VARIABLE,
                                                 CONTEXT_RANGE_M)
            f.ctx_own.discard(m)
        ego = [c for c in centres if c is not None]
        if not big or not ego:
            return Traffic.empty()
        pos, spd = tc.VAR_POSITION, tc.VAR_SPEED
        names = list(big)  # by id (SUMO's std::map)
        xyv = np.array([(*r[pos], r[spd]) for r in big.values()], dtype=float)
        e = np.array(ego, dtype=float)
        dx, dy = e[:, 0:1] - xyv[:, 0], e[:, 1:2] - xyv[:, 1]
        inside = np.sqrt(dx * dx + dy * dy) <= CONTEXT_RANGE_M  # (members, vehicles)
        first = np.where(inside.any(axis=0), inside.argmax(axis=0), len(ego))
        seen = np.flatnonzero(first < len(ego))  # in some member's circle
        own = set(f.ids)
        order = [k for k in seen[np.argsort(first[seen], kind="stable")].tolist()
                 if names[k] not in own]
        if not order:
            return Traffic.empty()
        ids = [names[k] for k in order]
        dims, size = self.dims, self._dims
        lw = np.array([dims.get(v) or size(v) for v in ids], dtype=float).reshape(-1, 2)
        a = xyv[order]
        s, d = to_road(self.road, a[:, 0], a[:, 1])
        return Traffic(ids, s, d, a[:, 2], lw[:, 0], lw[:, 1])

    def _context(self, f: Formation, big: dict | None) -> tuple[dict, list]:
        """The first member's context result, its circle widened (subscribed again: SUMO
        evaluates it at once) where it does not hold the circle of every member on the
        road (farther than the pad from the first), narrowed once the formation has
        closed up again (two pad steps too wide); and each member's position (None: not
        on the road), from that result or, for one it does not list, from SUMO."""
        pos, veh = tc.VAR_POSITION, self.conn.vehicle
        big = big or {}
        centres = []
        for m in f.ids:
            r = big.get(m)
            x, y = r[pos] if r is not None else veh.getPosition(m)
            # SUMO's INVALID_DOUBLE_VALUE: not on the road
            centres.append((x, y) if x > _OFF_ROAD / 2 else None)
        if centres[0] is None:
            return big, centres  # no circle around the first member to widen
        x0, y0 = centres[0]
        pad = _context_pad(max((math.sqrt((x - x0) ** 2 + (y - y0) ** 2)
                                for x, y in filter(None, centres[1:])), default=0.0))
        if pad <= f.ctx_pad_m < pad + 2 * CONTEXT_PAD_STEP_M:
            return big, centres
        f.ctx_pad_m = pad
        veh.subscribeContext(f.ids[0], tc.CMD_GET_VEHICLE_VARIABLE, CONTEXT_RANGE_M + pad,
                             (tc.VAR_POSITION, tc.VAR_SPEED))
        return veh.getContextSubscriptionResults(f.ids[0]), centres

    def _check_present(self, active: list) -> None:
        """SUMO took no formation vehicle out (a collision's removal, a teleport)."""
        sim = self.conn.simulation
        gone = set(sim.getArrivedIDList()) | set(sim.getStartingTeleportIDList())
        if not gone:
            return
        for f in active:
            lost = [v for v in f.ids if v in gone]
            if lost:
                raise SumoStepError(f"SUMO removed formation vehicle(s) {', '.join(lost)} at "
                                    f"SUMO time {sim.getTime() - self.step:g} s")

    # -- decisions ------------------------------------------------------------------
    def _members(self, f: Formation) -> tuple[np.ndarray, np.ndarray]:
        rows = slice(f.slot * self.size, (f.slot + 1) * self.size)
        return self.sim.ps.x[rows], self.sim.ps.v[rows]

    def _decide(self, f: Formation, t: float, traffic: Traffic) -> None:
        fm, cfg = self.cfg, self.sup_cfg
        x, v = self._members(f)
        # a pending lane change or forming manoeuvre: when the previous one is done,
        # where it may start, and the gaps of every member that moves laterally
        if f.pending and (f.started is not None or self._settled(f, t)):
            kind, target = f.pending[0]
            if f.started is None:  # the phase begins: every member's transition waits
                f.prev, f.cur = self.offsets_at(f, t), target
                f.t0 = np.full(self.size, np.inf)
                f.T = np.full(self.size, fm.transition_s)
                f.started = np.zeros(self.size, dtype=bool)
                f.w = np.ones(self.size)
                f.lane_changes += 1
            # each member starts when it may: a merge once it is on the acceleration
            # lane, and only where the supervisor's gap acceptance passes its corridor
            waiting = False
            for i in np.flatnonzero(~f.started).tolist():
                if kind == "merge" and (x[i, 0] < f.merge_s or (i and not f.started[i - 1])):
                    waiting = True  # on the acceleration lane, after the one ahead
                    continue
                if kind == "close" and f.v < 0.5 * fm.cruise_mps:
                    waiting = True  # closing up moves slots backwards: at speed only
                    continue
                if abs(f.cur[i, 1] - f.prev[i, 1]) > 0.01:
                    # the supervisor's gap rule, its standstill gap grown by half the
                    # governor's time headway at the member's speed: in moving traffic
                    # the lag vehicle closes up while the lane change runs
                    # (and a vehicle closing in must not reach it in the first half of its
                    # lane change, however long that takes at its speed)
                    T_i = self._lane_change_s(abs(f.cur[i, 1] - f.prev[i, 1]), float(v[i, 0]))
                    moving = replace(cfg, min_gap_m=cfg.min_gap_m + LANE_CHANGE_HEADWAY_SHARE
                                     * cfg.headway_s * max(float(v[i, 0]), 0.0),
                                     gap_time_s=max(cfg.gap_time_s, T_i / 2))
                    j, _ = refusing_vehicle(float(x[i, 0]), float(v[i, 0]), self.length_m,
                                            self.width_m, float(x[i, 1]),
                                            float(f.cur[i, 1]), traffic, moving)
                    if j < 0:
                        j = self._alongside_beyond(x[i], float(f.cur[i, 1]), traffic)
                    if j >= 0:
                        waiting = True
                        continue
                f.started[i] = True
                f.t0[i] = t
                move = abs(f.cur[i, 1] - f.prev[i, 1])
                if fm.transition_s > 0 and move > 0.01:
                    f.T[i] = self._lane_change_s(move, float(v[i, 0]))
            f.waits += waiting
            if f.started.all():
                f.pending.pop(0)
                f.started = None
                if not f.pending:
                    f.formed_s = float((f.t0 + f.T).max())
        f.w_next = self._lateral_guard(f, t, x, v, traffic)
        # the leader's speed: the set speed, the road's limit, the governor over the
        # members (each one's corridor from where it is to its slot); a member behind a
        # vehicle cut in between members, or (not the first) still on an acceleration
        # lane that ends, does not slow the formation: its slot is held back instead
        target = min(fm.cruise_mps, self.speed_limit(f.s))
        n = self.size
        if traffic.s.size:
            off = self.offsets_at(f, t)
            centre = (x[:, 1] + off[:, 1]) / 2
            width = np.abs(off[:, 1] - x[:, 1]) + self.width_m
            v_allow, lead, gap = allowed_speed(x[:, 0], centre, width, traffic, cfg)
        else:
            v_allow, lead, gap = np.full(n, np.inf), np.full(n, -1, dtype=np.int64), \
                np.full(n, np.inf)
        f64 = np.ascontiguousarray
        f.a, governed, f.lag_rate, intruded = _speed_and_hold_back(
            x, v, v_allow, lead, gap, f64(traffic.s, dtype=float),
            f64(traffic.d, dtype=float), f64(traffic.width, dtype=float),
            f64(traffic.v, dtype=float), float(target), float(f.v), float(f.s),
            float(f.lane_end_s), float(self.ramp["d"]) if self.ramp else 0.0,
            f64(f.lag, dtype=float), f64(f.lag_rate, dtype=float),
            np.argsort(-x[:, 0]).astype(np.int64), float(self.width_m), float(self.lane_w),
            float(cfg.standstill_m), float(cfg.headway_s), float(cfg.slow_rate_mps2),
            float(cfg.release_rate_mps2), float(fm.decel_mps2), float(fm.accel_mps2),
            float(fm.spacing_m), float(self.step), float(self.decel_limit), _HOLD_CONSTS)
        f.governed_steps += governed
        f.intrusions += intruded

    def _lateral_guard(self, f: Formation, t: float, x: np.ndarray, v: np.ndarray,
                       traffic: Traffic) -> np.ndarray:
        """Each member's lane-change clock rate at the end of the coming step: 0 (paused)
        where its planned lateral move would come too close to a vehicle alongside on the
        side it moves to (GUARD_* above), else the rate its heading limit allows at its
        speed now against the speed its lane change was timed at (more than 1 for one
        begun at a crawl, up to MAX_WARP; less for a member that has braked); slewed by at
        most 1 per WARP_SLEW_S. A member with no lane change running keeps its clock
        at 1."""
        n = self.size
        delta = f.cur[:, 1] - f.prev[:, 1]
        # the usual step, no lane change running: told by Python floats (the same
        # comparisons of the same differences as the arrays' below)
        if not any(t - a > 0 and t - a < b and abs(c) > 0.01
                   for a, b, c in zip(f.t0.tolist(), f.T.tolist(), delta.tolist())):
            return np.ones(n)
        tau = t - f.t0
        with np.errstate(invalid="ignore"):
            running = (tau > 0) & (tau < f.T) & (np.abs(delta) > 0.01)
        target = np.ones(n)
        if traffic.s.size:
            cj = traffic.s - traffic.length / 2
            half_l = (traffic.length + self.length_m) / 2
            half_w = (traffic.width + self.width_m) / 2
            for i in np.flatnonzero(running).tolist():
                side = 1.0 if delta[i] > 0 else -1.0
                ahead = GUARD_LOOKAHEAD_S * max(float(f.w[i]), 1.0)  # on its clock
                q = _quintic_q(min(float(tau[i]) + ahead, float(f.T[i])), 0.0, float(f.T[i]))
                move = max(side * (f.prev[i, 1] + delta[i] * q - x[i, 1]), 0.0)
                beyond = side * (traffic.d - x[i, 1])
                ci = x[i, 0] - self.length_m / 2
                closing = np.where(cj < ci, traffic.v - v[i, 0], v[i, 0] - traffic.v)
                along = np.abs(cj - ci) - half_l < GUARD_LONG_M + np.maximum(
                    closing, 0.0) * GUARD_HORIZON_S
                if np.any(along & (beyond > 0.0) & (beyond - half_w - move < GUARD_LAT_M)):
                    target[i] = 0.0
        if (target < 1.0).any():
            f.paused_steps += 1
        # its heading limit at the member's speed now: a lane change timed at a crawl
        # speeds up once the member is faster, one timed at speed slows down with a
        # member that brakes (it moves sideways no faster than its heading allows)
        for i in np.flatnonzero(running & (target > 0.0)).tolist():
            need = self._lane_change_s(abs(float(delta[i])), float(v[i, 0]))
            if need > 0.0:
                target[i] = min(f.T[i] / need, MAX_WARP)
        rate = self.step / WARP_SLEW_S
        return np.where(running, np.clip(target, f.w - rate, f.w + rate), 1.0)

    def _lane_change_s(self, move: float, speed: float) -> float:
        """How long a member's lateral move of ``move`` [m] takes at ``speed`` [m/s]:
        ``transition_s``, longer where needed to keep its heading within
        MAX_HEADING_DEG of the road's (the quintic's peak rate is 1.875 move / T)."""
        fm = self.cfg
        if not fm.transition_s > 0:
            return 0.0
        return max(fm.transition_s, 1.875 * move / (
            max(speed, 0.5) * math.tan(math.radians(MAX_HEADING_DEG))))

    def _alongside_beyond(self, xi: np.ndarray, d_to: float, traffic: Traffic) -> int:
        """A vehicle alongside (within two lengths) in the lane beyond the target lane:
        it may be changing into the same gap from the other side (SUMO's sublane drivers
        move over gradually), so the lane change waits; -1 when there is none."""
        if not traffic.s.size:
            return -1
        side = 1.0 if d_to > xi[1] else -1.0
        near = np.abs(traffic.s - traffic.length / 2 - (xi[0] - self.length_m / 2)) \
            < 2.0 * self.length_m
        beyond = side * (traffic.d - d_to)
        hit = near & (beyond > 0.0) & (beyond - traffic.width / 2 < self.lane_w * 1.5)
        idx = np.flatnonzero(hit)
        return int(idx[0]) if idx.size else -1

    # -- placing --------------------------------------------------------------------
    def _pose(self, x: np.ndarray, v: np.ndarray):
        return roadjit.pose(self.road, x, v, HEADING_MIN_SPEED_MPS)

    def _place(self, active: list) -> None:
        """Every active formation's vehicles to SUMO: their poses in one compiled call,
        their commands checked at once (actuator.place_many)."""
        n = self.size
        slots = [f.slot for f in active]
        x = self.sim.ps.x.reshape(-1, n, 2)[slots].reshape(-1, 2)
        v = self.sim.ps.v.reshape(-1, n, 2)[slots].reshape(-1, 2)
        place_many([f.actuator for f in active], *self._pose(x, v))

    # -- records --------------------------------------------------------------------
    def _record(self, t: float, active: list) -> None:
        sim = self.sim
        held = sim.delay.peek() if sim.plant.delay_steps else sim.ctrl.u
        ref_x, _ = self.reference_at(np.array([t]))
        for f in active:
            rows = slice(f.slot * self.size, (f.slot + 1) * self.size)
            x, v = sim.ps.x[rows], sim.ps.v[rows]
            X, Y, ang, _ = self._pose(x, v)
            lanes = self.road.lane_index_at(x[:, 1])
            u = np.clip(held[rows], -sim.plant.q_star, sim.plant.q_star)
            self.rows.append((t, f.id, f.ids, x.copy(), v.copy(), ref_x[0, rows].copy(),
                              u.copy(), np.asarray(X), np.asarray(Y), np.asarray(ang),
                              np.asarray(lanes)))

    def _comfort(self, active: list) -> None:
        """Jerk of the motion each vehicle drives (its acceleration from one SUMO step to
        the next), its lateral speed and heading, its footprint gaps to the members.

        Every active formation at once, (F, members, 2): the same element-wise operations
        as one formation at a time, each formation's maxima and means over its own
        members (a handful of NumPy calls a step instead of a dozen per formation)."""
        if not active:
            return
        n, step = self.size, self.step
        slots = [f.slot for f in active]
        X = self.sim.ps.x.reshape(-1, n, 2)[slots]  # copies: (F, n, 2)
        V = self.sim.ps.v.reshape(-1, n, 2)[slots]
        seen = [k for k, f in enumerate(active) if f.last_acc is not None]
        if seen:
            acc = (V[seen] - np.array([active[k].last_v for k in seen])) / step
            jerked = [q for q, k in enumerate(seen) if active[k].jerk_n]
            if jerked:  # jerk from the second acceleration on
                last = np.array([active[seen[q]].last_acc for q in jerked])
                j = (acc[jerked] - last) / step
                j2 = (j ** 2).sum(axis=2)
                peak = np.sqrt(j2).max(axis=1).tolist()
                for r, q in enumerate(jerked):
                    f = active[seen[q]]
                    f.jerk_sq += j2[r]
                    f.peak_jerk = max(f.peak_jerk, peak[r])
            for q, k in enumerate(seen):
                f = active[k]
                f.jerk_n += 1
                f.last_acc = acc[q]
        lat = np.abs(V[:, :, 1]).max(axis=1).tolist()
        moving = np.abs(V[:, :, 0]) > HEADING_MIN_SPEED_MPS
        heading = None
        if moving.any():
            head = np.full(moving.shape, -np.inf)
            head[moving] = np.degrees(np.arctan2(np.abs(V[:, :, 1][moving]),
                                                 np.abs(V[:, :, 0][moving])))
            heading = head.max(axis=1).tolist()
            any_moving = moving.any(axis=1).tolist()
        if n > 1:
            dx = np.abs(X[:, :, None, 0] - X[:, None, :, 0]) - self.length_m
            dy = np.abs(X[:, :, None, 1] - X[:, None, :, 1]) - self.width_m
            gap = np.where((dx > 0) & (dy > 0), np.hypot(dx, dy), np.maximum(dx, dy))
            gap[:, np.arange(n), np.arange(n)] = np.inf
            gaps = gap.min(axis=(1, 2)).tolist()
        speeds = V[:, :, 0].mean(axis=1).tolist()
        cruise = self.cfg.cruise_mps
        for k, f in enumerate(active):
            if f.last_acc is None:
                f.last_acc = np.zeros_like(V[k])
            f.last_v = V[k]
            f.peak_lat = max(f.peak_lat, lat[k])
            if heading is not None and any_moving[k]:
                f.peak_heading = max(f.peak_heading, heading[k])
            if n > 1:
                f.min_gap = min(f.min_gap, gaps[k])
            speed = speeds[k]
            ideal = min(cruise, self.speed_limit(f.s))
            f.distance_m += speed * step
            f.time_loss_s += max(1.0 - speed / ideal, 0.0) * step
            f.steps_driven += 1

    # -- leaving and entering -------------------------------------------------------
    def _leave(self, f: Formation, t: float) -> None:
        rows = slice(f.slot * self.size, (f.slot + 1) * self.size)
        counts = self.sim.result.trigger_counts[rows]
        f.counts = counts - f.counts0
        f.triggers = int(f.counts.sum())
        if self.cfg.end == "release":
            f.actuator.release()
        else:
            f.actuator.remove()
        f.status, f.left_s = "left", t
        self._park(f.slot)
        self.slot_of[f.slot] = -1

    def _park(self, slot: int) -> None:
        """An idle slot at rest at the origin (its state reset)."""
        sim = self.sim
        rows = slice(slot * self.size, (slot + 1) * self.size)
        for arr in sim.fleet.arrays()[:-1]:
            arr[rows] = 0.0
        sim.delay.buffer[:, rows] = 0.0

    def _free(self, f: Formation, s_front: float, d: np.ndarray, speed: float,
              ids: list, S: np.ndarray, D: np.ndarray, V: np.ndarray, L: np.ndarray,
              W: np.ndarray) -> bool:
        """Whether a formation entering with its front at ``s_front`` and its slots at
        lateral ``d`` leaves every vehicle beside its slots the gap the supervisor's rule
        asks: a vehicle that overlaps any slot laterally must be ahead of the foremost
        of those slots (from its front to the vehicle's rear) or behind the rearmost
        (from the vehicle's front to its rear), each gap at least
        :func:`~sumo_formation.supervisor.required_gap` of the closing speed; one between
        or beside them (in the formation's footprint) is never free."""
        if not len(ids):
            return True
        cfg = self.sup_cfg
        front = s_front + self.entry_offsets(f)[:, 0]
        lat = np.abs(D[None, :] - d[:, None]) < (W[None, :] + self.width_m) / 2 + 0.3
        near = lat.any(axis=0)
        if not near.any():
            return True
        big = np.where(lat, front[:, None], -np.inf).max(axis=0)[near]
        small = np.where(lat, front[:, None], np.inf).min(axis=0)[near] - self.length_m
        S, L, V = S[near], L[near], V[near]
        ok_ahead = (S - L - big) >= required_gap(speed - V, cfg)
        ok_behind = (small - S) >= required_gap(V - speed, cfg)
        return bool((ok_ahead | ok_behind).all())

    def entry_offsets(self, f: Formation) -> np.ndarray:
        """The offsets a formation enters with: a ramp formation in single file in the
        ramp's lane, a main one in its final layout in its lane."""
        n = self.size
        if f.origin == "ramp":
            k = np.arange(n, dtype=float)
            return np.stack([-k * self.cfg.spacing_m, np.full(n, self.ramp["d"])], axis=1)
        off = self.final.copy()
        off[:, 1] += self.lane_d
        return off

    def _enter(self, t: float) -> None:
        if not self.queue or self.queue[0].due_s > t + 1e-9:
            return
        free_slots = np.flatnonzero(self.slot_of < 0).tolist()
        veh = self.conn.vehicle
        others = None
        waiting = []
        for f in list(self.queue):
            if f.due_s > t + 1e-9:
                break
            if not free_slots and not self.native:
                waiting.append(f)
                continue
            if others is None:
                ids = list(veh.getIDList())
                xy = np.array([veh.getPosition(v) for v in ids], dtype=float).reshape(-1, 2)
                S, D = to_road(self.road, xy[:, 0], xy[:, 1]) if ids else (np.zeros(0),) * 2
                V = np.array([veh.getSpeed(v) for v in ids], dtype=float)
                LW = np.array([self._dims(v) for v in ids], dtype=float).reshape(-1, 2)
                others = [ids, S, D, V, LW[:, 0], LW[:, 1]]
            offs = self.entry_offsets(f)
            # the rearmost slot ENTRY_CLEAR_M past the route's start: clear of where SUMO
            # inserts its own vehicles in the same step (unseen by the check below)
            s_front = (self.ramp["start_s"] if f.origin == "ramp" else 0.0) - offs[-1, 0] \
                + self.length_m + ENTRY_CLEAR_M
            limit = self.speed_limit(s_front)
            speed = min(self.cfg.entry_speed_mps or self.cfg.cruise_mps, limit)
            if not self._free(f, s_front, offs[:, 1], speed, *others):
                waiting.append(f)
                continue
            self.queue.remove(f)
            slot = free_slots.pop(0) if not self.native else -1
            self._insert(f, slot, s_front, offs, speed, t)
            # the new vehicles are traffic for the next one entering this step
            X = s_front + offs[:, 0]
            others[0] = others[0] + list(f.ids)
            others[1] = np.concatenate([others[1], X])
            others[2] = np.concatenate([others[2], offs[:, 1]])
            others[3] = np.concatenate([others[3], np.full(self.size, speed)])
            others[4] = np.concatenate([others[4], np.full(self.size, self.length_m)])
            others[5] = np.concatenate([others[5], np.full(self.size, self.width_m)])

    def _insert(self, f: Formation, slot: int, s_front: float, offs: np.ndarray,
                speed: float, t: float) -> None:
        sim, conn = self.sim, self.conn
        f.entered_s, f.status = t, "driving"
        f.jerk_sq = np.zeros(self.size)
        f.lag, f.lag_rate = np.zeros(self.size), np.zeros(self.size)
        self.t_lead = t
        f.s, f.v, f.a = s_front, speed, 0.0
        f.prev = f.cur = offs
        f.t0, f.T = np.full(self.size, t), np.zeros(self.size)
        f.w, f.w_next = np.ones(self.size), np.ones(self.size)
        target = (self.final_ramp if f.origin == "ramp" else self.final).copy()
        target[:, 1] += self.lane_d
        if f.origin == "ramp":
            # merge in single file into lane 0 (front to back), spread into the layout's
            # lanes where it keeps its places, then close up (at speed)
            merged = offs.copy()
            merged[:, 1] = float(self.road.lane_centre_d(0))
            spread = merged.copy()
            spread[:, 1] = target[:, 1]
            f.pending = [("merge", merged)]
            if not np.allclose(spread, merged):
                f.pending.append(("spread", spread))
            if not np.allclose(target, spread):
                f.pending.append(("close", target))
            f.merge_s = self.ramp["merge_s"] + self.cfg.merge_after_m
            f.lane_end_s = self.ramp["end_s"]
        else:
            f.pending = []
            f.formed_s = t
        route = "formation_ramp" if f.origin == "ramp" else "formation"
        x = np.stack([s_front + offs[:, 0], offs[:, 1]], axis=1)
        v = np.zeros((self.size, 2))
        v[:, 0] = speed
        X, Y, ang, spd = self._pose(x, v)
        lanes = [0 if f.origin == "ramp" else int(self.road.lane_index_at(float(d)))
                 for d in offs[:, 1]]
        if self.native:
            self._insert_native(f, route, X, Y, ang, speed, lanes)
            return
        f.slot = slot
        self.slot_of[slot] = f.index
        rows = slice(slot * self.size, (slot + 1) * self.size)
        sim.ps.x[rows] = x
        sim.ps.v[rows] = v
        ref_x, ref_v = self.reference_at(np.array([t]))
        st = ctl.init_state(x, v, ref_x[0, rows], ref_v[0, rows], len(sim.law.centres), sim.law)
        for name in ("psi1", "psi2", "xs", "vs", "eta1", "eta2", "h_hat", "w_hat", "u"):
            getattr(sim.ctrl, name)[rows] = getattr(st, name)
        # the held command and the delay line start at what holds the speed (drag)
        hold = np.zeros((self.size, 2))
        hold[:, 0] = sim.plant.drag_k[rows, 0] * speed * speed
        sim.ctrl.u[rows] = hold
        sim.delay.buffer[:, rows] = hold
        f.counts0 = sim.result.trigger_counts[rows].copy()
        act = FormationActuator(conn, f.ids, "formation", route)
        act.insert(X, Y, ang, spd, lane=np.asarray(lanes))
        f.actuator = act
        veh = conn.vehicle
        for vid in f.ids:
            self.dims[vid] = (self.length_m, self.width_m)
        # one circle around the first member holding every member's (members held back
        # may be far behind: _context widens it); _traffic keeps each member's own
        f.ctx_pad_m = _context_pad(float(np.hypot(*(offs - offs[0]).T).max()))
        veh.subscribeContext(f.ids[0], tc.CMD_GET_VEHICLE_VARIABLE,
                             CONTEXT_RANGE_M + f.ctx_pad_m, (tc.VAR_POSITION, tc.VAR_SPEED))

    # -- native (SUMO-driven) formations ---------------------------------------------
    def _insert_native(self, f: Formation, route: str, X, Y, ang, speed: float,
                       lanes: list) -> None:
        veh = self.conn.vehicle
        vtype = f"formation_{self.cfg.control}"
        for i, vid in enumerate(f.ids):
            veh.add(vid, route, typeID=vtype, depart="now", departLane=str(lanes[i]),
                    departPos="base", departSpeed=repr(float(speed)))
            veh.moveToXY(vid, "", -1, float(X[i]), float(Y[i]), float(ang[i]), keepRoute=1)
            veh.setMaxSpeed(vid, self.cfg.cruise_mps)
            self.dims[vid] = (self.length_m, self.width_m)
        f.pending = []
        f.formed_s = f.entered_s

    def _native_books(self, t: float) -> None:
        self.arrived.update(self.conn.simulation.getArrivedIDList())
        for f in self.formations:
            if f.status == "driving" and all(v in self.arrived for v in f.ids):
                f.status, f.left_s = "left", t

    # ------------------------------------------------------------------ the end
    def finish(self, t: float) -> None:
        for f in self.formations:
            if f.status == "driving" and not self.native:
                rows = slice(f.slot * self.size, (f.slot + 1) * self.size)
                f.counts = self.sim.result.trigger_counts[rows] - f.counts0
                f.triggers = int(f.counts.sum())
            elif f.status == "waiting":
                f.status = "not entered"

    def formations_table(self) -> pd.DataFrame:
        rows = []
        for f in self.formations:
            left = f.left_s if f.status == "left" else math.nan
            travel = left - f.entered_s if f.status == "left" else math.nan
            drive_s = f.steps_driven * self.step
            rms = (math.sqrt(float(f.jerk_sq.sum()) / (self.size * max(f.jerk_n - 1, 1)))
                   if f.jerk_sq is not None and f.jerk_n > 1 else math.nan)
            rows.append({
                "formation": f.id, "vehicles": self.size, "origin": f.origin,
                "due_s": f.due_s, "entered_s": f.entered_s,
                "insert_wait_s": f.entered_s - f.due_s,
                "formed_s": f.formed_s if not f.formed_s > left else math.nan,
                "left_s": left, "status": f.status, "travel_time_s": travel,
                "distance_m": f.distance_m if not self.native else math.nan,
                "mean_speed_mps": f.distance_m / drive_s if drive_s and not self.native
                else math.nan,
                "time_loss_s": f.time_loss_s if not self.native else math.nan,
                "triggers": f.triggers if not self.native else math.nan,
                "rate_10ms_pct": (100.0 * (1.0 - f.triggers / (2 * self.size * drive_s / 0.01))
                                  if drive_s and not self.native else math.nan),
                "lane_changes": f.lane_changes, "lane_change_waits": f.waits,
                "lane_change_paused_s": round(f.paused_steps * self.step, 9),
                "governed_s": round(f.governed_steps * self.step, 9),
                "rms_jerk_mps3": rms,
                "peak_jerk_mps3": f.peak_jerk if f.jerk_n > 1 else math.nan,
                "peak_lateral_speed_mps": f.peak_lat if f.steps_driven else math.nan,
                "peak_heading_deg": f.peak_heading if f.steps_driven else math.nan,
                "switches_per_s": (f.triggers / (self.size * drive_s) if drive_s
                                   and not self.native else math.nan),
                "min_gap_m": f.min_gap if math.isfinite(f.min_gap) else math.nan,
                "held_s": round(f.intrusions * self.step, 9)})
        return pd.DataFrame(rows, columns=list(FORMATION_COLUMNS))

    def vehicles_table(self) -> pd.DataFrame:
        if not self.rows:
            return pd.DataFrame(columns=list(VEHICLE_COLUMNS))
        parts = []
        for t, fid, ids, x, v, ref, u, X, Y, ang, lanes in self.rows:
            n = len(ids)
            parts.append(np.column_stack([np.full(n, t), x, v, ref, u, X, Y, ang, lanes]))
        arr = np.concatenate(parts)
        meta_f = [fid for t, fid, ids, *_ in self.rows for _ in ids]
        meta_v = [vid for t, fid, ids, *_ in self.rows for vid in ids]
        df = pd.DataFrame(arr, columns=["time_s", "x_m", "y_m", "vx_mps", "vy_mps", "ref_x_m",
                                        "ref_y_m", "ux_mps2", "uy_mps2", "X_m", "Y_m",
                                        "angle_deg", "lane"])
        df.insert(1, "formation", meta_f)
        df.insert(2, "vehicle", meta_v)
        df["lane"] = df["lane"].astype(int)
        df["time_s"] = df["time_s"].round(9)
        return df[list(VEHICLE_COLUMNS)]


@njit(cache=True, nogil=True, error_model="numpy")
def _quintic1(t, t0, T):
    """``leader.ramp``'s path ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its rate at
    time ``t`` of a transition starting at ``t0`` (inf: not started) over ``T`` [s] (0: a
    step at ``t0``), in compiled code: ``(q, dq)``, the same operations in the same order
    as the NumPy formulation over arrays it replaced (tests/sumo/test_demand.py
    ``_quintic``), so the same bits."""
    step = not T > 0
    den = 1.0 if step else T
    tau = (t - t0) / den
    tau = (tau if tau <= 1.0 else 1.0) if tau > 0.0 else 0.0
    dq = tau * tau * (30.0 + tau * (-60.0 + 30.0 * tau)) / den \
        if (tau > 0 and tau < 1 and not step) else 0.0
    q = (1.0 if t >= t0 else 0.0) if step else \
        tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    return q, dq


@njit(cache=True, nogil=True, error_model="numpy")
def _reference_block(ts, t_now, step, SVA, T0, TT, warped, W, WN, P, CUR, LAG, LR, slots,
                     ref_x, ref_v):
    """:meth:`Demand.reference_at` for the formations in ``slots``: each one's cruising
    leader (``SVA``: s, v, a at ``t_now``) plus its offsets at every time of ``ts``,
    written into the slots' rows of ``ref_x`` / ``ref_v`` (K, slots x members, 2)."""
    N = T0.shape[1]
    for i in range(slots.shape[0]):
        r0 = slots[i] * N
        S, V, A = SVA[i, 0], SVA[i, 1], SVA[i, 2]
        for k in range(ts.shape[0]):
            h = ts[k] - t_now
            s = S + V * h + 0.5 * A * h * h
            v = V + A * h
            for m in range(N):
                if warped[i]:  # the clock runs at w (linear in h) over the step
                    dw = (WN[i, m] - W[i, m]) / step
                    tau = (t_now - T0[i, m]) + W[i, m] * h + 0.5 * dw * h * h
                    q, dq = _quintic1(tau, 0.0, TT[i, m])
                    dq = dq * (W[i, m] + dw * h)
                else:
                    q, dq = _quintic1(ts[k], T0[i, m], TT[i, m])
                d0 = CUR[i, m, 0] - P[i, m, 0]
                d1 = CUR[i, m, 1] - P[i, m, 1]
                back = LAG[i, m] + LR[i, m] * h
                ref_x[k, r0 + m, 0] = s + (P[i, m, 0] + d0 * q) - back
                ref_x[k, r0 + m, 1] = P[i, m, 1] + d1 * q
                ref_v[k, r0 + m, 0] = d0 * dq + (v - LR[i, m])
                ref_v[k, r0 + m, 1] = d1 * dq


#: The constants _speed_and_hold_back takes (arguments, so that numba's cache never
#: keeps old values): SPEED_TAU_S, BRAKE_MARGIN, LAG_CATCH_S, RELEASE_MPS,
#: LANE_END_MARGIN_M.
_HOLD_CONSTS = (SPEED_TAU_S, BRAKE_MARGIN, LAG_CATCH_S, RELEASE_MPS, LANE_END_MARGIN_M)


@njit(cache=True, nogil=True)
def _np_max(a, b):
    """``np.maximum`` of two floats (a NaN in either gives NaN)."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True)
def _np_min(a, b):
    """``np.minimum`` of two floats (a NaN in either gives NaN)."""
    return a if (a <= b or a != a) else b


@njit(cache=True, nogil=True)
def _py_max(a, b):
    """Python's ``max(a, b)``: ``b`` only if it is greater (a NaN ``a`` stays)."""
    return b if b > a else a


@njit(cache=True, nogil=True)
def _py_min(a, b):
    """Python's ``min(a, b)``: ``b`` only if it is smaller."""
    return b if b < a else a


@njit(cache=True, nogil=True)
def _np_clip(a, lo, hi):
    """``np.clip`` of a float: numpy's max-then-min, a NaN ``a`` kept, NaN bounds
    giving NaN."""
    m = a if a != a else (a if a > lo else lo)
    return m if m != m else (m if m < hi else hi)


@njit(cache=True, nogil=True)
def _speed_and_hold_back(x, v, v_allow, lead, gap, t_s, t_d, t_w, t_v, target, f_v, f_s,
                         lane_end_s, ramp_d, lag, lag_rate, order, width_m, lane_w,
                         standstill, headway, slow_rate, release_rate, decel, accel,
                         spacing, step, decel_limit, consts):
    """The leader's acceleration and the members' hold-back rates of the coming step
    (Demand._decide after the lane change: the governor's verdict ``v_allow``, ``lead``,
    ``gap`` given), in one compiled call. Returns the acceleration [m/s^2], whether the
    governor or the gaps set it, the new lag rates [m/s] and whether a member is held.

    The leader's speed: the set speed and the road's limit (``target``), the governor
    over the members (each one's corridor from where it is to its slot); a member behind
    a vehicle cut in between members (its leader a foreign vehicle with another member
    ahead of it in its lane), or (not the first) still on an acceleration lane that
    ends, does not slow the formation: its slot is held back instead. Hold-back: a
    member with a speed cap drives at most that, every member behind it in its lane
    (``order``: the members front to rear, NumPy's argsort) falls back with it; a free
    one closes up again (at most RELEASE_MPS faster than its slot, never faster than
    the governor allows it behind the vehicle ahead of it) until its slot is its own.

    The operations are those of the NumPy formulation this replaced, element by
    element and in the same order (NumPy's and Python's min/max/clip each as
    ``_np_*`` / ``_py_*``): the same doubles."""
    tau_s, brake_margin, catch_s, release_mps, end_margin = consts
    n = x.shape[0]
    governed = False
    brake = 0.0  # the deceleration a member needs not to close on its leader [m/s^2]
    cap = np.full(n, np.inf)  # the most a member may drive [m/s]
    if t_s.shape[0]:
        for i in range(n):  # a vehicle cut in between members: the member's cap
            j = lead[i]
            if j < 0:
                continue
            cut = False
            for k in range(n):
                if x[k, 0] > t_s[j] and abs(x[k, 1] - t_d[j]) < (width_m + t_w[j]) / 2:
                    cut = True
            if cut:
                room = _py_max(gap[i] - standstill, 0.0)
                cap[i] = _py_min(room / _py_max(headway, 1e-3),
                                 math.sqrt(t_v[j] ** 2 + 2.0 * slow_rate * room))
    if not math.isnan(lane_end_s) and f_s < lane_end_s + n * spacing:
        # a member still (by more than half) on the acceleration lane stops before its
        # end, also while its lane change runs
        for k in range(n):
            if x[k, 1] < ramp_d / 2:
                room = _np_max(lane_end_s - end_margin - x[k, 0], 0.0)
                cap[k] = _np_min(cap[k], math.sqrt(2.0 * decel * room))
    if np.isfinite(cap[0]) and cap[0] < target:  # the first member's limits are the leader's
        target, governed = cap[0], True
    lim = v_allow[0]
    for k in range(1, n):
        if not np.isfinite(cap[k]):
            lim = _np_min(lim, v_allow[k])
    if lim < target:
        target, governed = lim, True
    need_max, has = 0.0, False
    for k in range(n):  # kinematics: match the leader's speed within the gap left
        if lead[k] >= 0 and (k == 0 or not np.isfinite(cap[k])):
            vi, vl = v[k, 0], t_v[lead[k]]
            room = _np_max(gap[k] - standstill, 0.5)
            need = (vi * vi - vl * vl) / (2.0 * room) if vi > vl else 0.0
            need_max = need if not has else _np_max(need_max, need)
            has = True
    if has:
        brake = need_max * brake_margin
    a = (target - f_v) / tau_s
    f_a = _py_min(_py_max(a, -(slow_rate if governed else decel)), accel)
    if brake > 0.0 and brake > -f_a:  # more than the governor asks: what the gap needs
        f_a = -_py_min(brake, decel_limit)
        governed = True
    if f_v + f_a * step < 0:
        f_a = -f_v / step
    # the hold-back: the coming step's rate at which each member's slot falls back
    v_next = f_v + f_a * step  # the formation's speed at the end of the coming step
    want = np.empty(n)
    held = False
    for k in range(n):
        c = cap[k] if k > 0 else np.inf  # the first member's cap is the leader's
        if np.isfinite(c):
            held = True
            want[k] = _np_max(v_next - c, 0.0)
        else:
            want[k] = -_np_min(_np_min(release_mps, lag[k] / step),
                               _np_max(v_allow[k] - v_next, 0.0))
    # "in its lane": within a lane's width and a vehicle's of it, so that a member
    # changing lanes (between the two) counts in both
    near = width_m + lane_w
    for a_ in range(n):  # members behind a held one fall back with it
        i = order[a_]
        if want[i] > 0:
            for b in range(a_ + 1, n):
                k = order[b]
                if abs(x[k, 1] - x[i, 1]) < near:
                    want[k] = _py_max(want[k], want[i])
    # the slot's braking and the formation's together within the plant's bound, giving
    # back at the governor's release rate, never a slot that drives backwards
    up = _py_max(decel_limit - _py_max(-f_a, 0.0), 0.0) * step
    down = release_rate * step
    top = _py_max(v_next, 0.0)
    rate = np.empty(n)
    for k in range(n):
        r = _np_clip(want[k], lag_rate[k] - down, lag_rate[k] + up)
        rate[k] = _np_clip(r, -lag[k] / step, top)
    # a member never falls back less than one ahead of it in its lane (its slot would
    # close on that one's): at least the same rate, and a smaller lag caught up over
    # LAG_CATCH_S
    for a_ in range(n):
        i = order[a_]
        for b in range(a_ + 1, n):
            k = order[b]
            if abs(x[k, 1] - x[i, 1]) < near:
                need = rate[i] + _py_max(lag[i] - lag[k], 0.0) / catch_s
                rate[k] = _py_min(_py_max(rate[k], need), top)
    return f_a, governed, rate, held


def _context_pad(spread_m: float) -> float:
    """The pad of a formation's context circle [m] for members at most ``spread_m`` from
    the first: 1 m more (SUMO's and this package's roundings of the same distances),
    rounded up to CONTEXT_PAD_STEP_M."""
    return math.ceil((spread_m + 1.0) / CONTEXT_PAD_STEP_M) * CONTEXT_PAD_STEP_M


def _quintic_q(t: float, t0: float, T: float) -> float:
    """:func:`_quintic1`'s path of one time, start and duration (Python floats): the same
    operations in the same order on the same doubles, so the same bits, without a
    dozen NumPy calls on one-element arrays (it runs for every formation and step)."""
    if not T > 0:  # a step at t0 (NaN too)
        return float(t >= t0)
    tau = (t - t0) / T
    tau = (tau if tau < 1.0 else 1.0) if tau > 0.0 else 0.0
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


def _edge_speeds(road: RoadFrame) -> Callable[[float], float]:
    """The road's speed limit at a route position [m/s] (the fastest lane of the edge)."""
    from .netread import load_net

    net = load_net(road.net_file, list(road.route_edges))
    speeds = [max(ln.getSpeed() for ln in net.getEdge(e).getLanes()) for e in road.route_edges]

    index = road.edge_index_of

    def limit(s: float) -> float:
        return float(speeds[index(s)])

    return limit


# --------------------------------------------------------------------------- the run
@dataclass
class TrafficRun:
    """What :func:`run_traffic` returns: the tables and the summary, written by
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

    def summary(self) -> dict:
        fm, trips = self.formations, self.trips
        entered = fm[fm.status != "not entered"]
        done = fm[fm.status == "left"]
        per_class = {}
        for cls, g in trips.groupby("class"):
            per_class[cls] = {
                "vehicles": int(len(g)),
                "mean_travel_time_s": _r(g.travel_time_s.mean()),
                "mean_time_loss_s": _r(g.time_loss_s.mean()),
                "co2_g_per_km": _r(1000.0 * g.co2_g.sum() / g.route_length_m.sum())
                if g.route_length_m.sum() > 0 else None,
                "nox_g_per_km": _r(1000.0 * g.nox_g.sum() / g.route_length_m.sum())
                if g.route_length_m.sum() > 0 else None,
                "fuel_g_per_km": _r(1000.0 * g.fuel_g.sum() / g.route_length_m.sum())
                if g.route_length_m.sum() > 0 else None}
        col = self.collisions
        form_ids = {f"F{k}.{m}" for k in range(len(fm)) for m in range(int(fm.vehicles.max())
                                                                          if len(fm) else 0)}
        involving = 0
        if len(col):
            involving = int((col.collider.isin(form_ids) | col.victim.isin(form_ids)).sum())
        comfort = {}
        for key in ("rms_jerk_mps3", "peak_jerk_mps3", "peak_lateral_speed_mps",
                    "peak_heading_deg", "switches_per_s"):
            vals = entered[key].dropna()
            comfort[key] = {"mean": _r(vals.mean()), "max": _r(vals.max())} if len(vals) else None
        return {
            "status": self.status, "message": self.message,
            "mode": "formations in the demand", "control": self.sc.formations.control,
            "simulated_time_s": self.sc.duration_s, "sumo_end_time_s": self.sumo_time_s,
            "formations": {"due": int(len(fm)), "entered": int(len(entered)),
                           "completed": int(len(done)),
                           "mean_insert_wait_s": _r(entered.insert_wait_s.mean()),
                           "mean_travel_time_s": _r(done.travel_time_s.mean()),
                           "mean_speed_mps": _r(done.mean_speed_mps.mean()),
                           "lane_changes": int(entered.lane_changes.sum()),
                           "lane_change_waits": int(entered.lane_change_waits.sum()),
                           "governed_s": _r(entered.governed_s.sum()),
                           "min_gap_m": _r(entered.min_gap_m.min())},
            "comfort": comfort, "classes": per_class,
            "stop_and_go": stop_and_go(self.flow),
            "collisions": {"total": int(len(col)), "involving_formation": involving},
            "wall_time_s": round(self.wall_time_s, 3), "timing": self.timing,
            "sumo": {"sumo_start_s": self.sumo_start_s, "sumo_dir": "sumo"},
            "scenario": self.sc.to_dict(), "versions": versions()}

    def write(self, out: str | Path) -> Path:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        for name, frame in (("formations.csv", self.formations),
                            ("vehicles.csv", self.vehicles), ("triggers.csv", self.triggers),
                            ("trips.csv", self.trips), ("flow.csv", self.flow),
                            ("traffic.csv", self.traffic), ("collisions.csv", self.collisions)):
            write_csv(out / name, frame)
        atomic_write(out / "summary.json",
                     lambda f: f.write(json.dumps(jsonable(self.summary()), indent=2) + "\n"))
        return out


def _r(x) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else round(x, 6)


def stop_and_go(flow: pd.DataFrame, threshold_mps: float = 60 / 3.6) -> dict:
    """Per station: the spread of the interval speeds over all lanes (flow-weighted mean
    speed per interval; standard deviation over the intervals) and the number of speed
    drops: intervals whose speed falls below ``threshold_mps`` (60 km/h) after one at or
    above it (a breakdown of the flow)."""
    out = {}
    if not len(flow):
        return out
    for st, g in flow.groupby("station"):
        per = g.groupby("begin_s").apply(
            lambda h: np.average(h.speed_mps.clip(lower=0), weights=h.flow_vph)
            if (h.flow_vph > 0).any() and (h.speed_mps >= 0).any() else np.nan,
            include_groups=False).dropna()
        drops = int(((per.shift(1) >= threshold_mps) & (per < threshold_mps)).sum())
        out[str(int(st))] = {"station_m": float(g.station_m.iloc[0]),
                             "mean_speed_mps": _r(per.mean()) if len(per) else None,
                             "speed_std_mps": _r(per.std()) if len(per) > 1 else None,
                             "drops_below_60kmh": drops,
                             "mean_flow_vph": _r(g.groupby("begin_s").flow_vph.sum().mean())}
    return out


#: SUMO vehicle classes (vClass) as the trip classes of trips.csv and summary.json.
TRIP_CLASSES = {"passenger": "car", "private": "car", "taxi": "car", "evehicle": "car",
                "truck": "truck", "trailer": "truck", "delivery": "truck",
                "bus": "bus", "coach": "bus"}


def trip_class(vclass: str) -> str:
    """A vehicle's class in trips.csv: TRIP_CLASSES, else its SUMO vClass itself."""
    return TRIP_CLASSES.get(vclass, vclass or "car")


def trips_table(tripinfo: Path, formation_ids: dict[str, str],
                vclasses: dict[str, str] | None = None) -> pd.DataFrame:
    """One row per vehicle of SUMO's tripinfo.xml (emissions with the emission device);
    ``vclasses``: vType id -> SUMO vClass (the class of a vehicle not in a formation;
    without it, ``truck`` where its vType id says so, else ``car``)."""
    import xml.etree.ElementTree as ET

    rows = []
    if tripinfo.is_file():
        for _, el in ET.iterparse(tripinfo, events=("end",)):
            if el.tag != "tripinfo":
                continue
            em = el.find("emissions")
            vid = el.get("id")
            vtype = el.get("vType", "")
            fid = formation_ids.get(vid, "")
            if fid:
                cls = "formation"
            elif vclasses is not None and vtype in vclasses:
                cls = trip_class(vclasses[vtype])
            else:
                cls = "truck" if "truck" in vtype else "car"
            g = (lambda k: float(em.get(k)) / 1000.0 if em is not None and em.get(k) else
                 math.nan)  # mg -> g
            rows.append((vid, cls, fid, vtype, float(el.get("depart")),
                         float(el.get("arrival", "-1")), float(el.get("duration")),
                         float(el.get("routeLength")), float(el.get("timeLoss")),
                         float(el.get("waitingTime")), float(el.get("departDelay")),
                         g("CO2_abs"), g("NOx_abs"), g("fuel_abs")))
            el.clear()
    return pd.DataFrame(rows, columns=list(TRIP_COLUMNS))


def run_traffic(sc: Scenario, out_dir: str | Path, *,
                progress: Callable[[float], None] | None = None,
                heartbeat: np.ndarray | None = None) -> TrafficRun:
    """Run a scenario with ``[formations]``: SUMO with its background (and ramp) demand,
    the warm-up, then ``simulation.duration_s`` with formations entering and leaving."""
    from .cosim import (StoppedInWarmup, flow_table, open_session, shifted, steps,
                        traffic_table, warm_up, warmup_time_s, write_inputs)
    from .session import stderr_to_file

    start = time.perf_counter()
    fm = sc.formations
    road = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                              sc.road.start_m)
    sumo_dir = Path(out_dir) / "sumo"
    sumo_dir.mkdir(parents=True, exist_ok=True)
    size = len(sc.vehicles)
    due = entry_times(sc)
    tr = sc.traffic
    total = tr.demand_vph + tr.ramp_demand_vph
    # a share of the demand travels in formations: the background keeps the rest
    # (control "none": the same share stays in the background: keep = 1)
    keep = 1.0 - fm.share if fm.share and fm.control != "none" else 1.0
    keep = min(max(keep, 0.0), 1.0)
    length, width = sc.metrics.footprint_m
    natives = ()
    if fm.control in ("cacc", "acc"):
        # SUMO's CACC / ACC on the same vehicles; the CACC's time gap as the study's
        # native variant sets it (0.6 s), the ACC's SUMO's default (1 s)
        natives = (trf.VehicleTypeSpec(
            id=f"formation_{fm.control}", length_m=length, width_m=width,
            min_gap_m=1.5 if fm.control == "cacc" else 2.5, max_speed_mps=fm.cruise_mps,
            tau_s=0.6 if fm.control == "cacc" else 1.0, sigma=0.0, speed_dev=0.0,
            car_follow_model=fm.control.upper(), color="0,0.6,1",
            params={"has.fcd.device": "true"}),)
    # the formation vehicles as SUMO's drivers should expect them to brake: as hard as the
    # leader may (DECEL_SHARE_OF_QSTAR q*), at most q* (a lane changer judges its gap in
    # front of one by its vType's decel)
    q_star = sc.plant.saturation_mps2
    ftype = replace(trf.formation_vtype(length_m=length, width_m=width),
                    decel_mps2=DECEL_SHARE_OF_QSTAR * q_star, emergency_decel_mps2=q_star)
    ramp_route = ((("formation_ramp", ramp_formation_route(sc, road), ()),)
                  if sc.traffic.ramp_route else ())
    safepoint.check()  # a signal noted while the network was read (safepoint.py)
    routes, adds, layout = write_inputs(sc, sumo_dir, road, keep=keep, vtypes_more=natives,
                                        formation_type=ftype, routes_more=ramp_route)
    # the user's own SUMO setup (sumo.config, route and additional files) as run_cosim
    session = open_session(sc, sumo_dir, routes, adds)
    options = session.options
    n_warm, n_run = steps(sc)
    beat = heartbeat if heartbeat is not None else np.zeros(2)
    status, message = "finished", ""
    demand = None
    t_run = time.perf_counter()
    with stderr_to_file(sumo_dir / "console.log"), session as sess:
        try:
            warm_up(sess, n_warm, beat, progress, n_warm + n_run)
            demand = Demand(sc, sess.conn, road, options.step_length_s)
            demand.start()
            demand._enter(0.0)
            t_run = time.perf_counter()
            beat[0], beat[1] = 2, 0
            for k in range(n_run - 1):
                sess.step()
                demand.on_step()
                beat[1] = k + 1
                if progress is not None and k % 50 == 0:
                    progress((n_warm + k) / (n_warm + n_run))
        except KeyboardInterrupt:
            status = "interrupted"
            if demand is None:  # SUMO's outputs so far, and when (as run_cosim)
                at = warmup_time_s(options, beat)
                raise StoppedInWarmup(status, f"interrupted in the warm-up at SUMO time "
                                      f"{at:.3f} s, before the formations entered", at,
                                      time.perf_counter() - start) from None
            message = f"interrupted at t = {demand.t:.3f} s"
        except SumoError as exc:
            if demand is None and not isinstance(exc, SumoStepError):
                raise  # the formations could not enter: bad input
            if demand is None:  # a SUMO step failed in the warm-up: its record is kept
                at = warmup_time_s(options, beat)
                raise StoppedInWarmup("failed", f"{exc} (in the warm-up at SUMO time "
                                      f"{at:.3f} s)", at, time.perf_counter() - start) from None
            status, message = "failed", f"{exc} (at t = {demand.t:.3f} s)"
        sumo_t, vclasses = 0.0, None
        try:  # SUMO's clock and its vehicle classes, if SUMO still answers
            sumo_t = float(sess.conn.simulation.getTime())
            vt = sess.conn.vehicletype
            vclasses = {t: vt.getVehicleClass(t) for t in vt.getIDList()}
        except Exception:  # noqa: BLE001 - a dead SUMO: the classes from the vType ids
            pass
    t_end = time.perf_counter()
    demand.finish(demand.t)
    t0 = demand.t0_sumo
    fids = {vid: f.id for f in demand.formations for vid in f.ids}
    trips = trips_table(sumo_dir / "tripinfo.xml", fids, vclasses)
    trig = _triggers_table(demand)
    return TrafficRun(
        sc, status, message, demand.formations_table(), demand.vehicles_table(), trig,
        trips, flow_table(sumo_dir, layout, t0), traffic_table(sumo_dir, t0),
        shifted(det.read_collisions(sumo_dir / "collisions.xml"), t0, ("time_s",)),
        sumo_dir, time.perf_counter() - start,
        {"warmup_s": round(t_run - start, 3), "formation_steps_s": round(t_end - t_run, 3),
         "formations_s": round(demand.wall_s, 3)},
        sumo_t, t0)


#: The columns of triggers.csv in a run with formations in the demand.
TRIGGER_COLUMNS = ("formation", "vehicle", "axis", "triggers", "driven_s", "rate_10ms_pct")


def _triggers_table(demand: Demand) -> pd.DataFrame:
    """Per formation vehicle and axis (and ``both``): its triggers over its time under
    control, and the paper's Rate against 10 ms samples of that time."""
    rows = []
    for f in demand.formations:
        if f.counts is None:
            continue
        driven = round(f.steps_driven * demand.step, 9)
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


def ramp_formation_route(sc: Scenario, road: RoadFrame) -> tuple[str, ...]:
    """The ramp formations' route: ``traffic.ramp_route`` from its last edge before it
    joins ``road.route`` (the edge formations enter on) to its end."""
    ramp = list(sc.traffic.ramp_route)
    k = next((i for i, e in enumerate(ramp) if e in road.route_edges), None)
    if k is None:
        raise ScenarioError(sc.source, "traffic.ramp_route",
                            f"shares no edge with road.route {list(road.route_edges)}")
    if k == 0:
        raise ScenarioError(sc.source, "traffic.ramp_route",
                            "must start before it joins road.route")
    return tuple(ramp[k - 1:])


__all__ = ["Demand", "TrafficRun", "run_traffic", "entry_times", "stop_and_go",
           "FORMATION_COLUMNS", "VEHICLE_COLUMNS", "TRIP_COLUMNS"]
