"""Command line: ``sumo-formation run | validate | plot | sweep | report | explore |
scenarios`` (also ``python -m sumo_formation ...``).

Bad input is reported as one line naming the file, the key and the problem, with exit
code 2 and no traceback. SIGTERM stops a command as Ctrl-C does: a run keeps its outputs
and says it was interrupted, a sweep stops its cases and can be rerun to resume.

One module per subcommand (:mod:`.run`, :mod:`.validate`, :mod:`.plot`, :mod:`.sweep`,
:mod:`.report`, :mod:`.explore`, :mod:`.scenarios`), each with its arguments and its
command; their examples (each subcommand's --help epilog) are here, where the parser is
built; :mod:`.console` holds the exit codes, the one-line errors and the progress bar,
:mod:`.bundled` finds the bundled scenarios and networks (package data). The library
(:mod:`sumo_formation` and its packages) never imports this package.
"""

from __future__ import annotations

import argparse
import difflib
import signal
import sys

from .. import __version__
from ..errors import FormationError
from . import explore, plot, report, run, scenarios, sweep, validate
from .bundled import DEFAULT_SCENARIO, bundled_scenario
from .console import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Progress, error

EXAMPLES = """\
Examples:
  sumo-formation run
  sumo-formation run scenarios/paper.toml --out runs/no-traffic --set traffic.enabled=false
  sumo-formation run scenarios/paper-standalone.toml --out runs/paper
  sumo-formation validate scenarios/paper.toml --quiet
  sumo-formation plot runs/paper --animate
  sumo-formation sweep scenarios/study-switch-impact.toml --out runs/switch-impact --workers 2
  sumo-formation report runs/switch-impact
  sumo-formation explore scenarios/explore-paper.toml --out runs/explore --workers 2
  sumo-formation scenarios --copy paper my-runs

Each command's own examples: sumo-formation COMMAND --help
"""

#: Each subcommand's examples (its --help epilog). They live here, where the parser is
#: built, so that a subcommand's module holds its arguments and its command only.
COMMAND_EXAMPLES = {
    "run": """\
Examples:
  sumo-formation run                       # the bundled paper.toml, into runs/paper
  sumo-formation run scenarios/paper.toml --out runs/no-traffic --set traffic.enabled=false
  sumo-formation run scenarios/paper-standalone.toml --out runs/paper --plot
  sumo-formation run scenarios/paper-standalone.toml --out runs/literal --set controller.preset=literal
  sumo-formation run scenarios/paper-standalone.toml --out runs/cont --set trigger.rule=continuous
  sumo-formation run scenarios/paper.toml --gui --set simulation.duration_s=30
""",
    "plot": """\
Examples:
  sumo-formation plot runs/paper
  sumo-formation plot runs/paper --animate
  sumo-formation plot runs/paper --out figures/paper --comparison runs/static
""",
    "sweep": """\
Examples:
  sumo-formation sweep scenarios/study-switch-impact.toml --out runs/switch-impact --workers 2
  sumo-formation sweep scenarios/study-switch-impact.toml --out runs/short --set simulation.duration_s=20
  sumo-formation sweep scenarios/study-penetration.toml --out runs/penetration --scheduler tcp://127.0.0.1:8786
""",
    "report": """\
Examples:
  sumo-formation report runs/switch-impact
  sumo-formation report runs/switch-impact --out runs/switch-impact/report.md
  sumo-formation report runs/switch-impact --write docs/studies.md
""",
    "explore": """\
Examples:
  sumo-formation explore scenarios/explore-paper.toml --out runs/explore --workers 2
  sumo-formation explore scenarios/explore-merge.toml --out runs/explore-merge --no-plots
""",
    "validate": validate.EXAMPLES,
    "scenarios": scenarios.EXAMPLES,
}


class Parser(argparse.ArgumentParser):
    """argparse's parser with its errors in the one-line format (``sumo-formation: error:
    ...``, exit code 2, no usage block) and a "did you mean" (difflib) for a mistyped
    command or choice."""

    def _check_value(self, action, value):
        choices = action.choices
        if choices is not None and value not in choices:
            names = list(choices)
            near = difflib.get_close_matches(str(value), [str(c) for c in names], n=1)
            hint = f"did you mean '{near[0]}'? " if near else ""
            what = ("command" if isinstance(action, argparse._SubParsersAction)
                    else f"value of {'/'.join(action.option_strings) or action.dest}")
            raise argparse.ArgumentError(None, f"unknown {what} '{value}' ({hint}choose from "
                                         f"{', '.join(map(str, names))})")
        return super()._check_value(action, value)

    def parse_args(self, args=None, namespace=None):
        """As argparse's, with an argument the command does not know reported by that
        command, with the closest of its options (``run --ovewrite``: ``--overwrite``)."""
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            parser = getattr(self, "commands", {}).get(getattr(ns, "command", None), self)
            options = [o for a in parser._actions for o in a.option_strings]
            near = (difflib.get_close_matches(extra[0].split("=")[0], options, n=1)
                    if extra[0].startswith("-") else [])
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            parser.error(f"unrecognized argument{'s' if len(extra) > 1 else ''}: "
                         f"{' '.join(extra)}{hint}")
        return ns

    def error(self, message):
        command = self.prog.removeprefix("sumo-formation").strip()
        error(f"{command + ': ' if command else ''}{message} (see {self.prog} --help)")
        raise SystemExit(EXIT_USAGE)


def _sub(sub, name: str, **kw) -> argparse.ArgumentParser:
    """A subcommand's parser, with its own examples as its epilog."""
    return sub.add_parser(name, epilog=COMMAND_EXAMPLES[name],
                          formatter_class=argparse.RawDescriptionHelpFormatter, **kw)


#: Help of arguments that a subcommand's module leaves without one (filled in here; the
#: module's own help wins).
ARGUMENT_HELP = {
    ("plot", "run_dir"): "a run folder (the --out of sumo-formation run), e.g. runs/paper",
}


def _fill_help(name: str, parser: argparse.ArgumentParser) -> None:
    for action in parser._actions:
        if action.help is None:
            action.help = ARGUMENT_HELP.get((name, action.dest))


def make_parser() -> argparse.ArgumentParser:
    """The parser of ``sumo-formation`` and its subcommands."""
    p = Parser(
        prog="sumo-formation",
        description="Adaptive event-triggered formation control of autonomous vehicles.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run.arguments(_sub(sub, "run", help="run a scenario and write its outputs",
                       description="Run a scenario (standalone, or co-simulated in SUMO when "
                       "it has a [road]) and write its outputs into a folder."))
    plot.arguments(_sub(sub, "plot",
                        help="figures, the trigger table (and an animation) of a run"))
    sweep.sweep_arguments(_sub(
        sub, "sweep", help="run a traffic-impact study (paired cases, effects, plots)",
        description=sweep.DESCRIPTION))
    report.arguments(_sub(
        sub, "report", help="Markdown tables of a finished sweep (levels and paired effects)",
        description="Print the Markdown tables of a finished sweep: the headline metrics' "
        "levels (mean over the seeds) and the paired effects with 95 % intervals. See "
        "docs/studies.md."))
    explore.arguments(_sub(
        sub, "explore", help="a standalone design sweep of the controller's constants (Pareto "
        "front of savings, error and jerk)", description=explore.DESCRIPTION))
    validate.arguments(_sub(
        sub, "validate", help="check a scenario file and print what it resolves to",
        description="Check a scenario file (its [road] against its network) and print the "
        "resolved scenario as TOML: every key with its value, the defaults filled in; it "
        "loads back as the same scenario. --quiet prints the one-line ok only."))
    scenarios.arguments(_sub(
        sub, "scenarios", help="list the bundled scenarios, or copy one out to edit it",
        description=scenarios.DESCRIPTION))
    for name, parser in sub.choices.items():
        _fill_help(name, parser)
    p.commands = sub.choices
    return p


COMMANDS = {"run": run.cmd_run, "validate": validate.cmd_validate, "plot": plot.cmd_plot,
            "sweep": sweep.cmd_sweep, "report": report.cmd_report,
            "explore": explore.cmd_explore, "scenarios": scenarios.cmd_scenarios}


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
    except OSError as exc:
        # what the file system refused a command that writes (a full disk, permissions)
        # and no command caught itself: one line naming the file, the files written
        # before it kept (every writer replaces its file atomically)
        what = exc.strerror or str(exc)
        error(f"{exc.filename}: {what}" if exc.filename else what)
        return EXIT_FAILED


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that Python's flush at exit does not raise again
    into a closed pipe (the Python docs' recipe for SIGPIPE)."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - no real stdout
        pass


__all__ = ["COMMANDS", "COMMAND_EXAMPLES", "DEFAULT_SCENARIO", "EXAMPLES", "EXIT_FAILED", "EXIT_INTERRUPTED",
           "EXIT_OK", "EXIT_USAGE", "Progress", "bundled_scenario", "main", "make_parser"]
