"""The references of the demand's formations: each member's slot is its cruising leader
plus its offset, moved along the quintic of :func:`sumo_formation.leader.ramp` while a
lane change or a layout change runs, compiled (:func:`_reference_block`) with a Python
float twin of the path (:func:`_quintic_q`) for the per-formation bookkeeping; and
:class:`_References`, the demand's reference source for the kernel."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._jit import njit
from ...leader import ReferenceSource


@njit(cache=True, nogil=True, error_model="numpy")
def _quintic1(t, t0, T):
    """``leader.ramp``'s path ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its rate at
    time ``t`` of a transition starting at ``t0`` (inf: not started) over ``T`` [s] (0: a
    step at ``t0``), in compiled code: ``(q, dq)``, the same operations in the same order
    as the NumPy reference over arrays (tests/sumo/test_demand.py ``_quintic``), so the
    same bits."""
    step = not T > 0
    den = 1.0 if step else T
    tau = (t - t0) / den
    tau = (tau if tau <= 1.0 else 1.0) if tau > 0.0 else 0.0
    dq = tau * tau * (30.0 + tau * (-60.0 + 30.0 * tau)) / den \
        if (tau > 0 and tau < 1 and not step) else 0.0
    q = (1.0 if t >= t0 else 0.0) if step else \
        tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    return q, dq


@njit(cache=True, nogil=True, error_model="numpy")
def _reference_block(ts, t_now, step, SVA, T0, TT, warped, W, WN, P, CUR, LAG, LR, slots,
                     ref_x, ref_v):
    """:meth:`Demand.reference_at` for the formations in ``slots``: each one's cruising
    leader (``SVA``: s, v, a at ``t_now``) plus its offsets at every time of ``ts``,
    written into the slots' rows of ``ref_x`` / ``ref_v`` (K, slots x members, 2)."""
    N = T0.shape[1]
    for i in range(slots.shape[0]):
        r0 = slots[i] * N
        S, V, A = SVA[i, 0], SVA[i, 1], SVA[i, 2]
        for k in range(ts.shape[0]):
            h = ts[k] - t_now
            s = S + V * h + 0.5 * A * h * h
            v = V + A * h
            for m in range(N):
                if warped[i]:  # the clock runs at w (linear in h) over the step
                    dw = (WN[i, m] - W[i, m]) / step
                    tau = (t_now - T0[i, m]) + W[i, m] * h + 0.5 * dw * h * h
                    q, dq = _quintic1(tau, 0.0, TT[i, m])
                    dq = dq * (W[i, m] + dw * h)
                else:
                    q, dq = _quintic1(ts[k], T0[i, m], TT[i, m])
                d0 = CUR[i, m, 0] - P[i, m, 0]
                d1 = CUR[i, m, 1] - P[i, m, 1]
                back = LAG[i, m] + LR[i, m] * h
                ref_x[k, r0 + m, 0] = s + (P[i, m, 0] + d0 * q) - back
                ref_x[k, r0 + m, 1] = P[i, m, 1] + d1 * q
                ref_v[k, r0 + m, 0] = d0 * dq + (v - LR[i, m])
                ref_v[k, r0 + m, 1] = d1 * dq


def _quintic_q(t: float, t0: float, T: float) -> float:
    """:func:`_quintic1`'s path of one time, start and duration (Python floats): the same
    operations in the same order on the same doubles, so the same bits, without a
    dozen NumPy calls on one-element arrays (it runs for every formation and step)."""
    if not T > 0:  # a step at t0 (NaN too)
        return float(t >= t0)
    tau = (t - t0) / T
    tau = (tau if tau < 1.0 else 1.0) if tau > 0.0 else 0.0
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


class _References(ReferenceSource):
    """The kernel's references for all slots (``Simulation.reference_source``): the
    cruising leaders and the offsets of every formation, one block at a time."""

    intervening = True  # never a nominal block: every reference comes from here

    def __init__(self, demand: Any):  # the demand.Demand it serves
        self.demand = demand

    def adjust(self, t, pos, vel, offsets):
        x, v = self.demand.reference_at(np.array([t]))
        return x[0], v[0], np.zeros_like(x[0])

    def block_reference(self, sim, k0: int, n_steps: int):
        ts = (k0 + np.arange(n_steps)) * sim.dt
        return self.demand.reference_at(ts)

    def leader_offsets(self) -> np.ndarray:
        """Each slot vehicle's offset from its formation's leader point (its layout's
        slot; the channel's distance to the broadcaster), (n, 2) [m]; idle slots 0."""
        d = self.demand
        out = np.zeros((d.sim.n, 2))
        for j, k in enumerate(d.slot_of.tolist()):
            if k >= 0:
                out[j * d.size:(j + 1) * d.size] = d.final
        return out
