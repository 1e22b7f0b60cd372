"""The paper's reported figures beside ours, for every preset.

    python tools/fidelity.py [--write docs/paper-fidelity.md]

Runs ``scenarios/paper-standalone.toml`` with the ``consistent``, ``literal`` and
``comfort`` presets (dynamic trigger) and with the ``static`` rule, and prints a Markdown
table; with ``--write`` it replaces the generated block of the given file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the package of this checkout

from sumo_formation.cli.bundled import bundled_scenario  # noqa: E402
from sumo_formation import load  # noqa: E402
from sumo_formation.simulation import Simulation  # noqa: E402

#: Table I of the paper: (longitudinal, lateral) triggers, Rate [%], Rate* [%].
PAPER_TRIGGERS = {"AV1": (358, 127, 95.15, 85.93), "AV2": (517, 297, 91.86, 51.37),
                  "AV3": (419, 148, 94.33, 42.35), "AV4": (576, 153, 92.71, 33.17)}
#: Fixed thresholds of the static rule compared with the dynamic rule [m/s^2].
STATIC_THRESHOLDS = (0.5, 1.0, 2.0, 3.0, 4.0, 6.0)
BEGIN, END = "<!-- fidelity:begin -->", "<!-- fidelity:end -->"


def _run(*overrides: str):
    return Simulation(load(bundled_scenario("paper-standalone.toml"), list(overrides))).run()


def _settle(m: dict, phase: int, axis: str, ids) -> str:
    vals = [m["settling_time_s"][phase]["vehicles"][v][axis] for v in ids]
    if any(v is None for v in vals):
        return "not settled"
    return f"{max(vals):.1f} s"


def _jerk(res, after_s: float = 10.0) -> float:
    """RMS over the vehicles, axes and recorded samples from ``after_s`` on of the applied
    input's finite differences [m/s^3] (as ``sumo-formation explore``'s jerk_rms_mps3)."""
    sel = res.times >= after_s - 1e-9
    a, t = res.a[sel], res.times[sel]
    return float(np.sqrt(np.mean((np.diff(a, axis=0) / np.diff(t).mean()) ** 2)))


def table() -> str:
    runs = {"consistent": _run(), "literal": _run("controller.preset=literal"),
            "comfort": _run("controller.preset=comfort"),
            "static": _run("trigger.rule=static")}
    tabs = {k: r.trigger_table().set_index(["vehicle", "axis"]) for k, r in runs.items()}
    lines = [
        "| AV | paper x / y | consistent x / y | literal x / y | comfort x / y | paper Rate | "
        "consistent Rate (10 ms / own) | literal Rate (10 ms / own) | comfort Rate (10 ms / "
        "own) | paper Rate* | static rule Rate (10 ms) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for vid, (px, py, prate, pstar) in PAPER_TRIGGERS.items():
        c, lt, cf, st = tabs["consistent"], tabs["literal"], tabs["comfort"], tabs["static"]
        lines.append(
            f"| {vid} | {px} / {py} | {c.triggers[vid, 'x']} / {c.triggers[vid, 'y']} | "
            f"{lt.triggers[vid, 'x']} / {lt.triggers[vid, 'y']} | "
            f"{cf.triggers[vid, 'x']} / {cf.triggers[vid, 'y']} | {prate:.2f} % | "
            f"{c.rate_10ms_pct[vid, 'both']:.2f} / {c.rate_pct[vid, 'both']:.2f} % | "
            f"{lt.rate_10ms_pct[vid, 'both']:.2f} / {lt.rate_pct[vid, 'both']:.2f} % | "
            f"{cf.rate_10ms_pct[vid, 'both']:.2f} / {cf.rate_pct[vid, 'both']:.2f} % | "
            f"{pstar:.2f} % | {st.rate_10ms_pct[vid, 'both']:.2f} % |")
    lines += ["", "| figure | paper | consistent | literal | comfort |",
              "| --- | --- | --- | --- | --- |"]
    mets = {k: runs[k].metrics() for k in ("consistent", "literal", "comfort")}
    ids = runs["consistent"].ids
    band = runs["consistent"].scenario.metrics.settle_band_m
    rows = [
        (f"initial longitudinal convergence, all AVs within {band:g} m", "not reported",
         *(_settle(mets[k], 0, "x", ids) for k in mets)),
        (f"lateral merge, all AVs within {band:g} m", "about 12 s",
         *(_settle(mets[k], 0, "y", ids) for k in mets)),
        (f"switch at 30 s, longitudinal (AV2, AV4 within {band:g} m)", "about 5 s",
         *(_settle(mets[k], 1, "x", ("AV2", "AV4")) for k in mets)),
        (f"switch at 30 s, lateral (AV2, AV4 within {band:g} m)", "about 10 s",
         *(_settle(mets[k], 1, "y", ("AV2", "AV4")) for k in mets)),
        ("max abs applied input", "<= 4.5 m/s^2",
         *(f"{max(max(a.values()) for a in mets[k]['max_abs_applied_mps2'].values()):.2f} m/s^2"
           for k in mets)),
        ("max abs law before saturation", "exceeds 4.5 m/s^2",
         *(f"{max(max(a.values()) for a in mets[k]['max_abs_law_mps2'].values()):.3g} m/s^2"
           for k in mets)),
        ("minimum footprint gap (5.0 m x 1.8 m)", "above the safe distance",
         *(f"{mets[k]['min_footprint_gap_m']['gap_m']:.2f} m" for k in mets)),
        ("max position error at 20 / 29.9 / 50 s", "small (figure)",
         *(" / ".join(f"{max(v.values()):.3f}" for v in mets[k]["position_error_norm_m"].values())
           + " m" for k in mets)),
        ("barrier violations (steps with abs z2 >= sigma2)", "none (by design)",
         *(str(mets[k]["barrier_violations"]["steps"]) for k in mets)),
        ("RMS jerk of the applied input after 10 s (10 ms samples)", "not reported",
         *(f"{_jerk(runs[k]):.1f} m/s^3" for k in mets)),
        ("max abs lateral speed", "not reported",
         *(f"{np.abs(runs[k].v[:, :, 1]).max():.2f} m/s" for k in mets)),
    ]
    lines += [f"| {' | '.join(r)} |" for r in rows]
    dyn = tabs["consistent"].xs("both", level="axis").triggers.sum()
    lines += ["", f"Static rule against the dynamic rule (consistent preset; dynamic: {dyn} "
              "triggers over the four AVs, both axes):", "",
              "| static threshold | triggers (4 AVs, both axes) | lowest Rate, 10 ms | "
              "saves less than dynamic |", "| --- | --- | --- | --- |"]
    for thr in STATIC_THRESHOLDS:
        r = _run("trigger.rule=static", f"trigger.threshold={thr}")
        both = r.trigger_table().query("axis == 'both'")
        n = int(both.triggers.sum())
        lines.append(f"| {thr:g} m/s^2 | {n} | {both.rate_10ms_pct.min():.2f} % | "
                     f"{'yes' if n > dyn else 'no'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python tools/fidelity.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--write", type=Path, help="replace the generated block of this Markdown file")
    args = p.parse_args(argv)
    text = table()
    if args.write is None:
        print(text)
        return 0
    doc = args.write.read_text(encoding="utf-8")
    if BEGIN not in doc or END not in doc:
        print(f"{args.write}: no {BEGIN} ... {END} block to replace", file=sys.stderr)
        return 2
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    args.write.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}", encoding="utf-8")
    print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
