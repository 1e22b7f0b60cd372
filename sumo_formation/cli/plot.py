"""``sumo-formation plot``: the figures, the trigger table (and an animation) of a run."""

from __future__ import annotations

import argparse

from .console import EXIT_OK, EXIT_USAGE, error


def arguments(plot: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation plot``."""
    plot.add_argument("run_dir", metavar="RUN_DIR")
    plot.add_argument("--out", default=None, metavar="DIR", help="default: RUN_DIR/figures")
    plot.add_argument("--comparison", default=None, metavar="DIR",
                      help="run folder for the trigger table's Rate* column (e.g. a static-rule run)")
    plot.add_argument("--animate", action="store_true",
                      help="also write formation.gif (about 12 s for 50 s)")
    return plot


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plots import plot_run

    try:
        paths = plot_run(args.run_dir, args.out, comparison_dir=args.comparison,
                         animation=args.animate)
    except FileNotFoundError as exc:  # "...: not a run folder (missing ...)"
        error(str(exc))
        return EXIT_USAGE
    for p in paths:
        print(p)
    return EXIT_OK
