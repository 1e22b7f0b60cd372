"""Command line: ``sumo-formation run | validate | plot | sweep``.

Bad input is reported as one line naming the file, the key and the problem, with exit
code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
import time
from pathlib import Path

from . import __version__
from .errors import FormationError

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
"""

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def bundled_scenario(name: str) -> Path:
    """A scenario shipped in the repository's ``scenarios/`` folder."""
    here = Path(__file__).resolve().parent.parent / "scenarios" / name
    return here if here.exists() else Path("scenarios") / name


DEFAULT_SCENARIO = "paper.toml"


class Progress:
    """A one-line progress bar on stderr; silent unless stderr is a terminal."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled
        self.start = time.perf_counter()
        # a stream of its own on the terminal: SUMO's console (fd 2) may be redirected
        self.stream = os.fdopen(os.dup(sys.stderr.fileno()), "w") if enabled else None

    def __call__(self, frac: float) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(round(frac * width))
        elapsed = time.perf_counter() - self.start
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{100 * frac:5.1f}% {elapsed:6.1f}s")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.close()
            self.enabled = False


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
                     help="output folder, new or empty (default: runs/<scenario name>, or "
                     "runs/<scenario name>-<k> when that holds a run)")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario key (repeatable), "
                     "e.g. --set trigger.rule=static")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the outputs of an earlier run in --out")
    run.add_argument("--plot", action="store_true",
                     help="after the run, write the figures into OUT/figures")
    run.add_argument("--gui", action="store_true",
                     help="show a SUMO scenario live in sumo-gui (through traci)")

    plot = sub.add_parser("plot", help="figures, the trigger table (and an animation) of a run")
    plot.add_argument("run_dir", metavar="RUN_DIR")
    plot.add_argument("--out", default=None, metavar="DIR", help="default: RUN_DIR/figures")
    plot.add_argument("--comparison", default=None, metavar="DIR",
                      help="run folder for the trigger table's Rate* column (e.g. a static-rule run)")
    plot.add_argument("--animate", action="store_true",
                      help="also write formation.gif (about 12 s for 50 s)")

    from .study import sweep_arguments

    sweep = sub.add_parser(
        "sweep", help="run a traffic-impact study (paired cases, effects, plots)",
        description="Run every case of a study file, each in its own SUMO process, on local "
        "processes or a Dask cluster; rerunning into the same --out resumes. See "
        "docs/studies.md.")
    sweep_arguments(sweep)

    val = sub.add_parser("validate", help="check a scenario file and print what it resolves to")
    val.add_argument("scenario")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return p


#: What a run writes into its output folder; ``--overwrite`` removes these, nothing else.
OUTPUT_NAMES = ("vehicles.csv", "triggers.csv", "events.csv", "summary.json", "flow.csv",
                "spacing.csv", "conflicts.csv", "collisions.csv", "traffic.csv",
                "supervisor.csv", "leader.csv", "sumo", "figures",
                # a streamed run's files while it runs (simulation.stream)
                ".vehicles.csv.part", ".events.csv.part", ".spacing.csv.part")


def clear_outputs(out: Path) -> None:
    """Remove an earlier run's outputs from ``out`` so that runs never mix."""
    for name in OUTPUT_NAMES:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def _cmd_validate(args) -> int:
    from .sumo.checks import load

    sc = load(args.scenario, args.overrides)
    print(f"{args.scenario}: ok ({len(sc.vehicles) * sc.fleet.copies} vehicles, "
          f"{sc.duration_s:g} s at dt = {sc.dt_s:g} s, preset {sc.controller.preset}, "
          f"trigger {sc.trigger.rule})")
    return EXIT_OK


def _cmd_plot(args) -> int:
    from .plots import plot_run

    try:
        paths = plot_run(args.run_dir, args.out, comparison_dir=args.comparison,
                         animation=args.animate)
    except FileNotFoundError as exc:  # "...: not a run folder (missing ...)"
        print(f"sumo-formation: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    for p in paths:
        print(p)
    return EXIT_OK


def _cmd_run(args) -> int:
    from .sumo.checks import load
    from .simulation import Simulation

    path = Path(args.scenario) if args.scenario else bundled_scenario(DEFAULT_SCENARIO)
    sc = load(path, args.overrides)
    if args.out:
        out = Path(args.out)
    else:  # the default folder: runs/<name>, or the first free runs/<name>-<k>
        out = Path("runs") / sc.name
        k = 1
        while out.is_dir() and any(out.iterdir()) and not args.overwrite:
            out = Path("runs") / f"{sc.name}-{k}"
            k += 1
    if out.exists() and not out.is_dir():
        print(f"sumo-formation: error: --out {out}: exists and is not a folder", file=sys.stderr)
        return EXIT_USAGE
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            print(f"sumo-formation: error: --out {out}: not empty (another run's outputs?); "
                  "choose another folder or pass --overwrite", file=sys.stderr)
            return EXIT_USAGE
        clear_outputs(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"sumo-formation: error: --out {out}: cannot create: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_USAGE
    bar = Progress(sc.name, enabled=not args.quiet and sys.stderr.isatty())
    try:
        if sc.cosim:
            from .sumo.cosim import run_cosim

            cosim = run_cosim(sc, out, gui=args.gui, progress=bar)
            result = cosim.run
        else:
            if args.gui:
                print(f"sumo-formation: error: --gui: {path} has no [road]: it runs "
                      "standalone, without SUMO", file=sys.stderr)
                return EXIT_USAGE
            cosim = None
            result = Simulation(sc, stream_to=out if sc.streams else None).run(progress=bar)
    except FormationError:
        if created:  # SUMO refused to start: leave nothing behind
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        bar.close()
    try:
        (cosim or result).write(out)
    except OSError as exc:
        print(f"sumo-formation: error: --out {out}: cannot write: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_FAILED
    if args.plot:
        from .plots import plot_run

        plot_run(out)
    if not args.quiet:
        _print_headline(result, out)
        if cosim is not None:
            _print_sumo_headline(cosim.sumo_summary())
    if result.status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if result.status == "finished" else EXIT_FAILED


def _print_headline(result, out: Path) -> None:
    m = result.metrics()
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    print(f"{result.scenario.name}: {result.status}; wrote {out}/ ({', '.join(files)})")
    for vid, tr in m["triggers"].items():
        print(f"  {vid}: triggers x {tr['x']}, y {tr['y']}; Rate {tr['rate_pct']:.2f} % "
              f"(10 ms: {tr['rate_10ms_pct']:.2f} %)")
    gap = m["min_footprint_gap_m"]
    if gap["gap_m"] is not None:
        print(f"  min footprint gap {gap['gap_m']:.3f} m ({'/'.join(gap['pair'])} at "
              f"{gap['time_s']:g} s); barrier violations {m['barrier_violations']['steps']}")


def _print_sumo_headline(s: dict) -> None:
    bg, col = s["background"], s["collisions"]
    print(f"  SUMO: formation entered at {s['sumo_start_s']:g} s "
          f"({s['insertion']['cleared']} background vehicle(s) cleared); "
          f"{bg['vehicles']} background vehicles, mean time loss "
          f"{bg['mean_time_loss_s'] or 0:.1f} s; {s['conflicts']['total']} SSM conflict(s)")
    if col["total"]:
        print(f"  SUMO detected {col['total']} collision(s), {col['involving_formation']} with "
              f"formation vehicles: see collisions.csv")


def _sigterm(signum, frame):  # pragma: no cover - exercised in a subprocess test
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm)  # stop as on Ctrl-C: outputs kept, status said
    try:
        if args.command == "validate":
            return _cmd_validate(args)
        if args.command == "plot":
            return _cmd_plot(args)
        if args.command == "sweep":
            from .study import cmd_sweep

            return cmd_sweep(args)
        return _cmd_run(args)
    except FormationError as exc:
        print(f"sumo-formation: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("sumo-formation: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
