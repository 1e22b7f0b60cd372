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

A SUMO run (its folder has ``flow.csv``) adds, from ``flow.csv``, ``spacing.csv``,
``conflicts.csv``, ``collisions.csv``, ``supervisor.csv``, ``leader.csv`` and
``sumo/fcd.xml`` (parsed once, :func:`fcd_road`):

=====================  ==================================================================
``flow.png``           flow and speed at the detector stations over time
``spacetime.png``      space-time diagram of the traffic with the formation over it
``ttc.png``            distribution of the time to collision (SSM and footprint)
``supervisor.png``     nominal and governed leader, the supervisor's interventions
=====================  ==================================================================

and its snapshots and animation draw SUMO's traffic in grey, every vehicle with its
position at the front bumper (SUMO's reference point).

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
  ``"safe_distance_m"``, ``"ssm_ttc_s"``;
- SUMO runs: ``"station 1 flow_vph"`` (:func:`station_aggregates` against the interval
  middle), ``"AV1 x_m"`` in the space-time diagram (from ``fcd.xml``, equal to
  ``vehicles.csv`` within 0.1 mm), ``"footprint vs background ttc_s"`` (an ECDF,
  :func:`ttc_samples`), ``"leader lag_m"``.

:func:`plotted_lines` lists them. Legends are drawn from proxy artists, so ``ax.lines``
holds only the data and the guides.

Only the first :data:`MAX_VEHICLES` vehicles are drawn by default (a fleet of copies can
hold hundreds); pass ``vehicles=`` to choose.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import pandas as pd

from .fileio import atomic_save, atomic_write
from .results import footprint_gap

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
    run_dir : Path or None
        The folder it was read from (None for a run in memory); a SUMO run's other files
        (:class:`SumoData`) are read from there.
    """

    vehicles: pd.DataFrame
    triggers: pd.DataFrame
    events: pd.DataFrame
    summary: dict
    run_dir: Path | None = None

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
                   json.loads((d / "summary.json").read_text(encoding="utf-8")), d)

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

    @property
    def is_sumo(self) -> bool:
        """A run in SUMO (its scenario has a ``[road]``; ``summary.json`` has ``sumo``)."""
        return bool(self.scenario.get("road")) and "sumo" in self.summary

    @property
    def anchor(self) -> str:
        """Where a vehicle's position sits on its footprint: ``"front"`` (the front-bumper
        centre, SUMO's reference point, in a SUMO run) or ``"centre"`` (standalone)."""
        return "front" if self.is_sumo else "centre"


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
    atomic_save(path, lambda tmp: pal.save(tmp, format="PNG", optimize=True))
    return path


def figures(run: "str | Path | RunData", vehicles: Sequence[str] | None = None,
            safe_distance_m: float = 0.0, background: pd.DataFrame | None = None
            ) -> dict[str, "Figure"]:
    """The figures of a run, by name (:data:`FIGURES`), without writing them;
    ``background``: vehicles drawn in grey in the snapshots (a SUMO run's traffic)."""
    d = _data(run)
    ids = _select(d.ids, vehicles)
    s = d.summary
    return {
        "tracking": tracking_figure(d.vehicles, s, ids),
        "velocities": velocities_figure(d.vehicles, s, ids),
        "inputs": inputs_figure(d.vehicles, d.q_star, s, ids),
        "trigger_intervals": trigger_intervals_figure(d.events, ids, s),
        "distances": distances_figure(d.vehicles, d.footprint, safe_distance_m, s, ids),
        "snapshots": snapshots_figure(d.vehicles, d.footprint, ids=ids, anchor=d.anchor,
                                      background=background),
    }


def plot_run(run_dir: str | Path, out_dir: str | Path | None = None, *,
             comparison_dir: str | Path | None = None, animation: bool = False,
             vehicles: Sequence[str] | None = None, safe_distance_m: float = 0.0,
             dpi: int = DPI) -> list[Path]:
    """Write the run's figures (PNG), the trigger table (Markdown and CSV) and, with
    ``animation``, ``formation.gif`` into ``out_dir`` (default ``run_dir/figures``).

    A SUMO run (:func:`is_sumo_run`) adds ``flow.png``, ``spacetime.png``, ``ttc.png`` and,
    with the supervisor, ``supervisor.png`` (:func:`sumo_figures`); its animation draws
    SUMO's traffic in grey. ``sumo/fcd.xml`` is parsed once for both.

    Returns the written paths.
    """
    d = RunData.read(run_dir)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    fcd = background = None
    if d.is_sumo and is_sumo_run(run_dir):
        fcd = fcd_road(run_dir, d.summary, d.ids)
        background = fcd[~fcd.formation]
    written = [save_figure(fig, out / f"{name}.png", dpi)
               for name, fig in figures(d, vehicles, safe_distance_m, background).items()]
    written += write_trigger_table(trigger_table(d, comparison_dir), out)
    if fcd is not None:
        written += [save_figure(fig, out / f"{name}.png", dpi)
                    for name, fig in sumo_figures(d, vehicles, fcd).items()]
    if animation:
        animate(d, out / "formation.gif", background=background)
        written.append(out / "formation.gif")
    return written


# -- top-down views: snapshots and animation ---------------------------------------------

def frame_times(duration_s: float, every_s: float) -> np.ndarray:
    """Times of the animation's frames: 0, every_s, ... up to ``duration_s``, i.e.
    ``floor(duration_s / every_s) + 1`` frames (501 for 50 s at 0.1 s) [s]."""
    n = int(math.floor(duration_s / every_s + 1e-9)) + 1
    return np.arange(n) * every_s


def _boxes(x: np.ndarray, y: np.ndarray, length, width, anchor: str = "centre") -> np.ndarray:
    """Corners of road-aligned rectangles, shape (n, 4, 2) [m]: centred on (x, y)
    (``anchor="centre"``) or with (x, y) the centre of the front edge (``"front"``, SUMO's
    front bumper). ``length`` and ``width`` are scalars or one per vehicle."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    length = np.broadcast_to(np.asarray(length, dtype=float), (n,))[:, None]
    hy = np.broadcast_to(np.asarray(width, dtype=float), (n,))[:, None] / 2
    lo, hi = (-length, 0.0 * length) if anchor == "front" else (-length / 2, length / 2)
    cx = np.concatenate([lo, hi, hi, lo], axis=1)
    cy = np.concatenate([-hy, -hy, hy, hy], axis=1)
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
    background vehicles (grey, "background") as PolyCollections updated in place.
    ``anchor``: where a position sits on its footprint (:func:`_boxes`)."""

    def __init__(self, ax, ids: Sequence[str], x_range: tuple[float, float], window_m: float,
                 footprint: tuple[float, float], bg_footprint: tuple[float, float],
                 fontsize: float = 7, anchor: str = "centre"):
        from matplotlib.collections import LineCollection, PolyCollection

        self.ax, self.window_m, self.anchor = ax, window_m, anchor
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

    def show(self, x, y, rx, ry, bg: tuple[np.ndarray, ...] | None = None) -> None:
        """Draw one instant; ``bg``: (x, y) of the background vehicles, optionally with
        their lengths and widths (else ``bg_footprint``)."""
        length, width = self.footprint
        centre = float(np.nanmean(x)) - (length / 2 if self.anchor == "front" else 0.0)
        self.ax.set_xlim(centre - self.window_m / 2, centre + self.window_m / 2)
        self.avs.set_verts(_boxes(x, y, length, width, self.anchor))
        self.refs.set_verts(_boxes(rx, ry, length, width, self.anchor))
        if bg is not None:
            size = bg[2:4] if len(bg) >= 4 else self.bg_footprint
            self.bg.set_verts(_boxes(bg[0], bg[1], *size, self.anchor))
        else:
            self.bg.set_verts([])
        shift = -length / 2 if self.anchor == "front" else 0.0
        for lab, xi, yi in zip(self.labels, x, y):
            lab.set_position((xi + shift, yi + width / 2 + 0.2))


def _road_height_m() -> float:
    return max(LANE_LINES_M) - min(LANE_LINES_M) + 4.0


class _Background:
    """Background vehicles (columns time_s, x_m, y_m, optionally length_m, width_m) by
    sample time: :meth:`at` gives those of the sample nearest to ``t`` within ``tol``."""

    def __init__(self, background: pd.DataFrame | None, every_s: float = 0.0):
        self.groups: dict[float, tuple[np.ndarray, ...]] = {}
        if background is not None and len(background):
            sized = {"length_m", "width_m"} <= set(background.columns)
            self.groups = {float(t): (g.x_m.to_numpy(float), g.y_m.to_numpy(float))
                           + ((g.length_m.to_numpy(float), g.width_m.to_numpy(float))
                              if sized else ())
                           for t, g in background.groupby("time_s")}
        self.times = np.array(sorted(self.groups))
        step = float(np.min(np.diff(self.times))) if self.times.size > 1 else 0.0
        self.tol = max(every_s, step) / 2

    def __bool__(self) -> bool:
        return bool(self.groups)

    def at(self, t: float) -> tuple[np.ndarray, ...] | None:
        if not self.times.size:
            return None
        j = int(_nearest(self.times, np.array([t]))[0])
        return self.groups[float(self.times[j])] if abs(self.times[j] - t) <= self.tol + 1e-9 \
            else None


def snapshots_figure(vehicles: pd.DataFrame, footprint: tuple[float, float],
                     times: Sequence[float] | None = None, ids: Sequence[str] | None = None,
                     window_m: float | None = None, anchor: str = "centre",
                     background: pd.DataFrame | None = None) -> "Figure":
    """Top-down views of the formation at a few times (two columns, in reading order),
    like the stills of the paper's Fig. 3 (its 3D video): vehicles filled, their
    reference slots dashed, each view centred on the formation's mean x.

    ``times`` default: six, evenly from 0 to the last sample (0, 10, ..., 50 s for the
    paper). Each view shows the sample nearest to its time. ``anchor``: ``"centre"`` (the
    position is the footprint's centre) or ``"front"`` (its front-bumper centre, as in a
    SUMO run; :attr:`RunData.anchor`). ``background``: other vehicles drawn in grey, as
    :func:`animate` takes them (a SUMO run's traffic, :func:`fcd_road`).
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
    bg = _Background(background)
    for ax, k in zip(axs, idx):
        view = _RoadView(ax, ids, rng, window_m, footprint, footprint, anchor=anchor)
        view.show(tr["x_m"][k], tr["y_m"][k], tr["ref_x_m"][k], tr["ref_y_m"][k],
                  bg.at(float(t_all[k])))
        ax.set_aspect("equal")
        ax.set_title(f"t = {t_all[k]:g} s", fontsize=9, loc="left", pad=2)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.set_xlabel("x [m]", fontsize=8, labelpad=1)
    fig.suptitle("The formation from above (cf. paper Fig. 3): filled vehicle, dashed "
                 "its reference slot" + (", grey: SUMO traffic" if bg else ""), fontsize=10)
    return fig


def animate(run_dir: "str | Path | RunData", out_path: str | Path, fps: float = 10,
            every_s: float = 0.1, background: pd.DataFrame | None = None,
            window_m: float | None = None, dpi: int = 80,
            background_footprint: tuple[float, float] | None = None,
            sumo_background: bool = True, start_s: float | None = None,
            end_s: float | None = None) -> int:
    """Top-down GIF of the formation on the paper's four-lane road (cf. the paper's Fig. 3).

    Each frame shows the recorded sample nearest to ``k * every_s``: the vehicles as
    filled footprint rectangles (``metrics.footprint_m``) in their figure colours, their
    reference slots as dashed outlines, ``background`` vehicles (columns time_s, vehicle,
    x_m, y_m, paper frame, optionally length_m and width_m; e.g. SUMO traffic) in grey,
    each at its sample nearest in time (within half the larger of ``every_s`` and the
    background's sampling step, else not drawn), and the time. The view follows the
    formation's mean x over ``window_m`` (default: the formation's largest x spread plus
    25 m, at least 50 m). Frames are rendered with Agg and written with Pillow, each
    quantized to 64 colours as it is drawn (Pillow's GIF writer; matplotlib's
    PillowWriter would hold every frame as full RGBA).

    For a SUMO run read from its folder, ``background=None`` and ``sumo_background``
    draw SUMO's traffic from ``sumo/fcd.xml`` (:func:`fcd_road`, every vehicle but the
    formation, at its own length and width), and the vehicles are drawn with their
    position at the front bumper (:attr:`RunData.anchor`); the clock shows SUMO's time
    beside the paper's t.

    ``start_s``, ``end_s``: only that part of the run (default: all of it).

    Returns the number of frames, ``floor(T / every_s) + 1`` with T the last recorded
    time (:func:`frame_times`), or ``floor((end_s - start_s) / every_s) + 1``; every frame
    differs (the time label changes), so the GIF holds exactly that many.
    """
    from PIL import Image

    d = _data(run_dir)
    ids = _select(d.ids, None)
    times, tr = _tracks(d.vehicles, ids)
    step = float(np.min(np.diff(times))) if times.size > 1 else 1.0
    if every_s < step - 1e-9:
        raise ValueError(f"every_s = {every_s:g} s is finer than the recorded samples ({step:g} s)")
    first = float(times[0]) if start_s is None else max(float(start_s), float(times[0]))
    last = float(times[-1]) if end_s is None else min(float(end_s), float(times[-1]))
    if last < first:
        raise ValueError(f"empty time span {start_s}..{end_s} s")
    idx = _nearest(times, first + frame_times(last - first, every_s))
    t0 = None
    if d.is_sumo:
        t0 = float(d.summary["sumo"]["sumo_start_s"])
        if background is None and sumo_background and d.run_dir is not None \
                and (d.run_dir / "sumo" / "fcd.xml").is_file():
            fcd = fcd_road(d.run_dir, d.summary, d.ids)
            background = fcd[~fcd.formation & (fcd.time_s >= times[0] - 1e-9)
                             & (fcd.time_s <= times[-1] + 1e-9)]
    bg = _Background(background, every_s)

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
                     window_m, d.footprint, background_footprint or d.footprint,
                     anchor=d.anchor)
    ax.set_xlabel("x [m]", fontsize=8, labelpad=1)
    ax.set_ylabel("y [m]", fontsize=8, labelpad=1)
    clock = ax.text(0.005, 1.03, "", transform=ax.transAxes, fontsize=9, ha="left", va="bottom")
    ax.text(0.995, 1.03, "filled: vehicle, dashed: reference slot"
            + (", grey: SUMO traffic" if bg else ""), transform=ax.transAxes,
            fontsize=7, ha="right", va="bottom", color="0.3")
    # enough decimals that distinct samples print differently: no two frames are identical
    # (Pillow would merge them into one)
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))

    frames: list[Image.Image] = []
    for k in idx:
        view.show(tr["x_m"][k], tr["y_m"][k], tr["ref_x_m"][k], tr["ref_y_m"][k],
                  bg.at(float(times[k])))
        clock.set_text(f"t = {times[k]:.{decimals}f} s" if t0 is None else
                       f"t = {times[k]:.{decimals}f} s   (SUMO {t0 + times[k]:.{decimals}f} s)")
        fig.canvas.draw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        frames.append(Image.fromarray(rgb).quantize(colors=64, method=Image.Quantize.FASTOCTREE,
                                                    dither=Image.Dither.NONE))
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_save(out, lambda tmp: frames[0].save(
        tmp, format="GIF", save_all=True, append_images=frames[1:],
        duration=int(round(1000.0 / fps)), loop=0))
    return len(frames)


# -- SUMO runs ----------------------------------------------------------------------------

#: Figures a SUMO run adds (``supervisor`` only with ``supervisor.csv``).
SUMO_FIGURES = ("flow", "spacetime", "ttc", "supervisor")
#: SUMO's default vehicle size, for a vType the route file does not define [m].
_DEFAULT_SIZE = (5.0, 1.8)


def is_sumo_run(run_dir: str | Path) -> bool:
    """Whether a run folder holds a SUMO run (it has ``flow.csv``)."""
    return (Path(run_dir) / "flow.csv").is_file()


@dataclass(frozen=True)
class SumoData:
    """The CSV files a SUMO run adds, as read.

    Attributes
    ----------
    flow, spacing, conflicts : DataFrame
        ``flow.csv``, ``spacing.csv``, ``conflicts.csv``.
    supervisor, leader : DataFrame or None
        ``supervisor.csv``, ``leader.csv`` (None in a run without the supervisor).
    collisions : DataFrame or None
        ``collisions.csv``.
    """

    flow: pd.DataFrame
    spacing: pd.DataFrame
    conflicts: pd.DataFrame
    supervisor: pd.DataFrame | None = None
    leader: pd.DataFrame | None = None
    collisions: pd.DataFrame | None = None

    @classmethod
    def read(cls, run_dir: str | Path) -> "SumoData":
        d = Path(run_dir)
        missing = [n for n in ("flow.csv", "spacing.csv", "conflicts.csv")
                   if not (d / n).is_file()]
        if missing:
            raise FileNotFoundError(f"{d}: not a SUMO run folder (missing {', '.join(missing)})")
        opt = lambda n: pd.read_csv(d / n) if (d / n).is_file() else None  # noqa: E731
        return cls(pd.read_csv(d / "flow.csv"), pd.read_csv(d / "spacing.csv"),
                   pd.read_csv(d / "conflicts.csv"), opt("supervisor.csv"), opt("leader.csv"),
                   opt("collisions.csv"))


def _network_file(road: dict) -> Path:
    """The run's network: ``scenario.road.network`` as resolved when it ran, else the
    file of that name among the bundled networks (a run folder moved elsewhere)."""
    net = Path(road["network"])
    if net.is_file():
        return net
    bundled = Path(__file__).resolve().parent.parent / "networks" / net.name
    if bundled.is_file():
        return bundled
    raise FileNotFoundError(f"network {net} of the run not found")


def road_frame(summary: dict):
    """The run's :class:`~sumo_formation.sumo.road.RoadFrame` (SUMO x, y -> paper x, y), from
    ``summary.json`` ``scenario.road``."""
    from .sumo.road import RoadFrame

    road = summary["scenario"]["road"]
    return RoadFrame.from_net(_network_file(road), road["route"], road["reference_lane"],
                              road["start_m"])


def vtype_sizes(routes_file: str | Path) -> dict[str, tuple[float, float]]:
    """Length and width of every vType of a SUMO route file [m] (SUMO's defaults, 5 m and
    1.8 m, where an attribute is missing)."""
    import xml.etree.ElementTree as ET

    out = {}
    p = Path(routes_file)
    if p.is_file():
        for el in ET.parse(p).getroot().iter("vType"):
            out[el.get("id")] = (float(el.get("length", _DEFAULT_SIZE[0])),
                                 float(el.get("width", _DEFAULT_SIZE[1])))
    return out


def fcd_road(run_dir: str | Path, summary: dict | None = None,
             ids: Sequence[str] | None = None) -> pd.DataFrame:
    """``sumo/fcd.xml`` of a SUMO run, every vehicle at every SUMO step, in the paper frame.

    Columns: ``time_s`` (fcd time minus ``summary.json`` ``sumo.sumo_start_s``, rounded to
    1 us: the paper's t, negative in the warm-up), ``sumo_time_s``, ``vehicle``, ``type``,
    ``x_m``, ``y_m`` (the front-bumper centre in road coordinates: route position minus
    ``road.start_m`` and lateral offset from the reference lane, through the run's
    RoadFrame), ``speed_mps``, ``lane`` (SUMO index of the lane containing ``y_m``),
    ``length_m``, ``width_m`` (of its vType in ``sumo/routes.rou.xml``; the formation's
    ``metrics.footprint_m``) and ``formation`` (a vehicle of ``ids``; default: of SUMO
    type ``formation``). Parsed once (about 0.3 s for the 12 MB of the default run).
    """
    from .sumo.detectors import read_fcd

    d = Path(run_dir)
    if summary is None:
        summary = json.loads((d / "summary.json").read_text(encoding="utf-8"))
    frame = road_frame(summary)
    fcd = read_fcd(d / "sumo" / "fcd.xml")
    x, y = frame.to_road(fcd.x_m.to_numpy(), fcd.y_m.to_numpy())
    t0 = float(summary["sumo"]["sumo_start_s"])
    formation = (fcd.id.isin(list(ids)) if ids is not None
                 else fcd.type == "formation").to_numpy()
    sizes = vtype_sizes(d / "sumo" / "routes.rou.xml")
    length = np.array(fcd.type.map(lambda k: sizes.get(k, _DEFAULT_SIZE)[0]), dtype=float)
    width = np.array(fcd.type.map(lambda k: sizes.get(k, _DEFAULT_SIZE)[1]), dtype=float)
    fp = summary["scenario"]["metrics"]["footprint_m"]
    length[formation], width[formation] = float(fp[0]), float(fp[1])
    return pd.DataFrame({
        "time_s": (fcd.time_s - t0).round(6).to_numpy(), "sumo_time_s": fcd.time_s.to_numpy(),
        "vehicle": fcd.id.to_numpy(), "type": fcd.type.to_numpy(), "x_m": x, "y_m": y,
        "speed_mps": fcd.speed_mps.to_numpy(), "lane": frame.lane_index_at(y),
        "length_m": length, "width_m": width, "formation": formation})


def station_aggregates(flow: pd.DataFrame, period_s: float | None = None) -> pd.DataFrame:
    """``flow.csv`` summed up per station and aggregation interval.

    One row per station and interval: ``station``, ``station_m``, ``begin_s``, ``end_s``,
    ``mid_s`` (the interval's middle, paper clock), ``flow_vph`` (sum over the lanes),
    ``speed_mps`` (mean over the lanes weighted by their flows, i.e. the mean speed of the
    vehicles that passed the station; NaN when none did), ``occupancy_pct`` (mean over the
    lanes). Intervals shorter than ``period_s`` (SUMO's last, partial one) are dropped.
    """
    f = flow.copy()
    if period_s is not None:
        f = f[(f.end_s - f.begin_s) >= period_s - 1e-6]
    f["_fv"] = f.flow_vph * f.speed_mps.fillna(0.0)
    f["_fw"] = f.flow_vph.where(f.speed_mps.notna(), 0.0)
    g = f.groupby(["station", "begin_s"], sort=True)
    out = g.agg(station_m=("station_m", "first"), end_s=("end_s", "first"),
                flow_vph=("flow_vph", "sum"), _fv=("_fv", "sum"), _fw=("_fw", "sum"),
                occupancy_pct=("occupancy_pct", "mean")).reset_index()
    out["speed_mps"] = (out._fv / out._fw).where(out._fw > 0)
    out["mid_s"] = (out.begin_s + out.end_s) / 2
    return out[["station", "station_m", "begin_s", "end_s", "mid_s", "flow_vph", "speed_mps",
                "occupancy_pct"]]


def _passages(vehicles: pd.DataFrame, x_m: float) -> tuple[float, float] | None:
    """When the formation passes route point ``x_m`` (paper frame): from the first vehicle's
    crossing to the last's [s]; None if not every vehicle crosses it."""
    times = []
    for _, g in vehicles.groupby("vehicle", sort=False):
        past = np.flatnonzero(g.x_m.to_numpy() >= x_m)
        if past.size == 0 or past[0] == 0:
            return None
        times.append(float(g.time_s.to_numpy()[past[0]]))
    return (min(times), max(times)) if times else None


def flow_figure(flow: pd.DataFrame, summary: dict, vehicles: pd.DataFrame | None = None
                ) -> "Figure":
    """Flow and speed at the detector stations over time (SUMO's E1 loops on every lane,
    :func:`station_aggregates`): one line per station, a point per aggregation interval
    at its middle, the formation's entry (t = 0) marked and, from ``vehicles``, the
    times the formation passes a station shaded.

    Lines: ``"station <k> flow_vph"``, ``"station <k> speed_mps"`` against ``mid_s``.
    """
    from matplotlib import colormaps

    sc = summary["scenario"]
    period = float(sc["detectors"]["period_s"])
    start = float(sc["road"]["start_m"])
    agg = station_aggregates(flow, period)
    stations = sorted(pd.unique(agg.station))
    cmap = colormaps["tab10"]
    fig = _figure(12, 6.4)
    axs = fig.subplots(2, 1, sharex=True)
    entries = []
    for k, st in enumerate(stations):
        g = agg[agg.station == st]
        c = cmap(k % cmap.N)
        sm = float(g.station_m.iloc[0])
        for ax, col in zip(axs, ("flow_vph", "speed_mps")):
            ax.plot(g.mid_s.to_numpy(), g[col].to_numpy(), color=c, lw=1.4, marker="o", ms=3.5,
                    label=f"station {st} {col}")
        span = _passages(vehicles, sm - start) if vehicles is not None else None
        note = ""
        if span is not None:
            for ax in axs:
                ax.axvspan(span[0] - 0.15, span[1] + 0.15, color=c, alpha=0.25, lw=0, zorder=0)
            note = f"; formation passes {span[0]:.1f}-{span[1]:.1f} s (shaded)"
        entries.append((f"station {st}: route {sm:g} m (x = {sm - start:g} m){note}",
                        {"color": c, "lw": 1.4, "marker": "o", "ms": 3.5}))
    n_lanes = int(flow.lane.nunique())
    for ax, ylab, title in (
            (axs[0], "flow [veh/h]", f"flow, summed over the {n_lanes} lanes"),
            (axs[1], "speed [m/s]", "mean speed of the vehicles that passed (flow-weighted "
                                    "over the lanes; no point: nobody passed)")):
        ax.axvline(0.0, color="k", lw=1.0, ls="--", zorder=1)
        ax.set_ylabel(ylab)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0.0)
    axs[0].annotate("formation enters (t = 0)", (0.0, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(4, -4), textcoords="offset points", ha="left", va="top", fontsize=8)
    axs[1].set_xlabel(f"time since the formation's start [s] (interval middles; "
                      f"{period:g} s intervals; negative: SUMO warm-up)")
    _legend_rows(fig, entries, ncols=2)
    fig.suptitle("Traffic at the detector stations (SUMO E1 induction loops); the formation "
                 "itself is counted when it passes", fontsize=11)
    return fig


def _legend_rows(fig: "Figure", entries, ncols: int) -> None:
    from matplotlib.lines import Line2D

    fig.legend([Line2D([], [], **style) for _, style in entries], [lab for lab, _ in entries],
               loc="outside lower center", ncols=ncols, frameon=False, fontsize=8.5)


def _segments(fcd: pd.DataFrame, step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Consecutive samples of the same vehicle as line segments in (time_s, x_m): the
    segments (n, 2, 2), their speed (mean of the two ends) [m/s] and the lane of both
    ends (-1 where they differ)."""
    f = fcd.sort_values(["vehicle", "time_s"], kind="stable")
    t, x = f.time_s.to_numpy(float), f.x_m.to_numpy(float)
    v, lane = f.speed_mps.to_numpy(float), f.lane.to_numpy()
    vid = f.vehicle.to_numpy()
    ok = (vid[1:] == vid[:-1]) & (np.diff(t) <= 1.5 * step_s)
    i = np.flatnonzero(ok)
    seg = np.stack([np.stack([t[i], x[i]], axis=-1), np.stack([t[i + 1], x[i + 1]], axis=-1)],
                   axis=1)
    same = np.where(lane[i] == lane[i + 1], lane[i], -1)
    return seg, (v[i] + v[i + 1]) / 2, same


def collision_points(fcd: pd.DataFrame, collisions: pd.DataFrame | None) -> pd.DataFrame:
    """Where SUMO's collisions happened in the space-time diagram: per ``collisions.csv``
    row its ``time_s``, and ``x_m`` and ``lane`` of the formation vehicle involved (else
    of the victim) from ``fcd`` at the SUMO step of the collision (dropped if not in it)."""
    rows = []
    if collisions is not None and len(collisions):
        form = set(fcd.vehicle[fcd.formation])
        at = fcd.set_index(["vehicle", "time_s"])
        for c in collisions.itertuples(index=False):
            who = c.collider if c.collider in form else c.victim
            key = (who, round(float(c.time_s), 6))
            if key in at.index:
                r = at.loc[key]
                rows.append((float(c.time_s), float(r.x_m), int(r.lane), c.collider, c.victim))
    return pd.DataFrame(rows, columns=["time_s", "x_m", "lane", "collider", "victim"])


def spacetime_figure(fcd: pd.DataFrame, summary: dict, ids: Sequence[str] | None = None,
                     t_min_s: float = -10.0, zoom_margin_m: float = 150.0,
                     stations_m: Sequence[float] | None = None,
                     collisions: pd.DataFrame | None = None) -> "Figure":
    """Space-time diagram of the traffic (every vehicle of ``fcd``, as :func:`fcd_road`
    returns it) with the formation drawn over it.

    Top: the whole road, all lanes, from ``t_min_s`` (paper clock; negative: before the
    formation entered) to the end; the background vehicles as thin trajectories shaded by
    their speed (dark: slow), the formation's vehicles in their figure colours, the
    detector stations dotted. Below: one panel per lane (leftmost lane first, as seen in
    the driving direction), zoomed on the formation (its x range plus ``zoom_margin_m``),
    each vehicle drawn while its front-bumper centre is in that lane.

    Lines: ``"<vehicle> x_m"`` (top: the formation vehicle's fcd position in the paper frame
    against ``time_s``, which equals its ``vehicles.csv`` ``x_m`` at the SUMO steps) and
    ``"<vehicle> x_m lane <k>"`` (the same, NaN while it is in another lane); with
    ``collisions`` (``collisions.csv``), red crosses ``"collisions"`` at
    :func:`collision_points` (top; ``"collisions lane <k>"`` in the lane panels).
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LinearSegmentedColormap, Normalize
    from matplotlib.patheffects import withStroke

    sc = summary["scenario"]
    step = float(sc["sumo"]["step_length_s"])
    f = fcd[fcd.time_s >= t_min_s - 1e-9]
    form = f[f.formation]
    ids = _select(list(pd.unique(form.vehicle)), ids)
    col = _colours(ids)
    bg = f[~f.formation]
    seg, speed, lane = _segments(bg, step)
    vmax = max(5.0 * math.ceil(float(np.nanmax(speed)) / 5.0), 5.0) if speed.size else 40.0
    greys = LinearSegmentedColormap.from_list("speed_grey", ["0.0", "0.72"])
    norm = Normalize(0.0, vmax)
    n_lanes = int(max(fcd.lane.max() + 1, 1))
    t_end = float(f.time_s.max())

    fig = _figure(12, 9.6)
    gs = fig.add_gridspec(2, n_lanes, height_ratios=(1.15, 1.0))
    top = fig.add_subplot(gs[0, :])
    lanes_ax = [fig.add_subplot(gs[1, j]) for j in range(n_lanes)]
    for ax in lanes_ax[1:]:
        ax.sharey(lanes_ax[0])
        ax.tick_params(labelleft=False)
    lc = LineCollection(seg, array=speed, cmap=greys, norm=norm, linewidths=0.6, zorder=1)
    top.add_collection(lc)
    fx = form[form.vehicle.isin(ids)]
    lo, hi = float(fx.x_m.min()) - zoom_margin_m, float(fx.x_m.max()) + zoom_margin_m
    stroke = [withStroke(linewidth=3.4, foreground="k")]
    by = {vid: g.sort_values("time_s") for vid, g in fx.groupby("vehicle", sort=False)}
    for vid in ids:
        g = by[vid]
        top.plot(g.time_s.to_numpy(), g.x_m.to_numpy(), color=col[vid], lw=1.6, zorder=3,
                 label=f"{vid} x_m")
    top.axhspan(lo, hi, color="tab:blue", alpha=0.06, lw=0, zorder=0)
    stations = list(stations_m) if stations_m is not None else [
        float(s) - float(sc["road"]["start_m"]) for s in sc["detectors"]["stations_m"]]
    for k, sx in enumerate(stations):
        top.axhline(sx, color="tab:purple", lw=0.8, ls=":", zorder=2)
        top.annotate(f"station {k}", (0.0, sx), xycoords=("axes fraction", "data"),
                     xytext=(3, 2), textcoords="offset points", va="bottom", fontsize=7.5,
                     color="tab:purple", bbox={"fc": "white", "ec": "none", "alpha": 0.7,
                                               "pad": 0.5})
    top.autoscale_view()
    top.set_xlim(max(t_min_s, float(f.time_s.min())), t_end)
    top.set_ylim(float(f.x_m.min()), float(f.x_m.max()))
    top.set_ylabel("x along the road [m]")
    top.set_title("all lanes, the whole road (the shaded band is the range of the lane "
                  "panels below)", fontsize=10)
    # lane panels, leftmost lane first
    lane_order = list(range(n_lanes - 1, -1, -1))
    frame_centres = None
    try:
        frame_centres = road_frame(summary).lane_centres_d
    except Exception:  # pragma: no cover - only for the titles
        pass
    keep = ((seg[:, :, 1].max(axis=1) >= lo) & (seg[:, :, 1].min(axis=1) <= hi))
    for ax, k in zip(lanes_ax, lane_order):
        sel = keep & (lane == k)
        ax.add_collection(LineCollection(seg[sel], array=speed[sel], cmap=greys, norm=norm,
                                         linewidths=0.9, zorder=1))
        for vid in ids:
            g = by[vid]
            y = np.where(g.lane.to_numpy() == k, g.x_m.to_numpy(), np.nan)
            ax.plot(g.time_s.to_numpy(), y, color=col[vid], lw=2.2, zorder=3,
                    path_effects=stroke, label=f"{vid} x_m lane {k}")
        for sx in stations:
            if lo <= sx <= hi:
                ax.axhline(sx, color="tab:purple", lw=0.8, ls=":", zorder=2)
        ax.axvline(0.0, color="k", lw=0.8, ls="--", zorder=2)
        where = f", y = {frame_centres[k]:g} m" if frame_centres is not None else ""
        ax.set_title(f"lane {k}{where}", fontsize=9.5)
        ax.set_xlim(max(t_min_s, float(f.time_s.min())), t_end)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.25)
    hits = collision_points(fcd, collisions)
    mark = {"ls": "none", "marker": "X", "ms": 10, "mfc": "tab:red", "mec": "white",
            "mew": 1.0, "zorder": 5}
    if len(hits):
        top.plot(hits.time_s.to_numpy(), hits.x_m.to_numpy(), label="collisions", **mark)
        for ax, k in zip(lanes_ax, lane_order):
            h = hits[hits.lane == k]
            if len(h):
                ax.plot(h.time_s.to_numpy(), h.x_m.to_numpy(), label=f"collisions lane {k}",
                        **mark)
    lanes_ax[0].set_ylim(lo, hi)
    lanes_ax[0].set_ylabel("x along the road [m]")
    top.axvline(0.0, color="k", lw=0.8, ls="--", zorder=2)
    top.set_xlabel("time since the formation's start, t [s] (SUMO time minus "
                   f"{float(summary['sumo']['sumo_start_s']):g} s)")
    top.grid(alpha=0.25)
    cb = fig.colorbar(lc, ax=top, pad=0.01, fraction=0.025, aspect=25)
    cb.set_label("background speed [m/s]", fontsize=8.5)
    _legend(fig, [(vid, {"color": col[vid], "lw": 2.0,
                         "path_effects": stroke}) for vid in ids]
            + [("background vehicle (shade: speed)", {"color": "0.45", "lw": 0.8}),
               ("detector station", {"color": "tab:purple", "lw": 0.8, "ls": ":"}),
               ("formation enters (t = 0)", {"color": "k", "lw": 0.8, "ls": "--"})]
            + ([(f"collision ({len(hits)}, SUMO)", {k: v for k, v in mark.items()
                                                    if k != "zorder"})] if len(hits) else []))
    fig.suptitle("Space-time diagram of the SUMO traffic (sumo/fcd.xml, every 0.1 s) with the "
                 "formation drawn over it", fontsize=11)
    return fig


def ecdf(values) -> tuple[np.ndarray, np.ndarray]:
    """Empirical distribution of the finite ``values``: sorted values and the fraction of
    values at or below each, ``(1..n) / n``."""
    v = np.sort(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    return v, np.arange(1, v.size + 1) / v.size if v.size else np.zeros(0)


def ttc_samples(conflicts: pd.DataFrame, spacing: pd.DataFrame, ids: Sequence[str]
                ) -> dict[str, np.ndarray]:
    """The TTC values of a SUMO run by source and kind of other vehicle, as in the CSV
    files (empty entries dropped):

    - ``"SSM vs formation min_ttc_s"``, ``"SSM vs background min_ttc_s"``: ``conflicts.csv``
      ``min_ttc_s``, one per conflict (SUMO's SSM device on each formation vehicle, so a
      conflict between two formation vehicles appears twice, once per ego);
    - ``"footprint vs formation ttc_s"``, ``"footprint vs background ttc_s"``:
      ``spacing.csv`` ``ttc_s`` of the ``lead`` and ``follow`` rows, one per formation
      vehicle and SUMO step (a pair of formation vehicles is also seen from both).
    """
    ids = set(ids)
    out = {}
    c = conflicts[conflicts.min_ttc_s.notna()] if len(conflicts) else conflicts
    for kind, sel in (("formation", True), ("background", False)):
        m = c.foe.isin(ids) == sel if len(c) else np.zeros(0, dtype=bool)
        out[f"SSM vs {kind} min_ttc_s"] = c.min_ttc_s[m].to_numpy(float) if len(c) else np.zeros(0)
    s = spacing[spacing.relation.isin(["lead", "follow"]) & spacing.ttc_s.notna()]
    for kind, sel in (("formation", True), ("background", False)):
        out[f"footprint vs {kind} ttc_s"] = s.ttc_s[s.other.isin(ids) == sel].to_numpy(float)
    return out


def ttc_figure(conflicts: pd.DataFrame, spacing: pd.DataFrame, summary: dict,
               ids: Sequence[str], hist_max_s: float | None = None, bin_s: float = 0.25,
               n_conflicts: int = 20) -> "Figure":
    """The distribution of the time to collision around the formation.

    Left: ECDFs of the four :func:`ttc_samples` series (lines labelled as their keys; the
    arrays are :func:`ecdf` of the CSV values), x clipped at ``hist_max_s`` (default four
    times the SSM threshold); a series that reaches 1 only beyond holds that share of
    samples above it. Middle: histogram of the footprint TTC from 0 to ``hist_max_s`` in
    ``bin_s`` bins (``ax.containers``, labelled as the series; counts as ``np.histogram``;
    a TTC below 0, an overlap that still closes, is counted in the left panel's note).
    Right: the ``n_conflicts`` lowest SSM conflicts, one bar each at its ``min_ttc_s``
    (the container ``"conflicts min_ttc_s"``). The SSM threshold
    (``scenario.sumo.ssm_ttc_s``) is the dashed line ``"ssm_ttc_s"`` of every panel.
    """
    thr = float(summary["scenario"]["sumo"]["ssm_ttc_s"])
    hist_max = float(hist_max_s) if hist_max_s is not None else 4.0 * thr
    series = ttc_samples(conflicts, spacing, ids)
    style = {"SSM vs formation min_ttc_s": ("tab:blue", "-", 1.8),
             "SSM vs background min_ttc_s": ("tab:orange", "-", 1.8),
             "footprint vs formation ttc_s": ("tab:blue", "--", 1.2),
             "footprint vs background ttc_s": ("tab:orange", "--", 1.2)}
    fig = _figure(12, 4.9)
    axs = fig.subplots(1, 3, width_ratios=(1.1, 1.1, 1.0))
    ax = axs[0]
    for key, v in series.items():
        x, y = ecdf(v)
        c, ls, lw = style[key]
        ax.plot(x, y, color=c, ls=ls, lw=lw, drawstyle="steps-post", label=key)
    ax.set_xlim(-0.1, hist_max)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("TTC [s]")
    ax.set_ylabel("fraction at or below")
    ax.set_title("ECDF (x clipped at both ends)", fontsize=10)
    # a TTC below 0 is an overlap that still closes (gap < 0): counted, not in the range
    neg = {k: int((v < 0).sum()) for k, v in series.items()}
    if any(neg.values()):
        ax.text(0.98, 0.03, "below 0 s (footprints overlap):\n" + "\n".join(
            f"{k.split(' ttc_s')[0].split(' min_ttc_s')[0]}: {n}" for k, n in neg.items() if n),
            transform=ax.transAxes, ha="right", va="bottom", fontsize=7.5, color="tab:red",
            bbox={"fc": "white", "ec": "tab:red", "alpha": 0.85, "pad": 2})
    # histogram of the footprint TTC
    ax = axs[1]
    keys = ["footprint vs formation ttc_s", "footprint vs background ttc_s"]
    bins = np.arange(0.0, hist_max + bin_s / 2, bin_s)
    data = [series[k][(series[k] >= 0) & (series[k] <= hist_max)] for k in keys]
    w = bin_s / len(keys)
    for j, (k, v) in enumerate(zip(keys, data)):
        counts, _ = np.histogram(v, bins=bins)
        # side by side within each bin; the BarContainer is labelled as the series
        ax.bar(bins[:-1] + j * w, counts, width=w, align="edge", color=style[k][0],
               alpha=0.85, label=k)
    total = {k: series[k].size for k in keys}
    ax.set_xlabel("footprint TTC [s]")
    ax.set_ylabel("formation vehicle x SUMO steps")
    ax.set_title(f"footprint TTC from 0 to {hist_max:g} s, {bin_s:g} s bins\n"
                 f"(of {total[keys[0]]} vs formation, {total[keys[1]]} vs background "
                 "closing samples)", fontsize=9.5)
    # the lowest SSM conflicts
    ax = axs[2]
    c = conflicts[conflicts.min_ttc_s.notna()].sort_values("min_ttc_s", kind="stable") \
        if len(conflicts) else conflicts
    c = c.head(n_conflicts)
    if len(c):
        y = np.arange(len(c))[::-1]
        colours = ["tab:blue" if f in set(ids) else "tab:orange" for f in c.foe]
        w = c.min_ttc_s.to_numpy(float)
        ax.barh(y, w, color=colours, height=0.7, label="conflicts min_ttc_s")
        for yi, wi in zip(y, w):
            ax.text(wi, yi, f" {wi:.2f} s", va="center", ha="left", fontsize=7)
        ax.set_yticks(y, [f"{e}-{f} at {t:g} s" for e, f, t in
                          zip(c.ego, c.foe, c.min_ttc_time_s)], fontsize=7.5)
    else:
        ax.text(0.5, 0.5, "no SSM conflict", transform=ax.transAxes, ha="center")
        ax.set_yticks([])
    n_all = int(conflicts.min_ttc_s.notna().sum()) if len(conflicts) else 0
    ax.set_xlabel("min TTC of the conflict [s]")
    ax.set_title(f"SSM conflicts: the lowest {len(c)} of {n_all}\n(ego-foe at the time of "
                 "the min TTC)", fontsize=9.5)
    ax.set_xlim(0.0, max(thr * 1.25, float(c.min_ttc_s.max()) * 1.2 if len(c) else 0.0))
    for ax in axs:
        ax.axvline(thr, color="tab:red", lw=1.0, ls="--", label="ssm_ttc_s")
        ax.grid(alpha=0.3)
    names = {"SSM vs formation min_ttc_s": "SSM min TTC per conflict, foe in the formation",
             "SSM vs background min_ttc_s": "SSM min TTC per conflict, foe in the background",
             "footprint vs formation ttc_s": "footprint TTC per SUMO step, other in the formation",
             "footprint vs background ttc_s": "footprint TTC per SUMO step, other in the "
                                              "background"}
    _legend_rows(fig, [(names[k], {"color": style[k][0], "ls": style[k][1], "lw": style[k][2]})
                       for k in series]
                 + [(f"SSM threshold ssm_ttc_s = {thr:g} s",
                     {"color": "tab:red", "lw": 1.0, "ls": "--"})], ncols=3)
    fig.suptitle("Time to collision around the formation: SUMO's SSM device (conflicts.csv) "
                 "and the footprint TTC to the vehicle ahead and behind (spacing.csv)",
                 fontsize=11)
    return fig


def supervisor_figure(leader: pd.DataFrame, supervisor: pd.DataFrame, summary: dict
                      ) -> "Figure":
    """What the supervisor did: the nominal and the governed leader's speed
    (``"leader nominal_vx_mps"``, ``"leader governed_vx_mps"``), the lag between them
    (``"leader lag_m"``), all against ``leader.csv`` ``time_s``, and its interventions
    from ``supervisor.csv`` as bars from ``time_s`` over ``duration_s``, one row per
    vehicle and kind."""
    fig = _figure(12, 6.6)
    axs = fig.subplots(3, 1, sharex=True, height_ratios=(1.2, 0.9, 0.9))
    t = leader.time_s.to_numpy()
    axs[0].plot(t, leader.nominal_vx_mps.to_numpy(), color="0.2", lw=2.4,
                label="leader nominal_vx_mps")
    axs[0].plot(t, leader.governed_vx_mps.to_numpy(), color="tab:red", lw=1.1,
                label="leader governed_vx_mps")
    axs[0].set_ylabel("leader vx [m/s]")
    axs[0].set_title("the leader's speed: nominal (the paper's) and governed (what the "
                     "formation tracks)", fontsize=10)
    axs[1].plot(t, leader.lag_m.to_numpy(), color="tab:red", lw=1.2, label="leader lag_m")
    axs[1].set_ylabel("lag [m]")
    axs[1].set_title("lag of the governed leader behind the nominal one", fontsize=10)
    ax = axs[2]
    colours = {"lane_wait": "tab:orange", "govern": "tab:red", "courtesy": "tab:green"}
    rows = list(dict.fromkeys(zip(supervisor.vehicle, supervisor.kind)))
    end = float(summary.get("simulated_time_s", t[-1] if t.size else 0.0))
    for r, (who, kind) in enumerate(rows):
        g = supervisor[(supervisor.vehicle == who) & (supervisor.kind == kind)]
        # a bar at least one SUMO step wide, so that a short intervention stays visible
        ax.broken_barh(list(zip(g.time_s.to_numpy(float),
                                np.maximum(g.duration_s.to_numpy(float), 0.1))),
                       (r - 0.35, 0.7), color=colours.get(kind, "0.5"))
    ax.set_yticks(range(len(rows)), [f"{who} {kind}" for who, kind in rows], fontsize=8)
    if not rows:
        ax.text(0.5, 0.5, "no intervention", transform=ax.transAxes, ha="center",
                va="center", color="0.4")
    ax.set_ylim(-0.7, max(len(rows), 1) - 0.3)
    ax.invert_yaxis()
    ax.set_title(f"interventions (supervisor.csv, {len(supervisor)}): lane_wait = a lane "
                 "change held, govern = leader slowed", fontsize=10)
    ax.set_xlabel("t [s]")
    for a in axs:
        _mark_phases(a, summary)
        a.grid(alpha=0.3)
        a.set_xlim(0.0, end)
    _legend(fig, [("nominal leader", {"color": "0.2", "lw": 2.4}),
                  ("governed leader", {"color": "tab:red", "lw": 1.1})]
            + [(k, {"color": c, "lw": 6}) for k, c in colours.items()])
    fig.suptitle("The supervisor: governed leader and held lane changes "
                 "(leader.csv, supervisor.csv)", fontsize=11)
    return fig


def sumo_figures(run: "str | Path | RunData", vehicles: Sequence[str] | None = None,
                 fcd: pd.DataFrame | None = None) -> dict[str, "Figure"]:
    """The figures of a SUMO run (:data:`SUMO_FIGURES`), by name, without writing them;
    ``fcd``: :func:`fcd_road` of the run, if already read."""
    d = _data(run)
    if d.run_dir is None:
        raise ValueError("the SUMO figures need the run folder (RunData.read)")
    sd = SumoData.read(d.run_dir)
    ids = _select(d.ids, vehicles)
    fcd = fcd if fcd is not None else fcd_road(d.run_dir, d.summary, d.ids)
    out = {
        "flow": flow_figure(sd.flow, d.summary, d.vehicles),
        "spacetime": spacetime_figure(fcd, d.summary, ids, collisions=sd.collisions),
        "ttc": ttc_figure(sd.conflicts, sd.spacing, d.summary, d.ids),
    }
    if sd.supervisor is not None and sd.leader is not None:
        out["supervisor"] = supervisor_figure(sd.leader, sd.supervisor, d.summary)
    return out
