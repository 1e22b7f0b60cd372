"""Writing files so that a reader never sees half of one, and plain JSON data.

The bottom layer with :mod:`sumo_formation.errors` and :mod:`sumo_formation._jit`: it
imports nothing of the package. Every output file of the package goes through
:func:`atomic_write` (text) or :func:`atomic_save` (anything written to a path), and
every JSON document through :func:`jsonable`.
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
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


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
