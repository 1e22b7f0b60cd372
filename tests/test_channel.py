"""The V2X channel (sumo_formation/channel, docs/channel.md): each model's draws against
its closed form over many draws, with tolerances from the sample size; the links'
semantics (a lost input held, the newest message kept, the fallback's entry and exit);
the kernel's channel build against the NumPy path; the ideal channel as no channel."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import sumo_formation as sf
from sumo_formation.channel import models
from sumo_formation.channel.links import InputLink
from sumo_formation.errors import ScenarioError
from sumo_formation.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
STANDALONE = ROOT / "scenarios" / "paper-standalone.toml"
DT = 1e-3


def link(**kw):
    """A link's config as the scenario reads it ([channel.broadcast] keys)."""
    sc = sf.load(STANDALONE, overrides=[f"channel.broadcast.{k}={_toml(v)}"
                                        for k, v in kw.items()])
    return sc.channel.broadcast


def _toml(v):
    return f'"{v}"' if isinstance(v, str) else repr(v)


def _within(observed, expected, sd, n, sigmas=5.0):
    """|observed - expected| within ``sigmas`` standard errors of a mean of n draws."""
    assert abs(observed - expected) <= sigmas * sd / math.sqrt(n), (observed, expected)


# -- the models against their closed forms ------------------------------------------------

@pytest.mark.parametrize("p", [0.0, 0.05, 0.2, 0.5, 0.9])
def test_bernoulli_loss_delivers_one_minus_p(p):
    d = models.LinkDraws(link(loss_p=p), 0, seed=3, n=50, dt=DT)
    lost = d.lost(4000)
    n = lost.size
    _within(lost.mean(), p, math.sqrt(p * (1 - p)) or 1e-12, n)


def test_gilbert_elliott_loss_rate_and_burst_lengths():
    cfg = link(loss="gilbert_elliott", loss_p=0.25, burst_s=0.05)
    d = models.LinkDraws(cfg, 0, seed=11, n=20, dt=DT)
    bad = d.lost(200_000)  # 200 s per vehicle
    # the stationary loss rate: spells are correlated, so the standard error is taken
    # over the number of spells, not of steps
    bursts = np.concatenate([models.burst_lengths(bad[:, i]) for i in range(bad.shape[1])])
    mean_burst = models.ge_mean_burst_steps(cfg, DT)  # 50 steps
    assert mean_burst == pytest.approx(50.0)
    # the bad spells are geometric with mean 1 / p_bg: mean and standard deviation
    p_bg = 1.0 / mean_burst
    sd = math.sqrt(1 - p_bg) / p_bg
    _within(bursts.mean(), mean_burst, sd, bursts.size)
    # P(length > L) = (1 - p_bg)^L
    for L in (25, 50, 100):
        q = (1 - p_bg) ** L
        _within((bursts > L).mean(), q, math.sqrt(q * (1 - q)), bursts.size)
    _within(bad.mean(), 0.25, 0.25 * mean_burst ** 0.5 * 2, bursts.size)


def test_a_bursty_chain_loses_runs_of_periodic_messages():
    # 10 Hz messages under 0.5 s bursts: losses come in runs of about 5 messages
    cfg = link(loss="gilbert_elliott", loss_p=0.2, burst_s=0.5)
    d = models.LinkDraws(cfg, 0, seed=5, n=10, dt=DT)
    seen = d.lost(600_000)[::100]  # what a 10 Hz beacon meets
    runs = np.concatenate([models.burst_lengths(seen[:, i]) for i in range(10)])
    ber = models.LinkDraws(link(loss_p=0.2), 0, seed=5, n=10, dt=DT).lost(600_000)[::100]
    ber_runs = np.concatenate([models.burst_lengths(ber[:, i]) for i in range(10)])
    assert runs.mean() > 3.0 > 1.5 > ber_runs.mean()


@pytest.mark.parametrize("x", [0.0, 100.0, 250.0, 500.0, 800.0])
def test_distance_loss_follows_the_delivery_curve(x):
    cfg = link(loss="distance", range_m=500.0)
    d = models.LinkDraws(cfg, 0, seed=2, n=40, dt=DT)
    p = float(models.delivery_probability(x, 500.0))
    delivered = ~d.lost(5000, np.full(40, x))
    _within(delivered.mean(), p, math.sqrt(p * (1 - p)) or 1e-12, delivered.size)


def test_the_delivery_curve_is_killat_hartensteins():
    # P(x) = exp(-3 (x/R)^2) (1 + 3 (x/R)^2 + 4.5 (x/R)^4): 1 at the sender, about 0.42
    # at the range R, falling to a few per cent at 1.5 R
    f = models.delivery_probability
    assert f(0.0, 300.0) == 1.0
    assert float(f(300.0, 300.0)) == pytest.approx(math.exp(-3) * 8.5)
    assert float(f(450.0, 300.0)) < 0.05
    assert np.all(np.diff(f(np.linspace(0, 900, 50), 300.0)) < 0)


def test_latency_models_against_their_distributions():
    from scipy import stats

    n = 60_000
    c = models.LinkDraws(link(latency_s=0.02), 0, 1, 1, DT)
    assert np.all(c.latency_steps(100) == 20)
    u = models.LinkDraws(link(latency="uniform", latency_min_s=0.01, latency_max_s=0.05),
                         0, 1, 1, DT).latency_s(n).ravel()
    assert stats.kstest(u, stats.uniform(0.01, 0.04).cdf).pvalue > 1e-4
    g_cfg = link(latency="gamma", latency_s=0.03, latency_shape=2.5)
    g = models.LinkDraws(g_cfg, 0, 1, 1, DT).latency_s(n).ravel()
    assert stats.kstest(g, lambda x: models.gamma_cdf(x, 2.5, 0.03)).pvalue > 1e-4
    _within(g.mean(), models.latency_mean(g_cfg), 0.03 / math.sqrt(2.5), n)


def test_an_empirical_latency_table_is_resampled(tmp_path):
    table = tmp_path / "lat.csv"
    table.write_text("latency_s\n0.010\n0.020\n0.020\n0.100\n")
    cfg = link(latency="table", latency_file=str(table))
    assert cfg.latency_table == (0.01, 0.02, 0.02, 0.1)
    draws = models.LinkDraws(cfg, 0, 4, 10, DT).latency_s(20_000).ravel()
    for value, share in ((0.01, 0.25), (0.02, 0.5), (0.1, 0.25)):
        _within((draws == value).mean(), share, math.sqrt(share * (1 - share)), draws.size)


def test_a_message_later_than_max_latency_is_lost():
    cfg = link(latency="uniform", latency_min_s=0.0, latency_max_s=0.2, max_latency_s=0.1)
    d = models.LinkDraws(cfg, 0, 9, 50, DT)
    steps = d.latency_steps(2000)
    assert steps.max() == d.max_steps + 1  # the dropped ones
    _within((steps > d.max_steps).mean(), 0.5, 0.5, steps.size)


def test_draws_do_not_depend_on_the_blocks_or_on_the_other_models():
    cfg = link(loss_p=0.3, latency="gamma", latency_s=0.02)
    a = models.LinkDraws(cfg, 0, 7, 5, DT)
    b = models.LinkDraws(cfg, 0, 7, 5, DT)
    whole = a.lost(1000)
    parts = np.concatenate([b.lost(n) for n in (1, 99, 400, 500)])
    assert np.array_equal(whole, parts)
    # the loss draws are the same whatever the latency model
    other = models.LinkDraws(link(loss_p=0.3), 0, 7, 5, DT)
    assert np.array_equal(whole, other.lost(1000))


# -- the links' semantics -----------------------------------------------------------------

def test_a_lost_input_leaves_the_last_one_in_force():
    cfg = link(loss_p=0.5)  # any link config: the draws are given below
    inp = InputLink(cfg, 0, n=1, dt=DT, delay_steps=0, u0=np.zeros((1, 2)))
    ok, lost = np.array([False]), np.array([True])
    lat0 = np.array([0])
    act = inp.step(0, np.array([True]), np.array([[1.0, 2.0]]), ok, lat0)
    assert act.tolist() == [[1.0, 2.0]]
    act = inp.step(1, np.array([True]), np.array([[3.0, 4.0]]), lost, lat0)
    assert act.tolist() == [[1.0, 2.0]]  # held
    act = inp.step(2, np.array([False]), np.array([[3.0, 4.0]]), ok, lat0)
    assert act.tolist() == [[1.0, 2.0]]  # nothing sent, nothing new
    assert inp.sent.tolist() == [2] and inp.delivered.tolist() == [1]


def test_a_late_input_overtaken_by_a_newer_one_is_dropped():
    inp = InputLink(link(max_latency_s=0.01), 0, n=1, dt=DT, delay_steps=0,
                    u0=np.zeros((1, 2)))
    ok = np.array([False])
    inp.step(0, np.array([True]), np.array([[1.0, 1.0]]), ok, np.array([5]))  # due at 5
    inp.step(1, np.array([True]), np.array([[2.0, 2.0]]), ok, np.array([1]))  # due at 2
    held = [inp.step(k, np.array([False]), np.array([[0.0, 0.0]]), ok,
                     np.array([0]))[0, 0] for k in range(2, 7)]
    assert held == [2.0, 2.0, 2.0, 2.0, 2.0]  # the older one, due at 5, never taken


def _run(overrides, backend="auto", seconds=3.0):
    sc = sf.load(STANDALONE, overrides=[f"simulation.duration_s={seconds}", *overrides])
    sim = Simulation(sc, backend=backend)
    sim.run()
    return sim


def test_the_fallback_enters_and_exits_on_the_message_age():
    # a beacon every second, information older than 0.5 s: the local law from 0.501 s
    # after each message until the next one arrives
    sim = _run(['channel.broadcast.generation="periodic"', "channel.broadcast.period_s=1.0",
                "channel.fallback_age_s=0.5"], seconds=3.0)
    ev = sim.channel.event_rows()
    times = sorted({(round(e["time_s"], 6), e["event"]) for e in ev})
    assert times == [(0.501, "fallback_enter"), (1.0, "fallback_exit"),
                     (1.501, "fallback_enter"), (2.0, "fallback_exit"),
                     (2.501, "fallback_enter")]
    s = sim.channel.summary(sim.k)
    assert s["fallback"]["entries"] == 3 * sim.n and s["fallback"]["exits"] == 2 * sim.n
    assert s["fallback"]["in_fallback_at_end"] == sim.n
    # 0.499 s per second and follower on the local law
    assert s["fallback"]["time_s"] == pytest.approx(sim.n * (0.499 + 0.499 + 0.499), abs=1e-9)


def test_messages_that_stop_keep_the_vehicle_on_the_local_law():
    sim = _run(["channel.broadcast.loss_p=1.0", "channel.fallback_age_s=0.2"], seconds=2.0)
    s = sim.channel.summary(sim.k)
    assert s["broadcast"]["delivered"] == 0
    assert s["fallback"]["entries"] == sim.n and s["fallback"]["exits"] == 0
    assert s["broadcast"]["age_s"]["max"] == pytest.approx(2.0 - DT)
    assert np.all(np.isfinite(sim.ps.x)) and np.all(sim.ps.v[:, 0] >= 0)


LOSSY = ['channel.broadcast.generation="cam"', "channel.broadcast.loss_p=0.3",
         'channel.broadcast.latency="gamma"', "channel.broadcast.latency_s=0.02",
         "channel.input.loss_p=0.2", 'channel.input.latency="uniform"',
         "channel.input.latency_max_s=0.03", "channel.fallback_age_s=0.3"]


def test_the_kernel_and_the_numpy_path_agree_bit_for_bit():
    a = _run(LOSSY, backend="numba", seconds=2.0)
    b = _run(LOSSY, backend="numpy", seconds=2.0)
    assert np.array_equal(a.ps.x, b.ps.x) and np.array_equal(a.ctrl.u, b.ctrl.u)
    assert a.channel.summary(a.k) == b.channel.summary(b.k)
    assert a.channel.event_rows() == b.channel.event_rows()
    assert a.channel.broadcast.delivered.sum() > 0 and a.channel.input.sent.sum() > 0


def test_an_ideal_channel_is_no_channel(tmp_path):
    # every key at its default: no Channel at all; and the channel build on a lossless
    # every-step link reproduces the ideal coupling's numbers exactly
    assert _run(["channel.seed=4"], seconds=0.5).channel is None
    base = _run([], seconds=2.0)
    same = _run(['channel.broadcast.generation="periodic"', "channel.broadcast.period_s=0.001",
                 'channel.input.generation="on_trigger"'], seconds=2.0)
    assert same.channel is not None
    assert np.array_equal(base.ps.x, same.ps.x) and np.array_equal(base.ctrl.u, same.ctrl.u)


def test_the_same_seed_gives_the_same_run_and_another_seed_another(tmp_path):
    outs = []
    for i, seed in enumerate((1, 1, 2)):
        sim = _run(LOSSY + [f"channel.seed={seed}"], seconds=1.0)
        out = sim.result.write(tmp_path / str(i))
        outs.append(out)
    for name in ("vehicles.csv", "channel.csv", "channel_events.csv", "events.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()
    assert (outs[0] / "channel.csv").read_bytes() != (outs[2] / "channel.csv").read_bytes()
    summary = json.loads((outs[0] / "summary.json").read_text())
    ch = summary["channel"]
    assert ch["broadcast"]["sent"] >= ch["broadcast"]["delivered"] > 0
    assert set(ch["broadcast"]["age_s"]) == {"mean", "p95", "max"}


def test_the_record_is_the_slot_reference_not_what_the_follower_believes():
    # with the leader's messages lost the followers track a stale reference: the
    # record's error is against the slot, and it grows
    lossy = _run(["channel.broadcast.loss_p=1.0"], seconds=8.0)
    ideal = _run([], seconds=8.0)
    e_lossy = lossy.result.to_frame()
    e_ideal = ideal.result.to_frame()
    assert np.allclose(e_lossy.ref_x_m, e_ideal.ref_x_m)
    late = lambda f: np.hypot(f.err_x_m, f.err_y_m)[f.time_s >= 6.0].mean()  # noqa: E731
    assert late(e_lossy) > 2 * late(e_ideal)


# -- the section's keys -------------------------------------------------------------------

@pytest.mark.parametrize("override, key", [
    ('channel.broadcast.loss="burst"', "channel.broadcast.loss"),
    ("channel.broadcast.loss_p=1.5", "channel.broadcast.loss_p"),
    ('channel.input.loss="distance"', "channel.input.loss"),
    ('channel.broadcast.generation="on_trigger"', "channel.broadcast.generation"),
    ('channel.broadcast.latency="table"', "channel.broadcast.latency_file"),
    ('channel.broadcast.latency="gamma"', "channel.broadcast.latency_s"),
    ("channel.broadcast.max_latency_s=60", "channel.broadcast.max_latency_s"),
    ("channel.fallback_age_s=0", "channel.fallback_age_s"),
    ("channel.broadcast.period_s=0.0001", "channel.broadcast.period_s"),
    ("channel.broadcst.loss_p=0.1", "channel.broadcst"),
])
def test_bad_channel_keys_are_refused_by_name(override, key):
    extra = ['channel.broadcast.generation="periodic"'] if "period_s" in override else []
    with pytest.raises(ScenarioError) as err:
        sf.load(STANDALONE, overrides=[*extra, override])
    assert err.value.key == key


def test_a_latency_table_that_is_not_one_is_refused(tmp_path):
    bad = tmp_path / "lat.csv"
    bad.write_text("delay\n0.1\n")
    with pytest.raises(ScenarioError, match="no latency_s column"):
        sf.load(STANDALONE, overrides=['channel.broadcast.latency="table"',
                                       f'channel.broadcast.latency_file="{bad}"'])
    bad.write_text("latency_s\n0.1\n-3\n")
    with pytest.raises(ScenarioError, match="line 3"):
        sf.load(STANDALONE, overrides=['channel.broadcast.latency="table"',
                                       f'channel.broadcast.latency_file="{bad}"'])


def test_a_vehicle_taken_by_a_new_owner_starts_afresh():
    # the formations of the demand reuse slots: a slot's new formation must not hold the
    # last formation's leader message, inputs in flight or actuator input
    sc = sf.load(STANDALONE, overrides=["simulation.duration_s=1.0", *LOSSY[:5]])
    sim = Simulation(sc, backend="numpy")
    owners = np.array([0, 0, 1, 1])
    sim.channel.owner = lambda: owners
    for _ in range(200):
        sim.step()
    ch = sim.channel
    ch.broadcast.b_x[0] = 1e6  # what the old owner's message said
    ch.input.act_u[:2] = 99.0
    sim.ctrl.u[0] = (0.5, -0.5)
    owners = np.array([7, 0, -1, 1])  # vehicle 0 taken by formation 7, vehicle 2 idle
    true_x, true_v = sim.reference(sim.k * sim.dt)
    bx, _ = ch.references(sim, sim.k, true_x[None], true_v[None])
    assert ch.broadcast.b_send[0] == sim.k and np.allclose(bx[0, 0], true_x[0])
    assert ch.input.act_u[:2].tolist() == [0.5, -0.5] and ch.input.act_send[0] == -1
    assert ch.broadcast.active.tolist() == [1, 1, 0, 1]
    steps = ch.broadcast.active_steps.copy()
    ch.references(sim, sim.k + 1, true_x[None], true_v[None])
    assert (ch.broadcast.active_steps - steps).tolist() == [1, 1, 0, 1]  # idle: not counted
