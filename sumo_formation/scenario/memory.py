"""The memory a run of a scenario needs (:func:`memory_needs`, from the shapes of its
arrays) against the machine's (:func:`machine_memory`): whether an ``"auto"`` record
streams, and the refusal of a run that would not fit.

The record's sizes come from :mod:`sumo_formation.record.columns`, beside the columns of
the tables they size. Its functions take a :class:`~.model.Scenario` (model.py imports
this module for ``Scenario.streams``; this one does not import it back).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ScenarioError
from ..record.columns import EVENT_BYTES, FLUSH_ROWS, ROW_BYTES, STREAM_ROW_BYTES


def machine_memory() -> int | None:
    """The memory a run may use [bytes]: the physical memory, or the cgroup's limit when
    that is lower (a container); None when neither can be read."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        total = None
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text.isdigit():
            total = min(int(text), total) if total else int(text)
    except OSError:
        pass
    return total if total and total > 0 else None


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB" if nbytes >= 2**30 / 10 else f"{nbytes / 2**20:.0f} MiB"


#: Numbers of kernel.py and sumo/lanes.py that size their arrays, mirrored here: both sit
#: above the scenario layer, and kernel.py imports numba, which loading a scenario does not
#: (tests/test_bounds.py holds them equal).
KERNEL_BLOCK_ENTRIES = 1 << 20  # kernel.MAX_BLOCK_ENTRIES
KERNEL_VEHICLE_BLOCK = 64  # kernel.VEHICLE_BLOCK
CHECK_STEP_S = 0.1  # sumo.lanes.CHECK_STEP_S


def memory_needs(sc) -> dict[str, tuple[float, str, str]]:
    """The largest arrays a run of ``sc`` (a Scenario) holds at once, from their shapes in
    controller.py, plant.py, leader.py, kernel.py, record/ and sumo/lanes.py:
    ``{part: (bytes, what, key)}``; part ``record`` is the in-memory record, ``stream``
    what a streamed record holds instead. About: the arrays, not Python's own objects."""
    n = len(sc.vehicles) * sc.fleet.copies  # vehicles after fleet expansion
    m = sc.controller.rbf_nodes
    f = len(sc.formation)
    steps = sc.duration_s / sc.dt_s
    samples = steps // max(sc.record_interval_s / sc.dt_s, 1.0) + 1  # per vehicle
    delay = max(sc.plant.tau_s / sc.dt_s, 1.0)
    # a co-simulation prefetches the next block on a private copy of the state
    twice = 2 if sc.road is not None else 1
    threads = (os.cpu_count() or 1) if n >= 256 else 1
    vkey = "fleet.copies" if sc.fleet.copies > 1 else "vehicles"
    block = max(KERNEL_BLOCK_ENTRIES // (2 * n), 1)  # control steps in a kernel block
    out = {
        # w_hat (n, 2, m) float64; the kernel's W, exp in/out (m, 2 x 64) per thread
        "weights": (twice * 16.0 * n * m + 8 * m
                    + threads * 3 * 8.0 * m * 2 * min(n, KERNEL_VEHICLE_BLOCK),
                    f"the RBF weights ({n:,} vehicles x 2 axes x {m:,} nodes)",
                    "controller.rbf_nodes"),
        # the delay line's buffer (max(D, 1), n, 2) float64
        "delay": (twice * 16.0 * n * delay,
                  f"the delay line ({delay:,.0f} steps of plant.tau_s / simulation.dt_s x "
                  f"{n:,} vehicles)", "plant.tau_s"),
        # Schedule.offsets and .deltas tiled to (F, n, 2) and the metrics' per-phase
        # (F, n, 2) int64
        "schedule": (48.0 * f * n, f"the formation schedule ({f:,} phases x {n:,} vehicles)",
                     "formation"),
        # about 30 arrays (n, 2) of state, counters and metrics; a kernel block's flags,
        # values (2n x block) and compacted events
        "state": (30 * 16.0 * n + twice * 41.0 * 2 * n * block,
                  f"the state of {n:,} vehicles", vkey),
        # RunResult in memory: times and 7 arrays (samples, n, 2) float64, and as much
        # again while vehicles.csv is formatted
        "record": (2 * ROW_BYTES * n * samples,
                   f"the in-memory record ({n:,} vehicles x {samples:,.0f} samples)",
                   "simulation.stream"),
        # streamed: a buffer of max(FLUSH_ROWS / n, 1) samples, its formatted lines
        "stream": (STREAM_ROW_BYTES * float(max(FLUSH_ROWS, n)),
                   f"the streamed record's buffer ({n:,} vehicles)", vkey),
    }
    if sc.trigger.rule == "continuous":  # every step triggers both axes, kept as events
        rec = out["record"]
        out["record"] = (rec[0] + EVENT_BYTES * 2 * n * steps, rec[1] + f" and "
                         f"{2 * n * steps:,.0f} trigger events", rec[2])
    if sc.road is not None:  # the on-road check's references (samples, n, 2), 4 arrays
        t = sc.duration_s / CHECK_STEP_S + f + 2
        out["check"] = (4 * 16.0 * n * t, f"the on-road check of the references ({t:,.0f} "
                        f"times x {n:,} vehicles)", "simulation.duration_s")
    return out


def _memory_fits(sc) -> tuple[bool, bool]:
    """(the run fits in memory with its record streamed, ... with its record in memory)."""
    limit = machine_memory()
    if limit is None:
        return True, True
    needs = memory_needs(sc)
    base = sum(b for k, (b, _, _) in needs.items() if k not in ("record", "stream"))
    return base + needs["stream"][0] <= limit, base + needs["record"][0] <= limit


def _check_memory(sc) -> None:
    """Refuse a run whose arrays would not fit in this machine's memory, naming the
    largest of them; ``simulation.stream = false`` when only the streamed record fits."""
    streamed, in_memory = _memory_fits(sc)
    if in_memory or (streamed and sc.stream != False):  # noqa: E712 (True or "auto")
        return
    limit = machine_memory()
    needs = memory_needs(sc)
    parts = {k: v for k, v in needs.items() if k != ("stream" if streamed else "record")}
    total = sum(b for b, _, _ in parts.values())
    if streamed:  # only stream = false keeps it in memory
        b, what, _ = needs["record"]
        raise ScenarioError(sc.source, "simulation.stream", f"needs about {_gib(total)} of "
                            f"memory, {_gib(b)} of it for {what}; this machine has "
                            f"{_gib(limit)}: set simulation.stream = true or \"auto\"")
    b, what, key = max((v for k, v in parts.items() if k != "record"), key=lambda v: v[0])
    raise ScenarioError(sc.source, key, f"needs about {_gib(total)} of memory, {_gib(b)} of "
                        f"it for {what}; this machine has {_gib(limit)}")
