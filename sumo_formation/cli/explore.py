"""``sumo-formation explore``: a standalone design sweep (:mod:`sumo_formation.explore`):
candidates of controller, trigger and plant constants on the compiled kernel, their
measures, the Pareto front, figures and a report."""

from __future__ import annotations

import argparse
import sys

from .console import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Progress,
                      add_pool_arguments, pool_settings, where_ran)

DESCRIPTION = ("Run every candidate of an explore file standalone on the compiled kernel, in "
               "batches on local processes or a Dask cluster, and write candidates.csv, "
               "pareto.csv, figures and report.md; rerunning into the same --out resumes. "
               "See docs/design-space.md.")


def arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation explore``."""
    p.add_argument("spec", metavar="SPEC", help="explore file (TOML), e.g. "
                   "scenarios/explore-paper.toml")
    add_pool_arguments(
        p, "output folder; rerunning into it resumes (done candidates are kept)",
        "worker processes on this machine (default: the number of CPUs)",
        "run the batches on a Dask distributed cluster, e.g. tcp://127.0.0.1:8786 (its "
        "workers need this package and the scenario)",
        "override a scenario key in every candidate (repeatable)")
    return p


def cmd_explore(args: argparse.Namespace) -> int:
    """Exit 0 when every candidate finished, 1 when some failed, 2 on a bad explore file,
    130 when interrupted (rerun to resume)."""
    from ..explore import explore, load_explore

    spec = load_explore(args.spec, args.overrides)
    settings = pool_settings(args)
    if settings is None:
        return EXIT_USAGE
    out, workers = settings
    quiet = getattr(args, "quiet", False)
    # candidates run in batches of about one cost: the ETA from the mean rate since the
    # start, done candidates of a resumed explore left out of it (Progress.count)
    bar = Progress(spec.name, enabled=not quiet and sys.stderr.isatty())

    def progress(done: int, total: int, rows) -> None:
        bar.label = f"{spec.name} {done}/{total} candidates"
        bar.count(done, total)

    try:
        res = explore(spec, out, workers=workers, scheduler=args.scheduler, progress=progress,
                      plots=not getattr(args, "no_plots", False))
    except KeyboardInterrupt:
        bar.close()
        print(f"sumo-formation: interrupted; rerun the same command to resume (done "
              f"candidates are kept in {out}/results)", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        bar.close()
    if not quiet:
        where = where_ran(args.scheduler, workers)
        rate = res.ran / res.run_time_s if res.run_time_s > 0 else 0.0
        print(f"{spec.name}: {res.total} candidates (markers included): {res.ran} run now "
              f"on {where}, {res.skipped} already done, {res.same} the same scenario as "
              f"another, {res.failed} failed; "
              f"{res.run_time_s:.1f} s of batches ({rate:.1f} candidates/s), "
              f"{res.wall_time_s:.1f} s in all")
        print(f"  wrote " + ", ".join(f"{out}/{f}" for f in res.files
                                      if not f.startswith("plots"))
              + (f", {sum(f.startswith('plots') for f in res.files)} plots in {out}/plots/"
                 if any(f.startswith("plots") for f in res.files) else ""))
    return EXIT_OK if res.failed == 0 else EXIT_FAILED
