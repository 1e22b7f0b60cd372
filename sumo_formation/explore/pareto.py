"""The non-dominated set of a table of candidates (:func:`pareto_mask`)."""

from __future__ import annotations

from typing import Iterable

import numpy as np


def pareto_mask(values: np.ndarray, senses: Iterable[str]) -> np.ndarray:
    """Which rows of ``values`` (n, d) no other row dominates.

    A row dominates another when it is at least as good on every objective and better on
    one; ``senses`` says per column whether more ('max') or less ('min') is better. A row
    with a NaN objective is never on the front (nor dominates); equal rows are all kept.
    """
    senses = list(senses)
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.shape[1] != len(senses):
        raise ValueError(f"values must be (n, {len(senses)}), got shape {v.shape}")
    for s in senses:
        if s not in ("max", "min"):
            raise ValueError(f"a sense is 'max' or 'min', got {s!r}")
    sign = np.array([-1.0 if s == "max" else 1.0 for s in senses])
    cost = v * sign  # every objective minimised
    ok = ~np.isnan(cost).any(axis=1)
    keep = ok.copy()
    idx = np.flatnonzero(ok)
    c = cost[idx]
    order = np.lexsort(c.T[::-1])  # by the first objective, then the next ...
    front: list[int] = []  # indices into c, non-dominated so far
    for q in order:
        row = c[q]
        if front:
            f = c[front]
            dominated = np.all(f <= row, axis=1) & np.any(f < row, axis=1)
            if dominated.any():
                keep[idx[q]] = False
                continue
        front.append(q)
    return keep
