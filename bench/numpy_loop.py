"""The baseline: a plain NumPy step loop of the paper's equations.

One control step at a time, vectorised over vehicles and axes with NumPy, exactly the
equations and order of ``sumo_formation.simulation.control_step`` (the package's
reference path): the leader, the law (``controller.evaluate``), the trigger
(``Trigger.mask``), the delay line, forward Euler for the controller
(``controller.integrate``), the exact zero-order hold for the plant. It records what
RunResult records every ``record_every`` steps into preallocated arrays and counts the
triggers. Nothing here is compiled: this is the loop the compiled kernel is measured
against.
"""

from __future__ import annotations

import numpy as np

from sumo_formation import controller as ctl
from sumo_formation import plant as plt_
from sumo_formation.scenario import Scenario
from sumo_formation.leader import Leader, Schedule
from sumo_formation.simulation import build_params


def run_numpy_loop(sc: Scenario) -> dict[str, np.ndarray]:
    """Run a standalone scenario (no fleet copies) step by step; returns the records."""
    sc = sc.expanded()
    law, trig, plant = build_params(sc)
    leader, schedule = Leader.from_scenario(sc), Schedule.from_scenario(sc)
    n, dt, every = len(sc.vehicles), sc.dt_s, sc.record_every
    # positions relative to each vehicle's first formation slot, as Simulation integrates
    # them (full precision far down the road)
    origin = schedule.offsets[0]
    rel = Schedule(schedule.times, schedule.offsets - origin)
    x = np.array([v.position_m for v in sc.vehicles], dtype=float) - origin
    v = np.array([v.velocity_mps for v in sc.vehicles], dtype=float)

    def reference(t):
        pos, vel = leader.at(t)
        return pos + rel.at(t), np.broadcast_to(vel, (n, 2))

    x_r, v_r = reference(0.0)
    st = ctl.init_state(x, v, x_r, v_r, len(law.centres), law)
    delay = plt_.DelayLine(plant.delay_steps, (n, 2))
    n_rec = sc.n_steps // every + 1
    rec = {k: np.full((n_rec, n, 2), np.nan) for k in ("x", "v", "w", "u", "a")}
    triggers = np.zeros((n, 2), dtype=np.int64)
    for k in range(sc.n_steps):
        t = k * dt
        x_r, v_r = reference(t)
        if k % every == 0:
            rec["x"][k // every], rec["v"][k // every] = x + origin, v
        out = ctl.evaluate(x, v, x_r, v_r, st, law)
        mask = trig.mask(out.w, st.u, k == 0)
        np.copyto(st.u, out.w, where=mask)
        triggers += mask
        applied = plt_.saturate(delay.push(st.u), plant.q_star)
        sat_u = plt_.saturate(st.u, plant.q_star)
        acc = (plt_.drag(v, plant.drag_k)
               + plt_.disturbance_force(t, plant) / plant.mass[:, None] + applied)
        ctl.integrate(st, out, v, sat_u, applied, dt, law)
        if k % every == 0:
            rec["w"][k // every], rec["u"][k // every] = out.w, st.u
            rec["a"][k // every] = applied
        plt_.advance(x, v, acc, dt)
    rec["trigger_counts"] = triggers
    return rec
