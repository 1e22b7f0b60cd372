"""The top-down animation of a run, ``formation.mp4`` and ``formation.gif`` (cf. the
paper's Fig. 3)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from ..fileio import atomic_save
from .readers import RunData, fcd_road, read_run, road_lines, select_vehicles
from .style import new_figure, vehicle_colours
from .topdown import Background, RoadView, auto_window_m, nearest_samples, road_height_m, tracks

#: The animation's formats, by file suffix: H.264 MP4 (ffmpeg from the ``imageio-ffmpeg``
#: package) and GIF (Pillow).
FORMATS = ("mp4", "gif")

#: What ``sumo-formation plot --animate`` writes unless ``--format`` says otherwise.
DEFAULT_FORMAT = "mp4"

#: Frame width [px] and the figure's width [in]: the fonts are set in points on a
#: 12.8 in wide figure, so that at the default 1280 px (100 dpi) the clock is 19 px tall
#: and the captions 16 px; another ``width_px`` scales the frame as a whole.
WIDTH_PX, WIDTH_IN = 1280, 12.8


#: Most frames of an animation: 100,000 frames are 2.8 h of a run at 10 frames per second
#: (a 1280 px MP4 of about 10 GB); checked before the frames' times are made.
MAX_FRAMES = 100_000


class TooManyFrames(ValueError):
    """An animation of more than MAX_FRAMES frames was asked for."""


def frame_times(duration_s: float, every_s: float) -> np.ndarray:
    """Times of the animation's frames: 0, every_s, ... up to ``duration_s``, i.e.
    ``floor(duration_s / every_s) + 1`` frames (501 for 50 s at 0.1 s) [s]; more than
    MAX_FRAMES raise :class:`TooManyFrames`."""
    ratio = duration_s / every_s
    if not math.isfinite(ratio) or ratio + 1 > MAX_FRAMES:
        raise TooManyFrames(f"{duration_s:g} s at a frame every {every_s:g} s would be "
                            f"{ratio + 1:.3g} frames; at most {MAX_FRAMES}")
    n = int(math.floor(ratio + 1e-9)) + 1
    return np.arange(n) * every_s


def animation_paths(stem: str | Path, formats: str | Sequence[str] = "both") -> list[Path]:
    """The files of ``formats`` (``"mp4"``, ``"gif"``, ``"both"`` or a sequence of
    them) for ``stem`` (e.g. ``figures/formation``): ``[stem.mp4, stem.gif]`` for both."""
    names = list(FORMATS) if formats == "both" else [formats] if isinstance(formats, str) \
        else list(formats)
    bad = [f for f in names if f not in FORMATS]
    if bad or not names:
        raise ValueError(f"animation format {bad[0] if bad else names!r}: not one of "
                         f"{', '.join(FORMATS)} or both")
    stem = Path(stem)
    return [stem.with_name(f"{stem.name}.{f}") for f in FORMATS if f in names]


class _Mp4:
    """Frames piped as raw RGBA into ffmpeg (``imageio_ffmpeg.write_frames``): H.264,
    yuv420p (plays in browsers and presentation software), CRF 20, preset veryfast
    (a third of preset fast's time for a file as small: flat colours); ffmpeg encodes in its
    own process while the next frame is drawn."""

    def __init__(self, path: str, size: tuple[int, int], fps: float):
        import imageio_ffmpeg

        self.gen = imageio_ffmpeg.write_frames(
            path, size, pix_fmt_in="rgba", fps=fps, quality=None, macro_block_size=2,
            output_params=["-crf", "20", "-preset", "veryfast", "-movflags", "+faststart",
                           "-f", "mp4"])
        self.gen.send(None)

    def add(self, rgba: memoryview) -> None:
        self.gen.send(rgba)

    def close(self) -> None:
        self.gen.close()


#: The GIF's transparent index: one past the 64 colours of its palette.
TRANSPARENT = 64


class _Gif:
    """Frames quantized to one 64-colour palette and written to the GIF as they come (the
    memory a frame needs, whatever the length): each frame after the first holds only
    the rectangle of pixels that changed, its unchanged pixels transparent (index 64, an
    entry added to the palette), drawn over the one before: what Pillow's own writer
    does with all the frames in memory. The palette is made once, from the first frame and a swatch of each
    colour the view draws (a colour that enters later, e.g. SUMO's grey traffic, keeps
    its own entry). The file is written beside ``path`` and renamed into place by
    :meth:`close`; :meth:`abort` removes it."""

    def __init__(self, size: tuple[int, int], colours: Sequence, path: Path, fps: float):
        import os
        import tempfile

        self.size, self.colours, self.palette = size, colours, None
        self.path = Path(path)
        self.duration = int(round(1000.0 / fps))
        fd, self.tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp",
                                        dir=self.path.parent)
        self.fh = os.fdopen(fd, "wb")
        self.prev = None
        self.frames = 0

    def add(self, rgba: memoryview) -> None:
        from PIL import GifImagePlugin, Image

        im = Image.frombuffer("RGBA", self.size, rgba, "raw", "RGBA", 0, 1).convert("RGB")
        if self.palette is None:
            from matplotlib.colors import to_rgb

            w, h = self.size
            block = max(4, w // max(len(self.colours), 1))
            sheet = Image.new("RGB", (w, h + block), "white")
            sheet.paste(im, (0, 0))
            for j, c in enumerate(self.colours):
                rgb = tuple(int(round(255 * v)) for v in to_rgb(c))
                sheet.paste(rgb, (j * block % w, h + 0, j * block % w + block, h + block))
            self.palette = sheet.quantize(colors=64, method=Image.Quantize.FASTOCTREE,
                                          dither=Image.Dither.NONE)
        q = im.quantize(palette=self.palette, dither=Image.Dither.NONE)
        idx = np.asarray(q)
        if self.prev is None:
            # the palette and one entry more, for the transparent pixels of later frames
            self.colours_rgb = list(q.getpalette()[:3 * 64]) + [0, 0, 0]
            head_im = q.copy()
            head_im.putpalette(self.colours_rgb)
            head, _ = GifImagePlugin.getheader(head_im, info={"loop": 0, "optimize": False,
                                                              "duration": self.duration})
            self.fh.write(b"".join(head))
            part, box, extra = q, (0, 0), {}
        else:
            changed = idx != self.prev
            rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
            if rows.size:
                r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            else:  # nothing changed: one pixel, so that the frame keeps its time
                r0, r1, c0, c1 = 0, 1, 0, 1
            sub = np.where(changed[r0:r1, c0:c1], idx[r0:r1, c0:c1], TRANSPARENT)
            part = Image.fromarray(sub.astype(np.uint8), "P")
            part.putpalette(self.colours_rgb)
            box, extra = (c0, r0), {"transparency": TRANSPARENT}
        for chunk in GifImagePlugin.getdata(part, offset=box, duration=self.duration,
                                            optimize=False, **extra):
            self.fh.write(chunk)
        self.prev = idx
        self.frames += 1

    def close(self) -> None:
        """The trailer; the file renamed into place."""
        import os

        from ..fileio import UMASK

        self.fh.write(b";")
        self.fh.close()
        os.chmod(self.tmp, 0o666 & ~UMASK)
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        import os

        self.fh.close()
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass


class _Stamps:
    """Text drawn straight into a frame's pixels: rendered by FreeType through
    matplotlib's font cache (the figures' font), kept per string when ``keep``, and
    blended in at a pixel position. A matplotlib Text lays out and renders its string on
    every draw, with a good deal of Python around it: as Text artists the vehicle labels,
    the clock and the scrolling x axis's tick labels take most of a frame's time."""

    def __init__(self, fontsize: float, dpi: float):
        from matplotlib.font_manager import FontProperties, findfont, get_font

        self.font = get_font(findfont(FontProperties(size=fontsize)))
        self.fontsize, self.dpi = fontsize, dpi
        self.kept: dict[str, np.ndarray] = {}

    def coverage(self, text: str, keep: bool = True) -> np.ndarray:
        """Coverage of ``text`` in [0, 1], shape (rows, columns)."""
        img = self.kept.get(text)
        if img is None:
            from matplotlib.backends.backend_agg import get_hinting_flag

            f = self.font
            f.clear()
            f.set_size(self.fontsize, self.dpi)
            f.set_text(text, 0.0, flags=get_hinting_flag())
            f.draw_glyphs_to_bitmap(antialiased=True)
            img = np.asarray(f.get_image(), dtype=np.float32) / 255.0
            if keep:
                self.kept[text] = img
        return img

    def put(self, frame: np.ndarray, text: str, x: float, y: float, ha: str = "left",
            va: str = "bottom", rgb=(0, 0, 0), keep: bool = True) -> None:
        """Blend ``text`` into ``frame`` (RGBA rows from the top) with its ``ha`` side
        ("left", "center", "right") at display x and its ``va`` side ("bottom", "top")
        at display y (pixels from the bottom, as matplotlib's transforms give them)."""
        cover = self.coverage(text, keep)
        h, w = cover.shape
        rows, cols = frame.shape[:2]
        c0 = int(round(x)) - {"left": 0, "center": w // 2, "right": w}[ha]
        r0 = rows - int(round(y)) - (h if va == "bottom" else 0)
        r1, c1 = min(r0 + h, rows), min(c0 + w, cols)
        ra, ca = max(r0, 0), max(c0, 0)
        if r1 <= ra or c1 <= ca:
            return
        a = cover[ra - r0:r1 - r0, ca - c0:c1 - c0, None]
        patch = frame[ra:r1, ca:c1, :3]
        patch[...] = patch * (1.0 - a) + np.asarray(rgb, dtype=np.float32) * a


class _ScrollingXAxis:
    """The x axis of a view that follows the formation, drawn straight into the frame's
    pixels: tick marks every ``step`` metres (matplotlib's 3.5 pt, 0.8 pt wide) and their
    labels (:class:`_Stamps`, each rendered once). matplotlib's own axis lays out and
    renders every tick label anew on each frame, three quarters of a frame's time."""

    def __init__(self, ax, window_m: float, fontsize: float, dpi: float):
        from matplotlib.ticker import MaxNLocator

        vals = MaxNLocator(nbins=10, steps=[1, 2, 2.5, 5, 10]).tick_values(0.0, window_m)
        self.step = float(vals[1] - vals[0])
        self.decimals = max(0, -math.floor(math.log10(self.step) + 1e-9))
        self.ax = ax
        self.stamps = _Stamps(fontsize, dpi)
        self.tick_px = max(1, int(round(3.5 * dpi / 72)))
        self.pad_px = int(round(3.5 * dpi / 72))
        self.width_px = max(1, int(round(0.8 * dpi / 72)))

    def draw(self, frame: np.ndarray) -> None:
        """Ticks and labels below the Axes of ``frame`` (RGBA rows from the top)."""
        x0, x1 = self.ax.get_xlim()
        bx0, by0, bw, _ = self.ax.bbox.bounds
        top = frame.shape[0] - int(round(by0))  # the first row below the Axes
        for v in np.arange(math.ceil(x0 / self.step) * self.step, x1 + 1e-9, self.step):
            px = int(round(bx0 + (v - x0) / (x1 - x0) * bw))
            c0 = px - self.width_px // 2
            frame[top:top + self.tick_px, max(c0, 0):max(c0 + self.width_px, 0), :3] = 0
            self.stamps.put(frame, f"{v + 0.0:.{self.decimals}f}", px,
                            by0 - self.tick_px - self.pad_px, ha="center", va="top")


def animate(run_dir: "str | Path | RunData", out_path: "str | Path | Sequence[str | Path]",
            fps: float = 10, every_s: float = 0.1, background: pd.DataFrame | None = None,
            window_m: float | None = None, width_px: int = WIDTH_PX,
            background_footprint: tuple[float, float] | None = None,
            sumo_background: bool = True, start_s: float | None = None,
            end_s: float | None = None,
            progress: Callable[[float], None] | None = None) -> int:
    """Top-down animation of the formation on its road (cf. the paper's Fig. 3): a SUMO
    run's lanes from its network (:func:`road_lines`), else the paper's four-lane road.

    ``out_path``: one file or several (e.g. :func:`animation_paths`), each written from the
    same frames in the format its suffix names: ``.mp4`` (H.264 through the ffmpeg that
    the ``imageio-ffmpeg`` package ships) or ``.gif`` (Pillow, each frame quantized to 64
    colours as it is drawn).

    Each frame shows the recorded sample nearest to ``k * every_s``: the vehicles as
    filled footprint rectangles (``metrics.footprint_m``) in their figure colours, their
    reference slots as dashed outlines, ``background`` vehicles (columns time_s, vehicle,
    x_m, y_m, paper frame, optionally length_m and width_m; e.g. SUMO traffic) in grey,
    each at its sample nearest in time (within half the larger of ``every_s`` and the
    background's sampling step, else not drawn), and the time. The view follows the
    formation's mean x over ``window_m`` (default: the formation's largest x spread plus
    25 m, at least 50 m). Frames are ``width_px`` wide (default 1280; the layout scales
    with it), their height even (H.264's 4:2:0).

    Drawing: what does not move (the frame, the verge, a straight road's surface, the y
    axis, the legend) is drawn once; each frame restores that, draws only what moves
    (:meth:`RoadView.moving_artists`) onto Agg's buffer (blitting) and stamps the text
    that changes into it (the clock, the vehicles' labels, the scrolling x axis:
    :class:`_Stamps`, :class:`_ScrollingXAxis`); the buffer goes to the writers as it
    is, without a copy for the MP4. ``progress``: called with the share of frames done
    after each frame.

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
    paths = [Path(out_path)] if isinstance(out_path, (str, Path)) else [Path(p) for p in out_path]
    kinds = [p.suffix.lower().lstrip(".") for p in paths]
    bad = [p for p, k in zip(paths, kinds) if k not in FORMATS]
    if bad or not paths:
        raise ValueError(f"{bad[0] if bad else out_path}: an animation is "
                         f"{' or '.join('.' + f for f in FORMATS)}")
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
    dpi = width_px / WIDTH_IN
    # margins in inches around an axes box with the road's aspect, 1 m = 1 m; the height
    # rounded to an even number of pixels
    width_in, left, right, below, above = WIDTH_IN, 0.75, 0.15, 0.62, 0.42
    ax_h = (width_in - left - right) * road_height_m(road) / window_m
    height_px = 2 * int(round((ax_h + below + above) * dpi / 2))
    height_in = height_px / dpi
    ax_h = height_in - below - above
    fig = new_figure(width_in, height_in, dpi=dpi)
    fig.set_layout_engine(None)
    ax = fig.add_axes((left / width_in, below / height_in, (width_in - left - right) / width_in,
                       ax_h / height_in))
    view = RoadView(ax, ids, (float(np.nanmin(tr["x_m"])), float(np.nanmax(tr["x_m"]))),
                    window_m, d.footprint, background_footprint or d.footprint,
                    fontsize=11, anchor=d.anchor, road=road)
    # the x axis follows the view: drawn into each frame by _ScrollingXAxis; its label
    # stays put below it
    ax.xaxis.set_visible(False)
    xaxis = _ScrollingXAxis(ax, window_m, 11, dpi)
    fig.text((left + (width_in - left - right) / 2) / width_in, 0.05 / height_in, "x [m]",
             fontsize=11, ha="center", va="bottom")
    ax.set_ylabel("y [m]", fontsize=11, labelpad=2)
    # the clock and the vehicles' labels change every frame: stamped (_Stamps)
    clock, clock_at = _Stamps(14, dpi), ax.transAxes.transform((0.004, 1.04))
    tags = _Stamps(11, dpi)
    ax.text(0.996, 1.04, "filled: vehicle, dashed: reference slot"
            + (", grey: SUMO traffic" if bg else ""), transform=ax.transAxes,
            fontsize=12, ha="right", va="bottom", color="0.25")
    # enough decimals that distinct samples print differently: no two frames are identical
    # (Pillow would merge them into one)
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))

    labels = set(view.labels)
    moving = [a for a in view.moving_artists() if a not in labels]
    for lab in view.labels:
        lab.set_visible(False)
    for a in moving:
        a.set_animated(True)
    canvas = fig.canvas
    canvas.draw()  # the still parts only (animated artists are left out)
    still = canvas.copy_from_bbox(fig.bbox)
    renderer = canvas.get_renderer()
    size = (int(renderer.width), int(renderer.height))

    for folder in {p.parent for p in paths}:
        folder.mkdir(parents=True, exist_ok=True)
    colours = list(vehicle_colours(ids).values()) + [
        "0.75", "0.2", "0.35", "#5a8f3c", "white", "black", "0.25"]  # RoadView's, captions
    gif = _Gif(size, colours, paths[kinds.index("gif")], fps) if "gif" in kinds else None

    def render(mp4_path: str | None) -> None:
        mp4 = _Mp4(mp4_path, size, fps) if mp4_path is not None else None
        try:
            for n, k in enumerate(idx):
                view.show(tr["x_m"][k], tr["y_m"][k], tr["ref_x_m"][k], tr["ref_y_m"][k],
                          bg.at(float(times[k])))
                canvas.restore_region(still)
                for a in moving:
                    a.draw(renderer)
                frame = np.asarray(canvas.buffer_rgba())
                xaxis.draw(frame)
                spots = ax.transData.transform([lab.get_position() for lab in view.labels]) \
                    if view.labels else ()
                for lab, (px, py) in zip(view.labels, spots):
                    if math.isfinite(px) and math.isfinite(py):
                        tags.put(frame, lab.get_text(), px, py, ha="center", va="bottom",
                                 rgb=(255, 255, 255))
                clock.put(frame, f"t = {times[k]:.{decimals}f} s" if t0 is None else
                          f"t = {times[k]:.{decimals}f} s   "
                          f"(SUMO {t0 + times[k]:.{decimals}f} s)", *clock_at, keep=False)
                rgba = canvas.buffer_rgba()
                if mp4 is not None:
                    mp4.add(rgba)
                if gif is not None:
                    gif.add(rgba)
                if progress is not None:
                    progress((n + 1) / len(idx))
        finally:
            if mp4 is not None:
                mp4.close()

    try:
        if "mp4" in kinds:
            atomic_save(paths[kinds.index("mp4")], render)
        else:
            render(None)
    except BaseException:
        if gif is not None:
            gif.abort()
        raise
    if gif is not None:
        gif.close()
    return len(idx)
