"""The channel's two links at run time (docs/channel.md).

**The leader's broadcast.** Each follower holds the last leader message it received:
the reference of its slot (position and velocity, road frame) as of the step the
message was sent. A message is generated every control step (``every_step``: today's
exact coupling), every ``period_s`` (a beacon) or by the ETSI CAM rules (EN 302 637-2:
at most every ``period_s`` = 100 ms, at least every ``cam_max_s`` = 1 s, and in between
when the position moved 4 m, the speed changed 0.5 m/s or the heading 4 degrees since
the last message), is lost or delayed by the link's draws, and is taken on arrival if
it is newer than the one held (a late message overtaken by a newer one is dropped).
Between messages the follower ``predict``\\ s its reference from the held message at
constant velocity, or ``hold``\\ s its values. The age of the held message, per step, is
the leader information's age.

**Each released input.** When the trigger releases a new input (or, ``periodic``, every
``period_s``) the vehicle's two axes' held commands are sent to its actuator as one
message, lost or delayed by the link's draws; the actuator keeps the newest input it
received (a lost input leaves the previous one in force) and applies it after the
plant's delay tau, so that the real delay is tau plus the link's latency while the
compensation assumes tau. No acknowledgement: the trigger believes the actuator holds
what it last released, and the controller's own delay line (its sat(u(t - tau))) holds
what it sent, not what arrived.

**The fallback.** A follower whose leader information is older than
``fallback_age_s`` drives on a local law of its own sensing: the vehicle ahead in its
lane as a radar sees it (gap and speed, within ``radar_range_m``; in SUMO, SUMO's
leader), a constant-time-gap law on speed: the speed of the vehicle ahead plus the
error of the gap against ``fallback_gap_m + fallback_time_gap_s * v`` over 4 s, a short
gap opened at most 1 m/s slower than the vehicle ahead (so that a vehicle behind, still
on the formation's reference, is not braked into), at most the last message's speed (no
vehicle ahead: that speed), its lateral reference held. It re-joins the
formation's reference when a message makes the information fresh again; both
transitions are recorded.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _jit
from .models import LinkDraws

#: Bins of the per-vehicle histogram of the leader information's age: FINE bins one
#: control step wide, then COARSE bins COARSE_WIDTH steps wide, then one overflow bin.
FINE = 1000
COARSE = 500
COARSE_WIDTH = 100
#: The ETSI CAM generation conditions (EN 302 637-2, 6.1.3) [m], [m/s], [rad].
CAM_POSITION_M = 4.0
CAM_SPEED_MPS = 0.5
CAM_HEADING_RAD = math.radians(4.0)

EVENT_ENTER = 1
EVENT_EXIT = 2


@_jit.njit(cache=True)
def _age_bin(age):
    if age < FINE:
        return age
    c = FINE + (age - FINE) // COARSE_WIDTH
    return c if c < FINE + COARSE else FINE + COARSE


@_jit.njit(cache=True)
def broadcast_block(k0, true_x, true_v, gen, lost, lat, p_send, p_x, p_v, b_send, b_x, b_v,
                    predict, dt, fb_age, fb_x, fb_v, fb_on, out_x, out_v, sent, delivered,
                    age_sum, age_max, hist, fb_steps, transitions, active, active_steps):
    """The leader's broadcast over one block of ``n_steps`` control steps from ``k0``.

    ``true_x``, ``true_v`` (n_steps, n, 2): the slots' references; ``gen``, ``lost``
    (n_steps, n) bool and ``lat`` (n_steps, n) steps: generation and the link's draws.
    The in-flight ring (``p_send`` (C, n), -1 empty; ``p_x``, ``p_v`` (C, n, 2)) and the
    held messages (``b_send`` (n,), ``b_x``, ``b_v`` (n, 2)) are updated in place, as are
    the counters. ``fb_age``: the fallback's age bound in steps (< 0: none); ``fb_x``,
    ``fb_v`` (n_steps, n, 2): the local law's reference; ``fb_on`` (n,) in fallback.
    Writes the followers' references to ``out_x``, ``out_v`` and the fallback's
    transitions (EVENT_ENTER / EVENT_EXIT) to ``transitions`` (n_steps, n). Only the
    ``active`` (n,) vehicles are counted and fall back (the formations of the demand:
    the slots in use)."""
    n_steps = true_x.shape[0]
    n = true_x.shape[1]
    C = p_send.shape[0]
    for s in range(n_steps):
        k = k0 + s
        for i in range(n):
            on = active[i]
            if gen[s, i]:
                sent[i] += on
                L = lat[s, i]
                if not lost[s, i] and L < C:
                    delivered[i] += on
                    slot = (k + L) % C
                    p_send[slot, i] = k  # a message due at the same step is older
                    for j in range(2):
                        p_x[slot, i, j] = true_x[s, i, j]
                        p_v[slot, i, j] = true_v[s, i, j]
            slot = k % C
            if p_send[slot, i] >= 0:
                if p_send[slot, i] > b_send[i]:  # else overtaken by a newer one: dropped
                    b_send[i] = p_send[slot, i]
                    for j in range(2):
                        b_x[i, j] = p_x[slot, i, j]
                        b_v[i, j] = p_v[slot, i, j]
                p_send[slot, i] = -1
            age = k - b_send[i]
            if on:
                active_steps[i] += 1
                age_sum[i] += age
                if age > age_max[i]:
                    age_max[i] = age
                hist[i, _age_bin(age)] += 1
            stale = on > 0 and fb_age >= 0 and age > fb_age
            if stale != fb_on[i]:
                transitions[s, i] = 1 if stale else 2
                fb_on[i] = stale
            if stale:
                fb_steps[i] += 1
                for j in range(2):
                    out_x[s, i, j] = fb_x[s, i, j]
                    out_v[s, i, j] = fb_v[s, i, j]
            elif predict:
                tau = age * dt
                for j in range(2):
                    out_x[s, i, j] = b_x[i, j] + b_v[i, j] * tau
                    out_v[s, i, j] = b_v[i, j]
            else:
                for j in range(2):
                    out_x[s, i, j] = b_x[i, j]
                    out_v[s, i, j] = b_v[i, j]


@_jit.njit(cache=True)
def cam_block(k0, true_x, true_v, last_k, last_x, last_speed, last_heading, t_min, t_max,
              gen):
    """The ETSI CAM generation rules over a block, per follower (``last_*`` (n,) / (n, 2):
    the last generated message's step, position, speed and heading, updated in place);
    writes ``gen`` (n_steps, n)."""
    n_steps = true_x.shape[0]
    n = true_x.shape[1]
    for s in range(n_steps):
        k = k0 + s
        for i in range(n):
            since = k - last_k[i]
            vx = true_v[s, i, 0]
            vy = true_v[s, i, 1]
            speed = math.sqrt(vx * vx + vy * vy)
            heading = math.atan2(vy, vx)
            go = last_k[i] < 0 or since >= t_max
            if not go and since >= t_min:
                dx = true_x[s, i, 0] - last_x[i, 0]
                dy = true_x[s, i, 1] - last_x[i, 1]
                dh = abs(heading - last_heading[i])
                if dh > math.pi:
                    dh = 2.0 * math.pi - dh
                go = (dx * dx + dy * dy > CAM_POSITION_M * CAM_POSITION_M
                      or abs(speed - last_speed[i]) > CAM_SPEED_MPS
                      or (speed > 0.1 and dh > CAM_HEADING_RAD))
            gen[s, i] = go
            if go:
                last_k[i] = k
                last_x[i, 0] = true_x[s, i, 0]
                last_x[i, 1] = true_x[s, i, 1]
                last_speed[i] = speed
                last_heading[i] = heading


class Broadcast:
    """The leader's broadcast to ``n`` followers: draws, messages in flight, the held
    messages and their record (see the module docstring)."""

    def __init__(self, cfg, link, seed: int, n: int, dt: float, x0: np.ndarray,
                 v0: np.ndarray):
        self.cfg, self.link, self.n, self.dt = cfg, link, n, dt
        self.draws = LinkDraws(link, 0, seed, n, dt)
        C = self.draws.max_steps + 1
        self.p_send = np.full((C, n), -1, dtype=np.int64)
        self.p_x = np.zeros((C, n, 2))
        self.p_v = np.zeros((C, n, 2))
        # the formation starts with every follower holding the reference of step 0
        self.b_send = np.zeros(n, dtype=np.int64)
        self.b_x = np.array(x0, dtype=float).reshape(n, 2)
        self.b_v = np.array(v0, dtype=float).reshape(n, 2)
        self.predict = cfg.between == "predict"
        self.period = max(int(round(link.period_s / dt)), 1)
        self.cam = (np.full(n, -1, dtype=np.int64), np.zeros((n, 2)), np.zeros(n),
                    np.zeros(n))
        age = cfg.fallback_age_s
        self.fb_age = int(math.floor(age / dt + 1e-9)) if math.isfinite(age) else -1
        self.fb_on = np.zeros(n, dtype=np.bool_)
        self.sent = np.zeros(n, dtype=np.int64)
        self.delivered = np.zeros(n, dtype=np.int64)
        self.age_sum = np.zeros(n, dtype=np.int64)
        self.age_max = np.zeros(n, dtype=np.int64)
        self.hist = np.zeros((n, FINE + COARSE + 1), dtype=np.int64)
        self.fb_steps = np.zeros(n, dtype=np.int64)
        self.active_steps = np.zeros(n, dtype=np.int64)
        self.active = np.ones(n, dtype=np.int64)  # 1: counted (a slot in use)
        self.events: list[tuple[int, int, int, int]] = []  # (step, vehicle, kind, age)

    def generation(self, k0: int, true_x: np.ndarray, true_v: np.ndarray) -> np.ndarray:
        n_steps = true_x.shape[0]
        g = self.link.generation
        if g == "every_step":
            return np.ones((n_steps, self.n), dtype=np.bool_)
        if g == "periodic":
            ks = np.arange(k0, k0 + n_steps)
            return np.repeat((ks % self.period == 0)[:, None], self.n, axis=1)
        gen = np.zeros((n_steps, self.n), dtype=np.bool_)
        t_min = max(int(round(self.link.period_s / self.dt)), 1)
        t_max = max(int(round(self.link.cam_max_s / self.dt)), 1)
        cam_block(k0, true_x, true_v, *self.cam, t_min, t_max, gen)
        return gen

    def restart(self, k: int, which: np.ndarray, x: np.ndarray, v: np.ndarray) -> None:
        """The vehicles ``which`` (a slot taken by a new formation) hold the reference
        of step ``k`` and nothing in flight."""
        self.b_send[which] = k
        self.b_x[which] = x[which]
        self.b_v[which] = v[which]
        self.p_send[:, which] = -1
        self.fb_on[which] = False
        self.cam[0][which] = -1

    def references(self, k0: int, true_x: np.ndarray, true_v: np.ndarray,
                   distance_m: np.ndarray | None, fallback) -> tuple[np.ndarray, np.ndarray]:
        """The followers' references over a block (n_steps, n, 2 each) from the slots'
        true ones; ``fallback(n_steps)`` gives the local law's (fb_x, fb_v) for it."""
        n_steps = true_x.shape[0]
        gen = self.generation(k0, true_x, true_v)
        lost = self.draws.lost(n_steps, distance_m)
        lat = self.draws.latency_steps(n_steps)
        if self.fb_age >= 0:
            fb_x, fb_v = fallback(n_steps)
        else:  # never read (no fallback)
            fb_x = fb_v = np.zeros((1, self.n, 2))
        out_x = np.empty_like(true_x)
        out_v = np.empty_like(true_v)
        trans = np.zeros((n_steps, self.n), dtype=np.int8)
        broadcast_block(k0, true_x, true_v, gen, lost, lat, self.p_send, self.p_x, self.p_v,
                        self.b_send, self.b_x, self.b_v, self.predict, self.dt, self.fb_age,
                        fb_x, fb_v, self.fb_on, out_x, out_v, self.sent, self.delivered,
                        self.age_sum, self.age_max, self.hist, self.fb_steps, trans,
                        self.active, self.active_steps)
        if trans.any():
            for s, i in zip(*np.nonzero(trans)):
                k = k0 + int(s)
                self.events.append((k, int(i), int(trans[s, i]), k - int(self.b_send[i])
                                    if trans[s, i] == EVENT_EXIT else -1))
        return out_x, out_v


class InputLink:
    """Each vehicle's released inputs on their way to its actuator: the draws, the
    messages in flight (a ring of ``max_latency_s / dt + 1`` slots per vehicle), the
    actuator's held input and its own delay line (the plant applies what arrived)."""

    def __init__(self, link, seed: int, n: int, dt: float, delay_steps: int, u0: np.ndarray):
        self.link, self.n, self.dt = link, n, dt
        self.draws = LinkDraws(link, 1, seed, n, dt)
        C = self.draws.max_steps + 1
        self.q_send = np.full((C, n), -1, dtype=np.int64)
        self.q_u = np.zeros((C, 2 * n))
        self.act_send = np.full(n, -1, dtype=np.int64)  # u(0) held, older than any input
        self.act_u = np.array(u0, dtype=float).reshape(2 * n)
        self.buf = np.zeros((max(delay_steps, 1), 2 * n))
        self.period = (max(int(round(link.period_s / dt)), 1)
                       if link.generation == "periodic" else 0)
        self.sent = np.zeros(n, dtype=np.int64)
        self.delivered = np.zeros(n, dtype=np.int64)
        self.active = np.ones(n, dtype=np.int64)  # 1: counted (a slot in use)

    def restart(self, which: np.ndarray, u: np.ndarray, line: np.ndarray) -> None:
        """The vehicles ``which`` (a slot taken by a new formation): nothing in flight,
        the actuator holding ``u`` (n, 2) and its delay line the controller's ``line``
        (max(D, 1), n, 2), older than any new input."""
        self.q_send[:, which] = -1
        self.act_send[which] = -1
        cols = np.repeat(which, 2)
        self.act_u[cols] = np.asarray(u).reshape(-1)[cols]
        self.buf[:, cols] = np.asarray(line).reshape(self.buf.shape[0], -1)[:, cols]

    def block_draws(self, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The link's draws for the next block: lost (n_steps, n) bool, latency steps."""
        return self.draws.lost(n_steps), self.draws.latency_steps(n_steps)

    def step(self, k: int, send: np.ndarray, u: np.ndarray, lost: np.ndarray,
             lat: np.ndarray) -> np.ndarray:
        """One control step of the NumPy path: the vehicles ``send`` (n,) bool release
        ``u`` (n, 2); returns the actuator's held inputs after this step's arrivals
        (n, 2), as the kernel's channel build computes them."""
        C = self.q_send.shape[0]
        q_u = self.q_u.reshape(C, self.n, 2)
        self.sent += send * self.active
        ok = send & ~lost & (lat < C)
        self.delivered += ok * self.active
        idx = np.flatnonzero(ok)
        slots = (k + lat[idx]) % C
        self.q_send[slots, idx] = k
        q_u[slots, idx] = u[idx]
        slot = k % C
        arrived = self.q_send[slot] >= 0
        newer = arrived & (self.q_send[slot] > self.act_send)
        act = self.act_u.reshape(self.n, 2)
        act[newer] = q_u[slot, newer]
        self.act_send[newer] = self.q_send[slot, newer]
        self.q_send[slot, arrived] = -1
        return act
