"""``sumo-formation sweep``: run a traffic-impact study (:mod:`sumo_formation.study`):
paired cases on local processes or a Dask cluster, their effect tables and plots."""

from __future__ import annotations

import argparse
import contextlib
import sys

from .console import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Progress,
                      add_pool_arguments, pool_settings, where_ran)

DESCRIPTION = ("Run every case of a study file, each in its own SUMO process, on local "
               "processes or a Dask cluster; rerunning into the same --out resumes. "
               "--seeds, --grid and --variants narrow or change the study without a new "
               "study file (recorded in DIR/study.json, so that report and plot read the "
               "study as it was run). See docs/studies.md.")


def sweep_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation sweep``."""
    p.add_argument("study", metavar="STUDY", help="study file (TOML), e.g. "
                   "scenarios/study-switch-impact.toml")
    add_pool_arguments(
        p, "output folder; rerunning into it resumes (finished cases are skipped)",
        "cases run at a time on this machine, each in its own process (default: the number "
        "of CPUs)",
        "run the cases on a Dask distributed cluster, e.g. tcp://127.0.0.1:8786 (DIR must be "
        "shared with its workers)",
        "override a scenario key in every case (repeatable), e.g. --set "
        "simulation.duration_s=20")
    p.add_argument("--seeds", default=None, metavar="S1,S2,...",
                   help="run these seeds instead of the study's (integers >= 0), e.g. "
                   "--seeds 0 or --seeds 0,1")
    p.add_argument("--grid", dest="grid", action="append", default=[],
                   metavar="KEY=V1,V2,...", help="run these values of a grid key instead of "
                   "the study's (values read as TOML values, else as strings; repeatable, one "
                   "key each); a scenario key the study does not sweep becomes a new grid key "
                   "(use --set to change a key without sweeping it), e.g. --grid "
                   "traffic.demand_vph=1600")
    p.add_argument("--variants", default=None, metavar="NAME1,NAME2,...",
                   help="run only these of the study's variants (in the study's order); the "
                   "comparisons that need another variant are dropped (said on stderr), "
                   "e.g. --variants background,formation")
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sumo-formation sweep``: exit 0 when every case finished, 1 when some failed,
    2 on a bad study file, 130 when interrupted (rerun to resume)."""
    from ..study import CASES_DIR, load_study, parse_selection, sweep, write_tables

    select = parse_selection(getattr(args, "seeds", None), getattr(args, "grid", ()),
                             getattr(args, "variants", None))
    study = load_study(args.study, args.overrides, select=select)
    if study.dropped:
        kept = ", ".join(f"{a} - {b}" for a, b in study.comparisons) or "none"
        print(f"sumo-formation: note: --variants drops the comparison"
              f"{'s' if len(study.dropped) > 1 else ''} "
              + ", ".join(f"{a} - {b}" for a, b in study.dropped)
              + f" (a variant not run); effects.csv compares: {kept}", file=sys.stderr)
    settings = pool_settings(args)
    if settings is None:
        return EXIT_USAGE
    out, workers = settings
    quiet = getattr(args, "quiet", False)
    # the cases of a study cost about the same (its cases differ in a few keys): the ETA
    # from the mean rate since the start, finished cases of a resumed sweep left out of
    # it (Progress.count)
    bar = Progress(study.name, enabled=not quiet and sys.stderr.isatty())
    failed: list[str] = []

    def progress(done: int, total: int, rec: dict | None) -> None:
        if rec is not None and rec.get("status") == "failed":
            failed.append(rec["id"])
            bar.newline()
            print(f"sumo-formation: case {rec['id']} failed: {rec.get('error')}",
                  file=sys.stderr)
        bar.label = f"{study.name} {done}/{total} cases" + (f", {len(failed)} failed"
                                                            if failed else "")
        bar.count(done, total)

    try:
        res = sweep(study, out, workers=workers, scheduler=args.scheduler, progress=progress,
                    plots=not getattr(args, "no_plots", False))
    except KeyboardInterrupt:
        bar.close()
        with contextlib.suppress(Exception):
            write_tables(study, out, plots=False)
        print(f"sumo-formation: interrupted; rerun the same command to resume "
              f"(finished cases are kept in {out}/{CASES_DIR})", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        bar.close()
    if not quiet:
        where = where_ran(args.scheduler, workers)
        print(f"{study.name}: {len(res.cases)} cases: {res.finished} finished, "
              f"{res.failed} failed, {res.pending} pending ({res.ran} run now on {where}, "
              f"{res.skipped} already finished) in {res.wall_time_s:.1f} s")
        print(f"  wrote {out}/cases.csv, {out}/effects.csv"
              + (f", {len(res.plots)} plots in {out}/plots/" if res.plots else "")
              + f", run folders in {out}/{CASES_DIR}/")
    return EXIT_OK if res.failed == 0 and res.pending == 0 else EXIT_FAILED
