"""Co-simulation in SUMO: the coupling leaves the controller untouched, SUMO shows the
plant's state, SUMO's own detectors measure the traffic. Every test here starts SUMO."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation import load
from sumo_formation.fileio import csv_frame
from sumo_formation.sumo.cosim import run_cosim, sumo_options, write_inputs
from sumo_formation.record import FLUSH_ROWS
from sumo_formation.sumo.road import RoadFrame
from sumo_formation.simulation import Simulation
from sumo_formation.sumo import detectors as det
from sumo_formation.sumo.formations.placed import PlacedFormation
from sumo_formation.sumo.formations.runtime import attach
from sumo_formation.sumo.session import SumoSession, sumo_binary

pytestmark = pytest.mark.sumo
COSIM = ROOT / "scenarios" / "paper.toml"
IDS = ["AV1", "AV2", "AV3", "AV4"]


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """The main job, as `sumo-formation run` runs it."""
    out = tmp_path_factory.mktemp("paper")
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", "--out", str(out)],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return out, proc


@pytest.fixture(scope="module")
def unsupervised_run(tmp_path_factory):
    """The main job without the supervisor: the paper's controller alone in traffic."""
    out = tmp_path_factory.mktemp("unsupervised")
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", "--out", str(out),
                           "--set", "supervisor.enabled=false"],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def fcd_road(run_dir: Path, scenario) -> pd.DataFrame:
    """fcd.xml of the formation vehicles in road coordinates, on the formation's clock."""
    sc = load(scenario) if not hasattr(scenario, "road") else scenario
    road = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                              sc.road.start_m)
    fcd = det.read_fcd(run_dir / "sumo" / "fcd.xml", ids=IDS)
    t0 = json.loads((run_dir / "summary.json").read_text())["sumo"]["sumo_start_s"]
    s, d = road.to_road(fcd.x_m.to_numpy(), fcd.y_m.to_numpy())
    return pd.DataFrame({"time_s": (fcd.time_s - t0).round(6), "vehicle": fcd.id, "s": s,
                         "d": d, "speed": fcd.speed_mps})


def test_default_run_completes_headless(default_run):
    out, proc = default_run
    assert "wrote" in proc.stdout and str(out) in proc.stdout
    for name in ("vehicles", "triggers", "events", "flow", "spacing", "conflicts",
                 "collisions", "traffic"):
        assert (out / f"{name}.csv").is_file(), name
    for name in ("fcd.xml", "tripinfo.xml"):
        assert (out / "sumo" / name).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished"
    assert summary["sumo"]["background"]["vehicles"] > 20
    assert "Warning" not in proc.stderr  # SUMO's console goes to sumo/console.log
    # where the time went: the listener's share is part of the formation's SUMO steps
    timing = summary["timing"]
    assert 0 < timing["listener_s"] < timing["formation_steps_s"] < summary["wall_time_s"]
    assert timing["warmup_s"] + timing["formation_steps_s"] <= summary["wall_time_s"]


def test_fcd_positions_and_speeds_match_vehicles_csv(default_run):
    out, _ = default_run
    veh = pd.read_csv(out / "vehicles.csv")
    veh["time_s"] = veh.time_s.round(6)
    fcd = fcd_road(out, COSIM)
    m = fcd.merge(veh, on=["time_s", "vehicle"], validate="one_to_one")
    assert len(m) == len(fcd) == 4 * 501  # every SUMO step from t = 0 to 50 s
    assert np.hypot(m.s - m.x_m, m.d - m.y_m).max() < 0.01
    assert (m.speed - np.hypot(m.vx_mps, m.vy_mps)).abs().max() < 0.01


def test_every_collision_is_reported(unsupervised_run):
    out, proc = unsupervised_run
    xml_count = len(ET.parse(out / "sumo" / "collisions.xml").getroot().findall("collision"))
    csv = pd.read_csv(out / "collisions.csv")
    summary = json.loads((out / "summary.json").read_text())["sumo"]["collisions"]
    assert len(csv) == xml_count == summary["total"] == len(summary["list"])
    # the unsupervised formation does collide at this seed (AV2 moving into lane 1 at the
    # switch): the run says so on the terminal, never silently
    assert xml_count > 0
    assert not (out / "supervisor.csv").exists()
    assert f"SUMO detected {xml_count} collision(s)" in proc.stdout
    assert set(csv.collider).union(csv.victim) & set(IDS)


def test_supervised_main_job_has_no_collision(default_run):
    out, proc = default_run
    summary = json.loads((out / "summary.json").read_text())["sumo"]
    assert summary["collisions"]["total"] == 0
    assert "SUMO detected" not in proc.stdout
    sup = pd.read_csv(out / "supervisor.csv")
    assert set(sup.kind) <= {"lane_wait", "govern"} and len(sup) == summary["supervisor"]["interventions"]
    assert summary["supervisor"]["switch"][-1]["completed_after_s"] is not None
    leader = pd.read_csv(out / "leader.csv")
    assert len(leader) == 500 and (leader.governed_x_m <= leader.nominal_x_m + 1e-9).all()


def test_spacing_and_flow_tables(default_run):
    out, _ = default_run
    sp = pd.read_csv(out / "spacing.csv")
    assert set(sp.relation) == {"lead", "follow", "formation"}
    pairs = sp[sp.relation == "formation"]
    assert len(pairs) == 6 * 501
    # formation pairs measured in SUMO agree with the controller's own footprint gap
    summary = json.loads((out / "summary.json").read_text())
    assert pairs.gap_m.min() == pytest.approx(summary["metrics"]["min_footprint_gap_m"]["gap_m"],
                                              abs=0.05)
    flow = pd.read_csv(out / "flow.csv")
    assert set(flow.lane.dropna().astype(int)) == {0, 1, 2, 3}
    assert (flow.sumo_time_s - flow.time_s).round(6).eq(summary["sumo"]["sumo_start_s"]).all()
    traffic = pd.read_csv(out / "traffic.csv")
    assert {"e0", "e1", "e2", "e3"} <= set(traffic.edge)


def test_coupling_does_not_change_the_controller(tmp_path):
    cos = run_cosim(load(COSIM, ["traffic.enabled=false"]), tmp_path / "cos")
    cos.write(tmp_path / "cos")
    alone = Simulation(load(PAPER)).run()
    a = pd.read_csv(tmp_path / "cos" / "vehicles.csv")
    b = csv_frame(alone.to_frame())  # at the decimals vehicles.csv keeps
    assert list(a.vehicle) == list(b.vehicle)
    for col in ("x_m", "y_m", "vx_mps", "vy_mps", "u_x_mps2", "a_y_mps2"):
        assert np.abs(a[col].to_numpy() - b[col].to_numpy()).max() <= 1e-9, col
    assert cos.sumo_summary()["background"]["vehicles"] == 0
    # the supervisor (on by default) never intervenes without other road users
    assert len(cos.supervisor) == 0 and (cos.leader.lag_m == 0).all()


def test_curved_road_tracks_as_the_straight_one(tmp_path):
    errs = {}
    for net in ("straight", "curved"):
        path = ROOT / "networks" / f"{net}.net.xml"
        sc = load(COSIM, ["traffic.enabled=false", f'road.network="{path}"',
                          "simulation.duration_s=35.0"])
        res = run_cosim(sc, tmp_path / net)
        res.write(tmp_path / net)
        fcd = fcd_road(tmp_path / net, sc)
        veh = pd.read_csv(tmp_path / net / "vehicles.csv")
        veh["time_s"] = veh.time_s.round(6)
        m = fcd.merge(veh, on=["time_s", "vehicle"])
        errs[net] = np.stack([m.s - m.ref_x_m, m.d - m.ref_y_m], axis=1)
        # SUMO shows the plant on the curve too
        assert np.hypot(m.s - m.x_m, m.d - m.y_m).max() < 0.01, net
    assert np.abs(errs["curved"] - errs["straight"]).max() < 0.01


def test_speed_sumo_holds_is_the_plants(tmp_path):
    """After every SUMO step getSpeed is the plant's speed (not the mean over the step),
    and the actuator makes at most 2 calls per vehicle and step plus blinkers."""
    sc = load(COSIM, ["simulation.duration_s=5.0", "sumo.warmup_s=30.0"])
    routes, adds, _ = write_inputs(sc, tmp_path)
    with SumoSession(sc.road.network, [routes], [adds], sumo_options(sc), tmp_path) as sess:
        sess.run_until(30.0)
        lis = PlacedFormation(sc, sess.conn)
        lis.enter()
        calls0 = lis.actuator.calls
        v_cmd = np.hypot(*lis.sim.ps.v.T)  # the state commanded for the coming step
        worst, steps = 0.0, 0
        while True:
            sess.step()
            v_sumo = np.array([sess.conn.vehicle.getSpeed(v) for v in IDS])
            worst = max(worst, float(np.abs(v_sumo - v_cmd).max()))
            if not lis.step():
                break
            steps += 1
            v_cmd = np.hypot(*lis.sim.ps.v.T)
        assert steps == 50
        assert worst < 0.01
        # per vehicle and step: moveToXY, setSpeed and (blinker on or going off) setSignals;
        # 4 calls each to release at the end
        calls = lis.actuator.calls - calls0
        assert steps * 2 * 4 + 4 * 4 <= calls <= steps * 3 * 4 + 4 * 4


def test_background_only_flows_match_the_demand(tmp_path):
    """Free flow: E1 counts at every station within 10 % of the demand."""
    from sumo_formation.scenario import load as load_config  # no formation runs: no
    # on-road check of its (600 s) reference

    sc = load_config(COSIM, ["traffic.demand_vph=1200.0", "detectors.period_s=60.0",
                      "sumo.step_length_s=0.5", "simulation.duration_s=600.0",
                      "detectors.stations_m=[300.0, 1500.0, 3000.0]"])
    routes, adds, _ = write_inputs(sc, tmp_path)
    with SumoSession(sc.road.network, [routes], [adds], sumo_options(sc), tmp_path) as sess:
        sess.run_until(720.0)
    e1 = det.read_e1(tmp_path / det.E1_FILE)
    steady = e1[e1.begin_s >= 180.0]  # the farthest station is 3 km in: past the warm-up
    per_station = steady.groupby(["station", "begin_s"]).flow_vph.sum().groupby("station").mean()
    assert len(per_station) == 3
    assert ((per_station - 1200.0).abs() <= 120.0).all(), per_station.to_dict()


def test_attach_to_a_users_simulation(tmp_path):
    """The plugin: a script that started SUMO itself attaches the formation in one call."""
    import libsumo

    net = ROOT / "networks" / "straight.net.xml"
    rou = tmp_path / "mine.rou.xml"
    rou.write_text('<routes><route id="r" edges="e0 e1 e2 e3"/>'
                   '<flow id="car" route="r" begin="0" end="200" vehsPerHour="900" '
                   'departLane="random"/></routes>')
    libsumo.start([str(sumo_binary("sumo")), "-n", str(net), "-r", str(rou), "--no-step-log",
                   "--no-warnings", "--seed", "1"])
    try:
        for _ in range(300):
            libsumo.simulationStep()
        with pytest.warns(RuntimeWarning, match="sublane"):  # started without it
            formation = attach(COSIM, libsumo, overrides=["simulation.duration_s=5.0"])
        assert set(IDS) <= set(libsumo.vehicle.getIDList())
        while formation.active:
            libsumo.simulationStep()
        x = formation.result.x[-1]
        pos = np.array([libsumo.vehicle.getPosition(v) for v in IDS])
        s, d = formation.road.to_road(pos[:, 0], pos[:, 1])
        assert np.abs(s - x[:, 0]).max() < 0.01 and np.abs(d - x[:, 1]).max() < 0.01
        assert formation.result.status != "failed"
        libsumo.simulationStep()  # released: SUMO drives them again
        assert set(IDS) <= set(libsumo.vehicle.getIDList())
        out = formation.write(tmp_path / "mine")
        names = {"vehicles.csv", "triggers.csv", "events.csv", "summary.json", "spacing.csv"}
        assert names <= {p.name for p in out.iterdir()}
        assert len(pd.read_csv(out / "spacing.csv")) == len(formation.spacing()) > 0
    finally:
        libsumo.close()


def test_sumo_option_sumo_rejects_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", str(COSIM),
                           "--out", str(tmp_path / "o"), "--set", 'sumo.extra_args=["--bogus-option"]'],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "bogus-option" in lines[0]


def test_streamed_cosim_writes_the_same_files(tmp_path):
    """simulation.stream = true: vehicles.csv, events.csv and spacing.csv go to disk as
    the run goes (bounded memory) and end up byte-identical to the in-memory run's, with
    the same summary (the switch's completion read back from vehicles.csv in chunks)."""
    over = ["simulation.duration_s=32.0", "traffic.demand_vph=2400"]
    outs = {}
    for stream in ("false", "true"):
        sc = load(COSIM, over + [f"simulation.stream={stream}"])
        assert sc.streams == (stream == "true")
        out = tmp_path / stream
        res = run_cosim(sc, out)
        if stream == "true":  # while it is open: partial files only, nothing in memory
            assert (out / ".vehicles.csv.part").exists() and (out / ".spacing.csv.part").exists()
            assert not (out / "vehicles.csv").exists()
            assert res.run.x.shape[0] * res.run.x.shape[1] <= FLUSH_ROWS  # one chunk
            # read back in small chunks (phases spanning chunk borders): the same answer
            assert res.switch_completion(chunk_rows=404) == res.switch_completion()
        else:
            switch = res.switch_completion()
        res.write(out)
        outs[stream] = out
    assert switch == res.switch_completion() and any(p["completed_after_s"] for p in switch)
    names = sorted(p.name for p in outs["false"].iterdir() if p.suffix == ".csv")
    assert {"vehicles.csv", "events.csv", "spacing.csv"} <= set(names)
    for name in names:
        assert (outs["true"] / name).read_bytes() == (outs["false"] / name).read_bytes(), name
    assert not list(outs["true"].glob(".*.part"))
    a, b = (json.loads((outs[k] / "summary.json").read_text()) for k in ("false", "true"))
    assert a["sumo"] == b["sumo"] and a["metrics"] == b["metrics"]


@pytest.mark.sumo
def test_numeric_depart_speed_reaches_sumo_in_mps(tmp_path):
    """traffic.depart_speed = 25.0 (a number, as the README allows) once failed every SUMO
    run with a ValueError traceback in the route writer."""
    sc = load(COSIM, ["traffic.depart_speed=25.0"])
    routes, _, _ = write_inputs(sc, tmp_path)
    flows = ET.parse(routes).getroot().findall("flow")
    assert flows and {float(f.get("departSpeed")) for f in flows} == {25.0}


@pytest.mark.parametrize("which", ["default_run", "unsupervised_run"])
def test_the_paper_formation_never_drives_backwards(which, request):
    from conftest import backward_steps

    out, _ = request.getfixturevalue(which)
    assert backward_steps(out / "sumo" / "fcd.xml", {"AV1", "AV2", "AV3", "AV4"}) == []
