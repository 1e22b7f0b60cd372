"""The paper's formation switch as a step and as smooth transitions, measured.

    python tools/transitions.py [--scenario paper-standalone.toml] [--phase 1]
                                [--transitions 0 2 4] [--write docs/transitions.md]

Runs the bundled scenario (``sumo-formation run``, one output folder per row, in a
temporary folder) with ``--set formation.<phase>.transition_s=<T>`` for every T (0: the
paper's step) and measures, from the files a run writes:

- the peak lateral speed |vy| of AV2 (vehicles.csv ``vy_mps``) and its peak heading angle
  |atan2(vy, vx)|, after the switch (t >= the phase's t_s) and over the whole run (the
  whole run includes the start, where the vehicles merge from four lanes into one by the
  initial error, which no formation phase drives);
- the RMS jerk of the applied input (vehicles.csv ``a_x_mps2``, ``a_y_mps2``: the finite
  difference of consecutive samples over the sample interval, the norm of both axes),
  over every vehicle and sample after 10 s, and AV2's peak;
- the trigger Rate per vehicle (triggers.csv, axis ``both``, ``rate_10ms_pct``: the
  paper's 10 ms basis);
- the largest position error over the vehicles at the error times (summary.json
  ``metrics.position_error_norm_m``), the largest error after the switch and the
  phase's settling time (the last vehicle and axis into ``metrics.settle_band_m``, from
  the phase's t_s).

Prints a Markdown table; with ``--write`` it replaces the generated block of the file.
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
VEHICLE = "AV2"


def run(scenario: Path, phase: int, transition_s: float, out: Path) -> Path:
    cmd = [sys.executable, "-m", "sumo_formation", "run", str(scenario), "--out", str(out),
           "--quiet"]
    if transition_s:
        cmd += ["--set", f"formation.{phase}.transition_s={transition_s:g}"]
    env = {"PYTHONPATH": str(ROOT)}
    import os

    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **env})
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return out


def measure(folder: Path, phase: int) -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    sc = summary["scenario"]
    t_switch = float(sc["formation"][phase]["t_s"])
    veh = pd.read_csv(folder / "vehicles.csv")
    trig = pd.read_csv(folder / "triggers.csv")
    out: dict = {"transition_s": float(sc["formation"][phase].get("transition_s", 0.0)),
                 "t_switch": t_switch}
    av = veh[veh.vehicle == VEHICLE]
    heading = np.degrees(np.abs(np.arctan2(av.vy_mps, av.vx_mps)))
    after = (av.time_s >= t_switch - 1e-9).to_numpy()
    out["vy_switch"] = float(av.vy_mps.abs()[after].max())
    out["vy_all"] = float(av.vy_mps.abs().max())
    out["heading_switch"] = float(heading[after].max())
    out["heading_all"] = float(heading.max())
    jerks, peak_av = [], 0.0
    for vid, g in veh.groupby("vehicle", sort=False):
        t = g.time_s.to_numpy()
        a = g[["a_x_mps2", "a_y_mps2"]].to_numpy()
        j = np.hypot(*(np.diff(a, axis=0) / np.diff(t)[:, None]).T)
        keep = t[1:] > JERK_AFTER_S + 1e-9
        jerks.append(j[keep])
        if vid == VEHICLE:
            peak_av = float(j[keep].max())
    out["jerk_rms"] = float(math.sqrt(np.mean(np.concatenate(jerks) ** 2)))
    out["jerk_peak_av"] = peak_av
    both = trig[trig.axis == "both"].set_index("vehicle")
    out["rate"] = {vid: float(both.rate_10ms_pct[vid]) for vid in both.index}
    m = summary["metrics"]
    out["err_at"] = {t: max(v.values()) for t, v in m["position_error_norm_m"].items()}
    sw = veh[veh.time_s >= t_switch - 1e-9]
    out["err_after"] = float(np.hypot(sw.err_x_m, sw.err_y_m).max())
    settle = m["settling_time_s"][phase]["vehicles"]
    vals = [v for axes in settle.values() for v in axes.values()]
    out["settle"] = None if any(v is None for v in vals) else max(vals)
    return out


def table(rows: list[dict], scenario: str, phase: int) -> str:
    ids = list(rows[0]["rate"])
    times = list(rows[0]["err_at"])
    head = ["formation switch", f"{VEHICLE} peak abs(vy) after / whole run [m/s]",
            f"{VEHICLE} peak heading after / whole run [deg]",
            f"RMS jerk of the applied input after {JERK_AFTER_S:g} s, all / {VEHICLE} peak "
            "[m/s^3]", "Rate (10 ms) " + " / ".join(ids) + " [%]",
            "largest position error at " + " / ".join(f"{t} s" for t in times) + " [m]",
            "largest error after the switch [m]", "switch settled after [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        name = ("step (paper)" if not r["transition_s"]
                else f"transition_s = {r['transition_s']:g}")
        cells = [name, f"{r['vy_switch']:.2f} / {r['vy_all']:.2f}",
                 f"{r['heading_switch']:.1f} / {r['heading_all']:.1f}",
                 f"{r['jerk_rms']:.1f} / {r['jerk_peak_av']:.0f}",
                 " / ".join(f"{r['rate'][v]:.2f}" for v in ids),
                 " / ".join(f"{r['err_at'][t]:.4f}" for t in times),
                 f"{r['err_after']:.3f}",
                 "not settled" if r["settle"] is None else f"{r['settle']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"`python tools/transitions.py --scenario {scenario} --phase {phase} "
                 f"--transitions {' '.join(f'{r['transition_s']:g}' for r in rows)}`; "
                 f"phase {phase} starts at {rows[0]['t_switch']:g} s; \"after\": from then "
                 "on. Jerk: finite differences of vehicles.csv's applied input over its "
                 "sample interval.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper-standalone.toml",
                    help="a bundled scenario's file name or a path")
    ap.add_argument("--phase", type=int, default=1, help="the formation phase switched into")
    ap.add_argument("--transitions", type=float, nargs="+", default=[0.0, 2.0, 4.0],
                    help="transition_s values [s]; 0 is the paper's step")
    ap.add_argument("--keep", type=Path, help="keep the run folders here")
    ap.add_argument("--write", type=Path, help="replace the generated block of this file")
    args = ap.parse_args(argv)
    path = Path(args.scenario)
    scenario = path if path.exists() else Path(bundled_scenario(args.scenario))
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        rows = []
        for ts in args.transitions:
            folder = run(scenario, args.phase, ts, base / f"transition_{ts:g}")
            rows.append(measure(folder, args.phase))
    text = table(rows, scenario.name, args.phase)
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
