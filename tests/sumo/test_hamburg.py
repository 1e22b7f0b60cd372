"""The paper's formation in a real SUMO world: the TAVF Hamburg scenario (OSM-built,
gzipped, 3.2 m lanes, its own .sumocfg and traffic; networks/tavf-hamburg, EPL-2.0),
through `run` with `[sumo] config` and through attach() from a user's own script."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import backward_steps
from sumo_formation import attach, load
from sumo_formation.errors import ScenarioError
from sumo_formation.sumo import detectors as det
from sumo_formation.sumo.cosim import run_cosim
from sumo_formation.sumo.road import RoadFrame
from sumo_formation.sumo.session import sumo_binary

ROOT = Path(__file__).resolve().parents[2]
HAMBURG = ROOT / "scenarios" / "hamburg.toml"
CONFIG = ROOT / "networks" / "tavf-hamburg" / "run_simulation.sumocfg"
IDS = ["AV1", "AV2", "AV3", "AV4"]
SETTLED_S = 45.0  # the switch at 30 s has settled (the paper's Fig. 4)

pytestmark = pytest.mark.sumo


def slot_lanes(frame: RoadFrame, veh: pd.DataFrame) -> pd.Series:
    """The SUMO lane of each sample's slot (its reference), as 'edge_index'."""
    idx = frame.lane_index_at(veh.ref_y_m.to_numpy())
    return pd.Series([f"{e}_{i}" for e, i in zip(frame.edge_id_at(veh.ref_x_m.to_numpy()), idx)],
                     index=veh.index)


def test_hamburg_in_its_own_traffic(tmp_path):
    sc = load(HAMBURG, ["sumo.warmup_s=60.0"])
    res = run_cosim(sc, tmp_path)
    res.write(tmp_path)
    assert res.run.status == "finished", res.run.message
    col = pd.read_csv(tmp_path / "collisions.csv")
    assert not (col.collider.isin(IDS) | col.victim.isin(IDS)).any()
    frame = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                               sc.road.start_m)
    fcd = det.read_fcd(tmp_path / "sumo" / "fcd.xml", ids=IDS)
    assert backward_steps(tmp_path / "sumo" / "fcd.xml", set(IDS)) == []
    t0 = json.loads((tmp_path / "summary.json").read_text())["sumo"]["sumo_start_s"]
    s, d = frame.to_road(fcd.x_m.to_numpy(), fcd.y_m.to_numpy())
    got = pd.DataFrame({"time_s": (fcd.time_s - t0).round(6), "vehicle": fcd.id, "s": s,
                        "d": d, "lane": fcd.lane})
    veh = pd.read_csv(tmp_path / "vehicles.csv")
    veh["time_s"] = veh.time_s.round(6)
    m = got.merge(veh, on=["time_s", "vehicle"], validate="one_to_one")
    assert len(m) == 4 * 501
    assert np.hypot(m.s - m.x_m, m.d - m.y_m).max() < 0.01
    late = m[m.time_s >= SETTLED_S]
    assert (late.lane == slot_lanes(frame, late)).all()
    # the paper's lanes, mapped onto 3.2 m ones: AV2 and AV4 one lane right of AV1, AV3
    assert sorted(late.groupby("vehicle").ref_y_m.first().round(6).tolist()) == [
        -3.2, -3.2, 0.0, 0.0]
    # summary.json records the map
    mapping = json.loads((tmp_path / "summary.json").read_text())["sumo"]["lane_mapping"]
    assert mapping["frame_lane_width_m"] == 5.0 and mapping["reference_lane"] == 2
    assert [lane["y_m"] for lane in mapping["lanes"]] == [-10.0, -5.0, 0.0, 5.0]
    assert [lane["d_m"] for lane in mapping["lanes"]] == pytest.approx([-6.4, -3.2, 0.0, 3.2])


def test_hamburg_in_network_metres_is_refused_before_sumo_starts():
    with pytest.raises(ScenarioError) as info:
        load(HAMBURG, ["road.frame_lane_width_m=0"])
    assert info.value.key == "vehicles.1.position_m"
    assert "AV2 starts off the road" in info.value.problem
    assert "route position 130.0 m, lateral -9.90 m" in info.value.problem


@pytest.mark.parametrize("step", [1.0, 0.1])
def test_attach_to_the_hamburg_scenario_at_its_own_step(tmp_path, step):
    """A user's script: their .sumocfg at their 1 s step (no sublane model: one warning),
    and at 0.1 s; the formation enters after 60 s of their traffic."""
    import libsumo

    libsumo.start([str(sumo_binary("sumo")), "-c", str(CONFIG), "--step-length", str(step),
                   "--log", str(tmp_path / "sumo.log"), "--no-step-log", "--no-warnings"])
    try:
        for _ in range(int(round(60.0 / step))):
            libsumo.simulationStep()
        with pytest.warns(RuntimeWarning, match="sublane"):
            formation = attach(HAMBURG, libsumo)
        while formation.active:
            libsumo.simulationStep()
        assert formation.result.status == "finished", formation.result.message
        x = formation.result.x[formation.result.n_recorded - 1]
        pos = np.array([libsumo.vehicle.getPosition(v) for v in IDS])
        s, d = formation.road.to_road(pos[:, 0], pos[:, 1])
        assert np.abs(s - x[:, 0]).max() < 0.01 and np.abs(d - x[:, 1]).max() < 0.01
        lanes = [libsumo.vehicle.getLaneID(v) for v in IDS]
        ref = formation.result.ref[formation.result.n_recorded - 1]
        want = [f"538341579#0_{i}" for i in formation.road.lane_index_at(ref[:, 1])]
        assert lanes == want
        out = formation.write(tmp_path / "mine")
        assert {"vehicles.csv", "summary.json", "supervisor.csv"} <= {p.name for p in out.iterdir()}
    finally:
        libsumo.close()


def test_a_sumocfg_given_as_the_scenario_says_where_it_goes(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", str(CONFIG),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "a SUMO configuration, not a scenario" in proc.stderr
    assert "[sumo] config" in proc.stderr
    assert not (tmp_path / "o").exists()
