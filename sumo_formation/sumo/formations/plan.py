"""What a run's formations are before they drive: when each is due and where it enters,
its final layout, its books (:class:`Formation`), the constants of the demand's governor,
gap acceptance and lane changes, and the columns of the formations' tables."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ...scenario import Scenario
from .. import traffic as trf
from ..checks import ramp_formation_route
from ..road import RoadFrame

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
# ENTRY_CLEAR_M: where the rearmost slot of an entering formation starts (sumo/checks.py,
# which checks that a ramp formation's column fits the ramp before SUMO starts)
from ..checks import ENTRY_CLEAR_M  # noqa: E402,F401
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
#: The columns of formations.csv.
FORMATION_COLUMNS = (
    "formation", "vehicles", "origin", "due_s", "entered_s", "insert_wait_s", "formed_s",
    "left_s", "status", "travel_time_s", "distance_m", "mean_speed_mps", "time_loss_s",
    "triggers", "rate_10ms_pct", "lane_changes", "lane_change_waits",
    "lane_change_paused_s", "governed_s",
    "rms_jerk_mps3", "peak_jerk_mps3", "peak_lateral_speed_mps", "peak_heading_deg",
    "switches_per_s", "min_gap_m", "held_s")
#: The columns of triggers.csv in a run with formations in the demand.
TRIGGER_COLUMNS = ("formation", "vehicle", "axis", "triggers", "driven_s", "rate_10ms_pct")
#: The columns of vehicles.csv in a run with formations in the demand.
VEHICLE_COLUMNS = ("time_s", "formation", "vehicle", "x_m", "y_m", "vx_mps", "vy_mps",
                   "ref_x_m", "ref_y_m", "ux_mps2", "uy_mps2", "X_m", "Y_m", "angle_deg",
                   "lane")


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
    held0: int = 0  # standstill holds of its slot at entry (plant.advance)
    held: int = 0  # its own members' control steps held at standstill, once it left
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


def sumo_inputs(sc: Scenario, road: RoadFrame) -> dict:
    """What the run's SUMO inputs hold for the formations (``cosim.write_inputs``'s
    keywords): the share of the background demand left to SUMO, the formation vType,
    the ramp formations' route and, for ``control = "cacc"`` / ``"acc"``, the vType of
    SUMO's own CACC / ACC on the same vehicles."""
    fm = sc.formations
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
    # the formation vehicles as SUMO's drivers should expect them to brake: as hard as
    # the leader may (DECEL_SHARE_OF_QSTAR q*), at most q* (a lane changer judges its
    # gap in front of one by its vType's decel)
    q_star = sc.plant.saturation_mps2
    ftype = dataclasses.replace(trf.formation_vtype(length_m=length, width_m=width),
                                decel_mps2=DECEL_SHARE_OF_QSTAR * q_star,
                                emergency_decel_mps2=q_star)
    ramp_route = ((("formation_ramp", ramp_formation_route(sc, road), ()),)
                  if sc.traffic.ramp_route else ())
    return {"keep": keep, "vtypes_more": natives, "formation_type": ftype,
            "routes_more": ramp_route}


def _context_pad(spread_m: float) -> float:
    """The pad of a formation's context circle [m] for members at most ``spread_m`` from
    the first: 1 m more (SUMO's and this package's roundings of the same distances),
    rounded up to CONTEXT_PAD_STEP_M."""
    return math.ceil((spread_m + 1.0) / CONTEXT_PAD_STEP_M) * CONTEXT_PAD_STEP_M


def _edge_speeds(road: RoadFrame) -> Callable[[float], float]:
    """The road's speed limit at a route position [m/s] (the fastest lane of the edge)."""
    from ..netread import load_net

    net = load_net(road.net_file, list(road.route_edges))
    speeds = [max(ln.getSpeed() for ln in net.getEdge(e).getLanes()) for e in road.route_edges]

    index = road.edge_index_of

    def limit(s: float) -> float:
        return float(speeds[index(s)])

    return limit
