"""``sumo-formation validate``: check a scenario file and print what it resolves to."""

from __future__ import annotations

import argparse

from .console import EXIT_OK


def arguments(val: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation validate``."""
    val.add_argument("scenario")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return val


def cmd_validate(args: argparse.Namespace) -> int:
    from ..sumo.checks import load

    sc = load(args.scenario, args.overrides)
    print(f"{args.scenario}: ok ({len(sc.vehicles) * sc.fleet.copies} vehicles, "
          f"{sc.duration_s:g} s at dt = {sc.dt_s:g} s, preset {sc.controller.preset}, "
          f"trigger {sc.trigger.rule})")
    return EXIT_OK
