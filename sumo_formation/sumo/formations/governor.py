"""The demand's speed governor and hold-back, in one compiled call per formation and SUMO
step (:func:`_speed_and_hold_back`): the cruising leader's acceleration over the coming
step and the rate at which each member's slot falls back behind a vehicle cut in between
members or at the end of an acceleration lane."""

from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from .plan import BRAKE_MARGIN, LAG_CATCH_S, LANE_END_MARGIN_M, RELEASE_MPS, SPEED_TAU_S

#: The constants _speed_and_hold_back takes (arguments, so that numba's cache never
#: keeps old values): SPEED_TAU_S, BRAKE_MARGIN, LAG_CATCH_S, RELEASE_MPS,
#: LANE_END_MARGIN_M.
_HOLD_CONSTS = (SPEED_TAU_S, BRAKE_MARGIN, LAG_CATCH_S, RELEASE_MPS, LANE_END_MARGIN_M)


@njit(cache=True, nogil=True)
def _np_max(a, b):
    """``np.maximum`` of two floats (a NaN in either gives NaN)."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True)
def _np_min(a, b):
    """``np.minimum`` of two floats (a NaN in either gives NaN)."""
    return a if (a <= b or a != a) else b


@njit(cache=True, nogil=True)
def _py_max(a, b):
    """Python's ``max(a, b)``: ``b`` only if it is greater (a NaN ``a`` stays)."""
    return b if b > a else a


@njit(cache=True, nogil=True)
def _py_min(a, b):
    """Python's ``min(a, b)``: ``b`` only if it is smaller."""
    return b if b < a else a


@njit(cache=True, nogil=True)
def _np_clip(a, lo, hi):
    """``np.clip`` of a float: numpy's max-then-min, a NaN ``a`` kept, NaN bounds
    giving NaN."""
    m = a if a != a else (a if a > lo else lo)
    return m if m != m else (m if m < hi else hi)


@njit(cache=True, nogil=True)
def _speed_and_hold_back(x, v, v_allow, lead, gap, t_s, t_d, t_w, t_v, target, f_v, f_s,
                         lane_end_s, ramp_d, lag, lag_rate, order, width_m, lane_w,
                         standstill, headway, slow_rate, release_rate, decel, accel,
                         spacing, step, decel_limit, consts):
    """The leader's acceleration and the members' hold-back rates of the coming step
    (Demand._decide after the lane change: the governor's verdict ``v_allow``, ``lead``,
    ``gap`` given), in one compiled call. Returns the acceleration [m/s^2], whether the
    governor or the gaps set it, the new lag rates [m/s] and whether a member is held.

    The leader's speed: the set speed and the road's limit (``target``), the governor
    over the members (each one's corridor from where it is to its slot); a member behind
    a vehicle cut in between members (its leader a foreign vehicle with another member
    ahead of it in its lane), or (not the first) still on an acceleration lane that
    ends, does not slow the formation: its slot is held back instead. Hold-back: a
    member with a speed cap drives at most that, every member behind it in its lane
    (``order``: the members front to rear, NumPy's argsort) falls back with it; a free
    one closes up again (at most RELEASE_MPS faster than its slot, never faster than
    the governor allows it behind the vehicle ahead of it) until its slot is its own.

    Element by element and in the same order, the operations of a NumPy formulation
    over arrays (NumPy's and Python's min/max/clip each as ``_np_*`` / ``_py_*``), so
    that its doubles are those of the array arithmetic a reader would write."""
    tau_s, brake_margin, catch_s, release_mps, end_margin = consts
    n = x.shape[0]
    governed = False
    brake = 0.0  # the deceleration a member needs not to close on its leader [m/s^2]
    cap = np.full(n, np.inf)  # the most a member may drive [m/s]
    if t_s.shape[0]:
        for i in range(n):  # a vehicle cut in between members: the member's cap
            j = lead[i]
            if j < 0:
                continue
            cut = False
            for k in range(n):
                if x[k, 0] > t_s[j] and abs(x[k, 1] - t_d[j]) < (width_m + t_w[j]) / 2:
                    cut = True
            if cut:
                room = _py_max(gap[i] - standstill, 0.0)
                cap[i] = _py_min(room / _py_max(headway, 1e-3),
                                 math.sqrt(t_v[j] ** 2 + 2.0 * slow_rate * room))
    if not math.isnan(lane_end_s) and f_s < lane_end_s + n * spacing:
        # a member still (by more than half) on the acceleration lane stops before its
        # end, also while its lane change runs
        for k in range(n):
            if x[k, 1] < ramp_d / 2:
                room = _np_max(lane_end_s - end_margin - x[k, 0], 0.0)
                cap[k] = _np_min(cap[k], math.sqrt(2.0 * decel * room))
    if np.isfinite(cap[0]) and cap[0] < target:  # the first member's limits are the leader's
        target, governed = cap[0], True
    lim = v_allow[0]
    for k in range(1, n):
        if not np.isfinite(cap[k]):
            lim = _np_min(lim, v_allow[k])
    if lim < target:
        target, governed = lim, True
    need_max, has = 0.0, False
    for k in range(n):  # kinematics: match the leader's speed within the gap left
        if lead[k] >= 0 and (k == 0 or not np.isfinite(cap[k])):
            vi, vl = v[k, 0], t_v[lead[k]]
            room = _np_max(gap[k] - standstill, 0.5)
            need = (vi * vi - vl * vl) / (2.0 * room) if vi > vl else 0.0
            need_max = need if not has else _np_max(need_max, need)
            has = True
    if has:
        brake = need_max * brake_margin
    a = (target - f_v) / tau_s
    f_a = _py_min(_py_max(a, -(slow_rate if governed else decel)), accel)
    if brake > 0.0 and brake > -f_a:  # more than the governor asks: what the gap needs
        f_a = -_py_min(brake, decel_limit)
        governed = True
    if f_v + f_a * step < 0:
        f_a = -f_v / step
    # the hold-back: the coming step's rate at which each member's slot falls back
    v_next = f_v + f_a * step  # the formation's speed at the end of the coming step
    want = np.empty(n)
    held = False
    for k in range(n):
        c = cap[k] if k > 0 else np.inf  # the first member's cap is the leader's
        if np.isfinite(c):
            held = True
            want[k] = _np_max(v_next - c, 0.0)
        else:
            want[k] = -_np_min(_np_min(release_mps, lag[k] / step),
                               _np_max(v_allow[k] - v_next, 0.0))
    # "in its lane": within a lane's width and a vehicle's of it, so that a member
    # changing lanes (between the two) counts in both
    near = width_m + lane_w
    for a_ in range(n):  # members behind a held one fall back with it
        i = order[a_]
        if want[i] > 0:
            for b in range(a_ + 1, n):
                k = order[b]
                if abs(x[k, 1] - x[i, 1]) < near:
                    want[k] = _py_max(want[k], want[i])
    # the slot's braking and the formation's together within the plant's bound, giving
    # back at the governor's release rate, never a slot that drives backwards
    up = _py_max(decel_limit - _py_max(-f_a, 0.0), 0.0) * step
    down = release_rate * step
    top = _py_max(v_next, 0.0)
    rate = np.empty(n)
    for k in range(n):
        r = _np_clip(want[k], lag_rate[k] - down, lag_rate[k] + up)
        rate[k] = _np_clip(r, -lag[k] / step, top)
    # a member never falls back less than one ahead of it in its lane (its slot would
    # close on that one's): at least the same rate, and a smaller lag caught up over
    # LAG_CATCH_S
    for a_ in range(n):
        i = order[a_]
        for b in range(a_ + 1, n):
            k = order[b]
            if abs(x[k, 1] - x[i, 1]) < near:
                need = rate[i] + _py_max(lag[i] - lag[k], 0.0) / catch_s
                rate[k] = _py_min(_py_max(rate[k], need), top)
    return f_a, governed, rate, held
