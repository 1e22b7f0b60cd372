"""Networks written by netconvert before SUMO 1.0 (the RiLSA and Braunschweig examples
and the Spreewaldring track that ship inside the eclipse-sumo wheel, SUMO 0.13 and 0.27,
EPL-2.0 like SUMO): their lanes, 3.2 m wide by the file, lie 3.3 m apart, where SUMO
drives them. The road frame takes the lanes where their shapes put them (sidewalks and
VIP-only lanes included, closed to the formation); a formation drives SUMO's lane
centres."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from sumo_testnet import pair_in_demand
from sumo_formation.sumo.road import RoadFrame
from sumo_formation.sumo.session import sumo_binary

pytestmark = pytest.mark.sumo

TOOLS = sumo_binary().resolve().parents[1] / "tools"
OLD = {"rilsa1": TOOLS / "sumolib/scenario/scenarios/RiLSA1/rilsa1.net.xml",
       "rilsa-example1": TOOLS / "sumolib/scenario/scenarios/RealWorld/RiLSA_example1/net.net.xml",
       "bs3d": TOOLS / "game/bs3d/bs.net.xml",
       "spreewaldring": TOOLS / "game/racing/spreewaldring.net.xml"}


@pytest.mark.parametrize("name", sorted(OLD))
def test_every_multi_lane_edge_of_an_old_network_is_a_road(name):
    import sumolib

    path = OLD[name]
    root = ET.parse(path).getroot()
    assert float(root.get("version")) < 1.0  # written by an old netconvert
    net = sumolib.net.readNet(str(path))
    edges = [e for e in net.getEdges() if e.getLaneNumber() >= 2
             and e.getFunction() != "internal" and e.getLength() > 30]
    assert edges
    from sumo_formation.sumo.netread import load_net

    sub = load_net(path, [e.getID() for e in edges])
    tried = 0
    for e in edges:
        open_ = [ln.getIndex() for ln in sub.getEdge(e.getID()).getLanes()
                 if ln.allows("passenger")]
        if not open_:  # no lane for cars (the racing track's VIP lanes): refused
            with pytest.raises(ValueError, match="is closed to passenger vehicles"):
                RoadFrame.from_net(path, [e.getID()], 0)
            continue
        tried += 1
        frame = RoadFrame.from_net(path, [e.getID()], open_[0])
        for lane in e.getLanes():  # each lane's shape on its frame lane's centre
            shape = np.asarray(lane.getShape())
            s, d = (np.asarray(a) for a in frame.to_road(shape[:, 0], shape[:, 1]))
            # along the reference lane's own length (a loop's far side, and a shape
            # longer than the length the file gives the lane, project beyond it)
            on = (s >= -1e-6) & (s <= e.getLane(0).getLength() + 1e-6)
            centre = frame.lane_centre_d(lane.getIndex())
            assert (np.abs(d[on] - centre) < 0.1).all(), (e.getID(), lane.getID())
    assert tried or name == "spreewaldring"


def test_lanes_spaced_apart_from_their_widths():
    frame = RoadFrame.from_net(OLD["rilsa-example1"], ["wm"], 0)
    widths = [float(ln.get("width", 3.2))
              for ln in ET.parse(OLD["rilsa-example1"]).getroot().iter("lane")
              if ln.get("id", "").startswith("wm_")]
    assert widths == [3.2, 3.2] or not widths  # the file's widths (or SUMO's default)
    np.testing.assert_allclose(frame.lane_centres_d, [0.0, 3.3])
    assert frame.lane_index_at(np.array([1.64, 1.66, 3.3])).tolist() == [0, 1, 1]


def test_a_network_whose_lanes_are_truly_off_is_refused_with_the_repair(tmp_path):
    """A lane bent away from its neighbours (not parallel, not evenly spaced): refused,
    naming the edge and the lane, with the netconvert call that rewrites lane shapes."""
    src = Path(__file__).resolve().parents[2] / "networks" / "straight.net.xml"
    text = src.read_text().replace('shape="0.000000,2.500000 500.000000,2.500000"',
                                   'shape="0.000000,2.500000 500.000000,3.500000"')
    bad = tmp_path / "bent.net.xml"
    bad.write_text(text)
    with pytest.raises(ValueError, match=r"edge 'e0': lane 'e0_2'.*netconvert -s .*bent.net.xml -o"):
        RoadFrame.from_net(bad, ["e0"], 0)


def test_a_formation_drives_the_old_lanes_centres(tmp_path):
    from sumo_formation import load
    from sumo_formation.sumo import detectors as det
    from sumo_formation.sumo.cosim import run_cosim

    scen = pair_in_demand(tmp_path / "old.toml", OLD["rilsa-example1"], ["wm"],
                          duration_s=12.0, record_interval_s=0.5, sumo="warmup_s = 2.0",
                          stations_m=(50.0, 300.0), cruise_mps=10.0, at_s=0.5)
    res = run_cosim(load(scen), tmp_path / "out")
    assert res.status == "finished", res.message
    fcd = det.read_fcd(tmp_path / "out" / "sumo" / "fcd.xml", ids=["F0.0", "F0.1"])
    assert len(fcd) > 50
    frame = RoadFrame.from_net(OLD["rilsa-example1"], ["wm"], 0)
    _, d = frame.to_road(fcd.x_m.to_numpy(), fcd.y_m.to_numpy())
    assert (fcd.lane == "wm_1").all()
    from conftest import backward_steps

    assert backward_steps(tmp_path / "out" / "sumo" / "fcd.xml", ("F",)) == []
    assert np.abs(np.asarray(d) - 3.3).max() < 0.05  # SUMO's lane 1, not a 3.2 m spacing
