"""Whole-scenario checks, before anything is allocated: the counts that size every array,
vehicle ids unique after fleet expansion, and footprints that overlap at the start, in a
formation phase or along a transition."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..errors import ScenarioError
from .bounds import MAX_RBF_NODES, MAX_VEHICLES, OVERLAP_TOLERANCE_M
from .config import ControllerConfig, FleetConfig, Vehicle
from .model import Scenario

if TYPE_CHECKING:  # pragma: no cover - numpy is imported where the footprints are checked
    import numpy as np


def _check_sizes(file: str, vehicles: tuple[Vehicle, ...], fleet: FleetConfig,
                 controller: ControllerConfig) -> None:
    """The counts that size every array: vehicles after fleet expansion, RBF nodes."""
    n = len(vehicles) * fleet.copies
    if n > MAX_VEHICLES:
        key = "fleet.copies" if fleet.copies > 1 else "vehicles"
        raise ScenarioError(file, key, f"gives {n:,} vehicles ({len(vehicles)} x "
                            f"fleet.copies = {fleet.copies:,}); at most {MAX_VEHICLES:,}")
    if controller.rbf_nodes > MAX_RBF_NODES:
        raise ScenarioError(file, "controller.rbf_nodes", f"must be <= {MAX_RBF_NODES:,} "
                            f"(the paper: 11), got {controller.rbf_nodes:,}")


def _check_ids(sc: Scenario) -> None:
    """Vehicle ids unique after fleet expansion: copy k of ``AV1`` is ``AV1.k``."""
    if sc.fleet.copies == 1:
        return
    where = {v.id: i for i, v in enumerate(sc.vehicles)}
    for k in range(1, sc.fleet.copies):
        for v in sc.vehicles:
            vid = f"{v.id}.{k}"
            if vid in where:
                raise ScenarioError(sc.source, "fleet.copies", f"copy {k} of vehicle {v.id!r} "
                                    f"gets the id {vid!r}, which vehicles.{where[vid]} has "
                                    "already: rename that vehicle (copies are named "
                                    "<id>.<k>)")


def _overlap(pts: "np.ndarray", length: float, width: float) -> tuple[int, int, float] | None:
    """The first pair (i < j, by i then j, among the pairs found) of road-aligned
    footprints (length x width, centred on ``pts`` (n, 2)) that overlap, with its gap
    (record.metrics.footprint_gap: < 0 is the penetration depth); None when none do.
    Footprints that overlap lie in the same or neighbouring cells of a length x width
    grid, and two in one cell always overlap: O(n log n)."""
    import numpy as np

    n = len(pts)
    if n < 2:
        return None

    def gaps(i, j):
        gx = np.abs(pts[i, 0] - pts[j, 0]) - length
        gy = np.abs(pts[i, 1] - pts[j, 1]) - width
        return np.where((gx > 0) & (gy > 0), np.hypot(gx, gy), np.maximum(gx, gy))

    if n <= 128:
        i, j = np.triu_indices(n, 1)
    else:
        cx, cy = np.floor(pts[:, 0] / length), np.floor(pts[:, 1] / width)
        ux, rx = np.unique(cx, return_inverse=True)
        uy, ry = np.unique(cy, return_inverse=True)
        stride = len(uy) + 1
        key = rx.astype(np.int64) * stride + ry
        order = np.argsort(key, kind="stable")
        sk = key[order]
        same = np.flatnonzero(sk[1:] == sk[:-1])
        pi, pj = [order[same]], [order[same + 1]]

        def rank(u, values):
            r = np.minimum(np.searchsorted(u, values), len(u) - 1)
            return r, u[r] == values

        for ddx, ddy in ((0, 1), (1, -1), (1, 0), (1, 1)):
            nx, okx = rank(ux, cx + ddx)
            ny, oky = rank(uy, cy + ddy)
            nkey = nx.astype(np.int64) * stride + ny
            pos = np.minimum(np.searchsorted(sk, nkey), n - 1)
            hit = np.flatnonzero(okx & oky & (sk[pos] == nkey))
            pi.append(hit)
            pj.append(order[pos[hit]])
        i, j = np.concatenate(pi), np.concatenate(pj)
        i, j = np.minimum(i, j), np.maximum(i, j)
    g = gaps(i, j)
    bad = np.flatnonzero(g < -OVERLAP_TOLERANCE_M)
    if not bad.size:
        return None
    first = bad[np.lexsort((j[bad], i[bad]))[0]]
    return int(i[first]), int(j[first]), float(g[first])


#: Points at which check_footprints samples a formation transition's path (tau = k / N).
TRANSITION_SAMPLES = 32


def check_footprints(sc: Scenario, where: str = "") -> None:
    """No two vehicles' footprints (metrics.footprint_m, centred on the slot) on top of
    each other: at the start (vehicles.position_m), in any formation phase and along a
    phase's transition (sampled at TRANSITION_SAMPLES points). Fleet
    copies are held to it in a co-simulation, where they share the road; standalone
    copies never meet (stacked copies, fleet.shift_m = [0, 0], are how a study repeats
    one formation). ``where`` is added to the message (sumo/checks.py checks the slots
    mapped onto the network's lanes too: " on the network's lanes")."""
    import numpy as np

    length, width = sc.metrics.footprint_m
    n = len(sc.vehicles)
    copies = sc.fleet.copies if sc.road is not None else 1
    shifts = np.arange(copies)[:, None] * np.asarray(sc.fleet.shift_m)  # (copies, 2)
    foot = f"footprints of {length:g} x {width:g} m, metrics.footprint_m"

    def name(i: int) -> str:
        k, b = divmod(i, n)
        return sc.vehicles[b].id if k == 0 else f"{sc.vehicles[b].id}.{k}"

    def clash(slots, key_base, what):
        pts = (np.asarray(slots, dtype=float)[None] + shifts[:, None]).reshape(-1, 2)
        found = _overlap(pts, length, width)
        if found is None:
            return
        i, j, gap = found
        key = key_base.format(j=j) if j < n else "fleet.shift_m"
        raise ScenarioError(sc.source, key, f"{what} of {name(i)} and {name(j)} put their "
                            f"footprints on top of each other{where} (gap {gap:.2f} m; "
                            f"{foot})")

    clash([v.position_m for v in sc.vehicles], "vehicles.{j}.position_m", "the start positions")
    for p, step in enumerate(sc.formation):
        clash(step.offsets_m, f"formation.{p}.offsets_m", f"at t = {step.t_s:g} s the offsets")
    # a transition's path (leader.ramp), sampled: the slots move on straight lines, all
    # with the same s(tau), and may cross between two phases that are clear of each other
    for p, step in enumerate(sc.formation):
        if p == 0 or step.transition_s <= 0.0:
            continue
        prev = np.asarray(sc.formation[p - 1].offsets_m, dtype=float)
        delta = np.asarray(step.offsets_m, dtype=float) - prev
        for k in range(1, TRANSITION_SAMPLES):
            tau = k / TRANSITION_SAMPLES
            blend = prev + delta * (tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)))
            clash(blend, f"formation.{p}.offsets_m",
                  f"at t = {step.t_s + tau * step.transition_s:g} s, in the transition to "
                  f"phase {p} (transition_s = {step.transition_s:g} s), the offsets")
