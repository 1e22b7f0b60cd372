"""Does the supervisor keep the formation collision-free in live traffic, and what does it
cost? ``scenarios/paper.toml`` at three background demands and five seeds, with and
without the supervisor.

    python tools/supervisor_study.py [--workers 2] [--write docs/supervisor.md]

Prints a Markdown table (collisions, minimum TTC from SSM, lane-change waits, when the
30 s switch completed against the nominal run without traffic); with ``--write`` it
replaces the generated block of the given file. One SUMO run per process (libsumo runs
one simulation per process).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the package of this checkout

from sumo_formation.cli.bundled import bundled_scenario  # noqa: E402

DEMANDS = {"light": 800.0, "medium": 1600.0, "heavy": 3200.0}
#: The runs go on 10 s past the paper's 50 s, so that a switch that waited long for its
#: gap can still be seen to complete (the leader's last polynomial is forward-moving to
#: 62 s: 0.2 m/s at 60 s) [s].
DURATION_S = 60.0
SEEDS = (0, 1, 2, 3, 4)
BEGIN, END = "<!-- supervisor:begin -->", "<!-- supervisor:end -->"


def one_case(args: tuple) -> dict:
    """Run one case in this process and return its headline figures."""
    demand, seed, supervised, traffic = args
    from sumo_formation.sumo.cosim import run_cosim
    from sumo_formation import load

    sets = [f"traffic.demand_vph={demand}", f"simulation.seed={seed}",
            f"simulation.duration_s={DURATION_S}",
            f"supervisor.enabled={'true' if supervised else 'false'}",
            f"traffic.enabled={'true' if traffic else 'false'}"]
    sc = load(bundled_scenario("paper.toml"), sets)
    with tempfile.TemporaryDirectory() as tmp:
        res = run_cosim(sc, Path(tmp))
        s = res.sumo_summary()
    switch = res.switch_completion()
    return {
        "demand": demand, "seed": seed, "supervised": supervised,
        "collisions": s["collisions"]["total"],
        "formation_collisions": s["collisions"]["involving_formation"],
        "min_ttc_s": s["conflicts"]["min_ttc_s"],
        "min_fttc_s": s["conflicts"]["min_footprint_ttc_s"],
        "lane_wait_s": (s["supervisor"] or {}).get("lane_wait_s", 0.0),
        "switch_s": switch[-1]["completed_after_s"] if switch else None,
        "merge_s": switch[0]["completed_after_s"] if switch else None,
    }


def study(workers: int = 2) -> tuple[list[dict], dict]:
    cases = [(d, seed, sup, True) for d in DEMANDS.values() for seed in SEEDS
             for sup in (True, False)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        nominal = pool.submit(one_case, (0.0, 0, True, False)).result()
        rows = list(pool.map(one_case, cases))
    return rows, nominal


def _fmt(x, unit="", nd=1):
    """A figure, or "never" / "none" for None."""
    return "never" if x is None else f"{x:.{nd}f}{unit}"


def table(rows: list[dict], nominal: dict) -> str:
    lines = [f"Nominal (no background traffic, supervised): merge completed after "
             f"{_fmt(nominal['merge_s'], ' s', 2)}, the 30 s switch after "
             f"{_fmt(nominal['switch_s'], ' s', 2)}; the supervisor intervened "
             f"{nominal['lane_wait_s']:.1f} s.", "",
             "| demand | seed | collisions unsupervised | collisions supervised | SSM min TTC "
             "unsupervised | SSM min TTC supervised | footprint min TTC unsupervised | "
             "footprint min TTC supervised | lane-change wait | switch completed after | "
             "later than nominal |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    by = {(r["demand"], r["seed"], r["supervised"]): r for r in rows}
    for name, d in DEMANDS.items():
        for seed in SEEDS:
            on, off = by[(d, seed, True)], by[(d, seed, False)]
            late = (None if on["switch_s"] is None or nominal["switch_s"] is None
                    else on["switch_s"] - nominal["switch_s"])
            lines.append(
                f"| {name} ({d:g} veh/h) | {seed} | {off['collisions']} | {on['collisions']} | "
                f"{_fmt(off['min_ttc_s'], ' s', 2)} | {_fmt(on['min_ttc_s'], ' s', 2)} | "
                f"{_fmt(off['min_fttc_s'], ' s', 2)} | {_fmt(on['min_fttc_s'], ' s', 2)} | "
                f"{on['lane_wait_s']:.1f} s | {_fmt(on['switch_s'], ' s', 2)} | "
                f"{_fmt(late, ' s', 2)} |")
    on = [r for r in rows if r["supervised"]]
    off = [r for r in rows if not r["supervised"]]
    lines += ["", f"Total collisions: {sum(r['collisions'] for r in off)} without the "
              f"supervisor, {sum(r['collisions'] for r in on)} with it, over {len(on)} cases "
              f"each; the switch completed in {sum(r['switch_s'] is not None for r in on)} of "
              f"{len(on)} supervised cases."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python tools/supervisor_study.py",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--write", type=Path)
    args = p.parse_args(argv)
    rows, nominal = study(args.workers)
    text = table(rows, nominal)
    if args.write is None:
        print(text)
        return 0
    doc = args.write.read_text(encoding="utf-8")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    args.write.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}", encoding="utf-8")
    print(text)
    print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
