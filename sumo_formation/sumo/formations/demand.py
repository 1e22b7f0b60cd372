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
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from traci import constants as tc

from ... import controller as ctl
from ...scenario import FormationStep, LeaderSegment, Scenario, Vehicle
from ...supervisor import Traffic, allowed_speed, refusing_vehicle, required_gap
from .. import SumoStepError
from ..actuator import KEEP_ROUTE_ON_ROUTE, FormationActuator, NativeActuator, place_many
from ..checks import ramp_join
from ..road import RoadFrame
from .frame import HEADING_MIN_SPEED_MPS, roadjit, to_road
from .governor import _HOLD_CONSTS, _speed_and_hold_back
from .plan import (CONTEXT_PAD_STEP_M, CONTEXT_RANGE_M, DECEL_SHARE_OF_QSTAR, ENTRY_CLEAR_M,
                   GUARD_HORIZON_S, GUARD_LAT_M, GUARD_LONG_M, GUARD_LOOKAHEAD_S,
                   LANE_CHANGE_HEADWAY_SHARE, MAX_HEADING_DEG, MAX_WARP, WARP_SLEW_S,
                   _OFF_ROAD, Formation, _context_pad, _edge_speeds, entry_times,
                   layout_offsets, sumo_inputs)
from .references import _quintic_q, _reference_block, _References

if TYPE_CHECKING:
    from ..result import TrafficRun

class Demand:
    """The formations of a run with ``[formations]``: insertion, decisions, references,
    placing, leaving and their records (see the module notes)."""

    #: What the run's messages call the formations; the progress bar's cost model.
    #: summary.json's kind of the run (record/summary.py).
    NOUN, PHASE, KIND = "formations", "traffic", "formations"

    def __init__(self, sc: Scenario, conn: Any, road: RoadFrame, step_length_s: float,
                 stream_to: Any = None):
        from ...simulation import Simulation

        self.sc, self.conn, self.road = sc, conn, road
        fm = self.cfg = sc.formations
        self.sup_cfg = sc.supervisor
        self.size = n = len(sc.vehicles)
        self.step_s = step_length_s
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
        self.sim.reference_source = _References(self)
        if self.sim.channel is not None:  # the slots in use have links
            self.sim.channel.owner = lambda: np.repeat(self.slot_of, self.size)
            if self.sim.channel.fallback_on:  # and their fallback sees SUMO's leader
                from ...channel import sumo_radar

                self.sim.channel.sensing = sumo_radar(conn, self._member_ids,
                                                      self.sim.channel.cfg.radar_range_m)
        self.slot_of = -np.ones(cap, dtype=np.int64)  # formation index per slot
        self.formations = [Formation(k, f"F{k}", origin, due,
                                     tuple(f"F{k}.{m}" for m in range(n)))
                           for k, (due, origin) in enumerate(entry_times(sc))]
        self.queue = list(self.formations)  # by due time
        #: Every formation vehicle's id, in the order the formations are due.
        self.ids = tuple(vid for f in self.formations for vid in f.ids)
        self.t0_sumo = math.nan
        self.rows: list = []  # vehicles.csv rows (lists of arrays)
        #: vehicles.csv streamed into the run folder as it comes (simulation.stream)
        self.stream = None
        if stream_to is not None:
            from .books import VehicleStream

            self.stream = VehicleStream(stream_to)
        self.record_every = max(int(round(sc.record_interval_s / step_length_s)), 1)
        self.sumo_steps = 0
        #: The SUMO steps of the run after the formations' t = 0.
        self.n_sumo_steps = int(round(sc.duration_s / step_length_s))
        self.dims: dict[str, tuple[float, float]] = {}
        self.native = fm.control in ("cacc", "acc")
        self.t_lead = 0.0  # the time of every formation's leader state (s, v) [s]
        self.decel_limit = DECEL_SHARE_OF_QSTAR * sc.plant.saturation_mps2
        self.arrived: set = set()

    #: What the run's SUMO inputs hold for the formations (plan.sumo_inputs).
    prepare = staticmethod(sumo_inputs)

    # ------------------------------------------------------------------ geometry
    def _ramp_geometry(self) -> dict:
        """Where the on-ramp joins the frame: the first ramp edge on road.route (its
        acceleration lane: index 0 there), the ramp edge before it, the lane's d."""
        road = self.road
        entry_edge, merge, s_merge, d_ramp = ramp_join(self.sc, road)
        from ..netread import load_net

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
        operations of the NumPy reference in tests/sumo/test_demand.py, matched bit for
        bit)."""
        sim = self.sim
        K, n = len(ts), sim.n
        ref_x = np.zeros((K, n, 2))
        ref_v = np.zeros((K, n, 2))
        slots = np.flatnonzero(self.slot_of >= 0)
        if not slots.size:
            return ref_x, ref_v
        fs = [self.formations[int(self.slot_of[j])] for j in slots.tolist()]
        ts = np.ascontiguousarray(ts, dtype=float)
        _reference_block(ts, float(self.t_lead), float(self.step_s),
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
    def enter(self) -> None:
        """The formations' t = 0: SUMO's time now; those due at 0 enter."""
        self.t0_sumo = float(self.conn.simulation.getTime())
        self._enter(0.0)

    @property
    def t(self) -> float:
        """The formation clock [s] (0: the end of the warm-up)."""
        return self.sim.k * self.sim.dt

    def step(self) -> bool:
        """After every SUMO step: observe, decide, control, place, leave, enter; False
        once ``simulation.duration_s`` has run (:attr:`n_sumo_steps` SUMO steps)."""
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
                        f.t0 = f.t0 + h * (1.0 - f.w) - 0.5 * dw * h * h / self.step_s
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
        return self.sumo_steps < self.n_sumo_steps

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
                                    f"SUMO time {sim.getTime() - self.step_s:g} s")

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
                    moving = dataclasses.replace(cfg, min_gap_m=cfg.min_gap_m + LANE_CHANGE_HEADWAY_SHARE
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
            float(fm.spacing_m), float(self.step_s), float(self.decel_limit), _HOLD_CONSTS)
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
        rate = self.step_s / WARP_SLEW_S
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
            row = (t, f.id, f.ids, x.copy(), v.copy(), ref_x[0, rows].copy(), u.copy(),
                   np.asarray(X), np.asarray(Y), np.asarray(ang), np.asarray(lanes))
            if self.stream is not None:
                self.stream.add(row)
            else:
                self.rows.append(row)

    def _comfort(self, active: list) -> None:
        """Jerk of the motion each vehicle drives (its acceleration from one SUMO step to
        the next), its lateral speed and heading, its footprint gaps to the members.

        Every active formation at once, (F, members, 2): the same element-wise operations
        as one formation at a time, each formation's maxima and means over its own
        members (a handful of NumPy calls a step instead of a dozen per formation)."""
        if not active:
            return
        n, step = self.size, self.step_s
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
        f.held = int(self.sim.result.standstill_counts[rows].sum()) - f.held0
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
        f.held0 = int(sim.result.standstill_counts[rows].sum())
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
        act = NativeActuator(self.conn)
        vtype = f"formation_{self.cfg.control}"
        for i, vid in enumerate(f.ids):
            act.add(vid, route, vtype, lanes[i], "base", speed)
            act.place(vid, X[i], Y[i], ang[i], keep_route=KEEP_ROUTE_ON_ROUTE)
            act.set_max_speed(vid, self.cfg.cruise_mps)
            self.dims[vid] = (self.length_m, self.width_m)
        f.pending = []
        f.formed_s = f.entered_s

    def _native_books(self, t: float) -> None:
        self.arrived.update(self.conn.simulation.getArrivedIDList())
        for f in self.formations:
            if f.status == "driving" and all(v in self.arrived for v in f.ids):
                f.status, f.left_s = "left", t

    # ------------------------------------------------------------------ the end
    def closing(self, sess) -> None:
        """Before SUMO closes: its clock and its vehicle classes (trips.csv's classes),
        if SUMO still answers."""
        self.sumo_end_s, self.vclasses = 0.0, None
        try:
            self.sumo_end_s = float(sess.conn.simulation.getTime())
            vt = sess.conn.vehicletype
            self.vclasses = {t: vt.getVehicleClass(t) for t in vt.getIDList()}
        except Exception:  # noqa: BLE001 - a dead SUMO: the classes from the vType ids
            pass

    def record(self, sess, layout: pd.DataFrame, *, status: str, message: str,
               start: float, timing: dict) -> "TrafficRun":
        """The run's record once SUMO closed (``cosim.run_cosim``): the formations' books
        and SUMO's tables. ``status`` / ``message``: how the run's steps ended;
        ``start``: its ``perf_counter`` at the beginning; ``timing``: its wall times."""
        from .. import detectors as det
        from ..result import TrafficRun
        from ..tables import flow_table, shifted, traffic_table, trips_table
        from .books import formations_table, triggers_table, vehicles_table

        self.finish(self.t)
        t0 = self.t0_sumo
        sumo_dir = sess.out_dir
        fids = {vid: f.id for f in self.formations for vid in f.ids}
        trips = trips_table(sumo_dir / "tripinfo.xml", fids, self.vclasses)
        return TrafficRun(
            self.sc, status, message, formations_table(self), vehicles_table(self),
            triggers_table(self), trips, flow_table(sumo_dir, layout, t0),
            traffic_table(sumo_dir, t0),
            shifted(det.read_collisions(sumo_dir / "collisions.xml"), t0, ("time_s",)),
            sumo_dir, time.perf_counter() - start, timing, self.sumo_end_s, t0,
            # the members' holds only (an idle slot's state rests at the origin)
            steps=self.sim.k, standstill_steps=sum(f.held for f in self.formations),
            channel=self.sim.channel, vehicle_stream=self.stream)

    def _member_ids(self) -> list:
        """Each slot vehicle's SUMO id: its formation member's while the formation
        drives in SUMO, else None."""
        out: list = [None] * self.sim.n
        for j, k in enumerate(self.slot_of.tolist()):
            if k >= 0 and self.formations[k].status == "driving":
                out[j * self.size:(j + 1) * self.size] = self.formations[k].ids
        return out

    def finish(self, t: float) -> None:
        for f in self.formations:
            if f.status == "driving" and not self.native:
                rows = slice(f.slot * self.size, (f.slot + 1) * self.size)
                f.counts = self.sim.result.trigger_counts[rows] - f.counts0
                f.triggers = int(f.counts.sum())
                f.held = int(self.sim.result.standstill_counts[rows].sum()) - f.held0
            elif f.status == "waiting":
                f.status = "not entered"
