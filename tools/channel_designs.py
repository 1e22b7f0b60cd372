"""Two measurements for docs/channel.md, on the paper's scenario in SUMO (each case one
``sumo-formation run``, about 6 s):

1. **What the leader's broadcast costs and buys**: every control step (the ideal
   coupling), a 10 Hz beacon, the ETSI CAM rules; the messages per second, the age of
   the leader information and the tracking error.
2. **Where the delay compensation stops helping**: a real input delay D (tau of the
   plant plus the input link's latency) against the tau the controller's compensation
   assumes (plant.tau_s): assumed = D (compensated), assumed = 0.1 s (the paper's; the
   rest is channel latency), assumed = 0 (no compensation: all of D is latency).

    python tools/channel_designs.py OUT_FOLDER

prints the two tables as Markdown (and leaves the runs in OUT_FOLDER).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
AFTER_S = 10.0  # the error figure after the formation's first transient, as the study


def run(out: Path, *sets: str) -> dict:
    args = [sys.executable, "-m", "sumo_formation", "run", str(PAPER), "--out", str(out),
            "--overwrite"]
    for s in sets:
        args += ["--set", s]
    t0 = time.perf_counter()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    doc = json.loads((out / "summary.json").read_text())
    veh = pd.read_csv(out / "vehicles.csv")
    late = veh[veh.time_s >= AFTER_S]
    err = np.hypot(late.err_x_m, late.err_y_m)
    trig = pd.read_csv(out / "triggers.csv")
    ch = doc.get("channel")
    return {"wall_s": wall, "error_p95_m": float(np.percentile(err, 95)),
            "error_rms_m": float(np.sqrt(np.mean(err ** 2))),
            "min_gap_m": doc["metrics"]["min_footprint_gap_m"]["gap_m"],
            "collisions_own": doc["sumo"]["collisions"]["involving_formation"],
            "barrier_steps": doc["metrics"]["barrier_violations"]["steps"],
            "updates_per_s": float(trig[trig.axis == "both"].triggers.mean()) / 50.0,
            "channel": ch}


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    print("| broadcast | messages/s per follower | age mean [s] | age p95 [s] | error p95 [m] | error RMS [m] | min gap [m] | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    designs = [("every step (ideal)", []),
               ("10 Hz beacon", ['channel.broadcast.generation="periodic"']),
               ("ETSI CAM rules", ['channel.broadcast.generation="cam"'])]
    for name, sets in designs:
        r = run(out / name.split()[0].lower(), *sets)
        ch = r["channel"]
        rate = ch["broadcast"]["sent_per_s_per_vehicle"] if ch else 1000.0
        age = ch["broadcast"]["age_s"] if ch else {"mean": 0.0, "p95": 0.0}
        print(f"| {name} | {rate:.1f} | {age['mean']:.3f} | {age['p95']:.3f} | "
              f"{r['error_p95_m']:.3f} | {r['error_rms_m']:.3f} | {r['min_gap_m']:.2f} | "
              f"{r['wall_s']:.1f} |")
    print()
    print("| real delay D [s] | compensation assumes [s] | input latency [s] | error p95 [m] | error RMS [m] | min gap [m] | collisions (own) | barrier steps | inputs/s per vehicle |")
    print("|---|---|---|---|---|---|---|---|---|")
    for d in (0.1, 0.2, 0.3, 0.5):
        for assumed in sorted({d, 0.1, 0.0}, reverse=True):
            if assumed > d:
                continue
            lat = round(d - assumed, 9)
            sets = [f"plant.tau_s={assumed}"]
            if lat > 0:
                sets.append(f"channel.input.latency_s={lat}")
            r = run(out / f"d{d}-a{assumed}", *sets)
            print(f"| {d:g} | {assumed:g} | {lat:g} | {r['error_p95_m']:.3f} | "
                  f"{r['error_rms_m']:.3f} | {r['min_gap_m']:.2f} | {r['collisions_own']} | "
                  f"{r['barrier_steps']} | {r['updates_per_s']:.1f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
