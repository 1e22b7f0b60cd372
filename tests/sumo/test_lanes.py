"""Real geometry: lanes millimetres off their nominal offset, lanes of other widths,
lanes added and dropped along the route, gzipped networks; the lane mapping of a
scenario's lateral coordinates; the on-road check before SUMO starts."""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from sumo_formation import load
from sumo_formation.errors import ScenarioError
from sumo_formation.sumo import lanes
from sumo_formation.sumo.road import RoadFrame

ROOT = Path(__file__).resolve().parents[2]
NETS = ROOT / "networks"
PAPER = ROOT / "scenarios" / "paper.toml"
HAMBURG = NETS / "tavf-hamburg" / "network.net.xml.gz"
MOTORWAY = NETS / "motorway.net.xml"
ROUTE = ["e0", "e1", "e2", "e3"]


def perturbed(tmp_path: Path, dy: float, lane: str = "e1_0") -> Path:
    """straight.net.xml with one lane's shape moved sideways by ``dy`` [m]."""
    text = (NETS / "straight.net.xml").read_text()

    def move(m):
        pts = [tuple(map(float, p.split(","))) for p in m.group(2).split()]
        return m.group(1) + " ".join(f"{x:.2f},{y + dy:.4f}" for x, y in pts) + '"'

    text, n = re.subn(rf'(<lane id="{lane}"[^>]*shape=")([^"]+)"', move, text)
    assert n == 1
    out = tmp_path / "perturbed.net.xml"
    out.write_text(text)
    return out


def test_lanes_millimetres_off_are_followed(tmp_path):
    frame = RoadFrame.from_net(perturbed(tmp_path, 0.006), ROUTE, 2, 500.0)
    ref = RoadFrame.from_net(NETS / "straight.net.xml", ROUTE, 2, 500.0)
    np.testing.assert_array_equal(frame.lane_centres_d, ref.lane_centres_d)


def test_a_lane_the_frame_cannot_follow_is_refused_naming_the_edge(tmp_path):
    with pytest.raises(ValueError, match=r"edge 'e1': lane 'e1_0' lies at d = -9\.5"):
        RoadFrame.from_net(perturbed(tmp_path, 0.5), ROUTE, 2, 500.0)


def test_gzipped_network_gives_the_same_frame(tmp_path):
    gz = tmp_path / "straight.net.xml.gz"
    with open(NETS / "straight.net.xml", "rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    a = RoadFrame.from_net(NETS / "straight.net.xml", ROUTE, 2, 500.0)
    b = RoadFrame.from_net(gz, ROUTE, 2, 500.0)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.edge_start_path_m, b.edge_start_path_m)


def test_lane_added_and_dropped_along_the_route():
    """The motorway's acceleration lane: SUMO index 0 on 'merge' shifts the main lanes'
    indices; the reference lane is followed through its connections."""
    frame = RoadFrame.from_net(MOTORWAY, ["main0", "merge", "main1"], 0, 0.0)
    assert [e.ref_index for e in frame.edge_lanes] == [0, 1, 0]
    merge = frame.edge_lanes[1]
    np.testing.assert_allclose(merge.centres_d, [-3.75, 0.0, 3.75, 7.5])
    s_merge = frame.edge_start_s("merge") + 10.0
    assert frame.lanes_at(s_merge).lane_at(-3.75) == 0
    assert frame.lanes_at(100.0).lane_at(-3.75) is None


def test_the_lane_map_on_3_2_m_lanes():
    frame = RoadFrame.from_net(HAMBURG, ["538341579#0"], 2, 100.0)
    sc = load(PAPER, [f'road.network="{HAMBURG}"', 'road.route=["538341579#0"]',
                      "road.start_m=100", "detectors.stations_m=[200.0, 600.0]"])
    lm = lanes.lane_map(sc, frame)
    assert not lm.identity and lm.linear
    assert [lm.d(y) for y in (5.0, 0.0, -2.5, -5.0, -10.0)] == pytest.approx(
        [3.2, 0.0, -1.6, -3.2, -6.4])
    mapped = lanes.to_network(sc, frame)
    assert mapped.road.frame_lane_width_m == 0.0
    assert [v.position_m[1] for v in mapped.vehicles] == pytest.approx(
        [v.position_m[1] * 0.64 for v in sc.vehicles])
    assert lanes.to_network(mapped, frame) is mapped  # idempotent


def test_bundled_roads_are_mapped_by_the_identity():
    sc = load(PAPER)
    frame = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                               sc.road.start_m)
    assert lanes.to_network(sc, frame) is sc
    assert "frame_lane_width_m" not in sc.to_dict()["road"]  # summary.json as before


def test_hamburg_metres_on_the_network_are_refused_off_the_road():
    over = [f'road.network="{HAMBURG}"', 'road.route=["538341579#0"]', "road.start_m=100",
            "detectors.stations_m=[200.0, 600.0]", "road.frame_lane_width_m=0"]
    with pytest.raises(ScenarioError) as info:
        load(PAPER, over)
    assert info.value.key == "vehicles.1.position_m"
    assert "AV2 starts off the road" in info.value.problem
    assert "lateral -9.90 m" in info.value.problem


def test_a_route_too_short_for_the_run_is_refused():
    with pytest.raises(ScenarioError) as info:
        load(PAPER, ["road.start_m=3800"])
    assert info.value.key == "road.start_m"
    assert "too short" in info.value.problem and "t = " in info.value.problem


def test_a_four_lane_formation_on_three_lanes_is_refused():
    over = [f'road.network="{MOTORWAY}"', 'road.route=["main0", "merge", "main1"]',
            "road.reference_lane=1", "road.start_m=200", "detectors.stations_m=[100.0]",
            "traffic.enabled=false"]
    with pytest.raises(ScenarioError) as info:
        load(PAPER, over)
    assert "off the road" in info.value.problem or "leaves the road" in info.value.problem


MOTORWAY_SLOTS = [
    f'road.network="{MOTORWAY}"', 'road.route=["main0", "merge", "main1"]',
    "road.reference_lane=0", "detectors.stations_m=[100.0]", "traffic.enabled=false",
    "simulation.duration_s=8.0", "sumo.warmup_s=1.0",
    # two vehicles at 10 m/s, the second one lane right of the reference lane: the
    # acceleration lane, which exists on 'merge' only
    'vehicles=[{id = "A", mass_kg = 1500.0, position_m = [0.0, 0.0], velocity_mps = [10.0, 0.0]},'
    ' {id = "B", mass_kg = 1500.0, position_m = [-10.0, -5.0], velocity_mps = [10.0, 0.0]}]',
    'leader.segments=[{t_start_s = 0.0, x_m = [0.0, 10.0], y_m = [0.0]}]',
    'formation=[{t_s = 0.0, offsets_m = [[0.0, 0.0], [-10.0, -5.0]]}]',
]


def test_on_the_motorway_a_slot_in_the_acceleration_lane_is_refused_before_it_begins():
    with pytest.raises(ScenarioError) as info:
        load(PAPER, MOTORWAY_SLOTS + ["road.start_m=1200"])
    assert info.value.key == "vehicles.1.position_m"
    assert "edge 'main0'" in info.value.problem


@pytest.mark.sumo
def test_on_the_motorway_a_slot_in_the_acceleration_lane_runs_where_it_exists(tmp_path):
    from sumo_formation.sumo.cosim import run_cosim

    sc = load(PAPER, MOTORWAY_SLOTS + ["road.start_m=1530"])
    res = run_cosim(sc, tmp_path)
    res.write(tmp_path)
    assert res.run.status == "finished", res.run.message
    import pandas as pd

    fcd = pd.read_csv(tmp_path / "vehicles.csv")
    b = fcd[fcd.vehicle == "B"]
    assert np.abs(b.y_m - (-3.75)).max() < 0.05  # in the acceleration lane's centre


def test_the_lane_map_on_lanes_of_different_widths_is_continuous_lane_by_lane():
    lm = lanes.LaneMap(5.0, 1, np.array([-3.0, 0.0, 3.5]), np.array([3.0, 3.0, 4.0]), "e")
    assert not lm.identity and not lm.linear
    # lane centres to lane centres, paper boundaries to real boundaries
    assert [lm.d(y) for y in (-5.0, -2.5, 0.0, 2.5, 5.0)] == pytest.approx(
        [-3.0, -1.5, 0.0, 1.5, 3.5])
    assert lm.slope(5.0) == pytest.approx(0.8) and lm.slope(-5.0) == pytest.approx(0.6)
    assert lm.to_dict()["lanes"][2] == {"index": 2, "y_m": 5.0, "d_m": 3.5, "width_m": 4.0}
    assert lanes.LaneMap(5.0, 1, np.array([-5.0, 0.0, 5.0]), np.full(3, 5.0), "e").to_dict() is None
