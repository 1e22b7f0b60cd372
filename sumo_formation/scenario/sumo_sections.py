"""The readers of the sections of a scenario that runs in SUMO: road, sumo, traffic,
detectors, insertion, supervisor and formations, their defaults filled in (those of
``[road]`` and ``[sumo]`` from a user's SUMO configuration, userconfig.py) and their
values checked against the bounds SUMO sets (times in integer milliseconds)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from .bounds import (MAX_LANE_DEMAND_VPH, MAX_STATIONS, MAX_STEPS, MAX_SUMO_TIME_S,
                     MAX_FORMATIONS_DUE, MAX_VEHICLES, MIN_SUMO_PERIOD_S)
from .config import (CAR_FOLLOWING, COLLISION_ACTIONS, FORMATION_CONTROL, FORMATION_LAYOUTS,
                     LANE_CHANGE, DetectorConfig, FormationsConfig, InsertionConfig,
                     RoadConfig, SumoConfig, SupervisorConfig, TrafficConfig)
from .reader import (_at_most, _boolean, _file_list, _multiple, _non_negative, _positive,
                     _Reader, _show, _string_list, _vector)
from .userconfig import DEFERRABLE, _config_float, _config_network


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
    per_hour = rate or share * (traffic.demand_vph + traffic.ramp_demand_vph) / n_vehicles
    due = max(len(at), per_hour * duration / 3600.0)
    if due > MAX_FORMATIONS_DUE:
        key = "at_s" if at else "rate_vph" if rate else "share"
        raise r.fail(key, f"would bring about {due:.3g} formations over the run's "
                     f"{duration:g} s; at most {MAX_FORMATIONS_DUE}")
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
