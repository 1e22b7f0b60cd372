"""events.csv's formatting alone: ``record.sinks.event_text`` on 100 000 triggers over
1000 vehicles (10 a step over 10 000 steps, a tenth of the values 0.0, the rest
normal with sd 3 m/s^2), in one call and in calls of 1000 (a kernel block's), best of 5.

    python bench/event_text.py            # numba loaded: the compiled formatter
    python bench/event_text.py --python   # numba hidden: the Python lines

Prints the times and a SHA-1 of the text (the same for both: the same bytes).
"""

from __future__ import annotations

import hashlib
import sys
import time

import numpy as np

from sumo_formation import _jit
from sumo_formation.record import sinks


def main() -> None:
    _jit.numba()
    python = "--python" in sys.argv
    rng = np.random.default_rng(7)
    n, steps, per = 1000, 10_000, 10
    k = np.repeat(np.arange(steps, dtype=np.int64) + 123_456, per)
    i, j = rng.integers(0, n, k.size), rng.integers(0, 2, k.size)
    order = np.lexsort((j, i, k))
    i, j = i[order], j[order]
    v = rng.normal(size=k.size) * 3.0
    v[rng.random(k.size) < 0.1] = 0.0
    ids = [sinks._field(f"AV{m}") for m in range(n)]

    def run(block: int) -> tuple[float, str]:
        t0 = time.perf_counter()
        out = [sinks.event_text(k[lo:lo + block], i[lo:lo + block], j[lo:lo + block],
                                v[lo:lo + block], 0.001, ids)
               for lo in range(0, k.size, block)]
        return time.perf_counter() - t0, "".join(out)

    if python:
        sys.modules.pop("numba")
    run(1000)  # warm: the compiled formatter loaded (and past sinks.COMPILED_EVENTS)
    label = "python lines" if python else "as loaded"
    for block in (k.size, 1000):
        best = min(run(block)[0] for _ in range(5))
        print(f"{label}: {k.size} triggers, calls of {block}: best of 5 {best * 1e3:.1f} ms")
    text = run(k.size)[1]
    print("sha1", hashlib.sha1(text.encode()).hexdigest(), len(text), "characters")


if __name__ == "__main__":
    main()
