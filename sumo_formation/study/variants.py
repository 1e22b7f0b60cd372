"""The variants of a traffic-impact case: what each kind runs in SUMO.

A case is one SUMO run of a co-simulation scenario. Its variant says what happens at the
formation's start (SUMO time ``T0 = sumo.warmup_s``):

``background``
    nothing: the background traffic drives on alone (no formation);
``native``
    the formation's vehicles (same ids, initial positions, lanes and speeds) enter as
    ordinary SUMO vehicles of a vType with SUMO's own car-following model (``CACC`` by
    default) and lane-change model, placed with one ``moveToXY`` as the formation's
    vehicles are; from then on SUMO drives them. They are given the formation's
    references the way a SUMO user would: every step each vehicle's ``maxSpeed``
    follows its slot (the paper leader's speed, plus ``slot_gain_per_s`` times the
    distance to its slot, between 0 and the leader's speed plus ``catch_up_mps``, lowered
    at most at the vType's ``decel``), and at the start of every formation phase (the
    merge at 0 s, the switch at 30 s) ``vehicle.changeLane`` asks for the lane of the
    vehicle's slot for the phase; SUMO's lane-change model decides when a gap is good
    enough;
``formation``
    our controller, :func:`sumo_formation.sumo.cosim.run_cosim` (with the scenario's
    supervisor settings);
``traffic``
    a scenario with formations in the demand (``[formations]``), run as it is
    (:func:`sumo_formation.sumo.cosim.run_cosim`); its variants differ by their
    ``set`` (e.g. ``formations.control = "cacc"``: the same vehicles under SUMO's CACC,
    ``"none"``: as ordinary background vehicles of the same demand).

Every variant runs with the same inputs (:func:`~sumo_formation.sumo.cosim.write_inputs`:
routes, vTypes, detectors), the same SUMO options and seed
(:func:`~sumo_formation.sumo.cosim.sumo_options`), the same warm-up and the same number of
steps; at ``T0`` the insertion policy removes the same background vehicles in every
variant (the ones the formation's footprints would overlap), so that all three have the
same background population and SUMO draws the same departures. The background traffic
is therefore identical across the variants up to ``T0``: :func:`measure` hashes the
fcd.xml timesteps before ``T0`` (``warmup_sha``) so that a study can check it
(:mod:`sumo_formation.study.metrics`).

SUMO is written to only through :mod:`sumo_formation.sumo.actuator`: the formation's
vehicles by the co-simulation's :class:`~sumo_formation.sumo.actuator.FormationActuator`,
the native variant's by :class:`~sumo_formation.sumo.actuator.NativeActuator`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..scenario import Scenario

KINDS = ("background", "native", "formation", "traffic")
#: SUMO options every case runs with: an SSM device on every vehicle (so that conflicts
#: are counted for the background traffic in every variant) and tripinfo of vehicles
#: still waiting to enter at the end (so that an insertion backlog counts as time lost).
#: Both only add outputs; the equipment draws come from SUMO's separate device RNG.
#: Set as SumoOptions fields (STUDY_SUMO_OPTIONS, through SumoConfig.package_options), not
#: as sumo.extra_args, whose policy refuses options the package measures through.
STUDY_SUMO_ARGS = ("--device.ssm.probability", "1",
                   "--tripinfo-output.write-undeparted", "true")
STUDY_SUMO_OPTIONS = (("ssm_probability", 1.0), ("tripinfo_write_undeparted", True))
NATIVE_TYPE = "native"
NATIVE_FILE = "native.rou.xml"


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class NativeConfig:
    """How the ``native`` variant drives the formation's vehicles with SUMO's models.

    Attributes
    ----------
    car_following : str
        SUMO car-following model of their vType (``CACC``, ``ACC``, ``IDM``, ...).
    tau_s : float
        Desired time headway (vType ``tau``) [s].
    min_gap_m : float
        Standstill gap (vType ``minGap``) [m].
    accel_mps2, decel_mps2, emergency_decel_mps2 : float
        vType acceleration limits [m/s^2].
    slot_gain_per_s : float
        maxSpeed = leader speed + this gain times (slot position - position) [1/s];
        0: the leader's speed profile alone.
    catch_up_mps : float
        How far above the leader's speed maxSpeed may go to reach the slot [m/s].
    lane_changes : bool
        Ask for the slot's lane (``vehicle.changeLane``) at the start of every phase.
    forced_insertion : bool
        Place the vehicles at their exact initial positions with one ``moveToXY`` as the
        formation's insertion does; false: SUMO's own insertion (it may hold a vehicle
        back until the gap behind it is safe for its model).
    """

    car_following: str = "CACC"
    tau_s: float = 1.0
    min_gap_m: float = 2.5
    accel_mps2: float = 2.6
    decel_mps2: float = 4.5
    emergency_decel_mps2: float = 9.0
    slot_gain_per_s: float = 0.5
    catch_up_mps: float = 3.0
    lane_changes: bool = True
    forced_insertion: bool = True

    @classmethod
    def from_dict(cls, data: dict, fail) -> "NativeConfig":
        """From a study's variant table; ``fail(key, problem)`` raises."""
        from ..sumo.traffic import CAR_FOLLOW_MODELS

        known = {f for f in cls.__dataclass_fields__}
        vals: dict[str, Any] = {}
        for key, val in data.items():
            if key not in known:
                raise fail(key, f"unknown key (expected one of: {', '.join(sorted(known))})")
            default = getattr(cls, key)
            if isinstance(default, bool):
                if not isinstance(val, bool):
                    raise fail(key, f"must be true or false, got {val!r}")
            elif isinstance(default, str):
                if val not in CAR_FOLLOW_MODELS:
                    raise fail(key, f"must be one of {', '.join(CAR_FOLLOW_MODELS)}; got {val!r}")
            else:
                if isinstance(val, bool) or not isinstance(val, (int, float)) \
                        or not math.isfinite(val) or val < 0:
                    raise fail(key, f"must be a number >= 0, got {val!r}")
                if key in ("tau_s", "accel_mps2", "decel_mps2", "emergency_decel_mps2") \
                        and not val > 0:
                    raise fail(key, f"must be > 0, got {val!r}")
                val = float(val)
            vals[key] = val
        return cls(**vals)

def with_study_options(sc: Scenario) -> Scenario:
    """The scenario with the study's SUMO options (:data:`STUDY_SUMO_ARGS` on the
    command line): :data:`STUDY_SUMO_OPTIONS` as ``SumoConfig.package_options``, the
    SumoOptions fields :func:`sumo_formation.sumo.cosim.sumo_options` sets."""
    return replace(sc, sumo=replace(sc.sumo, package_options=STUDY_SUMO_OPTIONS))


# --------------------------------------------------------------------------- running
@dataclass
class VariantRun:
    """What a variant's SUMO run left behind, for :func:`measure`."""

    kind: str
    scenario: Scenario
    out_dir: Path
    sumo_dir: Path
    sumo_start_s: float
    own_ids: tuple[str, ...]  # the formation's (or the native platoon's) vehicles
    cleared: tuple[str, ...]  # background vehicles removed at T0
    status: str = "finished"
    message: str = ""
    run: Any = None  # RunResult, formation only
    notes: dict = field(default_factory=dict)
    wall_time_s: float = 0.0


def run_variant(kind: str, sc: Scenario, out_dir: str | Path,
                native: NativeConfig | None = None) -> VariantRun:
    """Run one variant of a co-simulation scenario into ``out_dir``.

    Writes the run folder: ``sumo/`` (SUMO's inputs and raw outputs) and, for every
    variant, ``flow.csv``, ``conflicts.csv``, ``collisions.csv``, ``traffic.csv`` (as
    ``sumo-formation run`` does; the formation variant writes all of a run's files).
    """
    if kind not in KINDS:
        raise ValueError(f"variant kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if not sc.cosim:
        raise ValueError("a study case needs a co-simulation scenario (with [road])")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if kind == "formation":
        return _run_formation(sc, out)
    if kind == "traffic":
        return _run_traffic(sc, out)
    if kind == "native":
        return _run_plain(sc, out, native if native is not None else NativeConfig())
    return _run_plain(sc, out, None)


def _run_formation(sc: Scenario, out: Path) -> VariantRun:
    from ..sumo.cosim import run_cosim

    res = run_cosim(sc, out)
    res.write(out)
    return VariantRun("formation", sc, out, res.sumo_dir, res.sumo_start_s, tuple(res.run.ids),
                      tuple(res.insertion.get("cleared_ids", ())),
                      status=res.run.status, message=res.run.message, run=res.run,
                      wall_time_s=res.wall_time_s)


def _run_traffic(sc: Scenario, out: Path) -> VariantRun:
    from ..sumo.cosim import run_cosim

    if sc.formations is None:
        raise ValueError("a 'traffic' variant needs a scenario with [formations]")
    res = run_cosim(sc, out)
    res.write(out)
    own = tuple(v for f in res.formations.formation for v in
                (f"{f}.{m}" for m in range(len(sc.vehicles))))
    return VariantRun("traffic", sc, out, res.sumo_dir, res.sumo_start_s, own, (),
                      status=res.status, message=res.message, notes=res.summary()["formations"],
                      wall_time_s=res.wall_time_s)


def _run_plain(sc: Scenario, out: Path, native: NativeConfig | None) -> VariantRun:
    """background / native: the formation's SUMO run with SUMO's own vehicles (or none)."""
    from ..sumo import cosim
    from ..sumo.formations.placed import PlacedFormation
    from ..sumo.session import SumoSession, stderr_to_file

    start = time.perf_counter()
    sumo_dir = out / "sumo"
    sumo_dir.mkdir(parents=True, exist_ok=True)
    routes, adds, layout = cosim.write_inputs(sc, sumo_dir)
    route_files = [routes]
    if native is not None:
        route_files.append(_write_native_type(sumo_dir / NATIVE_FILE, sc, native))
    options = cosim.sumo_options(sc)
    step = sc.sumo.step_length_s
    n_warm = int(round(sc.sumo.warmup_s / step))
    n_run = int(round(sc.duration_s / step)) + 1
    notes: dict[str, Any] = {}
    with stderr_to_file(sumo_dir / "console.log", stdout=True), SumoSession(
            sc.road.network, route_files, [adds], options, sumo_dir) as sess:
        for _ in range(n_warm):
            sess.step()
        conn = sess.conn
        t0 = float(conn.simulation.getTime())
        # the formation's entry geometry only (never attached): which background vehicles
        # the insertion policy removes, where the formation's vehicles start
        twin = PlacedFormation(sc, conn, measure=False)
        cleared = twin.to_clear() if twin.insertion.policy == "clear" else []
        twin.actuator.clear(cleared)
        platoon = _NativePlatoon(sc, conn, twin, native) if native is not None else None
        if platoon is not None:
            platoon.insert()
        for k in range(n_run):
            if platoon is not None:
                platoon.command(round(k * step, 9))
            sess.step()
        if platoon is not None:
            notes = platoon.report()
    _write_sumo_tables(out, sumo_dir, layout, t0)
    return VariantRun("native" if native is not None else "background", sc, out, sumo_dir, t0,
                      tuple(twin.ids) if native is not None else (), tuple(cleared),
                      notes=notes, wall_time_s=time.perf_counter() - start)


def _write_native_type(path: Path, sc: Scenario, cfg: NativeConfig) -> Path:
    from ..sumo.traffic import VehicleTypeSpec

    length, width = sc.metrics.footprint_m
    vt = VehicleTypeSpec(id=NATIVE_TYPE, vclass="passenger", length_m=length, width_m=width,
                         min_gap_m=cfg.min_gap_m, max_speed_mps=70.0,
                         accel_mps2=cfg.accel_mps2, decel_mps2=cfg.decel_mps2,
                         emergency_decel_mps2=cfg.emergency_decel_mps2, tau_s=cfg.tau_s,
                         sigma=0.0, speed_factor=1.0, speed_dev=0.0,
                         car_follow_model=cfg.car_following,
                         lane_change_model=sc.traffic.lane_change or None, color="0,0.6,1",
                         params={"has.ssm.device": "true", "has.fcd.device": "true"})
    path.write_text("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                    "<!-- written by sumo_formation.variants: the native variant's vType -->\n"
                    "<routes>\n" + vt.to_xml() + "\n</routes>\n")
    return path


class _NativePlatoon:
    """The formation's vehicles as SUMO vehicles, given the formation's references."""

    def __init__(self, sc: Scenario, conn: Any, twin: Any, cfg: NativeConfig):
        from ..sumo.actuator import NativeActuator

        self.conn, self.cfg, self.road, self.twin = conn, cfg, twin.road, twin
        self.actuator = NativeActuator(conn)  # the only writes: through the actuator
        self.force = cfg.forced_insertion
        self.sim = twin.sim  # the scenario's leader, schedule and initial state
        self.ids = tuple(twin.ids)
        self.step_s = sc.sumo.step_length_s
        self.duration = sc.duration_s
        self.phases = [f.t_s for f in self.sim.scenario.formation]
        self.requested: dict[str, int] = {}
        self.lane_requests: list[dict] = []
        self.reached: dict[tuple[str, int], float] = {}
        self.present: set[str] = set()
        self.departed_s: dict[str, float] = {}
        self.min_speed_cap = 0.1

    def slots(self, t: float) -> np.ndarray:
        """Nominal slot positions (s, d) of every vehicle at paper time t, (n, 2)."""
        pos, _ = self.sim.leader.at(t)
        offsets = self.sim.schedule.at(t)
        return pos + offsets + self.sim.origin

    def insert(self) -> None:
        act, road = self.actuator, self.road
        x = self.sim.ps.x + self.sim.origin
        v = self.sim.ps.v
        lanes = np.asarray(road.lane_index_at(x[:, 1]))
        edges = self.sim.scenario.road.route
        X, Y, ang, _ = self.twin.pose()
        for i, vid in enumerate(self.ids):
            k = int(road.edge_index_at(x[i, 0]))
            edge = edges[k]
            route_id = f"native_from_{edge}"
            act.add_route(route_id, edges[k:])
            pos = float(x[i, 0] - road.edge_start_s(edge))
            act.add(vid, route_id, NATIVE_TYPE, int(lanes[i]), pos, float(np.hypot(*v[i])))
            if self.force:
                # where the formation enters: SUMO's insertion check would hold a vehicle
                # back while a background vehicle behind is too close for its model, and
                # vehicle.add takes no lateral position; one moveToXY (as the formation's
                # insertion) places it exactly, from the next step on SUMO drives it
                act.place(vid, X[i], Y[i], ang[i])

    def command(self, t: float) -> None:
        """Before the SUMO step that shows paper time t: maxSpeed and lane requests."""
        conn = self.conn
        veh = conn.vehicle
        ids_now = set(veh.getIDList())
        for vid in self.ids:
            if vid in ids_now and vid not in self.present:
                self.present.add(vid)
                self.departed_s[vid] = round(t - self.step_s, 9)
        if not self.present:
            return
        _, vel = self.sim.leader.at(t)
        v_lead = float(vel[0])
        slots = self.slots(t)
        phase = int(np.searchsorted(self.phases, t + 1e-9, side="right")) - 1
        end = self.phases[phase + 1] if phase + 1 < len(self.phases) else self.duration
        cfg = self.cfg
        for i, vid in enumerate(self.ids):
            if vid not in self.present:
                continue
            if vid not in ids_now:  # arrived or removed: nothing more to command
                continue
            X, Y = veh.getPosition(vid)
            s, _d = (float(a) for a in self.road.to_road(X, Y))
            cap = v_lead + cfg.slot_gain_per_s * (slots[i, 0] - s)
            cap = min(max(cap, self.min_speed_cap), v_lead + cfg.catch_up_mps)
            # a lower maxSpeed is obeyed at once: lower it at most at the comfortable
            # deceleration
            cap = max(cap, float(veh.getSpeed(vid)) - cfg.decel_mps2 * self.step_s)
            self.actuator.set_max_speed(vid, max(cap, self.min_speed_cap))
            if not cfg.lane_changes:
                continue
            lane = int(self.road.lane_index_at(slots[i, 1]))
            if self.requested.get(vid) != phase:
                self.requested[vid] = phase
                self.actuator.change_lane(vid, lane,
                                          max(end - t, self.step_s) + self.step_s)
                self.lane_requests.append({"time_s": t, "vehicle": vid, "phase": phase,
                                           "lane": lane, "from_lane": int(veh.getLaneIndex(vid))})
            if (vid, phase) not in self.reached and int(veh.getLaneIndex(vid)) == lane:
                self.reached[(vid, phase)] = t

    def report(self) -> dict:
        late = {v: t for v, t in self.departed_s.items() if t > 1e-9}
        by_phase = []
        for p, t_s in enumerate(self.phases):
            if t_s > self.duration:
                continue
            times = [self.reached.get((v, p)) for v in self.ids]
            done = None if any(x is None for x in times) else round(max(times) - t_s, 9)
            by_phase.append({"phase_start_s": t_s, "lanes_reached_after_s": done})
        return {"native": {"departed_late": late, "not_departed":
                           [v for v in self.ids if v not in self.present],
                           "lane_requests": self.lane_requests, "phases": by_phase}}


def _write_sumo_tables(out: Path, sumo_dir: Path, layout: pd.DataFrame, t0: float) -> None:
    """flow.csv, conflicts.csv, collisions.csv and traffic.csv, as run_cosim writes them."""
    from ..fileio import write_csv
    from ..sumo import tables
    from ..sumo import detectors as det
    from ..sumo.settings import OUTPUT_FILES

    frames = {
        "flow": tables.flow_table(sumo_dir, layout, t0),
        "conflicts": tables.shifted(det.read_ssm(sumo_dir / OUTPUT_FILES["ssm"], missing_ok=True),
                                  t0, ("begin_s", "end_s", "min_ttc_time_s", "max_drac_time_s",
                                       "pet_time_s")),
        "collisions": tables.shifted(det.read_collisions(sumo_dir / OUTPUT_FILES["collisions"]),
                                   t0, ("time_s",)),
        "traffic": tables.traffic_table(sumo_dir, t0),
    }
    for name, frame in frames.items():
        write_csv(out / f"{name}.csv", frame)
