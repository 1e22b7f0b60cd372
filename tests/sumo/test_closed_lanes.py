"""Lanes closed to cars (SUMO's allow / disallow): a road whose rightmost lane is a
sidewalk, built by netconvert from an edge with ``sidewalkWidth`` the way OSM imports
come out. No formation slot, reference lane or package traffic lands on the sidewalk:
what would is refused before SUMO starts, naming the vehicle and the lane."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import ROOT
from sumo_testnet import netconvert, pair_in_demand
from sumo_formation import load
from sumo_formation.errors import ScenarioError
from sumo_formation.sumo.road import RoadFrame

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def sidewalk_net(tmp_path_factory) -> Path:
    return netconvert(
        tmp_path_factory.mktemp("sidewalk"), "sw",
        '<nodes><node id="n0" x="0" y="0" type="priority"/>'
        '<node id="n1" x="1500" y="0" type="priority"/>'
        '<node id="n2" x="3000" y="0" type="priority"/></nodes>',
        '<edges><edge id="a" from="n0" to="n1" numLanes="3" speed="13.89" width="3.5" '
        'sidewalkWidth="2.0"/><edge id="b" from="n1" to="n2" numLanes="3" speed="13.89" '
        'width="3.5" sidewalkWidth="2.0"/></edges>')


def scenario(folder: Path, net: Path, body: str) -> Path:
    path = folder / "mine.toml"
    path.write_text(body.replace("NET", str(net)))
    return path


PAPER_ON_IT = f"""extends = "{ROOT / 'scenarios' / 'paper.toml'}"
name = "paper-sidewalk"
[road]
network = "NET"
route = ["a", "b"]
reference_lane = 2
start_m = 200.0
"""


def test_the_frame_knows_the_sidewalk(sidewalk_net):
    frame = RoadFrame.from_net(sidewalk_net, ["a", "b"], 2)
    assert [lanes.closed for lanes in frame.edge_lanes] == [((0, 'allow="pedestrian"'),)] * 2


def test_a_slot_on_the_sidewalk_is_refused_naming_vehicle_and_lane(tmp_path, sidewalk_net):
    path = scenario(tmp_path, sidewalk_net, PAPER_ON_IT)
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "validate", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert ("vehicles.1.position_m: vehicle AV2 starts off the road: at route position "
            "230.0 m" in proc.stderr)
    assert "on lane 'a_0', closed to passenger vehicles (allow=\"pedestrian\")" in proc.stderr


def test_the_sidewalk_as_reference_lane_is_refused(tmp_path, sidewalk_net):
    path = scenario(tmp_path, sidewalk_net, PAPER_ON_IT.replace("reference_lane = 2",
                                                                "reference_lane = 0"))
    with pytest.raises(ScenarioError, match=r"road.reference_lane: reference lane 0 \(a_0\) "
                       r"is closed to passenger vehicles \(allow=\"pedestrian\"\)"):
        load(path)


def test_formations_and_the_packages_traffic_keep_off_the_sidewalk(tmp_path, sidewalk_net):
    from sumo_formation.sumo.cosim import run_cosim

    path = pair_in_demand(tmp_path / "mine.toml", sidewalk_net, ["a", "b"], reference_lane=1,
                          record_interval_s=0.5, traffic="enabled = true\ndemand_vph = 1500.0",
                          stations_m=(100.0, 1000.0), cruise_mps=12.0)
    res = run_cosim(load(path), tmp_path / "out")
    assert res.status == "finished", res.message
    trips = ET.parse(tmp_path / "out" / "sumo" / "tripinfo.xml").getroot()
    lanes = {t.get("departLane") for t in trips.iter("tripinfo")}
    assert lanes and not any(lane.endswith("_0") for lane in lanes), lanes
    fcd = ET.parse(tmp_path / "out" / "sumo" / "fcd.xml").getroot()
    on = {v.get("lane") for v in fcd.iter("vehicle") if v.get("id", "").startswith("F")}
    assert on and not any(lane.endswith("_0") for lane in on), on
    from conftest import backward_steps

    assert backward_steps(tmp_path / "out" / "sumo" / "fcd.xml", ("F",)) == []


def test_the_figures_draw_no_sidewalk_as_road(sidewalk_net):
    """The plots drew the sidewalk as a road lane: the road's lines and surfaces now
    cover the lanes open to cars only."""
    from sumo_formation.plots.readers import road_lines

    summary = {"scenario": {"road": {"network": str(sidewalk_net), "route": ["a", "b"],
                                     "reference_lane": 1, "start_m": 0.0}}}
    road = road_lines(summary)
    frame = RoadFrame.from_net(sidewalk_net, ["a", "b"], 1)
    sidewalk_right = frame.lane_centres_d[0] - 1.0  # its outer edge, 2 m wide
    assert road.bottom > sidewalk_right + 1.9  # the road's right edge: lane 1's
    assert road.bottom == pytest.approx(frame.lane_centres_d[1] - 1.75, abs=1e-6)
    assert len(road.centres) == 3
