"""``sumo-formation plot``: the figures, the trigger table (and an animation) of a run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .console import EXIT_OK, EXIT_USAGE, Progress, error

DESCRIPTION = """\
Write the figures and the trigger table of a run folder (and, with --animate, the
top-down animation formation.mp4, or formation.gif with --format gif or both) into
RUN_DIR/figures or --out. A progress bar with an ETA shows on a terminal while the
animation is drawn (--quiet: none).

Every file is read and checked before anything is written: a damaged folder (a table
empty, truncated or missing a column, a value that is not a number, a summary.json that
is not a JSON object or lacks what the figures need, a truncated SUMO output) is reported
as one line naming the file and what is wrong, exit code 2, and nothing is written; so is
an --out that is a file or lies under one. A run that ended early (summary.json status
"failed" or "interrupted") may have been cut while its files were streamed: there the cut
last line of a table, an incomplete last sample of vehicles.csv and the unfinished last
time step of sumo/fcd.xml are dropped, each said in one warning line on stderr, and the
complete rows are plotted; in a finished run the same damage is refused. A run that
failed before recording anything (no vehicles.csv) is reported with its reason.

A sweep's output folder (it holds study.json and cases/) gets the study's figures, those
the sweep draws at its end, in DIR/plots or --out. A sweep's case whose sumo/fcd.xml the
sweep deleted (keep_fcd = false, the default) gets every figure but those drawn from it;
what is left out, and why, is said on stderr."""


def arguments(plot: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation plot``."""
    plot.description = DESCRIPTION
    plot.formatter_class = argparse.RawDescriptionHelpFormatter
    plot.add_argument("run_dir", metavar="RUN_DIR",
                      help="a run folder, a sweep's output folder or one of its cases")
    plot.add_argument("--out", default=None, metavar="DIR",
                      help="default: RUN_DIR/figures (a sweep's folder: RUN_DIR/plots)")
    plot.add_argument("--comparison", default=None, metavar="DIR",
                      help="run folder for the trigger table's Rate* column (e.g. a static-rule run)")
    plot.add_argument("--animate", action="store_true",
                      help="also write the top-down animation, 1280 px wide, 10 frames per "
                      "second of the run: formation.mp4 (see --format)")
    plot.add_argument("--format", dest="animate_format", default=None,
                      choices=("mp4", "gif", "both"),
                      help="with --animate: mp4 (the default: H.264, plays in a browser or "
                      "any player), gif (formation.gif, for a page that shows images only; "
                      "about three times the size, twice the time) or both")
    plot.add_argument("--quiet", action="store_true",
                      help="no progress bar (the written files are still listed)")
    return plot


def _warn(line: str) -> None:
    print(f"sumo-formation: warning: {line}", file=sys.stderr)


def _fcd_deleted(run_dir: Path, spec: dict | None) -> str | None:
    """Why a sweep's case has no sumo/fcd.xml (None: it is not such a case)."""
    if spec is None or spec.get("keep_fcd") or (run_dir / "sumo" / "fcd.xml").exists():
        return None
    return ("the sweep deletes it once the case is measured; keep_fcd = true in the study "
            "keeps it")


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plots import plot_run
    from ..plots.traffic import is_traffic_run, traffic_figures
    from ..study import case_spec, is_sweep_folder, plot_swept

    run_dir = Path(args.run_dir)
    if args.animate_format is not None and not args.animate:
        error("--format is for the animation: give --animate too")
        return EXIT_USAGE
    try:
        if is_sweep_folder(run_dir):  # the study's figures (study/report.py)
            if args.animate or args.comparison:
                error(f"--animate and --comparison are for a run folder; {run_dir} is a "
                      "sweep's folder (plot one of its cases: "
                      f"{run_dir / 'cases' / '<case id>'})")
                return EXIT_USAGE
            paths = plot_swept(run_dir, args.out)
        else:
            spec = case_spec(run_dir)
            kind = (spec.get("variant") or {}).get("kind") if spec is not None else None
            if kind in ("background", "native") and not (run_dir / "vehicles.csv").exists():
                error(f"{run_dir}: a sweep's case of kind {kind}: no formation of this "
                      "package ran in it (no vehicles.csv), so no run figures; the study's "
                      f"figures: sumo-formation plot {run_dir.parent.parent}")
                return EXIT_USAGE
            without_fcd = _fcd_deleted(run_dir, spec)
            if is_traffic_run(run_dir):  # formations in the demand (plots/traffic.py)
                if args.animate or args.comparison:
                    error("--animate and --comparison are for a single formation's run; "
                          f"{args.run_dir} has formations in the demand")
                    return EXIT_USAGE
                paths = traffic_figures(run_dir, args.out, warn=_warn,
                                        without_fcd=without_fcd)
            else:
                bar = Progress("animation", enabled=args.animate and not args.quiet
                               and sys.stderr.isatty())
                try:
                    paths = plot_run(run_dir, args.out, comparison_dir=args.comparison,
                                     animation=(args.animate_format or True) if args.animate
                                     else False, warn=_warn, without_fcd=without_fcd,
                                     progress=bar)
                finally:
                    bar.close()
    except FileNotFoundError as exc:  # "...: not a run folder (missing ...)"
        error(str(exc))
        return EXIT_USAGE
    except ValueError as exc:  # an animation of more frames than plots.animation allows
        from ..plots.animation import TooManyFrames

        if not isinstance(exc, TooManyFrames):
            raise
        error(f"{args.run_dir}: --animate: {exc}")
        return EXIT_USAGE
    except OSError as exc:  # e.g. a file of the run that cannot be read (permissions)
        error(f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc))
        return EXIT_USAGE
    for p in paths:
        print(p)
    return EXIT_OK
