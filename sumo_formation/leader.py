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


class Schedule:
    """The formation-offset schedule: offsets in force from each time on.

    Parameters
    ----------
    times : ndarray, shape (F,)
        Phase start times [s], ascending.
    offsets : ndarray, shape (F, n, 2)
        Each phase's offsets from the leader [m].
    """

    def __init__(self, times: np.ndarray, offsets: np.ndarray):
        self.times = np.asarray(times, dtype=float)
        self.offsets = np.asarray(offsets, dtype=float)
        self._times = self.times.tolist()

    @classmethod
    def from_scenario(cls, sc) -> "Schedule":
        return cls(np.array([f.t_s for f in sc.formation]),
                   np.array([f.offsets_m for f in sc.formation], dtype=float))

    def at(self, t: float) -> np.ndarray:
        """The offsets in force at time t [s], shape (n, 2) [m]."""
        return self.offsets[segment(self._times, t)]
