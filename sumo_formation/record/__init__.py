"""What a run records: :class:`RunResult` (one type), its sinks (in memory, streamed to
CSV) and the one implementation of its metrics.

The tables' columns (columns.py) are imported here; the other names when first asked
for, so that the scenario layer, which reads columns.py while it loads a scenario,
imports no more of the record than that."""

from __future__ import annotations

from .columns import EVENT_COLUMNS, FLUSH_ROWS, VEHICLE_COLUMNS

__all__ = ["AXES", "EVENT_COLUMNS", "FLUSH_ROWS", "MAX_ONSETS", "PAPER_SAMPLE_S",
           "TRIGGER_COLUMNS", "VEHICLE_COLUMNS", "RunResult", "RunningMetrics",
           "footprint_gap", "min_footprint_gap"]

_METRICS = ("AXES", "PAPER_SAMPLE_S", "TRIGGER_COLUMNS", "RunningMetrics", "footprint_gap",
            "min_footprint_gap")


def __getattr__(name: str):
    if name in _METRICS:
        from . import metrics

        return getattr(metrics, name)
    if name in ("MAX_ONSETS", "RunResult"):
        from . import result

        return getattr(result, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
