"""The reference trajectory: the virtual leader's piecewise polynomials and the schedule of
formation offsets.

:func:`segment` and :func:`horner` are the block's compiled entries and its reference at
once: plain functions over sequences (lists, arrays, or arrays of arrays for many times
at once), which the compiled kernel calls per step and :class:`Leader` per call.
"""

from __future__ import annotations

import numpy as np

from ._jit import jitable


@jitable
def segment(starts, t):
    """Index of the piece in force at time ``t``: the last ``k`` with ``starts[k] <= t``
    (``bisect_right(starts, t) - 1``), at least 0. ``starts`` ascending [s]."""
    lo = 0
    hi = len(starts)
    while lo < hi:
        mid = (lo + hi) // 2
        if t < starts[mid]:
            hi = mid
        else:
            lo = mid + 1
    return max(lo - 1, 0)


@jitable
def horner(c, t):
    """``numpy.polynomial.polynomial.polyval(t, c)``: ascending coefficients ``c``, Horner
    from the highest (``c[-1] + t * 0`` first, as polyval), so the same bits. ``c`` may
    hold arrays (one polynomial per element) and ``t`` be an array."""
    n = len(c)
    c0 = c[n - 1] + t * 0.0
    for i in range(2, n + 1):
        c0 = c[n - i] + c0 * t
    return c0


class Leader:
    """The virtual leader's trajectory: piecewise polynomials in absolute time.

    Parameters
    ----------
    starts : ndarray, shape (n_seg,)
        Segment start times [s]; segment k holds on ``[starts[k], starts[k+1])``.
    coeffs : ndarray, shape (n_seg, 2, degree + 1)
        Ascending polynomial coefficients of (x, y) per segment [m, m/s, ...].
    """

    def __init__(self, starts: np.ndarray, coeffs: np.ndarray):
        self.starts = np.asarray(starts, dtype=float)
        self.coeffs = np.asarray(coeffs, dtype=float)
        deg = self.coeffs.shape[-1] - 1
        powers = np.arange(1, deg + 1, dtype=float)
        self.dcoeffs = self.coeffs[..., 1:] * powers if deg else np.zeros_like(self.coeffs)
        # plain lists: Leader.at without NumPy's per-call cost (the listener calls it
        # every SUMO step)
        self._starts = self.starts.tolist()
        self._c = self.coeffs.tolist()
        self._dc = (self.dcoeffs.tolist() if self.dcoeffs.shape[-1]
                    else [None] * len(self._starts))

    @classmethod
    def from_scenario(cls, sc) -> "Leader":
        deg = max(max(len(s.x_m), len(s.y_m)) for s in sc.leader)
        coeffs = np.zeros((len(sc.leader), 2, deg))
        for k, seg in enumerate(sc.leader):
            coeffs[k, 0, : len(seg.x_m)] = seg.x_m
            coeffs[k, 1, : len(seg.y_m)] = seg.y_m
        return cls(np.array([s.t_start_s for s in sc.leader]), coeffs)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] of the leader at time t [s], shape (2,) each."""
        k = segment(self._starts, t)
        t = float(t)
        return (np.array([horner(c, t) for c in self._c[k]]),
                np.array([horner(c, t) for c in self._dc[k]]) if self._dc[k] is not None
                else np.zeros(2))

    def block(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] at every time of ``ts`` [s], shape (K, 2) each:
        :meth:`at` for many times at once (the same operations, so the same bits)."""
        seg = np.maximum(np.searchsorted(self.starts, ts, side="right") - 1, 0)
        t = ts[:, None]
        pos = horner(np.moveaxis(self.coeffs[seg], -1, 0), t)
        vel = (horner(np.moveaxis(self.dcoeffs[seg], -1, 0), t) if self.dcoeffs.shape[-1]
               else np.zeros((len(ts), 2)))
        return pos, vel


@jitable
def ramp(t, t0, length):
    """The smooth transition of a formation phase that starts at ``t0`` [s] and moves its
    offsets from the previous phase's over ``length`` [s]: ``(moving, s, ds/dt, d2s/dt2)``
    at time ``t`` [s] with ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = (t - t0) /
    length`` clipped to [0, 1] (s, its first and second derivatives 0 at both ends: the
    blended offsets are C2). ``moving`` is False from ``tau >= 1`` on (and always for
    ``length = 0``, the paper's step): the phase's own offsets are then in force, as they
    are (not ``prev + (cur - prev) * 1``). The compiled kernel and :class:`Schedule` call
    this same function, so both blend with the same bits."""
    if not length > 0.0:
        return False, 1.0, 0.0, 0.0
    tau = (t - t0) / length
    if tau >= 1.0:
        return False, 1.0, 0.0, 0.0
    if tau < 0.0:
        tau = 0.0
    s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    ds = tau * tau * (30.0 + tau * (-60.0 + 30.0 * tau))
    dds = tau * (60.0 + tau * (-180.0 + 120.0 * tau))
    return True, s, ds / length, dds / (length * length)


class Schedule:
    """The formation-offset schedule: offsets in force from each time on, reached from the
    previous phase's along :func:`ramp` where a phase has a transition.

    Parameters
    ----------
    times : ndarray, shape (F,)
        Phase start times [s], ascending.
    offsets : ndarray, shape (F, n, 2)
        Each phase's offsets from the leader [m].
    transitions : ndarray, shape (F,), optional
        Each phase's transition time [s] (0: a step at its start; the first phase's is 0).

    Attributes
    ----------
    deltas : ndarray, shape (F, n, 2)
        ``offsets[p] - offsets[p - 1]`` (0 for the first phase): a transition's offsets
        are ``offsets[p - 1] + deltas[p] * s``, their rate ``deltas[p] * ds/dt``.
    """

    def __init__(self, times: np.ndarray, offsets: np.ndarray,
                 transitions: np.ndarray | None = None):
        self.times = np.asarray(times, dtype=float)
        self.offsets = np.asarray(offsets, dtype=float)
        self.transitions = (np.zeros(len(self.times)) if transitions is None
                            else np.asarray(transitions, dtype=float))
        if len(self.transitions) and self.transitions[0] != 0.0:
            raise ValueError("the first phase has no previous one to move from: its "
                             "transition must be 0")
        self.deltas = np.zeros_like(self.offsets)
        if len(self.offsets) > 1:
            self.deltas[1:] = self.offsets[1:] - self.offsets[:-1]
        self.smooth = bool((self.transitions > 0.0).any())
        self._times = self.times.tolist()
        self._transitions = self.transitions.tolist()

    @classmethod
    def from_scenario(cls, sc) -> "Schedule":
        return cls(np.array([f.t_s for f in sc.formation]),
                   np.array([f.offsets_m for f in sc.formation], dtype=float),
                   np.array([f.transition_s for f in sc.formation], dtype=float))

    def at(self, t: float) -> np.ndarray:
        """The offsets in force at time t [s], shape (n, 2) [m]."""
        row = segment(self._times, t)
        if self.smooth:
            moving, s, _, _ = ramp(float(t), self._times[row], self._transitions[row])
            if moving:
                return self.offsets[row - 1] + self.deltas[row] * s
        return self.offsets[row]

    def rate(self, t: float) -> np.ndarray | None:
        """The offsets' time derivative at time t [m/s], shape (n, 2); None where they do
        not move (no transition in progress: the reference velocity is the leader's, as
        it is, with nothing added)."""
        if not self.smooth:
            return None
        row = segment(self._times, t)
        moving, _, sd, _ = ramp(float(t), self._times[row], self._transitions[row])
        return self.deltas[row] * sd if moving else None

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Offsets [m], their first [m/s] and second [m/s^2] time derivatives at t,
        shape (n, 2) each (zeros where they do not move)."""
        row = segment(self._times, t)
        moving, s, sd, sdd = ramp(float(t), self._times[row], self._transitions[row])
        if moving:
            d = self.deltas[row]
            return self.offsets[row - 1] + d * s, d * sd, d * sdd
        zero = np.zeros_like(self.offsets[row])
        return self.offsets[row], zero, zero.copy()

    def block(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`state` at every time of ``ts`` [s]: offsets, rates and accelerations,
        shape (K, n, 2) each, with the same operations per time (so the same bits)."""
        ts = np.asarray(ts, dtype=float)
        rows = np.maximum(np.searchsorted(self.times, ts, side="right") - 1, 0)
        offsets = self.offsets[rows]
        rates = np.zeros_like(offsets)
        accels = np.zeros_like(offsets)
        if self.smooth:
            for k in np.flatnonzero(self.transitions[rows] > 0.0).tolist():
                r = int(rows[k])
                moving, s, sd, sdd = ramp(float(ts[k]), self._times[r], self._transitions[r])
                if moving:
                    d = self.deltas[r]
                    offsets[k] = self.offsets[r - 1] + d * s
                    rates[k] = d * sd
                    accels[k] = d * sdd
        return offsets, rates, accels


class ReferenceSource:
    """What governs a :class:`~sumo_formation.simulation.Simulation`'s references in
    SUMO (``Simulation.reference_source``): a co-simulation's supervisor (the governed
    leader, held slots) or the formations of the demand (their cruising leaders). The
    kernel and ``Simulation.reference`` ask it through these members only; this base
    leaves the nominal references (the leader and the schedule) as they are.

    ``intervening``: True while the references differ from the nominal ones (then no
    block is computed ahead on the nominal references). ``held``: (n,) bool, the slots
    held in place (their offsets' rate is 0), or None.
    """

    intervening: bool = False
    held: np.ndarray | None = None

    def bind(self, schedule: "Schedule") -> None:
        """Called once, when set on a simulation, with its formation schedule."""

    def adjust(self, t: float, pos: np.ndarray, vel: np.ndarray, offsets: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The leader's position and velocity (2,) and the offsets in force (n, 2) at
        ``t``, from the nominal ones."""
        return pos, vel, offsets

    def block_reference(self, sim, k0: int, n_steps: int
                        ) -> tuple[np.ndarray, np.ndarray] | None:
        """The references of steps ``k0 .. k0 + n_steps - 1``, (K, n, 2) each, computed
        by the source itself; None: the kernel computes them (``block_params`` or
        ``adjust`` per step)."""
        return None

    def block_params(self) -> tuple | None:
        """(lag, rate, accel, t_update, held, held_rel) for the kernel's compiled
        governed block (the supervisor's arithmetic); None: ``adjust`` per step."""
        return None
