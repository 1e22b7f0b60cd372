"""Figures of a SUMO run from SUMO's measurements: flow and speed at the detector
stations, the space-time diagram, the time to collision and the supervisor.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pandas as pd

from .readers import RunData, SumoData, fcd_road, read_run, road_frame, select_vehicles
from .style import legend, legend_rows, mark_phases, new_figure, vehicle_colours

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

#: Figures a SUMO run adds (``supervisor`` only with ``supervisor.csv``).
SUMO_FIGURES = ("flow", "spacetime", "ttc", "supervisor")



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
    fig = new_figure(12, 6.4)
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
    legend_rows(fig, entries, ncols=2)
    fig.suptitle("Traffic at the detector stations (SUMO E1 induction loops); the formation "
                 "itself is counted when it passes", fontsize=11)
    return fig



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
    ids = select_vehicles(list(pd.unique(form.vehicle)), ids)
    col = vehicle_colours(ids)
    bg = f[~f.formation]
    seg, speed, lane = _segments(bg, step)
    vmax = max(5.0 * math.ceil(float(np.nanmax(speed)) / 5.0), 5.0) if speed.size else 40.0
    greys = LinearSegmentedColormap.from_list("speed_grey", ["0.0", "0.72"])
    norm = Normalize(0.0, vmax)
    n_lanes = int(max(fcd.lane.max() + 1, 1))
    t_end = float(f.time_s.max())

    fig = new_figure(12, 9.6)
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
    legend(fig, [(vid, {"color": col[vid], "lw": 2.0,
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
    fig = new_figure(12, 4.9)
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
    legend_rows(fig, [(names[k], {"color": style[k][0], "ls": style[k][1], "lw": style[k][2]})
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
    fig = new_figure(12, 6.6)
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
        mark_phases(a, summary)
        a.grid(alpha=0.3)
        a.set_xlim(0.0, end)
    legend(fig, [("nominal leader", {"color": "0.2", "lw": 2.4}),
                  ("governed leader", {"color": "tab:red", "lw": 1.1})]
            + [(k, {"color": c, "lw": 6}) for k, c in colours.items()])
    fig.suptitle("The supervisor: governed leader and held lane changes "
                 "(leader.csv, supervisor.csv)", fontsize=11)
    return fig



def sumo_figures(run: "str | Path | RunData", vehicles: Sequence[str] | None = None,
                 fcd: pd.DataFrame | None = None, sumo: SumoData | None = None,
                 spacetime: bool = True) -> dict[str, "Figure"]:
    """The figures of a SUMO run (:data:`SUMO_FIGURES`), by name, without writing them;
    ``fcd``: :func:`fcd_road` of the run, ``sumo``: its :class:`SumoData`, if already
    read; ``spacetime=False``: without the space-time diagram (and without reading
    ``sumo/fcd.xml``, which only it needs)."""
    d = read_run(run)
    if d.run_dir is None:
        raise ValueError("the SUMO figures need the run folder (RunData.read)")
    sd = sumo if sumo is not None else SumoData.read(d.run_dir, d.summary)
    ids = select_vehicles(d.ids, vehicles)
    out = {"flow": flow_figure(sd.flow, d.summary, d.vehicles)}
    if spacetime:
        fcd = fcd if fcd is not None else fcd_road(d.run_dir, d.summary, d.ids)
        out["spacetime"] = spacetime_figure(fcd, d.summary, ids, collisions=sd.collisions)
    out["ttc"] = ttc_figure(sd.conflicts, sd.spacing, d.summary, d.ids)
    if sd.supervisor is not None and sd.leader is not None:
        out["supervisor"] = supervisor_figure(sd.leader, sd.supervisor, d.summary)
    return out

