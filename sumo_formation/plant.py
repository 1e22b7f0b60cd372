"""Vehicle dynamics of the paper, eq. (1)-(2): double integrator per axis with drag, a
bounded disturbance, an input delay line and hard saturation.

    x' = v
    v' = r(v) + p(t) + sat(u(t - tau))

Everything is element-wise over arrays of shape ``(n_vehicles, 2)``; axis 1 is
(longitudinal x, lateral y) in the paper frame. No SUMO import here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import jitable


@dataclass(frozen=True)
class PlantParams:
    """Constants of the plant.

    Parameters
    ----------
    mass : ndarray, shape (n,)
        Vehicle masses [kg].
    drag_k : ndarray, shape (n, 1)
        ``0.5 * H1 * H2 * H3 / m`` per vehicle [1/m]; drag is ``-drag_k * v * |v|``.
    q_star : float
        Saturation bound of the applied input [m/s^2].
    delay_steps : int
        Input delay tau in control steps (tau / dt, an integer).
    dist_amp, dist_omega, dist_phase : ndarray, shape (n_terms,)
        Disturbance terms ``amp * sin(omega t + phase)`` [N], [rad/s], [rad].
    dist_axis : ndarray of int, shape (n_terms,)
        Axis (0 = x, 1 = y) of each disturbance term.
    """

    mass: np.ndarray
    drag_k: np.ndarray
    q_star: float
    delay_steps: int
    dist_amp: np.ndarray
    dist_omega: np.ndarray
    dist_phase: np.ndarray
    dist_axis: np.ndarray


def saturate(u: np.ndarray, q_star: float) -> np.ndarray:
    """Hard saturation of eq. (2): ``clip(u, -q*, q*)`` [m/s^2]."""
    return np.clip(u, -q_star, q_star)


def drag(v: np.ndarray, drag_k: np.ndarray) -> np.ndarray:
    """Aerodynamic drag per unit mass, opposing the motion on each axis [m/s^2].

    Parameters
    ----------
    v : ndarray, shape (n, 2)
        Velocity [m/s].
    drag_k : ndarray, shape (n, 1)
        ``0.5 * rho_air * A * Cd / m`` [1/m].
    """
    return -drag_k * v * np.abs(v)


def disturbance_force(t: float, p: PlantParams) -> np.ndarray:
    """The disturbance force on each axis at time t, the same for every vehicle [N].

    Returns
    -------
    ndarray, shape (2,)
    """
    out = np.zeros(2)
    if p.dist_amp.size:
        np.add.at(out, p.dist_axis, p.dist_amp * np.sin(p.dist_omega * t + p.dist_phase))
    return out


class DelayLine:
    """A fixed-length FIFO of held commands: ``push(u)`` returns ``u(t - tau)``.

    The line holds ``delay_steps`` past commands, initially zero, so that the command pushed
    at step k comes out at step k + delay_steps exactly, and ``u(t - tau) = 0`` for
    ``t < tau``. With ``delay_steps == 0`` the command passes through.
    """

    def __init__(self, delay_steps: int, shape: tuple[int, ...]):
        if delay_steps < 0:
            raise ValueError("delay_steps must be >= 0")
        self.delay_steps = int(delay_steps)
        self.buffer = np.zeros((max(self.delay_steps, 1), *shape))
        self.head = 0

    def push(self, u: np.ndarray) -> np.ndarray:
        """Store ``u`` and return the command pushed ``delay_steps`` steps ago (a copy)."""
        if self.delay_steps == 0:
            return np.array(u, copy=True)
        out = self.buffer[self.head].copy()
        self.buffer[self.head] = u
        self.head = (self.head + 1) % self.delay_steps
        return out

    def peek(self) -> np.ndarray:
        """The command the next ``push`` would return (a copy), without storing anything."""
        if self.delay_steps == 0:
            raise ValueError("a zero-length delay line has nothing to peek at")
        return self.buffer[self.head].copy()


def advance(x: np.ndarray, v: np.ndarray, acc: np.ndarray, dt: float) -> np.ndarray | None:
    """Advance position and velocity in place over one step of constant acceleration.

    Exact for the zero-order hold of the applied input (the held, delayed command is
    constant over a control step); drag and disturbance are evaluated at the step start.
    A vehicle does not drive backwards: where the step would take the longitudinal
    velocity (axis 0, along the road) below zero, the vehicle brakes to a stop within
    the step and stays there (:func:`standstill_entry`); elsewhere the bits are those of
    the plain update.

    Parameters
    ----------
    x, v : ndarray, shape (n, 2)
        Position [m] and velocity [m/s], updated in place.
    acc : ndarray, shape (n, 2)
        Acceleration over the step [m/s^2].
    dt : float
        Step [s].

    Returns
    -------
    ndarray of bool, shape (n,), or None
        The vehicles held at standstill this step (None: none).
    """
    held = v[:, 0] + dt * acc[:, 0] < 0.0  # the new longitudinal velocity's sign
    stop = [(i, standstill_entry(float(x[i, 0]), float(v[i, 0]), float(acc[i, 0])))
            for i in np.flatnonzero(held)] if held.any() else ()
    x += dt * v + (0.5 * dt * dt) * acc
    v += dt * acc
    for i, (xi, vi) in stop:
        x[i, 0], v[i, 0] = xi, vi
    return held if stop else None


# -- the compiled entries: the plant for one (vehicle, axis) entry ------------------------
# saturate(), drag(), disturbance_force() and advance() above on scalars, operand by
# operand: composed by sumo_formation.kernel (bit-equal to the NumPy path).

@jitable
def saturate_entry(u, q_star):
    """``clip(u, -q*, q*)`` of one value [m/s^2] (NaN stays NaN, as np.clip)."""
    u = -q_star if u < -q_star else u
    return q_star if u > q_star else u


@jitable
def disturbance_entry(t, amp, omega, phase, axis, j):
    """The disturbance force on axis ``j`` at time t [N]: the terms of that axis in order,
    from 0 (as np.add.at)."""
    f = 0.0
    for q in range(amp.shape[0]):
        if axis[q] == j:
            f += amp[q] * math.sin(omega[q] * t + phase[q])
    return f


@jitable
def acceleration_entry(neg_drag_k, v, force, mass, applied):
    """Drag, disturbance per unit mass and the applied input [m/s^2]."""
    return neg_drag_k * v * abs(v) + force / mass + applied


@jitable
def advance_entry(x, v, acc, dt, half_dt2):
    """advance() of one entry: the new position [m] and velocity [m/s]."""
    return x + (dt * v + half_dt2 * acc), v + dt * acc


@jitable
def standstill_entry(x, v, acc):
    """Where a step of constant acceleration ``acc`` from (x, v) would end with a
    negative longitudinal velocity: the vehicle brakes to a stop, ``v^2 / (2 |acc|)``
    further on when it was moving forwards (``acc < 0`` then), and stays at rest
    (velocity 0). A road vehicle's brakes stop it; they do not reverse it."""
    if v > 0.0 and acc < 0.0:
        return x - v * v / (2.0 * acc), 0.0
    return x, 0.0
