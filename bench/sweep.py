"""Sweep speed-up: the bundled traffic-impact study with one and with two local case
processes, each into a fresh folder (nothing resumed).

    python bench/sweep.py [--study scenarios/study-switch-impact.toml] [--seeds 2]
                          [--workers 1 2] [--write bench/RESULTS-sweep.md]

Prints, per worker count, the wall time of the whole sweep (case processes, SUMO runs,
the tables and the plots) and the speed-up against the first count; checks that every
run's cases.csv is the same. ``--seeds N`` keeps the study's first N seeds (all demands
and variants), ``--seeds 0`` all of them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sumo_formation import study as st  # noqa: E402


def subset(study: st.Study, seeds: int) -> st.Study:
    if seeds <= 0:
        return study
    return study.with_seeds(study.seeds[:seeds])


def run(study: st.Study, workers: int, folder: Path) -> dict:
    out = folder / f"workers-{workers}"
    t = time.perf_counter()
    res = st.sweep(study, out, workers=workers)
    wall = time.perf_counter() - t
    case_walls = [json.loads((out / st.CASES_DIR / c.id / st.MARKER).read_text())["wall_time_s"]
                  for c in study.cases()]
    return {"workers": workers, "wall_s": wall, "finished": res.finished, "failed": res.failed,
            "case_mean_s": sum(case_walls) / len(case_walls),
            "cases_csv": (out / "cases.csv").read_bytes()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--study", default=str(ROOT / "scenarios" / "study-switch-impact.toml"))
    p.add_argument("--seeds", type=int, default=2, help="first N seeds of the study; 0: all")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeat", type=int, default=1,
                   help="run every worker count this often, alternating, and take the "
                   "fastest (other load on the machine only ever slows a run down)")
    p.add_argument("--write", type=Path, help="also write the result as Markdown here")
    args = p.parse_args(argv)
    study = subset(st.load_study(args.study), args.seeds)
    n = len(study.cases())
    print(f"{study.name}: {n} cases ({len(dict(study.grid).get('traffic.demand_vph', [1]))} "
          f"demands x {len(study.seeds)} seeds x {len(study.variants)} variants), "
          f"{os.cpu_count()} CPUs", flush=True)
    samples: list[dict] = []
    for rep in range(max(args.repeat, 1)):
        order = args.workers if rep % 2 == 0 else args.workers[::-1]
        for w in order:
            with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
                load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
                r = run(study, w, Path(tmp))
            r["load"] = load
            samples.append(r)
            print(f"  --workers {w}: {r['wall_s']:7.1f} s ({r['finished']} finished, "
                  f"{r['failed']} failed; {r['case_mean_s']:.2f} s per case in its process; "
                  f"load average before {load:.2f})", flush=True)
    rows = [min((r for r in samples if r["workers"] == w), key=lambda r: r["wall_s"])
            for w in args.workers]
    same = all(r["cases_csv"] == samples[0]["cases_csv"] for r in samples)
    base = rows[0]["wall_s"]
    lines = ["| workers | wall time (fastest) | all runs | speed-up |",
             "| --- | --- | --- | --- |"]
    for r in rows:
        runs = ", ".join(f"{x['wall_s']:.1f} s" for x in samples if x["workers"] == r["workers"])
        lines.append(f"| {r['workers']} | {r['wall_s']:.1f} s | {runs} | "
                     f"{base / r['wall_s']:.2f}x |")
    for r in rows[1:]:
        print(f"speed-up {rows[0]['workers']} -> {r['workers']} workers: "
              f"{base / r['wall_s']:.2f}x (fastest of {args.repeat})")
    print(f"cases.csv identical across the runs: {same}")
    if args.write:
        loads = ", ".join(f"{x['load']:.1f}" for x in samples)
        text = "\n".join([
            "# Sweep speed-up (bench/sweep.py)", "",
            f"`python bench/sweep.py --seeds {args.seeds} --repeat {args.repeat} --workers "
            f"{' '.join(map(str, args.workers))}` on {platform.node() or 'this machine'} "
            f"({os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, Python "
            f"{platform.python_version()}): the study `{Path(args.study).name}`, "
            f"{n} cases ({len(study.seeds)} seeds), each in its own process, every run into "
            f"a fresh folder; the fastest of {args.repeat} alternating run(s) per worker "
            f"count (1-minute load average before each run: "
            f"{loads}).", "", *lines, "",
            f"cases.csv identical across the runs: {same}.", ""])
        args.write.write_text(text, encoding="utf-8")
        print(f"wrote {args.write}")
    return 0 if same and all(r["failed"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
