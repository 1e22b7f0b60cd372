"""Figures of a run with formations in the demand (``[formations]``, sumo/formations/demand.py):

=====================  ==================================================================
``spacetime.png``      every vehicle's trajectory along the main route, shaded by its
                       speed, with the formations' vehicles drawn over it in colour
                       (needs ``sumo.fcd_all = true``, else the formations alone)
``stations.png``       speed and flow at each E1 station per 60 s interval (flow.csv)
``formations.png``     each formation's travel time, time loss and peak lateral speed
                       against its entry time (formations.csv)
=====================  ==================================================================

Lines: ``"F<k> x_m"`` (a formation's first vehicle's route position against
``time_s``), ``"station <k> speed_mps"`` / ``"station <k> flow_vph"``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .readers import RunFolderError, road_frame
from .style import new_figure
from .write import make_folder, remove_made, save_figure


def is_traffic_run(run_dir: str | Path) -> bool:
    """A run folder of formations in the demand (it holds formations.csv)."""
    return (Path(run_dir) / "formations.csv").is_file()


def _read(path: Path, columns: list[str]) -> pd.DataFrame:
    try:
        df = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise RunFolderError(path, f"cannot be read as a table ({exc})") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise RunFolderError(path, f"lacks the column(s) {', '.join(missing)}")
    return df


def read_fcd_road(run_dir: Path, summary: dict) -> pd.DataFrame:
    """sumo/fcd.xml along the run's main route: time_s (the formation clock), vehicle,
    x_m (route position from road.start_m), y_m, speed_mps."""
    from ..sumo.detectors import read_fcd

    path = run_dir / "sumo" / "fcd.xml"
    if not path.is_file():
        raise RunFolderError(path, "missing")
    try:
        fcd = read_fcd(path)
    except Exception as exc:  # noqa: BLE001 - a damaged SUMO output: one line
        raise RunFolderError(path, f"not a complete SUMO output ({' '.join(str(exc).split())})"
                             ) from None
    frame = road_frame(summary)
    s, d = frame.to_road(fcd.x_m.to_numpy(), fcd.y_m.to_numpy())
    t0 = float(summary["sumo"]["sumo_start_s"])
    return pd.DataFrame({"time_s": (fcd.time_s - t0).round(6).to_numpy(),
                         "vehicle": fcd.id.to_numpy(), "x_m": np.asarray(s),
                         "y_m": np.asarray(d), "speed_mps": fcd.speed_mps.to_numpy()})


def spacetime_figure(fcd: pd.DataFrame, formations: pd.DataFrame, summary: dict):
    """Space-time diagram: background as points shaded by speed, formations in colour."""
    from matplotlib.colors import LinearSegmentedColormap, Normalize

    owned = fcd.vehicle.str.match(r"^F\d+\.\d+$")
    bg, own = fcd[~owned], fcd[owned]
    fig = new_figure(12, 6.5)
    ax = fig.add_subplot(1, 1, 1)
    if len(bg):
        greys = LinearSegmentedColormap.from_list("speed_grey", ["0.0", "0.78"])
        sc = ax.scatter(bg.time_s, bg.x_m, c=bg.speed_mps, s=1.0, cmap=greys,
                        norm=Normalize(0, max(float(bg.speed_mps.max()), 5.0)),
                        rasterized=True, linewidths=0, label="background")
        fig.colorbar(sc, ax=ax, label="background speed [m/s] (dark: slow)", pad=0.01)
    import matplotlib

    colours = matplotlib.colormaps["tab10"]
    for k, (fid, g) in enumerate(own.assign(f=own.vehicle.str.split(".").str[0])
                                 .groupby("f", sort=False)):
        first = g[g.vehicle == f"{fid}.0"].sort_values("time_s")
        ax.plot(first.time_s, first.x_m, color=colours(k % 10), lw=1.4, label=f"{fid} x_m")
        rest = g[g.vehicle != f"{fid}.0"]
        ax.scatter(rest.time_s, rest.x_m, color=colours(k % 10), s=0.6, rasterized=True)
    for st in summary.get("scenario", {}).get("detectors", {}).get("stations_m", []):
        x = st - float(summary["scenario"]["road"]["start_m"])
        ax.axhline(x, color="tab:blue", lw=0.6, ls=":")
    n = len(formations)
    done = int((formations.status == "left").sum()) if n else 0
    ax.set_title(f"{summary.get('scenario', {}).get('name', '')} space-time: {n} formations "
                 f"({done} completed), background shaded by speed")
    ax.set_xlabel("time since the warm-up [s]")
    ax.set_ylabel("route position [m]")
    ax.grid(alpha=0.3)
    return fig


def stations_figure(flow: pd.DataFrame):
    fig = new_figure(12, 6)
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax1)
    for st, g in flow.groupby("station"):
        per = g.groupby("begin_s").agg(flow=("flow_vph", "sum"))
        spd = g[g.speed_mps >= 0].groupby("begin_s").apply(
            lambda h: np.average(h.speed_mps, weights=h.flow_vph) if h.flow_vph.sum() > 0
            else np.nan, include_groups=False)
        label = f"station {int(st)}"
        ax1.plot(spd.index, spd.to_numpy(), label=f"{label} speed_mps")
        ax2.plot(per.index, per["flow"].to_numpy(), label=f"{label} flow_vph")
    ax1.set_ylabel("speed [m/s]")
    ax2.set_ylabel("flow, all lanes [veh/h]")
    ax2.set_xlabel("interval start since the warm-up [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=4)
    return fig


def formations_figure(formations: pd.DataFrame):
    fig = new_figure(12, 7)
    keys = (("travel_time_s", "travel time [s]"), ("time_loss_s", "time loss [s]"),
            ("peak_lateral_speed_mps", "peak lateral speed [m/s]"))
    for k, (col, label) in enumerate(keys):
        ax = fig.add_subplot(len(keys), 1, k + 1)
        for origin, g in formations.groupby("origin"):
            ax.plot(g.entered_s, g[col], "o", ms=3, label=f"{origin} {col}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.axes[-1].set_xlabel("entry time since the warm-up [s]")
    return fig


def traffic_figures(run_dir: str | Path, out_dir: str | Path | None = None, *,
                    warn=None, without_fcd: str | None = None) -> list[Path]:
    """Write the figures of a run with formations in the demand (see the module notes).
    ``without_fcd``: why the run has no ``sumo/fcd.xml`` (a sweep's case); then
    spacetime.png is left out, said through ``warn``, instead of refusing the run. The
    folders made for the figures are removed again if drawing fails before they hold
    anything."""
    d = Path(run_dir)
    try:
        summary = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise RunFolderError(d / "summary.json", f"cannot be read ({exc})") from None
    formations = _read(d / "formations.csv", ["formation", "entered_s", "status"])
    flow = _read(d / "flow.csv", ["station", "begin_s", "flow_vph", "speed_mps"])
    fcd = None
    fcd_file = d / "sumo" / "fcd.xml"
    if without_fcd is not None and not fcd_file.exists():
        if warn is not None:
            warn(f"{fcd_file}: missing ({without_fcd}): spacetime.png not drawn (the "
                 "space-time diagram is drawn from it)")
    else:
        fcd = read_fcd_road(d, summary)
    out = Path(out_dir) if out_dir is not None else d / "figures"
    made = make_folder(out)
    try:
        written = []
        if fcd is not None:
            written.append(save_figure(spacetime_figure(fcd, formations, summary),
                                       out / "spacetime.png"))
        written += [save_figure(stations_figure(flow), out / "stations.png"),
                    save_figure(formations_figure(formations), out / "formations.png")]
    except BaseException:
        remove_made(made)
        raise
    return written
