"""``sumo-formation validate``: check a scenario file and print what it resolves to.

What it prints is the resolved scenario as a scenario file of its own (TOML): every key
written out, the defaults filled in, ``extends`` merged, the ``--set`` overrides applied
and file names absolute. Loaded again (``sumo-formation validate`` or
:func:`sumo_formation.load`) it resolves to the same scenario, so it can be kept as the
record of exactly what a run ran, or edited. ``--quiet`` prints the one-line ok only.

TOML is written by :func:`dumps`, a small writer of the few types a scenario holds
(tomllib reads TOML only; a writer of its own spares a dependency).
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import asdict
from typing import Any

from .console import EXIT_OK, one_line

EXAMPLES = """\
Examples:
  sumo-formation validate scenarios/paper.toml
  sumo-formation validate scenarios/paper.toml --quiet
  sumo-formation validate scenarios/paper.toml --set traffic.demand_vph=2400 > resolved.toml
  sumo-formation run resolved.toml
"""


def arguments(val: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation validate``."""
    val.add_argument("scenario", metavar="SCENARIO",
                     help="scenario TOML file, e.g. scenarios/paper.toml")
    val.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE",
                     help="override a scenario key (repeatable), e.g. --set trigger.rule=static")
    val.add_argument("--quiet", action="store_true",
                     help="print the one-line ok only, not the resolved scenario")
    return val


def ok_line(path: str, sc) -> str:
    """The one line that says a scenario is valid, and what it is."""
    return (f"{path}: ok ({len(sc.vehicles) * sc.fleet.copies} vehicles, "
            f"{sc.duration_s:g} s at dt = {sc.dt_s:g} s, preset {sc.controller.preset}, "
            f"trigger {sc.trigger.rule})")


def cmd_validate(args: argparse.Namespace) -> int:
    from ..sumo.checks import load

    sc = load(args.scenario, args.overrides)
    if args.quiet:
        print(ok_line(args.scenario, sc))
        return EXIT_OK
    print(f"# {one_line(ok_line(args.scenario, sc))}")  # a comment of one line, whatever the name
    print("# resolved: every key with its value (defaults filled in, extends merged, --set "
          "applied);\n# this file loads back as the same scenario.")
    print(dumps(resolved(sc)), end="")
    return EXIT_OK


# ---------------------------------------------------------------------------------------
# The resolved scenario as the keys of a scenario file
# ---------------------------------------------------------------------------------------

#: SumoConfig fields that are no scenario key: what a user's .sumocfg gave (derived again
#: from sumo.config on load) and a study's own options.
SUMO_DERIVED = ("deferred", "begin_s", "package_options")


def resolved(sc) -> dict[str, Any]:
    """The scenario ``sc`` as the tables and keys of a scenario file: every key given."""
    from ..scenario import DEFERRABLE

    d = asdict(sc)
    out: dict[str, Any] = {"name": sc.name, "description": sc.description}
    out["simulation"] = {"dt_s": sc.dt_s, "duration_s": sc.duration_s,
                         "record_interval_s": sc.record_interval_s, "seed": sc.seed,
                         "on_nonfinite": sc.on_nonfinite, "on_barrier": sc.on_barrier,
                         "stream": sc.stream}
    many = sc.formations is not None  # formations in the demand: no placed vehicles
    out["vehicles"] = [{"id": v["id"], "mass_kg": v["mass_kg"]} if many else v
                       for v in d["vehicles"]]
    if not many:
        out["leader"] = {"segments": d["leader"]}
        out["formation"] = d["formation"]
    out["controller"] = d["controller"]
    out["trigger"] = d["trigger"]
    out["plant"] = d["plant"]
    out["metrics"] = d["metrics"]
    if not many:
        out["fleet"] = d["fleet"]
    if sc.road is not None:
        out["road"] = d["road"]
        sumo = {k: v for k, v in d["sumo"].items() if k not in SUMO_DERIVED}
        for key, option in DEFERRABLE.items():  # left to the user's config: not set here
            if option in sc.sumo.deferred:
                del sumo[key]
        if not sumo["config"]:
            del sumo["config"]
        out["sumo"] = sumo
        traffic = d["traffic"]
        try:  # a number of m/s is kept as its text; written back as the number
            traffic["depart_speed"] = float(traffic["depart_speed"])
        except ValueError:
            pass
        out["traffic"] = traffic
        for section in ("detectors", "insertion", "supervisor", "formations"):
            if d[section] is not None:
                out[section] = d[section]
    return out


# ---------------------------------------------------------------------------------------
# A TOML writer for what a scenario holds
# ---------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    """A TOML basic string: quote, backslash and control characters escaped."""
    out = []
    for c in s:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append({"\t": "\\t", "\n": "\\n", "\r": "\\r"}.get(c, f"\\u{ord(c):04X}"))
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # the shortest text that reads back as the same float
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def _is_tables(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def dumps(data: dict[str, Any]) -> str:
    """``data`` (tables, arrays of tables, strings, numbers, booleans, arrays) as TOML."""
    lines: list[str] = []

    def table(d: dict[str, Any], prefix: str) -> None:
        for k, v in d.items():
            if not isinstance(v, dict) and not _is_tables(v):
                lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in d.items():
            name = f"{prefix}.{_key(k)}" if prefix else _key(k)
            if isinstance(v, dict):
                if any(not isinstance(x, dict) and not _is_tables(x) for x in v.values()) \
                        or not v:  # (a table of tables only needs no header of its own)
                    lines.extend(["", f"[{name}]"])
                table(v, name)
            elif _is_tables(v):
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    table(item, name)

    table(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"
