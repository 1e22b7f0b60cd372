"""Compiled twins of the road-frame maps the SUMO listener calls every step.

``RoadFrame.to_xy`` / ``velocity_to_xy`` / ``vehicle_angle_deg`` (for the pose the
actuator sends) and ``RoadFrame.to_road`` (SUMO positions of the vehicles around the
formation) are vectorised NumPy over a handful of vehicles: at 4 vehicles and 30
neighbours they cost ~40 small NumPy calls each, 0.2 s of a 1.5 s co-simulation. The
functions here compute the same formulas, operand by operand, on the frame's own arrays
with numba (the same numbers up to the last bit of ``atan2``/``hypot``/``mod``, whose
NumPy and C-library versions may differ there); a point ``to_road`` does not place in
the six segments around its nearest vertex goes to ``RoadFrame.to_road`` itself, as do
frames whose arrays are missing.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import HAVE_NUMBA, njit
from .road import U_TOL, RoadFrame

if not HAVE_NUMBA:  # pragma: no cover - the listener then keeps RoadFrame's NumPy maps
    raise ImportError("sumo_formation.sumo.roadjit needs numba")


def pose(road: RoadFrame, x: np.ndarray, v: np.ndarray, min_speed: float):
    """SUMO x, y [m], angle [deg] and speed [m/s] of road-frame states, as
    ``FormationListener.pose``: the heading is the velocity's (the road's below
    ``min_speed``), the speed the magnitude of the network-frame velocity.

    Parameters
    ----------
    x, v : ndarray, shape (n, 2)
        Position (s, d) [m] and velocity (ds/dt, dd/dt) [m/s].
    """
    out = np.empty((4, x.shape[0]))
    _pose(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(v, dtype=float),
          float(min_speed), road.s_origin_m, road.path_pos_m, road._seg_len, road.points,
          road._edge_vec, road._miter, road._tangent, road._heading, road._b_t, out)
    return out[0], out[1], out[2], out[3]


def to_road(road: RoadFrame, X, Y) -> tuple[np.ndarray, np.ndarray]:
    """``RoadFrame.to_road`` of 1-D arrays of network coordinates: (s, d) [m]."""
    X = np.ascontiguousarray(X, dtype=float).reshape(-1)
    Y = np.ascontiguousarray(Y, dtype=float).reshape(-1)
    s = np.empty(X.shape[0])
    d = np.empty(X.shape[0])
    found = np.empty(X.shape[0], dtype=np.bool_)
    missed = _to_road(X, Y, road.s_origin_m, road.path_pos_m, road._seg_len, road.points,
                      road._normal, road._tangent, road._a_t, road._b_t, s, d, found)
    if missed:  # far from the path: the frame's own search over every segment
        miss = np.flatnonzero(~found)
        s[miss], d[miss] = road.to_road(X[miss], Y[miss])
    return s, d


@njit(cache=True, nogil=True)
def _locate(p, path_pos, seg_len):
    n_seg = seg_len.shape[0]
    i = np.searchsorted(path_pos, p, side="right") - 1
    i = 0 if i < 0 else (n_seg - 1 if i > n_seg - 1 else i)
    u = (p - path_pos[i]) / seg_len[i]
    w = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    return i, u, w


@njit(cache=True, nogil=True)
def _velocity(s, d, vs, vd, s_origin, path_pos, seg_len, miter, tangent, b_t):
    i, u, w = _locate(s + s_origin, path_pos, seg_len)
    kappa = -b_t[i] / seg_len[i] if (u >= 0.0 and u <= 1.0) else 0.0
    along = vs * (1.0 - kappa * d)
    mx = miter[i, 0] * (1.0 - w) + miter[i + 1, 0] * w
    my = miter[i, 1] * (1.0 - w) + miter[i + 1, 1] * w
    return along * tangent[i, 0] + vd * mx, along * tangent[i, 1] + vd * my


@njit(cache=True, nogil=True)
def _pose(x, v, min_speed, s_origin, path_pos, seg_len, points, edge_vec, miter, tangent,
          heading, b_t, out):
    for k in range(x.shape[0]):
        s, d = x[k, 0], x[k, 1]
        i, u, w = _locate(s + s_origin, path_pos, seg_len)
        mx = miter[i, 0] * (1.0 - w) + miter[i + 1, 0] * w
        my = miter[i, 1] * (1.0 - w) + miter[i + 1, 1] * w
        out[0, k] = points[i, 0] + u * edge_vec[i, 0] + d * mx
        out[1, k] = points[i, 1] + u * edge_vec[i, 1] + d * my
        path_heading = np.nan if u != u else heading[i]
        vx, vy = _velocity(s, d, v[k, 0], v[k, 1], s_origin, path_pos, seg_len, miter,
                           tangent, b_t)
        speed = math.hypot(vx, vy)
        out[3, k] = speed
        moving = speed > min_speed
        ax, ay = _velocity(s, d, abs(v[k, 0]) if moving else 1.0, v[k, 1] if moving else 0.0,
                           s_origin, path_pos, seg_len, miter, tangent, b_t)
        h = math.atan2(ay, ax) if (ax != 0.0 or ay != 0.0) else path_heading
        angle = (90.0 - h * (180.0 / math.pi)) % 360.0
        out[2, k] = angle - 360.0 if angle >= 360.0 else angle


@njit(cache=True, nogil=True)
def _to_road(X, Y, s_origin, path_pos, seg_len, points, normal, tangent, a_t, b_t, s_out,
             d_out, found):
    n_vert = points.shape[0]
    last = n_vert - 2
    missed = 0
    for p in range(X.shape[0]):
        qx, qy = X[p], Y[p]
        nearest, best2 = 0, np.inf
        for j in range(n_vert):
            dist2 = (qx - points[j, 0]) ** 2 + (qy - points[j, 1]) ** 2
            if dist2 < best2:
                nearest, best2 = j, dist2
        b_seg, b_u, b_d, b_score, b_ok = 0, 0.0, 0.0, np.inf, False
        first = True
        for wnd in range(-3, 3):
            seg = nearest + wnd
            seg = 0 if seg < 0 else (last if seg > last else seg)
            rx = qx - points[seg, 0]
            ry = qy - points[seg, 1]
            d = rx * normal[seg, 0] + ry * normal[seg, 1]
            r_t = rx * tangent[seg, 0] + ry * tangent[seg, 1]
            length = seg_len[seg]
            denom = length + d * b_t[seg]
            u = (r_t - d * a_t[seg]) / denom if denom > 0.0 else np.nan
            ok = denom > 0.0 and u >= -U_TOL and u <= 1.0 + U_TOL
            u_lo = (r_t - d * a_t[seg]) / length
            lo = seg == 0 and u_lo < 0.0
            u_hi = (r_t - d * (a_t[seg] + b_t[seg])) / length
            hi = seg == last and u_hi > 1.0
            u = u_lo if lo else (u_hi if hi else u)
            ok = ok or lo or hi
            score = abs(d) if ok else np.inf
            if first or score < b_score:
                b_seg, b_u, b_d, b_score, b_ok = seg, u, d, score, ok
                first = False
        found[p] = b_ok
        missed += 0 if b_ok else 1
        s_out[p] = path_pos[b_seg] + b_u * seg_len[b_seg] - s_origin
        d_out[p] = b_d
    return missed

