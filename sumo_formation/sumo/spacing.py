"""spacing.csv: the listener's per-step spacing measurement, compiled, in bounded memory.

Every SUMO step :meth:`SpacingRecorder.add` turns the state SUMO just computed (road
coordinates, speeds, sizes of the formation vehicles first, then everything within the
context range) into the step's rows: per formation vehicle its nearest vehicle ahead
('lead') and behind ('follow') whose lateral extent overlaps its own, with the bumper
gap, time headway and time to collision, and its footprint gap to every other formation
vehicle ('formation'). The rows go into a preallocated buffer (one compiled call,
:func:`spacing_rows`, instead of a few dozen NumPy calls on arrays of ten entries);
full buffers become DataFrame chunks, or, with ``stream_to``, are appended to
``.spacing.csv.part`` so that memory stays flat however long the run.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from .._jit import njit
from ..fileio import to_csv, write_csv
from ..record.metrics import footprint_gap

SPACING_COLUMNS = ("time_s", "sumo_time_s", "vehicle", "relation", "other", "gap_m",
                   "headway_s", "ttc_s", "distance_m")
KINDS = np.array(["lead", "follow", "formation"], dtype=object)
#: Rows buffered before they become a chunk (or go to disk) [rows].
BUFFER_ROWS = 20_000


@njit(cache=True, nogil=True)
def spacing_rows(s, d, speed, length, width, n, group_end, ints, floats, row):
    """One SUMO step's spacing rows (``FormationListener._measure``), written from ``row``
    on into ``ints`` (vehicle, kind 0 lead / 1 follow / 2 formation, other) and
    ``floats`` (bumper gap, headway, ttc, dx, dy: the other's position relative to the
    vehicle); returns the next free row.

    Per formation vehicle i (the first ``n`` entries): the nearest vehicle ahead and the
    nearest behind whose lateral extent overlaps its own (the first of equals, as
    ``argmin``), then every vehicle j of its own formation after it (``i < j <
    group_end[i]``: a fleet's copies are formations of their own), whose footprint gap
    and every row's distance :meth:`SpacingRecorder.flush` computes from dx, dy."""
    m = s.shape[0]
    for i in range(n):
        best_l, jl, best_f, jf = np.inf, -1, np.inf, -1
        for j in range(m):
            if j == i:
                continue
            if abs(d[j] - d[i]) < (width[j] + width[i]) / 2:
                ds = s[j] - s[i]
                if ds >= 0:
                    if ds < best_l:
                        best_l, jl = ds, j
                elif -ds < best_f:
                    best_f, jf = -ds, j
        for kind, j in ((0, jl), (1, jf)):
            if j < 0:
                continue
            front, rear = (j, i) if kind == 0 else (i, j)
            gap = s[front] - length[front] - s[rear]
            v_rear = speed[rear]
            closing = v_rear - speed[front]
            _row(ints, floats, row, i, kind, j, gap, gap / v_rear if v_rear > 0.1 else np.nan,
                 gap / closing if closing > 1e-6 else np.nan, s[j] - s[i], d[j] - d[i])
            row += 1
        for j in range(i + 1, group_end[i]):
            _row(ints, floats, row, i, 2, j, np.nan, np.nan, np.nan, s[j] - s[i], d[j] - d[i])
            row += 1
    return row


@njit(cache=True, nogil=True, inline="always")
def _row(ints, floats, row, i, kind, j, gap, headway, ttc, dx, dy):
    ints[row, 0], ints[row, 1], ints[row, 2] = i, kind, j
    floats[row, 0], floats[row, 1], floats[row, 2] = gap, headway, ttc
    floats[row, 3], floats[row, 4] = dx, dy


class SpacingRecorder:
    """The spacing rows of one formation's run (see the module notes).

    Parameters
    ----------
    ids : sequence of str
        Formation vehicle ids, in the order of the observation's first entries.
    footprint : (float, float)
        Formation vehicles' length and width [m].
    stream_to : path, optional
        Append full buffers to ``stream_to/.spacing.csv.part`` (``frame`` then reads it).
    group : int, optional
        Vehicles per formation: a fleet of copies (``fleet.copies``) lists each copy's
        vehicles one after the other, and 'formation' rows pair vehicles of one copy.
    """

    def __init__(self, ids, footprint: tuple[float, float], stream_to: str | Path | None = None,
                 buffer_rows: int = BUFFER_ROWS, group: int | None = None):
        self.ids = np.asarray(list(ids), dtype=object)
        n = len(self.ids)
        self.n = n
        g = n if group is None else int(group)
        if g < 1 or n % g:
            raise ValueError(f"group must divide the {n} vehicles, got {group}")
        self.group_end = (np.arange(n) // g + 1) * g
        self.footprint = (float(footprint[0]), float(footprint[1]))
        self.per_step = 2 * n + (n // g) * g * (g - 1) // 2  # most rows one step can have
        cap = max(int(buffer_rows), self.per_step)
        self._ints = np.empty((cap, 3), dtype=np.int64)
        self._floats = np.empty((cap, 5))
        self._row = 0
        self._steps: list[tuple[float, float, int]] = []  # (sumo_time_s, time_s, rows)
        self._others: list[str] = []
        self._chunks: list[pd.DataFrame] = []
        self.rows = 0
        self.min_ttc_s: float | None = None  # over the rows flushed so far [s]
        self.part = None if stream_to is None else Path(stream_to) / ".spacing.csv.part"
        if self.part is not None:
            self.part.parent.mkdir(parents=True, exist_ok=True)
            with open(self.part, "w", newline="") as f:
                f.write(",".join(SPACING_COLUMNS) + "\n")

    def add(self, sumo_time_s: float, time_s: float, ids, s, d, speed, length, width) -> None:
        """The rows of one step; ``ids`` and the arrays hold the formation vehicles first."""
        if self._row + self.per_step > self._ints.shape[0]:
            self.flush()
        row = self._row
        new = spacing_rows(s, d, speed, length, width, self.n, self.group_end, self._ints,
                           self._floats, row)
        self._others.extend([ids[j] for j in self._ints[row:new, 2].tolist()])
        self._steps.append((sumo_time_s, time_s, new - row))
        self._row = new

    def flush(self) -> None:
        """Turn the buffered rows into a chunk (or append them to the .part file)."""
        if not self._steps:
            return
        r = self._row
        sizes = np.array([k for _, _, k in self._steps])
        ints, floats = self._ints[:r], self._floats[:r]
        kind, dx, dy = ints[:, 1], floats[:, 3], floats[:, 4]
        gap = floats[:, 0].copy()
        pairs = kind == 2  # formation pairs: the footprint gap of record/metrics.py
        gap[pairs] = footprint_gap(dx[pairs], dy[pairs], self.footprint)
        fr = pd.DataFrame({
            "time_s": np.repeat(np.array([t for _, t, _ in self._steps], dtype=float), sizes),
            "sumo_time_s": np.repeat(np.array([t for t, _, _ in self._steps], dtype=float),
                                     sizes),
            "vehicle": self.ids[ints[:, 0]], "relation": KINDS[kind],
            "other": self._others, "gap_m": gap, "headway_s": floats[:, 1].copy(),
            "ttc_s": floats[:, 2].copy(), "distance_m": np.hypot(dx, dy)},
            columns=list(SPACING_COLUMNS))
        self.rows += len(fr)
        ttc = fr.ttc_s.min()  # NaN-skipping
        if ttc == ttc and (self.min_ttc_s is None or ttc < self.min_ttc_s):
            self.min_ttc_s = float(ttc)
        if self.part is not None:
            with open(self.part, "a", newline="") as f:
                to_csv(fr, f, header=False)
        else:
            self._chunks.append(fr)
        self._steps, self._others, self._row = [], [], 0

    def frame(self) -> pd.DataFrame:
        """All rows so far, as spacing.csv holds them."""
        self.flush()
        if self.part is not None:
            return pd.read_csv(self.part)
        if not self._chunks:
            return pd.DataFrame(columns=list(SPACING_COLUMNS))
        if len(self._chunks) > 1:
            self._chunks = [pd.concat(self._chunks, ignore_index=True)]
        return self._chunks[0]

    def finish(self, path: str | Path) -> None:
        """Write spacing.csv to ``path``: a streamed recorder's file moved into place (or
        copied from where it went), an in-memory one's rows written."""
        self.flush()
        path = Path(path)
        if self.part is None:
            write_csv(path, self.frame())
        elif self.part != path:
            if self.part.parent == path.parent:
                os.replace(self.part, path)
            else:  # another folder: copied, then renamed into place
                tmp = path.with_name(f".{path.name}.tmp")
                shutil.copyfile(self.part, tmp)
                os.replace(tmp, path)
            self.part = path
