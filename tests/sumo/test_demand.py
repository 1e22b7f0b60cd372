"""Formations in the demand (sumo/formations/demand.py): the scenario section, the entry times, the
insertion rule, the quintic, and real runs on the motorway (one formation merging from
the on-ramp; SUMO's CACC on the same vehicles; no formation at all)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_testnet import pair_in_demand
from sumo_formation import load
from sumo_formation.leader import ramp
from sumo_formation.sumo import cosim, tables
from sumo_formation.sumo.formations import demand as dm, governor, plan, references
from sumo_formation.supervisor import Traffic
from sumo_formation.sumo.road import RoadFrame

ROOT = Path(__file__).resolve().parents[2]
MOTORWAY = ROOT / "scenarios" / "motorway.toml"
PENETRATION = ROOT / "scenarios" / "motorway-penetration.toml"
NET = ROOT / "networks" / "motorway.net.xml"


def test_sections_load():
    sc = load(MOTORWAY)
    fm = sc.formations
    assert fm.at_s == (5.0,) and fm.layout == "column" and fm.ramp_share == 1.0
    assert sc.traffic.ramp_route == ("ramp0", "ramp1", "merge", "main1")
    assert sc.sumo.emissions
    pen = load(PENETRATION)
    assert pen.formations.share == 0.1 and pen.formations.at_s == ()
    assert pen.duration_s == 3600.0 and not pen.sumo.fcd_all


def test_paper_scenario_records_no_new_keys():
    """summary.json of the paper's scenarios records what it always did."""
    d = load(ROOT / "scenarios" / "paper.toml").to_dict()
    assert "formations" not in d
    assert "ramp_route" not in d["traffic"] and "emissions" not in d["sumo"]


def test_entry_times_poisson_seeded_and_share():
    sc = load(PENETRATION)
    a, b = plan.entry_times(sc), plan.entry_times(sc)
    assert a == b  # seeded
    c = plan.entry_times(replace(sc, seed=sc.seed + 1))
    assert a != c
    # 10 % of 5000 veh/h in formations of 4: 125 an hour, Poisson
    n = np.array([len(plan.entry_times(replace(sc, seed=s))) for s in range(40)])
    assert abs(n.mean() - 125) < 3 * math.sqrt(125 / 40)
    ramp = np.mean([o == "ramp" for s in range(10) for _, o in plan.entry_times(replace(sc, seed=s))])
    assert abs(ramp - 0.12) < 0.04
    times = [t for t, _ in a]
    assert times == sorted(times) and 0 <= times[0] and times[-1] < sc.duration_s


def test_entry_times_uniform_and_none():
    sc = load(PENETRATION, ["formations.arrivals=\"uniform\""])
    t = np.array([x for x, _ in plan.entry_times(sc)])
    assert len(t) == 125 and np.allclose(np.diff(t), 3600 / 125)
    assert plan.entry_times(load(PENETRATION, ["formations.control=\"none\""])) == []


def _quintic(t, t0, T):
    """The NumPy formulation of ``leader.ramp``'s path ``10 tau^3 - 15 tau^4 + 6 tau^5``
    and its rate, element-wise over arrays of times ``t``, starts ``t0`` (inf: not
    started) and durations ``T`` [s] (0: a step at ``t0``): what demand.py computed before
    its compiled ``_quintic1`` (and ``_quintic_q``) took over, kept as their reference."""
    T = np.asarray(T, dtype=float)
    step = ~(T > 0)
    den = np.where(step, 1.0, T)
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = (t - t0) / den
        # clipped to [0, 1], NaN (and anything not above 0) to 0
        tau = np.where(tau > 0.0, np.minimum(tau, 1.0), 0.0)
        dq = np.where((tau > 0) & (tau < 1) & ~step,
                      tau * tau * (30.0 + tau * (-60.0 + 30.0 * tau)) / den, 0.0)
        q = np.where(step, (t >= t0).astype(float),
                     tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)))
    return q, dq


def test_quintic_is_leader_ramp():
    ts = np.linspace(-1.0, 9.0, 101)
    q, dq = _quintic(ts[:, None], np.array([[0.5, np.inf]]), 6.0)
    for k, t in enumerate(ts):
        moving, s, sd, _ = ramp(float(t), 0.5, 6.0)
        assert q[k, 0] == pytest.approx(s if moving or t >= 0.5 + 6.0 else 0.0, abs=1e-12)
        assert dq[k, 0] == pytest.approx(sd if moving else 0.0, abs=1e-12)
    assert not q[:, 1].any() and not dq[:, 1].any()  # not started: the previous offsets


def test_quintic_of_one_time_is_the_array_path_bit_for_bit():
    """offsets_at and the lateral guard use _quintic_q (Python floats): the same bits as
    _quintic's path over arrays, signed zeros, steps (T <= 0, NaN), starts not reached,
    not started (inf) and NaN included."""
    rng = np.random.default_rng(7)
    m = 20_000
    t = rng.uniform(-5.0, 30.0, m)
    t0 = rng.uniform(-5.0, 30.0, m)
    T = rng.choice([0.0, -1.0, np.nan, 1e-9, 0.1, 3.0, 6.0, 40.0], m) * rng.uniform(0.5, 2.0, m)
    t0[rng.random(m) < 0.1] = np.inf
    t0[rng.random(m) < 0.02] = np.nan
    same = rng.random(m) < 0.05  # t exactly at its start, and exactly at its end
    t0[same] = t[same]
    end = (rng.random(m) < 0.05) & (T > 0)
    t[end] = t0[end] + T[end]
    q, _ = _quintic(t, t0, T)
    one = np.array([references._quintic_q(a, b, c) for a, b, c in zip(t.tolist(), t0.tolist(),
                                                               T.tolist())])
    assert np.array_equal(q.view(np.int64), one.view(np.int64))


def test_speed_limit_edge_by_bisect_is_the_frames():
    """The speed limit's edge (RoadFrame.edge_index_of: bisect on the edges' starts) is
    RoadFrame.edge_index_at's, on the edges' boundaries and next to them, beyond both ends
    and for NaN."""
    for edges, origin in ((["main0", "merge", "main1"], 0.0), (["ramp0", "ramp1", "merge",
                                                                 "main1"], 37.5)):
        fr = RoadFrame.from_net(NET, edges, 0, origin)
        index = fr.edge_index_of
        starts = fr.edge_start_path_m - fr.s_origin_m
        probes = np.concatenate([starts, np.nextafter(starts, -np.inf),
                                 np.nextafter(starts, np.inf),
                                 np.linspace(-500.0, fr.length_m + 500.0, 997), [np.nan]])
        got = [index(s) for s in probes.tolist()]
        assert got == fr.edge_index_at(probes).tolist()
        assert set(got) == set(range(len(edges)))


def _speed_and_hold_back_numpy(x, v, v_allow, lead, gap, ts, td, tw, tv, target, f_v, f_s,
                               lane_end_s, ramp_d, lag, lag_rate, width_m, lane_w,
                               standstill, headway, slow, release_rate, decel, accel,
                               spacing, step, decel_limit):
    """The NumPy formulation governor._speed_and_hold_back replaced (Demand._decide's tail,
    _cut_in and _hold_back as they were), as the reference it must match bit for bit."""
    n = len(x)
    governed, brake = False, 0.0
    cap = np.full(n, np.inf)
    if ts.size:
        cut = np.zeros(n, dtype=bool)
        for i in np.flatnonzero(lead >= 0).tolist():
            j = int(lead[i])
            ahead = (x[:, 0] > ts[j]) & (np.abs(x[:, 1] - td[j]) < (width_m + tw[j]) / 2)
            cut[i] = bool(ahead.any())
        for i in np.flatnonzero(cut).tolist():
            room = max(float(gap[i]) - standstill, 0.0)
            cap[i] = min(room / max(headway, 1e-3), math.sqrt(
                float(tv[lead[i]]) ** 2 + 2.0 * slow * room))
    if not math.isnan(lane_end_s) and f_s < lane_end_s + n * spacing:
        on = x[:, 1] < ramp_d / 2
        room = np.maximum(lane_end_s - plan.LANE_END_MARGIN_M - x[:, 0], 0.0)
        cap = np.where(on, np.minimum(cap, np.sqrt(2.0 * decel * room)), cap)
    held = np.isfinite(cap)
    held[0] = False
    if np.isfinite(cap[0]) and cap[0] < target:
        target, governed = float(cap[0]), True
    free = ~held
    lim = float(v_allow[free].min())
    if lim < target:
        target, governed = lim, True
    has = (lead >= 0) & free
    if has.any():
        vi, vl = v[has, 0], tv[lead[has]]
        room = np.maximum(gap[has] - standstill, 0.5)
        with np.errstate(invalid="ignore"):
            need = np.where(vi > vl, (vi * vi - vl * vl) / (2.0 * room), 0.0)
        brake = float(need.max()) * plan.BRAKE_MARGIN
    a = (target - f_v) / plan.SPEED_TAU_S
    f_a = min(max(a, -(slow if governed else decel)), accel)
    if brake > 0.0 and brake > -f_a:
        f_a = -min(brake, decel_limit)
        governed = True
    if f_v + f_a * step < 0:
        f_a = -f_v / step
    cap = np.where(held, cap, np.inf)
    v_next = f_v + f_a * step
    release = np.minimum(np.minimum(plan.RELEASE_MPS, lag / step),
                         np.maximum(v_allow - v_next, 0.0))
    want = np.where(np.isfinite(cap), np.maximum(v_next - cap, 0.0), -release)
    order = np.argsort(-x[:, 0]).tolist()
    near = width_m + lane_w
    for a_, i in enumerate(order):
        if want[i] > 0:
            for k in order[a_ + 1:]:
                if abs(x[k, 1] - x[i, 1]) < near:
                    want[k] = max(want[k], want[i])
    up = max(decel_limit - max(-f_a, 0.0), 0.0) * step
    down = release_rate * step
    rate = np.clip(want, lag_rate - down, lag_rate + up)
    rate = np.clip(rate, -lag / step, max(v_next, 0.0))
    for a_, i in enumerate(order):
        for k in order[a_ + 1:]:
            if abs(x[k, 1] - x[i, 1]) < near:
                need = rate[i] + max(lag[i] - lag[k], 0.0) / plan.LAG_CATCH_S
                rate[k] = min(max(rate[k], need), max(v_next, 0.0))
    return f_a, governed, rate, bool(np.isfinite(cap).any())


def _reference_at_numpy(self, ts):
    """The NumPy formulation Demand.reference_at replaced (references._reference_block compiles
    it element by element), vectorised over the formations; ``self`` a Demand or a
    stand-in with its fields."""
    sim = self.sim
    K, n, N = len(ts), sim.n, self.size
    ref_x = np.zeros((K, n, 2))
    ref_v = np.zeros((K, n, 2))
    slots = np.flatnonzero(self.slot_of >= 0)
    if not slots.size:
        return ref_x, ref_v
    fs = [self.formations[int(self.slot_of[j])] for j in slots.tolist()]
    t_now = self.t_lead
    h = ts - t_now  # (K,)
    S, V, A = (np.array([getattr(f, a) for f in fs], dtype=float)[:, None]
               for a in ("s", "v", "a"))
    s = S + V * h + 0.5 * A * h * h  # (m, K)
    v = V + A * h
    T0 = np.array([f.t0 for f in fs], dtype=float)  # (m, N)
    TT = np.array([f.T for f in fs], dtype=float)
    warped = np.array([f.warped for f in fs])
    q = np.empty((len(fs), K, N))
    dq = np.empty((len(fs), K, N))
    nw = ~warped
    if nw.any():
        q[nw], dq[nw] = _quintic(ts[None, :, None], T0[nw][:, None, :], TT[nw][:, None, :])
    if warped.any():  # a lane change pausing or going on: its clock runs at w (linear in h)
        W = np.array([f.w for f in fs], dtype=float)[warped][:, None, :]
        WN = np.array([f.w_next for f in fs], dtype=float)[warped][:, None, :]
        dw = (WN - W) / self.step_s
        hh = h[None, :, None]
        tau = (t_now - T0[warped])[:, None, :] + W * hh + 0.5 * dw * hh * hh
        qw, dqw = _quintic(tau, 0.0, TT[warped][:, None, :])
        q[warped], dq[warped] = qw, dqw * (W + dw * hh)
    P = np.array([f.prev for f in fs], dtype=float)  # (m, N, 2)
    delta = np.array([f.cur for f in fs], dtype=float) - P
    off = P[:, None] + delta[:, None] * q[..., None]  # (m, K, N, 2)
    LAG = np.array([f.lag for f in fs], dtype=float)[:, None, :]
    LR = np.array([f.lag_rate for f in fs], dtype=float)[:, None, :]
    back = LAG + LR * h[None, :, None]  # held back [m], (m, K, N)
    rx = np.empty((len(fs), K, N, 2))
    rx[..., 0] = s[:, :, None] + off[..., 0] - back
    rx[..., 1] = off[..., 1]
    rv = delta[:, None] * dq[..., None]
    rv[..., 0] += v[:, :, None] - LR
    by_slot_x = ref_x.reshape(K, -1, N, 2)  # views: (K, slots, members, 2)
    by_slot_v = ref_v.reshape(K, -1, N, 2)
    by_slot_x[:, slots] = rx.transpose(1, 0, 2, 3)
    by_slot_v[:, slots] = rv.transpose(1, 0, 2, 3)
    return ref_x, ref_v


def _hold_back_cases(count, seed):
    """Random states of a formation of four in motorway traffic: cut-ins (a vehicle
    between members in their lane), the acceleration lane's end, stopped traffic,
    infinite and NaN gaps and speeds, lags and their rates of either sign."""
    rng = np.random.default_rng(seed)
    lanes = np.array([-3.75, 0.0, 3.75, 7.5])
    for _ in range(count):
        n, m = 4, int(rng.integers(0, 12))
        x = np.empty((n, 2))
        x[:, 0] = 500.0 - np.arange(n) * rng.choice([8.0, 12.0, 20.0]) + rng.normal(0, 3, n)
        x[:, 1] = rng.choice(lanes, n) + rng.choice([0.0, 0.0, 1.0], n) * rng.normal(0, 1, n)
        v = np.column_stack([rng.choice([0.0, 5.0, 20.0, 30.0], n) + rng.uniform(0, 3, n),
                             rng.normal(0, 0.3, n)])
        ts = rng.uniform(440.0, 540.0, m)
        td = rng.choice(lanes, m) + rng.normal(0, 0.3, m)
        tw = rng.choice([1.8, 2.5], m)
        tv = rng.choice([0.0, 10.0, 25.0, 33.0], m) + rng.uniform(0, 2, m)
        lead = rng.integers(-1, max(m, 1), n).astype(np.int64) if m else np.full(n, -1)
        gap = rng.uniform(-2.0, 60.0, n)
        v_allow = rng.uniform(0.0, 35.0, n)
        for arr, vals in ((gap, [np.inf, np.nan, 0.0]), (v_allow, [np.inf, np.nan, 0.0])):
            pick = rng.random(n) < 0.15
            arr[pick] = rng.choice(vals, int(pick.sum()))
        if not m:
            gap[:], v_allow[:] = np.inf, np.inf
        lag = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, 15, n))
        lag_rate = np.where(rng.random(n) < 0.3, 0.0, rng.normal(0, 2, n))
        f_s = float(x[0, 0])
        lane_end = math.nan if rng.random() < 0.5 else f_s + float(rng.uniform(-60, 60))
        yield (x, v, v_allow, lead, gap, ts, td, tw, tv, float(rng.uniform(20, 36)),
               float(rng.choice([0.0, 0.01, 15.0, 30.0])), f_s, lane_end, -3.75, lag,
               lag_rate, 1.8, 3.75, 2.5, 1.2, 1.5, 1.0, 3.0, 1.5, 10.0, 0.1, 3.5)


def test_speed_and_hold_back_is_the_numpy_formulation_bit_for_bit():
    """The compiled tail of Demand._decide (and, without numba, the same function run by
    Python) gives the NumPy formulation's acceleration, verdict, hold-back rates and
    intrusion, the same bits, on 20 000 random states."""
    fn = governor._speed_and_hold_back
    py = getattr(fn, "py_func", fn)
    checked = 0
    for k, case in enumerate(_hold_back_cases(20_000, 11)):
        want = _speed_and_hold_back_numpy(*case)
        args = (*case[:16], np.argsort(-case[0][:, 0]).astype(np.int64), *case[16:],
                governor._HOLD_CONSTS)
        for got in ((fn(*args),) if k % 4 else (fn(*args), py(*args))):
            assert np.float64(got[0]).view(np.int64) == np.float64(want[0]).view(np.int64)
            assert bool(got[1]) == want[1] and bool(got[3]) == want[3]
            assert np.array_equal(np.asarray(got[2]).view(np.int64), want[2].view(np.int64))
            checked += 1
    assert checked > 20_000


def _reference_cases(count, seed):
    """Stand-ins for a Demand with random formations in random slots: transitions not
    started (t0 = inf), steps (T = 0), running, done, warped clocks, lags."""
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    N, cap = 4, 6
    for _ in range(count):
        fs, slot_of = [], -np.ones(cap, dtype=np.int64)
        for j in rng.choice(cap, size=rng.integers(0, cap + 1), replace=False).tolist():
            t0 = rng.uniform(-5.0, 15.0, N)
            t0[rng.random(N) < 0.2] = np.inf
            T = rng.choice([0.0, 0.5, 3.0, 6.0], N)
            warped = rng.random() < 0.4
            w = rng.choice([1.0, 0.0, 0.3], N) if warped else np.ones(N)
            w_next = rng.choice([1.0, 0.0, 0.7], N) if warped else np.ones(N)
            fs.append(SimpleNamespace(
                s=rng.uniform(0, 3000), v=rng.uniform(0, 35), a=rng.uniform(-3, 2),
                t0=t0, T=T, w=w, w_next=w_next, warped=bool(warped),
                prev=rng.normal(0, 5, (N, 2)), cur=rng.normal(0, 5, (N, 2)),
                lag=rng.uniform(0, 30, N) * (rng.random(N) < 0.3),
                lag_rate=rng.uniform(-2, 2, N) * (rng.random(N) < 0.3)))
            slot_of[j] = len(fs) - 1
        t = float(rng.uniform(0, 12))
        K = int(rng.choice([1, 100]))
        ts = t + np.arange(K) * 1e-3 + 1e-3
        yield SimpleNamespace(sim=SimpleNamespace(n=cap * N), size=N, slot_of=slot_of,
                              formations=fs, t_lead=t, step_s=0.1), ts


def test_reference_block_is_the_numpy_formulation_bit_for_bit():
    """Demand.reference_at (one compiled call, and without numba the same function run by
    Python) gives the NumPy formulation's references, the same bits, on 3000 random sets
    of formations."""
    fn = references._reference_block
    checked = 0
    for k, (fake, ts) in enumerate(_reference_cases(3000, 5)):
        want = _reference_at_numpy(fake, ts)
        got = dm.Demand.reference_at(fake, ts)
        assert all(np.array_equal(g.view(np.int64), w.view(np.int64))
                   for g, w in zip(got, want)), k
        if k % 50 == 0 and hasattr(fn, "py_func"):  # the Python fallback, the same
            references._reference_block = fn.py_func
            try:
                got = dm.Demand.reference_at(fake, ts)
            finally:
                references._reference_block = fn
            assert all(np.array_equal(g.view(np.int64), w.view(np.int64))
                       for g, w in zip(got, want)), k
        checked += int(fake.slot_of.max() >= 0)
    assert checked > 2000


def test_ramp_route_frame_builds():
    """The lane check looks at each edge's own stretch: the acceleration lane's end (its
    S-curve into main1's right lane) no longer refuses the ramp route."""
    fr = RoadFrame.from_net(NET, ["ramp0", "ramp1", "merge", "main1"], 0, 0.0)
    assert [e.widths_m.size for e in fr.edge_lanes] == [1, 1, 4, 3]
    main = RoadFrame.from_net(NET, ["main0", "merge", "main1"], 0, 0.0)
    assert main.lanes_at(1600.0).centres_d[0] == pytest.approx(-3.75)  # the acceleration lane


def test_detectors_follow_the_frame(tmp_path):
    from sumo_formation.sumo.detectors import write_detectors

    fr = RoadFrame.from_net(NET, ["main0", "merge", "main1"], 0, 0.0)
    lay = write_detectors(tmp_path / "d.add.xml", NET, ["main0", "merge", "main1"],
                          [1000.0, 1750.0, 2500.0], tmp_path, 60.0, frame=fr)
    merge = lay[lay.station == 1]
    assert sorted(merge.lane_id) == ["merge_0", "merge_1", "merge_2", "merge_3"]
    start = fr.edge_start_path_m[1]
    assert np.allclose(merge.pos_m, 1750.0 - start)  # every lane of the edge alike
    main1 = lay[lay.station == 2]
    assert np.allclose(main1.pos_m, 2500.0 - fr.edge_start_path_m[2])
    # without the frame each SUMO index sums its own lanes: the merge's lane 3 has no
    # predecessor of index 3, its loop would lie 1750 m down a 300 m lane: it is missed
    old = write_detectors(tmp_path / "o.add.xml", NET, ["main0", "merge", "main1"],
                          [1750.0], tmp_path, 60.0)
    assert sorted(old.lane_id) == ["merge_0", "merge_1", "merge_2"]


def _demand_for(sc):
    """A Demand's insertion rule without SUMO (nothing but its geometry is used)."""
    d = dm.Demand.__new__(dm.Demand)
    d.sc, d.cfg, d.sup_cfg = sc, sc.formations, sc.supervisor
    d.size = len(sc.vehicles)
    d.length_m, d.width_m = sc.metrics.footprint_m
    d.final = plan.layout_offsets(sc, 3.75)
    d.lane_d = 0.0
    d.ramp = {"d": -3.75}
    return d


def test_insertion_refuses_a_vehicle_between_slots():
    sc = load(MOTORWAY, ["formations.layout=\"column\"", "formations.ramp_share=0.0"])
    d = _demand_for(sc)
    f = plan.Formation(0, "F0", "main", 0.0, ("F0.0", "F0.1", "F0.2", "F0.3"))
    lane = np.zeros(4)
    one = lambda s, v=30.0, dd=0.0: (["x"], np.array([s]), np.array([dd]), np.array([v]),
                                     np.array([4.5]), np.array([1.8]))  # noqa: E731
    front = 100.0  # slots' fronts at 100, 80, 60, 40 m
    assert d._free(f, front, lane, 30.0, [], *[np.zeros(0)] * 5)
    assert not d._free(f, front, lane, 30.0, *one(70.0))  # between slots 1 and 2
    assert d._free(f, front, lane, 30.0, *one(300.0))  # far ahead
    assert not d._free(f, front, lane, 30.0, *one(106.0))  # just ahead: 1.5 m gap
    assert d._free(f, front, lane, 30.0, *one(70.0, dd=3.75))  # beside, in the next lane
    assert not d._free(f, front, lane, 30.0, *one(25.0, v=45.0))  # closing fast from behind
    assert d._free(f, front, lane, 30.0, *one(-100.0, v=30.0))  # well behind, same speed


def _changing(d, T=5.0, tau=2.0):
    """A formation whose member 0 changes from lane 0 (d = 0) to lane 1 (d = 3.75) over
    ``T``, ``tau`` into it; the other members keep their lane."""
    n = d.size
    f = plan.Formation(0, "F0", "main", 0.0, tuple(f"F0.{m}" for m in range(n)))
    f.prev = np.zeros((n, 2))
    f.prev[:, 0] = -15.0 * np.arange(n)
    f.cur = f.prev.copy()
    f.cur[0, 1] = 3.75
    f.t0, f.T = np.full(n, 10.0 - tau), np.full(n, T)
    f.T[1:] = 0.0
    f.w, f.w_next = np.ones(n), np.ones(n)
    x = f.prev.copy()
    x[:, 0] += 1000.0
    q, _ = _quintic(np.array([tau]), 0.0, T)
    x[0, 1] = 3.75 * float(q[0])
    v = np.zeros((n, 2))
    v[:, 0] = 25.0
    return f, x, v


def _one(s, d, v, length=4.5, width=1.8):
    return Traffic(["bg"], np.array([s]), np.array([d]), np.array([v]),
                      np.array([length]), np.array([width]))


def test_lane_change_pauses_for_a_vehicle_alongside():
    """A member moving into the next lane pauses (its clock slows at the slew rate) while
    a vehicle is alongside there or comes alongside at its closing speed; one well
    behind at the same speed, one on the other side, one two lanes over leave it going."""
    sc = load(MOTORWAY)
    d = _demand_for(sc)
    d.step_s = 0.1
    f, x, v = _changing(d)
    slew = d.step_s / plan.WARP_SLEW_S
    front = x[0, 0]
    alongside = _one(front + 1.0, 3.75, 25.0)  # in the target lane, overlapping
    assert d._lateral_guard(f, 10.0, x, v, alongside)[0] == pytest.approx(1.0 - slew)
    f.w[0] = 0.0  # already paused: stays paused
    assert d._lateral_guard(f, 10.0, x, v, alongside)[0] == 0.0
    f.w[0] = 1.0
    coming = _one(front - 30.0, 3.75, 40.0)  # 25 m behind, closing at 15 m/s
    assert d._lateral_guard(f, 10.0, x, v, coming)[0] < 1.0
    for clear in (_one(front - 60.0, 3.75, 25.0),   # well behind at the same speed
                  _one(front + 1.0, -3.75, 25.0),   # alongside on the other side
                  _one(front + 1.0, 7.5, 25.0),     # alongside two lanes over
                  Traffic.empty()):
        w = d._lateral_guard(f, 10.0, x, v, clear)
        assert (w == 1.0).all()
    # members whose lane change is not running keep their clocks at 1
    assert (d._lateral_guard(f, 10.0, x, v, alongside)[1:] == 1.0).all()
    # a finished lane change is never paused
    f2, x2, v2 = _changing(d, tau=6.0)
    assert (d._lateral_guard(f2, 10.0, x2, v2, alongside) == 1.0).all()


def test_lane_change_timed_at_a_crawl_speeds_up():
    """A lane change timed at a crawl (80 s: its heading limit at 0.5 m/s) speeds its clock
    up by at most the slew rate a step towards what the heading limit allows at the
    member's speed now, never past MAX_WARP; one timed at its speed keeps 1."""
    sc = load(MOTORWAY)
    d = _demand_for(sc)
    d.step_s = 0.1
    slew = d.step_s / plan.WARP_SLEW_S
    f, x, v = _changing(d, T=80.0, tau=10.0)
    w = d._lateral_guard(f, 10.0, x, v, Traffic.empty())
    assert w[0] == pytest.approx(1.0 + slew) and (w[1:] == 1.0).all()
    f.w[0] = 16.1
    w = d._lateral_guard(f, 10.0, x, v, Traffic.empty())
    assert w[0] == pytest.approx(min(80.0 / 5.0, plan.MAX_WARP))  # 16: 5 s at 25 m/s
    # a vehicle alongside still pauses it
    w = d._lateral_guard(f, 10.0, x, v, _one(x[0, 0] + 1.0, 2.7, 25.0))
    assert w[0] == pytest.approx(16.1 - slew)
    f2, x2, v2 = _changing(d, T=5.0, tau=2.0)
    assert (d._lateral_guard(f2, 10.0, x2, v2, Traffic.empty()) == 1.0).all()


def test_lane_change_slows_with_a_member_that_brakes():
    """A lane change timed at 25 m/s (5 s) whose member has braked to 2 m/s slows its
    clock towards the rate the heading limit allows at 2 m/s (about 0.25)."""
    sc = load(MOTORWAY)
    d = _demand_for(sc)
    d.step_s = 0.1
    f, x, v = _changing(d, T=5.0, tau=2.0)
    v[0, 0] = 2.0
    need = d._lane_change_s(3.75, 2.0)
    assert need > 5.0
    w = 1.0
    for _ in range(10):
        f.w[0] = w
        w = float(d._lateral_guard(f, 10.0, x, v, Traffic.empty())[0])
    assert w == pytest.approx(5.0 / need)


def test_paused_reference_is_continuous_and_stops():
    """While the clock slows from 1 to 0 the lateral reference's position and velocity
    stay continuous across SUMO steps, and at 0 the member's reference stands still
    laterally; the effective start moves on by the time lost."""
    sc = load(MOTORWAY)
    d = _demand_for(sc)
    d.step_s = 0.1
    f, x, v = _changing(d)
    f.s, f.v, f.a, f.lag, f.lag_rate = 0.0, 0.0, 0.0, np.zeros(d.size), np.zeros(d.size)
    d.t_lead = 10.0
    d.slot_of = np.array([0])
    d.formations = [f]
    f.slot = 0

    class _Sim:
        n = d.size
    d.sim = _Sim()
    ys, vys = [], []
    t = 10.0
    t00 = float(f.t0[0])
    for k in range(12):  # slow down to a stop over WARP_SLEW_S = 5 steps, then hold
        f.w_next = np.ones(d.size)
        f.w_next[0] = max(float(f.w[0]) - d.step_s / plan.WARP_SLEW_S, 0.0)
        ts = t + np.array([0.0, 0.05, 0.1 - 1e-12])
        rx, rv = d.reference_at(ts)
        ys.append(rx[:, 0, 1])
        vys.append(rv[:, 0, 1])
        h = d.step_s
        dw = f.w_next - f.w
        f.t0 = f.t0 + h * (1.0 - f.w) - 0.5 * dw * h * h / d.step_s
        f.w = f.w_next
        t += h
        d.t_lead = t
    ends = np.array([y[-1] for y in ys[:-1]])
    starts = np.array([y[0] for y in ys[1:]])
    assert np.allclose(ends, starts, atol=1e-9)
    vends = np.array([u[-1] for u in vys[:-1]])
    vstarts = np.array([u[0] for u in vys[1:]])
    assert np.allclose(vends, vstarts, atol=1e-6)
    assert vys[0][0] > 0.5 and abs(vys[-1][0]) < 1e-12 and abs(vys[-1][-1]) < 1e-12
    assert np.ptp(np.concatenate(ys[6:])) < 1e-12  # standing still laterally
    # the clock ran 1 s of 1.2 s, half of the 0.5 s slew lost: t0 moved by 0.95 s
    assert float(f.t0[0]) - t00 == pytest.approx(1.2 - 0.25, abs=1e-9)


def test_stop_and_go_counts_drops():
    rows = []
    speeds = [30, 30, 10, 12, 30, 8, 30]
    for k, v in enumerate(speeds):
        for lane in range(2):
            rows.append({"station": 0, "station_m": 1000.0, "lane": lane, "begin_s": 60.0 * k,
                         "flow_vph": 1000.0, "speed_mps": float(v)})
    out = tables.stop_and_go(pd.DataFrame(rows))["0"]
    assert out["drops_below_60kmh"] == 2
    assert out["speed_std_mps"] == pytest.approx(float(np.std(speeds, ddof=1)))


@pytest.fixture(scope="module")
def motorway_run(tmp_path_factory):
    from sumo_formation.sumo.cosim import run_cosim

    out = tmp_path_factory.mktemp("motorway")
    res = run_cosim(load(MOTORWAY), out)
    res.write(out)
    return out, res


def test_motorway_formation_merges_and_forms(motorway_run):
    out, res = motorway_run
    assert res.status == "finished"
    fm = pd.read_csv(out / "formations.csv")
    assert list(fm.columns) == list(plan.FORMATION_COLUMNS)
    f = fm.iloc[0]
    assert f.status == "left" and f.lane_changes == 2  # merge, then into the middle lane
    assert 5.0 <= f.formed_s < f.left_s
    # a lane change, not a swerve: below 2 m/s sideways and 10 degrees off the road
    assert 0.3 < f.peak_lateral_speed_mps < 2.0 and f.peak_heading_deg < 10.0
    assert f.min_gap_m > 5.0  # 10 m bumper gaps in the column
    v = pd.read_csv(out / "vehicles.csv")
    formed = v[(v.time_s > f.formed_s) & (v.time_s < f.left_s)]
    assert len(formed) and (formed.lane == 1).all()  # the column in the middle lane
    assert np.abs(formed.y_m - 3.75).max() < 0.2
    s = json.loads((out / "summary.json").read_text())
    assert s["sumo"]["collisions"] == {**s["sumo"]["collisions"], "total": 0, "involving_formation": 0}
    assert s["formations"] == {**s["formations"], "due": 1, "entered": 1, "completed": 1}
    assert s["classes"]["formation"]["vehicles"] == 4
    assert s["classes"]["car"]["co2_g_per_km"] > 50  # the emission device ran
    trips = pd.read_csv(out / "trips.csv")
    assert (trips[trips["class"] == "formation"].formation == "F0").all()


def test_motorway_fcd_matches_vehicles(motorway_run):
    out, res = motorway_run
    v = pd.read_csv(out / "vehicles.csv")
    rows = []
    for _, el in ET.iterparse(out / "sumo" / "fcd.xml"):
        if el.tag == "timestep":
            t = round(float(el.get("time")) - res.sumo_start_s, 3)
            rows += [(t, x.get("id"), float(x.get("x")), float(x.get("y"))) for x in el
                     if x.get("id", "").startswith("F0.")]
            el.clear()
    f = pd.DataFrame(rows, columns=["time_s", "vehicle", "fx", "fy"])
    v["time_s"] = v.time_s.round(3)
    m = v.merge(f, on=["time_s", "vehicle"])
    assert len(m) == len(v) > 1000
    assert np.hypot(m.X_m - m.fx, m.Y_m - m.fy).max() < 0.01


@pytest.mark.parametrize("control", ["cacc", "none"])
def test_native_and_none(tmp_path, control):
    from sumo_formation.sumo.cosim import run_cosim

    sc = load(MOTORWAY, [f"formations.control=\"{control}\"", "simulation.duration_s=60.0"])
    res = run_cosim(sc, tmp_path)
    res.write(tmp_path)
    fm = pd.read_csv(tmp_path / "formations.csv")
    trips = pd.read_csv(tmp_path / "trips.csv")
    if control == "none":
        assert fm.empty and not (trips["class"] == "formation").any()
    else:
        assert len(fm) == 1 and fm.status.iloc[0] in ("driving", "left")
        own = trips[trips["class"] == "formation"]
        assert len(own) == 4 and own.vtype.str.startswith("formation_cacc").all()


def test_plot_a_traffic_run(motorway_run, tmp_path):
    """``sumo-formation plot`` on a run with formations in the demand writes its figures;
    the space-time diagram draws the formation over the traffic."""
    import subprocess
    import sys

    out, _ = motorway_run
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "plot", str(out), "--out",
                           str(tmp_path / "fig")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == ["formations.png", "spacetime.png", "stations.png"]
    from sumo_formation.plots.traffic import read_fcd_road, spacetime_figure

    summary = json.loads((out / "summary.json").read_text())
    fcd = read_fcd_road(out, summary)
    fig = spacetime_figure(fcd, pd.read_csv(out / "formations.csv"), summary)
    line = [ln for ln in fig.axes[0].lines if ln.get_label() == "F0 x_m"][0]
    v = pd.read_csv(out / "vehicles.csv")
    first = v[v.vehicle == "F0.0"]
    # the fcd trajectory is the controller's: within 0.01 m where both sampled
    xs = dict(zip(np.round(line.get_xdata(), 3), line.get_ydata()))
    diffs = [abs(xs[round(t, 3)] - x) for t, x in zip(first.time_s, first.x_m) if round(t, 3) in xs]
    assert len(diffs) > 100 and max(diffs) < 0.01
    bad = subprocess.run([sys.executable, "-m", "sumo_formation", "plot", str(out), "--animate"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_study_of_traffic_variants_is_one_kind(tmp_path):
    from sumo_formation.errors import ScenarioError
    from sumo_formation.study.metrics import TrafficMetricsConfig
    from sumo_formation.study.spec import load_study

    st = load_study(ROOT / "scenarios" / "study-penetration.toml")
    assert isinstance(st.metrics, TrafficMetricsConfig)
    assert len(st.cases()) == 48 and {c.variant.kind for c in st.cases()} == {"traffic"}
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(f'scenario = "{PENETRATION}"\nseeds = [0]\n'
                     '[variants.a]\nkind = "traffic"\n[variants.b]\nkind = "background"\n')
    with pytest.raises(ScenarioError) as info:
        load_study(mixed)
    assert info.value.key == "variants"


def test_traffic_measures_on_the_run(motorway_run):
    """The study's measures of a traffic case, from the run folder's own files."""
    from sumo_formation.study.metrics import traffic_measures
    from sumo_formation.study.variants import VariantRun

    out, res = motorway_run
    vr = VariantRun("traffic", res.sc, out, res.sumo_dir, res.sumo_start_s, (), ())
    m = traffic_measures(vr, res.sumo_start_s, res.sumo_start_s + res.sc.duration_s, 2)
    trips = pd.read_csv(out / "trips.csv")
    win = trips[trips.depart_s >= res.sumo_start_s - 1e-6]
    assert m["travel_time_per_veh_s"] == pytest.approx(win.travel_time_s.mean())
    assert m["formation_vehicles"] == 4
    assert m["co2_g_per_km"] == pytest.approx(win.co2_g.sum() / (win.route_length_m.sum() / 1000))
    assert m["speed_drops"] >= 0


def test_triggers_per_vehicle(motorway_run):
    out, _ = motorway_run
    tr = pd.read_csv(out / "triggers.csv")
    assert list(tr.columns) == list(plan.TRIGGER_COLUMNS)
    assert sorted(tr.vehicle.unique()) == ["F0.0", "F0.1", "F0.2", "F0.3"]
    both = tr[tr.axis == "both"].set_index("vehicle").triggers
    xy = tr[tr.axis != "both"].groupby("vehicle").triggers.sum()
    assert (both == xy).all()
    fm = pd.read_csv(out / "formations.csv")
    assert both.sum() == fm.triggers.iloc[0]
    assert ((tr.rate_10ms_pct > 80) & (tr.rate_10ms_pct < 100)).all()


def test_trip_classes_from_sumo_vclass():
    assert tables.trip_class("passenger") == "car" and tables.trip_class("truck") == "truck"
    assert tables.trip_class("bus") == "bus" and tables.trip_class("bicycle") == "bicycle"


def test_formations_on_a_users_sumocfg(tmp_path):
    """Formations in the demand on a real network with the user's own .sumocfg (the
    bundled Hamburg one): its background traffic is loaded, not silently dropped, and its
    vehicle classes are SUMO's."""
    from sumo_formation.sumo.cosim import run_cosim

    nets = ROOT / "networks" / "tavf-hamburg"
    scen = pair_in_demand(tmp_path / "hh.toml", nets / "network.net.xml.gz", ["538341579#0"],
                          sumo=f'config = "{nets / "run_simulation.sumocfg"}"\nwarmup_s = 60.0')
    res = run_cosim(load(scen), tmp_path / "out")
    assert res.status == "finished"
    classes = set(res.trips["class"])
    assert {"car", "formation"} <= classes and len(res.trips) > 100
    assert (tmp_path / "out" / "sumo" / "run.sumocfg").is_file()
    assert res.formations.entered_s.iloc[0] >= 1.0


@pytest.mark.sumo
def test_one_context_circle_gives_each_members_circle(tmp_path, monkeypatch):
    """What a formation sees (Demand._traffic, from one context subscription around its
    first member) is, vehicle for vehicle and in the same order, the union of SUMO's own
    context subscriptions of 250 m on the other members (kept beside it for the check),
    with the first member's circle by SUMO's rule; also while the circle is widened
    again (its pad forgotten every 11th call) and while a member is missing from it (one
    dropped every 7th call: its own subscription stands in)."""
    import libsumo
    from traci import constants as tc

    calls = {"traffic": 0, "context": 0, "own": 0, "wide": 0, "vehicles": 0}
    original_insert = dm.Demand._insert

    def insert(self, f, *a, **kw):
        original_insert(self, f, *a, **kw)
        for vid in f.ids[1:]:
            self.conn.vehicle.subscribeContext(vid, tc.CMD_GET_VEHICLE_VARIABLE,
                                               plan.CONTEXT_RANGE_M, (tc.VAR_POSITION, tc.VAR_SPEED))

    original_sub = libsumo.vehicle.subscribeContext

    def subscribe(vid, domain, dist, *a):
        if dist > plan.CONTEXT_RANGE_M:
            calls["wide"] += 1
        elif calls.get("in_traffic"):
            calls["own"] += 1
        return original_sub(vid, domain, dist, *a)

    original_context = dm.Demand._context

    def context(self, f, big):
        calls["context"] += 1
        if calls["context"] % 11 == 0:
            f.ctx_pad_m = 0.0
        big, centres = original_context(self, f, big)
        if calls["context"] % 7 == 0:
            big = {v: r for v, r in big.items() if v != f.ids[2]}
        return big, centres

    original_traffic = dm.Demand._traffic

    def traffic(self, f, ctx):
        calls["in_traffic"] = True
        tr = original_traffic(self, f, ctx)
        calls["in_traffic"] = False
        big = self.conn.vehicle.getContextSubscriptionResults(f.ids[0])
        pos = tc.VAR_POSITION
        ex, ey = big[f.ids[0]][pos]
        around = {v: r for v, r in big.items()
                  if math.sqrt((ex - r[pos][0]) ** 2 + (ey - r[pos][1]) ** 2) <= plan.CONTEXT_RANGE_M}
        for vid in f.ids[1:]:
            around.update(ctx[vid])  # SUMO's own circle of that member
        want = [v for v in around if v not in f.ids]
        assert list(tr.ids) == want
        calls["traffic"] += 1
        calls["vehicles"] += len(want)
        return tr

    monkeypatch.setattr(dm.Demand, "_insert", insert)
    monkeypatch.setattr(dm.Demand, "_context", context)
    monkeypatch.setattr(dm.Demand, "_traffic", traffic)
    monkeypatch.setattr(libsumo.vehicle, "subscribeContext", subscribe)
    # the check's own subscriptions stay (a member back in the circle drops only its own)
    monkeypatch.setattr(libsumo.vehicle, "unsubscribeContext", lambda *a: None)
    sc = load(PENETRATION, ["simulation.duration_s=150.0", "sumo.warmup_s=150.0"])
    res = cosim.run_cosim(sc, tmp_path)
    assert res.status == "finished", res.message
    assert calls["traffic"] > 500 and calls["vehicles"] > 10 * calls["traffic"]
    assert calls["wide"] > 10 and calls["own"] > 10, calls


def test_motorway_members_never_drive_backwards(motorway_run):
    from conftest import backward_steps

    out, _ = motorway_run
    assert backward_steps(out / "sumo" / "fcd.xml", ("F",)) == []


@pytest.mark.sumo
def test_a_ramp_at_an_angle_is_refused_before_sumo_starts(tmp_path):
    """Formations from a real interchange's on-ramp (the A10 at Königs Wusterhausen, an
    OSM network from SUMO 0.27 inside the eclipse-sumo wheel): the ramp meets the motorway
    at an angle, where the road frame would put its members 120 m off any lane (SUMO died
    of signal 11 at their entry). Refused by validate, naming the ramp's edge."""
    from sumo_formation.sumo.session import sumo_binary

    net = sumo_binary().resolve().parents[1] / "tools" / "game" / "A10KW" / "osm.net.xml"
    path = tmp_path / "a10.toml"
    path.write_text(f"""extends = "{MOTORWAY}"
name = "a10-ramp"
[road]
network = "{net}"
route = ["264308383", "4054057", "264308376"]
reference_lane = 1
[traffic]
demand_vph = 1200.0
ramp_route = ["256366918", "24498409", "4054057", "264308376"]
[detectors]
stations_m = [100.0, 500.0]
[formations]
lane = 1
cruise_mps = 25.0
""")
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "validate", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert ("traffic.ramp_route: formations cannot enter from edge '24498409': its lane "
            "'24498409_0' does not run beside the main carriageway" in proc.stderr)
    # on the main road only, the same interchange validates
    ok = subprocess.run([sys.executable, "-m", "sumo_formation", "validate", str(path),
                         "--set", "formations.ramp_share=0.0"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr


def test_formations_in_the_demand_stream_as_asked(tmp_path):
    """simulation.stream = true was ignored in silence by a run with formations in the
    demand (a crash then lost every table), later refused; it now streams their
    vehicles.csv, byte for byte the in-memory table; "auto" keeps it in memory."""
    from sumo_formation import load

    sets = ["sumo.warmup_s=5.0", "simulation.duration_s=20.0"]
    assert load(MOTORWAY, ["simulation.stream=true"]).streams is True
    assert load(MOTORWAY, ["simulation.duration_s=36000.0"]).streams is False
    for name, extra in (("mem", []), ("streamed", ["simulation.stream=true"])):
        run = cosim.run_cosim(load(MOTORWAY, sets + extra), tmp_path / name)
        run.write(tmp_path / name)
    a, b = (tmp_path / n / "vehicles.csv" for n in ("mem", "streamed"))
    assert a.read_bytes() == b.read_bytes() and len(a.read_bytes().splitlines()) > 100
    assert not list((tmp_path / "streamed").glob(".*.part"))


@pytest.mark.parametrize("ramp, words", [
    ('["nope", "e1"]', r"edges not in the network: \['nope'\]"),
    ('["e1", "e2"]', "must start off road.route and join it"),
])
def test_a_ramp_route_is_checked_without_formations_too(ramp, words):
    """traffic.ramp_route was checked only with [formations]: a bad one in a run of one
    formation validated and failed in SUMO."""
    from sumo_formation.errors import ScenarioError

    with pytest.raises(ScenarioError, match=words) as info:
        load(ROOT / "scenarios" / "paper.toml", [f"traffic.ramp_route={ramp}"])
    assert info.value.key == "traffic.ramp_route"


def test_a_ramp_column_longer_than_the_ramp_is_refused_before_sumo_starts():
    """formations.spacing_m = 170 on the motorway's ramp (ramp1 198 m + the merge's
    acceleration lane 294 m) put the front members past the lane's end: the formation
    waited for room it could never get and never entered, and nothing said why."""
    from sumo_formation.errors import ScenarioError
    from sumo_formation.sumo import checks

    with pytest.raises(ScenarioError) as err:
        checks.load(MOTORWAY, ["formations.spacing_m=170"])
    assert err.value.key == "formations.spacing_m"
    assert "at most 152.6 m here" in str(err.value) and "'ramp1'" in str(err.value)
    checks.load(MOTORWAY, ["formations.spacing_m=150"])  # 485 m of 493: fits
    checks.load(MOTORWAY, ["formations.spacing_m=170", "formations.ramp_share=0"])
