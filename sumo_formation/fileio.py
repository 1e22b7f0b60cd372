"""Writing files so that a reader never sees half of one, and plain JSON data.

The bottom layer with :mod:`sumo_formation.errors` and :mod:`sumo_formation._jit`: it
imports nothing of the package. Every output file of the package goes through
:func:`atomic_write` (text) or :func:`atomic_save` (anything written to a path), and
every JSON document through :func:`jsonable`, every CSV table through
:func:`write_csv` / :func:`csv_text` (numbers at the precision of :data:`CSV_DECIMALS`).
"""

from __future__ import annotations

import math
import os
import platform
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

#: The process's umask, read once (os.umask can only be read by setting it): files
#: written through a temporary file get the mode a plain open() would give them.
UMASK = os.umask(0)
os.umask(UMASK)


def atomic_write(path: str | Path, write: Callable) -> None:
    """Write a text file through a temporary file in the same folder and rename it into
    place, so that a reader never sees a half-written file.

    Parameters
    ----------
    path : path
        The file to (re)place.
    write : callable
        Called with the open text file (UTF-8, ``newline=""``).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            write(f)
        os.chmod(tmp, 0o666 & ~UMASK)
        os.replace(tmp, path)
    except OSError as exc:
        _drop(tmp)
        if exc.filename is None:  # a failed write (a full disk) names the file it was for
            exc.filename = str(path)
        raise
    except BaseException:
        _drop(tmp)
        raise


def _drop(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


def atomic_save(path: str | Path, write: Callable[[str], None]) -> None:
    """As :func:`atomic_write` for writers that take a file name (``savefig``, PIL, ...):
    ``write(tmp)`` writes the temporary file, which is then renamed into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~UMASK)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def jsonable(obj: Any, *, infinity: str = "string") -> Any:
    """Plain JSON data: dict keys as strings, tuples as lists, numpy scalars as Python
    numbers, NaN as None.

    Parameters
    ----------
    infinity : {'string', 'null'}
        How infinities come out: ``"inf"`` / ``"-inf"`` strings (summary.json: a scenario
        may hold ``vm = inf``, and JSON has no infinity) or None (study tables).
    """
    if isinstance(obj, dict):
        return {str(k) if infinity == "null" else k: jsonable(v, infinity=infinity)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, infinity=infinity) for v in obj]
    if infinity == "null":
        import numpy as np  # numpy scalars only come from the study tables

        if isinstance(obj, np.integer):
            return int(obj)
        if isinstance(obj, (float, np.floating)):
            return float(obj) if math.isfinite(obj) else None
        if isinstance(obj, np.bool_):
            return bool(obj)
        return obj
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def versions() -> dict[str, str | None]:
    """Versions of Python, this package and its dependencies (None where not installed)."""
    out = {"python": platform.python_version()}
    for dist in ("sumo-formation", "numpy", "scipy", "pandas", "eclipse-sumo", "libsumo",
                 "sumolib", "traci"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


#: Decimals a CSV column keeps, by the unit suffix of its name (the longest suffix that
#: matches): positions and distances 0.1 mm, speeds, accelerations, jerks and times 1e-6,
#: angles, percentages and emissions 1e-4. A float column with any other name (inputs,
#: constants, counts held as floats, unknown units) keeps the shortest repr that round-
#: trips. See :func:`csv_round`.
CSV_DECIMALS: dict[str, int] = {
    "_m": 4,      # positions, distances, gaps [m]: 0.1 mm
    "_mps": 6,    # speeds [m/s]
    "_mps2": 6,   # accelerations [m/s^2]
    "_mps3": 6,   # jerks [m/s^3]
    "_s": 6,      # times, durations, headways [s]
    "_deg": 4,    # angles [deg]
    "_pct": 4,    # percentages [%]
    "_g": 4,      # emissions [g]
}
_SUFFIXES = sorted(CSV_DECIMALS, key=len, reverse=True)


def csv_decimals(name: str) -> int | None:
    """The decimals :data:`CSV_DECIMALS` gives a column of this name (None: all)."""
    for suffix in _SUFFIXES:
        if str(name).endswith(suffix):
            return CSV_DECIMALS[suffix]
    return None


def csv_round(values, decimals: int | None):
    """Float values as a CSV column writes them: rounded to ``decimals`` (None: as they
    are), a negative zero (also one that rounding gives) made 0.0, NaN kept (an empty
    field). The shortest repr of the result is what the file holds, so ``98.60000000000001``
    at 6 decimals is written ``98.6`` and ``5.0`` stays ``5.0``. Values too large for
    their decimals to be held in a float (|x| * 10**decimals >= 2**52) are kept."""
    import numpy as np

    x = np.asarray(values, dtype=float)
    if decimals is not None:
        r = np.round(x, decimals)
        big = np.abs(x) >= 2.0 ** 52 / 10.0 ** decimals
        if big.any():
            r = np.where(big, x, r)
        x = r
    return x + 0.0  # -0.0 + 0.0 is 0.0


#: The first characters by which a spreadsheet takes a cell for a formula (OWASP's CSV
#: injection list): a text cell that starts with one gets a leading ``'``.
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def csv_frame(frame):
    """``frame`` with every float64 column rounded as :func:`csv_round` rounds it for its
    name, and every text cell a spreadsheet would run as a formula (one starting with
    :data:`FORMULA_STARTS`: a vehicle id from a user's route file, ``=cmd|...``) guarded
    by a leading ``'`` (a copy where anything changed; numbers are never touched)."""
    import pandas as pd

    out = None
    for j, (name, dtype) in enumerate(zip(frame.columns, frame.dtypes)):
        col = frame.iloc[:, j]
        if dtype.kind == "f" and dtype.itemsize == 8:
            new = csv_round(col.to_numpy(), csv_decimals(name))
        elif dtype.kind == "O" and len(col):
            # a table's text columns repeat a few values (ids, names): test each once
            bad = [v for v in pd.unique(col) if isinstance(v, str) and v.startswith(FORMULA_STARTS)]
            if not bad:
                continue
            risky = col.isin(bad).to_numpy()
            new = col.copy()
            new[risky] = "'" + col[risky]
        else:
            continue
        if out is None:
            out = frame.copy()
        out.isetitem(j, new)
    return frame if out is None else out


def to_csv(frame, f, header: bool = True) -> None:
    """Write ``frame`` (no index) to the open text file ``f`` as every CSV table of the
    package is written: numbers at the precision of :data:`CSV_DECIMALS` (see
    :func:`csv_round`), NaN an empty field."""
    csv_frame(frame).to_csv(f, index=False, header=header)


def csv_text(frame, header: bool = True) -> str:
    """The text :func:`to_csv` writes for ``frame``."""
    return csv_frame(frame).to_csv(index=False, header=header)


def write_csv(path: str | Path, frame) -> None:
    """Write ``frame`` to ``path`` atomically (:func:`atomic_write`), formatted as
    :func:`to_csv` formats it."""
    atomic_write(path, lambda f: to_csv(frame, f))
