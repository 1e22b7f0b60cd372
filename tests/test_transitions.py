"""Smooth formation transitions (``[[formation]] transition_s``): the offsets move from the
previous phase's along s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, so that the reference, its
velocity and its acceleration are continuous; 0 keeps the paper's step, bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation import scenario as scn
from sumo_formation.errors import ScenarioError
from sumo_formation import leader
from sumo_formation.leader import ReferenceSource, Schedule
from sumo_formation.simulation import Simulation

COSIM = ROOT / "scenarios" / "paper.toml"
MERGE = ["formation.1.transition_s=2.0"]  # the paper's switch at 30 s, over 2 s
# the switch early and short, so that a run crosses a whole transition in 3 s
EARLY = ["formation.1.t_s=1.0", "formation.1.transition_s=0.8", "simulation.duration_s=3.0"]


def test_ramp_is_the_quintic_with_flat_ends():
    ramp = leader.ramp
    assert ramp(5.0, 5.0, 2.0) == (True, 0.0, 0.0, 0.0)
    assert ramp(7.0, 5.0, 2.0) == (False, 1.0, 0.0, 0.0)  # the phase's own offsets
    assert ramp(9.0, 5.0, 0.0) == (False, 1.0, 0.0, 0.0)  # the step
    moving, s, sd, sdd = ramp(6.0, 5.0, 2.0)  # tau = 1/2
    assert moving and s == 0.5 and sd == pytest.approx(1.875 / 2.0) and sdd == 0.0
    for tau in np.linspace(0.01, 0.99, 37):
        _, s, sd, sdd = ramp(5.0 + 2.0 * tau, 5.0, 2.0)
        assert s == pytest.approx(10 * tau**3 - 15 * tau**4 + 6 * tau**5, abs=1e-14)
        assert sd == pytest.approx((30 * tau**2 - 60 * tau**3 + 30 * tau**4) / 2.0, abs=1e-13)
        assert sdd == pytest.approx((60 * tau - 180 * tau**2 + 120 * tau**3) / 4.0, abs=1e-12)


def _limits(f, t0, h=1e-7):
    """f just before and just after t0 (one-sided limits, to O(h))."""
    return np.asarray(f(t0 - h)), np.asarray(f(t0 + h))


def test_the_blended_schedule_is_c2_at_both_ends_of_a_transition():
    sched = Schedule.from_scenario(scn.load(PAPER, MERGE))
    assert sched.smooth and sched.transitions.tolist() == [0.0, 2.0]
    for t0 in (30.0, 32.0):  # the transition's start and end
        for k, name in enumerate(("offsets", "rate", "acceleration")):
            before, after = _limits(lambda t, k=k: sched.state(t)[k], t0)
            # a quintic: the jump over 2h is O(h) at most for the acceleration
            assert np.abs(after - before).max() < 1e-5, (t0, name)
    # the finite differences of the offsets are the rate and the acceleration, inside
    h = 1e-4
    for t in (30.2, 30.7, 31.0, 31.5, 31.9):
        o_m, o_0, o_p = (sched.state(t + d)[0] for d in (-h, 0.0, h))
        _, rate, acc = sched.state(t)
        np.testing.assert_allclose((o_p - o_m) / (2 * h), rate, atol=1e-6)
        np.testing.assert_allclose((o_p - 2 * o_0 + o_m) / h**2, acc, atol=2e-3)
    # AV2 (vehicle 1) moves 10 m ahead and 5 m right; AV1 (vehicle 0) does not move
    assert np.abs(sched.state(31.0)[1][0]).max() == 0.0
    np.testing.assert_allclose(sched.at(31.0)[1], [-15.0, -2.5])
    np.testing.assert_allclose(sched.rate(31.0)[1], [10 * 1.875 / 2, -5 * 1.875 / 2])
    # the step would jump by 10 m and 5 m at 30 s
    step = Schedule.from_scenario(scn.load(PAPER))
    before, after = _limits(step.at, 30.0)
    assert np.abs(after - before).max() == 10.0


def test_the_reference_velocity_is_the_derivative_of_the_reference():
    """Simulation.reference: position continuous, its velocity the leader's plus the
    offsets' rate (finite differences), continuous at both ends."""
    sim = Simulation(scn.load(PAPER, MERGE), backend="numpy")
    h = 1e-5
    for t in (30.0 + 1e-3, 30.5, 31.0, 31.7, 32.0 - 1e-3):
        (xm, _), (xp, _) = sim.reference(t - h), sim.reference(t + h)
        _, v = sim.reference(t)
        np.testing.assert_allclose((xp - xm) / (2 * h), v, atol=1e-5)
    for t0 in (30.0, 32.0):
        (x0, v0), (x1, v1) = sim.reference(t0 - 1e-7), sim.reference(t0 + 1e-7)
        assert np.abs(x1 - x0).max() < 1e-4 and np.abs(v1 - v0).max() < 1e-4


def test_transition_zero_is_the_papers_step():
    plain, zero = scn.load(PAPER), scn.load(PAPER, ["formation.1.transition_s=0"])
    assert zero == plain and zero.to_dict() == plain.to_dict()
    assert "transition_s" not in json.dumps(plain.to_dict())  # summary.json as before
    a, b = (Simulation(sc, backend="numpy") for sc in (plain, zero))
    old = Schedule(a.schedule.times, a.schedule.offsets)  # without transitions at all
    for t in np.arange(0.0, 50.0, 0.0137).tolist() + [30.0, 29.999, 30.001]:
        np.testing.assert_array_equal(b.schedule.at(t), old.at(t))
        assert b.schedule.rate(t) is None
        (xa, va), (xb, vb) = a.reference(t), b.reference(t)
        assert np.array_equal(xa, xb) and np.array_equal(va, vb)
    # a transition changes the reference only within it
    c = Simulation(scn.load(PAPER, MERGE), backend="numpy")
    for t in (29.999, 32.0, 32.001, 45.0):
        assert np.array_equal(c.reference(t)[0], a.reference(t)[0]), t
    assert not np.array_equal(c.reference(31.0)[0], a.reference(31.0)[0])


def _assert_same_bits(fast, ref):
    assert fast.status == ref.status == "finished"
    for name in ("x", "v", "ref", "err", "w", "u", "a", "times", "trigger_counts",
                 "update_counts", "max_abs_a", "max_abs_w"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    pd.testing.assert_frame_equal(fast.events(), ref.events())


@pytest.mark.skipif(not __import__("sumo_formation")._jit.HAVE_NUMBA, reason="no numba")
def test_kernel_equals_numpy_bit_for_bit_with_a_transition():
    from sumo_formation import kernel

    if not (kernel.NP_LOOPS and kernel.EINSUM_PAIRS):  # pragma: no cover
        pytest.skip("this NumPy build's exp/tanh loops are not reachable")
    sc = scn.load(PAPER, EARLY)
    numpy_sim = Simulation(sc, backend="numpy")
    ref = numpy_sim.run()
    fast = Simulation(sc, backend="numba").run()
    _assert_same_bits(fast, ref)
    # blocks that start and end inside the transition (1.0 .. 1.8 s) give the same bits
    sim = Simulation(sc, backend="numba")
    for n in (1013, 7, 331, 149, 500, sc.n_steps):
        sim.advance(n)
    for a, b in ((sim.ps.x, numpy_sim.ps.x), (sim.ps.v, numpy_sim.ps.v),
                 (sim.ctrl.u, numpy_sim.ctrl.u), (sim.ctrl.w_hat, numpy_sim.ctrl.w_hat),
                 (sim.result.trigger_counts, ref.trigger_counts)):
        np.testing.assert_array_equal(a, b)
    # the reference moved smoothly: AV2's recorded reference lies between its two slots
    i = ref.times.searchsorted(1.4)
    y = ref.ref[i, 1, 1] - ref.ref[0, 1, 1]
    assert -5.0 < y < 0.0


@pytest.mark.skipif(not __import__("sumo_formation")._jit.HAVE_NUMBA, reason="no numba")
@pytest.mark.parametrize("governed", [True, False])
def test_governed_reference_follows_the_transition(governed):
    """kernel.governed_reference (compiled for the Supervisor, step by step for any
    other) gives Simulation.reference's bits through a transition, a held slot fixed."""
    from sumo_formation import kernel
    from sumo_formation.supervisor import Supervisor, SupervisorConfig

    sim = Simulation(scn.load(PAPER, MERGE), backend="numpy")
    sup = Supervisor(SupervisorConfig(), sim.ids, sim.origin, lambda d: np.zeros(len(d)),
                     lambda lane: 0.0)
    if governed:
        sup.lag, sup.rate, sup.accel, sup.t_update = 1.5, 0.7, -0.3, 29.95
        sup.held[3] = True
        sup.held_rel[3] = (-3.25, 4.5)
    sim.reference_source = sup

    class Other(ReferenceSource):  # a source without block_params: the per-step path
        held = sup.held

        def adjust(self, t, pos, vel, offsets):
            return sup.adjust(t, pos, vel, offsets)

    for who in (sup, Other()):
        for k0, n_steps in ((29_990, 30), (30_500, 40), (31_980, 40)):
            ref_x, ref_v = kernel.governed_reference(sim, who, k0, n_steps)
            for k in range(n_steps):
                x_r, v_r = sim.reference((k0 + k) * sim.dt)
                assert np.array_equal(ref_x[k], x_r) and np.array_equal(ref_v[k], v_r), k0 + k
    x_r, v_r = sim.reference(31.0)
    lead_v = sim.leader.at(31.0)[1] - ([0.7 - 0.3 * 1.05, 0.0] if governed else 0.0)
    assert np.abs(v_r[1] - lead_v).max() > 1.0  # AV2's slot moves: its rate is added
    if governed:
        np.testing.assert_array_equal(v_r[3], lead_v)  # the held slot does not


@pytest.mark.parametrize("over, key, words", [
    (["formation.0.transition_s=1.0"], "formation.0.transition_s", "no previous phase"),
    (["formation.1.transition_s=-0.5"], "formation.1.transition_s", "must be >= 0"),
    (["formation.1.transition_s=inf"], "formation.1.transition_s", "finite"),
    (["formation.1.transition_s=nan"], "formation.1.transition_s", "finite"),
    (['formation.1.transition_s="2 s"'], "formation.1.transition_s", "finite number"),
    (["formation.1.transition_s=true"], "formation.1.transition_s", "finite number"),
    (["formation=[{t_s = 0.0, offsets_m = [[-10.0, 0.0], [-20.0, 0.0], [-30.0, 0.0], "
      "[-40.0, 0.0]]}, {t_s = 30.0, transition_s = 6.0, offsets_m = [[-10.0, 0.0], "
      "[-10.0, -5.0], [-30.0, 0.0], [-30.0, -5.0]]}, {t_s = 35.0, offsets_m = "
      "[[-10.0, 0.0], [-20.0, 0.0], [-30.0, 0.0], [-40.0, 0.0]]}]"],
     "formation.1.transition_s", "next phase's t_s = 35 s"),
])
def test_bad_transitions_are_refused_naming_the_key(over, key, words):
    with pytest.raises(ScenarioError) as info:
        scn.load(PAPER, over)
    assert info.value.key == key and words in info.value.problem, str(info.value)


def test_a_transition_that_ends_at_the_next_phase_is_accepted():
    sc = scn.load(PAPER, ["formation=[{t_s = 0.0, offsets_m = [[-10.0, 0.0], [-20.0, 0.0], "
                          "[-30.0, 0.0], [-40.0, 0.0]]}, {t_s = 30.0, transition_s = 5.0, "
                          "offsets_m = [[-10.0, 0.0], [-10.0, -5.0], [-30.0, 0.0], "
                          "[-30.0, -5.0]]}, {t_s = 35.0, transition_s = 100.0, offsets_m = "
                          "[[-10.0, 0.0], [-20.0, 0.0], [-30.0, 0.0], [-40.0, 0.0]]}]"])
    assert [f.transition_s for f in sc.formation] == [0.0, 5.0, 100.0]


def test_bad_transition_on_the_command_line_is_one_line_exit_2(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", str(PAPER),
                           "--set", "formation.1.transition_s=-1", "--out", str(out)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and not out.exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "formation.1.transition_s: must be >= 0" in lines[0], proc.stderr


def test_slots_that_cross_during_a_transition_are_refused():
    """AV1 and AV3 swap places straight through AV2: the phases' end offsets are
    clear of each other, the path between them is not."""
    swap = ["formation.1.offsets_m=[[-30.0, 0.0], [-20.0, 0.0], [-10.0, 0.0], [-40.0, 0.0]]"]
    scn.load(PAPER, swap)  # the step (today's check: the end offsets only)
    with pytest.raises(ScenarioError) as info:
        scn.load(PAPER, swap + ["formation.1.transition_s=2.0"])
    assert info.value.key == "formation.1.offsets_m"
    assert "in the transition to phase 1" in info.value.problem
    assert "AV1 and AV2" in info.value.problem  # AV1 meets AV2 first, at 30.75 s
    scn.load(PAPER, MERGE)  # the paper's switch does not cross


def test_on_road_check_evaluates_the_blended_offsets():
    """On the motorway B leaves the acceleration lane for the main lane at 11 s, just
    before the acceleration lane ends: the step is on the road, a 1.5 s transition
    leaves B's slot in the acceleration lane after it ended."""
    from sumo_formation import load

    motorway = ROOT / "networks" / "motorway.net.xml"
    over = [
        f'road.network="{motorway}"', 'road.route=["main0", "merge", "main1"]',
        "road.reference_lane=0", "detectors.stations_m=[100.0]", "traffic.enabled=false",
        "simulation.duration_s=13.0", "sumo.warmup_s=1.0", "road.start_m=1700",
        'vehicles=[{id = "A", mass_kg = 1500.0, position_m = [0.0, 0.0], velocity_mps = [10.0, 0.0]},'
        ' {id = "B", mass_kg = 1500.0, position_m = [-10.0, -5.0], velocity_mps = [10.0, 0.0]}]',
        'leader.segments=[{t_start_s = 0.0, x_m = [0.0, 10.0], y_m = [0.0]}]',
        'formation=[{t_s = 0.0, offsets_m = [[0.0, 0.0], [-10.0, -5.0]]},'
        ' {t_s = 11.0, offsets_m = [[0.0, 0.0], [-10.0, 0.0]]}]',
    ]
    load(COSIM, over)
    with pytest.raises(ScenarioError) as info:
        load(COSIM, over + ["formation.1.transition_s=1.5"])
    assert info.value.key == "formation.1.offsets_m"
    assert "the slot of B" in info.value.problem and "transition_s = 1.5 s" in info.value.problem
    assert "edge 'main1'" in info.value.problem


def test_the_supervisor_decides_a_lane_change_once_on_the_phases_end_slot():
    """A transition moves AV4's slot from lane 0 to lane -1 over 2 s; a vehicle close
    behind in lane -1 refuses the gap. The supervisor decides on the end slot when the
    phase starts and holds AV4 on its previous slot (in its lane), rather than letting it
    follow the blend half-way into the other lane (where the blended slot would still be
    in its own lane, so "no lane change" by the slot in force)."""
    from sumo_formation.supervisor import Supervisor, SupervisorConfig, Traffic

    sim = Simulation(scn.load(PAPER, MERGE), backend="numpy")
    sup = Supervisor(SupervisorConfig(), sim.ids, sim.origin,
                     lambda d: np.floor((np.asarray(d) + 2.5) / 5.0).astype(int),
                     lambda lane: 5.0 * lane)
    sim.reference_source = sup
    assert sup.schedule is sim.schedule  # handed over when attached
    av4 = sim.ids.index("AV4")
    for t in np.arange(29.5, 31.55, 0.1):
        lead, vel = sim.leader.at(t)
        x = lead + sim.schedule.offsets[0] + sim.origin  # every vehicle on its old slot
        behind = Traffic(["car"], np.array([x[av4, 0] - 7.0]), np.array([-5.0]),
                         np.array([vel[0] + 3.0]), np.array([5.0]), np.array([1.8]))
        sup.update(float(t), 0.1, x, np.tile(vel, (sim.n, 1)), sim.schedule.at(t), lead, vel,
                   behind)
        x_r, v_r = sim.reference(float(t))
        if t >= 30.0:
            assert sup.held[av4], t
            # AV4's reference: its previous slot, not moving
            np.testing.assert_array_equal(x_r[av4], lead + sim.schedule.offsets[0][av4])
            np.testing.assert_array_equal(v_r[av4], vel)
    assert [e.vehicle for e in sup.episodes if e.kind == "lane_wait"][0] == "AV4"
    # AV1 and AV3 keep their slots; AV2's moves within its lane first and waits behind AV4
    assert not sup.held[sim.ids.index("AV1")] and not sup.held[sim.ids.index("AV3")]


@pytest.mark.sumo
def test_a_sumo_run_with_a_transition_stays_on_the_road(tmp_path):
    """The paper's co-simulation with the switch over 2 s (after a 40 s warm-up: AV2
    waits for a gap behind it until 31.3 s, AV4 moves at once)."""
    from sumo_formation import load
    from sumo_formation.sumo import detectors as det
    from sumo_formation.sumo.cosim import run_cosim
    from sumo_formation.sumo.road import RoadFrame

    sc = load(COSIM, MERGE + ["sumo.warmup_s=40.0", "simulation.duration_s=34.0"])
    res = run_cosim(sc, tmp_path)
    res.write(tmp_path)
    assert res.run.status == "finished", res.run.message
    veh = pd.read_csv(tmp_path / "vehicles.csv")
    road = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                              sc.road.start_m)
    lo, hi = road.lanes_at(0.0).bounds
    half = sc.metrics.footprint_m[1] / 2
    assert veh.y_m.min() - half >= lo.min() and veh.y_m.max() + half <= hi.max()
    ids = [v.id for v in sc.vehicles]
    fcd = det.read_fcd(tmp_path / "sumo" / "fcd.xml", ids=ids)
    assert len(fcd) == 4 * 341 and fcd.lane.str.match(r"^e\d_\d$").all()  # on route lanes
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scenario"]["formation"][1]["transition_s"] == 2.0
    assert summary["sumo"]["collisions"]["total"] == 0
    # AV4's reference went through the lanes between its slots, not in one step
    def ref_y(vid, lo_t, hi_t):
        g = veh[(veh.vehicle == vid) & (veh.time_s > lo_t - 1e-9) & (veh.time_s < hi_t + 1e-9)]
        return g.ref_y_m.to_numpy()

    y0 = ref_y("AV4", 29.9, 29.9)[0]
    moving = ref_y("AV4", 30.05, 31.95) - y0
    assert ((moving < -0.05) & (moving > -4.95)).sum() >= 15
    assert np.all(np.diff(moving) <= 1e-9)  # monotonic, as s(tau)
    # AV2 waited on its previous slot while its gap was refused (supervisor.csv)
    sup = pd.read_csv(tmp_path / "supervisor.csv")
    wait = sup[(sup.vehicle == "AV2") & (sup.kind == "lane_wait")].iloc[0]
    held = ref_y("AV2", 30.0, wait.time_s + wait.duration_s - 0.05)
    assert len(held) and np.all(held == ref_y("AV2", 29.9, 29.9)[0])
