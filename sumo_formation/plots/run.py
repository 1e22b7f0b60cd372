"""Figures of a controller run, after the paper's Section V: tracking (Fig. 4),
velocities (Fig. 5), inputs (Fig. 6), trigger intervals (Fig. 7), distances (Fig. 8),
and :func:`figures`, all of them with the snapshots (:mod:`~sumo_formation.plots.topdown`).
"""

from __future__ import annotations

import math
from itertools import combinations
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pandas as pd

from ..record import footprint_gap
from .readers import RunData, read_run, road_lines, select_vehicles
from .style import (AXIS_NAMES, legend, line_widths, mark_phases, new_figure,
                    vehicle_colours)
from .topdown import snapshots_figure

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

FIGURES = ("tracking", "velocities", "inputs", "trigger_intervals", "distances", "snapshots")



def _styled(vehicles, ids):
    """The vehicles' rows by id, the ids drawn, their colours and line widths."""
    by = _per_vehicle(vehicles)
    ids = select_vehicles(list(by), ids)
    return by, ids, vehicle_colours(ids), dict(zip(ids, line_widths(len(ids))))


def _per_vehicle(vehicles: pd.DataFrame) -> dict[str, pd.DataFrame]:
    return {vid: g for vid, g in vehicles.groupby("vehicle", sort=False)}



def tracking_figure(vehicles: pd.DataFrame, summary: dict | None = None,
                    ids: Sequence[str] | None = None) -> "Figure":
    """The paper's Fig. 4: longitudinal and lateral tracking.

    Panels (row-major): x_m and ref_x_m, y_m and ref_y_m, err_x_m, err_y_m, against time_s;
    solid the vehicle, dashed its reference (leader plus formation offset).
    """
    by, ids, col, lw = _styled(vehicles, ids)
    fig = new_figure(12, 7.8)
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
        mark_phases(ax, summary)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axs[0, 1].set_yticks(road_lines(summary if summary and "sumo" in summary else None).centres)
    for ax in axs[1]:
        ax.set_xlabel("time [s]")
        ax.axhline(0.0, color="0.4", lw=0.6, zorder=0)
    entries = [(vid, {"color": col[vid], "lw": lw[vid]}) for vid in ids]
    legend(fig, entries + [("reference (leader + formation offset)",
                             {"color": "0.3", "lw": 0.9, "ls": "--"})])
    smooth = bool(summary) and any(f.get("transition_s") for f in summary["scenario"]["formation"])
    fig.suptitle("Tracking of the formation reference (paper Fig. 4); "
                 "dotted: leader segment and formation switches"
                 + ("; shaded: formation transitions" if smooth else ""), fontsize=11)
    return fig



def leader_velocity(summary: dict, t: np.ndarray) -> np.ndarray:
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
    by, ids, col, lw = _styled(vehicles, ids)
    fig = new_figure(12, 4.6)
    axs = fig.subplots(1, 2, sharex=True)
    t = np.unique(vehicles.time_s.to_numpy())
    lead = leader_velocity(summary, t) if summary else None
    for j, (ax, c) in enumerate(zip(axs, ("vx_mps", "vy_mps"))):
        for vid in ids:
            ax.plot(by[vid].time_s.to_numpy(), by[vid][c].to_numpy(), color=col[vid],
                    lw=lw[vid], label=f"{vid} {c}")
        if lead is not None:
            ax.plot(t, lead[:, j], color="k", lw=1.0, ls="--", label=f"leader {c}")
        mark_phases(ax, summary)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"{'vx' if j == 0 else 'vy'} [m/s]")
        ax.set_title(f"{AXIS_NAMES['xy'[j]]} velocity", fontsize=10)
        ax.grid(alpha=0.3)
    entries = [(vid, {"color": col[vid], "lw": lw[vid]}) for vid in ids]
    if lead is not None:
        entries.append(("leader (from the scenario's polynomials)",
                        {"color": "k", "lw": 1.0, "ls": "--"}))
    legend(fig, entries)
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
    ids = select_vehicles(list(by), ids)
    col = vehicle_colours(ids)
    n = len(ids)
    fig = new_figure(12, 1.0 + 1.9 * n)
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
            mark_phases(ax, summary)
            ax.set_ylim(-lim, lim)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{vid}\n[m/s$^2$]")
            if i == 0:
                ax.set_title(f"{AXIS_NAMES[ax_name]} input", fontsize=10)
        if i == n - 1:
            for ax in axs[i]:
                ax.set_xlabel("time [s]")
    legend(fig, [("law w of eq. (5), before the trigger", {"color": "0.55", "lw": 0.7}),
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
    ids = list(ids) if ids is not None else select_vehicles(list(pd.unique(events.vehicle)), None)
    col = vehicle_colours(ids)
    n = len(ids)
    fig = new_figure(12, 1.0 + 1.8 * n)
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
            mark_phases(ax, summary)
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
    ids = select_vehicles(list(by), ids)
    pairs = list(combinations(ids, 2))
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(pairs) <= 10 else "tab20"]
    fig = new_figure(12, 4.8)
    axs = fig.subplots(1, 2, sharex=True)
    lw = line_widths(len(pairs))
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
        mark_phases(ax, summary)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylab)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axs[1].set_ylim(bottom=min(safe_distance_m, lowest[0] if lowest[1] else 0.0) - 1.0)
    legend(fig, entries + [(f"safe distance (gap {safe_distance_m:g} m)",
                             {"color": "tab:red", "lw": 1.0, "ls": "--"})])
    fig.suptitle("Inter-vehicle distances (paper Fig. 8)", fontsize=11)
    return fig



def figures(run: "str | Path | RunData", vehicles: Sequence[str] | None = None,
            safe_distance_m: float = 0.0, background: pd.DataFrame | None = None
            ) -> dict[str, "Figure"]:
    """The figures of a run, by name (:data:`FIGURES`), without writing them;
    ``background``: vehicles drawn in grey in the snapshots (a SUMO run's traffic)."""
    d = read_run(run)
    ids = select_vehicles(d.ids, vehicles)
    s = d.summary
    return {
        "tracking": tracking_figure(d.vehicles, s, ids),
        "velocities": velocities_figure(d.vehicles, s, ids),
        "inputs": inputs_figure(d.vehicles, d.q_star, s, ids),
        "trigger_intervals": trigger_intervals_figure(d.events, ids, s),
        "distances": distances_figure(d.vehicles, d.footprint, safe_distance_m, s, ids),
        "snapshots": snapshots_figure(d.vehicles, d.footprint, ids=ids, anchor=d.anchor,
                                      background=background,
                                      road=road_lines(s if d.is_sumo else None)),
    }

