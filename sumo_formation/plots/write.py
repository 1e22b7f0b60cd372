"""Writing a run's figures into a folder: PNG with a palette (:func:`save_figure`) and
:func:`plot_run`, everything ``sumo-formation plot`` writes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..fileio import atomic_save
from .animation import animate
from .readers import RunData, fcd_road, is_sumo_run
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

