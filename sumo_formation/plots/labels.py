"""Axis labels in words with units for the figures of sweeps and explores: one table
(:data:`LABELS`) of the metric columns (``cases.csv``, ``candidates.csv``) and the grid
and explore keys, and a readable fallback for a name it does not hold (:func:`label`).

A label is ``(words, unit)``: ``("Background time loss", "s")`` reads "Background time
loss [s]"; a count has a unit too (``veh``, ``events``, ``steps``), a ratio ``-``; a name
that is neither (``trigger.rule``) has none. The fallback takes a key's last part
(``traffic.lane_demand_vph`` -> ``lane_demand_vph``; the whole key when that part is
shorter than 3 letters, ``formation.1.t_s`` -> "Formation 1 t [s]"), reads its unit suffix (``_s`` [s],
``_vph`` [veh/h], ``_m`` [m], ... :data:`SUFFIXES`) and turns the underscores into spaces:
"Lane demand [veh/h]".
"""

from __future__ import annotations

import re

#: Metric columns and keys -> (words, unit); unit "" for none.
LABELS: dict[str, tuple[str, str]] = {
    # a study's headline metrics and context columns (study/metrics.py)
    "throughput_vph": ("Throughput", "veh/h"),
    "bg_mean_speed_mps": ("Background mean speed", "m/s"),
    "bg_time_loss_s": ("Background time loss", "s"),
    "bg_time_loss_per_veh_s": ("Background time loss per vehicle", "s"),
    "collisions": ("Collisions", "events"),
    "collisions_own": ("Collisions of formation vehicles", "events"),
    "tracking_rms_m": ("Formation tracking error, RMS", "m"),
    "trigger_savings_pct": ("Trigger savings", "%"),
    "travel_time_per_veh_s": ("Travel time per vehicle", "s"),
    "time_loss_per_veh_s": ("Time loss per vehicle", "s"),
    "formation_time_loss_per_veh_s": ("Formation time loss per vehicle", "s"),
    "speed_drops": ("Speed drops", "events"),
    "speed_std_mps": ("Speed standard deviation", "m/s"),
    "co2_g_per_km": ("CO2 emission", "g/km"),
    "nox_g_per_km": ("NOx emission", "g/km"),
    "fuel_g_per_km": ("Fuel consumption", "g/km"),
    "bg_vehicles": ("Background vehicles", "veh"),
    "cleared": ("Vehicles cleared for the formation", "veh"),
    # an explore's measures (explore/measure.py)
    "savings_min_pct": ("Lowest trigger savings over the vehicles (10 ms basis)", "%"),
    "rate_margin_pct": ("Savings margin over the reference", "percentage points"),
    "err_max_m": ("Largest position error at the error times", "m"),
    "err_rms_settled_m": ("Position error after settling, RMS", "m"),
    "jerk_rms_mps3": ("Jerk after settling, RMS", "m/s³"),
    "jerk_peak_mps3": ("Largest jerk after settling", "m/s³"),
    "switches_per_s": ("Command switches per vehicle and axis", "1/s"),
    "reversals_per_s": ("Input sign reversals per vehicle and axis", "1/s"),
    "peak_applied_mps2": ("Largest applied input", "m/s²"),
    "peak_law_mps2": ("Largest control law before saturation", "m/s²"),
    "barrier_steps": ("Control steps at the barrier", "steps"),
    "peak_lat_speed_mps": ("Largest lateral speed", "m/s"),
    "peak_heading_deg": ("Largest heading", "deg"),
    "min_speed_x_mps": ("Lowest longitudinal speed", "m/s"),
    "max_speed_x_mps": ("Highest longitudinal speed", "m/s"),
    "min_gap_m": ("Smallest footprint gap", "m"),
    "settle_x_s": ("Longest longitudinal settling time", "s"),
    "settle_y_s": ("Longest lateral settling time", "s"),
    "wall_time_s": ("Wall time", "s"),
    # grid keys of the bundled studies and keys of the bundled explores
    "traffic.demand_vph": ("Demand", "veh/h"),
    "traffic.ramp_demand_vph": ("Ramp demand", "veh/h"),
    "traffic.car_share": ("Share of cars in the background", "-"),
    "formations.share": ("Share of the demand in formations", "-"),
    "simulation.duration_s": ("Duration", "s"),
    "sumo.warmup_s": ("Warm-up", "s"),
    "trigger.rule": ("Trigger rule", ""),
    "trigger.phi": ("Trigger threshold phi", "m/s²"),
    "trigger.rho": ("Relative trigger threshold rho", "-"),
    "trigger.rho_bar": ("Trigger bound rho bar", "m/s²"),
    "trigger.eps1": ("Smoothing eps1 (x)", "-"),
    "trigger.eps2": ("Smoothing eps2 (y)", "-"),
    "controller.o1": ("Position gain o1", "1/s"),
    "controller.o2": ("Velocity gain o2", "1/s"),
    "controller.b1": ("Gain b1", "1/s"),
    "controller.b2": ("Gain b2", "1/s"),
    "controller.g": ("Observer gain g", "1/s"),
    "controller.c": ("Command-filter bandwidth c", "rad/s"),
    "controller.vm": ("Command-filter magnitude limit vm", "m/s"),
    "controller.rate_limit": ("Command-filter rate limit", "m/s²"),
    "controller.sigma2": ("Barrier bound sigma2 on z2", "m/s"),
    "controller.delta": ("Filter constant delta", "-"),
    "controller.rbf_nodes": ("RBF nodes", "nodes"),
    # the channel study's metrics and grid keys (docs/channel.md)
    "error_p95_m": ("Formation position error after 10 s, 95th percentile", "m"),
    "barrier_steps": ("Steps with the barrier violated", "steps"),
    "input_msgs_per_s": ("Released inputs per vehicle and second", "1/s"),
    "broadcast_delivered_pct": ("Leader messages delivered", "%"),
    "age_p95_s": ("Age of the leader information, 95th percentile", "s"),
    "fallback_s": ("Time on the fallback per vehicle", "s"),
    "channel.broadcast.loss_p": ("Loss rate of the leader's messages", "-"),
    "channel.broadcast.loss": ("Loss model of the leader's messages", "-"),
    "channel.broadcast.latency_s": ("Latency of the leader's messages", "s"),
    "channel.input.loss_p": ("Loss rate of the released inputs", "-"),
    "channel.input.latency_s": ("Latency of the released inputs", "s"),
}

#: Unit suffixes of a name (the longest that matches is taken) -> unit.
SUFFIXES: dict[str, str] = {
    "_g_per_km": "g/km", "_per_s": "1/s", "_mps3": "m/s³", "_mps2": "m/s²", "_mps": "m/s",
    "_vph": "veh/h", "_pct": "%", "_deg": "deg", "_rad": "rad", "_kg": "kg", "_ms": "ms",
    "_hz": "Hz", "_s": "s", "_m": "m",
}

_CONFLICTS = re.compile(r"^conflicts_ttc_lt_(.+)s$")


def label_parts(name: str) -> tuple[str, str]:
    """``(words, unit)`` of a metric column or a scenario key (:data:`LABELS`, else the
    fallback of the module notes)."""
    if name in LABELS:
        return LABELS[name]
    if (m := _CONFLICTS.match(name)) is not None:
        return f"Conflicts with TTC below {m.group(1)} s", "events"
    parts = name.split(".")
    last = parts[-1]
    unit = ""
    for suffix in sorted(SUFFIXES, key=len, reverse=True):
        if last.endswith(suffix) and len(last) > len(suffix):
            last, unit = last[: -len(suffix)], SUFFIXES[suffix]
            break
    if len(last) < 3 and len(parts) > 1:  # "formation.1.t_s": "Formation 1 t", not "T"
        last = "_".join(parts[:-1] + [last])
    words = " ".join(last.replace("_", " ").split()) or name
    return words[:1].upper() + words[1:], unit


def _with_unit(words: str, unit: str) -> str:
    return f"{words} [{unit}]" if unit else words


def label(name: str) -> str:
    """An axis label: "Background time loss [s]", "Demand [veh/h]", "Trigger rule"."""
    return _with_unit(*label_parts(name))


def _lower_first(words: str) -> str:
    """The words as they read inside a sentence (an acronym such as CO2 or TTC kept)."""
    first = words.split(" ", 1)[0]
    return words if first[1:2].isupper() or first[1:2].isdigit() else words[:1].lower() + words[1:]


def words(name: str) -> str:
    """The words of a name without its unit, as they read inside a sentence."""
    return _lower_first(label_parts(name)[0])


def difference_label(name: str) -> str:
    """The label of a paired difference: "Δ background time loss [s]"."""
    w, unit = label_parts(name)
    return _with_unit(f"Δ {_lower_first(w)}", unit)


def value_label(name: str, value: str) -> str:
    """A key at a value, for a legend: "demand 1600 veh/h", "trigger rule static"."""
    w, unit = label_parts(name)
    return f"{_lower_first(w)} {value}" + (f" {unit}" if unit and unit != "-" else "")
