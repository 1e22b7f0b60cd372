"""The resolved scenario as a whole: :class:`Scenario` (its sections' dataclasses, the
run's steps, whether its record streams) and what its record in summary.json leaves out
(:data:`QUIET_DEFAULTS`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from .config import (SUMO_OPTIONAL_FIELDS, ChannelConfig, ControllerConfig, DetectorConfig, FleetConfig,
                     FormationsConfig, FormationStep, InsertionConfig, LeaderSegment,
                     MetricsConfig, PlantConfig, RoadConfig, SumoConfig, SupervisorConfig,
                     TrafficConfig, TriggerConfig, Vehicle)
from .memory import _memory_fits

#: Above this many vehicle samples (vehicles x recorded samples; 112 bytes each in
#: memory, about twice that while vehicles.csv is formatted) ``simulation.stream =
#: "auto"`` streams the record to disk: 2e6 samples are 1000 vehicles for 200 s at 0.1 s.
STREAM_AUTO_SAMPLES = 2_000_000

#: Keys added after the first release that summary.json lists only when they are set
#: away from their default, so that the record of a scenario that does not use them stays
#: what it was: (section, key) -> default.
QUIET_DEFAULTS: dict[tuple[str, str], Any] = {
    ("road", "frame_lane_width_m"): 5.0,
    ("traffic", "ramp_route"): (),
    ("traffic", "ramp_demand_vph"): 0.0,
    **{("sumo", key): default for key, default in SUMO_OPTIONAL_FIELDS.items()},
}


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
    channel: ChannelConfig | None = None  # the V2X channel ([channel]); None: ideal

    @property
    def streams(self) -> bool:
        """Whether a run streams its record to its output folder (memory flat however
        long the run): ``simulation.stream = true``, or ``"auto"`` and more than
        STREAM_AUTO_SAMPLES vehicle samples (vehicles x recorded samples) to record, or a
        record in memory that would not fit in this machine's memory (memory_needs).
        Formations in the demand stream their vehicles.csv with ``stream = true`` only
        (their other books are a row per formation, kept in memory)."""
        if self.formations is not None:
            return self.stream is True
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
        for section in ("formations", "channel"):  # absent: left out of the record
            if out.get(section) is None:
                out.pop(section, None)
        if out.get("channel") is not None:  # the file named, not its samples
            for link in ("broadcast", "input"):
                out["channel"][link].pop("latency_table", None)
        for step in out["formation"]:  # a step (the paper's) with no transition: the key left out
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
