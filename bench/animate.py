"""Time ``plot --animate``'s animation alone, before and after, in one session.

    python bench/animate.py RUN_DIR --before SRC_A [--after SRC_B] [--pairs 3]

Each measurement is a fresh process with ``PYTHONPATH=SRC`` (its own checkout of the
package) that reads RUN_DIR and SUMO's traffic from its ``sumo/fcd.xml`` as
``plot_run`` does (not timed), then times ``animate()`` writing into a temporary folder:
the wall time, the process's CPU time and its children's (ffmpeg). A checkout whose
``animate`` takes one path (before this change) writes ``formation.gif``; the other
writes what ``--formats`` names (default: mp4, gif and both, each in turn). Before and
after run in turn (A B A B ...), and the ratio is taken pair by pair, so that a machine
whose load drifts moves both alike. Prints a Markdown table of the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SNIPPET = r"""
import inspect, json, resource, sys, time
from pathlib import Path
from sumo_formation.plots import animate
from sumo_formation.plots.readers import fcd_road, read_run
run, out, fmt = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
d = read_run(run)
fcd = fcd_road(d.run_dir, d.summary, d.ids)
bg = fcd[~fcd.formation]
new = "progress" in inspect.signature(animate).parameters
if new:
    from sumo_formation.plots import animation_paths
    paths = animation_paths(out / "formation", fmt)
else:
    paths = [out / "formation.gif"]
def cpu():
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime, b.ru_utime + b.ru_stime
c0, t0 = cpu(), time.perf_counter()
n = animate(d, paths if new else paths[0], background=bg)
wall, c1 = time.perf_counter() - t0, cpu()
from PIL import Image
sizes = {}
for p in paths:
    if p.suffix == ".gif":
        with Image.open(p) as im:
            sizes[p.name] = [im.width, im.height, p.stat().st_size]
    else:
        sizes[p.name] = [None, None, p.stat().st_size]
print(json.dumps({"frames": n, "wall_s": wall, "cpu_s": c1[0] - c0[0],
                  "ffmpeg_cpu_s": c1[1] - c0[1], "files": sizes, "new": new}))
"""


def measure(src: Path, run: Path, fmt: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-animate-") as out:
        env = dict(os.environ, PYTHONPATH=str(src))
        res = subprocess.run([sys.executable, "-c", SNIPPET, str(run), out, fmt], cwd=src,
                             env=env, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            raise SystemExit(f"{src}: {res.stderr.strip().splitlines()[-1]}")
        return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a run folder, e.g. from sumo-formation run")
    p.add_argument("--before", type=Path, required=True, help="checkout to compare with")
    p.add_argument("--after", type=Path, default=Path(__file__).resolve().parents[1])
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--formats", default="mp4,gif,both")
    args = p.parse_args(argv)
    rows = []
    for fmt in args.formats.split(","):
        pairs = []
        for _ in range(args.pairs):
            a, b = measure(args.before, args.run, "gif"), measure(args.after, args.run, fmt)
            pairs.append((a, b))
            print(f"# {fmt}: before {a['wall_s']:.1f} s wall, after {b['wall_s']:.1f} s",
                  file=sys.stderr)
        med = lambda xs: statistics.median(xs)  # noqa: E731
        a_wall = med([a["wall_s"] for a, _ in pairs])
        b_wall = med([b["wall_s"] for _, b in pairs])
        a_cpu = med([a["cpu_s"] + a["ffmpeg_cpu_s"] for a, _ in pairs])
        b_cpu = med([b["cpu_s"] + b["ffmpeg_cpu_s"] for _, b in pairs])
        ratio = med([a["wall_s"] / b["wall_s"] for a, b in pairs])
        ratio_cpu = med([(a["cpu_s"] + a["ffmpeg_cpu_s"]) / (b["cpu_s"] + b["ffmpeg_cpu_s"])
                         for a, b in pairs])
        a0, b0 = pairs[0]
        rows.append((fmt, a0["frames"], b0["frames"], a_wall, b_wall, ratio, a_cpu, b_cpu,
                     ratio_cpu, a0["files"], b0["files"]))
    print("| after writes | frames before / after | wall before [s] | wall after [s] | "
          "speed-up (wall, pairwise median) | CPU before [s] | CPU after incl. ffmpeg [s] | "
          "speed-up (CPU) | files before | files after |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (fmt, fa, fb, aw, bw, r, ac, bc, rc, files_a, files_b) in rows:
        fmt_files = lambda fs: ", ".join(  # noqa: E731
            f"{k} {v[2] / 1e6:.2f} MB" + (f" {v[0]}x{v[1]} px" if v[0] else "")
            for k, v in fs.items())
        print(f"| {fmt} | {fa} / {fb} | {aw:.1f} | {bw:.1f} | {r:.2f}x | {ac:.1f} | {bc:.1f} | "
              f"{rc:.2f}x | {fmt_files(files_a)} | {fmt_files(files_b)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
