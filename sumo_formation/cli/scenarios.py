"""``sumo-formation scenarios``: list the bundled scenarios, studies and explore files,
or copy one out to edit it."""

from __future__ import annotations

import argparse

from .bundled import COMMAND, DEFAULT_SCENARIO, copy_out, listing, scenarios_dir
from .console import EXIT_OK

DESCRIPTION = ("List the scenarios, studies and explore files shipped with the package "
               "(name, kind, one line each), or copy one out, with the files it reads and "
               "the bundled networks, into a folder of yours to edit and run.")

EXAMPLES = """\
Examples:
  sumo-formation scenarios
  sumo-formation scenarios --path
  sumo-formation scenarios --copy paper my-runs
  sumo-formation run my-runs/scenarios/paper.toml --set traffic.demand_vph=2400
"""


def arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation scenarios``."""
    p.add_argument("--copy", nargs=2, metavar=("NAME", "DIR"), default=None,
                   help="copy the bundled NAME (e.g. paper) to DIR/scenarios/NAME.toml, with "
                   "the scenario files it extends and the bundled networks in DIR/networks/; "
                   "files already there with other contents are never overwritten")
    p.add_argument("--path", action="store_true",
                   help="print the folder that holds the bundled scenarios and nothing else")
    return p


def cmd_scenarios(args: argparse.Namespace) -> int:
    if args.copy:
        name, dest = args.copy
        main, written, kept = copy_out(name, dest)
        there = f", {kept} identical one(s) already there" if kept else ""
        print(f"copied {name} to {main} ({len(written)} file(s) written{there})")
        kind = {n: k for n, k, _ in listing()}.get(main.stem, "scenario")
        extra = " --out runs/x" if kind != "scenario" else ""
        print(f"run it: sumo-formation {COMMAND[kind]} {main}{extra}")
        return EXIT_OK
    if args.path:
        print(scenarios_dir())
        return EXIT_OK
    rows = listing()
    width = max(len(n) for n, _, _ in rows)
    print(f"Bundled in {scenarios_dir()}:")
    for name, kind, text in rows:
        default = " [the default of `run`]" if f"{name}.toml" == DEFAULT_SCENARIO else ""
        print(f"  {name:<{width}}  {COMMAND[kind]:<7}  {text}{default}")
    print("\nThe second column is the command that takes the file (run a scenario, sweep a "
          "study, explore a design space).\nCopy one out to edit it: sumo-formation scenarios "
          "--copy NAME DIR  (then: sumo-formation run DIR/scenarios/NAME.toml)")
    return EXIT_OK
