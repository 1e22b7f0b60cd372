"""``sumo-formation run``: run a scenario (standalone or co-simulated in SUMO) and write
its outputs."""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

from ..errors import FormationError
from .bundled import DEFAULT_SCENARIO, bundled_scenario
from .console import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Progress,
                      add_overrides_and_quiet, error)

#: What a run writes into its output folder; ``--overwrite`` removes these, nothing else.
OUTPUT_NAMES = ("vehicles.csv", "triggers.csv", "events.csv", "summary.json", "flow.csv",
                "spacing.csv", "conflicts.csv", "collisions.csv", "traffic.csv",
                "supervisor.csv", "leader.csv", "sumo", "figures",
                # a streamed run's files while it runs (simulation.stream)
                ".vehicles.csv.part", ".events.csv.part", ".spacing.csv.part")


def arguments(run: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation run``."""
    run.add_argument("scenario", nargs="?", default=None,
                     help=f"scenario TOML file (default: the bundled {DEFAULT_SCENARIO})")
    run.add_argument("--out", default=None, metavar="DIR",
                     help="output folder, new or empty (default: runs/<scenario name>, or "
                     "runs/<scenario name>-<k> when that holds a run)")
    add_overrides_and_quiet(run, "override a scenario key (repeatable), e.g. --set "
                            "trigger.rule=static")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the outputs of an earlier run in --out")
    run.add_argument("--plot", action="store_true",
                     help="after the run, write the figures into OUT/figures")
    run.add_argument("--gui", action="store_true",
                     help="show a SUMO scenario live in sumo-gui (through traci)")
    return run


def folder_name(name: str) -> str:
    """A scenario's name as a folder name under runs/: itself when it is a plain name
    (letters, digits, '.', '_', '-', not starting with '.'), else with every other
    character replaced by '_' (never a path that leaves runs/)."""
    if re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9._-]*", name):
        return name
    plain = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".")
    return plain or "run"


def foreign_entry(out: Path) -> str | None:
    """What in ``out`` a run of this package did not write, None when it holds nothing
    else: an entry of another name, a ``sumo/`` folder without the inputs a co-simulation
    writes first, a ``figures/`` folder holding anything but figures and tables."""
    for p in sorted(out.iterdir()):
        if p.name not in OUTPUT_NAMES and not (p.name.startswith(".") and p.name.endswith(".tmp")):
            return p.name
    sumo = out / "sumo"
    if sumo.exists() and not (sumo.is_dir() and any((sumo / n).is_file() for n in
                                                   ("run.sumocfg", "routes.rou.xml",
                                                    "detectors.add.xml"))):
        return "sumo"
    figures = out / "figures"
    if figures.exists():
        if not figures.is_dir():
            return "figures"
        for f in sorted(figures.iterdir()):
            if not (f.is_file() and f.suffix in (".png", ".gif", ".mp4", ".md", ".csv")):
                return f"figures/{f.name}"
    return None


def clear_outputs(out: Path) -> None:
    """Remove an earlier run's outputs from ``out`` so that runs never mix."""
    for name in OUTPUT_NAMES:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def cmd_run(args: argparse.Namespace) -> int:
    """``sumo-formation run``: exit 0 when the run finished, 1 when it failed (or its
    outputs could not be written), 2 on bad input, 130 when interrupted."""
    from ..sumo.checks import load
    from ..simulation import Simulation

    path = Path(args.scenario) if args.scenario else bundled_scenario(DEFAULT_SCENARIO)
    sc = load(path, args.overrides)
    if args.out:
        out = Path(args.out)
    else:  # the default folder: runs/<name>, or the first free runs/<name>-<k>
        name = folder_name(sc.name)
        out = Path("runs") / name
        k = 1
        while out.is_dir() and any(out.iterdir()) and not args.overwrite:
            out = Path("runs") / f"{name}-{k}"
            k += 1
    if out.exists() and not out.is_dir():
        error(f"--out {out}: exists and is not a folder")
        return EXIT_USAGE
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            error(f"--out {out}: not empty (another run's outputs?); "
                  "choose another folder or pass --overwrite")
            return EXIT_USAGE
        other = foreign_entry(out)
        if other is not None:
            error(f"--out {out}: --overwrite replaces a run's outputs only, and this folder "
                  f"holds '{other}', which no run of sumo-formation wrote; choose another folder")
            return EXIT_USAGE
        clear_outputs(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        error(f"--out {out}: cannot create: {exc.strerror or exc}")
        return EXIT_USAGE
    bar = Progress(sc.name, enabled=not args.quiet and sys.stderr.isatty())
    try:
        if sc.cosim:
            from ..sumo.cosim import run_cosim

            cosim = run_cosim(sc, out, gui=args.gui, progress=bar)
            result = cosim.run
        else:
            if args.gui:
                error(f"--gui: {path} has no [road]: it runs standalone, without SUMO")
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
        error(f"--out {out}: cannot write: {exc.strerror or exc}")
        return EXIT_FAILED
    if args.plot:
        from ..plots import plot_run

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
