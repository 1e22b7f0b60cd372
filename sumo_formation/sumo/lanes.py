"""A scenario's lateral coordinates on a real road, and the check that it stays on it.

**The lane mapping.** A scenario's lateral coordinates (the vehicles' y, the formation
offsets' dy, the leader's y) are, by default, in the paper's frame: lanes
``road.frame_lane_width_m`` (5 m) wide, y = 0 the centre of the reference lane, y = -5
the centre of the lane to its right and y = -2.5 the boundary between them, whatever the
real widths. :func:`to_network` maps them lane by lane onto the network's lanes at the
formation's start (the edge at ``road.start_m``): within the paper's lane j, y moves
linearly from the lane's right boundary to its left one, so a slot in the middle of a
paper lane lands in the middle of the real lane. The controller then works in metres of
the real road. On lanes as wide as the frame's (the bundled 5 m networks) the map is the
identity and the scenario is returned unchanged; with ``frame_lane_width_m = 0`` the
coordinates already are metres on the network.

Offsets are relative to the leader: with lanes of equal width the map is linear and the
leader's y polynomial and every dy scale by width / frame width; with lanes of different
widths the leader's y must be constant, and each slot is mapped where it is. A phase's
transition (``transition_s``) then blends the mapped slots, in metres of the road.

**The on-road check.** :func:`check_on_road` refuses, before SUMO starts, a scenario
whose vehicles start off the route's lanes, or whose reference (leader plus each phase's
offsets, over the whole run; through a phase's smooth transition the blended offsets,
which pass the lanes between its two slots) leaves them: a lane must exist at that route
position (a lane drop, an on-ramp's acceleration lane that has not begun) and the route
must be long enough for the leader.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..leader import Leader, Schedule
from ..scenario import Scenario
from .road import FORMATION_VCLASS, RoadFrame

#: Time step of the reference's check over the run [s].
CHECK_STEP_S = 0.1


@dataclass(frozen=True)
class LaneMap:
    """The map from the scenario's lateral coordinate y to the road frame's d [m].

    Attributes
    ----------
    frame_width_m : float
        A lane's width in the scenario's coordinates [m].
    ref_index : int
        SUMO index of the reference lane (y = 0) on the start edge.
    centres_d, widths_m : ndarray, shape (n_lanes,)
        The real lanes on the start edge, by SUMO index [m].
    edge : str
        The start edge.
    """

    frame_width_m: float
    ref_index: int
    centres_d: np.ndarray
    widths_m: np.ndarray
    edge: str

    @property
    def identity(self) -> bool:
        """True when every lane is as wide as the frame's (then y is d, bit for bit)."""
        return self.frame_width_m == 0.0 or bool(np.all(self.widths_m == self.frame_width_m))

    @property
    def linear(self) -> bool:
        """True when every lane has the same width (the map is then d = y * scale)."""
        return bool(np.all(self.widths_m == self.widths_m[0]))

    @property
    def scale(self) -> float:
        return float(self.widths_m[0] / self.frame_width_m) if self.frame_width_m else 1.0

    def _lane(self, y: float) -> int:
        """SUMO index of the paper lane holding y (the outer lanes continued)."""
        w = self.frame_width_m
        return int(np.clip(math.floor((y + 0.5 * w) / w) + self.ref_index, 0,
                           len(self.widths_m) - 1))

    def d(self, y: float) -> float:
        """The road frame's d of the scenario's y [m] (outside the outer lanes: their
        scale, continued)."""
        if self.identity:
            return float(y)
        j = self._lane(y)
        centre_y = (j - self.ref_index) * self.frame_width_m
        return float(self.centres_d[j] + (y - centre_y) * self.slope(y))

    def slope(self, y: float) -> float:
        """dd/dy at y: the real lane's width over the frame's [-]."""
        return 1.0 if self.identity else float(self.widths_m[self._lane(y)] / self.frame_width_m)

    def to_dict(self) -> dict[str, Any] | None:
        """What summary.json records of the map (its ``sumo.lane_mapping``); None for the
        identity, which summary.json then does not mention."""
        if self.identity:
            return None
        w = self.frame_width_m
        return {"frame_lane_width_m": w, "edge": self.edge, "reference_lane": self.ref_index,
                "lanes": [{"index": k, "y_m": (k - self.ref_index) * w,
                           "d_m": float(self.centres_d[k]), "width_m": float(self.widths_m[k])}
                          for k in range(len(self.widths_m))]}


def lane_map(sc: Scenario, frame: RoadFrame) -> LaneMap:
    """The lane map of a scenario with ``[road]`` on its frame (the lanes of the edge at
    the formation's start, ``s = 0``)."""
    lanes = frame.lanes_at(0.0)
    return LaneMap(float(sc.road.frame_lane_width_m), lanes.ref_index, lanes.centres_d,
                   lanes.widths_m, lanes.edge)


def to_network(sc: Scenario, frame: RoadFrame) -> Scenario:
    """The scenario with its lateral coordinates in metres of the road frame
    (``road.frame_lane_width_m = 0``); the scenario itself where the map is the
    identity. ScenarioError where lanes of different widths meet a leader whose y moves."""
    lm = lane_map(sc, frame)
    if lm.identity:
        return sc
    if lm.linear:
        k = lm.scale
        leader = tuple(replace(seg, y_m=tuple(c * k for c in seg.y_m)) for seg in sc.leader)
        formation = tuple(replace(st, offsets_m=tuple((dx, dy * k) for dx, dy in st.offsets_m))
                          for st in sc.formation)
        vehicles = tuple(replace(v, position_m=(v.position_m[0], v.position_m[1] * k),
                                 velocity_mps=(v.velocity_mps[0], v.velocity_mps[1] * k))
                         for v in sc.vehicles)
    else:
        y0 = {seg.y_m[0] if seg.y_m else 0.0 for seg in sc.leader}
        moving = any(any(c != 0.0 for c in seg.y_m[1:]) for seg in sc.leader)
        if moving or len(y0) > 1:
            raise ScenarioError(sc.source, "road.frame_lane_width_m",
                                "the lanes of the start edge differ in width, so the lane map "
                                "is not linear: the leader's y must then be constant (or set "
                                "frame_lane_width_m = 0 and give metres on the network)")
        (yl,) = y0
        dl = lm.d(yl)
        leader = tuple(replace(seg, y_m=(dl,) + tuple(seg.y_m[1:])) if seg.y_m else seg
                       for seg in sc.leader)
        formation = tuple(replace(st, offsets_m=tuple((dx, lm.d(yl + dy) - dl)
                                                      for dx, dy in st.offsets_m))
                          for st in sc.formation)
        vehicles = tuple(replace(v, position_m=(v.position_m[0], lm.d(v.position_m[1])),
                                 velocity_mps=(v.velocity_mps[0],
                                               v.velocity_mps[1] * lm.slope(v.position_m[1])))
                         for v in sc.vehicles)
    road = replace(sc.road, frame_lane_width_m=0.0)
    return replace(sc, leader=leader, formation=formation, vehicles=vehicles, road=road)


#: How far beyond the lanes open to it a formation vehicle may be commanded before the
#: run stops instead of asking SUMO (:func:`off_lanes`) [m]: a slot at a lane's edge
#: plus a tracking error stays well inside it; SUMO cannot place a vehicle on no lane.
PLACE_MARGIN_M = 1.0


def off_lanes(frame: RoadFrame, s, d, margin_m: float = PLACE_MARGIN_M) -> np.ndarray:
    """Where route coordinates (s, d) [m] lie off the route or more than ``margin_m``
    beyond every lane open to the formation's vehicles (bool, shape of s): what must
    not go to SUMO as a vehicle's position."""
    s = np.asarray(s, dtype=float)
    return _off_road(frame, s, np.asarray(d, dtype=float), frame.s_min - margin_m,
                     frame.s_max + margin_m, margin_m)


def _off_road(frame: RoadFrame, s: np.ndarray, d: np.ndarray, lo_s: float,
              hi_s: float, margin_m: float = 0.0) -> np.ndarray:
    """Where (s, d) [m] is off the route, or on no lane of the edge there that is open to
    the formation's vehicles (road.FORMATION_VCLASS), bool, shape of s; ``margin_m``
    widens every lane by that much on both sides."""
    bad = (s < lo_s) | (s > hi_s)
    edge = frame.edge_index_at(s)
    for k, lanes in enumerate(frame.edge_lanes):
        here = edge == k
        if here.any():
            lo, hi = lanes.bounds
            lo, hi = lo - margin_m, hi + margin_m
            open_ = np.ones(len(lo), dtype=bool)
            open_[[i for i, _ in lanes.closed]] = False
            dd = d[here][..., None]
            bad[here] |= ~((dd >= lo - 1e-9) & (dd <= hi + 1e-9) & open_).any(axis=-1)
    return bad


def _closed_lane_at(lanes, d: float) -> str | None:
    """The lane closed to the formation's vehicles that holds ``d``, described for a
    message (None: no closed lane there)."""
    lo, hi = lanes.bounds
    for i, perms in lanes.closed:
        if lo[i] - 1e-9 <= d <= hi[i] + 1e-9:
            name = f"{lanes.edge}_{i}" if lanes.edge else f"lane {i}"
            return (f"on lane {name!r}, closed to {FORMATION_VCLASS} vehicles "
                    f"({perms or 'no class allowed'})")
    return None


def check_on_road(sc: Scenario, frame: RoadFrame) -> None:
    """ScenarioError, naming the vehicle or the formation phase, the time and the position,
    unless every vehicle starts on a lane of the route and the reference of every vehicle
    (leader plus the offsets in force) stays on a lane that exists there over the whole
    run, sampled every CHECK_STEP_S and at every phase start. ``sc`` in the road frame's
    metres (:func:`to_network`)."""
    ex = sc.expanded()
    length = sc.metrics.footprint_m[0]
    lo_s, hi_s = frame.s_min + length, frame.s_max
    start = sc.road.start_m
    n_base = len(sc.vehicles)

    def where(s: float, d: float) -> str:
        if not lo_s <= s <= hi_s:
            return (f"route position {s + start:.1f} m, off the route "
                    f"({frame.s_min + start + length:.0f}..{frame.s_max + start:.0f} m)")
        lanes = frame.lanes_at(s)
        closed = _closed_lane_at(lanes, d)
        if closed:
            return f"route position {s + start:.1f} m, lateral {d:.2f} m: {closed}"
        lo, hi = lanes.bounds
        return (f"route position {s + start:.1f} m, lateral {d:.2f} m: on no lane of "
                f"edge {lanes.edge or frame.route_edges[0]!r} "
                f"(its lanes span {lo.min():.2f}..{hi.max():.2f} m)")

    x0 = np.array([v.position_m for v in ex.vehicles], dtype=float)
    bad = np.flatnonzero(_off_road(frame, x0[:, 0], x0[:, 1], lo_s, hi_s))
    if bad.size:
        i = int(bad[0])
        key = "fleet.copies" if i >= n_base else f"vehicles.{i}.position_m"
        raise ScenarioError(sc.source, key, f"vehicle {ex.vehicles[i].id} starts off the road: "
                            f"at {where(x0[i, 0], x0[i, 1])}")
    # the references, as the simulation computes them (leader.py), at every sample time:
    # the offsets in force, blended (Schedule.block) while a transition moves them through
    # the lanes between its two phases' slots
    schedule = Schedule.from_scenario(ex)
    ends = schedule.times + schedule.transitions
    ts = np.unique(np.concatenate([
        np.round(np.arange(0.0, sc.duration_s + 1e-9, CHECK_STEP_S), 9),
        schedule.times[schedule.times <= sc.duration_s], ends[ends <= sc.duration_s],
        [sc.duration_s]]))
    lead, _ = Leader.from_scenario(ex).block(ts)
    phase = np.maximum(np.searchsorted(schedule.times, ts, side="right") - 1, 0)
    ref = lead[:, None, :] + schedule.block(ts)[0]  # (times, vehicles, 2) [m]
    off = _off_road(frame, ref[..., 0], ref[..., 1], lo_s, hi_s)
    if off.any():
        k, i = (int(a) for a in np.argwhere(off)[0])  # the first time, then vehicle
        p, t = int(phase[k]), float(ts[k])
        problem = where(ref[k, i, 0], ref[k, i, 1])
        off_route = "off the route" in problem
        key = "road.start_m" if off_route else f"formation.{p}.offsets_m"
        what = "the route is too short for the run" if off_route else "the slot leaves the road"
        step = ex.formation[p]
        moving = (f", moving from phase {p - 1}'s over its transition_s = "
                  f"{step.transition_s:g} s" if t < step.t_s + step.transition_s else "")
        raise ScenarioError(sc.source, key,
                            f"{what}: at t = {t:.1f} s the slot of {ex.vehicles[i].id} "
                            f"(formation phase {p}, from {step.t_s:g} s{moving}) is at "
                            f"{problem}")
