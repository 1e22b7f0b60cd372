"""Explore speed: ``sumo-formation explore scenarios/explore-paper.toml`` into a fresh
folder (nothing resumed), its wall time and candidates per second, against what the
plain NumPy step loop (bench/numpy_loop.py) needs for one candidate, measured in the
same run.

    python bench/explore.py [--spec scenarios/explore-paper.toml] [--workers 2]
                            [--out DIR] [--numpy-runs 2] [--write bench/RESULTS-explore.md]

The explore's figures: the whole command's wall time (imports, loading and validating
every candidate, the batches, the tables, the figures and the report), the batches' own
time and candidates per second over them (from its explore.json). The NumPy loop's: the
fastest of ``--numpy-runs`` runs of the paper's scenario (the measures of a candidate not
included), and from it the time the same candidates would take on the same number of
processes (candidates x loop time / workers: an estimate, stated as such).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--spec", default=str(ROOT / "scenarios" / "explore-paper.toml"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, help="the explore's folder (default: a fresh "
                   "temporary one); must not hold an explore yet")
    p.add_argument("--numpy-runs", type=int, default=2)
    p.add_argument("--write", type=Path, help="also write the result as Markdown here")
    args = p.parse_args(argv)

    from sumo_formation.explore import load_explore

    spec = load_explore(args.spec)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-explore-"))
    if (out / "results").exists() and any((out / "results").iterdir()):
        print(f"{out}: holds an explore already (the bench measures a fresh one)",
              file=sys.stderr)
        return 2
    load1 = os.getloadavg()[0]
    cmd = [sys.executable, "-m", "sumo_formation", "explore", args.spec, "--out", str(out),
           "--workers", str(args.workers), "--quiet"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(f"the explore exited with {proc.returncode}", file=sys.stderr)
        return 1
    last = json.loads((out / "explore.json").read_text())["last_run"]
    n, failed, batches = last["ran"], last["failed"], last["run_time_s"]
    rate = n / batches

    from numpy_loop import run_numpy_loop

    from sumo_formation import load

    sc = load(spec.scenario, list(spec.overrides))
    loop = []
    for _ in range(args.numpy_runs):
        t = time.perf_counter()
        run_numpy_loop(sc)
        loop.append(time.perf_counter() - t)
    numpy_s = min(loop)
    numpy_total = n * numpy_s / args.workers
    result = {"spec": Path(args.spec).name, "candidates_run": n, "workers": args.workers,
              "wall_s": round(wall, 2), "batches_s": round(batches, 2),
              "candidates_per_s": round(rate, 2), "numpy_loop_s": round(numpy_s, 3),
              "numpy_estimate_s": round(numpy_total, 1),
              "ratio": round(numpy_total / batches, 1), "failed": failed,
              "load_before": round(load1, 2), "out": str(out)}
    print(json.dumps(result, indent=2))
    if args.write:
        shown = Path(args.spec).resolve()
        shown = shown.relative_to(ROOT) if shown.is_relative_to(ROOT) else shown
        text = (
            "# Explore speed (bench/explore.py)\n\n"
            f"`python bench/explore.py --workers {args.workers}` (it runs `sumo-formation "
            f"explore {shown} "
            f"--out DIR --workers {args.workers}` into a fresh folder) on {platform.node()} "
            f"({os.cpu_count()} CPUs, {platform.machine()}, Python "
            f"{platform.python_version()}); 1-minute load average before the run: "
            f"{load1:.1f} (the machine is shared).\n\n"
            "| figure | value |\n| --- | --- |\n"
            f"| scenarios run (candidates and markers; the scenario as given and the "
            f"consistent preset on it are one) | {n} ({failed} failed) |\n"
            f"| worker processes | {args.workers} |\n"
            "| whole command: load and validate, batches, tables, figures, report | "
            f"{wall:.1f} s |\n"
            f"| the batches | {batches:.1f} s |\n"
            f"| candidates per second (over the batches) | {rate:.1f} |\n"
            f"| one run of the NumPy step loop (bench/numpy_loop.py, fastest of "
            f"{args.numpy_runs}) | {numpy_s:.2f} s |\n"
            f"| the same candidates on the NumPy loop, {args.workers} processes "
            f"(estimate: candidates x loop / workers) | {numpy_total:.0f} s "
            f"({numpy_total / 60:.0f} min) |\n"
            f"| NumPy estimate / explore's batches | {numpy_total / batches:.0f}x |\n")
        args.write.write_text(text, encoding="utf-8")
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
