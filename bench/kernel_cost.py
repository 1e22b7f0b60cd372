"""The kernel alone: its cost per vehicle and control step [ns].

``kernel_cost(copies, seconds)`` runs ``scenarios/paper-standalone.toml`` with
``fleet.copies`` formations of 4 (the scaling runs' 1000 vehicles at 250) through the
compiled kernel (``Simulation(backend="numba").advance``, in SUMO-sized blocks of 100
control steps, recording every second as the scaling runs do) and returns the best of
``repeats`` wall times per vehicle step. With ``recurrence`` the kernel's build that
evaluates the Gaussian nodes by their recurrence (bench/kernel_recurrence.py, 3 exps per
vehicle and axis instead of 11; not bit-equal to the NumPy path, a build for this
measurement only) is timed instead.

Run as a script it prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sumo_formation import load  # noqa: E402
from sumo_formation.simulation import Simulation  # noqa: E402

import kernel_recurrence  # noqa: E402 - bench/, the script's folder


def kernel_cost(copies: int = 250, seconds: float = 5.0, repeats: int = 3,
                recurrence: bool = False) -> dict:
    over = [f"fleet.copies={copies}", "fleet.shift_m=[-50.0, 0.0]",
            f"simulation.duration_s={seconds}", "simulation.record_interval_s=1.0",
            f"metrics.error_times_s=[{seconds}]"]
    sc = load(ROOT / "scenarios" / "paper-standalone.toml", over)
    best = float("inf")
    for _ in range(repeats + 1):  # the first: numba's cache loaded (or compiled)
        sim = Simulation(sc, backend="numba")
        if recurrence:
            sim._kernel.fn = kernel_recurrence.kernel_for(sc.trigger.rule,
                                                          sim._kernel.parallel)
        t = time.perf_counter()
        while sim.k < sim.n_steps:
            sim.advance(min(100, sim.n_steps - sim.k))
        best = min(best, time.perf_counter() - t)
    n = sim.n
    return {"copies": copies, "vehicles": n, "steps": sim.n_steps, "wall_s": best,
            "ns_per_vehicle_step": best / (n * sim.n_steps) * 1e9, "recurrence": recurrence,
            "triggers": int(sim.result.trigger_counts.sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--copies", type=int, default=250)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--recurrence", action="store_true")
    args = ap.parse_args(argv)
    print(json.dumps(kernel_cost(args.copies, args.seconds, recurrence=args.recurrence)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
