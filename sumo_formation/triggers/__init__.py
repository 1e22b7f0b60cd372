"""Event-trigger rules: when the held command ``u`` takes the law's value ``w``.

One file a rule, registered by its name; nothing else names a rule. A rule module
defines

``NAME``    the value of ``trigger.rule`` that selects it;
``PARAMS``  the ``[trigger]`` keys it reads, in the order of its parameter vector ``p``;
``fire(w, u, p)``
            whether the held command ``u`` takes the law's value ``w`` [m/s^2]: written
            element-wise, so that the same function is the NumPy reference on arrays of
            shape ``(n_vehicles, 2)`` and, marked :func:`sumo_formation._jit.jitable`,
            the compiled entry the kernel calls on one (vehicle, axis) entry at a time.

Each axis of each vehicle triggers on its own, as eq. (6) of the paper reads once applied
element-wise. At the first control step every rule triggers (there is no command to hold
yet): that is :meth:`Trigger.mask`'s doing, not the rule's.

Adding a rule: a new module in this package (see ``relative.py``) and its test; the
scenario accepts its name and both backends run it.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from functools import cached_property
from types import ModuleType

import numpy as np


def _discover() -> dict[str, ModuleType]:
    rules = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        rules[mod.NAME] = mod
    return rules


#: Rule name -> its module, in the order of the file names.
REGISTRY: dict[str, ModuleType] = _discover()
#: The names ``trigger.rule`` accepts.
RULES: tuple[str, ...] = tuple(REGISTRY)


@dataclass(frozen=True)
class Trigger:
    """A rule and the values of its parameters.

    Parameters
    ----------
    rule : str
        A name of :data:`RULES`.
    params : tuple of float
        The rule's ``PARAMS``, in order [m/s^2 or -].
    """

    rule: str
    params: tuple[float, ...] = ()

    @classmethod
    def from_config(cls, cfg) -> "Trigger":
        """From a scenario's ``TriggerConfig`` (any object with the rule's keys)."""
        mod = module(cfg.rule)
        return cls(cfg.rule, tuple(float(getattr(cfg, k)) for k in mod.PARAMS))

    @property
    def fire(self):
        return module(self.rule).fire

    @cached_property
    def vector(self) -> np.ndarray:
        """The parameters as the float vector ``fire`` takes (at least one entry)."""
        return np.array(self.params or (0.0,), dtype=np.float64)

    def mask(self, w: np.ndarray, u: np.ndarray, first: bool) -> np.ndarray:
        """Which entries of the held command take the law's value this step.

        Parameters
        ----------
        w : ndarray, shape (n, 2)
            Law output before the trigger [m/s^2].
        u : ndarray, shape (n, 2)
            Command held since the last trigger [m/s^2].
        first : bool
            True at the first control step: every entry triggers.

        Returns
        -------
        ndarray of bool, shape (n, 2)
        """
        if first:
            return np.ones(np.shape(w), dtype=bool)
        return np.array(np.broadcast_to(self.fire(w, u, self.vector), np.shape(w)), dtype=bool)


def module(rule: str) -> ModuleType:
    """The module of a rule; ValueError naming the known rules for another name."""
    try:
        return REGISTRY[rule]
    except KeyError:
        raise ValueError(f"unknown trigger rule {rule!r}; expected one of {RULES}") from None
