"""A co-simulation's governed references for a block of control steps, for the kernel:
``Simulation.reference`` under a :class:`~sumo_formation.leader.ReferenceSource` at
every step of the block, computed by the source itself, by one compiled call for the
supervisor (``_governed_block``), or step by step. Imported by the kernel only (it
imports numba)."""

from __future__ import annotations

import numpy as np

from . import _jit, leader

numba = _jit.numba()  # the compiled layer (as in kernel.py)


def governed_reference(sim: "simulation.Simulation", src: "leader.ReferenceSource", k0: int,
                       n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``Simulation.reference`` at steps ``k0 .. k0 + n_steps - 1``, shape (K, n, 2) each,
    under the reference source ``src``: its own ``block_reference`` when it gives one
    (the formations of the demand); one compiled call (``_governed_block``) for one with
    ``block_params`` (:class:`~sumo_formation.supervisor.Supervisor`); else the leader and
    the schedule evaluated for the whole block (``Leader.block``: the same operations as
    ``Leader.at`` / ``Schedule.at``, so the same bits), then its ``adjust`` per step."""
    given = src.block_reference(sim, k0, n_steps)
    if given is not None:
        return given
    lead = sim.leader
    n = sim.n
    ref_x = np.empty((n_steps, n, 2))
    ref_v = np.empty((n_steps, n, 2))
    params = src.block_params()
    if params is not None:
        lag, rate, accel, t_update, held, held_rel = params
        sch = sim.schedule
        _governed_block(k0, n_steps, float(sim.dt), lead.starts, lead.coeffs, lead.dcoeffs,
                        sch.times, sch.offsets, sch.deltas, sch.transitions, float(lag),
                        float(rate), float(accel), float(t_update), bool(rate or accel or lag),
                        np.ascontiguousarray(held, dtype=np.bool_),
                        np.ascontiguousarray(held_rel, dtype=np.float64), ref_x, ref_v)
        return ref_x, ref_v
    return nominal_reference(sim, k0, n_steps, src)


def nominal_reference(sim: "simulation.Simulation", k0: int, n_steps: int,
                      src: "leader.ReferenceSource | None" = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``Simulation.reference`` at steps ``k0 .. k0 + n_steps - 1`` ((K, n, 2) each): the
    leader and the schedule evaluated for the whole block (``Leader.block``: the same
    operations as ``Leader.at`` / ``Schedule.at``, so the same bits), then a source's
    ``adjust`` per step where one is given."""
    lead = sim.leader
    n = sim.n
    ref_x = np.empty((n_steps, n, 2))
    ref_v = np.empty((n_steps, n, 2))
    ts = (k0 + np.arange(n_steps)) * sim.dt
    pos, vel = lead.block(ts)
    offsets, rates, _ = sim.schedule.block(ts)  # (K, n, 2)
    moving = np.zeros(n_steps, dtype=bool)
    if sim.schedule.smooth:
        moving = np.array([sim.schedule.rate(float(t)) is not None for t in ts])
    held = src.held if src is not None else None
    for s in range(n_steps):
        if src is not None:
            p, v, o = src.adjust(float(ts[s]), pos[s], vel[s], offsets[s])
        else:
            p, v, o = pos[s], vel[s], offsets[s]
        ref_x[s] = p + o
        if moving[s]:  # as Simulation.reference
            r = rates[s]
            if held is not None and held.any():
                r = np.where(held[:, None], 0.0, r)
            ref_v[s] = v + r
        else:
            ref_v[s] = v
    return ref_x, ref_v


def _build_governed(fp):
    """The governed block (see _build for ``fp``)."""

    def governed_block(k0, n_steps, dt, starts, coeffs, dcoeffs, sched_times, sched_offsets,
                       sched_deltas, sched_trans, lag, rate, accel, t_update, governed, held,
                       held_rel, ref_x, ref_v):
        """governed_reference for :class:`~sumo_formation.supervisor.Supervisor`, compiled:
        per step the leader's segment and polynomial (leader.segment, leader.horner), the
        offsets in force, the governed leader's lag and rate (as ``Supervisor.adjust``)
        and the held slots, a transition's blended offsets and their rate (``leader.ramp``,
        as ``Schedule.at`` / ``rate``); the same operations in the same order, so the same
        bits."""
        n = ref_x.shape[1]
        has_vel = dcoeffs.shape[2] > 0
        k0 = k0 + 0 * fp
        for k in range(n_steps):
            t = (k0 + k) * dt
            seg = leader.segment(starts, t)
            row = leader.segment(sched_times, t)
            moving, rs, rsd = False, 1.0, 0.0
            if sched_trans[row] > 0.0:
                moving, rs, rsd, _ = leader.ramp(t, sched_times[row], sched_trans[row])
            p = np.empty(2)
            v = np.empty(2)
            for a in range(2):
                p[a] = leader.horner(coeffs[seg, a], t)
                v[a] = leader.horner(dcoeffs[seg, a], t) if has_vel else 0.0
            if governed:
                h = t - t_update
                p[0] = p[0] - (lag + rate * h + 0.5 * accel * h * h)
                p[1] = p[1] - 0.0
                v[0] = v[0] - (rate + accel * h)
                v[1] = v[1] - 0.0
            for i in range(n):
                for a in range(2):
                    if held[i]:
                        o = held_rel[i, a]
                    elif moving:
                        o = sched_offsets[row - 1, i, a] + sched_deltas[row, i, a] * rs
                    else:
                        o = sched_offsets[row, i, a]
                    ref_x[k, i, a] = p[a] + o
                    if moving:
                        ref_v[k, i, a] = v[a] + (0.0 if held[i] else sched_deltas[row, i, a] * rsd)
                    else:
                        ref_v[k, i, a] = v[a]

    return governed_block


_governed_block = numba.njit(cache=True, nogil=True)(
    _build_governed(_jit.fingerprint(leader.segment, leader.horner, leader.ramp)))
