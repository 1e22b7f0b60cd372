"""The compiled per-step kernel against the NumPy reference path.

The contract (the issue's): over the paper's 50 s, trigger counts exactly equal and
positions within 1e-6 m, for both presets and every trigger rule, and for a fleet. The
kernel in fact evaluates exp and tanh with NumPy's own loops and sums the RBF products
in np.einsum's order, so where those are found (kernel.NP_LOOPS, kernel.EINSUM_PAIRS) it
reproduces the NumPy path to the last bit, which is asserted too.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation import kernel
from sumo_formation import scenario as scn
from sumo_formation.leader import ReferenceSource
from sumo_formation.simulation import Simulation

pytestmark = pytest.mark.skipif(not kernel.HAVE_NUMBA, reason="numba is not installed")
BITWISE = kernel.NP_LOOPS and kernel.EINSUM_PAIRS
FIELDS = ("x", "v", "ref", "err", "w", "u", "a")


def pair(*over):
    sc = scn.load(PAPER, list(over))
    return (Simulation(sc, backend="numba").run(), Simulation(sc, backend="numpy").run())


def assert_equal_runs(fast, ref, *, pos_tol=1e-6):
    assert fast.status == ref.status == "finished"
    assert fast.steps == ref.steps and fast.n_recorded == ref.n_recorded
    np.testing.assert_array_equal(fast.trigger_counts, ref.trigger_counts)
    np.testing.assert_array_equal(fast.update_counts, ref.update_counts)
    np.testing.assert_array_equal(fast.barrier_counts, ref.barrier_counts)
    np.testing.assert_array_equal(fast.standstill_counts, ref.standstill_counts)
    assert np.abs(fast.x - ref.x).max() <= pos_tol
    assert np.abs(fast.err - ref.err).max() <= pos_tol
    ev_f, ev_r = fast.events(), ref.events()
    pd.testing.assert_frame_equal(ev_f[["time_s", "vehicle", "axis"]],
                                  ev_r[["time_s", "vehicle", "axis"]])
    assert [o[1:] for o in fast.onsets] == [o[1:] for o in ref.onsets]
    if BITWISE:
        for name in FIELDS + ("times",):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
        np.testing.assert_array_equal(fast.max_abs_a, ref.max_abs_a)
        np.testing.assert_array_equal(fast.max_abs_w, ref.max_abs_w)
        pd.testing.assert_frame_equal(ev_f, ev_r)
        assert fast.onsets == ref.onsets


@pytest.mark.slow
@pytest.mark.parametrize("over", [(), ("controller.preset=literal",)],
                         ids=["consistent-dynamic", "literal-dynamic"])
def test_kernel_equals_numpy_over_the_papers_50_s(over):
    fast, ref = pair(*over)
    assert fast.trigger_counts.sum() > 100
    assert_equal_runs(fast, ref)


@pytest.mark.parametrize("over", [
    ("trigger.rule=static",), ("trigger.rule=continuous",),
    ("controller.preset=literal", "trigger.rule=static"),
    ("controller.preset=literal", "trigger.rule=continuous"),
], ids=["consistent-static", "consistent-continuous", "literal-static",
        "literal-continuous"])
def test_kernel_equals_numpy_for_every_rule(over):
    fast, ref = pair(*over, "simulation.duration_s=10.0")
    assert_equal_runs(fast, ref)


def test_kernel_literal_barrier_onsets():
    """The literal preset violates the barrier (|z2| >= sigma2) early on: counts and onsets."""
    fast, ref = pair("controller.preset=literal", "controller.sigma2=2.0",
                     "simulation.duration_s=3.0")
    assert ref.barrier_counts.sum() > 0 and ref.onsets
    assert_equal_runs(fast, ref)


def test_kernel_zero_delay_and_no_disturbance():
    fast, ref = pair("plant.tau_s=0.0", "plant.disturbance=[]", "simulation.duration_s=3.0")
    assert_equal_runs(fast, ref)


def test_kernel_fleet_equals_numpy_and_each_copy():
    fast, ref = pair("fleet.copies=5", "fleet.shift_m=[-100.0, 0.0]",
                     "simulation.duration_s=10.0")
    assert fast.x.shape[1] == 20
    assert_equal_runs(fast, ref)
    # every copy tracks as the first, bit for bit (relative integration)
    for name in ("err", "v", "u", "a"):
        arr = getattr(fast, name).reshape(-1, 5, 4, 2)
        assert np.array_equal(arr, np.broadcast_to(arr[:, :1], arr.shape)), name


@pytest.mark.slow
def test_kernel_fleet_over_the_papers_50_s():
    fast, ref = pair("fleet.copies=3", "fleet.shift_m=[-60.0, 0.0]")
    assert_equal_runs(fast, ref)


def test_parallel_kernel_equals_serial():
    sc = scn.load(PAPER, ["fleet.copies=70", "simulation.duration_s=2.0"])
    serial = Simulation(sc, backend="numba")
    serial._kernel = kernel.Kernel(serial, parallel=False)
    par = Simulation(sc, backend="numba")
    par._kernel = kernel.Kernel(par, parallel=True)
    a, b = serial.run(), par.run()
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.trigger_counts, b.trigger_counts)


def test_blocks_of_any_length_give_the_same_bits():
    """Advancing in 1 ms, 7 ms, SUMO's 100 ms or one long block changes nothing."""
    sc = scn.load(PAPER, ["simulation.duration_s=2.0"])
    whole = Simulation(sc, backend="numba").run()
    sim = Simulation(sc, backend="numba")
    for n in [1, 7, 100, 3, 250] * 100:
        sim.advance(n)
    sim.finish()
    assert sim.k == sc.n_steps
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(sim.result, name), getattr(whole, name), err_msg=name)
    pd.testing.assert_frame_equal(sim.result.events(), whole.events())


def test_written_files_have_the_same_format(tmp_path):
    fast, ref = pair("simulation.duration_s=2.0")
    fast.write(tmp_path / "fast")
    ref.write(tmp_path / "ref")
    for name in ("vehicles.csv", "triggers.csv", "events.csv"):
        f = (tmp_path / "fast" / name).read_text().splitlines()
        r = (tmp_path / "ref" / name).read_text().splitlines()
        assert f[0] == r[0] and len(f) == len(r), name
        if BITWISE:
            assert f == r, name


class _Governor(ReferenceSource):
    """A stand-in for supervisor.Supervisor: lags the leader and holds one slot."""

    def __init__(self, n):
        self.held = np.zeros(n, dtype=bool)
        self.held[1] = True
        self.held_rel = np.zeros((n, 2))
        self.held_rel[1] = (-3.0, 2.0)

    intervening = True

    def adjust(self, t, pos, vel, offsets):
        lag = 0.3 * t + 0.01 * t * t
        pos = pos - np.array([lag, 0.0])
        vel = vel - np.array([0.3 + 0.02 * t, 0.0])
        return pos, vel, np.where(self.held[:, None], self.held_rel, offsets)


def test_governed_reference_equals_numpy():
    """With a supervisor setting the reference the kernel takes Simulation.reference."""
    sc = scn.load(PAPER, ["simulation.duration_s=3.0"])
    runs = []
    for backend in ("numba", "numpy"):
        sim = Simulation(sc, backend=backend)
        sim.reference_source = _Governor(sim.n)
        runs.append(sim.run())
    assert_equal_runs(*runs)


def test_libm_fallback_stays_within_the_tolerance():
    """Without NumPy's loops (SUMO_FORMATION_KERNEL_LIBM) the kernel uses the C library's
    exp and tanh: equal to the last bit per step, within the contract over 10 s."""
    code = ("import numpy as np; from sumo_formation import kernel, scenario as s;"
            "from sumo_formation.simulation import Simulation;"
            f"sc = s.load({str(PAPER)!r}, ['simulation.duration_s=10.0']);"
            "a = Simulation(sc, backend='numba').run(); b = Simulation(sc, backend='numpy').run();"
            "assert not kernel.NP_LOOPS;"
            "assert (a.trigger_counts == b.trigger_counts).all();"
            "print(np.abs(a.x - b.x).max())")
    env = {**os.environ, "SUMO_FORMATION_KERNEL_LIBM": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.split()[-1]) <= 1e-6


def test_backend_choice():
    sc = scn.load(PAPER, ["simulation.duration_s=0.1"])
    assert Simulation(sc).backend == "numba"
    assert Simulation(sc, backend="numpy")._kernel is None
    with pytest.raises(ValueError, match="backend"):
        Simulation(sc, backend="fortran")


# -- computing ahead (Kernel.prefetch) ---------------------------------------------------

def test_prefetched_blocks_give_the_same_bits():
    """advance(n, prefetch=True), as the SUMO listener calls it, equals plain advance."""
    sc = scn.load(PAPER, ["fleet.copies=60", "simulation.duration_s=2.0"])
    assert 100 * 240 >= kernel.PREFETCH_MIN_VEHICLE_STEPS
    plain = Simulation(sc, backend="numba")
    ahead = Simulation(sc, backend="numba")
    for sim, pre in ((plain, False), (ahead, True)):
        while sim.k < sim.n_steps:
            sim.advance(100, prefetch=pre)
        sim.finish()
    assert ahead._kernel._pending is None
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(ahead.result, name), getattr(plain.result, name))
    np.testing.assert_array_equal(ahead.result.trigger_counts, plain.result.trigger_counts)
    pd.testing.assert_frame_equal(ahead.result.events(), plain.result.events())


def test_a_prefetched_block_is_dropped_when_the_state_was_replaced():
    sc = scn.load(PAPER, ["fleet.copies=60", "simulation.duration_s=0.5"])
    sim = Simulation(sc, backend="numba")
    sim.advance(100, prefetch=True)
    assert sim._kernel._pending is not None
    sim.ctrl = sim.ctrl.copy()  # as the listener's supervisor does at t = 0
    sim.advance(100)
    ref = Simulation(sc, backend="numba")
    ref.advance(200)
    np.testing.assert_array_equal(sim.ps.x, ref.ps.x)
    assert sim.k == ref.k == 200


# -- streamed recording (sumo_formation.record.sinks) -----------------------------------------

@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_streamed_files_equal_the_in_memory_ones(tmp_path, monkeypatch, backend):
    from sumo_formation.record import sinks as recorder

    monkeypatch.setattr(recorder, "FLUSH_ROWS", 37)  # many small chunks
    over = ["controller.preset=literal", "controller.sigma2=2.0", "simulation.duration_s=4.0",
            "fleet.copies=2", "fleet.shift_m=[0.0, 0.0]"]  # onsets, ties in the gap
    sc = scn.load(PAPER, over)
    ref = Simulation(sc, backend=backend).run()
    ref.write(tmp_path / "ref")
    streamed = Simulation(sc, backend=backend, stream_to=tmp_path / "s").run()
    assert streamed.streamed and not ref.streamed
    assert streamed.times.shape[0] < sc.n_steps // sc.record_every
    streamed.write()
    for name in ("vehicles.csv", "events.csv", "triggers.csv"):
        assert (tmp_path / "s" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    assert not list((tmp_path / "s").glob(".*.part"))
    a = json.loads((tmp_path / "ref" / "summary.json").read_text())
    b = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert a["metrics"]["barrier_violations"]["onsets_total"] > 0
    assert a["metrics"] == b["metrics"]
    assert b["recording"]["rows"] == len(ref.to_frame())
    pd.testing.assert_frame_equal(streamed.to_frame(), pd.read_csv(tmp_path / "ref" / "vehicles.csv"))


def test_streamed_files_hold_complete_lines_while_running(tmp_path, monkeypatch):
    from sumo_formation.record import sinks as recorder

    monkeypatch.setattr(recorder, "FLUSH_ROWS", 40)
    sc = scn.load(PAPER, ["simulation.duration_s=2.0"])
    sim = Simulation(sc, stream_to=tmp_path)
    sim.advance(1000)
    part = (tmp_path / ".vehicles.csv.part").read_text()
    assert part.endswith("\n") and len(part.splitlines()) > 1
    assert not (tmp_path / "vehicles.csv").exists()  # complete only once written
    sim.run().write()
    assert (tmp_path / "vehicles.csv").exists() and (tmp_path / "summary.json").exists()


def test_streamed_memory_stays_flat(tmp_path, monkeypatch):
    """Peak traced memory of a streamed run does not grow with the simulated time."""
    import tracemalloc

    from sumo_formation.record import sinks as recorder

    monkeypatch.setattr(recorder, "FLUSH_ROWS", 2000)
    peaks = {}
    for duration in (3.0, 12.0):
        sc = scn.load(PAPER, ["fleet.copies=5", f"simulation.duration_s={duration}"])
        Simulation(sc, stream_to=tmp_path / "warm").run()  # numba's cache, imports
        tracemalloc.start()
        sim = Simulation(sc, stream_to=tmp_path / f"d{duration}")
        sim.run().write()
        peaks[duration] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peaks[12.0] < 1.25 * peaks[3.0], peaks


@pytest.mark.parametrize("governed", [True, False])
def test_compiled_governed_reference_equals_the_supervisors_adjust(governed):
    """governed._governed_block (the supervisor's references for a block, compiled) gives
    the bits of Simulation.reference through Supervisor.adjust, step by step, across the
    leader's segments and the formation switch."""
    from sumo_formation.supervisor import Supervisor, SupervisorConfig

    sc = scn.load(PAPER)
    sim = Simulation(sc, backend="numpy")
    sup = Supervisor(SupervisorConfig(), sim.ids, sim.origin, lambda d: np.zeros(len(d)),
                     lambda lane: 0.0)
    if governed:
        sup.lag, sup.rate, sup.accel, sup.t_update = 1.5, 0.7, -0.3, 19.95
        sup.held[2] = True
        sup.held_rel[2] = (-3.25, 4.5)
    sim.reference_source = sup
    assert sup.intervening == governed
    for k0, n_steps in ((19_950, 100), (21_990, 20), (29_990, 30), (0, 5)):
        ref_x, ref_v = kernel.governed_reference(sim, sup, k0, n_steps)
        for k in range(n_steps):
            x_r, v_r = sim.reference((k0 + k) * sim.dt)
            assert np.array_equal(ref_x[k], x_r) and np.array_equal(ref_v[k], v_r), k0 + k


@pytest.mark.parametrize("intervenes", [False, True])
def test_a_block_prefetched_under_a_supervisor_holds_only_while_it_does_not_intervene(
        intervenes):
    """With a supervisor the next block is computed ahead on the nominal references while
    the supervisor does not intervene; kept if it still does not after its next
    decision, dropped and computed on the governed references if it does."""
    from sumo_formation.supervisor import Supervisor, SupervisorConfig

    sc = scn.load(PAPER, ["fleet.copies=60", "simulation.duration_s=0.5"])
    runs = []
    for pre in (True, False):
        sim = Simulation(sc, backend="numba")
        sim.reference_source = Supervisor(SupervisorConfig(), sim.ids, sim.origin,
                                            lambda d: np.zeros(len(d)), lambda lane: 0.0)
        sim.advance(100, prefetch=pre)
        assert (sim._kernel._pending is not None) == pre
        if intervenes:  # its decision for the next block: the leader governed
            sim.reference_source.rate, sim.reference_source.t_update = 0.5, sim.k * sim.dt
        kept = sim._kernel._pending
        calls = []
        fn = sim._kernel.fn
        sim._kernel.fn = lambda *args: calls.append(1) or fn(*args)
        sim.advance(100)
        assert sim._kernel._pending is None
        if pre:  # taken over as it is, or computed again
            assert kept.governed is False and len(calls) == (1 if intervenes else 0)
        runs.append(sim)
    a, b = runs
    np.testing.assert_array_equal(a.ps.x, b.ps.x)
    np.testing.assert_array_equal(a.result.trigger_counts, b.result.trigger_counts)
    assert a.k == b.k == 200


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_streamed_tracking_rms_covers_every_sample(tmp_path, monkeypatch, backend):
    """tracking_rms_m of a study case: every recorded sample, streamed or not (it was
    taken from the streamed record's last buffer only: 3.74 m against 8.39 m in memory
    on a 5 s run)."""
    from sumo_formation.record import sinks

    monkeypatch.setattr(sinks, "FLUSH_ROWS", 400)
    sc = scn.load(PAPER, ["simulation.duration_s=5.0"])
    ref = Simulation(sc, backend=backend).run()
    streamed = Simulation(sc, backend=backend, stream_to=tmp_path).run()
    streamed.write()
    frame = pd.read_csv(tmp_path / "vehicles.csv")
    want = float(np.sqrt(np.mean(frame.err_x_m ** 2 + frame.err_y_m ** 2)))
    # vehicles.csv holds err at 4 decimals (fileio.CSV_DECIMALS): the rms within 1e-4
    assert ref.tracking_rms() == pytest.approx(want, abs=1e-4)
    assert streamed.tracking_rms() == pytest.approx(ref.tracking_rms(), rel=1e-12)
    # what the streamed record still holds in memory is one buffer, not the run
    held = streamed.err[: streamed.n_recorded - streamed.samples.base]
    assert held.shape[0] < len(frame) // len(streamed.ids)


def test_bench_recurrence_build_applies_to_the_kernel(monkeypatch):
    """bench/kernel_recurrence.py builds its variant from kernel._build's source by
    replacing the RBF basis' texts: each is still there once (checked without compiling),
    so bench/kernel_cost.py --recurrence times the kernel with only its basis changed."""
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    import kernel_recurrence

    src = kernel_recurrence.patched_source()
    assert "rbf_node(" in src and "controller.rbf_argument(" not in src


class _Stopping(ReferenceSource):
    """The leader stops dead at t = 0.5 s: every vehicle must brake to a standstill and
    the law's chatter about its slot asks for backward motion."""

    intervening = True

    def __init__(self, leader):
        self.stop = leader.at(0.5)[0].copy()

    def adjust(self, t, pos, vel, offsets):
        if t < 0.5:
            return pos, vel, offsets
        return self.stop, np.zeros(2), offsets


def test_standstill_holds_equal_numpy():
    """The plant's standstill (no driving backwards) in the kernel is NumPy's, step for
    step, and both count the same held steps."""
    sc = scn.load(PAPER, ["simulation.duration_s=4.0"])
    runs = []
    for backend in ("numba", "numpy"):
        sim = Simulation(sc, backend=backend)
        sim.reference_source = _Stopping(sim.leader)
        runs.append(sim.run())
    assert_equal_runs(*runs)
    fast = runs[0]
    assert fast.standstill_counts.sum() > 0
    assert (fast.v[..., 0] >= 0.0).all()
    assert fast.metrics()["standstill"]["steps"] == int(fast.standstill_counts.sum())
