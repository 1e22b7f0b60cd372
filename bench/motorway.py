"""The hour of motorway traffic with formations in the demand, against the same traffic with
the formation vehicles as plain SUMO vehicles.

Runs, one after the other, ``--pairs`` times (one process each, wall clock from start to
exit, as a user times ``sumo-formation run``):

* A: ``sumo-formation run scenarios/motorway-penetration.toml`` (10 % of the demand in
  formations under the controller, 10 ms control steps, 1 h after a 300 s warm-up);
* B: the same with ``--set formations.control="none"``: the same demand, the formation
  vehicles' share as ordinary SUMO vehicles (no controller, no moveToXY);

and writes a Markdown table: each run's wall time, its faster-than-real-time ratio
(simulated 3900 s of SUMO over the wall time) and A/B per pair, with the load average at
the start (other work on the machine slows both; the pairs keep the ratio meaningful).

Usage::

    python bench/motorway.py --markdown bench/RESULTS-motorway.md
    python bench/motorway.py --pairs 2 --set simulation.duration_s=900   # shorter
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "motorway-penetration.toml"


def run(out: Path, extra: list[str]) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "sumo_formation", "run", str(SCENARIO), "--out", str(out),
           "--quiet", *extra]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, json.loads((out / "summary.json").read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to both runs (e.g. simulation.duration_s=900)")
    ap.add_argument("--markdown", default=None, metavar="FILE")
    args = ap.parse_args(argv)
    extra = [a for kv in args.set for a in ("--set", kv)]
    load = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.pairs):
            wa, sa = run(Path(tmp) / f"a{k}", extra)
            wb, sb = run(Path(tmp) / f"b{k}", extra + ["--set", 'formations.control="none"'])
            sim = float(sa["simulated_time_s"]) + float(sa["scenario"]["sumo"]["warmup_s"])
            rows.append({"pair": k, "a_wall_s": wa, "b_wall_s": wb, "ratio": wa / wb,
                         "a_rt": sim / wa, "b_rt": sim / wb, "sim_s": sim,
                         "formations": sa["formations"], "collisions": sa["sumo"]["collisions"]})
    med = statistics.median(r["ratio"] for r in rows)
    f = rows[-1]["formations"]
    lines = [
        "# The motorway hour with formations in the demand",
        "",
        f"`python bench/motorway.py {' '.join(argv or sys.argv[1:])}` on {platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}; "
        f"{time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC; load average at the start "
        f"{load:.2f}.",
        "",
        "| pair | A: formations (controller) [s] | faster than real time | B: the same vehicles "
        "as SUMO vehicles [s] | faster than real time | A / B |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['pair']} | {r['a_wall_s']:.1f} | {r['a_rt']:.1f}x | "
                     f"{r['b_wall_s']:.1f} | {r['b_rt']:.1f}x | {r['ratio']:.2f} |")
    lines += ["", f"Simulated: {rows[0]['sim_s']:.0f} s of SUMO (warm-up included) per run. "
              f"A/B median over the pairs: **{med:.2f}x** (issue 18's target: at most 1.5x). "
              f"Formations in A (last pair): {f['due']} due, {f['entered']} entered, "
              f"{f['completed']} completed the route; SUMO's collisions: "
              f"{rows[-1]['collisions']['total']} ({rows[-1]['collisions']['involving_formation']}"
              " with formation vehicles)."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
