"""Command line: ``sumo-formation run | validate``.

Bad input is reported as one line naming the file, the key and the problem, with exit
code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import __version__
from .errors import FormationError

EXAMPLES = """\
Examples:
  sumo-formation run scenarios/paper-standalone.toml --out runs/paper
  sumo-formation run scenarios/paper-standalone.toml --out runs/literal --set controller.preset=literal
  sumo-formation run scenarios/paper-standalone.toml --out runs/cont --set trigger.rule=continuous
  sumo-formation validate scenarios/paper-standalone.toml
"""

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def bundled_scenario(name: str) -> Path:
    """A scenario shipped in the repository's ``scenarios/`` folder."""
    here = Path(__file__).resolve().parent.parent / "scenarios" / name
    return here if here.exists() else Path("scenarios") / name


DEFAULT_SCENARIO = "paper-standalone.toml"


class Progress:
    """A one-line progress bar on stderr; silent unless stderr is a terminal."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled
        self.start = time.perf_counter()

    def __call__(self, frac: float) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(round(frac * width))
        elapsed = time.perf_counter() - self.start
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] "
                         f"{100 * frac:5.1f}% {elapsed:6.1f}s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sumo-formation",
        description="Adaptive event-triggered formation control of autonomous vehicles.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario and write its outputs",
                         epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", nargs="?", default=None,
                     help=f"scenario TOML file (default: the bundled {DEFAULT_SCENARIO})")
    run.add_argument("--out", default=None, metavar="DIR",
                     help="output folder (default: runs/<scenario name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario key (repeatable), "
                     "e.g. --set trigger.rule=static")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary")

    val = sub.add_parser("validate", help="check a scenario file and print what it resolves to")
    val.add_argument("scenario")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return p


def _cmd_validate(args) -> int:
    from .scenario import load

    sc = load(args.scenario, args.overrides)
    print(f"{args.scenario}: ok ({len(sc.vehicles) * sc.fleet.copies} vehicles, "
          f"{sc.duration_s:g} s at dt = {sc.dt_s:g} s, preset {sc.controller.preset}, "
          f"trigger {sc.trigger.rule})")
    return EXIT_OK


def _cmd_run(args) -> int:
    from .scenario import load
    from .simulation import Simulation

    path = Path(args.scenario) if args.scenario else bundled_scenario(DEFAULT_SCENARIO)
    sc = load(path, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    if out.exists() and not out.is_dir():
        print(f"sumo-formation: error: --out {out}: exists and is not a folder", file=sys.stderr)
        return EXIT_USAGE
    sim = Simulation(sc)
    bar = Progress(sc.name, enabled=not args.quiet and sys.stderr.isatty())
    try:
        result = sim.run(progress=bar)
    finally:
        bar.close()
    try:
        result.write(out)
    except OSError as exc:
        print(f"sumo-formation: error: --out {out}: cannot write: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_FAILED
    if not args.quiet:
        _print_headline(result, out)
    if result.status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if result.status == "finished" else EXIT_FAILED


def _print_headline(result, out: Path) -> None:
    m = result.metrics()
    print(f"{result.scenario.name}: {result.status} in {result.wall_time_s:.1f} s; "
          f"wrote {out}/ (vehicles.csv, triggers.csv, events.csv, summary.json)")
    for vid, tr in m["triggers"].items():
        print(f"  {vid}: triggers x {tr['x']}, y {tr['y']}; Rate {tr['rate_pct']:.2f} % "
              f"(10 ms: {tr['rate_10ms_pct']:.2f} %)")
    gap = m["min_footprint_gap_m"]
    if gap["gap_m"] is not None:
        print(f"  min footprint gap {gap['gap_m']:.3f} m ({'/'.join(gap['pair'])} at "
              f"{gap['time_s']:g} s); barrier violations {m['barrier_violations']['steps']}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "validate":
            return _cmd_validate(args)
        return _cmd_run(args)
    except FormationError as exc:
        print(f"sumo-formation: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("sumo-formation: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
