"""The paper's Table II from a run folder: trigger counts and savings per vehicle."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from ..fileio import atomic_write, write_csv
from .readers import RunData, read_run

TABLE_COLUMNS = ("No.", "Continuous-time Longitudinal", "Continuous-time Lateral",
                 "Event-triggered Longitudinal", "Event-triggered Lateral",
                 "Rate", "Rate (control steps)", "Rate*", "Rate* (control steps)")



def trigger_table(run_dir: "str | Path | RunData",
                  comparison_dir: "str | Path | RunData | None" = None) -> pd.DataFrame:
    """Trigger counts as the paper's Table II, one row per vehicle.

    Continuous-time columns: the run's control samples per axis (``triggers.csv``
    ``samples`` of axis x, y); event-triggered: its triggers per axis. ``Rate``: savings of
    axis ``both`` against 10 ms samples (``rate_10ms_pct``, how the paper's Rate values
    count), ``Rate (control steps)``: against the run's own control steps (``rate_pct``).
    ``Rate*`` and ``Rate* (control steps)``: the same from ``comparison_dir`` (e.g. a
    static-rule run), NaN without one or for a vehicle it does not have. Rates in %.
    """
    tr = read_run(run_dir).triggers.set_index(["vehicle", "axis"])
    comp = (read_run(comparison_dir).triggers.set_index(["vehicle", "axis"])
            if comparison_dir is not None else None)
    rows = []
    for vid in pd.unique(tr.index.get_level_values("vehicle")):
        star = comp.loc[(vid, "both")] if comp is not None and (vid, "both") in comp.index else None
        rows.append({
            "No.": vid,
            "Continuous-time Longitudinal": int(tr.samples[vid, "x"]),
            "Continuous-time Lateral": int(tr.samples[vid, "y"]),
            "Event-triggered Longitudinal": int(tr.triggers[vid, "x"]),
            "Event-triggered Lateral": int(tr.triggers[vid, "y"]),
            "Rate": float(tr.rate_10ms_pct[vid, "both"]),
            "Rate (control steps)": float(tr.rate_pct[vid, "both"]),
            "Rate*": float(star.rate_10ms_pct) if star is not None else math.nan,
            "Rate* (control steps)": float(star.rate_pct) if star is not None else math.nan,
        })
    return pd.DataFrame(rows, columns=list(TABLE_COLUMNS))



def trigger_table_markdown(table: pd.DataFrame) -> str:
    """The table as Markdown; rates with two decimals and ``%``, empty where NaN."""
    fmt = lambda v: "" if isinstance(v, float) and math.isnan(v) else (  # noqa: E731
        f"{v:.2f} %" if isinstance(v, float) else str(v))
    lines = ["| " + " | ".join(table.columns) + " |", "|" + " --- |" * len(table.columns)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |"
              for row in table.itertuples(index=False)]
    return "\n".join(lines) + "\n"



def write_trigger_table(table: pd.DataFrame, out_dir: str | Path) -> list[Path]:
    """Write ``trigger_table.md`` and ``trigger_table.csv`` (NaN as empty) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, csv = out / "trigger_table.md", out / "trigger_table.csv"
    atomic_write(md, lambda f: f.write(trigger_table_markdown(table)))
    write_csv(csv, table)
    return [md, csv]

