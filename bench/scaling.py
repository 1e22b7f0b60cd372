"""Scaling: many formations of 4 vehicles in SUMO on a long road with background traffic.

``run_formations(copies, duration_s, work)`` runs ``scenarios/paper.toml`` with
``fleet.copies = copies`` formations 50 m apart (``fleet.shift_m = [-50, 0]``) on a
straight four-lane road built for it (``longroad.py``), the background traffic of
paper.toml (1600 veh/h, warmed up until it has reached the first formation), and the
leader at a constant 10 m/s (the paper's leader stops after 60 s). The controller runs
at the paper's 1 ms; its record is streamed to disk (``Simulation(stream_to=...)``)
every ``record_s`` (decimated from 10 ms: at 10 ms the CSV formatting of 1000 vehicles
would cost more than the controller). The listener measures no spacing and runs no
supervisor (both are per-vehicle Python, and spacing rows grow with the run). Options
for SUMO's share: ``ssm=False`` drops the SSM device from the formation vehicles (it
keeps every encounter between the vehicles of a formation, and its memory grows with
the run), ``fcd=False`` drops fcd.xml, ``--set sumo.lateral_resolution_m=0`` the sublane
model.

Wall time is taken over the formation's part of the run only (SUMO steps with the
listener), the resident set size sampled every simulated second.

Run as a script it prints one JSON line (used by bench/run.py, one child process per
configuration so that each peak memory is the run's own).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from longroad import build_long_road  # noqa: E402

from sumo_formation import load  # noqa: E402
from sumo_formation.sumo.cosim import sumo_options, write_inputs  # noqa: E402
from sumo_formation.sumo.formations.placed import PlacedFormation  # noqa: E402
from sumo_formation.sumo.formations.runtime import FormationListener  # noqa: E402
from sumo_formation.sumo.session import SumoSession, stderr_to_file  # noqa: E402

SHIFT_M = 50.0
LEADER_MPS = 10.0


def rss_mb() -> tuple[float, float]:
    """Current and peak resident set size of this process [MB] (/proc/self/status)."""
    cur = peak = float("nan")
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                cur = int(line.split()[1]) / 1024
            elif line.startswith("VmHWM:"):
                peak = int(line.split()[1]) / 1024
    return cur, peak


def scenario(copies: int, duration_s: float, net: Path, extra=(), record_s: float = 0.1):
    start_m = 500.0 + SHIFT_M * (copies - 1)
    warmup = max(120.0, round((start_m + 200.0) / 25.0, 1))
    over = [
        f"fleet.copies={copies}", f"fleet.shift_m=[{-SHIFT_M}, 0.0]",
        f'road.network="{net}"', f"road.start_m={start_m}",
        f"sumo.warmup_s={warmup}", f"simulation.duration_s={duration_s}",
        f"simulation.record_interval_s={record_s}", f"metrics.error_times_s=[{duration_s}]",
        f"leader.segments=[{{t_start_s = 0.0, x_m = [35.0, {LEADER_MPS}], y_m = [0.0]}}]",
        "supervisor.enabled=false", *extra,
    ]
    return load(ROOT / "scenarios" / "paper.toml", over)


def run_formations(copies: int, duration_s: float, work: str | Path, *, extra=(),
                   ssm: bool = True, fcd: bool = True, record_s: float = 0.1,
                   plain: bool = False) -> dict:
    work = Path(work)
    _warm(work / "warm")
    start_m = 500.0 + SHIFT_M * (copies - 1)
    net = build_long_road(start_m + 35.0 + LEADER_MPS * duration_s + 1000.0, work / "net")
    sc = scenario(copies, duration_s, net, extra, record_s)
    sumo_dir = work / "sumo"
    sumo_dir.mkdir(parents=True, exist_ok=True)
    routes, adds, _ = write_inputs(sc, sumo_dir)
    if not ssm:  # no SSM device on the formation vehicles
        text = routes.read_text()
        routes.write_text(text.replace('<param key="has.ssm.device" value="true"/>', ""))
    options = sumo_options(sc)
    if not fcd:
        options = dataclasses.replace(options, fcd_output=False)
    n_warm = int(round(sc.sumo.warmup_s / sc.sumo.step_length_s))
    n_run = int(round(sc.duration_s / sc.sumo.step_length_s)) + 1
    per_s = int(round(1.0 / sc.sumo.step_length_s))
    samples = []
    t_warm = time.perf_counter()
    with stderr_to_file(sumo_dir / "console.log"), SumoSession(
            sc.road.network, [routes], [adds], options, sumo_dir) as sess:
        for _ in range(n_warm):
            sess.step()
        t_attach = time.perf_counter()
        listener = FormationListener(sc, sess.conn, measure=False,
                                     stream_to=work / "controller")
        if plain:  # the twin: the same vehicles as ordinary SUMO vehicles, no controller
            _insert_plain(listener.source, sc)
            background = len(sess.conn.vehicle.getIDList())  # the twin enters next step
        else:
            listener.attach()
            sess.conn.addStepListener(listener)
            background = len(sess.conn.vehicle.getIDList()) - listener.sim.n
        t0 = time.perf_counter()
        for k in range(n_run):
            sess.step()
            if k % per_s == 0:
                samples.append((round(k * sc.sumo.step_length_s, 3), *rss_mb(),
                                sess.conn.vehicle.getIDCount()))
        t1 = time.perf_counter()
        vehicles_end = len(sess.conn.vehicle.getIDList())
    result = listener.sim.result
    if not plain:
        result.write()
    t2 = time.perf_counter()
    n = listener.sim.n
    sim_s = sc.duration_s
    return {
        "copies": copies, "vehicles": n, "duration_s": sim_s,
        "background_at_start": background, "vehicles_at_end": vehicles_end,
        "warmup_wall_s": t_attach - t_warm, "attach_wall_s": t0 - t_attach,
        "run_wall_s": t1 - t0, "write_wall_s": t2 - t1,
        "wall_per_sim_s": (t1 - t0) / sim_s,
        "us_per_vehicle_step": (t1 - t0) / sim_s / n * 1e6 * sc.dt_s,
        "ms_per_vehicle_sim_s": (t1 - t0) / sim_s / n * 1e3,
        "real_time_factor": sim_s / (t1 - t0),
        "rss_samples": samples, "peak_rss_mb": rss_mb()[1],
        "rss_run_max_mb": max(s[1] for s in samples),
        "plain": plain,
        "triggers": int(result.trigger_counts.sum()), "rows": result.samples.rows_written,
        "record_interval_s": sc.record_interval_s, "ssm": ssm, "fcd": fcd,
        "lateral_resolution_m": sc.sumo.lateral_resolution_m,
        "kernel_parallel": listener.sim._kernel.parallel if listener.sim._kernel else None,
        "listener_wall_s": listener.wall_s,  # in the listener's step (the rest: SUMO's)
        "status": "plain SUMO" if plain else listener.sim.status,
    }


def _warm(work: Path) -> None:
    """Load (or compile) the numba functions before anything is timed: the kernel and
    the streamed record's helpers, on a 0.1 s standalone run."""
    from sumo_formation.simulation import Simulation

    sc = load(ROOT / "scenarios" / "paper-standalone.toml",
              ["simulation.duration_s=0.1", "fleet.copies=2"])
    Simulation(sc, backend="numba", stream_to=work).run().write()


def _insert_plain(twin: PlacedFormation, sc) -> None:
    """Clear as the listener would and add its vehicles as ordinary SUMO vehicles."""
    from plain_sumo import add_plain_vehicles

    if twin.insertion.policy == "clear":
        twin.actuator.clear(twin.to_clear())
    add_plain_vehicles(twin)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--copies", type=int, required=True)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--work", required=True)
    ap.add_argument("--set", action="append", default=[], help="extra scenario overrides")
    ap.add_argument("--no-ssm", action="store_true", help="no SSM device on the formation")
    ap.add_argument("--no-fcd", action="store_true", help="no fcd.xml")
    ap.add_argument("--record", type=float, default=0.1, help="record interval [s]")
    ap.add_argument("--plain", action="store_true",
                    help="the twin run: the vehicles as ordinary SUMO vehicles, no controller")
    args = ap.parse_args(argv)
    out = run_formations(args.copies, args.duration, args.work, extra=args.set,
                         ssm=not args.no_ssm, fcd=not args.no_fcd, record_s=args.record,
                         plain=args.plain)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
