"""sumo_formation.sumo.road: the road frame (s, d) on the committed networks."""

from __future__ import annotations

import ast
import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sumolib = pytest.importorskip("sumolib")

from sumo_formation.sumo.road import (  # noqa: E402
    RoadFrame,
    heading_to_sumo_angle_deg,
    sumo_angle_to_heading_rad,
)

ROOT = Path(__file__).resolve().parents[1]
NET_DIR = ROOT / "networks"
ROUTE = ["e0", "e1", "e2", "e3"]
REF_LANE = 2
S0 = 500.0  # formation start (paper x = 0) at the start of e1
LANE_D = {3: 5.0, 2: 0.0, 1: -5.0, 0: -10.0}
NETS = ("straight", "curved")


def _net(name: str) -> str:
    return str(NET_DIR / f"{name}.net.xml")


@pytest.fixture(scope="module", params=NETS)
def frame(request) -> RoadFrame:
    return RoadFrame.from_net(_net(request.param), ROUTE, REF_LANE, s_origin_m=S0)


_FRAMES = {name: RoadFrame.from_net(_net(name), ROUTE, REF_LANE, s_origin_m=S0)
           for name in NETS}


# --------------------------------------------------------------------------- basics


def test_from_net_basic(frame):
    assert frame.ref_lane_index == REF_LANE
    assert frame.n_lanes == 4
    assert frame.route_edges == tuple(ROUTE)
    assert frame.s_origin_m == S0
    assert frame.length_m == pytest.approx(4000.0, abs=2e-3)
    assert frame.s_min == -S0
    assert frame.s_max == pytest.approx(frame.length_m - S0)
    np.testing.assert_array_equal(frame.lane_widths_m, [5.0] * 4)
    np.testing.assert_array_equal(frame.lane_centres_d, [-10.0, -5.0, 0.0, 5.0])
    np.testing.assert_array_equal(frame.lane_bounds_d, [-12.5, -7.5, -2.5, 2.5, 7.5])
    assert "RoadFrame" in repr(frame)


def test_straight_origin_and_edges():
    f = _FRAMES["straight"]
    np.testing.assert_array_equal(f.edge_start_path_m, [0.0, 500.0, 1500.0, 2500.0])
    assert f.edge_start_s("e1") == 0.0
    assert f.edge_start_s("e0") == -S0
    x, y, h = f.to_xy(0.0, 0.0)  # paper x = 0 on the reference lane: start of e1_2
    assert (float(x), float(y), float(h)) == (500.0, 2.5, 0.0)
    x, y, _ = f.to_xy(-S0, -10.0)  # start of e0_0
    assert (float(x), float(y)) == (0.0, -7.5)
    ids = f.edge_id_at([-S0, -1.0, 0.0, 999.9, 1000.0, 1999.0, 3499.0, 5000.0])
    assert list(ids) == ["e0", "e0", "e1", "e1", "e2", "e2", "e3", "e3"]


def test_curved_edge_starts():
    f = _FRAMES["curved"]
    np.testing.assert_allclose(f.edge_start_path_m,
                               [0.0, 500.0, 500.0 + 996.875, 500.0 + 996.875 + 1003.125],
                               atol=2e-3)
    net = sumolib.net.readNet(_net("curved"))
    for eid in ROUTE:  # the start of each lane-2 shape is at s = edge_start_s
        x0, y0 = net.getEdge(eid).getLane(REF_LANE).getShape()[0]
        s, d = f.to_road(x0, y0)
        assert float(s) == pytest.approx(f.edge_start_s(eid), abs=2e-5)
        assert abs(float(d)) < 2e-5


def test_partial_route_starts_at_its_first_edge():
    f = RoadFrame.from_net(_net("straight"), ["e1", "e2"], REF_LANE)
    assert f.length_m == 2000.0
    x, y, _ = f.to_xy(0.0, 0.0)
    assert (float(x), float(y)) == (500.0, 2.5)


def test_from_net_errors():
    with pytest.raises(ValueError):
        RoadFrame.from_net(_net("straight"), ["e0", "nope"], REF_LANE)
    with pytest.raises(ValueError):
        RoadFrame.from_net(_net("straight"), ["e0", "e2"], REF_LANE)  # not consecutive
    with pytest.raises(ValueError):
        RoadFrame.from_net(_net("straight"), ROUTE, 4)
    with pytest.raises(ValueError):
        RoadFrame.from_net(_net("straight"), [], REF_LANE)


def test_road_module_uses_no_sumo_runtime():
    tree = ast.parse((ROOT / "sumo_formation" / "sumo" / "road.py").read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert not imported & {"traci", "libsumo", "sumo"}
    assert "netread" in imported  # the network through sumo/netread.py (no sumolib needed)


# --------------------------------------------------------------------------- round trips


def _grid(f: RoadFrame, ds: float = 0.37):
    s = np.arange(f.s_min - 20.0, f.s_max + 20.0, ds)
    d = np.linspace(-15.0, 15.0, 31)
    return np.meshgrid(s, d, indexing="ij")


def test_round_trip_grid(frame):
    S, D = _grid(frame)
    X, Y, _ = frame.to_xy(S, D)
    s2, d2 = frame.to_road(X, Y)
    assert s2.shape == S.shape and d2.shape == S.shape
    # measured: ~5e-13 m on both networks
    assert np.max(np.abs(s2 - S)) < 1e-9
    assert np.max(np.abs(d2 - D)) < 1e-9


def test_round_trip_at_vertices(frame):
    """Exactly at the polyline vertices (the kinks) and half-way between."""
    p = frame.path_pos_m
    S = np.concatenate([p, 0.5 * (p[1:] + p[:-1])]) - frame.s_origin_m
    S, D = np.meshgrid(S, [-15.0, -10.0, -5.0, -1e-3, 0.0, 1e-3, 5.0, 15.0], indexing="ij")
    X, Y, _ = frame.to_xy(S, D)
    s2, d2 = frame.to_road(X, Y)
    assert np.max(np.abs(s2 - S)) < 1e-9
    assert np.max(np.abs(d2 - D)) < 1e-9


@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(NETS),
       u=st.floats(0.0, 1.0),
       d=st.floats(-15.0, 15.0))
def test_round_trip_property(name, u, d):
    f = _FRAMES[name]
    s = f.s_min - 30.0 + u * (f.s_max - f.s_min + 60.0)
    x, y, _ = f.to_xy(s, d)
    s2, d2 = f.to_road(x, y)
    assert abs(float(s2) - s) < 1e-9
    assert abs(float(d2) - d) < 1e-9


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(NETS), u=st.floats(0.0, 1.0),
       dx=st.floats(-10.0, 10.0), dy=st.floats(-10.0, 10.0))
def test_inverse_round_trip_property(name, u, dx, dy):
    """to_xy(to_road(X, Y)) == (X, Y) for points near the path."""
    f = _FRAMES[name]
    s = f.s_min + u * (f.s_max - f.s_min)
    x0, y0, _ = f.to_xy(s, -2.5)
    x, y = float(x0) + dx, float(y0) + dy
    s2, d2 = f.to_road(x, y)
    x2, y2, _ = f.to_xy(s2, d2)
    assert math.hypot(float(x2) - x, float(y2) - y) < 1e-9


def test_d_is_distance_to_reference_polyline(frame):
    """|d| is the Euclidean distance to the reference polyline (within the tube).

    Exact except in the thin wedges outside each kink, where the nearest polyline
    point is the vertex: there the distance exceeds |d| by at most |d| kink^2 / 8
    (15 m * (2.5 mrad)^2 / 8 = 1.2e-5 m on the curved net).
    """
    rng = np.random.default_rng(1)
    S = rng.uniform(frame.s_min + 1.0, frame.s_max - 1.0, 400)
    D = rng.uniform(-15.0, 15.0, 400)
    X, Y, _ = frame.to_xy(S, D)
    a, b = frame.points[:-1], frame.points[1:]
    ab = b - a
    q = np.stack([X, Y], axis=1)
    t = ((np.einsum("pk,sk->ps", q, ab) - np.einsum("sk,sk->s", a, ab))
         / np.einsum("sk,sk->s", ab, ab))
    t = np.clip(t, 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(q[:, None] - foot, axis=2).min(axis=1)
    np.testing.assert_allclose(dist, np.abs(D), atol=1.5e-5)
    assert np.median(np.abs(dist - np.abs(D))) < 1e-9


def test_broadcasting_and_scalars(frame):
    s = np.linspace(0.0, 100.0, 3)[:, None]
    d = np.array([-10.0, -5.0, 0.0, 5.0])[None, :]
    X, Y, H = frame.to_xy(s, d)
    assert X.shape == Y.shape == H.shape == (3, 4)
    s2, d2 = frame.to_road(X, Y)
    assert s2.shape == (3, 4)
    x, y, h = frame.to_xy(1.0, 2.0)
    assert np.ndim(x) == 0 and np.ndim(h) == 0
    s1, d1 = frame.to_road(float(x), float(y))
    assert np.ndim(s1) == 0
    e_s, e_d = frame.to_road(np.empty((0,)), np.empty((0,)))
    assert e_s.shape == (0,) and e_d.shape == (0,)


def test_straight_extension_beyond_ends():
    f = _FRAMES["straight"]
    x, y, h = f.to_xy([f.s_min - 10.0, f.s_max + 10.0], [0.0, -10.0])
    np.testing.assert_allclose(x, [-10.0, 4010.0])
    np.testing.assert_allclose(y, [2.5, -7.5])
    np.testing.assert_allclose(h, [0.0, 0.0])


# --------------------------------------------------------------------------- lanes


@pytest.mark.parametrize("name, tol", [("straight", 1e-6), ("curved", 5e-5)])
def test_sumo_lane_shapes_map_to_lane_centres(name, tol):
    """Every vertex of every SUMO lane shape lies at d = +5, 0, -5, -10 m (index 3..0).

    Straight: exact; curved: within the net's 1e-6 m coordinate resolution amplified
    by netconvert's offsetting (measured 1.4e-5 m).
    """
    f = _FRAMES[name]
    net = sumolib.net.readNet(_net(name))
    for eid in ROUTE:
        for index, d_expected in LANE_D.items():
            shape = np.array(net.getEdge(eid).getLane(index).getShape())
            s, d = f.to_road(shape[:, 0], shape[:, 1])
            assert np.max(np.abs(d - d_expected)) < tol, (eid, index)
            assert np.all(np.diff(s) > 0)
            assert f.lane_centre_d(index) == d_expected
            assert np.all(f.lane_index_at(d) == index)


def test_lane_centre_and_index():
    f = _FRAMES["straight"]
    np.testing.assert_array_equal(f.lane_centre_d(np.array([3, 2, 1, 0])), [5, 0, -5, -10])
    d = np.array([-40.0, -12.5, -10.0, -7.6, -7.5, -5.0, -2.6, -2.5, 0.0, 2.4, 2.5, 5.0,
                  7.5, 40.0])
    expected = [0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 3]
    np.testing.assert_array_equal(f.lane_index_at(d), expected)
    assert f.lane_index_at(np.zeros((2, 3))).shape == (2, 3)
    np.testing.assert_array_equal(f.lane_index_at(f.lane_centre_d(np.arange(4))), range(4))
    with pytest.raises(IndexError):
        f.lane_centre_d(4)
    with pytest.raises(TypeError):
        f.lane_centre_d(1.0)


def test_other_reference_lane():
    f = RoadFrame.from_net(_net("curved"), ROUTE, 0)
    np.testing.assert_array_equal(f.lane_centres_d, [0.0, 5.0, 10.0, 15.0])
    assert f.length_m == pytest.approx(500 + 1000 * (1 + 10 / 800) + 1000 * (1 - 10 / 800)
                                       + 1500, abs=2e-3)


# --------------------------------------------------------------------------- headings


def test_heading_constant_on_straight():
    f = _FRAMES["straight"]
    s = np.linspace(f.s_min - 5.0, f.s_max + 5.0, 1001)
    for d in (-10.0, 0.0, 5.0):
        _, _, h = f.to_xy(s, d)
        assert np.all(h == 0.0)
    np.testing.assert_array_equal(f.curvature(s), 0.0)


def test_sumo_angle_convention():
    np.testing.assert_allclose(heading_to_sumo_angle_deg([0.0, np.pi / 2, np.pi, -np.pi / 2,
                                                          np.pi / 4]),
                               [90.0, 0.0, 270.0, 180.0, 45.0], atol=1e-12)
    a = heading_to_sumo_angle_deg(np.linspace(-10, 10, 1001))
    assert np.all((a >= 0.0) & (a < 360.0))
    h = np.linspace(-np.pi + 1e-9, np.pi, 777)
    np.testing.assert_allclose(sumo_angle_to_heading_rad(heading_to_sumo_angle_deg(h)), h,
                               atol=1e-12)
    assert sumo_angle_to_heading_rad(90.0) == pytest.approx(0.0)
    assert sumo_angle_to_heading_rad(0.0) == pytest.approx(np.pi / 2)


def test_vehicle_going_east_has_sumo_angle_90():
    f = _FRAMES["straight"]
    _, _, h = f.to_xy(100.0, -5.0)
    assert float(f.sumo_angle_deg(h, 10.0, 0.0)) == pytest.approx(90.0, abs=1e-12)
    assert float(f.vehicle_angle_deg(100.0, -5.0, 10.0, 0.0)) == pytest.approx(90.0)
    # drifting left (vd > 0) turns the nose north of east: smaller SUMO angle
    assert float(f.sumo_angle_deg(h, 10.0, 10.0)) == pytest.approx(45.0)
    assert float(f.sumo_angle_deg(h, 10.0, -10.0)) == pytest.approx(135.0)
    assert float(f.vehicle_angle_deg(100.0, -5.0, 10.0, 1.0)) == pytest.approx(
        90.0 - math.degrees(math.atan2(1.0, 10.0)))
    # standing still: path direction
    assert float(f.vehicle_angle_deg(100.0, -5.0, 0.0, 0.0)) == pytest.approx(90.0)
    assert float(f.sumo_angle_deg(h, 0.0, 0.0)) == pytest.approx(90.0)


def test_curved_curvature_and_headings():
    f = _FRAMES["curved"]
    starts = [f.edge_start_s(e) for e in ROUTE] + [f.s_max]
    for k, kappa in enumerate([0.0, 1.0 / 797.5, -1.0 / 802.5, 0.0]):
        s = np.linspace(starts[k] + 1.0, starts[k + 1] - 1.0, 500)
        c = f.curvature(s)
        # per segment within the coordinate rounding, on average exact
        np.testing.assert_allclose(c, kappa, atol=5e-6)
        assert float(np.mean(c)) == pytest.approx(kappa, abs=2e-7)
        np.testing.assert_allclose(f.s_rate_scale(s, -10.0), 1.0 + c * 10.0)
    _, _, h = f.to_xy(np.array(starts), 0.0)
    np.testing.assert_allclose(h, [0.0, 0.0, 1.25, 0.0, 0.0], atol=2e-3)


def test_velocity_matches_finite_differences(frame):
    rng = np.random.default_rng(7)
    s = rng.uniform(frame.s_min + 5.0, frame.s_max - 5.0, 200)
    d = rng.uniform(-12.0, 7.0, 200)
    vs = rng.uniform(5.0, 15.0, 200)
    vd = rng.uniform(-1.0, 1.0, 200)
    dt = 1e-4
    x1, y1, _ = frame.to_xy(s + vs * dt, d + vd * dt)
    x0, y0, _ = frame.to_xy(s - vs * dt, d - vd * dt)
    fd = np.stack([(x1 - x0) / (2 * dt), (y1 - y0) / (2 * dt)], axis=1)
    vx, vy = frame.velocity_to_xy(s, d, vs, vd)
    # central differences straddle a vertex for a few samples: compare away from kinks
    err = np.hypot(vx - fd[:, 0], vy - fd[:, 1])
    assert np.median(err) < 1e-5
    assert np.mean(err < 1e-4) > 0.9
    # exact map heading vs. the path-heading approximations
    _, _, h = frame.to_xy(s, d)
    exact = frame.vehicle_angle_deg(s, d, vs, vd)
    np.testing.assert_allclose(exact, heading_to_sumo_angle_deg(np.arctan2(vy, vx)))
    approx = frame.sumo_angle_deg(h, vs, vd)
    scaled = frame.sumo_angle_deg(h, vs, vd, frame.s_rate_scale(s, d))

    def diff(a, b):
        return np.abs((a - b + 180.0) % 360.0 - 180.0)
    assert np.max(diff(approx, exact)) < 0.1  # curvature ignored: < 0.1 deg here
    assert np.max(diff(scaled, exact)) < 0.01  # blended normal: < 1.3 mrad * vd/vs


# --------------------------------------------------------------------------- with SUMO


def _load_build_module():
    spec = importlib.util.spec_from_file_location("_networks_build_r", NET_DIR / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _netconvert_or_skip(build):
    try:
        build.find_netconvert()
    except FileNotFoundError:
        pytest.skip("netconvert not found")


@pytest.mark.sumo
@pytest.mark.parametrize("name", NETS)
def test_net_with_internal_lanes(name, tmp_path):
    """A net built with internal links gives the same frame (internal lanes included)."""
    build = _load_build_module()
    _netconvert_or_skip(build)
    options = list(build.NETCONVERT_OPTIONS)
    options[options.index("--no-internal-links") + 1] = "false"
    net_file = build.build(name, tmp_path, options=options)
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    assert [e for e in net.getEdges() if e.getFunction() == "internal"]
    vias = RoadFrame._via_lanes(net, net.getEdge("e0").getLane(REF_LANE),
                                net.getEdge("e1").getLane(REF_LANE))
    assert [v.getID() for v in vias] == [":n1_0_2"]
    f = RoadFrame.from_net(net_file, ROUTE, REF_LANE, s_origin_m=S0)
    ref = _FRAMES[name]
    assert f.length_m == pytest.approx(ref.length_m, abs=1e-4)
    np.testing.assert_allclose(f.edge_start_path_m, ref.edge_start_path_m, atol=1e-4)
    S, D = _grid(f, ds=1.3)
    X, Y, _ = f.to_xy(S, D)
    s2, d2 = f.to_road(X, Y)
    assert np.max(np.abs(s2 - S)) < 1e-9 and np.max(np.abs(d2 - D)) < 1e-9
    X2, Y2, _ = ref.to_xy(S, D)
    assert np.max(np.hypot(X - X2, Y - Y2)) < 1e-4


@pytest.mark.sumo
@pytest.mark.parametrize("name", NETS)
def test_move_to_xy_in_sumo_agrees_with_frame(name):
    """Drive four vehicles with moveToXY through all edge joints: SUMO reports the
    position, lane and angle the frame prescribes."""
    traci = pytest.importorskip("traci")
    sumo = pytest.importorskip("sumo")
    binary = os.path.join(sumo.SUMO_HOME, "bin", "sumo" + (".exe" if os.name == "nt" else ""))
    if not os.path.isfile(binary):
        pytest.skip("sumo binary not found")
    f = _FRAMES[name]
    label = f"test_road_{name}_{os.getpid()}"
    traci.start([binary, "-n", _net(name), "--step-length", "0.1", "--no-step-log", "true",
                 "--no-warnings", "true", "--collision.action", "none",
                 "--lateral-resolution", "0.8"], label=label)
    try:
        conn = traci.getConnection(label)
        conn.route.add("r", ROUTE)
        lanes = [3, 2, 1, 0]
        for k, lane in enumerate(lanes):
            conn.vehicle.add(f"v{k}", "r", departLane=str(lane), departPos=str(5 + 10 * k))
            conn.vehicle.setSpeedMode(f"v{k}", 0)
        conn.simulationStep()
        speed = 30.0
        errors = []
        edges_seen = set()
        # start 60 m before the first joint and run through all three
        s_start = f.edge_start_s("e1") - 60.0
        n_steps = int((f.edge_start_s("e3") + 60.0 - s_start) / (speed * 0.1))
        for _ in range(n_steps):
            t = conn.simulation.getTime()
            want = []
            for k, lane in enumerate(lanes):
                s = s_start + speed * t + k
                d = f.lane_centre_d(lane) + 1.5 * math.sin(0.3 * t)
                vd = 1.5 * 0.3 * math.cos(0.3 * t)
                x, y, _ = f.to_xy(s, d)
                angle = float(f.vehicle_angle_deg(s, d, speed, vd))
                conn.vehicle.moveToXY(f"v{k}", "", -1, float(x), float(y), angle, keepRoute=2)
                want.append((s, d, angle))
            conn.simulationStep()
            for k, lane in enumerate(lanes):
                vid = f"v{k}"
                x, y = conn.vehicle.getPosition(vid)
                s_got, d_got = f.to_road(x, y)
                s, d, angle = want[k]
                a_err = abs((conn.vehicle.getAngle(vid) - angle + 180.0) % 360.0 - 180.0)
                errors.append((abs(float(s_got) - s), abs(float(d_got) - d), a_err,
                               conn.vehicle.getLaneIndex(vid) != lane))
                edges_seen.add(conn.vehicle.getRoadID(vid))
    finally:
        traci.getConnection(label).close()
    err = np.array(errors)
    assert edges_seen == set(ROUTE)
    assert err[:, 0].max() < 1e-6 and err[:, 1].max() < 1e-6
    assert err[:, 2].max() < 1e-6
    assert not err[:, 3].any()
