"""Figures of one run, after the paper's Section V, read back from its output folder.

    sumo-formation plot RUN_DIR [--out DIR] [--comparison DIR] [--animate]

:func:`plot_run` reads ``vehicles.csv``, ``triggers.csv``, ``events.csv`` and
``summary.json`` and writes into ``RUN_DIR/figures/`` (or ``--out``):

=====================  ==================================================================
``tracking.png``       x, y against the reference and the errors (the paper's Fig. 4)
``velocities.png``     vx, vy and the leader's velocity (Fig. 5)
``inputs.png``         law w before the trigger, applied input a, +-q* (Fig. 6)
``trigger_table.md``   trigger counts and savings as the paper's Table II (also ``.csv``)
``trigger_intervals.png``  inter-event intervals per vehicle and axis (Fig. 7)
``distances.png``      pairwise centre distance and footprint gap (Fig. 8)
``snapshots.png``      the formation from above at six times (cf. Fig. 3)
``formation.gif``      top-down animation, only with ``animation=True`` (cf. Fig. 3)
=====================  ==================================================================

Figure numbers are those of the paper's LaTeX source, counted in caption order.

Reading the plotted data back
-----------------------------
Every figure function takes DataFrames as read from the CSV files and returns a
:class:`matplotlib.figure.Figure` (object-oriented API with the Agg canvas: no display, no
``pyplot`` state, never ``show()``). Each plotted series is one ``Line2D`` holding the
exact arrays it was given, ``fig.axes[i].lines[j].get_xdata() / get_ydata()``, with the
label ``"<who> <quantity>"``:

- ``"AV1 x_m"``, ``"AV1 ref_x_m"``, ``"AV1 a_y_mps2"``...: the ``vehicles.csv`` column of
  that name against ``time_s``, for that vehicle;
- ``"AV1 interval_x_s"``: intervals between consecutive ``events.csv`` triggers of AV1 on
  axis x, against the time of the later trigger;
- ``"AV1-AV2 centre_distance_m"``, ``"AV1-AV2 footprint_gap_m"``: against ``time_s``;
- ``"leader vx_mps"``, ``"leader vy_mps"``: the leader's velocity from
  ``summary.json`` ``scenario.leader``;
- guides: ``"+q*"``, ``"-q*"`` (at +-``scenario.plant.saturation_mps2``),
  ``"safe_distance_m"``.

:func:`plotted_lines` lists them. Legends are drawn from proxy artists, so ``ax.lines``
holds only the data and the guides.

Only the first :data:`MAX_VEHICLES` vehicles are drawn by default (a fleet of copies can
hold hundreds); pass ``vehicles=`` to choose.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import pandas as pd

from .results import _UMASK, atomic_write

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from .results import RunResult

#: Vehicles drawn by default; more make the per-vehicle grids illegible.
MAX_VEHICLES = 8
#: Lane centres and lane lines of the paper's road, paper frame [m].
LANE_CENTRES_M = (5.0, 0.0, -5.0, -10.0)
LANE_LINES_M = (7.5, 2.5, -2.5, -7.5, -12.5)
AXIS_NAMES = {"x": "longitudinal", "y": "lateral"}
DPI = 100
TABLE_COLUMNS = ("No.", "Continuous-time Longitudinal", "Continuous-time Lateral",
                 "Event-triggered Longitudinal", "Event-triggered Lateral",
                 "Rate", "Rate (control steps)", "Rate*", "Rate* (control steps)")
FIGURES = ("tracking", "velocities", "inputs", "trigger_intervals", "distances", "snapshots")


# -- the run's files ----------------------------------------------------------------------

@dataclass(frozen=True)
class RunData:
    """The four output files of one run, as read (or as a :class:`RunResult` holds them).

    Attributes
    ----------
    vehicles, triggers, events : DataFrame
        ``vehicles.csv``, ``triggers.csv``, ``events.csv``.
    summary : dict
        ``summary.json``.
    """

    vehicles: pd.DataFrame
    triggers: pd.DataFrame
    events: pd.DataFrame
    summary: dict

    @classmethod
    def read(cls, run_dir: str | Path) -> "RunData":
        """Read a run folder."""
        d = Path(run_dir)
        missing = [n for n in ("vehicles.csv", "triggers.csv", "events.csv", "summary.json")
                   if not (d / n).is_file()]
        if missing:
            raise FileNotFoundError(f"{d}: not a run folder (missing {', '.join(missing)})")
        return cls(pd.read_csv(d / "vehicles.csv"), pd.read_csv(d / "triggers.csv"),
                   pd.read_csv(d / "events.csv"),
                   json.loads((d / "summary.json").read_text(encoding="utf-8")))

    @classmethod
    def from_result(cls, result: "RunResult") -> "RunData":
        """The same tables from a run in memory, without writing it."""
        return cls(result.to_frame(), result.trigger_table(), result.events(), result.summary())

    @property
    def ids(self) -> list[str]:
        """Vehicle ids in ``vehicles.csv`` order."""
        return list(pd.unique(self.vehicles.vehicle))

    @property
    def scenario(self) -> dict:
        return self.summary["scenario"]

    @property
    def q_star(self) -> float:
        """Input saturation bound q* [m/s^2]."""
        return float(self.scenario["plant"]["saturation_mps2"])

    @property
    def footprint(self) -> tuple[float, float]:
        """Vehicle length and width [m]."""
        length, width = self.scenario["metrics"]["footprint_m"]
        return float(length), float(width)


def _data(run: "str | Path | RunData") -> RunData:
    return run if isinstance(run, RunData) else RunData.read(run)


def _select(ids: Sequence[str], vehicles: Sequence[str] | None) -> list[str]:
    if vehicles is None:
        return list(ids)[:MAX_VEHICLES]
    unknown = [v for v in vehicles if v not in ids]
    if unknown:
        raise ValueError(f"unknown vehicle(s) {', '.join(map(str, unknown))}; "
                         f"the run has {', '.join(ids)}")
    return list(vehicles)


def _per_vehicle(vehicles: pd.DataFrame) -> dict[str, pd.DataFrame]:
    return {vid: g for vid, g in vehicles.groupby("vehicle", sort=False)}


# -- matplotlib, lazily -------------------------------------------------------------------

def _figure(width_in: float, height_in: float, dpi: int = DPI) -> "Figure":
    """A Figure on the Agg canvas: renders without a display and touches no pyplot state."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _colours(ids: Sequence[str]) -> dict[str, Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(ids) <= 10 else "tab20"]
    return {vid: cmap(k % cmap.N) for k, vid in enumerate(ids)}


def _legend(fig: "Figure", entries) -> None:
    """One legend below the panels, from proxy artists (not added to any axes):
    ``entries`` ``(label, Line2D style)``."""
    from matplotlib.lines import Line2D

    fig.legend([Line2D([], [], **style) for _, style in entries], [lab for lab, _ in entries],
               loc="outside lower center", ncols=len(entries), frameon=False, fontsize=8.5)


def _widths(n: int, widest: float = 2.6, narrowest: float = 1.0) -> np.ndarray:
    """Line widths decreasing with the series' order, so that coinciding series (AV2 and
    AV4 after the switch, symmetric pairs) stay visible under one another [pt]."""
    return np.linspace(widest, narrowest, n) if n > 1 else np.full(n, narrowest)


def plotted_lines(fig: "Figure") -> list[tuple[int, str, np.ndarray, np.ndarray]]:
    """``(axes index, label, x, y)`` of every labelled line of a figure, as plotted."""
    out = []
    for i, ax in enumerate(fig.axes):
        for line in ax.lines:
            label = line.get_label()
            if not label.startswith("_"):
                out.append((i, label, np.asarray(line.get_xdata()), np.asarray(line.get_ydata())))
    return out


def _mark_phases(ax, summary: dict | None) -> None:
    """Faint vertical lines at the formation switches and leader segment starts within
    the simulated time."""
    if not summary:
        return
    sc = summary["scenario"]
    end = float(summary.get("simulated_time_s", sc["duration_s"]))
    ts = {float(f["t_s"]) for f in sc["formation"]} | {float(s["t_start_s"]) for s in sc["leader"]}
    for t in sorted(t for t in ts if 0.0 < t <= end):
        ax.axvline(t, color="0.75", lw=0.8, ls=":", zorder=0)


# -- figures ------------------------------------------------------------------------------

def tracking_figure(vehicles: pd.DataFrame, summary: dict | None = None,
                    ids: Sequence[str] | None = None) -> "Figure":
    """The paper's Fig. 4: longitudinal and lateral tracking.

    Panels (row-major): x_m and ref_x_m, y_m and ref_y_m, err_x_m, err_y_m, against time_s;
    solid the vehicle, dashed its reference (leader plus formation offset).
    """
    by = _per_vehicle(vehicles)
    ids = _select(list(by), ids)
    col = _colours(ids)
    lw = dict(zip(ids, _widths(len(ids))))
    fig = _figure(12, 7.8)
    axs = fig.subplots(2, 2, sharex=True)
    panels = ((axs[0, 0], ("x_m", "ref_x_m"), "x [m]", "longitudinal position"),
              (axs[0, 1], ("y_m", "ref_y_m"), "y [m]", "lateral position"),
              (axs[1, 0], ("err_x_m",), "x - ref [m]", "longitudinal tracking error"),
              (axs[1, 1], ("err_y_m",), "y - ref [m]", "lateral tracking error"))
    for ax, cols, ylabel, title in panels:
        for vid in ids:
            g = by[vid]
            for c in cols:
                ref = c.startswith("ref_")
                ax.plot(g.time_s.to_numpy(), g[c].to_numpy(), color=col[vid],
                        lw=0.9 if ref else lw[vid], ls="--" if ref else "-",
                        zorder=3 if ref else 2, label=f"{vid} {c}")
        _mark_phases(ax, summary)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axs[0, 1].set_yticks(LANE_CENTRES_M)
    for ax in axs[1]:
        ax.set_xlabel("time [s]")
        ax.axhline(0.0, color="0.4", lw=0.6, zorder=0)
    entries = [(vid, {"color": col[vid], "lw": lw[vid]}) for vid in ids]
    _legend(fig, entries + [("reference (leader + formation offset)",
                             {"color": "0.3", "lw": 0.9, "ls": "--"})])
    fig.suptitle("Tracking of the formation reference (paper Fig. 4); "
                 "dotted: leader segment and formation switches", fontsize=11)
    return fig


def _leader_velocity(summary: dict, t: np.ndarray) -> np.ndarray:
    """The leader's velocity from its polynomial segments, shape (len(t), 2) [m/s]."""
    segs = sorted(summary["scenario"]["leader"], key=lambda s: s["t_start_s"])
    starts = np.array([s["t_start_s"] for s in segs])
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(segs) - 1)
    P = np.polynomial.polynomial
    out = np.zeros((t.size, 2))
    for k, seg in enumerate(segs):
        sel = which == k
        for j, key in enumerate(("x_m", "y_m")):
            out[sel, j] = P.polyval(t[sel], P.polyder(np.asarray(seg[key], dtype=float)))
    return out


def velocities_figure(vehicles: pd.DataFrame, summary: dict | None = None,
                      ids: Sequence[str] | None = None) -> "Figure":
    """The paper's Fig. 5: longitudinal and lateral velocities (vx_mps, vy_mps), with the
    leader's velocity (black, dashed) when ``summary`` is given."""
    by = _per_vehicle(vehicles)
    ids = _select(list(by), ids)
    col = _colours(ids)
    lw = dict(zip(ids, _widths(len(ids))))
    fig = _figure(12, 4.6)
    axs = fig.subplots(1, 2, sharex=True)
    t = np.unique(vehicles.time_s.to_numpy())
    lead = _leader_velocity(summary, t) if summary else None
    for j, (ax, c) in enumerate(zip(axs, ("vx_mps", "vy_mps"))):
        for vid in ids:
            ax.plot(by[vid].time_s.to_numpy(), by[vid][c].to_numpy(), color=col[vid],
                    lw=lw[vid], label=f"{vid} {c}")
        if lead is not None:
            ax.plot(t, lead[:, j], color="k", lw=1.0, ls="--", label=f"leader {c}")
        _mark_phases(ax, summary)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"{'vx' if j == 0 else 'vy'} [m/s]")
        ax.set_title(f"{AXIS_NAMES['xy'[j]]} velocity", fontsize=10)
        ax.grid(alpha=0.3)
    entries = [(vid, {"color": col[vid], "lw": lw[vid]}) for vid in ids]
    if lead is not None:
        entries.append(("leader (from the scenario's polynomials)",
                        {"color": "k", "lw": 1.0, "ls": "--"}))
    _legend(fig, entries)
    fig.suptitle("Velocities (paper Fig. 5)", fontsize=11)
    return fig


def inputs_figure(vehicles: pd.DataFrame, q_star: float, summary: dict | None = None,
                  ids: Sequence[str] | None = None, ylim_factor: float = 3.0) -> "Figure":
    """The paper's Fig. 6: per vehicle (rows) and axis (columns) the law w before the
    trigger (``w_*_mps2``, thin) and the applied input (``a_*_mps2``: held, delayed and
    saturated; drawn as steps) with the bounds +-q* [m/s^2].

    The y range is clipped at +-``ylim_factor`` q* so that the applied input stays
    readable; the law's peak over the recorded samples (the Line2D keeps every value) is
    printed in the panel (``summary.json`` ``max_abs_law_mps2`` is over every control
    step, so it can be higher).
    """
    by = _per_vehicle(vehicles)
    ids = _select(list(by), ids)
    col = _colours(ids)
    n = len(ids)
    fig = _figure(12, 1.0 + 1.9 * n)
    axs = np.atleast_2d(fig.subplots(n, 2, sharex=True, sharey=True))
    lim = ylim_factor * q_star
    for i, vid in enumerate(ids):
        g = by[vid]
        t = g.time_s.to_numpy()
        for j, ax_name in enumerate("xy"):
            ax = axs[i, j]
            w = g[f"w_{ax_name}_mps2"].to_numpy()
            ax.plot(t, w, color="0.55", lw=0.7, label=f"{vid} w_{ax_name}_mps2")
            ax.plot(t, g[f"a_{ax_name}_mps2"].to_numpy(), color=col[vid], lw=1.2,
                    drawstyle="steps-post", label=f"{vid} a_{ax_name}_mps2")
            ax.axhline(q_star, color="tab:red", lw=0.9, ls="--", label="+q*")
            ax.axhline(-q_star, color="tab:red", lw=0.9, ls="--", label="-q*")
            peak = np.nanmax(np.abs(w)) if w.size else math.nan
            ax.text(0.99, 0.95, f"max |w| {peak:#.3g}", transform=ax.transAxes, ha="right",
                    va="top", fontsize=7.5, color="0.3",
                    bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 1})
            _mark_phases(ax, summary)
            ax.set_ylim(-lim, lim)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{vid}\n[m/s$^2$]")
            if i == 0:
                ax.set_title(f"{AXIS_NAMES[ax_name]} input", fontsize=10)
        if i == n - 1:
            for ax in axs[i]:
                ax.set_xlabel("time [s]")
    _legend(fig, [("law w of eq. (5), before the trigger", {"color": "0.55", "lw": 0.7}),
                  ("applied input a (held by the trigger, delayed by tau, saturated)",
                   {"color": "k", "lw": 1.2}),
                  (f"$\\pm q^*$ = $\\pm${q_star:g} m/s$^2$",
                   {"color": "tab:red", "lw": 0.9, "ls": "--"})])
    fig.suptitle(f"Control inputs with saturation (paper Fig. 6); y clipped at "
                 f"$\\pm${lim:g} m/s$^2$", fontsize=11)
    return fig


def trigger_intervals(events: pd.DataFrame, vehicle: str, axis: str
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Times of a vehicle's triggers on one axis after the first, and the interval from the
    previous trigger of the same vehicle and axis [s]."""
    t = np.sort(events.time_s[(events.vehicle == vehicle) & (events.axis == axis)].to_numpy())
    return t[1:], np.diff(t)


def trigger_intervals_figure(events: pd.DataFrame, ids: Sequence[str] | None = None,
                             summary: dict | None = None, log: bool = True) -> "Figure":
    """The paper's Fig. 7: update intervals of the control laws, per vehicle (rows) and
    axis (columns): a stem at each trigger time (after the first), as high as the time
    since the previous trigger of the same vehicle and axis. Log y axis by default.

    ``ids`` default: the vehicles of ``events`` (pass the run's ids to keep a vehicle
    that never triggered)."""
    ids = list(ids) if ids is not None else _select(list(pd.unique(events.vehicle)), None)
    col = _colours(ids)
    n = len(ids)
    fig = _figure(12, 1.0 + 1.8 * n)
    axs = np.atleast_2d(fig.subplots(n, 2, sharex=True, sharey=True))
    series = {(vid, axn): trigger_intervals(events, vid, axn) for vid in ids for axn in "xy"}
    pos = np.concatenate([dt[dt > 0] for _, dt in series.values()] + [np.zeros(0)])
    # a decade below the shortest interval, so that no marker sits on the axis
    floor = 10.0 ** math.floor(math.log10(pos.min() / 1.5)) if log and pos.size else 0.0
    for i, vid in enumerate(ids):
        for j, axn in enumerate("xy"):
            ax = axs[i, j]
            t, dt = series[vid, axn]
            ax.vlines(t, floor, dt, color=col[vid], lw=0.6, alpha=0.7)
            ax.plot(t, dt, ls="none", marker="o", ms=2.2, color=col[vid],
                    label=f"{vid} interval_{axn}_s")
            _mark_phases(ax, summary)
            if log and pos.size:
                ax.set_yscale("log")
            ax.grid(alpha=0.3, which="major")
            k = int(((events.vehicle == vid) & (events.axis == axn)).sum())
            mean = f", mean {dt.mean():.3f} s" if dt.size else ""
            ax.set_title(f"{vid} {AXIS_NAMES[axn]}: {k} triggers{mean}", fontsize=9)
            if j == 0:
                ax.set_ylabel("interval [s]")
        if i == n - 1:
            for ax in axs[i]:
                ax.set_xlabel("time of trigger [s]")
    if floor > 0:
        axs[0, 0].set_ylim(bottom=floor)
    fig.suptitle("Update intervals of the control laws (paper Fig. 7): time since the "
                 "previous trigger of the same vehicle and axis", fontsize=11)
    return fig


def footprint_gap(dx: np.ndarray, dy: np.ndarray, footprint: tuple[float, float]) -> np.ndarray:
    """Gap between two road-aligned footprints [m] (< 0: overlap, minus the penetration),
    as :func:`sumo_formation.results.min_footprint_gap` defines it, for centre offsets
    ``dx``, ``dy`` [m]."""
    gx = np.abs(dx) - footprint[0]
    gy = np.abs(dy) - footprint[1]
    return np.where((gx > 0) & (gy > 0), np.hypot(gx, gy), np.maximum(gx, gy))


def _pair_distances(ga: pd.DataFrame, gb: pd.DataFrame, footprint: tuple[float, float]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """time_s, centre distance and footprint gap of two vehicles' rows [s, m, m]."""
    a, b = ga.vehicle.iloc[0], gb.vehicle.iloc[0]
    t = ga.time_s.to_numpy()
    if not np.array_equal(t, gb.time_s.to_numpy()):
        raise ValueError(f"{a} and {b} are not recorded at the same times")
    dx = ga.x_m.to_numpy() - gb.x_m.to_numpy()
    dy = ga.y_m.to_numpy() - gb.y_m.to_numpy()
    return t, np.hypot(dx, dy), footprint_gap(dx, dy, footprint)


def distances_figure(vehicles: pd.DataFrame, footprint: tuple[float, float],
                     safe_distance_m: float = 0.0, summary: dict | None = None,
                     ids: Sequence[str] | None = None) -> "Figure":
    """The paper's Fig. 8: for every pair of vehicles the centre distance (left) and the
    gap between their ``footprint`` rectangles (right, the quantity of
    ``summary.json`` ``metrics.min_footprint_gap_m``), with the safe distance
    ``safe_distance_m`` on the gap (default 0: touching footprints)."""
    by = _per_vehicle(vehicles)
    ids = _select(list(by), ids)
    pairs = list(combinations(ids, 2))
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(pairs) <= 10 else "tab20"]
    fig = _figure(12, 4.8)
    axs = fig.subplots(1, 2, sharex=True)
    lw = _widths(len(pairs))
    entries = []
    lowest = (math.inf, None, None)
    for k, (a, b) in enumerate(pairs):
        t, dist, gap = _pair_distances(by[a], by[b], footprint)
        c = cmap(k % cmap.N)
        axs[0].plot(t, dist, color=c, lw=lw[k], label=f"{a}-{b} centre_distance_m")
        axs[1].plot(t, gap, color=c, lw=lw[k], label=f"{a}-{b} footprint_gap_m")
        entries.append((f"{a}-{b}", {"color": c, "lw": lw[k]}))
        if gap.size and np.nanmin(gap) < lowest[0]:
            m = int(np.nanargmin(gap))
            lowest = (float(gap[m]), f"{a}-{b}", float(t[m]))
    axs[1].axhline(safe_distance_m, color="tab:red", lw=1.0, ls="--", label="safe_distance_m")
    if lowest[1] is not None:
        axs[1].plot([lowest[2]], [lowest[0]], marker="v", color="tab:red", ms=6, ls="none")
        axs[1].annotate(f"min {lowest[0]:.2f} m\n{lowest[1]}, {lowest[2]:g} s",
                        (lowest[2], lowest[0]), xytext=(0.3, 0.06), textcoords="axes fraction",
                        fontsize=8, color="tab:red", va="bottom",
                        arrowprops={"arrowstyle": "-", "color": "tab:red", "lw": 0.6},
                        bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1})
    for ax, title, ylab in ((axs[0], "centre distance", "distance [m]"),
                            (axs[1], f"footprint gap ({footprint[0]:g} m x {footprint[1]:g} m, "
                                     "road-aligned; < 0: overlap)", "gap [m]")):
        _mark_phases(ax, summary)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylab)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axs[1].set_ylim(bottom=min(safe_distance_m, lowest[0] if lowest[1] else 0.0) - 1.0)
    _legend(fig, entries + [(f"safe distance (gap {safe_distance_m:g} m)",
                             {"color": "tab:red", "lw": 1.0, "ls": "--"})])
    fig.suptitle("Inter-vehicle distances (paper Fig. 8)", fontsize=11)
    return fig


# -- the trigger table --------------------------------------------------------------------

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
    tr = _data(run_dir).triggers.set_index(["vehicle", "axis"])
    comp = (_data(comparison_dir).triggers.set_index(["vehicle", "axis"])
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
    atomic_write(csv, lambda f: table.to_csv(f, index=False))
    return [md, csv]


# -- writing ------------------------------------------------------------------------------

def _save_binary(path: Path, write) -> None:
    """Write through a temporary file in the same folder and rename it into place, as
    :func:`sumo_formation.results.atomic_write` does for text."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_figure(fig: "Figure", path: str | Path, dpi: int = DPI) -> Path:
    """Write a PNG with a 256-colour palette: less than half the size of full colour for
    these line plots (the dense trigger chatter of inputs.png is 225 kB otherwise, 88 kB
    so), with no visible difference."""
    import io

    from PIL import Image

    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    buf.seek(0)
    with Image.open(buf) as im:
        pal = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                         dither=Image.Dither.NONE)
    _save_binary(path, lambda tmp: pal.save(tmp, format="PNG", optimize=True))
    return path


def figures(run: "str | Path | RunData", vehicles: Sequence[str] | None = None,
            safe_distance_m: float = 0.0) -> dict[str, "Figure"]:
    """The figures of a run, by name (:data:`FIGURES`), without writing them."""
    d = _data(run)
    ids = _select(d.ids, vehicles)
    s = d.summary
    return {
        "tracking": tracking_figure(d.vehicles, s, ids),
        "velocities": velocities_figure(d.vehicles, s, ids),
        "inputs": inputs_figure(d.vehicles, d.q_star, s, ids),
        "trigger_intervals": trigger_intervals_figure(d.events, ids, s),
        "distances": distances_figure(d.vehicles, d.footprint, safe_distance_m, s, ids),
        "snapshots": snapshots_figure(d.vehicles, d.footprint, ids=ids),
    }


def plot_run(run_dir: str | Path, out_dir: str | Path | None = None, *,
             comparison_dir: str | Path | None = None, animation: bool = False,
             vehicles: Sequence[str] | None = None, safe_distance_m: float = 0.0,
             dpi: int = DPI) -> list[Path]:
    """Write the run's figures (PNG), the trigger table (Markdown and CSV) and, with
    ``animation``, ``formation.gif`` into ``out_dir`` (default ``run_dir/figures``).

    Returns the written paths.
    """
    d = RunData.read(run_dir)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written = [save_figure(fig, out / f"{name}.png", dpi)
               for name, fig in figures(d, vehicles, safe_distance_m).items()]
    written += write_trigger_table(trigger_table(d, comparison_dir), out)
    if animation:
        animate(d, out / "formation.gif")
        written.append(out / "formation.gif")
    return written


# -- top-down views: snapshots and animation ---------------------------------------------

def frame_times(duration_s: float, every_s: float) -> np.ndarray:
    """Times of the animation's frames: 0, every_s, ... up to ``duration_s``, i.e.
    ``floor(duration_s / every_s) + 1`` frames (501 for 50 s at 0.1 s) [s]."""
    n = int(math.floor(duration_s / every_s + 1e-9)) + 1
    return np.arange(n) * every_s


def _boxes(x: np.ndarray, y: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corners of road-aligned rectangles centred on (x, y), shape (n, 4, 2) [m]."""
    hx, hy = length / 2, width / 2
    cx = np.array([-hx, hx, hx, -hx])
    cy = np.array([-hy, -hy, hy, hy])
    return np.stack([x[:, None] + cx, y[:, None] + cy], axis=-1)


def _tracks(vehicles: pd.DataFrame, ids: Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sample times and x_m, y_m, ref_x_m, ref_y_m as (time, vehicle) arrays [s, m]
    (``vehicles.csv`` has one row per vehicle at every sample)."""
    v = vehicles[vehicles.vehicle.isin(ids)]
    order = {vid: k for k, vid in enumerate(ids)}
    v = v.assign(_k=v.vehicle.map(order)).sort_values(["time_s", "_k"], kind="stable")
    times = np.unique(v.time_s.to_numpy())
    return times, {c: v[c].to_numpy().reshape(times.size, len(ids))
                   for c in ("x_m", "y_m", "ref_x_m", "ref_y_m")}


def _nearest(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the sample nearest to each of ``t`` (sorted ``times``)."""
    idx = np.clip(np.searchsorted(times, t), 0, times.size - 1)
    prev = np.clip(idx - 1, 0, times.size - 1)
    return np.where(np.abs(times[prev] - t) <= np.abs(times[idx] - t), prev, idx)


def _auto_window(x: np.ndarray) -> float:
    """View width: the formation's largest x spread plus 25 m, at least 50 m [m]."""
    return max(float(np.nanmax(np.nanmax(x, axis=1) - np.nanmin(x, axis=1))) + 25.0, 50.0)


class _RoadView:
    """The paper's four-lane road on one Axes, with the formation's vehicles (filled,
    ``gid`` "vehicles"), their reference slots (dashed outlines, "references") and
    background vehicles (grey, "background") as PolyCollections updated in place."""

    def __init__(self, ax, ids: Sequence[str], x_range: tuple[float, float], window_m: float,
                 footprint: tuple[float, float], bg_footprint: tuple[float, float],
                 fontsize: float = 7):
        from matplotlib.collections import LineCollection, PolyCollection

        self.ax, self.window_m = ax, window_m
        self.footprint, self.bg_footprint = footprint, bg_footprint
        col = _colours(ids)
        top, bottom = max(LANE_LINES_M), min(LANE_LINES_M)
        x_lo, x_hi = x_range[0] - window_m, x_range[1] + window_m
        ax.set_facecolor("#5a8f3c")  # verge
        ax.axhspan(bottom, top, color="0.35", zorder=0)
        ax.hlines([top, bottom], x_lo, x_hi, color="white", lw=1.5, zorder=1)
        # dashed lane lines in data space (3 m every 12 m), so that they scroll with the view
        marks = np.arange(math.floor(x_lo / 12) * 12, x_hi, 12.0)
        ax.add_collection(LineCollection(
            [((m, yl), (m + 3.0, yl)) for yl in LANE_LINES_M[1:-1] for m in marks],
            colors="white", linewidths=1.2, zorder=1))
        faces = [col[i] for i in ids]
        self.refs = PolyCollection([], closed=True, facecolors="none", linewidths=1.0,
                                   linestyles="--", edgecolors=faces, zorder=2, gid="references")
        self.bg = PolyCollection([], closed=True, facecolors="0.75", edgecolors="0.2",
                                 linewidths=0.5, zorder=3, gid="background")
        self.avs = PolyCollection([], closed=True, facecolors=faces, edgecolors="k",
                                  linewidths=0.6, zorder=4, gid="vehicles")
        for pc in (self.refs, self.bg, self.avs):
            ax.add_collection(pc)
        self.labels = [ax.text(0, 0, vid, fontsize=fontsize, ha="center", va="bottom",
                               color="white", zorder=5)
                       for vid in ids] if len(ids) <= MAX_VEHICLES else []
        ax.set_ylim(bottom - 2.0, top + 2.0)
        ax.set_yticks(LANE_CENTRES_M)
        ax.tick_params(labelsize=fontsize)

    def show(self, x, y, rx, ry, bg: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        length, width = self.footprint
        centre = float(np.nanmean(x))
        self.ax.set_xlim(centre - self.window_m / 2, centre + self.window_m / 2)
        self.avs.set_verts(_boxes(x, y, length, width))
        self.refs.set_verts(_boxes(rx, ry, length, width))
        self.bg.set_verts(_boxes(bg[0], bg[1], *self.bg_footprint) if bg is not None else [])
        for lab, xi, yi in zip(self.labels, x, y):
            lab.set_position((xi, yi + width / 2 + 0.2))


def _road_height_m() -> float:
    return max(LANE_LINES_M) - min(LANE_LINES_M) + 4.0


def snapshots_figure(vehicles: pd.DataFrame, footprint: tuple[float, float],
                     times: Sequence[float] | None = None, ids: Sequence[str] | None = None,
                     window_m: float | None = None) -> "Figure":
    """Top-down views of the formation at a few times (two columns, in reading order),
    like the stills of the paper's Fig. 3 (its 3D video): vehicles filled, their
    reference slots dashed, each view centred on the formation's mean x.

    ``times`` default: six, evenly from 0 to the last sample (0, 10, ..., 50 s for the
    paper). Each view shows the sample nearest to its time.
    """
    ids = _select(list(pd.unique(vehicles.vehicle)), ids)
    t_all, tr = _tracks(vehicles, ids)
    if times is None:
        times = np.linspace(0.0, float(t_all[-1]), 6)
    idx = _nearest(t_all, np.asarray(times, dtype=float))
    window_m = window_m or _auto_window(tr["x_m"])
    cols = 2 if len(idx) > 1 else 1
    rows = -(-len(idx) // cols)
    ax_h = 5.6 * _road_height_m() / window_m  # 1 m = 1 m on ~5.6 in wide panels
    fig = _figure(6.0 * cols, rows * (ax_h + 0.55) + 0.4)
    axs = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axs[len(idx):]:
        ax.set_visible(False)
    rng = (float(np.nanmin(tr["x_m"])), float(np.nanmax(tr["x_m"])))
    for ax, k in zip(axs, idx):
        view = _RoadView(ax, ids, rng, window_m, footprint, footprint)
        view.show(tr["x_m"][k], tr["y_m"][k], tr["ref_x_m"][k], tr["ref_y_m"][k])
        ax.set_aspect("equal")
        ax.set_title(f"t = {t_all[k]:g} s", fontsize=9, loc="left", pad=2)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.set_xlabel("x [m]", fontsize=8, labelpad=1)
    fig.suptitle("The formation from above (cf. paper Fig. 3): filled vehicle, dashed "
                 "its reference slot", fontsize=10)
    return fig


def animate(run_dir: "str | Path | RunData", out_path: str | Path, fps: float = 10,
            every_s: float = 0.1, background: pd.DataFrame | None = None,
            window_m: float | None = None, dpi: int = 80,
            background_footprint: tuple[float, float] | None = None) -> int:
    """Top-down GIF of the formation on the paper's four-lane road (cf. the paper's Fig. 3).

    Each frame shows the recorded sample nearest to ``k * every_s``: the vehicles as
    filled footprint rectangles (``metrics.footprint_m``) in their figure colours, their
    reference slots as dashed outlines, ``background`` vehicles (columns time_s, vehicle,
    x_m, y_m, paper frame; e.g. SUMO traffic) in grey, each at its sample nearest in time
    (within ``every_s / 2``, else not drawn), and the time. The view follows the
    formation's mean x over ``window_m`` (default: the formation's largest x spread plus
    25 m, at least 50 m). Frames are rendered with Agg and written with Pillow, each
    quantized to 64 colours as it is drawn (Pillow's GIF writer; matplotlib's
    PillowWriter would hold every frame as full RGBA).

    Returns the number of frames, ``floor(T / every_s) + 1`` with T the last recorded
    time (:func:`frame_times`); every frame differs (the time label changes), so the
    GIF holds exactly that many.
    """
    from PIL import Image

    d = _data(run_dir)
    ids = _select(d.ids, None)
    times, tr = _tracks(d.vehicles, ids)
    step = float(np.min(np.diff(times))) if times.size > 1 else 1.0
    if every_s < step - 1e-9:
        raise ValueError(f"every_s = {every_s:g} s is finer than the recorded samples ({step:g} s)")
    idx = _nearest(times, frame_times(float(times[-1]), every_s))
    bg_groups: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    if background is not None and len(background):
        bg_groups = {float(t): (g.x_m.to_numpy(float), g.y_m.to_numpy(float))
                     for t, g in background.groupby("time_s")}
    bg_times = np.array(sorted(bg_groups))

    window_m = window_m or _auto_window(tr["x_m"])
    # margins in inches around an axes box with the road's aspect, 1 m = 1 m
    width_in, left, right, below, above = 8.0, 0.5, 0.1, 0.42, 0.28
    ax_h = (width_in - left - right) * _road_height_m() / window_m
    height_in = ax_h + below + above
    fig = _figure(width_in, height_in, dpi=dpi)
    fig.set_layout_engine(None)
    ax = fig.add_axes((left / width_in, below / height_in, (width_in - left - right) / width_in,
                       ax_h / height_in))
    view = _RoadView(ax, ids, (float(np.nanmin(tr["x_m"])), float(np.nanmax(tr["x_m"]))),
                     window_m, d.footprint, background_footprint or d.footprint)
    ax.set_xlabel("x [m]", fontsize=8, labelpad=1)
    ax.set_ylabel("y [m]", fontsize=8, labelpad=1)
    clock = ax.text(0.005, 1.03, "", transform=ax.transAxes, fontsize=9, ha="left", va="bottom")
    ax.text(0.995, 1.03, "filled: vehicle, dashed: reference slot", transform=ax.transAxes,
            fontsize=7, ha="right", va="bottom", color="0.3")
    # enough decimals that distinct samples print differently: no two frames are identical
    # (Pillow would merge them into one)
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))

    frames: list[Image.Image] = []
    for k in idx:
        bg = None
        if bg_times.size:
            j = int(_nearest(bg_times, np.array([times[k]]))[0])
            if abs(bg_times[j] - times[k]) <= every_s / 2 + 1e-9:
                bg = bg_groups[float(bg_times[j])]
        view.show(tr["x_m"][k], tr["y_m"][k], tr["ref_x_m"][k], tr["ref_y_m"][k], bg)
        clock.set_text(f"t = {times[k]:.{decimals}f} s")
        fig.canvas.draw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        frames.append(Image.fromarray(rgb).quantize(colors=64, method=Image.Quantize.FASTOCTREE,
                                                    dither=Image.Dither.NONE))
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    _save_binary(out, lambda tmp: frames[0].save(
        tmp, format="GIF", save_all=True, append_images=frames[1:],
        duration=int(round(1000.0 / fps)), loop=0))
    return len(frames)
