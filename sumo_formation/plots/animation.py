"""The top-down animation of a run, ``formation.gif`` (cf. the paper's Fig. 3)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..fileio import atomic_save
from .readers import RunData, fcd_road, read_run, road_lines, select_vehicles
from .style import new_figure
from .topdown import Background, RoadView, auto_window_m, nearest_samples, road_height_m, tracks


def frame_times(duration_s: float, every_s: float) -> np.ndarray:
    """Times of the animation's frames: 0, every_s, ... up to ``duration_s``, i.e.
    ``floor(duration_s / every_s) + 1`` frames (501 for 50 s at 0.1 s) [s]."""
    n = int(math.floor(duration_s / every_s + 1e-9)) + 1
    return np.arange(n) * every_s



def animate(run_dir: "str | Path | RunData", out_path: str | Path, fps: float = 10,
            every_s: float = 0.1, background: pd.DataFrame | None = None,
            window_m: float | None = None, dpi: int = 80,
            background_footprint: tuple[float, float] | None = None,
            sumo_background: bool = True, start_s: float | None = None,
            end_s: float | None = None) -> int:
    """Top-down GIF of the formation on its road (cf. the paper's Fig. 3): a SUMO run's
    lanes from its network (:func:`road_lines`), else the paper's four-lane road.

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

    d = read_run(run_dir)
    ids = select_vehicles(d.ids, None)
    times, tr = tracks(d.vehicles, ids)
    step = float(np.min(np.diff(times))) if times.size > 1 else 1.0
    if every_s < step - 1e-9:
        raise ValueError(f"every_s = {every_s:g} s is finer than the recorded samples ({step:g} s)")
    first = float(times[0]) if start_s is None else max(float(start_s), float(times[0]))
    last = float(times[-1]) if end_s is None else min(float(end_s), float(times[-1]))
    if last < first:
        raise ValueError(f"empty time span {start_s}..{end_s} s")
    idx = nearest_samples(times, first + frame_times(last - first, every_s))
    t0 = None
    if d.is_sumo:
        t0 = float(d.summary["sumo"]["sumo_start_s"])
        if background is None and sumo_background and d.run_dir is not None \
                and (d.run_dir / "sumo" / "fcd.xml").is_file():
            fcd = fcd_road(d.run_dir, d.summary, d.ids)
            background = fcd[~fcd.formation & (fcd.time_s >= times[0] - 1e-9)
                             & (fcd.time_s <= times[-1] + 1e-9)]
    bg = Background(background, every_s)

    road = road_lines(d.summary if d.is_sumo else None)
    window_m = window_m or auto_window_m(tr["x_m"])
    # margins in inches around an axes box with the road's aspect, 1 m = 1 m
    width_in, left, right, below, above = 8.0, 0.5, 0.1, 0.42, 0.28
    ax_h = (width_in - left - right) * road_height_m(road) / window_m
    height_in = ax_h + below + above
    fig = new_figure(width_in, height_in, dpi=dpi)
    fig.set_layout_engine(None)
    ax = fig.add_axes((left / width_in, below / height_in, (width_in - left - right) / width_in,
                       ax_h / height_in))
    view = RoadView(ax, ids, (float(np.nanmin(tr["x_m"])), float(np.nanmax(tr["x_m"]))),
                     window_m, d.footprint, background_footprint or d.footprint,
                     anchor=d.anchor, road=road)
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

