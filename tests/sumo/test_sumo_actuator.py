"""FormationActuator: SUMO shows exactly the commanded motion, and traffic reacts to it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sumo_formation.sumo.actuator import (FormationActuator, SIGNAL_BLINKER_LEFT,
                                          SIGNAL_BLINKER_RIGHT)
from sumo_formation.sumo.road import heading_to_sumo_angle_deg as heading_to_sumo_angle
from sumo_formation.sumo.road import sumo_angle_to_heading_rad as sumo_angle_to_heading
from sumo_formation.sumo.detectors import read_collisions, read_fcd, read_ssm, read_tripinfo
from sumo_formation.sumo.session import SumoSession
from sumo_formation.sumo.settings import SumoOptions
from sumo_formation.sumo.traffic import VehicleTypeSpec, write_routes
from sumo_testnet import straight_net  # noqa: F401  (pytest fixture)

DT = 0.1
N_STEPS = 200
IDS = ("f0", "f1", "f2", "f3")
POS_TOL_M = 0.01
SPEED_TOL_MPS = 0.01


def trajectory(t, net):
    """Analytic motion of the 4 vehicles (one per lane), front bumper, at times t [s].

    x = x0 + v0 t + a t^2 / 2 (crosses the e0/e1 edge boundary at x = 1000 m),
    y = lane centre + A sin(w t + phase). Returns x, y, angle [deg], speed [m/s],
    each of shape (4,).
    """
    x0 = np.array([900.0, 910.0, 905.0, 915.0])
    v0, a = 20.0, 1.0
    amp, w = 0.8, 0.6
    phase = np.array([0.0, 1.0, 2.0, 3.0])
    lane_y = np.array([net.lane_y(i) for i in range(4)])
    x = x0 + v0 * t + 0.5 * a * t * t
    y = lane_y + amp * np.sin(w * t + phase)
    vx = np.full(4, v0 + a * t)
    vy = amp * w * np.cos(w * t + phase)
    return x, y, heading_to_sumo_angle(np.arctan2(vy, vx)), np.hypot(vx, vy)


@pytest.fixture()
def formation_routes(tmp_path, straight_net):
    return write_routes(tmp_path / "f.rou.xml", straight_net.route, flows=(), vtypes=())


def _drive(sess, net, n_steps=N_STEPS):
    """Insert and drive the formation; returns commands, SUMO states and calls per step.

    The state commanded at simulation time t (before ``sess.step()``) is SUMO's state of
    step t: after the step ``getPosition`` / ``getSpeed`` report it, and fcd.xml labels
    it with time t (SUMO labels outputs with the step's start time, while
    ``simulation.getTime()`` then already returns t + dt).
    """
    act = FormationActuator(sess.conn, IDS, "formation", "formation")
    cmd, got, calls = [], [], []
    for k in range(n_steps):
        t = k * DT
        assert sess.time_s == pytest.approx(t)
        x, y, ang, v = trajectory(t, net)
        c0 = act.calls
        if k == 0:
            act.insert(x, y, ang, v, lane=[0, 1, 2, 3])
        else:
            act.place(x, y, ang, v)
            calls.append(act.calls - c0)
        sess.step()
        if k == 0:
            sess.subscribe(IDS)
        cmd.append((t, x, y, v))
        got.append(sess.vehicle_states(IDS))
    return act, cmd, got, calls


@pytest.mark.sumo
def test_angle_conversion_roundtrip():
    h = np.array([0.0, math.pi / 2, -math.pi / 2, 3.0, -3.0])
    np.testing.assert_allclose(heading_to_sumo_angle(h), [90.0, 0.0, 180.0,
                                                          np.mod(90 - np.degrees(3.0), 360),
                                                          np.mod(90 + np.degrees(3.0), 360)])
    np.testing.assert_allclose(sumo_angle_to_heading(heading_to_sumo_angle(h)), h, atol=1e-12)


@pytest.mark.sumo
@pytest.mark.parametrize("lateral_resolution_m", [None, 0.8])
def test_positions_and_speeds_follow_the_commands(tmp_path, straight_net, formation_routes,
                                                  lateral_resolution_m):
    opts = SumoOptions(step_length_s=DT, output_precision=4,
                       lateral_resolution_m=lateral_resolution_m)
    with SumoSession(straight_net.path, [formation_routes], [], opts, tmp_path / "out") as sess:
        act, cmd, got, calls = _drive(sess, straight_net)
        t_end = sess.time_s
        lanes_seen = {s.ids[i]: set() for s in got[:1] for i in range(4)}
        for s in got:
            for i, vid in enumerate(s.ids):
                lanes_seen[vid].add(int(s.lane_index[i]))
    assert t_end == pytest.approx(N_STEPS * DT)

    # state SUMO holds after each step (subscriptions) == the command
    pos_err = max(np.max(np.hypot(g.x_m - c[1], g.y_m - c[2])) for c, g in zip(cmd, got))
    speed_err = max(np.max(np.abs(g.speed_mps - c[3])) for c, g in zip(cmd, got))
    assert pos_err < 1e-6
    assert speed_err < SPEED_TOL_MPS
    assert lanes_seen == {"f0": {0}, "f1": {1}, "f2": {2}, "f3": {3}}

    # 2 calls per vehicle and step (moveToXY + setSpeed), nothing else
    assert max(calls) <= 2 * len(IDS)

    # fcd.xml (written during the step) has the commanded position and speed at every step
    fcd = read_fcd(tmp_path / "out" / "fcd.xml")
    assert set(fcd["id"]) == set(IDS)
    assert len(fcd) == N_STEPS * len(IDS)
    for t, x, y, v in cmd:
        rows = fcd[np.isclose(fcd["time_s"], t)].set_index("id").loc[list(IDS)]
        assert np.max(np.hypot(rows["x_m"] - x, rows["y_m"] - y)) < POS_TOL_M, t
        assert np.max(np.abs(rows["speed_mps"] - v)) < SPEED_TOL_MPS, t
    # the route crosses the edge boundary at 1000 m
    assert {"e0", "e1"} <= {lane.split("_")[0] for lane in fcd["lane"]}
    # no collisions among the formation, tripinfo has the (unfinished) formation trips
    assert read_collisions(tmp_path / "out" / "collisions.xml").empty
    trips = read_tripinfo(tmp_path / "out" / "tripinfo.xml")
    assert set(trips["id"]) == set(IDS) and not trips["finished"].any()


@pytest.mark.sumo
def test_traci_backend_gives_the_same_motion(tmp_path, straight_net, formation_routes):
    opts = SumoOptions(step_length_s=DT)
    with SumoSession(straight_net.path, [formation_routes], [], opts, tmp_path / "out",
                     backend="traci") as sess:
        _, cmd, got, _ = _drive(sess, straight_net, n_steps=20)
    for c, g in zip(cmd, got):
        np.testing.assert_allclose(g.x_m, c[1], atol=1e-6)
        np.testing.assert_allclose(g.y_m, c[2], atol=1e-6)
        np.testing.assert_allclose(g.speed_mps, c[3], atol=SPEED_TOL_MPS)


@pytest.mark.sumo
def test_blinkers_are_resent_each_step_and_released(tmp_path, straight_net, formation_routes):
    opts = SumoOptions(step_length_s=DT)
    with SumoSession(straight_net.path, [formation_routes], [], opts, tmp_path / "out") as sess:
        act = FormationActuator(sess.conn, IDS)
        x, y, ang, v = trajectory(DT, straight_net)
        act.insert(x, y, ang, v)
        sess.step()
        act.signals(mask_left=[True, False, False, False], mask_right=[False, True, False, False])
        seen = []
        for k in range(2, 12):
            x, y, ang, v = trajectory(k * DT, straight_net)
            c0 = act.calls
            act.place(x, y, ang, v)
            assert act.calls - c0 == 2 * len(IDS) + 2  # two blinking vehicles
            sess.step()
            seen.append([sess.conn.vehicle.getSignals(i) for i in IDS[:2]])
        assert all(s[0] & SIGNAL_BLINKER_LEFT and not s[0] & SIGNAL_BLINKER_RIGHT for s in seen)
        assert all(s[1] & SIGNAL_BLINKER_RIGHT and not s[1] & SIGNAL_BLINKER_LEFT for s in seen)
        act.signals(False, False)
        x, y, ang, v = trajectory(12 * DT, straight_net)
        c0 = act.calls
        act.place(x, y, ang, v)
        assert act.calls - c0 == 2 * len(IDS) + 2  # hand-back (-1) once
        sess.step()
        x, y, ang, v = trajectory(13 * DT, straight_net)
        c0 = act.calls
        act.place(x, y, ang, v)
        assert act.calls - c0 == 2 * len(IDS)
        sess.step()
        sig = [sess.conn.vehicle.getSignals(i) for i in IDS[:2]]
        assert not any(s & (SIGNAL_BLINKER_LEFT | SIGNAL_BLINKER_RIGHT) for s in sig)


@pytest.mark.sumo
@pytest.mark.parametrize("lateral_resolution_m, ids", [
    (None, IDS),       # 4-abreast wall, SUMO's default lane-change model
    (0.8, ("f1",)),    # sublane model, one formation vehicle, no background lane changes
])
def test_background_vehicle_brakes_behind_the_formation(tmp_path, straight_net, lateral_resolution_m, ids):
    """A car closing at 33 m/s must slow to the formation's 15 m/s and, when the formation
    brakes at 5 m/s^2 to 5 m/s, brake too, without colliding; the SSM device of the
    formation vehicle ahead of it logs the encounter as a conflict (TTC < 6 s)."""
    lanes = [int(v[1]) for v in ids]
    no_lc = {"lcStrategic": "0", "lcCooperative": "0", "lcSpeedGain": "0", "lcKeepRight": "0",
             "lcSublane": "0"}
    bg = VehicleTypeSpec(id="bg_car", length_m=4.5, sigma=0.0, speed_dev=0.0, max_speed_mps=40.0,
                         attributes=no_lc if lateral_resolution_m else {})
    routes = write_routes(tmp_path / "r.rou.xml", straight_net.route, flows=(), vtypes=(bg,))
    routes.write_text(routes.read_text().replace(
        "</routes>",
        '    <vehicle id="bg" type="bg_car" route="background" depart="0" departLane="1" '
        'departPos="20" departSpeed="30"/>\n</routes>'))
    opts = SumoOptions(step_length_s=DT, lateral_resolution_m=lateral_resolution_m, ssm_ttc_s=6.0)
    out = tmp_path / "out"
    n = len(ids)
    y = np.array([straight_net.lane_y(i) for i in lanes])
    with SumoSession(straight_net.path, [routes], [], opts, out, track_vehicles=True) as sess:
        act = FormationActuator(sess.conn, ids)
        x, v = 300.0, 15.0
        act.insert(np.full(n, x), y, np.full(n, 90.0), np.full(n, v))
        sess.step()
        log = []  # (t, bg speed, bumper-to-bumper gap to f1, formation speed)
        for k in range(2, 451):
            t = k * DT
            if 35.0 <= t < 37.0 - 1e-9:
                v -= 5.0 * DT
            x += v * DT
            act.place(np.full(n, x), y, np.full(n, 90.0), np.full(n, v))
            sess.step()
            st = sess.vehicle_states()
            b = st.select(["bg"])
            lane = int(b.lane_index[0])
            if t > 20.0:  # caught up: behind the formation vehicle on its lane
                assert lane in lanes
            log.append((t, float(b.speed_mps[0]), x - 5.0 - float(b.x_m[0]), v))
        final_lane = lane
    t, vb, gap, vf = map(np.array, zip(*log))
    assert vb[0] > 25.0
    assert abs(vb[np.argmin(np.abs(t - 35.0))] - 15.0) < 0.5   # follows at 15 m/s
    assert abs(vb[-1] - 5.0) < 0.5                              # braked with the formation
    assert np.all(np.diff(vb[(t > 35.0) & (t < 38.0)]) < 1e-9)  # braking, not ignoring
    assert gap.min() > 1.0
    assert read_collisions(out / "collisions.xml").empty
    ssm = read_ssm(out / "ssm.xml")
    hit = ssm[(ssm["ego"] == ids[lanes.index(final_lane)]) & (ssm["foe"] == "bg")]
    assert len(hit) >= 1
    assert hit["min_ttc_s"].min() < 6.0
    assert set(hit["min_ttc_type"].dropna()) == {3.0}  # FOLLOWING_LEADER: the foe follows


@pytest.mark.sumo
def test_insert_into_occupied_spot_is_forced_and_collision_logged(tmp_path, straight_net):
    """moveToXY inserts even where SUMO's insertion check would refuse; the overlap is a
    collision SUMO reports (collision.action=warn keeps both vehicles)."""
    bg = VehicleTypeSpec(id="bg_car", sigma=0.0, speed_dev=0.0)
    routes = write_routes(tmp_path / "r.rou.xml", straight_net.route, flows=(), vtypes=(bg,))
    routes.write_text(routes.read_text().replace(
        "</routes>", '    <vehicle id="blocker" type="bg_car" route="background" depart="0" '
        'departLane="1" departPos="100" departSpeed="0"/>\n</routes>'))
    with SumoSession(straight_net.path, [routes], [], SumoOptions(step_length_s=DT),
                     tmp_path / "out") as sess:
        sess.step()
        act = FormationActuator(sess.conn, ["f0"])
        act.insert([103.0], [straight_net.lane_y(1)], [90.0], [0.0])
        sess.step()
        assert sess.conn.vehicle.getPosition("f0") == pytest.approx((103.0, straight_net.lane_y(1)))
        assert set(sess.conn.vehicle.getIDList()) == {"blocker", "f0"}
    col = read_collisions(tmp_path / "out" / "collisions.xml")
    assert len(col) >= 1 and set(col[["collider", "victim"]].iloc[0]) == {"blocker", "f0"}


@pytest.mark.sumo
def test_bad_commands_are_rejected(tmp_path, straight_net, formation_routes):
    with SumoSession(straight_net.path, [formation_routes], [], SumoOptions(step_length_s=DT),
                     tmp_path / "out") as sess:
        act = FormationActuator(sess.conn, IDS)
        with pytest.raises(RuntimeError):
            act.place(*trajectory(DT, straight_net))
        with pytest.raises(ValueError):
            act.insert([1.0, 2.0, 3.0, np.nan], [0, 0, 0, 0], [90] * 4, [1] * 4)
        with pytest.raises(ValueError):
            act.insert([1.0, 2.0, 3.0, 4.0], [0, 0, 0, 0], [90] * 4, [1, 1, 1, -1])
    with pytest.raises(ValueError):
        FormationActuator(None, ["a", "a"])


@pytest.mark.sumo
def test_place_many_is_place_of_each(tmp_path, straight_net, formation_routes):
    """Two actuators (two formations of two) driven by place_many: SUMO holds the very
    states place() gives them one by one (the same doubles in fcd.xml and the
    subscriptions), the angles wrapped the same; a bad value raises as place() does."""
    from sumo_formation.sumo.actuator import place_many

    def drive(out, many):
        opts = SumoOptions(step_length_s=DT, output_precision=6, lateral_resolution_m=0.8)
        with SumoSession(straight_net.path, [formation_routes], [], opts, tmp_path / out) as sess:
            acts = [FormationActuator(sess.conn, IDS[:2]), FormationActuator(sess.conn, IDS[2:])]
            states = []
            for k in range(40):
                x, y, ang, v = trajectory(k * DT, straight_net)
                ang = ang + 360.0 * (k % 3 - 1)  # unwrapped angles: both wrap them
                if k == 0:
                    for a, cut in zip(acts, (slice(0, 2), slice(2, 4))):
                        a.insert(x[cut], y[cut], ang[cut], v[cut], lane=[0, 1][:2])
                elif many:
                    place_many(acts, x, y, ang, v)
                else:
                    for a, cut in zip(acts, (slice(0, 2), slice(2, 4))):
                        a.place(x[cut], y[cut], ang[cut], v[cut])
                sess.step()
                if k == 0:
                    sess.subscribe(IDS)
                s = sess.vehicle_states(IDS)
                states.append(np.column_stack([s.x_m, s.y_m, s.speed_mps]))
            x, y, ang, v = trajectory(40 * DT, straight_net)
            with pytest.raises(ValueError, match="speed_mps must be >= 0"):
                place_many(acts, x, y, ang, np.where(np.arange(4) == 3, -1.0, v))
            with pytest.raises(ValueError, match="x must be finite"):
                place_many(acts, np.where(np.arange(4) == 0, np.nan, x), y, ang, v)
            calls = [a.calls for a in acts]
        fcd = (tmp_path / out / "fcd.xml").read_text()
        return np.array(states), fcd[fcd.index("<timestep"):], calls  # past its dated header

    one, fcd_one, calls_one = drive("one", False)
    many, fcd_many, calls_many = drive("many", True)
    assert np.array_equal(one, many)
    assert fcd_one == fcd_many
    assert calls_one == calls_many
