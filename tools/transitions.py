"""The paper's formation switch as a step and as smooth transitions, measured.

    python tools/transitions.py [--scenario paper-standalone.toml] [--transitions 2 4 6]
                                [--merge 6 10] [--keep DIR] [--write docs/transitions.md]

Runs the bundled scenario (``sumo-formation run``, one output folder per row, in a
temporary folder unless ``--keep``): as it is (the paper's step), with
``--set formation.1.transition_s=<T>`` for every ``--transitions`` T, and, for the initial
merge, with a first phase that holds the vehicles at their start slots and the
scenario's first offsets reached from MERGE_START_S over every ``--merge`` T. Measured
from the files a run writes, per row:

- the peak lateral speed |vy| of AV2 (vehicles.csv ``vy_mps``) and its peak heading angle
  |atan2(vy, vx)|, in the row's window (from the switch on; before it for the merge) and
  over the whole run;
- the RMS jerk of the applied input (vehicles.csv ``a_x_mps2``, ``a_y_mps2``: the finite
  difference of consecutive samples over the sample interval, the norm of both axes),
  over every vehicle and sample after 10 s;
- the trigger Rate per vehicle (triggers.csv, axis ``both``, ``rate_10ms_pct``: the
  paper's 10 ms basis);
- the largest position error over the vehicles at the error times (summary.json
  ``metrics.position_error_norm_m``), the largest error in the window, and the phase's
  settling time (the last vehicle and axis into ``metrics.settle_band_m``, from the
  phase's t_s).

Prints two Markdown tables; with ``--write`` it replaces the generated block of the file.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the package of this checkout

from sumo_formation.cli.bundled import bundled_scenario  # noqa: E402

BEGIN, END = "<!-- transitions:begin -->", "<!-- transitions:end -->"
JERK_AFTER_S = 10.0
JERK_SAMPLE = "10 ms"
VEHICLE = "AV2"
#: Where the merge recipe's phase with the paper's first offsets starts [s]
MERGE_START_S = 0.001


def run(scenario: Path, overrides: list[str], out: Path) -> Path:
    import os

    cmd = [sys.executable, "-m", "sumo_formation", "run", str(scenario), "--out", str(out),
           "--quiet"]
    for item in overrides:
        cmd += ["--set", item]
    proc = subprocess.run(cmd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return out


def measure(folder: Path, window: tuple[float, float], settle_phase: int) -> dict:
    """The row's figures from a run folder; peaks within ``window`` [s] and over the run."""
    summary = json.loads((folder / "summary.json").read_text())
    veh = pd.read_csv(folder / "vehicles.csv")
    trig = pd.read_csv(folder / "triggers.csv")
    out: dict = {}
    av = veh[veh.vehicle == VEHICLE]
    heading = np.degrees(np.abs(np.arctan2(av.vy_mps, av.vx_mps))).to_numpy()
    vy = av.vy_mps.abs().to_numpy()
    t = av.time_s.to_numpy()
    inside = (t >= window[0] - 1e-9) & (t < window[1] - 1e-9)
    out["vy_in"], out["vy_all"] = float(vy[inside].max()), float(vy.max())
    out["heading_in"], out["heading_all"] = float(heading[inside].max()), float(heading.max())
    jerks = []
    for _, g in veh.groupby("vehicle", sort=False):
        tt = g.time_s.to_numpy()
        a = g[["a_x_mps2", "a_y_mps2"]].to_numpy()
        j = np.hypot(*(np.diff(a, axis=0) / np.diff(tt)[:, None]).T)
        jerks.append(j[tt[1:] > JERK_AFTER_S + 1e-9])
    out["jerk_rms"] = float(math.sqrt(np.mean(np.concatenate(jerks) ** 2)))
    both = trig[trig.axis == "both"].set_index("vehicle")
    out["rate"] = {vid: float(both.rate_10ms_pct[vid]) for vid in both.index}
    m = summary["metrics"]
    out["err_at"] = {k: max(v.values()) for k, v in m["position_error_norm_m"].items()}
    w = veh[(veh.time_s >= window[0] - 1e-9) & (veh.time_s < window[1] - 1e-9)]
    out["err_in"] = float(np.hypot(w.err_x_m, w.err_y_m).max())
    settle = m["settling_time_s"][settle_phase]["vehicles"]
    vals = [v for axes in settle.values() for v in axes.values()]
    out["settle"] = None if any(v is None for v in vals) else max(vals)
    return out


def table(rows: list[tuple[str, dict]], window: str, settle: str) -> str:
    first = rows[0][1]
    ids, times = list(first["rate"]), list(first["err_at"])
    head = ["", f"{VEHICLE} peak abs(vy) {window} [m/s]", f"{VEHICLE} peak heading {window} "
            "[deg]", f"{VEHICLE} peak abs(vy) / heading, whole run",
            f"RMS jerk of the applied input after {JERK_AFTER_S:g} s [m/s^3]",
            "Rate (10 ms) " + " / ".join(ids) + " [%]",
            "largest position error at " + " / ".join(f"{t} s" for t in times) + " [m]",
            f"largest position error {window} [m]", f"{settle} settled after [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name, r in rows:
        cells = [name, f"{r['vy_in']:.2f}", f"{r['heading_in']:.1f}",
                 f"{r['vy_all']:.2f} m/s / {r['heading_all']:.1f} deg", f"{r['jerk_rms']:.1f}",
                 " / ".join(f"{r['rate'][v]:.2f}" for v in ids),
                 " / ".join(f"{r['err_at'][t]:.4f}" for t in times), f"{r['err_in']:.3f}",
                 "not settled" if r["settle"] is None else f"{r['settle']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _rows(offsets) -> str:
    return "[" + ", ".join(f"[{dx!r}, {dy!r}]" for dx, dy in offsets) + "]"


def merge_override(scenario: Path, transition_s: float) -> str:
    """``formation = [...]``: a first phase that holds the vehicles where they start (their
    positions less the leader's at t = 0), the scenario's phases after it, its first one
    reached over ``transition_s`` from MERGE_START_S on."""
    from sumo_formation import load
    from sumo_formation.leader import Leader

    sc = load(scenario)
    lead, _ = Leader.from_scenario(sc).at(0.0)
    start = [(v.position_m[0] - float(lead[0]), v.position_m[1] - float(lead[1]))
             for v in sc.vehicles]
    phases = [f"{{t_s = 0.0, offsets_m = {_rows(start)}}}",
              f"{{t_s = {MERGE_START_S!r}, transition_s = {transition_s!r}, "
              f"offsets_m = {_rows(sc.formation[0].offsets_m)}}}"]
    phases += [f"{{t_s = {f.t_s!r}, offsets_m = {_rows(f.offsets_m)}}}" for f in sc.formation[1:]]
    return "formation=[" + ", ".join(phases) + "]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper-standalone.toml",
                    help="a bundled scenario's file name or a path")
    ap.add_argument("--transitions", type=float, nargs="+", default=[2.0, 4.0, 6.0],
                    help="transition_s of the switch into phase 1 [s] (beside the step)")
    ap.add_argument("--merge", type=float, nargs="*", default=[6.0, 10.0],
                    help="transition_s of the initial merge from the start slots [s]")
    ap.add_argument("--keep", type=Path, help="keep the run folders here")
    ap.add_argument("--write", type=Path, help="replace the generated block of this file")
    args = ap.parse_args(argv)
    path = Path(args.scenario)
    scenario = path if path.exists() else Path(bundled_scenario(args.scenario))
    from sumo_formation import load

    t_switch = load(scenario).formation[1].t_s
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        step = run(scenario, [], base / "step")
        rows = [("step (the paper)", measure(step, (t_switch, math.inf), 1))]
        for ts in args.transitions:
            folder = run(scenario, [f"formation.1.transition_s={ts:g}"], base / f"switch_{ts:g}")
            rows.append((f"transition_s = {ts:g}", measure(folder, (t_switch, math.inf), 1)))
        merge = [("initial error (the paper)", measure(step, (0.0, t_switch), 0))]
        for ts in args.merge:
            folder = run(scenario, [merge_override(scenario, ts)], base / f"merge_{ts:g}")
            merge.append((f"start slots, transition_s = {ts:g}",
                          measure(folder, (0.0, t_switch), 1)))
    values = " ".join(f"{t:g}" for t in args.transitions)
    mvalues = " ".join(f"{t:g}" for t in args.merge)
    text = "\n".join([
        f"**The formation switch at {t_switch:g} s** (phase 1: AV2 and AV4 10 m ahead and "
        "one lane right), as the paper's step and over `transition_s`:", "",
        table(rows, f"from {t_switch:g} s", "the switch"), "",
        f"**The initial merge** (the vehicles start in four lanes, off their first slots): "
        "the paper's initial error against a first phase at the start slots and the "
        f"paper's first phase from {MERGE_START_S:g} s over `transition_s`:", "",
        table(merge, f"before {t_switch:g} s", "the first slots"), "",
        f"Made by `python tools/transitions.py --scenario {scenario.name} --transitions "
        f"{values} --merge {mvalues}` (standalone runs, `sumo-formation run`). Heading: "
        "atan2(vy, vx); jerk: the finite differences of vehicles.csv's applied input "
        f"(a_x, a_y) over its {JERK_SAMPLE} sample interval, the norm of both axes, over "
        "every vehicle; Rate: triggers.csv, axis both, 10 ms basis.",
    ])
    print(text)
    if args.write:
        doc = args.write.read_text()
        if BEGIN not in doc or END not in doc:
            raise SystemExit(f"{args.write}: no {BEGIN} ... {END} block")
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        args.write.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
