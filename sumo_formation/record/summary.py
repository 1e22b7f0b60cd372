"""summary.json, the one file every run writes last (its completion marker), whatever its
kind: one writer (:func:`write_summary`) and one schema, shipped beside this module as
``summary.schema.json`` (JSON Schema 2020-12) and documented field by field in
docs/outputs.md.

Every summary holds ``schema_version``, ``kind``, ``status``, ``message``, ``steps``,
``simulated_time_s``, ``wall_time_s``, ``metrics``, ``versions`` and ``scenario``; a run in
SUMO adds ``sumo`` (its ``collisions.involving_formation`` at the same path in every kind
of run), formations in the demand add ``formations``, ``comfort``, ``classes`` and
``stop_and_go``, a run that stopped early ``phase`` (and ``sumo_time_s``, ``fault``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..fileio import atomic_write, jsonable

#: The version of summary.json's schema; raised when a field changes meaning or moves.
SCHEMA_VERSION = 1
#: The kinds of run: a standalone one (no SUMO), one placed formation in SUMO, formations
#: in SUMO's demand, one formation attached to a user's own simulation.
KINDS = ("standalone", "formation", "formations", "attached")
#: The schema file (package data).
SCHEMA_FILE = Path(__file__).with_name("summary.schema.json")


def head(kind: str) -> dict[str, Any]:
    """The first two fields of every summary."""
    if kind not in KINDS:
        raise ValueError(f"summary kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return {"schema_version": SCHEMA_VERSION, "kind": kind}


def write_summary(out_dir: str | Path, summary: dict[str, Any]) -> Path:
    """Write ``summary`` (starting with :func:`head`) as ``out_dir/summary.json``,
    atomically: NaN as null, numpy scalars as numbers, infinities as strings."""
    if summary.get("schema_version") != SCHEMA_VERSION or summary.get("kind") not in KINDS:
        raise ValueError("a summary starts with head(kind)")
    path = Path(out_dir) / "summary.json"
    text = json.dumps(jsonable(summary), indent=2, allow_nan=False, default=_number) + "\n"
    atomic_write(path, lambda f: f.write(text))
    return path


def schema() -> dict[str, Any]:
    """The JSON Schema of summary.json."""
    return json.loads(SCHEMA_FILE.read_text(encoding="utf-8"))


def _number(obj):
    """numpy scalars (a SUMO table's value) as Python numbers; NaN as null."""
    import math

    import numpy as np

    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return None if math.isnan(obj) else float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")
