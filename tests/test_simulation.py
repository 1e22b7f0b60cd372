"""The closed loop: vectorization contract across fleet sizes, held command, delay line."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from conftest import PAPER
from sumo_formation import scenario as scn
from sumo_formation.plant import saturate
from sumo_formation.leader import Leader
from sumo_formation.simulation import Simulation


def run(*over):
    return Simulation(scn.load(PAPER, list(over))).run()


def test_one_vehicle_alone_equals_it_inside_the_fleet():
    fleet = run("simulation.duration_s=10.0")
    raw = tomllib.loads(PAPER.read_text())
    for i in (0, 2):
        one = dict(raw)
        one["vehicles"] = [raw["vehicles"][i]]
        one["formation"] = [{"t_s": f["t_s"], "offsets_m": [f["offsets_m"][i]]}
                            for f in raw["formation"]]
        one["simulation"] = {**raw["simulation"], "duration_s": 10.0}
        alone = Simulation(scn.from_dict(one, "alone")).run()
        for name in ("x", "v", "w", "u", "a"):
            assert np.array_equal(getattr(alone, name)[:, 0], getattr(fleet, name)[:, i]), name
        assert np.array_equal(alone.trigger_counts[0], fleet.trigger_counts[i])


@pytest.mark.slow
def test_fleet_of_200_repeats_the_formation_exactly(paper_run):
    """50 copies of the 4 AVs on the same offsets: every copy has the 4-vehicle trajectory."""
    big = run("fleet.copies=50", "fleet.shift_m=[0.0, 0.0]")
    assert big.x.shape[1] == 200
    for name in ("x", "err", "v", "u", "a"):
        arr = getattr(big, name).reshape(-1, 50, 4, 2)
        assert np.array_equal(arr, np.broadcast_to(getattr(paper_run, name)[:, None], arr.shape)), name
    counts = big.trigger_counts.reshape(50, 4, 2)
    assert (counts == paper_run.trigger_counts[None]).all()


@pytest.mark.slow
def test_fleet_on_other_offsets_tracks_the_same(paper_run):
    """Copies 100 m apart, and 20 m to the left: the same tracking, bit for bit, and the
    same trajectory shifted (to the rounding of adding the shift, 1e-9 m)."""
    for shift in ([-100.0, 0.0], [0.0, 20.0]):
        big = run("fleet.copies=50", f"fleet.shift_m={shift}")
        for name in ("err", "v", "w", "u", "a"):
            arr = getattr(big, name).reshape(-1, 50, 4, 2)
            want = np.broadcast_to(getattr(paper_run, name)[:, None], arr.shape)
            assert np.array_equal(arr, want), (shift, name, np.argwhere(arr != want)[:3])
        assert (big.trigger_counts.reshape(50, 4, 2) == paper_run.trigger_counts[None]).all()
        k = np.arange(50)[:, None, None] * np.array(shift)
        x = big.x.reshape(-1, 50, 4, 2) - k[None]
        assert np.abs(x - paper_run.x[:, None]).max() < 1e-9
    assert big.ids[4] == "AV1.1"


def test_held_command_changes_only_on_triggers():
    res = run("simulation.duration_s=5.0", "simulation.record_interval_s=0.001")
    ev = res.events()
    for i, vid in enumerate(res.ids):
        for j, ax in enumerate("xy"):
            e = ev[(ev.vehicle == vid) & (ev.axis == ax)]
            steps = np.round(e.time_s.to_numpy() / 1e-3).astype(int)
            held = np.full(res.n_recorded - 1, np.nan)
            for k0, k1, val in zip(steps, list(steps[1:]) + [res.steps], e.value):
                held[k0:k1] = val
            assert np.array_equal(res.u[:-1, i, j], held)
            # on a trigger the held command takes the law's value
            assert np.array_equal(res.w[steps, i, j], e.value.to_numpy())


def test_applied_input_is_the_saturated_command_tau_earlier():
    res = run("simulation.duration_s=3.0", "simulation.record_interval_s=0.001")
    d = res.scenario.delay_steps
    assert d == 100
    np.testing.assert_array_equal(res.a[:d], 0.0)  # u(t - tau) = 0 for t < tau
    np.testing.assert_array_equal(res.a[d:-1], saturate(res.u[:-1 - d], 4.5))


def test_zero_delay_and_no_disturbance_run():
    res = run("simulation.duration_s=2.0", "plant.tau_s=0.0", "plant.disturbance=[]")
    assert res.status == "finished"
    np.testing.assert_array_equal(res.a[:-1], saturate(res.u[:-1], 4.5))


def test_leader_piecewise_polynomial():
    sc = scn.load(PAPER)
    lead = Leader.from_scenario(sc)
    for t, x, vx in ((0.0, 35.0, 10.0), (19.5, 0.05 * 19.5**2 + 10 * 19.5 + 35, 0.1 * 19.5 + 10),
                     (21.0, -2 * 441 + 92 * 21 - 785, -4 * 21 + 92),
                     (40.0, -0.05 * 1600 + 6.2 * 40 + 158.8, -0.1 * 40 + 6.2)):
        pos, vel = lead.at(t)
        assert pos == pytest.approx([x, 0.0])
        assert vel == pytest.approx([vx, 0.0])
    # the paper's trajectory is continuous in position and velocity at 20 s and 22 s
    for t in (20.0, 22.0):
        a, va = lead.at(t - 1e-9)
        b, vb = lead.at(t)
        assert a == pytest.approx(b, abs=1e-6) and va == pytest.approx(vb, abs=1e-6)


def test_a_reference_source_is_the_explicit_interface():
    """Simulation.reference_source takes a leader.ReferenceSource (the kernel and
    Simulation.reference ask nothing else of it); any other object is refused."""
    from sumo_formation.leader import ReferenceSource

    sim = Simulation(scn.load(PAPER, ["simulation.duration_s=0.01"]), backend="numpy")
    nominal = sim.reference(0.005)

    class Lagging(ReferenceSource):
        intervening = True

        def adjust(self, t, pos, vel, offsets):
            return pos - 1.0, vel, offsets

    sim.reference_source = ReferenceSource()  # the base: the nominal references
    np.testing.assert_array_equal(sim.reference(0.005)[0], nominal[0])
    sim.reference_source = Lagging()
    np.testing.assert_array_equal(sim.reference(0.005)[0], nominal[0] - 1.0)

    class DuckTyped:
        intervening = True

        def adjust(self, t, pos, vel, offsets):
            return pos, vel, offsets

    with pytest.raises(TypeError, match="leader.ReferenceSource"):
        sim.reference_source = DuckTyped()
