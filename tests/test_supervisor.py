"""The supervisor's rules in hand-built situations (no SUMO): gap acceptance, the speed
governor, and that it leaves the references alone when nothing is around."""

from __future__ import annotations

import numpy as np
import pytest

from sumo_formation.supervisor import (Supervisor, SupervisorConfig, Traffic, allowed_speed,
                                       gap_check, required_gap)

CFG = SupervisorConfig()
CENTRES = np.array([-10.0, -5.0, 0.0, 5.0])  # lane index 0..3, paper frame


def lane_of(d):
    return np.clip(np.rint((np.asarray(d) + 10.0) / 5.0), 0, 3).astype(int)


def lane_centre(i):
    return CENTRES[i]


def traffic(*vehicles):
    """(id, s, d, v) tuples; cars 4.5 m x 1.8 m."""
    if not vehicles:
        return Traffic.empty()
    ids, s, d, v = zip(*vehicles)
    m = len(ids)
    return Traffic(list(ids), np.array(s, float), np.array(d, float), np.array(v, float),
                   np.full(m, 4.5), np.full(m, 1.8))


def check(tr, s=100.0, v=10.0, d_from=0.0, d_to=-5.0):
    return gap_check(s, v, 5.0, 1.8, d_from, d_to, tr, CFG)


def test_empty_target_lane_is_accepted():
    assert check(traffic()) == (True, "")
    # traffic in the far lanes does not matter
    assert check(traffic(("far", 100.0, 5.0, 10.0), ("farther", 95.0, -10.0, 30.0)))[0]


def test_vehicle_alongside_refuses_the_gap():
    ok, reason = check(traffic(("beside", 102.0, -5.0, 10.0)))
    assert not ok and "beside" in reason


def test_slow_leader_in_the_target_lane():
    # 3 m from our front to its rear, closing at 8 m/s: needs 4 + 8 + 64/6 = 22.7 m
    ok, reason = check(traffic(("slow", 107.5, -5.0, 2.0)))
    assert not ok and reason.startswith("lead slow")
    assert required_gap(np.array(8.0), CFG) == pytest.approx(4 + 8 + 64 / 6)
    # far enough ahead, or faster than us: accepted
    assert check(traffic(("slow", 140.0, -5.0, 2.0)))[0]
    assert check(traffic(("fast", 110.0, -5.0, 15.0)))[0]


def test_fast_follower_closing_in_the_target_lane():
    # 30 m/s behind a 10 m/s vehicle: needs 4 + 20 + 400/6 = 90.7 m between them
    ok, reason = check(traffic(("fast", 100.0 - 5.0 - 60.0, -5.0, 30.0)))
    assert not ok and reason.startswith("lag fast")
    assert check(traffic(("fast", 100.0 - 5.0 - 100.0, -5.0, 30.0)))[0]
    # a slower follower at a short distance is fine
    assert check(traffic(("slow", 100.0 - 5.0 - 6.0, -5.0, 8.0)))[0]


def test_two_lane_change_checks_the_lane_in_between():
    tr = traffic(("middle", 101.0, -5.0, 10.0))
    assert not check(tr, d_from=-10.0, d_to=0.0)[0]  # lane 0 -> 2 crosses lane 1
    assert check(tr, d_from=0.0, d_to=5.0)[0]        # lane 2 -> 3 does not


def test_allowed_speed_behind_a_slow_leader():
    tr = traffic(("slow", 125.0, 0.2, 2.0), ("adjacent", 110.0, -5.0, 0.0))
    v_allow, lead, gap = allowed_speed(np.array([100.0, 100.0]), np.array([0.0, 5.0]),
                                       np.array([1.8, 1.8]), tr, CFG)
    assert gap[0] == pytest.approx(125.0 - 4.5 - 100.0)
    assert v_allow[0] == pytest.approx((gap[0] - CFG.standstill_m) / CFG.headway_s)
    assert lead[0] == 0
    assert np.isinf(v_allow[1]) and lead[1] == -1  # nothing ahead in lane 3


def make(n=2):
    return Supervisor(CFG, tuple(f"AV{i + 1}" for i in range(n)), np.zeros((n, 2)), lane_of,
                      lane_centre)


def test_nothing_around_means_no_intervention():
    sup = make()
    x = np.array([[100.0, -5.0], [90.0, 0.0]])
    v = np.array([[10.0, 0.0], [10.0, 0.0]])
    nominal = np.array([[-10.0, 0.0], [-20.0, 0.0]])
    for k in range(20):
        sup.update(0.1 * k, 0.1, x, v, nominal, np.array([110.0, 0.0]), np.array([10.0, 0.0]),
                   Traffic.empty())
    pos, vel, off = np.array([111.0, 0.0]), np.array([10.0, 0.0]), nominal
    out = sup.adjust(2.05, pos, vel, off)
    assert out[0] is pos and out[1] is vel and out[2] is off  # the very same arrays
    assert sup.episodes == [] and not sup.held.any()


def test_lane_change_waits_for_the_gap_and_records_it():
    sup = make(1)
    x, v = np.array([[100.0, 0.0]]), np.array([[10.0, 0.0]])
    old, new = np.array([[-10.0, 0.0]]), np.array([[-10.0, -5.0]])
    lead = np.array([110.0, 0.0]), np.array([10.0, 0.0])
    sup.update(0.0, 0.1, x, v, old, *lead, Traffic.empty())
    blocker = traffic(("beside", 101.0, -5.0, 10.0))
    sup.update(0.1, 0.1, x, v, new, *lead, blocker)
    assert sup.held[0] and np.array_equal(sup.held_rel[0], old[0])  # keeps its old slot
    assert sup.want_dir[0] == -1  # right blinker: it wants to go right
    _, _, off = sup.adjust(0.15, *lead, new)
    assert np.array_equal(off, old)
    sup.update(0.2, 0.1, x, v, new, *lead, traffic(("beside", 160.0, -5.0, 10.0)))
    assert not sup.held[0]
    frame = sup.interventions(50.0, 120.0)
    assert list(frame.kind) == ["lane_wait"] and frame.duration_s.iloc[0] == pytest.approx(0.1)
    assert "beside" in frame.reason.iloc[0]


def test_lane_changes_go_from_the_rear_of_the_target_lane():
    sup = make(2)
    x = np.array([[100.0, 0.0], [80.0, 0.0]])
    v = np.full((2, 2), 0.0)
    v[:, 0] = 10.0
    old = np.array([[-10.0, 0.0], [-30.0, 0.0]])
    new = np.array([[-10.0, -5.0], [-30.0, -5.0]])
    lead = np.array([110.0, 0.0]), np.array([10.0, 0.0])
    sup.update(0.0, 0.1, x, v, old, *lead, Traffic.empty())
    # the rear vehicle's gap is taken: the front one waits for it, though its own is free
    sup.update(0.1, 0.1, x, v, new, *lead, traffic(("beside2", 81.0, -5.0, 10.0)))
    assert sup.held.all()
    assert sup.episodes[1].reason == "waits for AV2 behind it"
    # the rear vehicle's gap opens: both take their slots, rear first
    sup.update(0.2, 0.1, x, v, new, *lead, Traffic.empty())
    assert not sup.held.any()


def test_speed_governor_slows_the_formation_behind_a_slow_leader():
    sup = make(1)
    x, v = np.array([[100.0, 0.0]]), np.array([[10.0, 0.0]])
    nominal = np.array([[-10.0, 0.0]])
    lead = np.array([110.0, 0.0]), np.array([10.0, 0.0])
    slow = traffic(("slow", 115.0, 0.0, 2.0))  # gap 10.5 m allows (10.5 - 3) / 1.2 m/s
    for k in range(30):
        sup.update(0.1 * k, 0.1, x, v, nominal, *lead, slow)
        assert sup.accel <= CFG.slow_rate_mps2 + 1e-12
    want = 10.0 - (10.5 - CFG.standstill_m) / CFG.headway_s
    assert sup.rate == pytest.approx(want)  # governed speed = allowed speed
    pos, vel, _ = sup.adjust(3.0, *lead, nominal)
    assert vel[0] == pytest.approx(10.0 - want) and pos[0] < 110.0
    assert [e.kind for e in sup.episodes] == ["govern"]
    frame = sup.leader_frame(120.0)
    assert (frame.governed_x_m <= frame.nominal_x_m).all()
    # the slow vehicle leaves: the slowdown is given back at the release rate, from the
    # update that saw it gone (t = 3.0 s) to the last one (t = 5.9 s)
    for k in range(30, 60):
        sup.update(0.1 * k, 0.1, x, v, nominal, *lead, Traffic.empty())
    assert sup.rate == pytest.approx(want - 2.9 * CFG.release_rate_mps2, abs=1e-9)
