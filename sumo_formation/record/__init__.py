"""What a run records: :class:`RunResult` (one type), its sinks (in memory, streamed to
CSV) and the one implementation of its metrics."""

from .metrics import (AXES, PAPER_SAMPLE_S, TRIGGER_COLUMNS, RunningMetrics, footprint_gap,
                      min_footprint_gap)
from .result import MAX_ONSETS, RunResult
from .sinks import EVENT_COLUMNS, FLUSH_ROWS, VEHICLE_COLUMNS

__all__ = ["AXES", "EVENT_COLUMNS", "FLUSH_ROWS", "MAX_ONSETS", "PAPER_SAMPLE_S",
           "TRIGGER_COLUMNS", "VEHICLE_COLUMNS", "RunResult", "RunningMetrics",
           "footprint_gap", "min_footprint_gap"]
