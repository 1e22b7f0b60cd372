"""sumo/netread.py: the partial network reader against sumolib, gzip, broken files, cache."""

from __future__ import annotations

import gzip
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import sumolib

from sumo_formation.errors import ScenarioError
from sumo_formation.sumo import netread
from sumo_formation.sumo.detectors import read_route_lanes
from sumo_formation.sumo.road import RoadFrame
from sumo_testnet import netconvert

ROOT = Path(__file__).resolve().parents[2]
NETS = ROOT / "networks"
ROUTE = ["e0", "e1", "e2", "e3"]
HAMBURG = Path("/work/shared/real/tavf-hamburg/network.net.xml.gz")


@pytest.fixture(scope="module")
def junction_net(tmp_path_factory) -> Path:
    """Three lanes of 3.2 m through a junction that bends 11 deg, with internal lanes."""
    net = netconvert(
        tmp_path_factory.mktemp("junction"), "j",
        '<nodes><node id="a" x="0" y="0" type="priority"/>'
        '<node id="b" x="300" y="0" type="priority"/>'
        '<node id="c" x="600" y="60" type="priority"/></nodes>',
        '<edges><edge id="e0" from="a" to="b" numLanes="3" speed="30" width="3.2"/>'
        '<edge id="e1" from="b" to="c" numLanes="3" speed="30" width="3.2"/></edges>')
    assert ':b_' in net.read_text()  # internal lanes
    return net


@pytest.fixture(autouse=True)
def _fresh_cache():
    netread.clear_cache()
    yield
    netread.clear_cache()


def _frames(monkeypatch, net, route, ref, tol):
    """The frame from netread and the frame from sumolib.net.readNet(withInternal=True)."""
    ours = RoadFrame.from_net(net, route, ref, 7.0, check_lanes_tol_m=tol)
    with monkeypatch.context() as m:
        m.setattr(netread, "load_net",
                  lambda p, r: sumolib.net.readNet(os.fspath(p), withInternal=True))
        theirs = RoadFrame.from_net(net, route, ref, 7.0, check_lanes_tol_m=tol)
    return ours, theirs


def _same(a: RoadFrame, b: RoadFrame) -> None:
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.lane_widths_m, b.lane_widths_m)
    assert np.array_equal(a.edge_start_path_m, b.edge_start_path_m)
    assert a.route_edges == b.route_edges


@pytest.mark.parametrize("name", ["straight", "curved"])
@pytest.mark.parametrize("ref", [0, 2, 3])
def test_frame_as_sumolib_bundled(monkeypatch, name, ref):
    _same(*_frames(monkeypatch, NETS / f"{name}.net.xml", ROUTE, ref, 1e-3))


@pytest.mark.parametrize("ref", [0, 1, 2])
def test_frame_as_sumolib_through_a_junction(monkeypatch, junction_net, ref):
    ours, theirs = _frames(monkeypatch, junction_net, ["e0", "e1"], ref, None)
    _same(ours, theirs)
    assert len(ours.points) > 4  # the internal lane's shape is in the path
    assert np.allclose(ours.lane_widths_m, 3.2)


@pytest.mark.skipif(not HAMBURG.is_file(), reason="no /work/shared/real")
@pytest.mark.parametrize("route", [["538341579#0"], ["139083714#3", "139083723#0"]])
def test_frame_as_sumolib_hamburg(monkeypatch, route):
    for ref in range(2):
        ours, theirs = _frames(monkeypatch, HAMBURG, route, ref, None)
        _same(ours, theirs)
        assert np.allclose(ours.lane_widths_m, 3.2)


def test_api_subset_as_sumolib(junction_net):
    ours = netread.read_net(junction_net, ["e0", "e1"])
    theirs = sumolib.net.readNet(str(junction_net), withInternal=True)
    for eid in ("e0", "e1"):
        a, b = ours.getEdge(eid), theirs.getEdge(eid)
        assert (a.getID(), a.getLaneNumber(), a.getFromNode().getID(), a.getToNode().getID()) \
            == (b.getID(), b.getLaneNumber(), b.getFromNode().getID(), b.getToNode().getID())
        for la, lb in zip(a.getLanes(), b.getLanes()):
            assert (la.getID(), la.getIndex(), la.getWidth(), la.getSpeed(), la.getLength()) \
                == (lb.getID(), lb.getIndex(), lb.getWidth(), lb.getSpeed(), lb.getLength())
            assert la.getShape().shape[1] == 2
            assert np.array_equal(la.getShape(), np.asarray(lb.getShape()))
            assert la.getEdge() is a
            assert sorted((c.getToLane().getID(), c.getViaLaneID()) for c in la.getOutgoing()) \
                == sorted((c.getToLane().getID(), c.getViaLaneID()) for c in lb.getOutgoing())
            for c in la.getOutgoing():
                via = ours.getLane(c.getViaLaneID())
                assert np.array_equal(via.getShape(), np.asarray(
                    theirs.getLane(c.getViaLaneID()).getShape()))
    assert not ours.hasEdge("nope")
    with pytest.raises(KeyError):
        ours.getLane("nope_0")
    loc = ours.getLocation()
    assert loc.net_offset == tuple(theirs.getLocationOffset())
    assert list(loc.conv_boundary) == list(theirs.getBoundary())
    assert loc.proj_parameter == "!"


@pytest.mark.parametrize("name", ["plain.net.xml", "zipped.net.xml.gz", "zipped-no-gz-name.xml"])
def test_gzip_told_by_magic_bytes(tmp_path, monkeypatch, junction_net, name):
    target = tmp_path / name
    if name.startswith("zipped"):
        with open(junction_net, "rb") as src, gzip.open(target, "wb") as dst:
            shutil.copyfileobj(src, dst)
        assert netread.is_gzip(target)
    else:
        shutil.copy(junction_net, target)
        assert not netread.is_gzip(target)
    for ref in (0, 2):
        a = RoadFrame.from_net(target, ["e0", "e1"], ref, check_lanes_tol_m=None)
        b = RoadFrame.from_net(junction_net, ["e0", "e1"], ref, check_lanes_tol_m=None)
        _same(a, b)
    assert read_route_lanes(target, ["e0", "e1"]).equals(read_route_lanes(junction_net,
                                                                          ["e0", "e1"]))


def _gz(path: Path, data: bytes) -> Path:
    path.write_bytes(gzip.compress(data))
    return path


@pytest.mark.parametrize("kind", ["truncated", "garbage", "bad-xml", "not-a-net", "empty"])
def test_broken_files_refused(tmp_path, kind):
    plain = (NETS / "straight.net.xml").read_bytes()
    p = tmp_path / f"{kind}.net.xml.gz"
    if kind == "truncated":
        p.write_bytes(gzip.compress(plain)[:300])
        match = "gzip"
    elif kind == "garbage":
        p.write_bytes(b"\x1f\x8b" + os.urandom(500))
        match = "gzip"
    elif kind == "bad-xml":
        _gz(p, plain[: len(plain) // 2])
        match = "XML"
    elif kind == "not-a-net":
        _gz(p, b"<routes><vType id='a'/></routes>")
        match = "root element <routes>"
    else:
        p.write_bytes(b"")
        match = "XML|empty"
    with pytest.raises(ValueError, match=match) as info:
        netread.read_net(p, ROUTE)
    assert isinstance(info.value, netread.NetReadError)
    assert str(p) in str(info.value)
    with pytest.raises(ValueError, match=match):
        RoadFrame.from_net(p, ROUTE, 2)
    with pytest.raises(ValueError, match=match):
        read_route_lanes(p, ROUTE)


def test_broken_network_is_the_scenarios_road_network_error(tmp_path):
    from sumo_formation.sumo.checks import load

    p = tmp_path / "trunc.net.xml.gz"
    p.write_bytes(gzip.compress((NETS / "straight.net.xml").read_bytes())[:300])
    with pytest.raises(ScenarioError) as info:
        load(ROOT / "scenarios" / "paper.toml", [f"road.network={str(p)!r}"])
    assert "road.network" in str(info.value) and "gzip" in str(info.value)


def test_cache_one_read_per_file_and_route(tmp_path):
    p = tmp_path / "s.net.xml"
    shutil.copy(NETS / "straight.net.xml", p)
    a = netread.load_net(p, ROUTE)
    assert netread.load_net(str(p), tuple(ROUTE)) is a
    assert netread.load_net(p, ["e1"]) is a  # held by the longer route's read
    RoadFrame.from_net(p, ROUTE, 2)
    read_route_lanes(p, ROUTE)
    read_route_lanes(p, ROUTE[:1])
    assert netread.cache_stats()["reads"] == 1
    assert netread.load_net(p, ["e0", "nope"]) is not a  # another route: read again
    assert netread.cache_stats()["reads"] == 2
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # the file changed
    assert netread.load_net(p, ROUTE) is not a
    assert netread.cache_stats()["reads"] == 3
