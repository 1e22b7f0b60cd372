"""The merge bottleneck's capacity in SUMO's own traffic (no automation), for the
penetration study (issue 32, docs/studies.md): the motorway of
``scenarios/motorway-penetration.toml`` (its network, route, on-ramp, vehicle types, car
share and SUMO settings) with the main carriageway's demand raised in steps through
breakdown and the ramp's held, SUMO alone (the ``sumo`` binary of the eclipse-sumo wheel).

    python tools/capacity.py OUT [--seeds 0 1 2 3] [--workers 2] [--ramp]

``--ramp`` holds the main carriageway at MAIN_HELD_VPH and raises the ramp's demand in
steps instead (RAMP_STEPS_VPH): SUMO's insertion at the route's start caps the main
inflow (the first measurement: about 1,800 veh/h a lane whatever the demand), so the
merge is loaded through its ramp.

Per seed, from the E1 loops (60 s intervals, every lane): the breakdown, the first minute
from which the speed at the station upstream of the merge stays below BREAKDOWN_KMH for
BREAKDOWN_MIN minutes; the pre-breakdown capacity, the highest 5-minute mean flow at the
station downstream of the merge before it; the queue discharge rate, the mean downstream
flow from the breakdown to the end. Prints a Markdown table and writes capacity.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sumo_formation import load  # noqa: E402
from sumo_formation.sumo import detectors as det  # noqa: E402
from sumo_formation.sumo import traffic as trf  # noqa: E402
from sumo_formation.sumo.road import RoadFrame  # noqa: E402
from sumo_formation.sumo.session import sumo_binary  # noqa: E402

SCENARIO = ROOT / "scenarios" / "motorway-penetration.toml"
#: The main carriageway's demand steps [veh/h, all lanes] and their length [s].
STEPS_VPH = tuple(range(3200, 6401, 400))
STEP_S = 300.0
#: With --ramp: the main carriageway's demand held [veh/h] and the ramp's steps [veh/h].
MAIN_HELD_VPH = 5000.0
RAMP_STEPS_VPH = tuple(range(400, 2401, 250))
BREAKDOWN_KMH = 60.0
BREAKDOWN_MIN = 3


def steps(ramp: bool) -> tuple:
    return RAMP_STEPS_VPH if ramp else STEPS_VPH


def write_inputs(sc, out: Path, ramp_steps: bool) -> tuple[Path, Path, float, float]:
    """The routes (stepped main flows and the ramp's held, or the main held and the ramp
    stepped) and the E1 loops; the merge's position on the route [m]."""
    tr, road = sc.traffic, sc.road
    frame = RoadFrame.from_net(road.network, road.route, road.reference_lane, road.start_m)
    n = len(frame.lanes_at(0.0).widths_m)
    kw = {"depart_speed": tr.depart_speed}
    flows, rflows = [], []
    for j, q in enumerate(steps(ramp_steps)):
        window = {"begin_s": j * STEP_S, "end_s": (j + 1) * STEP_S}
        main = MAIN_HELD_VPH if ramp_steps else q
        for f in trf.per_lane_flows(main / n, n, **kw):
            flows.append(replace(f, id=f"{f.id}_s{j}", **window))
        rflows.append(trf.FlowSpec(q if ramp_steps else tr.ramp_demand_vph, depart_lane=0,
                                   id=f"ramp_0_s{j}", **kw, **window))
    ramp = (("ramp", tr.ramp_route, tuple(rflows)),)
    end = len(steps(ramp_steps)) * STEP_S
    vtypes = trf.default_background_vtypes(tr.car_share, tr.car_following,
                                           tr.lane_change or None, tr.min_gap_lat_m)
    routes = trf.write_routes(out / "routes.rou.xml", road.route, flows, vtypes, begin_s=0.0,
                              end_s=end, more_routes=ramp)
    adds = out / "detectors.add.xml"
    det.write_detectors(adds, road.network, road.route, sc.detectors.stations_m, out, 60.0,
                        frame=frame)
    merge = tr.ramp_route[[e in road.route for e in tr.ramp_route].index(True)]
    k = list(road.route).index(merge)
    ends = list(frame.edge_start_path_m[1:]) + [float(frame.path_pos_m[-1])]
    length = float(ends[k] - frame.edge_start_path_m[k])
    return routes, adds, float(frame.edge_start_s(merge)), length


def run_seed(sc, seed: int, out: Path, ramp_steps: bool = False) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    routes, adds, merge_s, merge_len = write_inputs(sc, out, ramp_steps)
    end = len(steps(ramp_steps)) * STEP_S
    cmd = [sumo_binary("sumo"), "-n", str(sc.road.network), "-r", str(routes), "-a", str(adds),
           "--step-length", str(sc.sumo.step_length_s),
           "--lateral-resolution", str(sc.sumo.lateral_resolution_m),
           "--time-to-teleport", str(sc.sumo.time_to_teleport_s), "--seed", str(seed),
           "--end", str(end), "--no-step-log", "true", "--no-warnings", "true",
           "--tripinfo-output", "tripinfo.xml", "--tripinfo-output.write-unfinished", "true",
           "--tripinfo-output.write-undeparted", "true"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=out, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    e1 = det.read_e1(out / det.E1_FILE)
    stations = list(sc.detectors.stations_m)
    up = max(k for k, s in enumerate(stations) if s < merge_s)
    # downstream: the first station past the acceleration lane's end (the merge edge's)
    merge_end = merge_s + merge_len
    down = min(k for k, s in enumerate(stations) if s > merge_end)
    per = {}
    for k in (up, down):
        sel = e1[e1.station == k]
        g = sel.groupby("begin_s")
        flow = g.n_veh.sum() * 60.0  # veh per minute -> veh/h
        w = sel.assign(w=sel.speed_mps.fillna(0) * sel.n_veh)
        speed = w.groupby("begin_s").w.sum() / g.n_veh.sum().replace(0, np.nan)
        per[k] = (flow, speed * 3.6)
    flow_dn = per[down][0]
    speed_up = per[up][1]
    slow = (speed_up < BREAKDOWN_KMH).to_numpy()
    start = None
    for i in range(len(slow) - BREAKDOWN_MIN + 1):
        if slow[i:i + BREAKDOWN_MIN].all():
            start = i
            break
    roll = flow_dn.rolling(5).mean()
    if start is None:
        cap = float(roll.max())
        qd = float("nan")
        t_break = None
    else:
        cap = float(roll.iloc[:start].max()) if start >= 5 else float("nan")
        qd = float(flow_dn.iloc[start:].mean())
        t_break = float(flow_dn.index[start])
    demand_at = (steps(ramp_steps)[int(t_break // STEP_S)] if t_break is not None else None)
    flow_up = per[up][0]
    inflow = float(flow_up.iloc[-int(STEP_S // 60):].mean())  # the last step's, upstream
    return {"seed": seed, "wall_s": round(wall, 1), "merge_m": merge_s,
            "up_station_m": stations[up], "down_station_m": stations[down],
            "breakdown_s": t_break, "main_demand_at_breakdown_vph": demand_at,
            "capacity_vph": round(cap, 1), "queue_discharge_vph": round(qd, 1),
            "max_1min_flow_vph": float(flow_dn.max()),
            "upstream_flow_last_step_vph": round(inflow, 1),
            "per_step": _per_step(out, flow_dn, per[up][0], ramp_steps),
            "lanes_down": int(e1[e1.station == down].lane.nunique())}


def _per_step(out: Path, flow_dn, flow_up, ramp_steps: bool) -> list[dict]:
    """Per demand step: the mean downstream and upstream flows [veh/h], and the ramp's
    vehicles due in the step, inserted, and their mean insertion delay [s] (tripinfo:
    a ramp vehicle that cannot enter waits at the ramp's start)."""
    trips = det.read_tripinfo(out / "tripinfo.xml")
    ramp = trips[trips.id.str.startswith("ramp_0")]
    rows = []
    for j, q in enumerate(steps(ramp_steps)):
        lo, hi = j * STEP_S, (j + 1) * STEP_S
        idx = (flow_dn.index >= lo) & (flow_dn.index < hi)
        due = ramp[ramp.id.str.contains(f"_s{j}.", regex=False)]
        entered = due[due.depart_s.notna() & (due.depart_s >= 0)]
        rows.append({"demand_vph": q, "down_vph": round(float(flow_dn[idx].mean()), 1),
                     "up_vph": round(float(flow_up[idx].mean()), 1),
                     "ramp_due": int(len(due)), "ramp_entered": int(len(entered)),
                     "ramp_delay_s": round(float(entered.depart_delay_s.mean()), 1)
                     if len(entered) else None})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ramp", action="store_true", help="hold the main, step the ramp")
    a = p.parse_args()
    sc = load(SCENARIO)
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(a.workers) as pool:
        rows = list(pool.map(lambda s: run_seed(sc, s, a.out / f"seed-{s}", a.ramp), a.seeds))
    wall = time.perf_counter() - t0
    (a.out / "capacity.json").write_text(json.dumps({"rows": rows, "wall_s": wall,
                                                     "stepped": "ramp" if a.ramp else "main",
                                                     "steps_vph": steps(a.ramp),
                                                     "step_s": STEP_S}, indent=2) + "\n")
    st = steps(a.ramp)
    what = (f"main {MAIN_HELD_VPH:g} veh/h held, ramp {st[0]}-{st[-1]} veh/h" if a.ramp else
            f"main demand {st[0]}-{st[-1]} veh/h, ramp {sc.traffic.ramp_demand_vph:g} veh/h")
    print(f"{what} in {STEP_S:g} s steps; {len(rows)} seeds in {wall:.0f} s\n")
    print("| seed | breakdown [s] | stepped demand then [veh/h] | capacity (5-min max "
          "before) [veh/h] | queue discharge [veh/h] | max 1-min flow [veh/h] | upstream "
          "flow, last step [veh/h] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seed']} | {r['breakdown_s']} | {r['main_demand_at_breakdown_vph']} | "
              f"{r['capacity_vph']:.0f} | {r['queue_discharge_vph']:.0f} | "
              f"{r['max_1min_flow_vph']:.0f} | {r['upstream_flow_last_step_vph']:.0f} |")
    print("\nper step, mean over the seeds:\n")
    print("| stepped demand [veh/h] | downstream flow [veh/h] | upstream flow [veh/h] | "
          "ramp vehicles due / entered | ramp insertion delay [s] |")
    print("|---|---|---|---|---|")
    for j in range(len(rows[0]["per_step"])):
        cells = [r["per_step"][j] for r in rows]
        delays = [c["ramp_delay_s"] for c in cells if c["ramp_delay_s"] is not None]
        print(f"| {cells[0]['demand_vph']} | {np.mean([c['down_vph'] for c in cells]):.0f} | "
              f"{np.mean([c['up_vph'] for c in cells]):.0f} | "
              f"{sum(c['ramp_due'] for c in cells)} / {sum(c['ramp_entered'] for c in cells)} | "
              f"{np.mean(delays) if delays else float('nan'):.1f} |")


if __name__ == "__main__":
    main()
