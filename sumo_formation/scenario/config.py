"""Every section of a scenario as a frozen dataclass of resolved, validated values (the
readers in core_sections.py and sumo_sections.py fill them in), and the vocabularies of
their keys. Nothing here reads a file or checks a value."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: The top-level names of a scenario file: its free-text keys and its sections.
SECTIONS = ("name", "description", "simulation", "vehicles", "leader", "formation",
            "controller", "trigger", "plant", "metrics", "fleet", "road", "sumo", "traffic",
            "detectors", "insertion", "supervisor", "formations", "channel")
#: Values of ``sumo.collision_action``.
COLLISION_ACTIONS = ("warn", "teleport", "remove", "none")
#: SUMO car-following models ``traffic.car_following`` may name.
CAR_FOLLOWING = ("Krauss", "IDM", "EIDM", "ACC", "CACC", "KraussPS", "W99")
#: SUMO lane-change models ``traffic.lane_change`` may name ('': SUMO's default).
LANE_CHANGE = ("", "LC2013", "SL2015")


@dataclass(frozen=True)
class Vehicle:
    id: str
    mass_kg: float  # [kg]
    position_m: tuple[float, float]  # initial (x, y) [m]
    velocity_mps: tuple[float, float]  # initial (vx, vy) [m/s]


@dataclass(frozen=True)
class LeaderSegment:
    t_start_s: float  # the segment holds from here to the next segment's start [s]
    x_m: tuple[float, ...]  # ascending coefficients of x^r(t) in absolute t [m, m/s, ...]
    y_m: tuple[float, ...]  # ascending coefficients of y^r(t) [m, m/s, ...]


@dataclass(frozen=True)
class FormationStep:
    t_s: float  # in force from this time on [s]
    offsets_m: tuple[tuple[float, float], ...]  # per vehicle (dx, dy) from the leader [m]
    # the offsets move from the previous phase's to these over [t_s, t_s + transition_s]
    # along s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (leader.ramp); 0: a step at t_s [s]
    transition_s: float = 0.0


@dataclass(frozen=True)
class ControllerConfig:
    preset: str  # 'consistent' | 'literal' | 'comfort'
    o1: float  # position gain [1/s]
    o2: float  # velocity gain [1/s]
    b1: float  # auxiliary-system gain [1/s]
    b2: float  # auxiliary-system gain [1/s]
    g: float  # observer gain [1/s]
    s: float  # RBF adaptation gain [-]
    l: float  # RBF leakage [-]
    sigma1: float  # barrier bound on z1, reported only [m]
    sigma2: float  # barrier bound on z2 [m/s]
    vm: float  # command-filter magnitude limit around v^r [m/s]; inf: none
    rate_limit: float  # command-filter rate limit [m/s^2]; inf: none
    c: float  # command-filter bandwidth [rad/s]
    delta: float  # command-filter damping [-]
    rbf_nodes: int  # Gaussian nodes per axis
    rbf_v_min: float  # first centre [m/s]
    rbf_v_max: float  # last centre [m/s]
    rbf_width: float  # zeta [m/s]


@dataclass(frozen=True)
class TriggerConfig:
    rule: str  # 'dynamic' | 'static' | 'continuous'
    rho: float  # relative threshold, 0 < rho < 1 [-]
    phi: float  # absolute threshold [m/s^2]
    rho_bar: float  # robustness term of eq. (5), > phi / (1 - rho) [m/s^2]
    eps1: float  # smoothing, longitudinal [-]
    eps2: float  # smoothing, lateral [-]
    threshold: float  # fixed threshold of the 'static' rule [m/s^2]


@dataclass(frozen=True)
class DisturbanceTerm:
    axis: str  # 'x' | 'y'
    amplitude_n: float  # [N]; divided by each vehicle's mass
    omega_radps: float  # [rad/s]
    phase_rad: float  # [rad]
    kind: str  # 'sin' | 'cos'


@dataclass(frozen=True)
class PlantConfig:
    tau_s: float  # input delay, a multiple of dt [s]
    saturation_mps2: float  # q*, bound of the applied input [m/s^2]
    air_density_kgpm3: float  # H1 [kg/m^3]
    frontal_area_m2: float  # H2 [m^2]
    drag_coefficient: float  # H3 [-]
    disturbance: tuple[DisturbanceTerm, ...]


@dataclass(frozen=True)
class MetricsConfig:
    error_times_s: tuple[float, ...]  # times at which position errors are reported [s]
    settle_band_m: float  # |error| band for settling times [m]
    footprint_m: tuple[float, float]  # vehicle footprint (length, width) [m]


@dataclass(frozen=True)
class FleetConfig:
    copies: int  # how many times the formation is repeated
    shift_m: tuple[float, float]  # position and offset shift between copies [m]


@dataclass(frozen=True)
class RoadConfig:
    network: str  # .net.xml, resolved against the scenario file's folder
    route: tuple[str, ...]  # edges in driving order: the reference path
    reference_lane: int  # SUMO lane index of the paper's y = 0 (0 = rightmost)
    start_m: float  # route position of the paper's x = 0 [m]
    # width of a lane in the scenario's lateral coordinates [m]: y = -5 is the centre of
    # the lane right of the reference lane, whatever its real width (mapped lane by lane
    # onto the network, sumo/lanes.py); 0: the coordinates are metres on the network
    frame_lane_width_m: float = 5.0


@dataclass(frozen=True)
class SumoConfig:
    step_length_s: float  # SUMO step, a multiple of simulation.dt_s [s]
    warmup_s: float  # background traffic runs this long before the formation starts [s]
    lateral_resolution_m: float  # sublane model resolution [m]; 0: no sublane model
    collision_action: str  # 'warn' | 'teleport' | 'remove' | 'none'
    collision_check_junctions: bool
    time_to_teleport_s: float  # [s]; <= 0: never teleport jammed vehicles
    output_precision: int  # digits after the point in SUMO's outputs
    ssm_ttc_s: float  # SSM conflict threshold on time to collision [s]
    ssm_drac_mps2: float  # SSM threshold on deceleration to avoid a crash [m/s^2]
    ssm_pet_s: float  # SSM threshold on post-encroachment time [s]
    extra_args: tuple[str, ...]  # further SUMO options, appended last
    #: The user's own SUMO configuration (.sumocfg, resolved); '': none.
    config: str = ""
    route_files: tuple[str, ...] = ()  # the user's route files, added to the package's
    additional_files: tuple[str, ...] = ()  # the user's additional files, added
    #: SUMO options left to ``config``: set there and not by this scenario's [sumo].
    deferred: tuple[str, ...] = ()
    begin_s: float = 0.0  # SUMO's begin time: the config's, else 0 [s]
    package_options: tuple[tuple[str, Any], ...] = ()  # SumoOptions fields a study sets; no key
    #: SUMO's emission device on every vehicle (HBEFA classes; tripinfo's emissions).
    emissions: bool = False
    #: FCD of every vehicle (False: the formation vehicles' only) and its period (0: every step).
    fcd_all: bool = True
    fcd_period_s: float = 0.0


#: SumoConfig fields left out of ``Scenario.to_dict`` (and summary.json) at their
#: defaults, so a scenario without a user's SUMO setup records what it always did.
SUMO_OPTIONAL_FIELDS = {"config": "", "route_files": (), "additional_files": (),
                        "deferred": (), "begin_s": 0.0, "package_options": (),
                        "emissions": False, "fcd_all": True, "fcd_period_s": 0.0}


@dataclass(frozen=True)
class TrafficConfig:
    enabled: bool
    demand_vph: float  # total background demand over all lanes [veh/h]
    lane_demand_vph: tuple[float, ...]  # per lane, index 0 = rightmost [veh/h]; overrides
    car_share: float  # share of cars; the rest are trucks [-]
    car_following: str  # SUMO car-following model of the background
    lane_change: str  # SUMO lane-change model ('' : SUMO's default for the sublane setting)
    depart_speed: str  # SUMO departSpeed ('desired', 'max', ... or a number in m/s)
    min_gap_lat_m: float  # lateral gap SUMO's sublane model keeps (vType minGapLat) [m]
    # an on-ramp's demand: its route (edges in driving order, joining road.route) [veh/h]
    ramp_route: tuple[str, ...] = ()
    ramp_demand_vph: float = 0.0


@dataclass(frozen=True)
class DetectorConfig:
    stations_m: tuple[float, ...]  # E1 stations, route positions [m]
    period_s: float  # aggregation period of E1 and edge data [s]


@dataclass(frozen=True)
class InsertionConfig:
    policy: str  # 'clear': remove background vehicles where a formation vehicle enters
    clear_ahead_m: float  # free road kept ahead of each formation vehicle's front [m]
    clear_behind_m: float  # free road kept behind each formation vehicle's rear [m]
    clear_lateral_m: float  # lateral clearance beyond the two half widths [m]


#: How the vehicles of ``[formations]`` are driven: by this package's controller, or as
#: SUMO vehicles of the same demand under SUMO's CACC or ACC (a penetration study's
#: ``native`` variant: the same vehicles, platoons inserted the same way), or ``none``:
#: they stay ordinary background vehicles of the same demand (no formation at all).
FORMATION_CONTROL = ("controller", "cacc", "acc", "none")
FORMATION_LAYOUTS = ("column", "pairs")


@dataclass(frozen=True)
class FormationsConfig:
    """Formations in the demand (``[formations]``, sumo/formations/demand.py): each one a copy of
    ``[[vehicles]]`` (masses; their order is the slot order) with its own cruising
    virtual leader, controller state, triggers and lane-change decisions."""

    control: str  # FORMATION_CONTROL
    share: float  # of all demand vehicles (main + ramp) travelling in formations [-]
    rate_vph: float  # formations per hour instead of share (0: use share) [1/h]
    at_s: tuple[float, ...]  # explicit entry times instead (from the end of the warm-up) [s]
    ramp_share: float  # of the formations entering from traffic.ramp_route [-]
    arrivals: str  # 'uniform' or 'poisson' entry times (seeded by simulation.seed)
    layout: str  # FORMATION_LAYOUTS: one lane, or two lanes side by side
    lane: int  # main carriageway lane (0 = rightmost) of the formation (its right lane)
    spacing_m: float  # front-to-front distance of consecutive slots [m]
    cruise_mps: float  # the leader's set speed [m/s]
    accel_mps2: float  # the cruising leader's acceleration limit [m/s^2]
    decel_mps2: float  # and its deceleration limit [m/s^2]
    transition_s: float  # a formation lane change or forming manoeuvre takes this [s]
    merge_after_m: float  # from the acceleration lane's start, a ramp formation merges [m]
    entry_speed_mps: float  # speed at insertion (0: the cruise speed, capped by the limit)
    capacity: int  # formations under control at once (slots of the compiled kernel)
    end: str  # at the route's end: 'release' to SUMO or 'remove'
    end_m: float  # route position where control ends (0: 50 m before the route's end) [m]


@dataclass(frozen=True)
class SupervisorConfig:
    """Constants of the supervisor (scenario section ``[supervisor]``).

    Parameters
    ----------
    enabled : bool
    min_gap_m : float
        Bumper gap always kept to a vehicle ahead or behind in the target corridor [m].
    gap_time_s : float
        Extra gap per m/s of closing speed [s].
    accept_decel_mps2 : float
        The closing vehicle must be able to match speeds braking at most this [m/s^2].
    corridor_margin_m : float
        Lateral margin added to the corridor of a lane change [m].
    headway_s : float
        Time headway of the speed governor's following rule [s].
    standstill_m : float
        Standstill gap of the following rule [m].
    slow_rate_mps2 : float
        How fast the governor may slow the formation's reference [m/s^2].
    release_rate_mps2 : float
        How fast it gives the slowdown back [m/s^2].
    courtesy_after_s : float
        After a vehicle has waited this long for a lane change, the vehicle behind it in
        the target lane that refuses the gap is asked to let it in (it slows to the
        formation's speed, as a cooperative driver would) [s]; inf: never ask.
    courtesy_decel_mps2 : float
        Only a vehicle that can fall in behind braking at most this is asked [m/s^2].
    """

    enabled: bool = True
    min_gap_m: float = 4.0
    gap_time_s: float = 1.0
    accept_decel_mps2: float = 3.0
    corridor_margin_m: float = 0.3
    headway_s: float = 1.2
    standstill_m: float = 3.0
    slow_rate_mps2: float = 4.0
    release_rate_mps2: float = 1.0
    courtesy_after_s: float = 3.0
    courtesy_decel_mps2: float = 3.0


#: The paper's disturbance p(t) (not given in the paper; see docs/paper-fidelity.md) [N].
DEFAULT_DISTURBANCE = (
    DisturbanceTerm("x", 200.0, 0.5, 0.0, "sin"),
    DisturbanceTerm("x", 100.0, 1.0, 0.0, "cos"),
    DisturbanceTerm("y", 100.0, 0.4, 1.0, "sin"),
)


#: Values of a channel link's keys (docs/channel.md): when the leader's broadcast is sent,
#: when a released input is, the latency and loss models, and what a follower does with
#: the leader information between two messages.
BROADCAST_GENERATION = ("every_step", "periodic", "cam")
INPUT_GENERATION = ("on_trigger", "periodic")
LATENCY_MODELS = ("constant", "uniform", "gamma", "table")
LOSS_MODELS = ("bernoulli", "gilbert_elliott", "distance")
BETWEEN_MESSAGES = ("predict", "hold")


@dataclass(frozen=True)
class LinkConfig:
    """One link of the V2X channel (sumo_formation/channel.py): the leader's broadcast to
    each follower, or each released input on its way to the actuator."""

    generation: str  # broadcast: BROADCAST_GENERATION; input: INPUT_GENERATION
    period_s: float  # 'periodic': the period; 'cam': the shortest interval (100 ms) [s]
    cam_max_s: float  # 'cam': the longest interval (1 s) [s]
    latency: str  # LATENCY_MODELS
    latency_s: float  # 'constant': the latency; 'gamma': its mean [s]
    latency_min_s: float  # 'uniform': lower end [s]
    latency_max_s: float  # 'uniform': upper end [s]
    latency_shape: float  # 'gamma': shape k [-]
    latency_file: str  # 'table': a CSV with a latency_s column, drawn with replacement
    latency_table: tuple[float, ...]  # 'table': the file's samples [s]
    max_latency_s: float  # a message later than this is dropped (counted lost) [s]
    loss: str  # LOSS_MODELS
    loss_p: float  # 'bernoulli': loss probability; 'gilbert_elliott': mean loss rate [-]
    burst_s: float  # 'gilbert_elliott': mean time in the bad (losing) state [s]
    range_m: float  # 'distance': the range R of the delivery curve [m]
    message_bytes: int  # bytes per message (0: bytes not reported)

    @property
    def ideal(self) -> bool:
        """Whether the link delivers every message at once: today's exact coupling."""
        return (self.generation in ("every_step", "on_trigger") and self.latency == "constant"
                and self.latency_s == 0.0 and self.loss == "bernoulli" and self.loss_p == 0.0)


@dataclass(frozen=True)
class ChannelConfig:
    """The V2X channel behind the triggers ([channel], docs/channel.md)."""

    seed: int  # the channel's own draws (default: simulation.seed)
    broadcast: LinkConfig  # the leader's information to each follower
    input: LinkConfig  # each released input to the vehicle's actuator
    between: str  # a follower between messages: 'predict' (constant velocity) or 'hold'
    fallback_age_s: float  # leader information older than this: the local law [s]; inf: never
    fallback_time_gap_s: float  # the local law's time gap to the vehicle ahead [s]
    fallback_gap_m: float  # the local law's standstill gap [m]
    radar_range_m: float  # the local law's sensing range [m]

    @property
    def ideal(self) -> bool:
        """Both links ideal: the run is today's, number for number."""
        return self.broadcast.ideal and self.input.ideal

