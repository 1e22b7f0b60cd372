"""An explore's outputs: ``candidates.csv``, ``pareto.csv``, the figures and ``report.md``.

``candidates.csv``  one row per candidate (sampled ones ``c0000`` ..., then the markers
                    ``paper``, ``preset-<name>``): its swept keys, status, the measures
                    (:data:`~sumo_formation.explore.measure.COLUMNS_DOC`), the per-vehicle
                    Rates, ``pareto`` (on the front) and ``meets_targets``
``pareto.csv``      the non-dominated candidates on the objectives
                    (:data:`~sumo_formation.explore.measure.OBJECTIVES`), by savings
``plots/pareto.png``  the front: savings against error and against jerk, the markers named
``plots/<metric>.png``  each metric against each swept key
``report.md``       the spec, the counts, the markers, the front and the best candidates
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..fileio import atomic_save, atomic_write, write_csv
from .measure import COLUMNS_DOC, OBJECTIVES
from .pareto import pareto_mask
from .spec import ExploreSpec

#: Metrics drawn against every swept key.
PLOTTED = ("savings_min_pct", "err_max_m", "jerk_rms_mps3", "err_rms_settled_m",
           "switches_per_s", "peak_lat_speed_mps", "peak_heading_deg", "min_gap_m",
           "peak_applied_mps2", "settle_y_s")


def table(spec: ExploreSpec, rows: list[dict]) -> pd.DataFrame:
    """candidates.csv as a frame: the sampled candidates, then the markers."""
    recs = []
    for r in rows:
        rec: dict[str, Any] = {"id": r.get("id"), "marker": r.get("marker", "")}
        keys = r.get("keys", {})
        for k in spec.key_names:
            rec[k] = keys.get(k, math.nan)
        rec["status"] = r.get("status")
        rec["error"] = r.get("error", "")
        for k, v in r.items():
            if k not in ("id", "marker", "keys", "overrides", "status", "error", "fingerprint"):
                rec[k] = math.nan if v is None else v
        recs.append(rec)
    df = pd.DataFrame(recs)
    sampled = df.marker.fillna("") == ""
    df = pd.concat([df[sampled], df[~sampled]], ignore_index=True)
    front = np.zeros(len(df), dtype=bool)
    ok = (df.status == "finished").to_numpy()
    cols = [c for c, _ in OBJECTIVES]
    if ok.any() and all(c in df for c in cols):
        sub = df.loc[ok & (df.marker.fillna("") == "").to_numpy(), cols]
        mask = pareto_mask(sub.to_numpy(dtype=float), [s for _, s in OBJECTIVES])
        front[sub.index[mask]] = True
    df["pareto"] = front
    if spec.targets:
        meets = ok.copy()
        for col, lo, hi in spec.targets:
            vals = df[col].to_numpy(dtype=float) if col in df else np.full(len(df), np.nan)
            good = ~np.isnan(vals)
            if lo is not None:
                good &= vals >= lo
            if hi is not None:
                good &= vals <= hi
            meets &= good
        df["meets_targets"] = meets
    return df


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        if math.isnan(v):
            return "-"
        return f"{v:.4g}"
    return str(v)


def _md(df: pd.DataFrame, cols: list[str]) -> str:
    cols = [c for c in cols if c in df]
    lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for _, r in df[cols].iterrows():
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines)


def plot_front(spec: ExploreSpec, df: pd.DataFrame, folder: Path) -> list[Path]:
    """plots/pareto.png and one PNG per metric against each swept key."""
    from ..plots.labels import label as axis_label
    from ..plots.style import new_figure

    folder.mkdir(parents=True, exist_ok=True)
    ok = df[df.status == "finished"]
    sampled = ok[ok.marker.fillna("") == ""]
    marks = ok[ok.marker.fillna("") != ""]
    front = sampled[sampled.pareto]
    paths = []

    def save(fig, name: str) -> None:
        path = folder / name
        atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
        paths.append(path)

    fig = new_figure(12, 5)
    axes = fig.subplots(1, 2)
    for ax, col in zip(axes, ("err_max_m", "jerk_rms_mps3")):
        ax.scatter(sampled.savings_min_pct, sampled[col], s=6, c="0.75", label="candidates")
        ax.scatter(front.savings_min_pct, front[col], s=14, c="tab:blue", label="Pareto front")
        groups: dict[tuple, list[str]] = {}  # markers on one point: one star, both names
        for _, r in marks.iterrows():
            groups.setdefault((r.savings_min_pct, r[col]), []).append(str(r["id"]))
        for k, ((x, y), names) in enumerate(groups.items()):
            name = " = ".join(names)
            ax.scatter([x], [y], s=60, marker="*", zorder=5, c=f"C{(k + 1) % 10}", label=name)
            ax.annotate(name, (x, y), fontsize=8, xytext=(4, 4), textcoords="offset points")
        ax.set_xlabel(axis_label("savings_min_pct"))
        ax.set_ylabel(axis_label(col))
        vals = ok[col].to_numpy(dtype=float)
        if (vals[np.isfinite(vals)] > 0).any():
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3, which="both")
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(f"{spec.name}: {len(sampled)} candidates, {len(front)} on the front "
                 "(savings, error, jerk)")
    save(fig, "pareto.png")

    for metric in PLOTTED:
        if metric not in ok:
            continue
        keys = spec.key_names
        ncol = min(len(keys), 3)
        nrow = math.ceil(len(keys) / ncol)
        fig = new_figure(4.2 * ncol, 3.2 * nrow)
        axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
        for ax, key in zip(axes, keys):
            x = sampled[key]
            numeric = pd.api.types.is_numeric_dtype(x)
            xs = x if numeric else x.astype(str)
            ax.scatter(xs, sampled[metric], s=5, c="0.6")
            ax.scatter(xs[sampled.pareto], sampled[metric][sampled.pareto], s=10, c="tab:blue")
            for k, (_, r) in enumerate(marks.iterrows()):  # a marker: its level, dashed
                if not pd.isna(r[metric]):
                    ax.axhline(r[metric], ls="--", lw=0.8, c=f"C{(k + 1) % 10}", label=r["id"])
            if any(k.key == key and k.log for k in spec.keys):
                ax.set_xscale("log")
            ax.set_xlabel(axis_label(key))
            ax.set_ylabel(axis_label(metric))
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=7, loc="best")
        for ax in axes[len(keys):]:
            ax.set_visible(False)
        doc = COLUMNS_DOC.get(metric)
        fig.suptitle(f"{axis_label(metric)}: {doc}" if doc else axis_label(metric), fontsize=9)
        save(fig, f"{metric}.png")
    return paths


def write_outputs(spec: ExploreSpec, out: Path, rows: list[dict], res, plots: bool = True
                  ) -> list[str]:
    """candidates.csv, pareto.csv, plots/*.png and report.md into ``out``; the files
    written."""
    df = table(spec, rows)
    written = []
    write_csv(out / "candidates.csv", df)
    written.append("candidates.csv")
    front = df[df.pareto].sort_values("savings_min_pct", ascending=False)
    write_csv(out / "pareto.csv", front)
    written.append("pareto.csv")
    if plots and (df.status == "finished").any():
        for p in plot_front(spec, df, out / "plots"):
            written.append(str(p.relative_to(out)))
    text = report_markdown(spec, df, res)
    atomic_write(out / "report.md", lambda f: f.write(text))
    written.append("report.md")
    return written


#: The measures of the sensitivity table.
SENSITIVITY = ("savings_min_pct", "err_max_m", "jerk_rms_mps3", "err_rms_settled_m",
               "peak_lat_speed_mps", "peak_heading_deg", "min_speed_x_mps", "max_speed_x_mps",
               "min_gap_m", "settle_y_s")


def sensitivity(spec: ExploreSpec, sampled: pd.DataFrame) -> str | None:
    """The Markdown table of Spearman rank correlations, swept numeric key by measure."""
    keys = [k for k in spec.key_names if k in sampled
            and pd.api.types.is_numeric_dtype(sampled[k]) and sampled[k].nunique() > 1]
    cols = [c for c in SENSITIVITY if c in sampled]
    if not keys or not cols or len(sampled) < 3:
        return None
    ranks = sampled[keys + cols].rank()
    corr = ranks.corr().loc[keys, cols]
    lines = ["| key | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
    for k in keys:
        lines.append(f"| `{k}` | " + " | ".join(
            "-" if pd.isna(corr.loc[k, c]) else f"{corr.loc[k, c]:+.2f}" for c in cols) + " |")
    return "\n".join(lines)


def report_markdown(spec: ExploreSpec, df: pd.DataFrame, res) -> str:
    """report.md: what was explored, how long it took, the markers, the front, the best."""
    ok = df[df.status == "finished"]
    sampled = ok[ok.marker.fillna("") == ""]
    marks = df[df.marker.fillna("") != ""]
    n = int((df.marker.fillna("") == "").sum())
    rate = res.ran / res.run_time_s if res.run_time_s > 0 else math.nan
    show = (["id", *spec.key_names, "savings_min_pct"]
            + (["rate_margin_pct"] if spec.reference else [])
            + ["err_max_m", "jerk_rms_mps3", "err_rms_settled_m", "switches_per_s",
               "barrier_steps", "min_gap_m", "peak_lat_speed_mps"]
            + (["meets_targets"] if spec.targets else []))
    lines = [f"# Explore: {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [
        f"- scenario: `{spec.scenario.name}`, fixed overrides: "
        + (", ".join(f"`{o}`" for o in spec.overrides) or "none"),
        f"- design: {spec.method}, {n} candidates (seed {spec.seed}), keys: "
        + ", ".join(f"`{k}`" for k in spec.key_names),
        f"- after settling: t >= {spec.settle_s:g} s",
        f"- this run: {res.ran} run, {res.skipped} already done, {res.same} the same "
        f"scenario as another, {res.failed} failed; "
        f"{res.run_time_s:.1f} s of batches ({_fmt(rate)} candidates/s), "
        f"{res.wall_time_s:.1f} s in all",
        f"- the front: non-dominated on " + ", ".join(f"{c} ({s})" for c, s in OBJECTIVES)
        + f": {int(df.pareto.sum())} candidates",
        "",
        "## Markers (the scenario as given, and each preset on it)",
        "",
        _md(marks, [c for c in show if c not in spec.key_names]),
        "",
        "## The front (by savings)",
        "",
        _md(sampled[sampled.pareto].sort_values("savings_min_pct", ascending=False).head(40),
            show),
        "",
    ]
    if spec.targets:
        meet = sampled[sampled.meets_targets]
        lines += ["## Candidates meeting the targets", "",
                  "Targets: " + ", ".join(
                      f"{c}" + (f" >= {lo:g}" if lo is not None else "")
                      + (f" <= {hi:g}" if hi is not None else "") for c, lo, hi in spec.targets)
                  + f": {len(meet)} of {len(sampled)}.", ""]
        if len(meet):
            lines += [_md(meet.sort_values("jerk_rms_mps3").head(20), show), ""]
    sens = sensitivity(spec, sampled)
    if sens is not None:
        lines += ["## Which key moves which measure", "",
                  "Spearman rank correlation of each swept key with each measure over the "
                  "finished candidates (+1: the measure rises with the key; about 0: no "
                  "monotone effect; random and Latin-hypercube designs draw the keys "
                  "independently, so each column is that key's own effect).", "",
                  sens, ""]
    lines += ["## The columns", ""]
    lines += [f"- `{k}`: {v}" for k, v in COLUMNS_DOC.items()]
    lines += ["- `rate_pct_<id>_<axis>`, `rate_10ms_pct_<id>_<axis>`: each vehicle's Rate "
              "against the run's own control samples and against 10 ms samples [%]",
              "- `err_<t>_max_m`: the largest position error norm at time t [m]", ""]
    return "\n".join(lines)
