"""What every figure of :mod:`sumo_formation.plots` shares: the Agg canvas
(:func:`new_figure`, no pyplot state), vehicle colours, line widths, legends below the
panels, the phase marks, the paper's lanes and :func:`plotted_lines` to read a figure back.

matplotlib is imported lazily, inside the functions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

#: Lane centres and lane lines of the paper's road, paper frame [m].
LANE_CENTRES_M = (5.0, 0.0, -5.0, -10.0)

LANE_LINES_M = (7.5, 2.5, -2.5, -7.5, -12.5)

AXIS_NAMES = {"x": "longitudinal", "y": "lateral"}

DPI = 100



def new_figure(width_in: float, height_in: float, dpi: int = DPI) -> "Figure":
    """A Figure on the Agg canvas: renders without a display and touches no pyplot state."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig



def vehicle_colours(ids: Sequence[str]) -> dict[str, Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(ids) <= 10 else "tab20"]
    return {vid: cmap(k % cmap.N) for k, vid in enumerate(ids)}



def legend(fig: "Figure", entries) -> None:
    """One legend below the panels, from proxy artists (not added to any axes):
    ``entries`` ``(label, Line2D style)``."""
    from matplotlib.lines import Line2D

    fig.legend([Line2D([], [], **style) for _, style in entries], [lab for lab, _ in entries],
               loc="outside lower center", ncols=len(entries), frameon=False, fontsize=8.5)



def legend_rows(fig: "Figure", entries, ncols: int) -> None:
    from matplotlib.lines import Line2D

    fig.legend([Line2D([], [], **style) for _, style in entries], [lab for lab, _ in entries],
               loc="outside lower center", ncols=ncols, frameon=False, fontsize=8.5)



def line_widths(n: int, widest: float = 2.6, narrowest: float = 1.0) -> np.ndarray:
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



def mark_phases(ax, summary: dict | None) -> None:
    """Faint vertical lines at the formation switches and leader segment starts within
    the simulated time."""
    if not summary:
        return
    sc = summary["scenario"]
    end = float(summary.get("simulated_time_s", sc["duration_s"]))
    ts = {float(f["t_s"]) for f in sc["formation"]} | {float(s["t_start_s"]) for s in sc["leader"]}
    for t in sorted(t for t in ts if 0.0 < t <= end):
        ax.axvline(t, color="0.75", lw=0.8, ls=":", zorder=0)
    # a smooth formation transition (transition_s): the span its offsets move over, shaded
    for f in sc["formation"]:
        t0, length = float(f["t_s"]), float(f.get("transition_s", 0.0) or 0.0)
        if length > 0.0 and t0 < end:
            ax.axvspan(t0, min(t0 + length, end), color="0.75", alpha=0.2, lw=0, zorder=0)

