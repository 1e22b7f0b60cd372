"""The co-simulation's comparison run: the same SUMO run without the controller.

Same network, background demand, seed, step length, detectors, devices and outputs as
``sumo_formation.sumo.cosim.run_cosim`` (its ``write_inputs`` and ``sumo_options``), the same
warm-up, the same background vehicles cleared where the formation enters; then the four
formation vehicles are inserted at the same time, place and speed as ordinary SUMO
vehicles of the formation vType (driven by SUMO's Krauss model, no moveToXY), and SUMO
runs the same number of steps. SUMO's outputs are parsed as run_cosim parses them, so
the difference between the two is the coupling: the controller, the listener's reads and
writes, the spacing measurement.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sumo_formation.sumo import cosim, tables
from sumo_formation.scenario import Scenario
from sumo_formation.sumo import detectors as det
from sumo_formation.sumo.formations.placed import PlacedFormation
from sumo_formation.sumo.session import SumoSession, stderr_to_file


def add_plain_vehicles(twin: PlacedFormation) -> None:
    """Add the listener's vehicles as ordinary SUMO vehicles of the formation vType, now,
    where the listener would put them: on the route edge holding each one's position,
    at that position on it, on its lane, at its speed."""
    conn, road = twin.conn, twin.road
    x = twin.sim.ps.x + twin.sim.origin
    lanes = np.asarray(road.lane_index_at(x[:, 1]))
    speed = np.hypot(twin.sim.ps.v[:, 0], twin.sim.ps.v[:, 1])
    edges = np.asarray(road.edge_index_at(x[:, 0]))
    known = set(conn.route.getIDList())
    for i, vid in enumerate(twin.ids):
        k = int(edges[i])
        route = f"plain_from_{k}"
        if route not in known:
            conn.route.add(route, list(road.route_edges[k:]))
            known.add(route)
        pos = float(x[i, 0]) - road.edge_start_s(road.route_edges[k])
        conn.vehicle.add(vid, route, typeID="formation", depart="now",
                         departLane=str(int(lanes[i])), departPos=repr(pos),
                         departSpeed=repr(float(speed[i])))


def run_plain_sumo(sc: Scenario, out_dir: str | Path) -> dict[str, float]:
    """Run the plain SUMO twin of a co-simulation scenario; wall times [s]."""
    start = time.perf_counter()
    sumo_dir = Path(out_dir) / "sumo"
    sumo_dir.mkdir(parents=True, exist_ok=True)
    routes, adds, layout = cosim.write_inputs(sc, sumo_dir)
    options = cosim.sumo_options(sc)
    n_warm = int(round(sc.sumo.warmup_s / sc.sumo.step_length_s))
    n_run = int(round(sc.duration_s / sc.sumo.step_length_s)) + 1
    with stderr_to_file(sumo_dir / "console.log"), SumoSession(
            sc.road.network, [routes], [adds], options, sumo_dir) as sess:
        for _ in range(n_warm):
            sess.step()
        conn = sess.conn
        # where and what the listener would insert (its geometry only: never attached)
        twin = PlacedFormation(sc, conn, measure=False)
        t0 = float(conn.simulation.getTime())
        if twin.insertion.policy == "clear":
            twin.actuator.clear(twin.to_clear())
        add_plain_vehicles(twin)
        t_steps = time.perf_counter()
        for _ in range(n_run):
            sess.step()
        t_run = time.perf_counter() - t_steps
        present = set(conn.vehicle.getIDList())
    t_closed = time.perf_counter()
    # the post-processing run_cosim does
    tables.flow_table(sumo_dir, layout, t0)
    det.read_ssm(sess.outputs["ssm"], missing_ok=True)
    det.read_collisions(sess.outputs["collisions"])
    tables.traffic_table(sumo_dir, t0)
    det.read_tripinfo(sess.outputs["tripinfo"])
    end = time.perf_counter()
    return {"wall_s": end - start, "steps_s": t_run, "parse_s": end - t_closed,
            "inserted": sum(v in present for v in twin.ids)}
