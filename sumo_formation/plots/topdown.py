"""Top-down views of the formation on the paper's four-lane road: the drawing
(:class:`RoadView`), background vehicles by time (:class:`Background`) and the
snapshots figure (cf. the paper's Fig. 3); :mod:`~sumo_formation.plots.animation` draws
its frames with the same view.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pandas as pd

from .readers import MAX_VEHICLES, RoadLines, paper_road, select_vehicles
from .style import new_figure, vehicle_colours

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


def footprint_boxes(x: np.ndarray, y: np.ndarray, length, width, anchor: str = "centre") -> np.ndarray:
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



def tracks(vehicles: pd.DataFrame, ids: Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sample times and x_m, y_m, ref_x_m, ref_y_m as (time, vehicle) arrays [s, m]
    (``vehicles.csv`` has one row per vehicle at every sample)."""
    v = vehicles[vehicles.vehicle.isin(ids)]
    order = {vid: k for k, vid in enumerate(ids)}
    v = v.assign(_k=v.vehicle.map(order)).sort_values(["time_s", "_k"], kind="stable")
    times = np.unique(v.time_s.to_numpy())
    return times, {c: v[c].to_numpy().reshape(times.size, len(ids))
                   for c in ("x_m", "y_m", "ref_x_m", "ref_y_m")}



def nearest_samples(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the sample nearest to each of ``t`` (sorted ``times``)."""
    idx = np.clip(np.searchsorted(times, t), 0, times.size - 1)
    prev = np.clip(idx - 1, 0, times.size - 1)
    return np.where(np.abs(times[prev] - t) <= np.abs(times[idx] - t), prev, idx)



def auto_window_m(x: np.ndarray) -> float:
    """View width: the formation's largest x spread plus 25 m, at least 50 m [m]."""
    return max(float(np.nanmax(np.nanmax(x, axis=1) - np.nanmin(x, axis=1))) + 25.0, 50.0)



class RoadView:
    """A road (``road``: :func:`~.readers.road_lines`; default the paper's four-lane road)
    on one Axes, with the formation's vehicles (filled,
    ``gid`` "vehicles"), their reference slots (dashed outlines, "references") and
    background vehicles (grey, "background") as PolyCollections updated in place.
    ``anchor``: where a position sits on its footprint (:func:`footprint_boxes`)."""

    def __init__(self, ax, ids: Sequence[str], x_range: tuple[float, float], window_m: float,
                 footprint: tuple[float, float], bg_footprint: tuple[float, float],
                 fontsize: float = 7, anchor: str = "centre", road: RoadLines | None = None):
        from matplotlib.collections import LineCollection, PolyCollection

        self.ax, self.window_m, self.anchor = ax, window_m, anchor
        self.footprint, self.bg_footprint = footprint, bg_footprint
        road = road or paper_road()
        col = vehicle_colours(ids)
        top, bottom = road.top, road.bottom
        x_lo, x_hi = x_range[0] - window_m, x_range[1] + window_m
        ax.set_facecolor("#5a8f3c")  # verge
        # dashed lane lines in data space (3 m every 12 m), so that they scroll with the view
        marks = np.arange(math.floor(x_lo / 12) * 12, x_hi, 12.0)
        if road.straight is not None:  # lines of constant y: across the whole view
            ax.axhspan(bottom, top, color="0.35", zorder=0)
            ax.hlines([top, bottom], x_lo, x_hi, color="white", lw=1.5, zorder=1)
            dashes = [((m, yl), (m + 3.0, yl)) for yl in road.straight[1:-1] for m in marks]
        else:  # the network's lanes as they lie in the road frame
            ax.add_collection(PolyCollection(list(road.surfaces), closed=True,
                                             facecolors="0.35", edgecolors="none", zorder=0))
            ax.add_collection(LineCollection(list(road.borders), colors="white",
                                             linewidths=1.5, zorder=1))
            dashes = [np.column_stack([xs, np.interp(xs, line[:, 0], line[:, 1])])
                      for line in road.lane_lines for m in marks
                      if line[0, 0] <= m and m + 3.0 <= line[-1, 0]
                      for xs in [np.linspace(m, m + 3.0, 4)]]
        self.dashes = LineCollection(dashes, colors="white", linewidths=1.2, zorder=1)
        ax.add_collection(self.dashes)
        # the dashes by where they start, for show() to hand Agg only those in view
        dashes = (np.asarray(dashes, dtype=float).reshape(len(dashes), -1, 2) if dashes
                  else np.zeros((0, 2, 2)))
        order = np.argsort(dashes[:, 0, 0], kind="stable")
        self._dash_segs, self._dash_x = dashes[order], dashes[order, 0, 0]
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
        ax.set_yticks(road.centres)
        ax.tick_params(labelsize=fontsize)

    def moving_artists(self) -> list:
        """What changes from one instant to the next, in drawing order: the road's
        lines and surfaces (in data space, they scroll with the view), the vehicles, their
        slots and labels, the x axis (its ticks follow the view) and the spines (drawn
        over the road where it meets the frame). The rest of the Axes (its face, the
        straight road's surface band, the y axis) stays put: an animation draws it once
        and blits these over it (:func:`~.animation.animate`)."""
        ax = self.ax
        arts = list(ax.collections) + list(self.labels) + [ax.xaxis] + list(ax.spines.values())
        return sorted(arts, key=lambda a: a.get_zorder())

    def show(self, x, y, rx, ry, bg: tuple[np.ndarray, ...] | None = None) -> None:
        """Draw one instant; ``bg``: (x, y) of the background vehicles, optionally with
        their lengths and widths (else ``bg_footprint``)."""
        length, width = self.footprint
        centre = float(np.nanmean(x)) - (length / 2 if self.anchor == "front" else 0.0)
        lo, hi = centre - self.window_m / 2, centre + self.window_m / 2
        self.ax.set_xlim(lo, hi)
        a, b = np.searchsorted(self._dash_x, (lo - 3.0, hi))
        self.dashes.set_segments(self._dash_segs[a:b])
        self.avs.set_verts(footprint_boxes(x, y, length, width, self.anchor))
        self.refs.set_verts(footprint_boxes(rx, ry, length, width, self.anchor))
        if bg is not None:
            size = bg[2:4] if len(bg) >= 4 else self.bg_footprint
            self.bg.set_verts(footprint_boxes(bg[0], bg[1], *size, self.anchor))
        else:
            self.bg.set_verts([])
        shift = -length / 2 if self.anchor == "front" else 0.0
        for lab, xi, yi in zip(self.labels, x, y):
            lab.set_position((xi + shift, yi + width / 2 + 0.2))



def road_height_m(road: RoadLines | None = None) -> float:
    """Height of a top-down view of ``road`` (default: the paper's) [m]."""
    return (road or paper_road()).height_m



class Background:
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
        j = int(nearest_samples(self.times, np.array([t]))[0])
        return self.groups[float(self.times[j])] if abs(self.times[j] - t) <= self.tol + 1e-9 \
            else None



def snapshots_figure(vehicles: pd.DataFrame, footprint: tuple[float, float],
                     times: Sequence[float] | None = None, ids: Sequence[str] | None = None,
                     window_m: float | None = None, anchor: str = "centre",
                     background: pd.DataFrame | None = None,
                     road: RoadLines | None = None) -> "Figure":
    """Top-down views of the formation at a few times (two columns, in reading order),
    like the stills of the paper's Fig. 3 (its 3D video): vehicles filled, their
    reference slots dashed, each view centred on the formation's mean x.

    ``times`` default: six, evenly from 0 to the last sample (0, 10, ..., 50 s for the
    paper). Each view shows the sample nearest to its time. ``anchor``: ``"centre"`` (the
    position is the footprint's centre) or ``"front"`` (its front-bumper centre, as in a
    SUMO run; :attr:`RunData.anchor`). ``background``: other vehicles drawn in grey, as
    :func:`animate` takes them (a SUMO run's traffic, :func:`fcd_road`). ``road``: the
    road drawn (:func:`~.readers.road_lines` of the run; default the paper's).
    """
    ids = select_vehicles(list(pd.unique(vehicles.vehicle)), ids)
    t_all, tr = tracks(vehicles, ids)
    if times is None:
        times = np.linspace(0.0, float(t_all[-1]), 6)
    idx = nearest_samples(t_all, np.asarray(times, dtype=float))
    window_m = window_m or auto_window_m(tr["x_m"])
    cols = 2 if len(idx) > 1 else 1
    rows = -(-len(idx) // cols)
    ax_h = 5.6 * road_height_m(road) / window_m  # 1 m = 1 m on ~5.6 in wide panels
    fig = new_figure(6.0 * cols, rows * (ax_h + 0.55) + 0.4)
    axs = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axs[len(idx):]:
        ax.set_visible(False)
    rng = (float(np.nanmin(tr["x_m"])), float(np.nanmax(tr["x_m"])))
    bg = Background(background)
    for ax, k in zip(axs, idx):
        view = RoadView(ax, ids, rng, window_m, footprint, footprint, anchor=anchor,
                        road=road)
        view.show(tr["x_m"][k], tr["y_m"][k], tr["ref_x_m"][k], tr["ref_y_m"][k],
                  bg.at(float(t_all[k])))
        ax.set_aspect("equal")
        ax.set_title(f"t = {t_all[k]:g} s", fontsize=9, loc="left", pad=2)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.set_xlabel("x [m]", fontsize=8, labelpad=1)
    fig.suptitle("The formation from above (cf. paper Fig. 3): filled vehicle, dashed "
                 "its reference slot" + (", grey: SUMO traffic" if bg else ""), fontsize=10)
    return fig

