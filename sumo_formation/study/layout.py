"""A sweep's output folder and the JSON files in it::

    DIR/study.json            the study as run (written by the runner)
    DIR/cases.csv, effects.csv, plots/   the tables and figures (study.report)
    DIR/cases/<case id>/      one case's run folder:
        spec.json             what its process runs (written before it starts)
        worker.log            the process' console
        error.txt             the traceback of a failed case
        case.json             the marker, written last: ``status`` finished with the
                              metrics, or failed with the error
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..fileio import atomic_write
from ..fileio import jsonable as _jsonable

CASES_DIR = "cases"
MARKER = "case.json"
SPEC = "spec.json"
LOG = "worker.log"
ERROR_FILE = "error.txt"


def jsonable(obj: Any) -> Any:
    """Plain JSON data for the study tables: non-finite numbers as None."""
    return _jsonable(obj, infinity="null")


def read_marker(case_dir: Path) -> dict | None:
    """A case's marker (case.json), or None when there is none or it is unreadable or
    not a JSON object (the case then runs again)."""
    try:
        rec = json.loads((Path(case_dir) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("metrics", {}), (dict, type(None))):
        return None
    return rec


def is_sweep_folder(path: str | Path) -> bool:
    """A sweep's output folder: it holds ``study.json`` and ``cases/``."""
    path = Path(path)
    return (path / "study.json").is_file() and (path / CASES_DIR).is_dir()


def case_spec(run_dir: str | Path) -> dict | None:
    """The ``spec.json`` of a sweep's case folder (``DIR/cases/<case id>/``), or None when
    ``run_dir`` is not one."""
    run_dir = Path(run_dir)
    if run_dir.parent.name != CASES_DIR or not is_sweep_folder(run_dir.parent.parent):
        return None
    try:
        spec = json.loads((run_dir / SPEC).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return spec if isinstance(spec, dict) else None


def write_json(path: Path, data: dict) -> None:
    """``data`` as indented JSON (no NaN), replacing ``path`` atomically."""
    text = json.dumps(data, indent=2, allow_nan=False, sort_keys=False) + "\n"
    atomic_write(path, lambda f: f.write(text))
