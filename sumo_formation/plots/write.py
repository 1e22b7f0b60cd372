"""Writing a run's figures into a folder: PNG with a palette (:func:`save_figure`) and
:func:`plot_run`, everything ``sumo-formation plot`` writes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

from ..fileio import atomic_save
from .animation import DEFAULT_FORMAT, animate, animation_paths
from .readers import RunData, RunFolderError, SumoData, fcd_road, is_sumo_run, read_run
from .run import figures
from .style import DPI
from .sumo import sumo_figures
from .table import trigger_table, write_trigger_table

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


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



def plot_run(run_dir: "str | Path | RunData", out_dir: str | Path | None = None, *,
             comparison_dir: "str | Path | RunData | None" = None,
             animation: "bool | str | Sequence[str]" = False,
             vehicles: Sequence[str] | None = None, safe_distance_m: float = 0.0,
             dpi: int = DPI, warn: Callable[[str], None] | None = None,
             without_fcd: str | None = None,
             progress: Callable[[float], None] | None = None) -> list[Path]:
    """Write the run's figures (PNG), the trigger table (Markdown and CSV) and, with
    ``animation``, the animation into ``out_dir`` (default ``run_dir/figures``):
    ``True`` for :data:`~.animation.DEFAULT_FORMAT`, else ``"mp4"``, ``"gif"``, ``"both"``
    (:func:`~.animation.animation_paths`); ``progress`` is called with its share of
    frames done (:func:`animate`).

    A SUMO run (:func:`is_sumo_run`) adds ``flow.png``, ``spacetime.png``, ``ttc.png`` and,
    with the supervisor, ``supervisor.png`` (:func:`sumo_figures`); its animation draws
    SUMO's traffic in grey. ``sumo/fcd.xml`` is parsed once for both.

    Every file is read and checked before anything is written (a damaged folder raises
    :class:`~.readers.RunFolderError`, so does an ``out_dir`` that is a file or lies
    under one); each figure is written atomically, and the folders made for the output
    are removed again if the plotting fails before they hold anything. ``warn`` is
    called with each line of what was dropped reading a run that ended early
    (:attr:`RunData.notes`).

    ``without_fcd``: why a SUMO run has no ``sumo/fcd.xml`` (a sweep's case: the sweep
    deletes it unless the study keeps it). The figures that need it are then left out and
    said through ``warn`` (``spacetime.png``; the snapshots and the animation are drawn
    without the traffic) instead of refusing the run.

    Returns the written paths.
    """
    d = read_run(run_dir)
    comp = read_run(comparison_dir) if comparison_dir is not None else None
    notes = list(d.notes) + (list(comp.notes) if comp is not None else [])
    fcd = background = sd = None
    if d.is_sumo and d.run_dir is not None and is_sumo_run(d.run_dir):
        sd = SumoData.read(d.run_dir, d.summary)
        notes += sd.notes
        fcd_file = d.run_dir / "sumo" / "fcd.xml"
        if without_fcd is not None and not fcd_file.exists():
            notes.append(f"{fcd_file}: missing ({without_fcd}): spacetime.png not drawn (the "
                         "space-time diagram is drawn from it); snapshots.png"
                         + (" and the animation show" if animation else " shows")
                         + " the formation without the background traffic")
        else:
            fcd = fcd_road(d.run_dir, d.summary, d.ids, notes=notes)
            background = fcd[~fcd.formation]
    if out_dir is None and d.run_dir is None:
        raise ValueError("a run in memory needs out_dir")
    out = Path(out_dir) if out_dir is not None else d.run_dir / "figures"
    for line in notes:
        if warn is not None:
            warn(line)
    made = make_folder(out)
    try:
        written = [save_figure(fig, out / f"{name}.png", dpi)
                   for name, fig in figures(d, vehicles, safe_distance_m, background).items()]
        written += write_trigger_table(trigger_table(d, comp), out)
        if sd is not None:
            written += [save_figure(fig, out / f"{name}.png", dpi)
                        for name, fig in sumo_figures(d, vehicles, fcd, sd,
                                                      spacetime=fcd is not None).items()]
        if animation:
            movie = animation_paths(out / "formation",
                                    DEFAULT_FORMAT if animation is True else animation)
            animate(d, movie, background=background, progress=progress)
            written += movie
    except BaseException:
        remove_made(made)
        raise
    return written



def remove_made(made: list[Path]) -> None:
    """Remove the folders :func:`make_folder` made (the deepest first), as far as they are
    still empty: a figure run that failed leaves no empty folder behind."""
    for folder in made:
        try:
            folder.rmdir()
        except OSError:
            break


def make_folder(out: str | Path) -> list[Path]:
    """Make the folder ``out`` (and its parents); the folders made, the deepest first.
    :class:`~.readers.RunFolderError` if ``out`` or a parent is a file, or the folder
    cannot be made."""
    out = Path(out)
    missing = []
    p = out
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        what = "exists and is not a folder" if p == out else f"{p} is a file, not a folder"
        raise RunFolderError(out, f"cannot write the figures there: {what}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunFolderError(out, f"cannot make the folder ({exc.strerror or exc})") from None
    return missing
