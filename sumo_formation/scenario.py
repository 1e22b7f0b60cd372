"""Scenarios: frozen dataclasses loaded from TOML and validated once, at load time.

A scenario file has these sections (units in the key names or in the comments)::

    name, description         free text
    [simulation]              dt_s, duration_s, record_interval_s, seed, stream
    [[vehicles]]              id, mass_kg, position_m = [x, y], velocity_mps = [vx, vy]
    [[leader.segments]]       t_start_s, x_m, y_m: polynomial coefficients in absolute
                              time t, ascending powers (x = c0 + c1 t + c2 t^2 ...)
    [[formation]]             t_s, offsets_m = [[dx, dy] per vehicle]: offsets from the
                              leader, in force from t_s on; transition_s: reached from
                              the previous phase's along a quintic path over that time
    [controller]              preset ('consistent' | 'literal' | 'comfort') and any
                              constant of it
    [trigger]                 rule ('dynamic' | 'static' | 'continuous') and its constants
    [plant]                   tau_s, saturation_mps2, drag constants, [[plant.disturbance]]
    [metrics]                 error_times_s, settle_band_m, footprint_m
    [fleet]                   copies, shift_m: the formation repeated on other offsets

Every key not given takes the default below (controller and trigger constants: the
preset's, PRESET_DEFAULTS and PRESET_TRIGGER_DEFAULTS). Unknown keys, wrong types,
non-finite numbers and out-of-range values raise
:class:`~sumo_formation.errors.ScenarioError` naming the file and the key. Scenario files
are data: nothing in them is executed.

Bounds (the ``MAX_*`` constants below, README "Bounds of a scenario") are checked before
anything is allocated: the file (a regular file of at most 1 MiB, nesting at most 16
deep), the counts (vehicles after fleet expansion, RBF nodes, steps of every kind, SUMO's
times and demand), the memory the run's arrays need (:func:`memory_needs`) against the
machine's (:func:`machine_memory`), vehicle ids (:data:`ID_RE`, unique after fleet
expansion) and footprints that overlap at the start or in a formation phase.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from .errors import ScenarioError
from .record.columns import EVENT_BYTES, FLUSH_ROWS, ROW_BYTES, STREAM_ROW_BYTES
from .sumo.sumocfg import read_sumocfg, sumocfg_files
from .triggers import RULES

# ---------------------------------------------------------------------------------------
# Vocabularies and the controller presets' constants (defined here once)
# ---------------------------------------------------------------------------------------

PRESETS = ("consistent", "literal", "comfort")

#: Defaults of every controller constant, per preset. Units: o1, o2, b1, b2, g, s, l,
#: c [1/s]; delta, rho, eps [-]; sigma1 [m]; sigma2, vm [m/s]; rate_limit [m/s^2];
#: rbf centres and width [m/s]; rho_bar, phi [m/s^2].
PRESET_DEFAULTS: dict[str, dict[str, float | int]] = {
    "consistent": dict(
        o1=9.0, o2=1.2, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=8.0, vm=1.0, rate_limit=4.2, c=40.0, delta=0.8,
        rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=8.0,
    ),
    "literal": dict(
        o1=9.0, o2=1.2, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=300.0, vm=float("inf"), rate_limit=float("inf"), c=40.0,
        delta=0.8, rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=6.0,
    ),
    # consistent's equations and filter limits with softer gains and a finer trigger,
    # chosen from the explored front (docs/design-space.md): on the paper's scenario
    # every AV saves more than the paper reports, tracks within 0.02 m at the error
    # times, and the applied input's RMS jerk after 10 s is about a ninth of consistent's
    "comfort": dict(
        o1=3.2, o2=3.8, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=8.0, vm=1.0, rate_limit=4.2, c=40.0, delta=0.8,
        rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=4.5,
    ),
}

#: Defaults of the trigger's constants, per preset (rho_bar is in PRESET_DEFAULTS; a
#: rule's fixed ``threshold`` defaults to phi). Units: rho, eps [-]; phi [m/s^2].
PRESET_TRIGGER_DEFAULTS: dict[str, dict[str, float]] = {
    "consistent": dict(rho=0.01, phi=3.0, eps1=4.0, eps2=4.0),
    "literal": dict(rho=0.01, phi=3.0, eps1=4.0, eps2=4.0),
    "comfort": dict(rho=0.01, phi=0.4, eps1=3.0, eps2=3.0),
}

# ---------------------------------------------------------------------------------------
# Dataclasses (resolved, validated values)
# ---------------------------------------------------------------------------------------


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


#: Above this many vehicle samples (vehicles x recorded samples; 112 bytes each in
#: memory, about twice that while vehicles.csv is formatted) ``simulation.stream =
#: "auto"`` streams the record to disk: 2e6 samples are 1000 vehicles for 200 s at 0.1 s.
STREAM_AUTO_SAMPLES = 2_000_000

# -- bounds (README, "Bounds of a scenario"): what no scenario sensibly needs, checked at
# load time, before anything is allocated or written -------------------------------------

#: Largest scenario file (and file named by ``extends``) [bytes]: the bundled ones are
#: under 10 KiB; a thousand vehicles written out are about 150 KiB.
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of arrays and tables in a scenario (the bundled ones: 4).
MAX_NESTING = 16
#: Most vehicles after fleet expansion (len(vehicles) x fleet.copies).
MAX_VEHICLES = 100_000
#: Most RBF nodes per axis (controller.rbf_nodes; the paper: 11).
MAX_RBF_NODES = 10_000
#: Most steps of any kind: control steps (duration_s / dt_s), SUMO steps ((warmup_s +
#: duration_s) / step_length_s), the delay line's (tau_s / dt_s), the recording interval
#: (record_interval_s / dt_s): 1e9 control steps are 11.6 days at 1 ms.
MAX_STEPS = 10**9
#: Largest time given to SUMO (its step, warm-up, end, teleport time, detector period)
#: [s]: SUMO counts time in integer milliseconds.
MAX_SUMO_TIME_S = 1e9
#: Most detector stations (detectors.stations_m; each an E1 loop on every lane).
MAX_STATIONS = 1000
#: Smallest detector period: SUMO's time resolution [s].
MIN_SUMO_PERIOD_S = 0.001
#: Largest background demand per lane [veh/h]: above what any lane carries (about 2 400
#: veh/h), so that SUMO's flows stay valid (its refusal of a repetition rate names no key).
MAX_LANE_DEMAND_VPH = 10_000.0
#: A vehicle id: what SUMO and its XML outputs (written unescaped), the CSVs and the
#: fleet copies' ids (``<id>.<k>``) carry safely.
ID_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
ID_RULE = ("1 to 64 ASCII letters, digits, '_', '.' or '-', not starting with '.' or '-' "
           "(SUMO writes ids unescaped into its XML outputs)")
#: Two footprints overlap when the gap between them is below this [m] (rounding).
OVERLAP_TOLERANCE_M = 1e-6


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


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str  # the file it came from
    dt_s: float  # control step [s]
    duration_s: float  # [s]
    record_interval_s: float  # [s]
    seed: int
    vehicles: tuple[Vehicle, ...]
    leader: tuple[LeaderSegment, ...]
    formation: tuple[FormationStep, ...]
    controller: ControllerConfig
    trigger: TriggerConfig
    plant: PlantConfig
    metrics: MetricsConfig
    fleet: FleetConfig = field(default_factory=lambda: FleetConfig(1, (-100.0, 0.0)))
    road: RoadConfig | None = None  # None: standalone, no SUMO
    sumo: SumoConfig | None = None
    traffic: TrafficConfig | None = None
    detectors: DetectorConfig | None = None
    insertion: InsertionConfig | None = None
    supervisor: SupervisorConfig | None = None
    on_nonfinite: str = "stop"  # a non-finite plant state: 'stop' (failed) or 'continue'
    on_barrier: str = "record"  # |z2| >= sigma2: 'record' and go on, or 'stop' (failed)
    stream: bool | str = "auto"  # the record to disk as it comes: True, False, 'auto'
    formations: FormationsConfig | None = None  # formations in the demand (sumo/formations/demand.py)

    @property
    def streams(self) -> bool:
        """Whether a run streams its record to its output folder (memory flat however
        long the run): ``simulation.stream = true``, or ``"auto"`` and more than
        STREAM_AUTO_SAMPLES vehicle samples (vehicles x recorded samples) to record, or a
        record in memory that would not fit in this machine's memory (memory_needs)."""
        if self.stream == "auto":
            n = len(self.vehicles) * self.fleet.copies
            if n * (self.n_steps // self.record_every + 1) > STREAM_AUTO_SAMPLES:
                return True
            return not _memory_fits(self)[1]
        return bool(self.stream)

    @property
    def cosim(self) -> bool:
        """True when the scenario runs in SUMO (it has a [road])."""
        return self.road is not None

    @property
    def n_steps(self) -> int:
        """Control steps in the run."""
        return int(round(self.duration_s / self.dt_s))

    @property
    def record_every(self) -> int:
        """Control steps between recorded samples."""
        return int(round(self.record_interval_s / self.dt_s))

    @property
    def delay_steps(self) -> int:
        return int(round(self.plant.tau_s / self.dt_s))

    def to_dict(self) -> dict[str, Any]:
        """Every resolved parameter, as plain JSON-able data (the keys of
        :data:`QUIET_DEFAULTS` only where they differ from their default)."""
        out = asdict(self)
        for (section, key), default in QUIET_DEFAULTS.items():
            table = out.get(section)
            if isinstance(table, dict) and table.get(key) == default:
                del table[key]
        if out.get("formations") is None:
            out.pop("formations", None)
        for (section, key), default in QUIET_DEFAULTS.items():
            pass
        for step in out["formation"]:  # the paper's step: recorded as before the key came
            if step.get("transition_s") == 0.0:
                del step["transition_s"]
        return out

    def expanded(self) -> "Scenario":
        """The scenario with its fleet copies written out as vehicles (copies = 1)."""
        if self.fleet.copies == 1:
            return self
        sx, sy = self.fleet.shift_m
        vehicles, steps = [], []
        for k in range(self.fleet.copies):
            for v in self.vehicles:
                vid = v.id if k == 0 else f"{v.id}.{k}"
                vehicles.append(Vehicle(vid, v.mass_kg,
                                        (v.position_m[0] + k * sx, v.position_m[1] + k * sy),
                                        v.velocity_mps))
        for st in self.formation:
            offs = tuple((dx + k * sx, dy + k * sy) for k in range(self.fleet.copies)
                         for dx, dy in st.offsets_m)
            steps.append(FormationStep(st.t_s, offs, st.transition_s))
        return Scenario(**{**self.__dict__, "vehicles": tuple(vehicles),
                           "formation": tuple(steps),
                           "fleet": FleetConfig(1, self.fleet.shift_m)})


# ---------------------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------------------


class _Reader:
    """Reads one table of the raw TOML, remembering which keys were used."""

    def __init__(self, file: str, prefix: str, table: Any):
        self.file, self.prefix = file, prefix
        if not isinstance(table, dict):
            raise ScenarioError(file, prefix, f"must be a table, got {_tname(table)}")
        self.table = table
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, problem: str) -> ScenarioError:
        return ScenarioError(self.file, self.key(name), problem)

    def raw(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name in self.table:
            return self.table[name]
        if default is ...:
            raise self.fail(name, "is required")
        return default

    def number(self, name: str, default: Any = ..., *, check: Callable[[float], str | None] | None = None,
               allow_inf: bool = False) -> float:
        val = self.raw(name, default)
        out = _as_float(val, allow_inf)
        if out is None:
            kind = "a finite number" if not allow_inf else "a number"
            raise self.fail(name, f"must be {kind}, got {_show(val)}")
        if check is not None and (msg := check(out)):
            raise self.fail(name, f"{msg}, got {_show(val)}")
        return out

    def integer(self, name: str, default: Any = ..., *, minimum: int | None = None) -> int:
        val = self.raw(name, default)
        if isinstance(val, bool) or not isinstance(val, int):
            raise self.fail(name, f"must be an integer, got {_show(val)}")
        if minimum is not None and val < minimum:
            raise self.fail(name, f"must be >= {minimum}, got {val}")
        return val

    def text(self, name: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        val = self.raw(name, default)
        if not isinstance(val, str):
            raise self.fail(name, f"must be a string, got {_show(val)}")
        if choices is not None and val not in choices:
            near = difflib.get_close_matches(val, choices, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise self.fail(name, f"must be one of {', '.join(choices)}; got {val!r}{hint}")
        return val

    def vector(self, name: str, default: Any = ..., *, length: int | None = None,
               min_length: int = 1) -> tuple[float, ...]:
        val = self.raw(name, default)
        return _vector(val, length, min_length, lambda p: self.fail(name, p))

    def table_list(self, name: str) -> list:
        val = self.raw(name)
        if not isinstance(val, list) or not val or not all(isinstance(x, dict) for x in val):
            raise self.fail(name, "must be a non-empty array of tables")
        return val

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            name = unknown[0]
            # the top level's known names are every section's, whatever this file uses
            known = sorted(set(SECTIONS) | self.used) if not self.prefix else sorted(self.used)
            value = self.table[name]
            section = not self.prefix and (isinstance(value, dict) or (
                isinstance(value, list) and value and all(isinstance(x, dict) for x in value)))
            raise self.fail(name, f"unknown {'section' if section else 'key'} {name!r} "
                            f"{did_you_mean(name, known)}")


def did_you_mean(name: str, known: Sequence[str]) -> str:
    """``(did you mean 'x'?)`` for the known name closest to a mistyped ``name``
    (difflib), else ``(expected one of: ...)`` listing them."""
    near = difflib.get_close_matches(name, known, n=1)
    if near:
        return f"(did you mean {near[0]!r}?)"
    return f"(expected one of: {', '.join(known)})"


def _tname(val: Any) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(val), type(val).__name__)


def _show(val: Any) -> str:
    text = repr(val)
    return text if len(text) <= 60 else text[:57] + "..."


def _as_float(val: Any, allow_inf: bool) -> float | None:
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        return None
    out = float(val)
    if math.isnan(out) or (math.isinf(out) and not allow_inf):
        return None
    return out


def _vector(val: Any, length: int | None, min_length: int, fail: Callable[[str], ScenarioError]):
    want = f"{length} numbers" if length else f"at least {min_length} number(s)"
    if not isinstance(val, list):
        raise fail(f"must be an array of {want}, got {_show(val)}")
    nums = [_as_float(x, False) for x in val]
    if any(x is None for x in nums):
        raise fail(f"must be an array of finite numbers, got {_show(val)}")
    if (length is not None and len(nums) != length) or len(nums) < min_length:
        raise fail(f"must be an array of {want}, got {len(nums)}")
    return tuple(nums)


def _positive(x: float) -> str | None:
    return None if x > 0 else "must be > 0"


def _non_negative(x: float) -> str | None:
    return None if x >= 0 else "must be >= 0"


def _multiple(value: float, step: float) -> bool:
    ratio = value / step
    if not math.isfinite(ratio) or abs(ratio) > 2.0 ** 62:  # no count of steps
        return False
    k = round(ratio)
    return k >= 0 and abs(k * step - value) <= 1e-9 * max(1.0, abs(value))


def _count(r: "_Reader", name: str, value: float, step: float, step_key: str,
           what: str) -> None:
    """Refuse ``value / step`` above MAX_STEPS (before it is rounded or allocated)."""
    ratio = value / step
    if not ratio <= MAX_STEPS:  # (also inf)
        raise r.fail(name, f"gives {ratio:.3g} {what} ({r.key(name)} / {step_key}); at most "
                     f"{MAX_STEPS:.0e}, got {value:g}")


def _at_most(r: "_Reader", name: str, value: float, limit: float, why: str) -> None:
    if value > limit:
        raise r.fail(name, f"must be <= {limit:g} ({why}), got {value:g}")


# ---------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------

#: Keys added after the first release that summary.json lists only when they are set
#: away from their default, so that the record of a scenario that does not use them stays
#: what it was: (section, key) -> default.
QUIET_DEFAULTS: dict[tuple[str, str], Any] = {
    ("road", "frame_lane_width_m"): 5.0,
    ("traffic", "ramp_route"): (),
    ("traffic", "ramp_demand_vph"): 0.0,
    **{("sumo", key): default for key, default in SUMO_OPTIONAL_FIELDS.items()},
}

SECTIONS = ("name", "description", "simulation", "vehicles", "leader", "formation",
            "controller", "trigger", "plant", "metrics", "fleet", "road", "sumo", "traffic",
            "detectors", "insertion", "supervisor", "formations")
COLLISION_ACTIONS = ("warn", "teleport", "remove", "none")
CAR_FOLLOWING = ("Krauss", "IDM", "EIDM", "ACC", "CACC", "KraussPS", "W99")
LANE_CHANGE = ("", "LC2013", "SL2015")

#: The paper's disturbance p(t) (not given in the paper; see docs/paper-fidelity.md) [N].
DEFAULT_DISTURBANCE = (
    DisturbanceTerm("x", 200.0, 0.5, 0.0, "sin"),
    DisturbanceTerm("x", 100.0, 1.0, 0.0, "cos"),
    DisturbanceTerm("y", 100.0, 0.4, 1.0, "sin"),
)


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = (), *,
         checks: Sequence[Callable[[Scenario], None]] = ()) -> Scenario:
    """Load, override and validate a scenario file.

    What needs more than the file (its ``[road]`` against the SUMO network) is checked by
    the layer that owns it: :func:`sumo_formation.sumo.checks.load` passes its checks
    here, ``checks``, each called with the scenario and raising ScenarioError.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    overrides : list of str
        ``key=value`` strings (dotted keys, TOML values; array entries by index, e.g.
        ``vehicles.0.mass_kg=2000``), applied before validation.

    Raises
    ------
    ScenarioError
        Naming the file, the key and the problem.
    """
    path = Path(path)
    file = str(path)
    raw = _read_toml(path, ())
    keys = set()
    for item in overrides:
        keys.add(apply_override(raw, item, file))
    if "sumo.config" in keys and _names(raw, "sumo", "config") and not keys & {
            "road.network", "road"}:
        _forget_network(raw)  # the file's: a config set by --set brings its network
    try:
        sc = from_dict(raw, file)
        for check in checks:
            check(sc)
        return sc
    except ScenarioError as exc:
        # the key set, or the section or array entry it lies in (``--set controler.x=1``)
        if exc.key in keys or (exc.problem.startswith("unknown ") and
                               any(k.startswith(f"{exc.key}.") for k in keys)):
            raise ScenarioError(exc.file, exc.key, f"{exc.problem} (from --set)") from None
        raise


def read_text(path: Path, file: str, key: str, what: str = "scenario") -> str:
    """The text of a scenario (or study: ``what``) file: a regular file of at most
    MAX_FILE_BYTES, checked before anything is read (a FIFO, a device or a folder is
    refused, not read); ScenarioError(file, key, ...) otherwise."""
    import stat

    try:
        mode = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(file, key, "no such file" if key == "(file)"
                            else f"no such file: {path}") from None
    except OSError as exc:
        raise ScenarioError(file, key, f"cannot be read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode.st_mode):
        kind = ("a folder" if stat.S_ISDIR(mode.st_mode) else "a FIFO (named pipe)"
                if stat.S_ISFIFO(mode.st_mode) else "a device" if
                stat.S_ISCHR(mode.st_mode) or stat.S_ISBLK(mode.st_mode) else "a socket"
                if stat.S_ISSOCK(mode.st_mode) else "not a file")
        where = "" if key == "(file)" else f"{path} is "
        raise ScenarioError(file, key, f"{where}{kind}, not a regular file: a {what} is "
                            "read from a regular file only")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(file, key, f"cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        where = "" if key == "(file)" else f"{path}: "
        raise ScenarioError(file, key, f"{where}larger than {MAX_FILE_BYTES / 2**20:g} MiB, more "
                            f"than any {what} needs (not read)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(file, key, f"cannot be read: {exc}") from None


def _parse_toml(text: str) -> dict:
    """tomllib.loads; RecursionError (arrays or tables nested thousands deep) as
    _TooDeep, and a result nested deeper than MAX_NESTING as _TooDeep too."""
    try:
        raw = tomllib.loads(text)
    except RecursionError:
        raise _TooDeep() from None
    if _depth(raw) > MAX_NESTING:
        raise _TooDeep()
    return raw


class _TooDeep(Exception):
    pass


def _depth(value: Any) -> int:
    """How deep arrays and tables nest in ``value`` (a scalar: 0), without recursion."""
    deepest, todo = 0, [(value, 1)]
    while todo:
        val, d = todo.pop()
        if isinstance(val, dict):
            val = list(val.values())
        elif not isinstance(val, list):
            continue
        deepest = max(deepest, d)
        if d <= MAX_NESTING:
            todo.extend((v, d + 1) for v in val)
    return deepest


def _read_toml(path: Path, chain: tuple[Path, ...], key: str = "(file)",
               referrer: str | None = None) -> dict:
    """Parse a scenario file; ``extends = "other.toml"`` (relative to the file) merges it
    over the scenario it names: tables key by key, everything else replaced."""
    file = str(path)
    text = read_text(path, referrer or file, key)
    try:
        raw = _parse_toml(text)
    except _TooDeep:
        raise ScenarioError(file, "(syntax)", f"arrays or tables nested deeper than "
                            f"{MAX_NESTING} levels (more than any scenario needs)") from None
    except tomllib.TOMLDecodeError as exc:
        if text.lstrip().startswith("<") and "<configuration" in text[:4000]:
            raise ScenarioError(file, "(file)", "a SUMO configuration, not a scenario: name it "
                                "in a scenario's [sumo] config = \"...\" (see "
                                "scenarios/hamburg.toml)") from None
        raise ScenarioError(file, "(syntax)", f"not valid TOML: {exc}") from None
    _resolve_paths(raw, path.parent, file)
    base = raw.pop("extends", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ScenarioError(file, "extends", f"must be a file name, got {_show(base)}")
    if "\x00" in base:
        raise ScenarioError(file, "extends", "a file name cannot hold a NUL character")
    base_path = (path.parent / base).resolve()
    if base_path in chain or base_path == path.resolve():
        raise ScenarioError(file, "extends", f"{base} extends itself")
    merged = _read_toml(base_path, chain + (path.resolve(),), "extends", file)
    if _names(raw, "sumo", "config") and not _names(raw, "road", "network"):
        _forget_network(merged)  # this file's config brings its network (README)
    _deep_merge(merged, raw)
    return merged


def _names(raw: dict, section: str, key: str) -> bool:
    """Whether the raw data sets ``section.key`` itself (``""``, no config, is not set)."""
    table = raw.get(section)
    return isinstance(table, dict) and table.get(key, "") != ""


def _forget_network(raw: dict) -> None:
    """Drop an inherited ``road.network``: a ``sumo.config`` named after it (in a file
    that extends, or by ``--set``) without a network beside it runs on its own network,
    not on the one of the scenario it extends (paper.toml's straight road)."""
    road = raw.get("road")
    if isinstance(road, dict):
        road.pop("network", None)


#: Keys holding file names; a relative one is relative to the file that sets it.
PATH_KEYS = (("road", "network"), ("sumo", "config"), ("sumo", "route_files"),
             ("sumo", "additional_files"))


def _resolve_paths(raw: dict, folder: Path, file: str) -> None:
    for section, key in PATH_KEYS:
        table = raw.get(section)
        if not isinstance(table, dict):
            continue

        def resolve(value: str) -> str:
            if "\x00" in value:  # no file system takes it (os.stat: ValueError)
                raise ScenarioError(file, f"{section}.{key}",
                                    "a file name cannot hold a NUL character")
            return value if not value or Path(value).is_absolute() else \
                str((folder / value).resolve())

        if isinstance(table.get(key), str):
            table[key] = resolve(table[key])
        elif isinstance(table.get(key), list):
            table[key] = [resolve(v) if isinstance(v, str) else v for v in table[key]]


def _deep_merge(into: dict, over: dict) -> None:
    for key, val in over.items():
        if isinstance(val, dict) and isinstance(into.get(key), dict):
            _deep_merge(into[key], val)
        else:
            into[key] = val


def parse_override(item: str, file: str = "--set") -> tuple[str, Any]:
    """Split ``key=value``; the value is read as a TOML value, else taken as a string."""
    if "=" not in item:
        raise ScenarioError("--set", item, "expected key=value")
    key, text = (s.strip() for s in item.split("=", 1))
    if not key:
        raise ScenarioError("--set", item, "expected key=value")
    try:
        value = _parse_toml(f"v = {text}")["v"]
    except _TooDeep:
        raise ScenarioError(file, key, f"the value nests arrays or tables deeper than "
                            f"{MAX_NESTING - 1} levels, more than any scenario needs "
                            "(from --set)") from None
    except tomllib.TOMLDecodeError:
        value = text
    return key, value


def apply_override(raw: dict, item: str, file: str = "--set") -> str:
    """Apply one ``key=value`` override to the raw TOML data in place; return the key."""
    key, value = parse_override(item, file)
    parts = key.split(".")
    if len(parts) > MAX_NESTING:
        raise ScenarioError(file, key[:60] + "...", f"a key of {len(parts)} parts, more than "
                            f"any scenario nests ({MAX_NESTING}) (from --set)")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            node = _list_item(node, part, where, file)
        else:
            node = node.setdefault(part, {})
        if not isinstance(node, (dict, list)):
            raise ScenarioError(file, where, f"is not a table, cannot set {key} (from --set)")
    last = parts[-1]
    if isinstance(node, list):
        idx = _list_index(node, last, key, file)
        node[idx] = value
    else:
        node[last] = value
    return key


def _list_index(node: list, part: str, where: str, file: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ScenarioError(file, where, f"no entry {part!r} in an array of {len(node)} (from --set)")
    return int(part)


def _list_item(node: list, part: str, where: str, file: str) -> Any:
    return node[_list_index(node, part, where, file)]


def from_dict(raw: dict, file: str = "<dict>") -> Scenario:
    """Validate raw scenario data (as parsed from TOML) into a :class:`Scenario`."""
    top = _Reader(file, "", raw)
    name = top.text("name", Path(file).stem)
    description = top.text("description", "")

    sim = _Reader(file, "simulation", top.raw("simulation", {}))
    dt = sim.number("dt_s", 1e-3, check=_positive)
    duration = sim.number("duration_s", check=_positive)
    rec = sim.number("record_interval_s", 0.01, check=_positive)
    seed = sim.integer("seed", 0, minimum=0)
    on_nonfinite = sim.text("on_nonfinite", "stop", choices=("stop", "continue"))
    on_barrier = sim.text("on_barrier", "record", choices=("record", "stop"))
    stream = sim.raw("stream", "auto")
    if not (isinstance(stream, bool) or stream == "auto"):
        raise sim.fail("stream", f'must be true, false or "auto", got {_show(stream)}')
    sim.done()
    _count(sim, "duration_s", duration, dt, "simulation.dt_s", "control steps")
    _count(sim, "record_interval_s", rec, dt, "simulation.dt_s", "control steps")
    if not _multiple(duration, dt):
        raise sim.fail("duration_s", f"must be a multiple of simulation.dt_s = {dt}, got {duration}")
    if not _multiple(rec, dt) or rec < dt:
        raise sim.fail("record_interval_s", f"must be a multiple of simulation.dt_s = {dt}, got {rec}")

    many = isinstance(raw.get("formations"), dict)  # formations in the demand
    vehicles = _vehicles(file, top.table_list("vehicles"), placed=not many)
    if many:  # every formation's leader cruises and its offsets follow its layout
        for sec in ("leader", "formation", "fleet"):
            if sec in raw:
                top.used.add(sec)
                raise top.fail(sec, "does not apply with [formations] (each formation's "
                               "leader cruises, its layout is formations.layout)")
        leader = (LeaderSegment(0.0, (0.0,), (0.0,)),)
        formation = (FormationStep(0.0, tuple((0.0, 0.0) for _ in vehicles), 0.0),)
    else:
        leader = _leader(file, top.raw("leader"))
        formation = _formation(file, top.table_list("formation"), len(vehicles), duration)
    controller = _controller(file, top.raw("controller", {}))
    trigger = _trigger(file, top.raw("trigger", {}), controller.preset)
    plant = _plant(file, top.raw("plant", {}), dt)
    metrics = _metrics(file, top.raw("metrics", {}), duration)
    fleet = _fleet(file, top.raw("fleet", {}))
    _check_sizes(file, vehicles, fleet, controller)
    sumo_sections = ("road", "sumo", "traffic", "detectors", "insertion", "supervisor",
                     "formations")
    road = sumo = traffic = detectors = insertion = supervisor = formations = None
    if "road" in raw:
        sumo_table = top.raw("sumo", {})
        user = _user_config(file, sumo_table)
        road = _road(file, top.raw("road"), user)
        sumo = _sumo(file, sumo_table, dt, user, duration)
        traffic = _traffic(file, top.raw("traffic", {}), user is not None)
        sim_table = raw.get("simulation")
        if user is not None and "seed" in user[1] and not (
                isinstance(sim_table, dict) and "seed" in sim_table):
            seed = _config_int(file, user, "seed")
        detectors = _detectors(file, top.raw("detectors", {}))
        insertion = _insertion(file, top.raw("insertion", {}))
        supervisor = _supervisor(file, top.raw("supervisor", {}))
        if "formations" in raw:
            formations = _formations(file, top.raw("formations"), traffic, len(vehicles),
                                     duration)
    else:
        for sec in sumo_sections[1:]:
            if sec in raw:
                top.used.add(sec)
                raise top.fail(sec, "needs a [road] section (a SUMO network to run on)")
    top.done()
    sc = Scenario(name, description, file, dt, duration, rec, seed, vehicles, leader,
                  formation, controller, trigger, plant, metrics, fleet, road, sumo,
                  traffic, detectors, insertion, supervisor, on_nonfinite, on_barrier, stream,
                  formations)
    _check_ids(sc)
    _check_memory(sc)
    if formations is None:
        check_footprints(sc)
    return sc


def _vehicles(file: str, items: list, placed: bool = True) -> tuple[Vehicle, ...]:
    """``placed``: each vehicle has its start position and velocity; False (a
    ``[formations]`` scenario, whose vehicles are the members of every formation) refuses
    them: where and how fast a formation enters is the formations' business."""
    out, seen = [], set()
    for i, item in enumerate(items):
        r = _Reader(file, f"vehicles.{i}", item)
        vid = r.text("id")
        if not ID_RE.fullmatch(vid):
            raise r.fail("id", f"must be {ID_RULE}, got {_show(vid)}")
        if vid in seen:
            raise r.fail("id", f"duplicate vehicle id {vid!r}")
        seen.add(vid)
        mass = r.number("mass_kg", check=_positive)
        if not placed:
            for key in ("position_m", "velocity_mps"):
                if key in item:
                    r.used.add(key)
                    raise r.fail(key, "does not apply with [formations] (each formation "
                                 "enters where its route starts, at formations.entry_speed_mps)")
        pos = r.vector("position_m", length=2) if placed else (0.0, 0.0)
        vel = r.vector("velocity_mps", [0.0, 0.0], length=2) if placed else (0.0, 0.0)
        r.done()
        out.append(Vehicle(vid, mass, pos, vel))
    return tuple(out)


def _leader(file: str, table: Any) -> tuple[LeaderSegment, ...]:
    r = _Reader(file, "leader", table)
    items = r.table_list("segments")
    r.done()
    out = []
    for i, item in enumerate(items):
        s = _Reader(file, f"leader.segments.{i}", item)
        t0 = s.number("t_start_s", check=_non_negative)
        xs = s.vector("x_m")
        ys = s.vector("y_m", [0.0])
        s.done()
        if i == 0 and t0 != 0.0:
            raise s.fail("t_start_s", f"the first segment must start at 0, got {t0}")
        if out and t0 <= out[-1].t_start_s:
            raise s.fail("t_start_s", f"segments must start in increasing time order, got {t0} "
                         f"after {out[-1].t_start_s}")
        out.append(LeaderSegment(t0, xs, ys))
    return tuple(out)


def _formation(file: str, items: list, n: int, duration: float) -> tuple[FormationStep, ...]:
    out = []
    for i, item in enumerate(items):
        r = _Reader(file, f"formation.{i}", item)
        t = r.number("t_s", check=_non_negative)
        offs = r.raw("offsets_m")
        ramp = r.number("transition_s", 0.0, check=_non_negative)
        r.done()
        if i == 0 and t != 0.0:
            raise r.fail("t_s", f"the first formation must hold from 0, got {t}")
        if out and t <= out[-1].t_s:
            raise r.fail("t_s", f"formation times must increase, got {t} after {out[-1].t_s}")
        if i == 0 and ramp != 0.0:
            raise r.fail("transition_s", f"the first formation has no previous phase to move "
                         f"from: must be 0, got {ramp:g}")
        if not isinstance(offs, list) or len(offs) != n:
            got = len(offs) if isinstance(offs, list) else _show(offs)
            raise r.fail("offsets_m", f"must hold one [dx, dy] per vehicle ({n}), got {got}")
        rows = tuple(_vector(o, 2, 2, lambda p, j=j: r.fail(f"offsets_m.{j}", p))
                     for j, o in enumerate(offs))
        out.append(FormationStep(t, rows, ramp))
    for i in range(1, len(out) - 1):  # a transition ends by the next phase's start
        t, ramp, end = out[i].t_s, out[i].transition_s, out[i + 1].t_s
        if t + ramp > end:
            raise ScenarioError(file, f"formation.{i}.transition_s",
                                f"must end by the next phase's t_s = {end:g} s (at most "
                                f"{end - t:g} s after t_s = {t:g} s), got {ramp:g}")
    return tuple(out)


def _controller(file: str, table: Any) -> ControllerConfig:
    r = _Reader(file, "controller", table)
    preset = r.text("preset", "consistent", choices=PRESETS)
    d = PRESET_DEFAULTS[preset]
    vals: dict[str, Any] = {}
    for key in ("o1", "o2", "b1", "b2", "g", "s", "c", "sigma1", "sigma2", "rbf_width"):
        vals[key] = r.number(key, d[key], check=_positive)
    vals["l"] = r.number("l", d["l"], check=_non_negative)
    vals["vm"] = r.number("vm", d["vm"], check=_positive, allow_inf=True)
    vals["rate_limit"] = r.number("rate_limit", d["rate_limit"], check=_positive, allow_inf=True)
    vals["delta"] = r.number("delta", d["delta"],
                             check=lambda x: None if 0 < x < 1 else "must be in (0, 1)")
    vals["rbf_nodes"] = r.integer("rbf_nodes", d["rbf_nodes"], minimum=1)
    vals["rbf_v_min"] = r.number("rbf_v_min", d["rbf_v_min"])
    vals["rbf_v_max"] = r.number("rbf_v_max", d["rbf_v_max"])
    r.done()
    if vals["rbf_v_max"] < vals["rbf_v_min"]:
        raise r.fail("rbf_v_max", f"must be >= controller.rbf_v_min = {vals['rbf_v_min']}, "
                     f"got {vals['rbf_v_max']}")
    return ControllerConfig(preset=preset, **vals)


def _trigger(file: str, table: Any, preset: str) -> TriggerConfig:
    r = _Reader(file, "trigger", table)
    d = PRESET_TRIGGER_DEFAULTS[preset]
    rule = r.text("rule", "dynamic", choices=RULES)
    rho = r.number("rho", d["rho"], check=lambda x: None if 0 < x < 1 else "must be in (0, 1)")
    phi = r.number("phi", d["phi"], check=_positive)
    rho_bar = r.number("rho_bar", PRESET_DEFAULTS[preset]["rho_bar"], check=_positive)
    eps1 = r.number("eps1", d["eps1"], check=_positive)
    eps2 = r.number("eps2", d["eps2"], check=_positive)
    threshold = r.number("threshold", phi, check=_positive)
    r.done()
    if not rho_bar > phi / (1 - rho):
        raise r.fail("rho_bar", f"must exceed trigger.phi / (1 - trigger.rho) = "
                     f"{phi / (1 - rho):.6g}, got {rho_bar:g}")
    return TriggerConfig(rule, rho, phi, rho_bar, eps1, eps2, threshold)


def _plant(file: str, table: Any, dt: float) -> PlantConfig:
    r = _Reader(file, "plant", table)
    tau = r.number("tau_s", 0.1, check=_non_negative)
    sat = r.number("saturation_mps2", 4.5, check=_positive)
    rho_air = r.number("air_density_kgpm3", 1.206, check=_non_negative)
    area = r.number("frontal_area_m2", 5.58, check=_non_negative)
    cd = r.number("drag_coefficient", 0.3, check=_non_negative)
    terms_raw = r.raw("disturbance", None)
    r.done()
    _count(r, "tau_s", tau, dt, "simulation.dt_s", "delay steps")
    if not _multiple(tau, dt):
        raise r.fail("tau_s", f"must be a multiple of simulation.dt_s = {dt}, got {tau}")
    if terms_raw is None:
        terms = DEFAULT_DISTURBANCE
    else:
        if not isinstance(terms_raw, list) or not all(isinstance(x, dict) for x in terms_raw):
            raise r.fail("disturbance", "must be an array of tables ([] for none)")
        terms = []
        for i, item in enumerate(terms_raw):
            t = _Reader(file, f"plant.disturbance.{i}", item)
            terms.append(DisturbanceTerm(
                axis=t.text("axis", choices=("x", "y")),
                amplitude_n=t.number("amplitude_n"),
                omega_radps=t.number("omega_radps"),
                phase_rad=t.number("phase_rad", 0.0),
                kind=t.text("kind", "sin", choices=("sin", "cos")),
            ))
            t.done()
        terms = tuple(terms)
    return PlantConfig(tau, sat, rho_air, area, cd, terms)


def _metrics(file: str, table: Any, duration: float) -> MetricsConfig:
    r = _Reader(file, "metrics", table)
    times = r.vector("error_times_s", [20.0, 29.9, 50.0])
    band = r.number("settle_band_m", 0.1, check=_positive)
    foot = r.vector("footprint_m", [5.0, 1.8], length=2)
    r.done()
    for t in times:  # times after the end of a shortened run are simply not reported
        if t < 0:
            raise r.fail("error_times_s", f"every time must be >= 0, got {t}")
    if min(foot) <= 0:
        raise r.fail("footprint_m", f"length and width must be > 0, got {list(foot)}")
    return MetricsConfig(times, band, foot)


def _fleet(file: str, table: Any) -> FleetConfig:
    r = _Reader(file, "fleet", table)
    copies = r.integer("copies", 1, minimum=1)
    shift = r.vector("shift_m", [-100.0, 0.0], length=2)
    r.done()
    return FleetConfig(copies, shift)


def _string_list(r: _Reader, name: str, default: Any = ...) -> tuple[str, ...]:
    val = r.raw(name, default)
    if not isinstance(val, list) or not all(isinstance(x, str) and x for x in val):
        raise r.fail(name, f"must be an array of non-empty strings, got {_show(val)}")
    return tuple(val)


def _boolean(r: _Reader, name: str, default: Any = ...) -> bool:
    val = r.raw(name, default)
    if not isinstance(val, bool):
        raise r.fail(name, f"must be true or false, got {_show(val)}")
    return val


def _road(file: str, table: Any, user: tuple[Path, dict] | None = None) -> RoadConfig:
    r = _Reader(file, "road", table)
    if user is not None:  # omitted: the config's network; given: it must be the config's
        cfg_net = _config_network(file, user)
        network = r.text("network", str(cfg_net))
        if Path(network).resolve() != cfg_net.resolve():
            raise ScenarioError(file, "sumo.config", f"{user[0]}: its network {cfg_net} is "
                                f"not road.network {network}")
    else:
        network = r.text("network")
    route = _string_list(r, "route")
    if not route:
        raise r.fail("route", "must name at least one edge")
    lane = r.integer("reference_lane", 2, minimum=0)
    start = r.number("start_m", 500.0, check=_non_negative)
    frame_width = r.number("frame_lane_width_m", 5.0, check=_non_negative)
    r.done()
    path = Path(network)
    if not path.is_absolute():
        path = (Path(file).resolve().parent / path) if Path(file).exists() else path
    if not path.is_file():
        raise r.fail("network", f"no such file: {path}")
    return RoadConfig(str(path.resolve()), route, lane, start, frame_width)


def _sumo(file: str, table: Any, dt: float, user: tuple[Path, dict] | None = None,
          duration: float = 0.0) -> SumoConfig:
    r = _Reader(file, "sumo", table)
    r.raw("config", "")  # read by _user_config
    routes = _file_list(r, "route_files")
    adds = _file_list(r, "additional_files")
    opts = user[1] if user is not None else {}
    step_default = _config_float(file, user, "step-length") if "step-length" in opts else 0.1
    step = r.number("step_length_s", step_default, check=_positive)
    warmup = r.number("warmup_s", 120.0, check=_non_negative)
    lat = r.number("lateral_resolution_m", 0.8, check=_non_negative)
    action = r.text("collision_action", "warn", choices=COLLISION_ACTIONS)
    junctions = _boolean(r, "collision_check_junctions", True)
    teleport = r.number("time_to_teleport_s", -1.0)
    precision = r.integer("output_precision", 4, minimum=0)
    ttc = r.number("ssm_ttc_s", 3.0, check=_positive)
    drac = r.number("ssm_drac_mps2", 3.0, check=_positive)
    pet = r.number("ssm_pet_s", 2.0, check=_positive)
    extra = _string_list(r, "extra_args", [])
    outputs = {"emissions": _boolean(r, "emissions", False),
               "fcd_all": _boolean(r, "fcd_all", True),
               "fcd_period_s": r.number("fcd_period_s", 0.0, check=_non_negative)}
    r.done()
    if outputs["fcd_period_s"] and not _multiple(outputs["fcd_period_s"], step):
        raise r.fail("fcd_period_s", f"must be a multiple of sumo.step_length_s = {step}, "
                     f"got {outputs['fcd_period_s']:g}")
    sumo_time = "SUMO counts time in integer milliseconds"
    for key, value in (("step_length_s", step), ("warmup_s", warmup),
                       ("time_to_teleport_s", teleport)):
        _at_most(r, key, value, MAX_SUMO_TIME_S, sumo_time)
    if not (warmup + duration) / step <= MAX_STEPS:
        raise r.fail("warmup_s", f"gives {(warmup + duration) / step:.3g} SUMO steps ((sumo."
                     f"warmup_s + simulation.duration_s) / sumo.step_length_s); at most "
                     f"{MAX_STEPS:.0e}, got {warmup:g}")
    if not _multiple(step, dt) or step < dt:
        raise r.fail("step_length_s", f"must be a multiple of simulation.dt_s = {dt}, got {step}")
    if abs(step * 1000 - round(step * 1000)) > 1e-6:
        raise r.fail("step_length_s", f"must be a whole number of milliseconds, got {step}")
    if not _multiple(warmup, step):
        raise r.fail("warmup_s", f"must be a multiple of sumo.step_length_s = {step}, got {warmup}")
    if precision > 10:
        raise r.fail("output_precision", f"must be <= 10, got {precision}")
    if warmup + duration > MAX_SUMO_TIME_S:
        raise r.fail("warmup_s", f"with simulation.duration_s ends SUMO's run after "
                     f"{MAX_SUMO_TIME_S:g} s ({sumo_time}), got {warmup:g}")
    if user is None:
        return SumoConfig(step, warmup, lat, action, junctions, teleport, precision, ttc, drac,
                          pet, extra, route_files=routes, additional_files=adds, **outputs)
    deferred = tuple(opt for key, opt in DEFERRABLE.items()
                     if key not in table and opt in opts)
    begin = _config_float(file, user, "begin") if "begin" in opts else 0.0
    if begin + warmup + duration > MAX_SUMO_TIME_S:
        raise ScenarioError(file, "sumo.config", f"{user[0]}: its begin {begin:g} s plus "
                            f"sumo.warmup_s and simulation.duration_s ends after "
                            f"{MAX_SUMO_TIME_S:g} s ({sumo_time})")
    return SumoConfig(step, warmup, lat, action, junctions, teleport, precision, ttc, drac,
                      pet, extra, config=str(user[0]), route_files=routes,
                      additional_files=adds, deferred=deferred, begin_s=begin, **outputs)


#: ``[sumo]`` keys whose SUMO option the user's config may set instead: when the scenario
#: does not set the key, the config's value holds (the option is not given to SUMO).
#: What the package needs to measure (outputs, SSM device, precision, the collision
#: gap rule) is always the package's; step length and seed are passed resolved.
DEFERRABLE = {"lateral_resolution_m": "lateral-resolution",
              "collision_action": "collision.action",
              "collision_check_junctions": "collision.check-junctions",
              "time_to_teleport_s": "time-to-teleport"}


def _user_config(file: str, table: Any) -> tuple[Path, dict] | None:
    """``sumo.config`` read: (resolved path, its options), None when not set."""
    if not isinstance(table, dict) or table.get("config", "") == "":
        return None
    value = table["config"]
    if not isinstance(value, str):
        raise ScenarioError(file, "sumo.config", f"must be a file name, got {_show(value)}")
    path = Path(value)
    # a regular file of at most MAX_FILE_BYTES (a FIFO or a device is not opened)
    read_text(path, file, "sumo.config", what="SUMO configuration")
    try:
        opts = read_sumocfg(path)
    except (OSError, ValueError) as exc:
        raise ScenarioError(file, "sumo.config", f"{path}: cannot be read as a SUMO "
                            f"configuration: {exc}") from None
    for key in ("route-files", "additional-files"):
        for p in sumocfg_files(path, opts.get(key, "")):
            if not p.is_file():
                raise ScenarioError(file, "sumo.config", f"{path}: {key} names {p}: no such file")
    return path, opts


def _config_network(file: str, user: tuple[Path, dict]) -> Path:
    path, opts = user
    nets = sumocfg_files(path, opts.get("net-file", ""))
    if len(nets) != 1:
        raise ScenarioError(file, "sumo.config", f"{path}: names no network (net-file)")
    if not nets[0].is_file():
        raise ScenarioError(file, "sumo.config", f"{path}: its net-file {nets[0]}: no such file")
    return nets[0]


def _config_float(file: str, user: tuple[Path, dict], option: str) -> float:
    text = user[1][option]
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value):
        raise ScenarioError(file, "sumo.config", f"{user[0]}: {option} must be a number of "
                            f"seconds, got {text!r}")
    return value


def _config_int(file: str, user: tuple[Path, dict], option: str) -> int:
    value = _config_float(file, user, option)
    if value != int(value) or value < 0:
        raise ScenarioError(file, "sumo.config", f"{user[0]}: {option} must be an integer "
                            f">= 0, got {user[1][option]!r}")
    return int(value)


def _file_list(r: _Reader, name: str) -> tuple[str, ...]:
    files = _string_list(r, name, [])
    for f in files:
        if not Path(f).is_file():
            raise r.fail(name, f"no such file: {f}")
    return files


def _traffic(file: str, table: Any, user_config: bool = False) -> TrafficConfig:
    r = _Reader(file, "traffic", table)
    enabled = _boolean(r, "enabled", not user_config)
    if enabled and user_config:  # the background is the user's: no second demand on top
        raise r.fail("enabled", "must be false with sumo.config (the background traffic "
                     "comes from the config's routes; add more with sumo.route_files)")
    demand = r.number("demand_vph", 1600.0, check=_non_negative)
    lanes = r.raw("lane_demand_vph", [])
    lanes = _vector(lanes, None, 0, lambda p: r.fail("lane_demand_vph", p)) if lanes != [] else ()
    if any(x < 0 for x in lanes):
        raise r.fail("lane_demand_vph", f"every lane's demand must be >= 0, got {list(lanes)}")
    if any(x > MAX_LANE_DEMAND_VPH for x in lanes):
        raise r.fail("lane_demand_vph", f"every lane's demand must be <= "
                     f"{MAX_LANE_DEMAND_VPH:g} veh/h (more than any lane carries), got "
                     f"{max(lanes):g}")
    share = r.number("car_share", 0.9, check=lambda x: None if 0 <= x <= 1 else "must be in [0, 1]")
    cf = r.text("car_following", "Krauss", choices=CAR_FOLLOWING)
    lc = r.text("lane_change", "", choices=LANE_CHANGE)
    depart = r.raw("depart_speed", "desired")
    gap_lat = r.number("min_gap_lat_m", 1.0, check=_non_negative)
    ramp_route = tuple(_string_list(r, "ramp_route", []))
    ramp_demand = r.number("ramp_demand_vph", 0.0, check=_non_negative)
    r.done()
    if ramp_demand > MAX_LANE_DEMAND_VPH:
        raise r.fail("ramp_demand_vph", f"must be <= {MAX_LANE_DEMAND_VPH:g} veh/h (a ramp "
                     f"has one lane), got {ramp_demand:g}")
    if ramp_demand and not ramp_route:
        raise r.fail("ramp_demand_vph", "needs traffic.ramp_route (the on-ramp's edges)")
    if isinstance(depart, bool) or not isinstance(depart, (str, int, float)):
        raise r.fail("depart_speed", f"must be a SUMO departSpeed keyword or a number, got {_show(depart)}")
    if isinstance(depart, (int, float)):
        if not (math.isfinite(depart) and depart >= 0):
            raise r.fail("depart_speed", f"must be >= 0, got {depart}")
        depart = repr(float(depart))
    elif depart not in ("desired", "max", "avg", "speedLimit", "random", "last"):
        raise r.fail("depart_speed", "must be one of desired, max, avg, speedLimit, random, "
                     f"last or a number; got {depart!r}")
    return TrafficConfig(enabled, demand, lanes, share, cf, lc, depart, gap_lat, ramp_route,
                         ramp_demand)


def _detectors(file: str, table: Any) -> DetectorConfig:
    r = _Reader(file, "detectors", table)
    stations = r.vector("stations_m", [300.0, 700.0, 1100.0, 2000.0])
    period = r.number("period_s", 60.0, check=_positive)
    r.done()
    if not MIN_SUMO_PERIOD_S <= period <= MAX_SUMO_TIME_S:
        raise r.fail("period_s", f"must be in [{MIN_SUMO_PERIOD_S:g}, {MAX_SUMO_TIME_S:g}] s "
                     f"(SUMO counts time in integer milliseconds), got {period:g}")
    if any(x < 0 for x in stations):
        raise r.fail("stations_m", f"every station must be >= 0, got {list(stations)}")
    if len(stations) > MAX_STATIONS:
        raise r.fail("stations_m", f"at most {MAX_STATIONS} stations (an E1 loop on every "
                     f"lane at each), got {len(stations)}")
    return DetectorConfig(stations, period)


def _insertion(file: str, table: Any) -> InsertionConfig:
    r = _Reader(file, "insertion", table)
    policy = r.text("policy", "clear", choices=("clear", "none"))
    ahead = r.number("clear_ahead_m", 10.0, check=_non_negative)
    behind = r.number("clear_behind_m", 30.0, check=_non_negative)
    lateral = r.number("clear_lateral_m", 0.5, check=_non_negative)
    r.done()
    return InsertionConfig(policy, ahead, behind, lateral)


def _formations(file: str, table: Any, traffic: TrafficConfig, n_vehicles: int,
                duration: float) -> FormationsConfig:
    r = _Reader(file, "formations", table)
    control = r.text("control", "controller", choices=FORMATION_CONTROL)
    unit = lambda x: None if 0 <= x <= 1 else "must be in [0, 1]"  # noqa: E731
    share = r.number("share", 0.0, check=lambda x: None if 0 <= x < 1 else "must be in [0, 1)")
    rate = r.number("rate_vph", 0.0, check=_non_negative)
    at = r.vector("at_s", [], min_length=0)
    ramp_share = r.number("ramp_share", -1.0 if traffic.ramp_route else 0.0,
                          check=lambda x: None if x == -1.0 or 0 <= x <= 1 else "must be in [0, 1]")
    arrivals = r.text("arrivals", "poisson", choices=("uniform", "poisson"))
    layout = r.text("layout", "column", choices=FORMATION_LAYOUTS)
    lane = r.integer("lane", 0, minimum=0)
    spacing = r.number("spacing_m", 20.0, check=_positive)
    cruise = r.number("cruise_mps", 30.0, check=_positive)
    accel = r.number("accel_mps2", 1.0, check=_positive)
    decel = r.number("decel_mps2", 3.0, check=_positive)
    trans = r.number("transition_s", 5.0, check=_non_negative)
    merge = r.number("merge_after_m", 30.0, check=_non_negative)
    entry = r.number("entry_speed_mps", 0.0, check=_non_negative)
    capacity = r.integer("capacity", 16, minimum=1)
    end = r.text("end", "release", choices=("release", "remove"))
    end_m = r.number("end_m", 0.0, check=_non_negative)
    r.done()
    given = [k for k, v in (("share", share), ("rate_vph", rate), ("at_s", at)) if v]
    if len(given) > 1:
        raise r.fail("share", "give one of share, rate_vph and at_s (how many formations "
                     f"enter), got {', '.join(given)}")
    if any(not 0 <= t <= duration for t in at):
        raise r.fail("at_s", f"every entry time must be in [0, simulation.duration_s = "
                     f"{duration:g}] s, got {list(at)}")
    if ramp_share == -1.0:  # the ramp's part of the demand
        total = traffic.demand_vph + traffic.ramp_demand_vph
        ramp_share = traffic.ramp_demand_vph / total if total > 0 else 0.0
    elif ramp_share > 0 and not traffic.ramp_route:
        raise r.fail("ramp_share", "needs traffic.ramp_route (the on-ramp's edges)")
    if layout == "pairs" and n_vehicles < 2:
        raise r.fail("layout", "'pairs' needs at least 2 [[vehicles]]")
    if capacity * n_vehicles > MAX_VEHICLES:
        raise r.fail("capacity", f"gives {capacity * n_vehicles} controlled vehicles (capacity "
                     f"x [[vehicles]]); at most {MAX_VEHICLES}")
    if not 0 <= ramp_share <= 1:  # pragma: no cover - checked above
        raise r.fail("ramp_share", unit(ramp_share))
    return FormationsConfig(control, share, rate, tuple(at), ramp_share, arrivals, layout,
                            lane, spacing, cruise, accel, decel, trans, merge, entry, capacity,
                            end, end_m)


def _supervisor(file: str, table: Any) -> SupervisorConfig:
    r = _Reader(file, "supervisor", table)
    d = SupervisorConfig()
    vals = {"enabled": _boolean(r, "enabled", d.enabled)}
    for key in ("min_gap_m", "standstill_m", "corridor_margin_m"):
        vals[key] = r.number(key, getattr(d, key), check=_non_negative)
    for key in ("gap_time_s", "headway_s"):
        vals[key] = r.number(key, getattr(d, key), check=_non_negative)
    vals["courtesy_after_s"] = r.number("courtesy_after_s", d.courtesy_after_s,
                                        check=_non_negative, allow_inf=True)
    for key in ("accept_decel_mps2", "slow_rate_mps2", "release_rate_mps2", "courtesy_decel_mps2"):
        vals[key] = r.number(key, getattr(d, key), check=_positive)
    r.done()
    return SupervisorConfig(**vals)


# ---------------------------------------------------------------------------------------
# Whole-scenario checks: sizes, ids, memory, footprints (before anything is allocated)
# ---------------------------------------------------------------------------------------


def _check_sizes(file: str, vehicles: tuple[Vehicle, ...], fleet: FleetConfig,
                 controller: ControllerConfig) -> None:
    """The counts that size every array: vehicles after fleet expansion, RBF nodes."""
    n = len(vehicles) * fleet.copies
    if n > MAX_VEHICLES:
        key = "fleet.copies" if fleet.copies > 1 else "vehicles"
        raise ScenarioError(file, key, f"gives {n:,} vehicles ({len(vehicles)} x "
                            f"fleet.copies = {fleet.copies:,}); at most {MAX_VEHICLES:,}")
    if controller.rbf_nodes > MAX_RBF_NODES:
        raise ScenarioError(file, "controller.rbf_nodes", f"must be <= {MAX_RBF_NODES:,} "
                            f"(the paper: 11), got {controller.rbf_nodes:,}")


def _check_ids(sc: Scenario) -> None:
    """Vehicle ids unique after fleet expansion: copy k of ``AV1`` is ``AV1.k``."""
    if sc.fleet.copies == 1:
        return
    where = {v.id: i for i, v in enumerate(sc.vehicles)}
    for k in range(1, sc.fleet.copies):
        for v in sc.vehicles:
            vid = f"{v.id}.{k}"
            if vid in where:
                raise ScenarioError(sc.source, "fleet.copies", f"copy {k} of vehicle {v.id!r} "
                                    f"gets the id {vid!r}, which vehicles.{where[vid]} has "
                                    "already: rename that vehicle (copies are named "
                                    "<id>.<k>)")


def machine_memory() -> int | None:
    """The memory a run may use [bytes]: the physical memory, or the cgroup's limit when
    that is lower (a container); None when neither can be read."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        total = None
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text.isdigit():
            total = min(int(text), total) if total else int(text)
    except OSError:
        pass
    return total if total and total > 0 else None


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB" if nbytes >= 2**30 / 10 else f"{nbytes / 2**20:.0f} MiB"


#: Numbers of kernel.py and sumo/lanes.py that size their arrays, mirrored here: both sit
#: above the scenario layer, and kernel.py imports numba, which loading a scenario does not
#: (tests/test_bounds.py holds them equal). The record's are record/columns.py's.
KERNEL_BLOCK_ENTRIES = 1 << 20  # kernel.MAX_BLOCK_ENTRIES
KERNEL_VEHICLE_BLOCK = 64  # kernel.VEHICLE_BLOCK
CHECK_STEP_S = 0.1  # sumo.lanes.CHECK_STEP_S


def memory_needs(sc: Scenario) -> dict[str, tuple[float, str, str]]:
    """The largest arrays a run of ``sc`` holds at once, from their shapes in
    controller.py, plant.py, leader.py, kernel.py, record/ and sumo/lanes.py:
    ``{part: (bytes, what, key)}``; part ``record`` is the in-memory record, ``stream``
    what a streamed record holds instead. About: the arrays, not Python's own objects."""
    n = len(sc.vehicles) * sc.fleet.copies  # vehicles after fleet expansion
    m = sc.controller.rbf_nodes
    f = len(sc.formation)
    steps = sc.duration_s / sc.dt_s
    samples = steps // max(sc.record_interval_s / sc.dt_s, 1.0) + 1  # per vehicle
    delay = max(sc.plant.tau_s / sc.dt_s, 1.0)
    # a co-simulation prefetches the next block on a private copy of the state
    twice = 2 if sc.road is not None else 1
    threads = (os.cpu_count() or 1) if n >= 256 else 1
    vkey = "fleet.copies" if sc.fleet.copies > 1 else "vehicles"
    block = max(KERNEL_BLOCK_ENTRIES // (2 * n), 1)  # control steps in a kernel block
    out = {
        # w_hat (n, 2, m) float64; the kernel's W, exp in/out (m, 2 x 64) per thread
        "weights": (twice * 16.0 * n * m + 8 * m
                    + threads * 3 * 8.0 * m * 2 * min(n, KERNEL_VEHICLE_BLOCK),
                    f"the RBF weights ({n:,} vehicles x 2 axes x {m:,} nodes)",
                    "controller.rbf_nodes"),
        # the delay line's buffer (max(D, 1), n, 2) float64
        "delay": (twice * 16.0 * n * delay,
                  f"the delay line ({delay:,.0f} steps of plant.tau_s / simulation.dt_s x "
                  f"{n:,} vehicles)", "plant.tau_s"),
        # Schedule.offsets and .deltas tiled to (F, n, 2) and the metrics' per-phase
        # (F, n, 2) int64
        "schedule": (48.0 * f * n, f"the formation schedule ({f:,} phases x {n:,} vehicles)",
                     "formation"),
        # about 30 arrays (n, 2) of state, counters and metrics; a kernel block's flags,
        # values (2n x block) and compacted events
        "state": (30 * 16.0 * n + twice * 41.0 * 2 * n * block,
                  f"the state of {n:,} vehicles", vkey),
        # RunResult in memory: times and 7 arrays (samples, n, 2) float64, and as much
        # again while vehicles.csv is formatted
        "record": (2 * ROW_BYTES * n * samples,
                   f"the in-memory record ({n:,} vehicles x {samples:,.0f} samples)",
                   "simulation.stream"),
        # streamed: a buffer of max(FLUSH_ROWS / n, 1) samples, its formatted lines
        "stream": (STREAM_ROW_BYTES * float(max(FLUSH_ROWS, n)),
                   f"the streamed record's buffer ({n:,} vehicles)", vkey),
    }
    if sc.trigger.rule == "continuous":  # every step triggers both axes, kept as events
        rec = out["record"]
        out["record"] = (rec[0] + EVENT_BYTES * 2 * n * steps, rec[1] + f" and "
                         f"{2 * n * steps:,.0f} trigger events", rec[2])
    if sc.road is not None:  # the on-road check's references (samples, n, 2), 4 arrays
        t = sc.duration_s / CHECK_STEP_S + f + 2
        out["check"] = (4 * 16.0 * n * t, f"the on-road check of the references ({t:,.0f} "
                        f"times x {n:,} vehicles)", "simulation.duration_s")
    return out


def _memory_fits(sc: Scenario) -> tuple[bool, bool]:
    """(the run fits in memory with its record streamed, ... with its record in memory)."""
    limit = machine_memory()
    if limit is None:
        return True, True
    needs = memory_needs(sc)
    base = sum(b for k, (b, _, _) in needs.items() if k not in ("record", "stream"))
    return base + needs["stream"][0] <= limit, base + needs["record"][0] <= limit


def _check_memory(sc: Scenario) -> None:
    """Refuse a run whose arrays would not fit in this machine's memory, naming the
    largest of them; ``simulation.stream = false`` when only the streamed record fits."""
    streamed, in_memory = _memory_fits(sc)
    if in_memory or (streamed and sc.stream != False):  # noqa: E712 (True or "auto")
        return
    limit = machine_memory()
    needs = memory_needs(sc)
    parts = {k: v for k, v in needs.items() if k != ("stream" if streamed else "record")}
    total = sum(b for b, _, _ in parts.values())
    if streamed:  # only stream = false keeps it in memory
        b, what, _ = needs["record"]
        raise ScenarioError(sc.source, "simulation.stream", f"needs about {_gib(total)} of "
                            f"memory, {_gib(b)} of it for {what}; this machine has "
                            f"{_gib(limit)}: set simulation.stream = true or \"auto\"")
    b, what, key = max((v for k, v in parts.items() if k != "record"), key=lambda v: v[0])
    raise ScenarioError(sc.source, key, f"needs about {_gib(total)} of memory, {_gib(b)} of "
                        f"it for {what}; this machine has {_gib(limit)}")


def _overlap(pts: "np.ndarray", length: float, width: float) -> tuple[int, int, float] | None:
    """The first pair (i < j, by i then j, among the pairs found) of road-aligned
    footprints (length x width, centred on ``pts`` (n, 2)) that overlap, with its gap
    (record.metrics.footprint_gap: < 0 is the penetration depth); None when none do.
    Footprints that overlap lie in the same or neighbouring cells of a length x width
    grid, and two in one cell always overlap: O(n log n)."""
    import numpy as np

    n = len(pts)
    if n < 2:
        return None

    def gaps(i, j):
        gx = np.abs(pts[i, 0] - pts[j, 0]) - length
        gy = np.abs(pts[i, 1] - pts[j, 1]) - width
        return np.where((gx > 0) & (gy > 0), np.hypot(gx, gy), np.maximum(gx, gy))

    if n <= 128:
        i, j = np.triu_indices(n, 1)
    else:
        cx, cy = np.floor(pts[:, 0] / length), np.floor(pts[:, 1] / width)
        ux, rx = np.unique(cx, return_inverse=True)
        uy, ry = np.unique(cy, return_inverse=True)
        stride = len(uy) + 1
        key = rx.astype(np.int64) * stride + ry
        order = np.argsort(key, kind="stable")
        sk = key[order]
        same = np.flatnonzero(sk[1:] == sk[:-1])
        pi, pj = [order[same]], [order[same + 1]]

        def rank(u, values):
            r = np.minimum(np.searchsorted(u, values), len(u) - 1)
            return r, u[r] == values

        for ddx, ddy in ((0, 1), (1, -1), (1, 0), (1, 1)):
            nx, okx = rank(ux, cx + ddx)
            ny, oky = rank(uy, cy + ddy)
            nkey = nx.astype(np.int64) * stride + ny
            pos = np.minimum(np.searchsorted(sk, nkey), n - 1)
            hit = np.flatnonzero(okx & oky & (sk[pos] == nkey))
            pi.append(hit)
            pj.append(order[pos[hit]])
        i, j = np.concatenate(pi), np.concatenate(pj)
        i, j = np.minimum(i, j), np.maximum(i, j)
    g = gaps(i, j)
    bad = np.flatnonzero(g < -OVERLAP_TOLERANCE_M)
    if not bad.size:
        return None
    first = bad[np.lexsort((j[bad], i[bad]))[0]]
    return int(i[first]), int(j[first]), float(g[first])


#: Points at which check_footprints samples a formation transition's path (tau = k / N).
TRANSITION_SAMPLES = 32


def check_footprints(sc: Scenario, where: str = "") -> None:
    """No two vehicles' footprints (metrics.footprint_m, centred on the slot) on top of
    each other: at the start (vehicles.position_m), in any formation phase and along a
    phase's transition (sampled at TRANSITION_SAMPLES points). Fleet
    copies are held to it in a co-simulation, where they share the road; standalone
    copies never meet (stacked copies, fleet.shift_m = [0, 0], are how a study repeats
    one formation). ``where`` is added to the message (sumo/checks.py checks the slots
    mapped onto the network's lanes too: " on the network's lanes")."""
    import numpy as np

    length, width = sc.metrics.footprint_m
    n = len(sc.vehicles)
    copies = sc.fleet.copies if sc.road is not None else 1
    shifts = np.arange(copies)[:, None] * np.asarray(sc.fleet.shift_m)  # (copies, 2)
    foot = f"footprints of {length:g} x {width:g} m, metrics.footprint_m"

    def name(i: int) -> str:
        k, b = divmod(i, n)
        return sc.vehicles[b].id if k == 0 else f"{sc.vehicles[b].id}.{k}"

    def clash(slots, key_base, what):
        pts = (np.asarray(slots, dtype=float)[None] + shifts[:, None]).reshape(-1, 2)
        found = _overlap(pts, length, width)
        if found is None:
            return
        i, j, gap = found
        key = key_base.format(j=j) if j < n else "fleet.shift_m"
        raise ScenarioError(sc.source, key, f"{what} of {name(i)} and {name(j)} put their "
                            f"footprints on top of each other{where} (gap {gap:.2f} m; "
                            f"{foot})")

    clash([v.position_m for v in sc.vehicles], "vehicles.{j}.position_m", "the start positions")
    for p, step in enumerate(sc.formation):
        clash(step.offsets_m, f"formation.{p}.offsets_m", f"at t = {step.t_s:g} s the offsets")
    # a transition's path (leader.ramp), sampled: the slots move on straight lines, all
    # with the same s(tau), and may cross between two phases that are clear of each other
    for p, step in enumerate(sc.formation):
        if p == 0 or step.transition_s <= 0.0:
            continue
        prev = np.asarray(sc.formation[p - 1].offsets_m, dtype=float)
        delta = np.asarray(step.offsets_m, dtype=float) - prev
        for k in range(1, TRANSITION_SAMPLES):
            tau = k / TRANSITION_SAMPLES
            blend = prev + delta * (tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)))
            clash(blend, f"formation.{p}.offsets_m",
                  f"at t = {step.t_s + tau * step.transition_s:g} s, in the transition to "
                  f"phase {p} (transition_s = {step.transition_s:g} s), the offsets")
