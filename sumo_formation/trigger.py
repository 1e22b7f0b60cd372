"""Event-trigger rules: when the held command ``u`` takes the law's value ``w``.

Every rule is a pure function of the law output and the held command, element-wise over
arrays of shape ``(n_vehicles, 2)`` (axis 1: longitudinal x, lateral y). Each axis of each
vehicle triggers on its own, as eq. (6) of the paper reads once applied element-wise.

Rules
-----
``dynamic``     the paper's relative threshold, eq. (6): update when
                ``|w - u| >= rho * |u| + phi``.
``static``      a fixed threshold: update when ``|w - u| >= threshold`` (the comparison
                strategy behind the paper's Rate* column).
``continuous``  update every control step (the continuous-time controller).

At the first control step every rule triggers (there is no command to hold yet).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RULES = ("dynamic", "static", "continuous")


@dataclass(frozen=True)
class TriggerThresholds:
    """Constants of a trigger rule.

    Parameters
    ----------
    rule : {'dynamic', 'static', 'continuous'}
    rho : float
        Relative threshold, 0 < rho < 1 [-] (``dynamic`` only).
    phi : float
        Absolute threshold of the dynamic rule [m/s^2].
    threshold : float
        Fixed threshold of the ``static`` rule [m/s^2].
    """

    rule: str = "dynamic"
    rho: float = 0.01
    phi: float = 3.0
    threshold: float = 3.0


def trigger_mask(w: np.ndarray, u: np.ndarray, first: bool, thr: TriggerThresholds) -> np.ndarray:
    """Which entries of the held command are replaced by the law this step.

    Parameters
    ----------
    w : ndarray, shape (n, 2)
        Law output before the trigger [m/s^2].
    u : ndarray, shape (n, 2)
        Command held since the last trigger [m/s^2].
    first : bool
        True at the first control step: every entry triggers.
    thr : TriggerThresholds

    Returns
    -------
    ndarray of bool, shape (n, 2)
    """
    if first or thr.rule == "continuous":
        return np.ones(np.shape(w), dtype=bool)
    err = np.abs(w - u)
    if thr.rule == "dynamic":
        return err >= thr.rho * np.abs(u) + thr.phi
    if thr.rule == "static":
        return err >= thr.threshold
    raise ValueError(f"unknown trigger rule {thr.rule!r}; expected one of {RULES}")
