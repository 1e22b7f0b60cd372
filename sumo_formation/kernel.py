"""The compiled step loop: the blocks' compiled entries composed into one function.

Each block keeps its NumPy reference and its compiled entry side by side in its own file
(``leader.segment`` / ``horner``, ``controller.law_entry`` ..., ``plant.saturate_entry``
..., a trigger rule's ``fire``; :func:`sumo_formation._jit.jitable`); this module only
composes them: :func:`_build` makes the function that advances every vehicle by ``K``
control steps at once (``advance_block``, compiled per trigger rule and cached by numba,
:func:`kernel_for`), and :class:`Kernel` feeds it the state of a
:class:`~sumo_formation.simulation.Simulation` (its :class:`~sumo_formation.fleet.
FleetState`, updated in place) and its :class:`~sumo_formation.record.RunResult` (the
samples written into the result's buffers, the triggers and barrier onsets handed over
as ``Simulation.step`` does): the same vehicles.csv, triggers.csv, events.csv.

Equations and order are those of ``control_step`` (``controller.evaluate``,
``Trigger.mask``, ``DelayLine.push``, ``controller.integrate``, ``plant.advance``), operand
by operand. The only functions that are not plain IEEE arithmetic are NumPy's: its
vectorised ``exp`` and ``tanh`` (which differ from the C library's in the last bit of
about one value in four; in this event-triggered loop such a bit moves a trigger by a
step after 40 s and the positions by 0.02 m) and the summation order of ``np.einsum``.
So the kernel calls NumPy's own exp and tanh inner loops (found through the public
ufunc struct, checked at import; :data:`NP_LOOPS`) and sums in einsum's order (checked
at import; :data:`EINSUM_PAIRS`): it then reproduces the NumPy path to the last bit
(``tests/test_kernel.py``). Without them (``SUMO_FORMATION_KERNEL_LIBM=1``, or an
unexpected NumPy build) it uses the C library and stays within the contract over 10 s.
The NumPy path (``Simulation(..., backend="numpy")``) stays the reference.

Vehicles are independent of each other (the reference is the shared leader): the outer
loop runs over blocks of :data:`VEHICLE_BLOCK` vehicles (``prange`` in the parallel
build), each block over the K steps, and within a step over the block's (vehicle, axis)
entries in contiguous memory (SIMD). The numbers a vehicle gets do not depend on K, on
the vehicles beside it or on the thread: 50 s in one block, in 1 ms blocks or in SUMO's
0.1 s steps give the same bits. :meth:`Kernel.prefetch` computes the next block in the
process's worker thread (the kernel runs without the GIL) while the caller steps SUMO;
under a supervisor only while it does not intervene, the block then kept only if it
still does not after its next decision.

Importing this module imports numba (the package's other modules do not).
"""

from __future__ import annotations

import math
import os
import queue
import threading
import numpy as np

from . import _jit, controller, leader, plant, triggers

numba = _jit.numba()  # the compiled layer: numba imported, the blocks' entries registered
from numba import prange  # noqa: E402

from .governed import governed_reference, nominal_reference  # noqa: E402 - after numba's set-up

HAVE_NUMBA = True
#: Fleets at least this large run the kernel on every core (numba ``parallel=True``)
#: when numba has at least PARALLEL_MIN_THREADS threads; below that the threads' start
#: costs more than it saves, and with two (often one core's hyperthreads) one of them is
#: better left to SUMO, which runs beside the prefetched kernel (measured: no gain
#: from two threads on a 2-vCPU machine).
PARALLEL_MIN_VEHICLES = 256
PARALLEL_MIN_THREADS = 4
#: Smallest block (control steps x vehicles) computed ahead in the worker thread by
#: Kernel.prefetch: below it the hand-over of the GIL between the worker and the caller's
#: SUMO calls costs more than the kernel (measured on the paper's 4-vehicle
#: co-simulation: the listener takes 0.27 s with every block computed ahead, 0.18 s
#: with none).
PREFETCH_MIN_VEHICLE_STEPS = 20_000
#: Vehicles per block of the kernel: a thread's unit of work, and the batch of values
#: NumPy's exp and tanh loops get per step.
VEHICLE_BLOCK = 64
#: Upper bound of steps x vehicles x 2 in one kernel call (the per-step flag and
#: value arrays are that large: 8 MB of float64 at most).
MAX_BLOCK_ENTRIES = 1 << 20

# Bits of the per-step flag array.
FLAG_TRIGGER = 1
FLAG_ONSET = 2
#: the plant held the vehicle at standstill (plant.standstill_entry), longitudinal entries
FLAG_STANDSTILL = 4


# NumPy's own exp and tanh loops and np.einsum's order (nploops.py)
from .nploops import (EINSUM_PAIRS, NP_LOOPS,  # noqa: E402
                      _np_exp_loop, _np_tanh_loop)


def _build(vehicle_range, fire, fp, channel=False):
    """The kernel's Python function over the blocks' compiled entries, looping over
    vehicles with ``vehicle_range`` (``prange`` or ``range``) and triggering with the rule's
    ``fire``. A closure: numba's cache keys it on the closure's contents, so that the
    parallel and the serial build and every rule keep their own compiled code, and on
    ``fp`` (:func:`sumo_formation._jit.fingerprint` of the entries), so that a changed
    entry compiles the kernel again (numba's cache watches the caller's file only).
    ``channel``: the channel build (sumo_formation/channel: released inputs travel over
    the input link to the actuator, which the plant follows; the controller's own delay
    line holds what it sent); a constant of the closure, so that the ideal build's code
    holds no branch of it."""

    def advance_block(k0, n_steps, law_k, literal, trig_p, q_star, eps, dt, delay_steps,
                      every, rec_first, lead_starts, lead_coeffs, lead_dcoeffs, sched_times,
                      sched_offsets, sched_deltas, sched_trans, ref_given, ref_x, ref_v,
                      np_loops, einsum_pairs, centres,
                      drag_k, mass, dist_amp, dist_omega, dist_phase, dist_axis, origin,
                      x, v, psi1, psi2, xs, vs, eta1, eta2, h_hat, w_hat, u, buf, head,
                      trigger_counts, update_counts, max_abs_a, max_abs_w, barrier_counts,
                      prev_violated, flags, values, rec_t, rec_x, rec_v, rec_ref, rec_err,
                      rec_w, rec_u, rec_a, in_period, in_lost, in_lat, q_send, q_u, act_send,
                      act_u, buf_act, in_sent, in_delivered, in_active, true_ref):
        """Advance all vehicles from global step ``k0`` by ``n_steps`` control steps.

        Every per-vehicle array comes flattened, (vehicle, axis) -> 2 i + j: the state
        (``x ... u`` shape (2n,), ``w_hat`` (2n m,), ``buf`` (max(D, 1), 2n)), the
        accumulators (``trigger_counts`` ... ``prev_violated``, (2n,); ``update_counts``
        (n,)), ``sched_offsets`` and ``sched_deltas`` (F, 2n), ``origin`` (2n,), and they are
        updated in place; ``sched_trans`` (F,) holds the phases' transition times.
        ``law_k`` is controller.law_constants(), ``trig_p`` the rule's parameter vector.
        ``flags[s, 2i+j]`` gets FLAG_TRIGGER / FLAG_ONSET bits of step ``k0 + s`` and
        ``values[s, 2i+j]`` the law's value (the held command's new value where it
        triggered). Samples at global steps ``k`` with ``k % every == 0`` go to row
        ``k // every - rec_first`` of the ``rec_*`` arrays ((R, 2n); ``rec_t`` (R,)). With
        ``ref_given`` the reference of step ``k0 + s`` is ``ref_x[s]``, ``ref_v[s]`` ((2n,)
        each, as ``Simulation.reference`` gives it) instead of the leader's polynomial plus
        the schedule's offsets (blended along ``leader.ramp`` while a phase's transition
        runs, their rate added to the leader's velocity). Returns the delay line's new head.
        The channel build's input link: ``in_lost``, ``in_lat`` (n_steps, n) its draws,
        ``q_send`` (C, n) / ``q_u`` (C, 2n) the inputs in flight, ``act_send`` (n,) /
        ``act_u`` (2n,) the actuator's newest, ``buf_act`` its delay line (as ``buf``),
        ``in_sent`` / ``in_delivered`` (n,) the counts of the ``in_active`` (n,) ones;
        ``in_period`` > 0 releases every
        that many steps instead of the trigger rule (channel.input.generation =
        "periodic"); ``true_ref`` (n_steps, 2n) the slots' own references, recorded
        (``ref_x`` then holds what the followers know of them). The ideal build ignores
        them.
        """
        n = x.shape[0] // 2
        m = centres.shape[0]
        k0 = k0 + 0 * fp  # (fp: see _build)

        # -- what every vehicle shares: leader, schedule row, disturbance, per step ---------
        lead_pos = np.empty((n_steps, 2))
        lead_vel = np.empty((n_steps, 2))
        sched_row = np.empty(n_steps, dtype=np.int64)
        sched_moving = np.zeros(n_steps, dtype=np.bool_)
        sched_s = np.zeros(n_steps)
        sched_sd = np.zeros(n_steps)
        dist = np.empty((n_steps, 2))
        has_vel = lead_dcoeffs.shape[2] > 0
        for s in range(n_steps):
            k = k0 + s
            t = k * dt
            seg = leader.segment(lead_starts, t)
            row = leader.segment(sched_times, t)
            sched_row[s] = row
            if sched_trans[row] > 0.0:
                mv, rs, rsd, _ = leader.ramp(t, sched_times[row], sched_trans[row])
                sched_moving[s] = mv
                sched_s[s] = rs
                sched_sd[s] = rsd
            for j in range(2):
                lead_pos[s, j] = leader.horner(lead_coeffs[seg, j], t)
                lead_vel[s, j] = leader.horner(lead_dcoeffs[seg, j], t) if has_vel else 0.0
                dist[s, j] = plant.disturbance_entry(t, dist_amp, dist_omega, dist_phase,
                                                     dist_axis, j)
            if k % every == 0:
                rec_t[k // every - rec_first] = t

        width = law_k[controller.K_WIDTH]
        half_dt2 = 0.5 * dt * dt

        n_blocks = (n + VEHICLE_BLOCK - 1) // VEHICLE_BLOCK
        for blk in vehicle_range(n_blocks):
            # a block of vehicles, as its nb * 2 (vehicle, axis) entries e = 2 b + j, global
            # index g = g0 + e into the flattened (n, 2) arrays: every loop below runs over
            # contiguous memory (SIMD), the RBF arrays transposed to (node, entry)
            i0 = blk * VEHICLE_BLOCK
            nb = min(n, i0 + VEHICLE_BLOCK) - i0
            E = 2 * nb
            g0 = 2 * i0
            W = np.empty((m, E))
            for e in range(E):
                for q in range(m):
                    W[q, e] = w_hat[(g0 + e) * m + q]
            # the basis K (node, entry): one exponential per node and entry, its arguments
            # in ex_in, its values written by NumPy's loop into the basis itself
            ex_out = np.empty((m, E))
            n_ex = m * E
            ex_in = np.empty(n_ex)
            ex_val = ex_out.reshape(n_ex)
            ex_args = np.empty(2, dtype=np.intp)
            ex_args[0] = ex_in.ctypes.data
            ex_args[1] = ex_val.ctypes.data
            th_in = np.empty(2 * E)
            th_out = np.empty(2 * E)
            th_args = np.empty(2, dtype=np.intp)
            th_args[0] = th_in.ctypes.data
            th_args[1] = th_out.ctypes.data
            ex_dims = np.empty(1, dtype=np.intp)
            ex_dims[0] = n_ex
            th_dims = np.empty(1, dtype=np.intp)
            th_dims[0] = 2 * E
            unit = np.empty(2, dtype=np.intp)
            unit[0] = 8
            unit[1] = 8
            eps_e = np.empty(E)
            mass_e = np.empty(E)
            negk_e = np.empty(E)
            for e in range(E):
                eps_e[e] = eps[e & 1]
                mass_e[e] = mass[i0 + (e >> 1)]
                negk_e[e] = -drag_k[i0 + (e >> 1)]
            x_r_ = np.empty(E)
            v_r_ = np.empty(E)
            alpha_ = np.empty(E)
            s_m_ = np.empty(E)
            f_hat_ = np.empty(E)
            barrier_ = np.empty(E)
            U_ = np.empty(E)
            violated_ = np.empty(E, dtype=np.bool_)
            l0 = np.empty(E)
            l1 = np.empty(E)
            trig_ = np.empty(E, dtype=np.bool_)
            w_ = np.empty(E)
            h = head
            for s in range(n_steps):
                k = k0 + s
                first = k == 0
                record = k % every == 0
                r = k // every - rec_first
                row = sched_row[s]
                moving = sched_moving[s]
                rs = sched_s[s]
                rsd = sched_sd[s]
                lp0, lp1 = lead_pos[s, 0], lead_pos[s, 1]
                lv0, lv1 = lead_vel[s, 0], lead_vel[s, 1]
                d0, d1 = dist[s, 0], dist[s, 1]
                # -- phase 1: the RBF basis (controller.rbf_basis) -------------------------
                for q in range(m):
                    cq = centres[q]
                    for e in range(E):
                        ex_in[q * E + e] = controller.rbf_argument(v[g0 + e], cq, width)
                if np_loops:
                    _np_exp_loop(ex_args.ctypes.data, ex_dims.ctypes.data, unit.ctypes.data, 0)
                else:
                    for e in range(n_ex):
                        ex_val[e] = math.exp(ex_in[e])
                # -- phase 2: controller.evaluate up to the tanh arguments ---------------
                # f_hat's sum over the nodes, in np.einsum's order (see _einsum_order)
                if einsum_pairs:
                    for e in range(E):
                        l0[e] = 0.0
                        l1[e] = 0.0
                    q = 0
                    while m - q >= 8:
                        for o in range(6, -1, -2):
                            for e in range(E):
                                l0[e] = W[q + o, e] * ex_out[q + o, e] + l0[e]
                                l1[e] = W[q + o + 1, e] * ex_out[q + o + 1, e] + l1[e]
                        q += 8
                    while q < m:
                        for e in range(E):
                            l0[e] = W[q, e] * ex_out[q, e] + l0[e]
                        if q + 1 < m:
                            for e in range(E):
                                l1[e] = W[q + 1, e] * ex_out[q + 1, e] + l1[e]
                        else:
                            for e in range(E):
                                l1[e] = 0.0 * 0.0 + l1[e]
                        q += 2
                    for e in range(E):
                        f_hat_[e] = (0.0 + (l0[e] + l1[e])) / law_k[controller.K_G]
                else:
                    for e in range(E):
                        acc_f = 0.0
                        for q in range(m):
                            acc_f += W[q, e] * ex_out[q, e]
                        f_hat_[e] = acc_f / law_k[controller.K_G]
                # the references of the block's entries (one branch per step)
                if ref_given:
                    for e in range(E):
                        x_r_[e] = ref_x[s, g0 + e]
                        v_r_[e] = ref_v[s, g0 + e]
                elif moving:  # a transition: Schedule.at / rate, Simulation.reference
                    for e in range(E):
                        dlt = sched_deltas[row, g0 + e]
                        x_r_[e] = ((lp0 if (e & 1) == 0 else lp1)
                                   + (sched_offsets[row - 1, g0 + e] + dlt * rs))
                        v_r_[e] = (lv0 if (e & 1) == 0 else lv1) + dlt * rsd
                else:
                    for e in range(E):
                        x_r_[e] = (lp0 if (e & 1) == 0 else lp1) + sched_offsets[row, g0 + e]
                        v_r_[e] = lv0 if (e & 1) == 0 else lv1
                for e in range(E):
                    gi = g0 + e
                    x_r = x_r_[e]
                    v_r = v_r_[e]
                    alpha, s_m, z2, barrier, violated, U = controller.law_entry(
                        literal, law_k, x[gi], v[gi], x_r, v_r, psi1[gi], psi2[gi], xs[gi],
                        vs[gi], eta1[gi], eta2[gi], h_hat[gi], f_hat_[e])
                    alpha_[e] = alpha
                    s_m_[e] = s_m
                    violated_[e] = violated
                    barrier_[e] = barrier
                    U_[e] = U
                    th_in[2 * e] = U * z2 / eps_e[e]
                    th_in[2 * e + 1] = law_k[controller.K_RHO_BAR] * z2 / eps_e[e]
                if np_loops:
                    _np_tanh_loop(th_args.ctypes.data, th_dims.ctypes.data, unit.ctypes.data, 0)
                else:
                    for e in range(2 * E):
                        th_out[e] = math.tanh(th_in[e])
                if record:
                    for e in range(E):
                        gi = g0 + e
                        rec_x[r, gi] = x[gi] + origin[gi]
                        rec_v[r, gi] = v[gi]
                        # the record's reference is the slot's own (with a channel the
                        # controller tracks what it knows of it)
                        xt = true_ref[s, gi] if channel else x_r_[e]
                        rec_ref[r, gi] = xt + origin[gi]
                        rec_err[r, gi] = x[gi] - xt
                # -- phase 3: the law, trigger, delay line, integration, plant -----------
                if channel:
                    # the command and the trigger of every entry first: a vehicle's two
                    # axes' inputs travel in one message
                    for e in range(E):
                        gi = g0 + e
                        w = controller.command_entry(law_k, U_[e], th_out[2 * e],
                                                     th_out[2 * e + 1])
                        ui = u[gi]
                        if in_period > 0:
                            trig = first or k % in_period == 0
                        else:
                            trig = first or fire(w, ui, trig_p)
                        trig_[e] = trig
                        u[gi] = w if trig else ui
                        w_[e] = w
                        values[s, gi] = w
                        trigger_counts[gi] += 1 if trig else 0
                    # the input link: a released input sent, the actuator's newest taken
                    C_in = q_send.shape[0]
                    slot = k % C_in
                    for b in range(nb):
                        i = i0 + b
                        if trig_[2 * b] or trig_[2 * b + 1]:
                            update_counts[i] += 1
                            in_sent[i] += in_active[i]
                            L = in_lat[s, i]
                            if not in_lost[s, i] and L < C_in:
                                in_delivered[i] += in_active[i]
                                at = (k + L) % C_in
                                q_send[at, i] = k
                                q_u[at, 2 * i] = u[2 * i]
                                q_u[at, 2 * i + 1] = u[2 * i + 1]
                        if q_send[slot, i] >= 0:
                            if q_send[slot, i] > act_send[i]:  # else overtaken: dropped
                                act_send[i] = q_send[slot, i]
                                act_u[2 * i] = q_u[slot, 2 * i]
                                act_u[2 * i + 1] = q_u[slot, 2 * i + 1]
                            q_send[slot, i] = -1
                for e in range(E):
                    gi = g0 + e
                    xi = x[gi]
                    vi = v[gi]
                    if channel:  # the command and the trigger were taken above
                        w = w_[e]
                        ui = u[gi]
                        trig = trig_[e]
                    else:
                        w = controller.command_entry(law_k, U_[e], th_out[2 * e],
                                                     th_out[2 * e + 1])
                        ui = u[gi]
                        trig = first or fire(w, ui, trig_p)
                        trig_[e] = trig
                        ui = w if trig else ui
                        u[gi] = ui
                        values[s, gi] = w
                        trigger_counts[gi] += 1 if trig else 0
                    # DelayLine.push; with a channel the actuator's own line feeds the
                    # plant and the controller's holds what it sent
                    if delay_steps == 0:
                        delayed = act_u[gi] if channel else ui
                        own = ui
                    else:
                        own = buf[h, gi]
                        buf[h, gi] = ui
                        if channel:
                            delayed = buf_act[h, gi]
                            buf_act[h, gi] = act_u[gi]
                        else:
                            delayed = own
                    applied = plant.saturate_entry(delayed, q_star)
                    own_applied = plant.saturate_entry(own, q_star) if channel else applied
                    sat_u = plant.saturate_entry(ui, q_star)
                    acc = plant.acceleration_entry(negk_e[e], vi, d0 if (e & 1) == 0 else d1,
                                                   mass_e[e], applied)
                    # RunResult's extremes and barrier onsets
                    aa = abs(applied)
                    if aa > max_abs_a[gi] or aa != aa:
                        max_abs_a[gi] = aa
                    aw = abs(w)
                    if aw > max_abs_w[gi] or aw != aw:
                        max_abs_w[gi] = aw
                    violated = violated_[e]
                    onset = violated and not prev_violated[gi]
                    barrier_counts[gi] += 1 if violated else 0
                    prev_violated[gi] = violated
                    flags[s, gi] = (FLAG_TRIGGER if trig else 0) | (FLAG_ONSET if onset else 0)
                    if record:
                        rec_w[r, gi] = w
                        rec_u[r, gi] = ui
                        rec_a[r, gi] = applied
                    (psi1[gi], psi2[gi], xs[gi], vs[gi], eta1[gi], eta2[gi],
                     h_hat[gi]) = controller.integrate_entry(
                        literal, law_k, dt, vi, psi1[gi], psi2[gi], xs[gi], vs[gi], eta1[gi],
                        eta2[gi], h_hat[gi], alpha_[e], s_m_[e], f_hat_[e], sat_u,
                        own_applied)
                    xn, vn = plant.advance_entry(xi, vi, acc, dt, half_dt2)
                    if (e & 1) == 0 and vn < 0.0:  # no driving backwards (plant.advance)
                        xn, vn = plant.standstill_entry(xi, vi, acc)
                        flags[s, gi] |= FLAG_STANDSTILL
                    x[gi], v[gi] = xn, vn
                for b in range(nb if not channel else 0):
                    if trig_[2 * b] or trig_[2 * b + 1]:
                        update_counts[i0 + b] += 1
                # the RBF weights (controller.integrate, last)
                for q in range(m):
                    for e in range(E):
                        W[q, e] = controller.weight_entry(law_k, dt, W[q, e], barrier_[e],
                                                          ex_out[q, e])
                if delay_steps > 0:
                    h = (h + 1) % delay_steps
            for e in range(E):
                for q in range(m):
                    w_hat[(g0 + e) * m + q] = W[q, e]
        if delay_steps > 0:
            return (head + n_steps) % delay_steps
        return head

    return advance_block


#: The compiled kernels made so far: (rule, parallel) -> numba dispatcher.
_KERNELS: dict = {}
_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")


def _entries(rule: str):
    return (triggers.module(rule).fire, leader.segment, leader.horner, leader.ramp,
            controller.rbf_argument, controller.law_entry, controller.command_entry,
            controller.integrate_entry, controller.weight_entry, plant.saturate_entry,
            plant.disturbance_entry, plant.acceleration_entry, plant.advance_entry,
            plant.standstill_entry)


def kernel_for(rule: str, parallel: bool = False, channel: bool = False):
    """The compiled block function for a trigger rule (serial or ``parallel``; the
    ``channel`` build), made on first use (from numba's cache when it holds it)."""
    key = (rule, bool(parallel), bool(channel))
    fn = _KERNELS.get(key)
    if fn is None:
        fire = triggers.module(rule).fire
        py = _build(prange if parallel else range, fire, _jit.fingerprint(*_entries(rule)),
                    bool(channel))
        fn = _KERNELS[key] = numba.njit(parallel=bool(parallel), **_OPTIONS)(py)
    return fn


def compile_seconds(rule: str = "dynamic") -> float:
    """Seconds numba takes to compile the serial kernel from scratch (not from its
    cache and without touching it), for reporting compile time apart."""
    import time

    fn = kernel_for(rule)
    if not fn.signatures:  # pragma: no cover - called before the kernel ran once
        raise RuntimeError("run the kernel once before timing its compilation")
    fresh = numba.njit(cache=False, nogil=True, error_model="numpy")(
        _build(range, triggers.module(rule).fire, _jit.fingerprint(*_entries(rule))))
    t0 = time.perf_counter()
    fresh.compile(fn.signatures[0])
    return time.perf_counter() - t0


class Kernel:
    """The compiled step loop of one :class:`~sumo_formation.simulation.Simulation`.

    Holds the constants packed for :func:`advance_block`; :meth:`advance` runs it on the
    simulation's own state arrays and feeds its RunResult exactly as ``Simulation.step``
    and ``RunResult.observe_step`` / ``record`` do.
    """

    def __init__(self, sim: "simulation.Simulation", parallel: bool | None = None):
        law, trig, plant = sim.law, sim.trigger, sim.plant
        if law.q_star != plant.q_star:  # pragma: no cover - build_params makes them equal
            raise ValueError("the law's and the plant's saturation bounds differ")
        self.rule = trig.rule
        self.law_k = controller.law_constants(law)
        self.literal = bool(law.literal)
        self.trig_p = trig.vector
        self.q_star = float(plant.q_star)
        self.eps = np.ascontiguousarray(law.eps, dtype=np.float64)
        self.delay_steps = int(plant.delay_steps)
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        self.lead = (f64(sim.leader.starts), f64(sim.leader.coeffs), f64(sim.leader.dcoeffs))
        offsets = f64(sim.schedule.offsets)
        deltas = f64(sim.schedule.deltas)
        self.sched = (f64(sim.schedule.times), offsets.reshape(offsets.shape[0], -1),
                      deltas.reshape(deltas.shape[0], -1), f64(sim.schedule.transitions))
        self.centres = f64(law.centres)
        self.drag_k = f64(plant.drag_k.reshape(-1))
        self.mass = f64(plant.mass)
        self.dist = (f64(plant.dist_amp), f64(plant.dist_omega), f64(plant.dist_phase),
                     np.ascontiguousarray(plant.dist_axis, dtype=np.int64))
        self.origin = f64(sim.origin).reshape(-1)
        if parallel is None:
            parallel = (sim.n >= PARALLEL_MIN_VEHICLES
                        and numba.config.NUMBA_NUM_THREADS >= PARALLEL_MIN_THREADS)
        self.parallel = bool(parallel)
        self.channel = sim.channel
        self.fn = kernel_for(self.rule, self.parallel, channel=self.channel is not None)
        self.block = max(MAX_BLOCK_ENTRIES // (2 * sim.n), 1)
        if self.channel is not None and self.channel.fallback_on:
            # the fallback's radar samples the vehicle ahead once a block
            self.block = min(self.block, self.channel.block_steps)
        self._no_ref = np.zeros((1, 2))
        # the ideal build's (unused) input-link arguments
        self._no_link = (0, np.zeros((1, 1), dtype=np.bool_), np.zeros((1, 1), dtype=np.int64),
                         np.zeros((1, 1), dtype=np.int64), np.zeros((1, 2)),
                         np.zeros(1, dtype=np.int64), np.zeros(2), np.zeros((1, 2)),
                         np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64),
                         np.zeros(1, dtype=np.int64), np.zeros((1, 2)))
        self._pending: _Job | None = None
        self._deferred: _Job | None = None
        self._flat_key = self._flat_cache = self._flat_objs = None
        # the kernel's constant arguments, in its order
        self._consts_a = (self.law_k, self.literal, self.trig_p, self.q_star, self.eps,
                          float(sim.dt), self.delay_steps)
        self._consts_b = (*self.lead, *self.sched)
        self._consts_c = (NP_LOOPS, EINSUM_PAIRS, self.centres, self.drag_k, self.mass,
                          *self.dist, self.origin)

    def advance(self, sim: "simulation.Simulation", n_steps: int, defer: bool = False) -> None:
        """Take ``n_steps`` control steps of ``sim`` (in blocks), recording as ``step``.

        A block :meth:`prefetch` computed ahead is taken when it starts at ``sim.k`` and
        nothing it depends on changed (else it is dropped and computed again). With
        ``defer`` the taken block's records and events (CSV formatting with a streamed
        record) wait for :meth:`drain`, so that the caller can start the next prefetch
        first: the state and the counters are in place on return either way."""
        self.drain(sim)
        job, self._pending = self._pending, None
        if job is not None:
            job.done.wait()
            if job.error is not None:
                raise job.error
            src = sim.reference_source
            # a block computed on the nominal references holds while the reference
            # source (deciding after SUMO's step, before this call) still does not
            # intervene
            if (job.k0 == sim.k and job.n_steps <= n_steps and job.ctrl is sim.ctrl
                    and not job.governed and (src is None or not src.intervening)):
                self._commit(sim, job)
                n_steps -= job.n_steps
                if defer and n_steps <= 0:
                    self._deferred = job
                else:
                    self._outputs(sim, job)
        aligned = self.channel is not None and self.channel.fallback_on
        while n_steps > 0:
            # a channel's fallback samples its radar at multiples of the block: no block
            # crosses one (the NumPy path's step-by-step samples are the same)
            todo = min(n_steps, self.block - sim.k % self.block if aligned else self.block)
            job = self._prepare(sim, todo, private=False)
            job.head = self.fn(*job.args)
            self._finish(sim, job)
            n_steps -= todo

    def drain(self, sim: "simulation.Simulation") -> None:
        """Record the block :meth:`advance` deferred (see there); no-op without one."""
        job, self._deferred = self._deferred, None
        if job is not None:
            self._outputs(sim, job)

    def prefetch(self, sim: "simulation.Simulation", n_steps: int) -> bool:
        """Start computing the next ``n_steps`` (one block at most) in the worker thread,
        on a private copy of the state, while the caller does something else (SUMO's
        step: the kernel runs without the GIL). The next :meth:`advance` takes it over.
        With a reference source only while it does not intervene, on the nominal
        references:
        the block is kept if it still does not after its next decision (else dropped
        and computed again). Returns whether a block was started."""
        n_steps = min(n_steps, self.block)
        src = sim.reference_source
        if (n_steps <= 0 or self._pending is not None or self.channel is not None
                or (src is not None and src.intervening)
                or n_steps * sim.n < PREFETCH_MIN_VEHICLE_STEPS):
            return False
        job = self._prepare(sim, n_steps, private=True)
        _worker().submit(self.fn, job)
        # wait until the worker has the block (it needs the GIL to take the arguments):
        # else it may get it only after the caller's next SUMO step, which holds the GIL
        # throughout (libsumo), and the block would not run beside that step
        job.started.wait()
        self._pending = job
        return True

    def _prepare(self, sim: "simulation.Simulation", n_steps: int, private: bool) -> "_Job":
        """The kernel's arguments for the block ``sim.k .. sim.k + n_steps - 1``: the
        simulation's own arrays, or (``private``) copies of them."""
        rec_obj = sim.result
        every = rec_obj.every
        k0 = sim.k
        first = -(-k0 // every)  # first recorded sample index in [k0, k0 + n_steps)
        last = (k0 + n_steps - 1) // every
        n_rec = max(last - first + 1, 0)
        n = sim.n
        st = sim.ctrl
        fleet = sim.fleet
        state = fleet.arrays()
        accum = rec_obj.accumulators()
        src = sim.reference_source
        if self.channel is not None:
            # what the followers know of their references, over the broadcast link
            if src is not None and src.intervening:
                ref_x, ref_v = governed_reference(sim, src, k0, n_steps)
            else:
                ref_x, ref_v = nominal_reference(sim, k0, n_steps)
            true_ref = np.ascontiguousarray(ref_x).reshape(n_steps, 2 * n)
            ref_x, ref_v = self.channel.references(sim, k0, ref_x, ref_v)
            ref = (True, ref_x.reshape(n_steps, 2 * n), ref_v.reshape(n_steps, 2 * n))
        elif src is not None and src.intervening:
            # a governed reference (leader.ReferenceSource): Simulation.reference, step
            # by step (a source that does not intervene leaves the references nominal)
            ref_x, ref_v = governed_reference(sim, src, k0, n_steps)
            ref = (True, ref_x.reshape(n_steps, 2 * n), ref_v.reshape(n_steps, 2 * n))
        else:
            ref = (False, self._no_ref, self._no_ref)
        job = _Job(k0, n_steps, first, n_rec, st)
        job.private = private
        job.governed = ref[0]
        if private:
            fleet.check_layout()
            job.views = (np.empty(n_rec),) + tuple(np.empty((n_rec, n, 2)) for _ in range(7))
            job.state = fleet.copy()
            job.accum = [a.copy() for a in accum]
            flat_args = (*fleet.flat(job.state), tuple(a.reshape(-1) for a in job.accum))
        else:
            job.views = rec_obj.buffers(first, n_rec)
            job.state, job.accum = state, accum
            # the same arrays block after block: their checked, flattened views are kept
            key = tuple(map(id, state + accum))
            if key != self._flat_key:
                fleet.check_layout()
                self._flat_cache = (*fleet.flat(), tuple(a.reshape(-1) for a in accum))
                self._flat_key, self._flat_objs = key, state + accum  # (ids stay valid)
            flat_args = self._flat_cache
        job.flags = np.empty((n_steps, 2 * n), dtype=np.uint8)
        job.values = np.empty((n_steps, 2 * n))
        rec_t, *rec = job.views
        state_flat, buf2d, accum_flat = flat_args
        job.args = (
            k0, n_steps, *self._consts_a, every, first, *self._consts_b, *ref,
            *self._consts_c, *state_flat, buf2d, sim.delay.head, *accum_flat,
            job.flags, job.values, rec_t, *(a.reshape(n_rec, 2 * n) for a in rec),
            *((*self.channel.kernel_args(n_steps), true_ref) if self.channel is not None
              else self._no_link))
        return job

    def _commit(self, sim: "simulation.Simulation", job: "_Job") -> None:
        """Take over a prefetched block: its state, counters and records."""
        sim.fleet.restore(job.state)
        for dst, src in zip(sim.result.accumulators(), job.accum):
            np.copyto(dst, src)
        sim.delay.head = int(job.head)
        sim.k = job.k0 + job.n_steps

    def _finish(self, sim: "simulation.Simulation", job: "_Job") -> None:
        sim.delay.head = int(job.head)
        sim.k = job.k0 + job.n_steps
        self._outputs(sim, job)

    def _outputs(self, sim: "simulation.Simulation", job: "_Job") -> None:
        """A computed block's records, trigger events and barrier onsets to the result
        (the records first copied from a prefetched block's own buffers)."""
        rec_obj = sim.result
        if job.private and job.n_rec:
            own = job.views
            job.views = rec_obj.buffers(job.first, job.n_rec)
            for dst, src in zip(job.views, own):
                np.copyto(dst, src)
        if job.n_rec:
            rec_obj.commit(job.first, job.n_rec)
        ek, ei, ej, ev, ok, og, held = _compact(job.flags, job.values, job.k0)
        if held.any():
            rec_obj.standstill_counts += held
        if ek.size:
            rec_obj.add_events(ek, ei, ej, ev)
        if ok.size:
            rec_obj.add_onsets([(int(k) * rec_obj.dt, int(g) >> 1, int(g) & 1)
                                for k, g in zip(ok.tolist(), og.tolist())])


class _Worker:
    """The thread that computes prefetched blocks (:meth:`Kernel.prefetch`), one per
    process, started on first use: blocks run one after the other, a job's ``done`` is
    set when its block is computed (or failed: ``job.error``)."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name="sumo_formation-kernel",
                                       daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            fn, job = self.queue.get()
            try:
                job.started.set()
                job.head = fn(*job.args)
            except BaseException as exc:  # pragma: no cover - raised again in advance
                job.error = exc
            finally:
                job.done.set()

    def submit(self, fn, job: "_Job") -> None:
        job.done = threading.Event()
        job.started = threading.Event()
        self.queue.put((fn, job))


_WORKER: _Worker | None = None
_WORKER_LOCK = threading.Lock()


def _worker() -> _Worker:
    """The process's worker (a new one in a forked child, where the parent's thread
    does not run)."""
    global _WORKER
    with _WORKER_LOCK:
        if _WORKER is None or _WORKER.pid != os.getpid() or not _WORKER.thread.is_alive():
            _WORKER = _Worker()
        return _WORKER


class _Job:
    """One kernel call: its block, arguments, outputs and (prefetch) thread."""

    def __init__(self, k0: int, n_steps: int, first: int, n_rec: int, ctrl):
        self.k0, self.n_steps, self.first, self.n_rec, self.ctrl = k0, n_steps, first, n_rec, ctrl
        self.head = None
        self.error = None
        self.thread = None
        self.views = self.state = self.accum = self.args = None
        self.flags = self.values = None
        self.private = False
        self.governed = False  # computed on a reference source's references
        self.done: threading.Event | None = None  # set by the worker
        self.started: threading.Event | None = None  # set by the worker as it starts


@numba.njit(cache=True)  # holds the GIL: 0.2 ms, not worth a hand-over of the GIL
def _compact(flags, values, k0):
    """A block's per-step flags as lists, in (step, vehicle, axis) order (np.nonzero's):
    the triggers' global step, vehicle, axis and new held value, and the barrier
    onsets' global step and flat (vehicle, axis) index; and per vehicle the steps at
    which the plant held it at standstill."""
    n_t = 0
    n_o = 0
    held = np.zeros(flags.shape[1] >> 1, dtype=np.int64)
    for s in range(flags.shape[0]):
        for g in range(flags.shape[1]):
            f = flags[s, g]
            n_t += 1 if f & FLAG_TRIGGER else 0
            n_o += 1 if f & FLAG_ONSET else 0
            held[g >> 1] += 1 if f & FLAG_STANDSTILL else 0
    ek = np.empty(n_t, dtype=np.int64)
    ei = np.empty(n_t, dtype=np.int64)
    ej = np.empty(n_t, dtype=np.int64)
    ev = np.empty(n_t)
    ok = np.empty(n_o, dtype=np.int64)
    og = np.empty(n_o, dtype=np.int64)
    t = 0
    o = 0
    for s in range(flags.shape[0]):
        for g in range(flags.shape[1]):
            f = flags[s, g]
            if f & FLAG_TRIGGER:
                ek[t] = k0 + s
                ei[t] = g >> 1
                ej[t] = g & 1
                ev[t] = values[s, g]
                t += 1
            if f & FLAG_ONSET:
                ok[o] = k0 + s
                og[o] = g
                o += 1
    return ek, ei, ej, ev, ok, og, held
