"""Command line: ``sumo-formation run | validate | plot | sweep | report | explore``
(also ``python -m sumo_formation ...``).

Bad input is reported as one line naming the file, the key and the problem, with exit
code 2 and no traceback. SIGTERM stops a command as Ctrl-C does: a run keeps its outputs
and says it was interrupted, a sweep stops its cases and can be rerun to resume.

One module per subcommand (:mod:`.run`, :mod:`.validate`, :mod:`.plot`, :mod:`.sweep`,
:mod:`.report`, :mod:`.explore`), each with its arguments and its command; :mod:`.console` holds the exit
codes, the one-line errors and the progress bar, :mod:`.bundled` the scenarios shipped
with the repository. The library (:mod:`sumo_formation` and its packages) never imports
this package.
"""

from __future__ import annotations

import argparse
import signal
import sys

from .. import __version__
from ..errors import FormationError
from . import explore, plot, report, run, sweep, validate
from .bundled import DEFAULT_SCENARIO, bundled_scenario
from .console import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Progress, error

EXAMPLES = """\
Examples:
  sumo-formation run
  sumo-formation run scenarios/paper.toml --out runs/no-traffic --set traffic.enabled=false
  sumo-formation run scenarios/paper-standalone.toml --out runs/paper
  sumo-formation run scenarios/paper-standalone.toml --out runs/literal --set controller.preset=literal
  sumo-formation run scenarios/paper-standalone.toml --out runs/cont --set trigger.rule=continuous
  sumo-formation validate scenarios/paper-standalone.toml
  sumo-formation plot runs/paper --animate
  sumo-formation sweep scenarios/study-switch-impact.toml --out runs/switch-impact --workers 2
  sumo-formation report runs/switch-impact
  sumo-formation explore scenarios/explore-paper.toml --out runs/explore --workers 2
"""


def make_parser() -> argparse.ArgumentParser:
    """The parser of ``sumo-formation`` and its subcommands."""
    p = argparse.ArgumentParser(
        prog="sumo-formation",
        description="Adaptive event-triggered formation control of autonomous vehicles.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    run.arguments(sub.add_parser("run", help="run a scenario and write its outputs",
                                 epilog=EXAMPLES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter))
    plot.arguments(sub.add_parser(
        "plot", help="figures, the trigger table (and an animation) of a run"))
    sweep.sweep_arguments(sub.add_parser(
        "sweep", help="run a traffic-impact study (paired cases, effects, plots)",
        description=sweep.DESCRIPTION))
    report.arguments(sub.add_parser(
        "report", help="Markdown tables of a finished sweep (levels and paired effects)",
        description="Print the Markdown tables of a finished sweep: the headline metrics' "
        "levels (mean over the seeds) and the paired effects with 95 % intervals. See "
        "docs/studies.md."))
    explore.arguments(sub.add_parser(
        "explore", help="a standalone design sweep of the controller's constants (Pareto "
        "front of savings, error and jerk)", description=explore.DESCRIPTION))
    validate.arguments(sub.add_parser(
        "validate", help="check a scenario file and print what it resolves to"))
    return p


COMMANDS = {"run": run.cmd_run, "validate": validate.cmd_validate, "plot": plot.cmd_plot,
            "sweep": sweep.cmd_sweep, "report": report.cmd_report,
            "explore": explore.cmd_explore}


def _sigterm(signum, frame):  # pragma: no cover - exercised in a subprocess test
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm)  # stop as on Ctrl-C: outputs kept, status said
    try:
        return COMMANDS[args.command](args)
    except FormationError as exc:
        error(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("sumo-formation: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader went away (e.g. `sumo-formation report DIR | head`)
        _quiet_stdout()
        return EXIT_OK


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that Python's flush at exit does not raise again
    into a closed pipe (the Python docs' recipe for SIGPIPE)."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - no real stdout
        pass


__all__ = ["COMMANDS", "DEFAULT_SCENARIO", "EXAMPLES", "EXIT_FAILED", "EXIT_INTERRUPTED",
           "EXIT_OK", "EXIT_USAGE", "Progress", "bundled_scenario", "main", "make_parser"]
