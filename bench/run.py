#!/usr/bin/env python
"""The benchmark: one entry point, every number from runs made in this invocation.

    python bench/run.py                 # every part (about 15 minutes)
    python bench/run.py --part 1 2      # some parts
    python bench/run.py --quick         # shorter scaling runs
    python bench/run.py --markdown bench/RESULTS.md   # also write the report

1. Standalone: scenarios/paper-standalone.toml (50 s at 1 ms) through the compiled
   kernel (``Simulation(backend="numba")``, recording and RunResult included) against the
   plain NumPy step loop of the same equations (bench/numpy_loop.py); the kernel's
   compile time reported apart (a fresh compile, and the first call of this process,
   which loads numba's cache).
2. Co-simulation overhead: scenarios/paper.toml (background traffic) through
   ``sumo.cosim.run_cosim`` against the same SUMO run with the four formation vehicles as
   ordinary SUMO vehicles (bench/plain_sumo.py): same network, demand, seed, step length,
   devices and outputs, the same post-processing. Runs alternate; the best of each is
   compared.
3. Scaling: 1, 10, 100 and 250 formations of 4 vehicles on a long road with background
   traffic (bench/scaling.py, one child process per run so that each peak memory is its
   own): wall time per simulated second, per controlled vehicle, peak memory; and the
   1000-vehicle run at two durations, with the resident memory sampled over the run
   (the 1000-vehicle runs are the better of two each); before them the kernel alone on
   the same 1000 vehicles (bench/kernel_cost.py), ns per vehicle and control step, with
   one exp per Gaussian node (the kernel) and with the nodes' recurrence (3 exps,
   bench/kernel_recurrence.py, a build for the measurement only), interleaved.
4. The whole command as a user times it: ``sumo-formation run scenarios/paper.toml``
   (process start to exit) against plain ``sumo -c <run folder>/sumo/run.sumocfg``
   replaying the same run's traffic, pair by pair (A B A B ...), the median of the
   pairs' ratios; the child's imports (``python -X importtime``) apart.
5. A study: scenarios/study-switch-impact.toml (90 cases; ``--study-set`` shortens
   them) swept with the case workers on 2 and on 1 worker, and with a fresh process per
   case on 2 (the runner's executor for platforms without ``os.fork``,
   ``study.runner._run_fresh``, put in place of the case workers' for that sweep), one
   after the other.
6. The motorway hour with formations in the demand (scenarios/motorway-penetration.toml,
   an hour after a 300 s warm-up): ``sumo-formation run`` (whole process) against the same
   command with ``formations.control="none"``, one pair (A then B: about 20 minutes);
   where A's time goes from its summary.json.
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
from unittest import mock

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

from numpy_loop import run_numpy_loop  # noqa: E402
from plain_sumo import run_plain_sumo  # noqa: E402

from sumo_formation import kernel, load  # noqa: E402
from sumo_formation.study import load_study, runner as study_runner  # noqa: E402
from sumo_formation.study import sweep as study_sweep  # noqa: E402
from sumo_formation.sumo.cosim import run_cosim  # noqa: E402
from sumo_formation.simulation import Simulation  # noqa: E402

STANDALONE = ROOT / "scenarios" / "paper-standalone.toml"
STUDY = ROOT / "scenarios" / "study-switch-impact.toml"
#: The motorway hour with formations in the demand (the "formations as traffic" issue);
#: part 6 runs once it exists.
MOTORWAY = ROOT / "scenarios" / "motorway-penetration.toml"
COSIM = ROOT / "scenarios" / "paper.toml"
LINES: list[str] = []


def say(text: str = "") -> None:
    print(text, flush=True)
    LINES.append(text)


def table(header: list[str], rows: list[list]) -> None:
    cells = [header] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    fmt = lambda r: "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    say(fmt(cells[0]))
    say("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in cells[1:]:
        say(fmt(r))


# -- 1 ------------------------------------------------------------------------------------

def part_standalone(repeats: int = 5) -> dict:
    say("## 1. Standalone: the paper's scenario, compiled kernel vs NumPy step loop")
    say()
    sc = load(STANDALONE)
    t = time.perf_counter()
    first = Simulation(sc, backend="numba").run()
    first_call = time.perf_counter() - t
    compile_s = kernel.compile_seconds()
    kernel_runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        res = Simulation(sc, backend="numba").run()
        kernel_runs.append(time.perf_counter() - t)
    t = time.perf_counter()
    base = run_numpy_loop(sc)
    numpy_loop = time.perf_counter() - t
    t = time.perf_counter()
    ref = Simulation(sc, backend="numpy").run()
    numpy_sim = time.perf_counter() - t
    best = min(kernel_runs)
    same_triggers = bool((res.trigger_counts == base["trigger_counts"]).all()
                         and (res.trigger_counts == ref.trigger_counts).all())
    dx = float(np.nanmax(np.abs(res.x[:-1] - base["x"][:-1])))
    dx_ref = float(np.nanmax(np.abs(res.x - ref.x)))
    table(["run (50 s simulated, 1 ms steps, 4 vehicles)", "wall [s]", "vs kernel"], [
        ["NumPy step loop (bench/numpy_loop.py), the baseline", f"{numpy_loop:.3f}",
         f"{numpy_loop / best:.0f}x"],
        ["Simulation(backend='numpy'), the package's reference path", f"{numpy_sim:.3f}",
         f"{numpy_sim / best:.0f}x"],
        [f"Simulation(backend='numba'), best of {repeats}", f"{best:.4f}", "1x"],
        ["  first call in this process (loads numba's cache)", f"{first_call:.3f}", ""],
        ["  compile from scratch (apart, cache untouched)", f"{compile_s:.2f}", ""],
    ])
    say()
    say(f"Speed-up over the NumPy step loop: **{numpy_loop / best:.0f}x** "
        f"(required: at least 50x). Same trigger counts in all three: {same_triggers} "
        f"({int(res.trigger_counts.sum())} triggers); largest position difference kernel vs "
        f"reference path {dx_ref:.1e} m, vs the baseline loop {dx:.1e} m "
        f"(NumPy's exp/tanh loops in the kernel: {kernel.NP_LOOPS}, einsum order: "
        f"{kernel.EINSUM_PAIRS}).")
    say()
    return {"numpy_loop_s": numpy_loop, "numpy_sim_s": numpy_sim, "kernel_s": best,
            "kernel_runs_s": kernel_runs, "first_call_s": first_call, "compile_s": compile_s,
            "speedup": numpy_loop / best, "same_triggers": same_triggers,
            "max_dx_m": dx_ref}


# -- 2 ------------------------------------------------------------------------------------

def part_cosim(repeats: int = 7, overrides=()) -> dict:
    sc = load(COSIM, list(overrides))
    label = "scenarios/paper.toml" + (" " + " ".join(overrides) if overrides else "")
    say(f"## 2. Co-simulation overhead: {label} vs the same SUMO run without the controller")
    say()
    with tempfile.TemporaryDirectory() as tmp:
        run_cosim(sc, Path(tmp) / "warm")  # imports, caches
        plain, cosim, plain_parts, cosim_parts = [], [], [], []
        for r in range(repeats):
            p = run_plain_sumo(sc, Path(tmp) / f"plain{r}")
            plain.append(p["wall_s"])
            plain_parts.append(p)
            t = time.perf_counter()
            res = run_cosim(sc, Path(tmp) / f"cosim{r}")
            cosim.append(time.perf_counter() - t)
            cosim_parts.append(dict(res.timing, wall_s=cosim[-1]))
    ratio = min(cosim) / min(plain)
    sup = sc.supervisor is not None and sc.supervisor.enabled
    table(["run (120 s warm-up + 50 s, 0.1 s SUMO steps, 1600 veh/h)", "best [s]",
           "all runs [s]"], [
        ["plain SUMO: the 4 vehicles as SUMO vehicles (Krauss)", f"{min(plain):.3f}",
         " ".join(f"{x:.2f}" for x in plain)],
        [f"co-simulation: run_cosim (controller at 1 ms, spacing measured, supervisor "
         f"{'on' if sup else 'off'})", f"{min(cosim):.3f}", " ".join(f"{x:.2f}" for x in cosim)],
    ])
    say()
    say(f"Co-simulation / plain SUMO: **{ratio:.2f}x** best of {repeats} (required: at most "
        f"1.15x with the supervisor on; medians "
        f"{statistics.median(cosim) / statistics.median(plain):.2f}x).")
    say()
    bp = plain_parts[plain.index(min(plain))]
    bc = cosim_parts[cosim.index(min(cosim))]
    sumo_c = bc["formation_steps_s"] - bc["listener_s"]
    table(["where the time of the best runs goes [s]", "plain SUMO", "co-simulation"], [
        ["inputs, SUMO start, 120 s warm-up, insertion",
         f"{bp['wall_s'] - bp['steps_s'] - bp['parse_s']:.3f}", f"{bc['warmup_s']:.3f}"],
        ["SUMO's own steps over the 50 s", f"{bp['steps_s']:.3f}", f"{sumo_c:.3f}"],
        ["the listener: observe, spacing, supervisor, controller, moveToXY", "",
         f"{bc['listener_s']:.3f}"],
        ["outputs parsed", f"{bp['parse_s']:.3f}",
         f"{bc['wall_s'] - bc['warmup_s'] - bc['formation_steps_s']:.3f}"],
    ])
    say()
    say("SUMO's own steps differ for two reasons: a moveToXY vehicle is taken off and put "
        "back on its lane every step, and the traffic is not the same one (the formation "
        "drives the paper's trajectory, 1-4 m/s after 22 s, and the traffic behind it "
        "queues and changes lanes; the twin's vehicles drive at their own speed).")
    say()
    return {"plain_s": plain, "cosim_s": cosim, "ratio": ratio,
            "median_ratio": statistics.median(cosim) / statistics.median(plain),
            "overrides": list(overrides),
            "plain_parts": plain_parts, "cosim_parts": cosim_parts}


# -- 3 ------------------------------------------------------------------------------------

def scaling_run(copies: int, duration: float, record: float, extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(HERE / "scaling.py"), "--copies", str(copies),
               "--duration", str(duration), "--work", tmp, "--record", str(record), *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3000,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
        if proc.returncode != 0:
            raise RuntimeError(f"scaling run failed: {' '.join(cmd)}\n{proc.stderr[-3000:]}")
        return json.loads(proc.stdout.strip().splitlines()[-1])


def kernel_cost_run(recurrence: bool) -> dict:
    cmd = [sys.executable, str(HERE / "kernel_cost.py"), *(["--recurrence"] if recurrence else [])]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    if proc.returncode != 0:
        raise RuntimeError(f"kernel cost run failed: {' '.join(cmd)}\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def part_kernel_cost(repeats: int = 3) -> dict:
    say("## 3a. The kernel alone: 1000 vehicles, cost per vehicle and control step")
    say()
    runs = {False: [], True: []}
    for _ in range(repeats):  # interleaved: the kernel, the recurrence's build, ...
        for rec in (False, True):
            runs[rec].append(kernel_cost_run(rec))
    best = {d: min(r["ns_per_vehicle_step"] for r in runs[d]) for d in runs}
    table(["kernel (scenarios/paper-standalone.toml, fleet.copies = 250, 5 s at 1 ms, "
           "blocks of 100 steps, record every 1 s)", "ns per vehicle step, best",
           "all runs"], [
        ["the kernel: one exp per Gaussian node (11 a vehicle-axis-step, NumPy's SIMD "
         "loop; bit-equal to the NumPy path)",
         f"{best[False]:.1f}", " ".join(f"{r['ns_per_vehicle_step']:.1f}" for r in runs[False])],
        ["the nodes' recurrence (3 exps a vehicle-axis-step; a build for this "
         "measurement only)",
         f"{best[True]:.1f}", " ".join(f"{r['ns_per_vehicle_step']:.1f}" for r in runs[True])],
    ])
    say()
    say(f"Recurrence / one exp per node: **{best[True] / best[False]:.2f}x** the time per "
        f"vehicle step (each the best of {repeats}, runs interleaved, one process each): "
        f"the lever does not pay, the kernel keeps one exp per node.")
    say()
    return {"direct_exp": runs[False], "recurrence": runs[True], "best_ns": {
        "direct_exp": best[False], "recurrence": best[True]}}


def part_scaling(duration: float, long_duration: float, record: float) -> dict:
    sumo_set = ["--no-ssm", "--set", "sumo.lateral_resolution_m=0"]
    say("## 3. Scaling: formations of 4 vehicles on a long road with background traffic")
    say()
    say(f"scenarios/paper.toml with fleet.copies formations 50 m apart on a straight "
        f"four-lane road built for the run, 1600 veh/h background traffic warmed up until "
        f"it reaches the first formation, the leader at 10 m/s, control at 1 ms, the "
        f"record streamed to disk every {record:g} s. SUMO's share is kept to what the "
        f"coupling needs: no sublane model (lateral_resolution_m = 0), no SSM device on "
        f"the formation vehicles, spacing measurement and supervisor off; fcd.xml, "
        f"tripinfo, E1 detectors, edge data and collision detection stay on. Wall time "
        f"counts the formation's part of the run (SUMO steps with the listener).")
    say()
    rows, runs = [], []
    rtf_250 = []
    for copies in (1, 10, 100, 250):
        r = scaling_run(copies, duration, record, sumo_set)
        if copies == 250:  # the headline configuration: the better of two runs
            again = scaling_run(copies, duration, record, sumo_set)
            rtf_250 = [r["real_time_factor"], again["real_time_factor"]]
            r = max(r, again, key=lambda x: x["real_time_factor"])
        runs.append(r)
        rows.append([copies, r["vehicles"], r["background_at_start"], f"{r['duration_s']:g}",
                     f"{r['run_wall_s']:.2f}", f"{r['listener_wall_s']:.2f}",
                     f"{r['wall_per_sim_s'] * 1e3:.1f}",
                     f"{r['ms_per_vehicle_sim_s'] * 1e3:.0f}",
                     f"{r['real_time_factor']:.1f}x", f"{r['peak_rss_mb']:.0f}"])
    fine = scaling_run(250, duration, 0.1, sumo_set)  # the record interval's cost
    rows.append(["250, record every 0.1 s", fine["vehicles"], fine["background_at_start"],
                 f"{fine['duration_s']:g}", f"{fine['run_wall_s']:.2f}",
                 f"{fine['listener_wall_s']:.2f}", f"{fine['wall_per_sim_s'] * 1e3:.1f}",
                 f"{fine['ms_per_vehicle_sim_s'] * 1e3:.0f}",
                 f"{fine['real_time_factor']:.1f}x", f"{fine['peak_rss_mb']:.0f}"])
    twin = scaling_run(250, duration, record, sumo_set + ["--plain"])
    rows.append(["250, plain SUMO twin", twin["vehicles"], twin["background_at_start"],
                 f"{twin['duration_s']:g}", f"{twin['run_wall_s']:.2f}", "",
                 f"{twin['wall_per_sim_s'] * 1e3:.1f}",
                 f"{twin['ms_per_vehicle_sim_s'] * 1e3:.0f}",
                 f"{twin['real_time_factor']:.1f}x", f"{twin['peak_rss_mb']:.0f}"])
    # SUMO's fcd.xml of 1000+ vehicles every 0.1 s is most of the twin's cost: the same
    # pair with fcd.xml once a second (sumo.fcd_period_s = 1, as the motorway hour has it)
    fcd1 = ["--set", "sumo.fcd_period_s=1"]
    slow_fcd = {"cosim": scaling_run(250, duration, record, sumo_set + fcd1),
                "twin": scaling_run(250, duration, record, sumo_set + fcd1 + ["--plain"])}
    for label, r in (("250, fcd.xml once a second", slow_fcd["cosim"]),
                     ("250, plain SUMO twin, fcd.xml once a second", slow_fcd["twin"])):
        rows.append([label, r["vehicles"], r["background_at_start"], f"{r['duration_s']:g}",
                     f"{r['run_wall_s']:.2f}",
                     "" if r["plain"] else f"{r['listener_wall_s']:.2f}",
                     f"{r['wall_per_sim_s'] * 1e3:.1f}",
                     f"{r['ms_per_vehicle_sim_s'] * 1e3:.0f}",
                     f"{r['real_time_factor']:.1f}x", f"{r['peak_rss_mb']:.0f}"])
    table(["formations", "controlled vehicles", "background at start", "simulated [s]",
           "wall [s]", "of it in the listener [s]", "wall per simulated s [ms]", "per vehicle and simulated s [us]",
           "faster than real time", "peak RSS [MB]"], rows)
    say()
    say("The plain SUMO twin: the same 1000 vehicles inserted as ordinary SUMO vehicles "
        "(Krauss), no controller, no moveToXY: SUMO's own cost of the same traffic. The "
        "250-formation row is the better of two runs (" +
        ", ".join(f"{x:.1f}x" for x in rtf_250) + "). The last two rows: the same pair "
        "with SUMO writing fcd.xml once a second instead of every 0.1 s step "
        "(`sumo.fcd_period_s = 1`; every other output as above): "
        f"the twin {slow_fcd['twin']['real_time_factor']:.1f}x instead of "
        f"{twin['real_time_factor']:.1f}x, the co-simulation "
        f"{slow_fcd['cosim']['real_time_factor']:.1f}x.")
    say()
    bigs = [scaling_run(250, long_duration, record, sumo_set) for _ in range(2)]
    big = max(bigs, key=lambda x: x["real_time_factor"])
    say(f"Memory as the simulated time grows (1000 vehicles, resident set size sampled "
        f"every simulated second):")
    say()
    mrows = []
    for r in (runs[-1], big):
        s = r["rss_samples"]
        q = s[len(s) // 4]
        mrows.append([f"{r['duration_s']:g}", f"{s[0][1]:.0f}", f"{q[1]:.0f}",
                      f"{s[-1][1]:.0f}", f"{max(x[1] for x in s):.0f}",
                      f"{(s[-1][1] - q[1]) / (r['duration_s'] * 0.75) * 60:.2f}",
                      f"{q[3]} -> {s[-1][3]}", f"{r['real_time_factor']:.1f}x", r["rows"]])
    table(["simulated [s]", "RSS at start [MB]", "at 1/4 [MB]", "at end [MB]", "max [MB]",
           "growth after 1/4 [MB per simulated min]", "vehicles in SUMO, 1/4 -> end",
           "faster than real time", "vehicles.csv rows"], mrows)
    say()
    say("The controller's record is streamed (memory bounded by one chunk); what RSS still "
        "gains follows the vehicles SUMO holds (the background traffic queueing behind the "
        "formations grows over the run).")
    say()
    both = ", ".join(f"{b['real_time_factor']:.1f}x" for b in bigs)
    say(f"1000 controlled vehicles at 1 ms: **{big['real_time_factor']:.1f}x** faster than "
        f"real time over {big['duration_s']:g} s, the better of two runs ({both}; required: "
        f"at least 10x), memory {mrows[1][5]} MB per simulated minute after the first quarter; "
        f"the plain SUMO twin of the same vehicles {twin['real_time_factor']:.1f}x.")
    say()
    say(f"The coupling's cost at 1000 vehicles: the co-simulation takes "
        f"{runs[-1]['run_wall_s'] / twin['run_wall_s']:.2f}x the plain SUMO twin's wall time "
        f"over {duration:g} s ({runs[-1]['listener_wall_s']:.2f} s of {runs[-1]['run_wall_s']:.2f} s "
        f"in the listener); recording every 0.1 s instead of every {record:g} s costs "
        f"{fine['run_wall_s'] / runs[-1]['run_wall_s']:.2f}x.")
    say()
    return {"runs": runs, "long": big, "long_runs": bigs, "rtf_250": rtf_250,
            "plain_twin": twin, "record_0_1": fine, "fcd_once_a_second": slow_fcd}


# -- 4 ------------------------------------------------------------------------------------

def _timed(cmd: list[str], env=None, timeout: float = 600) -> float:
    t = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          env=env, timeout=timeout)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr[-2000:]}")
    return wall


def part_command(pairs: int = 5) -> dict:
    say("## 4. The whole command: `sumo-formation run scenarios/paper.toml` vs plain "
        "`sumo -c` replaying its traffic")
    say()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    exe = str(Path(sys.executable).with_name("sumo-formation"))
    if not Path(exe).exists():
        exe = None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        run_cmd = ([exe] if exe else [sys.executable, "-m", "sumo_formation"]) + [
            "run", str(COSIM), "--out", str(out), "--overwrite", "--quiet"]
        _timed(run_cmd, env)  # warm: numba's cache, the OS's file cache
        replay = Path(tmp) / "replay"
        import shutil

        shutil.copytree(out / "sumo", replay / "sumo")  # the same depth: its relative paths hold
        sumo_cmd = ["sumo", "-c", str(replay / "sumo" / "run.sumocfg")]
        _timed(sumo_cmd)
        runs, plain, timing = [], [], []
        for _ in range(pairs):
            runs.append(_timed(run_cmd, env))
            timing.append(json.loads((out / "summary.json").read_text())["timing"])
            plain.append(_timed(sumo_cmd))
        ratios = [a / b for a, b in zip(runs, plain)]
        imp = subprocess.run([sys.executable, "-X", "importtime", "-c",
                              "import sumo_formation.cli, sumo_formation.sumo.cosim, "
                              "sumo_formation.kernel, libsumo"],
                             capture_output=True, text=True, env=env)
    tops = {}
    for line in imp.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[2].startswith(" ") and not parts[2].startswith("  "):
            try:
                tops[parts[2].strip()] = int(parts[1]) / 1e6
            except ValueError:
                pass
    big = sorted(tops.items(), key=lambda kv: -kv[1])[:6]
    table(["process, start to exit", "median [s]", "all runs [s]"], [
        ["plain SUMO: sumo -c <run>/sumo/run.sumocfg (the same traffic)",
         f"{statistics.median(plain):.3f}", " ".join(f"{x:.2f}" for x in plain)],
        ["sumo-formation run scenarios/paper.toml --quiet", f"{statistics.median(runs):.3f}",
         " ".join(f"{x:.2f}" for x in runs)],
    ])
    say()
    say(f"Whole command / plain SUMO: **{statistics.median(ratios):.2f}x** (median of {pairs} "
        f"pairs run A B A B ...; pairs {' '.join(f'{r:.2f}' for r in ratios)}; required: at "
        f"most 1.5x). The largest imports of a co-simulation (`python -X importtime`, "
        f"cumulative): " + ", ".join(f"{k} {v:.2f} s" for k, v in big) + ".")
    say()
    return {"run_s": runs, "plain_s": plain, "ratios": ratios,
            "median_ratio": statistics.median(ratios), "imports_s": dict(big),
            "timing": timing}


# -- 5 ------------------------------------------------------------------------------------

def part_study(overrides: list[str]) -> dict:
    label = " ".join(f"--set {o}" for o in overrides)
    say(f"## 5. A study: scenarios/study-switch-impact.toml {label}")
    say()
    study = load_study(STUDY, list(overrides))
    n = len(study.cases())
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, workers, fresh in (("case workers, 2", 2, False), ("case workers, 1", 1, False),
                                     ("a fresh process per case, 2", 2, True)):
            # the fresh processes: the executor the runner uses without os.fork
            executor = study_runner._run_fresh if fresh else study_runner._run_local
            t = time.perf_counter()
            with mock.patch.object(study_runner, "_run_local", executor):
                res = study_sweep(study, Path(tmp) / f"w{workers}{'f' if fresh else ''}",
                                  workers=workers, plots=False)
            wall = time.perf_counter() - t
            runs.append({"name": name, "workers": workers, "fresh": fresh, "wall_s": wall,
                         "finished": res.finished, "failed": res.failed})
        cases = [(Path(tmp) / d / "cases.csv").read_bytes() for d in ("w2", "w1", "w2f")]
    same = cases[0] == cases[1] == cases[2]
    table([f"sweep of the {n} cases (plots off)", "wall [s]", "finished", "failed"],
          [[r["name"], f"{r['wall_s']:.1f}", r["finished"], r["failed"]] for r in runs])
    say()
    w2, w1, fresh2 = (r["wall_s"] for r in runs)
    say(f"2 case workers / 1: **{w1 / w2:.2f}x** faster (required: at least 1.9x); with the "
        f"case workers / a fresh process per case, both on 2: **{w2 / fresh2:.2f}x** the wall "
        f"time (required: at most 0.8x). cases.csv byte-identical in all three: {same}.")
    say()
    return {"runs": runs, "speedup_2_vs_1": w1 / w2, "vs_fresh": w2 / fresh2,
            "cases_csv_identical": same, "overrides": list(overrides), "cases": n}


# -- 6 ------------------------------------------------------------------------------------

def part_motorway(pairs: int = 1, overrides: list[str] = ()) -> dict | None:
    """The motorway hour with formations in the demand: ``sumo-formation run
    scenarios/motorway-penetration.toml`` (A) against the same command with
    ``--set formations.control="none"`` (B: the same demand, the formations' share of it
    as ordinary SUMO vehicles in the background flows), whole processes, A B A B ...;
    where A's time goes from its summary.json (``timing``)."""
    say("## 6. The motorway hour with formations in the demand")
    say()
    if not MOTORWAY.exists():
        say(f"Skipped: {MOTORWAY.relative_to(ROOT)} does not exist.")
        say()
        return None
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    base = [sys.executable, "-m", "sumo_formation", "run", str(MOTORWAY), "--overwrite",
            "--quiet", *(a for kv in overrides for a in ("--set", kv))]
    if overrides:
        say("With " + ", ".join(f"`{kv}`" for kv in overrides) + " (not the whole hour).")
        say()
    rows, timing = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(pairs):
            a_out, b_out = Path(tmp) / f"a{k}", Path(tmp) / f"b{k}"
            a = _timed(base + ["--out", str(a_out)], env, timeout=7200)
            b = _timed(base + ["--out", str(b_out), "--set", 'formations.control="none"'],
                       env, timeout=7200)
            sa = json.loads((a_out / "summary.json").read_text())
            sb = json.loads((b_out / "summary.json").read_text())
            rows.append((a, b, sa, sb))
    ratios = [a / b for a, b, _, _ in rows]
    a, b, sa, sb = rows[-1]
    sim = float(sa["simulated_time_s"]) + float(sa["scenario"]["sumo"]["warmup_s"])
    ta, tb = sa["timing"], sb["timing"]
    table(["whole process, start to exit", "wall [s]", "faster than real time",
           "warm-up [s]", "SUMO steps with the formations [s]",
           "of it in the formations' Python [s]", "of it SUMO's own [s]"], [
        ["A: sumo-formation run scenarios/motorway-penetration.toml", f"{a:.1f}",
         f"{sim / a:.1f}x", f"{ta['warmup_s']:.1f}", f"{ta['formation_steps_s']:.1f}",
         f"{ta['formations_s']:.1f}", f"{ta['formation_steps_s'] - ta['formations_s']:.1f}"],
        ['B: the same, --set formations.control="none"', f"{b:.1f}", f"{sim / b:.1f}x",
         f"{tb['warmup_s']:.1f}", f"{tb['formation_steps_s']:.1f}",
         f"{tb['formations_s']:.1f}", f"{tb['formation_steps_s'] - tb['formations_s']:.1f}"],
    ])
    say()
    f = sa["formations"]
    say(f"A / B: **{statistics.median(ratios):.2f}x** ({len(rows)} pair(s): "
        f"{' '.join(f'{r:.2f}' for r in ratios)}; required: at most 1.5x). {sim:.0f} s of "
        f"SUMO per run (warm-up included). A: {f['due']} formations due, {f['entered']} "
        f"entered, {f['completed']} completed the route; SUMO's collisions "
        f"{sa['collisions']['total']} ({sa['collisions']['involving_formation']} with "
        "formation vehicles). B has no formation vehicles: its background flows carry their "
        "share, without the SSM device the formation vehicles carry in A (and without A's "
        "context subscriptions and moveToXY).")
    say()
    return {"a_s": [r[0] for r in rows], "b_s": [r[1] for r in rows], "ratios": ratios,
            "ratio": statistics.median(ratios), "a_timing": ta, "b_timing": tb,
            "simulated_s": sim}


def part_reach(out: dict) -> dict:
    """What this machine allows: each unmet target beside the figure the same run gives
    with the coupling's own work (the listener, the formations' Python) taken out, i.e.
    the ratio the command would reach if that work cost nothing. Computed from the parts
    above, no new runs."""
    rows, reach = [], {}
    med = statistics.median
    c = out.get("cosim")
    if c:  # the co-simulation with a listener that costs nothing
        sumo_only = [p["wall_s"] - p["listener_s"] for p in c["cosim_parts"]]
        r = med(sumo_only) / med(c["plain_s"])
        reach["cosim"] = {"measured_median": c["median_ratio"], "without_listener_median": r,
                          "without_listener_best": min(sumo_only) / min(c["plain_s"])}
        rows.append(["paper.toml co-simulation / plain SUMO (supervisor on)", "<= 1.15x",
                     f"{c['median_ratio']:.2f}x (best of 7: {c['ratio']:.2f}x)",
                     f"{r:.2f}x (best: {reach['cosim']['without_listener_best']:.2f}x)",
                     "the listener (its wall time, summary timing.listener_s)"])
    k, sc = out.get("kernel_cost"), out.get("scaling")
    if k and sc:  # 1000 vehicles: SUMO's share and the kernel, perfectly parallel
        ns = k["best_ns"]["direct_exp"]
        cores = os.cpu_count() or 1
        for key, label, co, tw in (
                ("vehicles_1000_fcd_step", "fcd.xml every step", sc["runs"][-1],
                 sc["plain_twin"]),
                ("vehicles_1000_fcd_1s", "fcd.xml once a second",
                 sc["fcd_once_a_second"]["cosim"], sc["fcd_once_a_second"]["twin"])):
            n, dt = co["vehicles"], 1e-3
            kern = ns * 1e-9 * n / dt  # the kernel's CPU per simulated second [s]
            sumo = min(tw["wall_per_sim_s"],
                       (co["run_wall_s"] - co["listener_wall_s"]) / co["duration_s"])
            wall = max(sumo, kern, (sumo + kern) / cores)
            reach[key] = {
                "measured": co["real_time_factor"], "bound": 1.0 / wall,
                "sumo_s_per_sim_s": sumo, "kernel_s_per_sim_s": kern, "cores": cores}
            rows.append([f"1000 vehicles at 1 ms, faster than real time (60 s, {label})", ">= 10x",
                         f"{co['real_time_factor']:.1f}x", f"{1.0 / wall:.1f}x",
                         f"everything but SUMO's share ({sumo * 1e3:.0f} ms per simulated s, "
                         f"the twin's or the co-simulation's own, the smaller) and the kernel "
                         f"({kern * 1e3:.0f} ms: {ns:.0f} ns x {n} vehicles x 1000 steps), "
                         f"the two spread over {cores} cores without loss"])
    cmd = out.get("command")
    if cmd and cmd.get("timing"):  # the whole command with a listener that costs nothing
        run_free = [w - t["listener_s"] for w, t in zip(cmd["run_s"], cmd["timing"])]
        sumo_part = [t["warmup_s"] + t["formation_steps_s"] - t["listener_s"]
                     for t in cmd["timing"]]
        r = med(run_free) / med(cmd["plain_s"])
        reach["command"] = {"measured": cmd["median_ratio"], "without_listener": r,
                            "sumo_part": med(sumo_part) / med(cmd["plain_s"])}
        rows.append(["whole `sumo-formation run` / `sumo -c` replay", "<= 1.5x",
                     f"{cmd['median_ratio']:.2f}x",
                     f"{r:.2f}x (the run's SUMO part alone: "
                     f"{reach['command']['sumo_part']:.2f}x)",
                     "the listener; the SUMO part: start, warm-up and steps "
                     "(timing.warmup_s + formation_steps_s - listener_s)"])
    m = out.get("motorway")
    if m:  # the hour with the formations' Python costing nothing
        r = (m["a_s"][-1] - m["a_timing"]["formations_s"]) / m["b_s"][-1]
        reach["motorway"] = {"measured": m["ratio"], "without_formations_python": r}
        rows.append(["motorway hour / formations.control=\"none\"", "<= 1.5x",
                     f"{m['ratio']:.2f}x", f"{r:.2f}x",
                     "the formations' Python (timing.formations_s)"])
    if not rows:
        return reach
    say("## What this machine allows")
    say()
    say("Each target against the ratio the same run gives with the coupling's own work taken "
        "out (as if it cost nothing): where that is already past the target, no work on the "
        "coupling meets it on this machine, only SUMO's share or a faster machine does. "
        "From the figures above; no new runs.")
    say()
    table(["target", "required", "measured", "with the part on the right at zero",
           "taken out"], rows)
    say()
    return reach


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", type=int, nargs="*", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--quick", action="store_true", help="shorter scaling runs")
    ap.add_argument("--record", type=float, default=1.0,
                    help="record interval of the scaling runs [s] (default 1)")
    ap.add_argument("--study-set", action="append", default=None,
                    help="override of the study's cases in part 5 (default: "
                    "simulation.duration_s=10)")
    ap.add_argument("--motorway-set", action="append", default=[],
                    help="override of both motorway runs in part 6 (e.g. "
                    "simulation.duration_s=300 for a short check; default: the hour)")
    ap.add_argument("--markdown", type=Path, help="also write the output to this file")
    args = ap.parse_args(argv)
    say("# sumo_formation benchmark")
    say()
    say(f"`{' '.join(['python', 'bench/run.py', *(argv if argv is not None else sys.argv[1:])])}`"
        f" on {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, numpy {np.__version__}, numba "
        f"{getattr(kernel.numba, '__version__', None)}; {time.strftime('%Y-%m-%d %H:%M')}")
    say()
    say(f"Load average at the start: {os.getloadavg()[0]:.2f} (other work on the machine "
        f"slows every run; the ratios compare runs made one after the other).")
    say()
    out = {}
    t0 = time.perf_counter()
    if 1 in args.part:
        out["standalone"] = part_standalone()
    if 2 in args.part:
        out["cosim"] = part_cosim()
        if load(COSIM).supervisor is not None:  # the paper's law alone, as well
            out["cosim_no_supervisor"] = part_cosim(overrides=["supervisor.enabled=false"])
    if 3 in args.part:
        out["kernel_cost"] = part_kernel_cost()
        out["scaling"] = part_scaling(20.0 if args.quick else 60.0,
                                      60.0 if args.quick else 240.0, args.record)
    if 4 in args.part:
        out["command"] = part_command()
    if 5 in args.part:
        out["study"] = part_study(args.study_set if args.study_set is not None
                                  else ["simulation.duration_s=10"])
    if 6 in args.part:
        out["motorway"] = part_motorway(overrides=args.motorway_set)
    out["reach"] = part_reach(out)
    say(f"(bench wall time {time.perf_counter() - t0:.0f} s; load average at the end "
        f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs)")
    if args.markdown:
        args.markdown.write_text("\n".join(LINES) + "\n")
        (args.markdown.with_suffix(".json")).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
