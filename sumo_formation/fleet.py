"""The fleet's state: every array the closed loop carries from one control step to the
next, listed once.

:class:`FleetState` holds the plant's state (position relative to each vehicle's first
formation slot, velocity), the controller's (:class:`~sumo_formation.controller.
ControllerState`) and the delay line's ring buffer; it copies them, restores them, tests
them for finiteness and hands the compiled kernel their flat views, always in the order of
:data:`FIELDS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._jit import njit
from .controller import ControllerState
from .plant import DelayLine

#: The state arrays, in the one order everything that walks them uses: plant position
#: [m] and velocity [m/s], the controller's state (controller.ControllerState: psi1 ...
#: w_hat, u), the delay line's buffer of held commands [m/s^2].
FIELDS = ("x", "v", "psi1", "psi2", "xs", "vs", "eta1", "eta2", "h_hat", "w_hat", "u",
          "delay")


@dataclass
class PlantState:
    """Plant state: position [m] and velocity [m/s], shape (n, 2), paper frame."""

    x: np.ndarray
    v: np.ndarray


@njit(cache=True, nogil=True)
def _all_finite(flat):
    for a in flat:
        for q in a:
            if not np.isfinite(q):
                return False
    return True


class FleetState:
    """The state arrays of ``n`` vehicles (see :data:`FIELDS`), updated in place.

    Parameters
    ----------
    plant : PlantState
    ctrl : ControllerState
    delay : DelayLine
    """

    def __init__(self, plant: PlantState, ctrl: ControllerState, delay: DelayLine):
        self.plant, self.ctrl, self.delay = plant, ctrl, delay
        self.n = plant.x.shape[0]

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The state arrays in the order of :data:`FIELDS` (the arrays themselves)."""
        p, c = self.plant, self.ctrl
        return (p.x, p.v, c.psi1, c.psi2, c.xs, c.vs, c.eta1, c.eta2, c.h_hat, c.w_hat, c.u,
                self.delay.buffer)

    def copy(self) -> list[np.ndarray]:
        """Copies of :meth:`arrays`."""
        return [a.copy() for a in self.arrays()]

    def restore(self, arrays) -> None:
        """Copy ``arrays`` (as :meth:`copy` made them) back into the state."""
        for dst, src in zip(self.arrays(), arrays):
            np.copyto(dst, src)

    def check_layout(self) -> None:
        """ValueError unless every array is C-contiguous float64 (what the kernel takes)."""
        for arr, name in zip(self.arrays(), FIELDS):
            if arr.dtype != np.float64 or not arr.flags.c_contiguous:
                raise ValueError(f"{name} must be a C-contiguous float64 array for the kernel")

    def flat(self, arrays=None) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """The kernel's views: every array but the delay buffer as (2n,) or (2n m,),
        (vehicle, axis) -> 2 i + j; the buffer as (max(D, 1), 2n)."""
        arrays = self.arrays() if arrays is None else arrays
        buf = arrays[-1]
        return tuple(a.reshape(-1) for a in arrays[:-1]), buf.reshape(buf.shape[0], 2 * self.n)

    def all_finite(self) -> bool:
        """Whether every value of the plant's and the controller's state is finite (one
        compiled call; the delay buffer holds past commands, not state)."""
        flat, _ = self.flat()
        return bool(_all_finite(flat))

    def bad_vehicles(self) -> np.ndarray:
        """Indices of the vehicles with a non-finite plant or controller state."""
        bad = np.zeros(self.n, dtype=bool)
        for arr in self.arrays()[:-1]:
            bad |= ~np.isfinite(arr.reshape(self.n, -1)).all(axis=1)
        return np.flatnonzero(bad)
