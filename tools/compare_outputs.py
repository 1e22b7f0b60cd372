"""Compare the outputs of two checkouts of the package, run by run, byte for byte.

    python tools/compare_outputs.py BEFORE_REPO AFTER_REPO OUT [--quick]

Runs each checkout's own code (``PYTHONPATH=<repo> python -m sumo_formation run``, this
interpreter) on the bundled scenarios, one run after the other, into
``OUT/before/<run>`` and ``OUT/after/<run>``, then prints for every file of every run
``same`` or ``DIFF`` (``cmp``'s test; SUMO's own files in ``sumo/`` and the logs apart:
they hold the run folder's path) and, for summary.json, the leaves that differ, that
exist on one side only, and those whose value moved to another path (measured wall
times, timing and versions apart). Exit 1 when a CSV differs. The runs: the paper's
scenario standalone and in SUMO (seeds 0 and 3), the motorway (seeds 0 and 3) and the
motorway hour over its first 600 s; ``--quick`` leaves out the last (about a minute).
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import subprocess
import sys
from pathlib import Path

RUNS = (
    ("standalone", "scenarios/paper-standalone.toml", ()),
    ("paper", "scenarios/paper.toml", ()),
    ("paper-s3", "scenarios/paper.toml", ("simulation.seed=3",)),
    ("motorway", "scenarios/motorway.toml", ()),
    ("motorway-s3", "scenarios/motorway.toml", ("simulation.seed=3",)),
    ("pen600", "scenarios/motorway-penetration.toml", ("simulation.duration_s=600",)),
)
VOLATILE = ("wall_time_s", "timing", "versions")


def run_all(repo: Path, out: Path, runs) -> None:
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(repo)}
    for name, scenario, sets in runs:
        cmd = [sys.executable, "-m", "sumo_formation", "run", scenario, "--quiet",
               "--out", str(out / name)]
        for s in sets:
            cmd += ["--set", s]
        with open(out / f"{name}.log", "w") as log:
            rc = subprocess.call(cmd, cwd=repo, env=env, stdout=log, stderr=log)
        print(f"{out.name}/{name}: exit {rc}", flush=True)


def flat(d, p: str = "") -> dict:
    if isinstance(d, dict):
        return {k2: v2 for k, v in d.items() for k2, v2 in flat(v, f"{p}.{k}" if p else k).items()}
    if isinstance(d, list):
        return {k2: v2 for i, v in enumerate(d) for k2, v2 in flat(v, f"{p}[{i}]").items()}
    return {p: d}


def summary_diff(a_path: Path, b_path: Path) -> str:
    vol = lambda k: k.split(".")[0] in VOLATILE or k.endswith("wall_time_s")  # noqa: E731
    a = {k: v for k, v in flat(json.loads(a_path.read_text())).items() if not vol(k)}
    b = {k: v for k, v in flat(json.loads(b_path.read_text())).items() if not vol(k)}
    only_a = sorted(set(a) - set(b))
    only_b = sorted(set(b) - set(a))
    changed = [(k, a[k], b[k]) for k in sorted(set(a) & set(b)) if a[k] != b[k]]
    moved = [(k, j) for k in only_a for j in only_b
             if a[k] == b[j] and k.split(".")[-1] == j.split(".")[-1]]
    return (f"only before {only_a}; only after {only_b}; changed {changed}; "
            f"moved {moved}")


def compare(before: Path, after: Path, names) -> bool:
    same = True
    for name in names:
        a, b = before / name, after / name
        files = sorted({p.relative_to(a) for p in a.rglob("*") if p.is_file()}
                       | {p.relative_to(b) for p in b.rglob("*") if p.is_file()})
        for rel in files:
            if rel.parts[0] == "sumo":
                continue
            if not (a / rel).is_file() or not (b / rel).is_file():
                print(f"ONLY-{'AFTER' if (b / rel).is_file() else 'BEFORE'} {name}/{rel}")
                same = False
            elif rel.name == "summary.json":
                status = "same" if filecmp.cmp(a / rel, b / rel, shallow=False) else "DIFF"
                print(f"{status:6} {name}/{rel}: {summary_diff(a / rel, b / rel)}")
            else:
                ok = filecmp.cmp(a / rel, b / rel, shallow=False)
                same &= ok
                print(f"{'same' if ok else 'DIFF':6} {name}/{rel}")
    return same


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--quick", action="store_true", help="leave out the motorway hour's 600 s")
    args = ap.parse_args()
    runs = RUNS[:-1] if args.quick else RUNS
    for side, repo in (("before", args.before), ("after", args.after)):
        run_all(repo.resolve(), args.out / side, runs)
    return 0 if compare(args.out / "before", args.out / "after", [r[0] for r in runs]) else 1


if __name__ == "__main__":
    sys.exit(main())
