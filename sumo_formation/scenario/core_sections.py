"""The readers of the sections every scenario has (standalone or in SUMO): vehicles,
leader, formation, controller, trigger, plant, metrics and fleet. Each reads its table
with a :class:`~.reader._Reader` into its dataclass, its defaults filled in (the
controller's and the trigger's from the preset) and its values checked."""

from __future__ import annotations

from typing import Any

from ..errors import ScenarioError
from ..triggers import RULES
from .bounds import ID_RE, ID_RULE
from .config import (DEFAULT_DISTURBANCE, ControllerConfig, DisturbanceTerm, FleetConfig,
                     FormationStep, LeaderSegment, MetricsConfig, PlantConfig, TriggerConfig,
                     Vehicle)
from .presets import PRESET_DEFAULTS, PRESET_TRIGGER_DEFAULTS, PRESETS
from .reader import _count, _multiple, _non_negative, _positive, _Reader, _show, _vector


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
