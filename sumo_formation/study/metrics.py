"""Measuring a study case: what its SUMO run left behind as the same metrics for every
variant (:class:`~sumo_formation.study.variants.VariantRun` -> :func:`measure`).

:func:`measure` turns SUMO's outputs of any variant into the same metrics (units in the
names, window ``[T0, T0 + duration]``):

``throughput_vph``
    vehicles that passed the E1 loops of the throughput station (all lanes) in the
    window, per hour [veh/h];
``bg_mean_speed_mps``
    space-mean speed of the background vehicles in the window: the sum of their speeds
    over every SUMO step in the window over the number of vehicle-steps (fcd.xml) [m/s];
``bg_time_loss_s``, ``bg_time_loss_per_veh_s``
    tripinfo ``timeLoss`` plus ``departDelay`` summed over (and averaged per vehicle of)
    the background vehicles still on the road or waiting to enter at ``T0`` or
    departing before the end (``bg_vehicles``; the removed ones excluded), accumulated
    up to their arrival or the end of the run [s]. The part accrued before ``T0`` is the
    same in every variant, so paired differences measure the loss after ``T0``;
``conflicts_ttc_lt_<x>s``
    SSM conflicts (every vehicle carries an SSM device) with a minimum TTC below x s
    reached in the window; the two records of a pair that SSM writes from each side are
    merged into one conflict;
``collisions``
    SUMO's collisions in the window;
``tracking_rms_m``
    formation only: RMS over samples and vehicles of the position error norm of
    ``vehicles.csv`` (the position minus the reference the controller tracks) [m];
``trigger_savings_pct``
    formation only: mean over vehicles of ``triggers.csv`` ``rate_pct`` (axis ``both``) [%].
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:  # the run to measure; only its fields are read
    from .variants import VariantRun

DEFAULT_TTC_THRESHOLDS_S = (1.5, 3.0)


@dataclass(frozen=True)
class MetricsConfig:
    """What :func:`measure` counts.

    Attributes
    ----------
    throughput_station_m : float or None
        Route position of the E1 station whose flow is the throughput [m]; one of
        ``detectors.stations_m``; None: the last station.
    ttc_thresholds_s : tuple of float
        A conflict count per threshold: SSM conflicts with min TTC below it [s]; at most
        ``sumo.ssm_ttc_s`` (SSM records nothing above it).
    """

    throughput_station_m: float | None = None
    ttc_thresholds_s: tuple[float, ...] = DEFAULT_TTC_THRESHOLDS_S

    def conflict_names(self) -> list[str]:
        return [f"conflicts_ttc_lt_{t:g}s" for t in self.ttc_thresholds_s]

    def headline(self) -> list[str]:
        """Names of the headline metrics, in table order."""
        return (["throughput_vph", "bg_mean_speed_mps", "bg_time_loss_s",
                 "bg_time_loss_per_veh_s"] + self.conflict_names()
                + ["collisions", "tracking_rms_m", "trigger_savings_pct"])


class TrafficMetricsConfig(MetricsConfig):
    """:class:`MetricsConfig` of a study of formations in the demand (every variant of
    kind ``traffic``): the same settings, the traffic engineer's headline."""

    def headline(self) -> list[str]:
        return (["throughput_vph", "travel_time_per_veh_s", "time_loss_per_veh_s",
                 "formation_time_loss_per_veh_s", "speed_drops", "speed_std_mps",
                 "co2_g_per_km", "nox_g_per_km", "fuel_g_per_km"] + self.conflict_names()
                + ["collisions", "collisions_own"])


class ChannelMetricsConfig(MetricsConfig):
    """:class:`MetricsConfig` of a channel study (``metrics.headline = "channel"``,
    docs/channel.md): the formation's tracking, gaps and safety, and what its messages
    cost and how old its leader information was."""

    def headline(self) -> list[str]:
        return (["tracking_rms_m", "error_p95_m", "min_gap_m", "barrier_steps",
                 "collisions", "collisions_own", "input_msgs_per_s",
                 "broadcast_delivered_pct", "age_p95_s", "fallback_s"]
                + self.conflict_names())


class ChannelTrafficMetricsConfig(MetricsConfig):
    """:class:`MetricsConfig` of a channel study of formations in the demand
    (``metrics.headline = "channel"``, every variant of kind ``traffic``): the traffic's
    throughput and travel times, the formations' smallest gap and safety, and their
    channel's figures."""

    def headline(self) -> list[str]:
        return (["throughput_vph", "travel_time_per_veh_s", "formation_time_loss_per_veh_s",
                 "speed_drops", "min_gap_m", "collisions", "collisions_own",
                 "input_msgs_per_s", "broadcast_delivered_pct", "age_p95_s", "fallback_s"]
                + self.conflict_names())


#: Units of the headline metrics, for tables and plot axes.
UNITS = {"throughput_vph": "veh/h", "bg_mean_speed_mps": "m/s", "bg_time_loss_s": "s",
         "bg_time_loss_per_veh_s": "s", "collisions": "", "tracking_rms_m": "m",
         "trigger_savings_pct": "%", "travel_time_per_veh_s": "s", "time_loss_per_veh_s": "s",
         "formation_time_loss_per_veh_s": "s", "speed_drops": "", "speed_std_mps": "m/s",
         "co2_g_per_km": "g/km", "nox_g_per_km": "g/km", "fuel_g_per_km": "g/km",
         "collisions_own": "", "error_p95_m": "m", "min_gap_m": "m", "barrier_steps": "",
         "input_msgs_per_s": "1/s", "broadcast_delivered_pct": "%", "age_p95_s": "s",
         "fallback_s": "s"}


_TIMESTEP_RE = re.compile(rb'<timestep time="([^"]+)"')
_VEHICLE_RE = re.compile(rb'<vehicle id="([^"]+)"[^>]*? speed="([^"]+)"')


def fcd_window(path: Path, t0: float, t_end: float, exclude: set[str]
               ) -> tuple[str, float, int]:
    """From fcd.xml: the SHA-256 of every timestep before ``t0`` (the warm-up, byte for
    byte), and the mean speed [m/s] and number of vehicle-steps of the vehicles not in
    ``exclude`` over the timesteps in ``[t0, t_end]``."""
    data = Path(path).read_bytes()
    split = end = None
    first = None
    for m in _TIMESTEP_RE.finditer(data):
        t = float(m.group(1))
        if first is None:
            first = m.start()
        if split is None and t >= t0 - 1e-6:
            split = m.start()
        if t > t_end + 1e-6:
            end = m.start()
            break
    if first is None:
        return hashlib.sha256(b"").hexdigest(), math.nan, 0
    split = len(data) if split is None else split
    digest = hashlib.sha256(data[first:split]).hexdigest()
    total, n = 0.0, 0
    skip = {e.encode() for e in exclude}
    for m in _VEHICLE_RE.finditer(data, split, len(data) if end is None else end):
        if m.group(1) in skip:
            continue
        total += float(m.group(2))
        n += 1
    return digest, (total / n if n else math.nan), n


def merged_conflicts(ssm: pd.DataFrame) -> pd.DataFrame:
    """SSM conflicts with the two one-sided records of a pair merged: one row per pair of
    vehicles and overlapping time interval, with the smallest TTC and its time."""
    cols = ["a", "b", "begin_s", "end_s", "min_ttc_s", "min_ttc_time_s"]
    if not len(ssm):
        return pd.DataFrame(columns=cols)
    f = ssm[["ego", "foe", "begin_s", "end_s", "min_ttc_s", "min_ttc_time_s"]].copy()
    f["a"] = np.where(f.ego < f.foe, f.ego, f.foe)
    f["b"] = np.where(f.ego < f.foe, f.foe, f.ego)
    rows = []
    for (a, b), g in f.sort_values(["a", "b", "begin_s", "end_s"]).groupby(["a", "b"], sort=True):
        cur = None
        for r in g.itertuples(index=False):
            if cur is not None and r.begin_s <= cur[3] + 1e-9:
                cur[3] = max(cur[3], r.end_s)
                if np.isfinite(r.min_ttc_s) and not (r.min_ttc_s >= cur[4]):
                    cur[4], cur[5] = r.min_ttc_s, r.min_ttc_time_s
                continue
            if cur is not None:
                rows.append(tuple(cur))
            cur = [a, b, r.begin_s, r.end_s, r.min_ttc_s, r.min_ttc_time_s]
        rows.append(tuple(cur))
    return pd.DataFrame(rows, columns=cols)


def measure(vr: VariantRun, cfg: MetricsConfig) -> dict[str, Any]:
    """The metrics of a variant's run (see the module notes), JSON-able; NaN where a
    metric does not apply."""
    from ..sumo import detectors as det
    from ..sumo.settings import OUTPUT_FILES

    sc, sumo_dir = vr.scenario, vr.sumo_dir
    t0 = vr.sumo_start_s
    t_end = round(t0 + sc.duration_s, 9)
    eps = 1e-6
    own, cleared = set(vr.own_ids), set(vr.cleared)
    out: dict[str, Any] = {}

    # throughput at the station [veh/h]
    stations = list(sc.detectors.stations_m)
    target = stations[-1] if cfg.throughput_station_m is None else cfg.throughput_station_m
    k = int(np.argmin([abs(s - target) for s in stations]))
    e1 = det.read_e1(sumo_dir / det.E1_FILE)
    sel = e1[(e1.station == k) & (e1.begin_s >= t0 - eps) & (e1.end_s <= t_end + eps)]
    span = float((sel.drop_duplicates("begin_s").end_s
                  - sel.drop_duplicates("begin_s").begin_s).sum()) if len(sel) else 0.0
    out["throughput_vph"] = float(sel.n_veh.sum()) / span * 3600.0 if span > 0 else math.nan

    # background speed in the window, the warm-up's digest
    digest, speed, samples = fcd_window(sumo_dir / OUTPUT_FILES["fcd"], t0, t_end,
                                        own | cleared)
    out["bg_mean_speed_mps"] = speed

    # background time loss (tripinfo)
    trip = det.read_tripinfo(sumo_dir / OUTPUT_FILES["tripinfo"])
    bg = trip[~trip.id.isin(own | cleared)]
    bg = bg[~(bg.arrival_s < t0 - eps) & (bg.depart_s <= t_end + eps)]
    loss = (bg.time_loss_s.fillna(0.0) + bg.depart_delay_s.fillna(0.0).clip(lower=0.0))
    out["bg_time_loss_s"] = float(loss.sum())
    out["bg_time_loss_per_veh_s"] = float(loss.mean()) if len(bg) else math.nan

    # conflicts under TTC thresholds, collisions
    ssm = det.read_ssm(sumo_dir / OUTPUT_FILES["ssm"], missing_ok=True)
    merged = merged_conflicts(ssm)
    inwin = merged[(merged.min_ttc_time_s >= t0 - eps) & (merged.min_ttc_time_s <= t_end + eps)]
    for thr, name in zip(cfg.ttc_thresholds_s, cfg.conflict_names()):
        out[name] = int((inwin.min_ttc_s < thr).sum())
    col = det.read_collisions(sumo_dir / OUTPUT_FILES["collisions"])
    col = col[(col.time_s >= t0 - eps) & (col.time_s <= t_end + eps)]
    out["collisions"] = int(len(col))

    # the formation's own figures
    out["tracking_rms_m"] = math.nan
    out["trigger_savings_pct"] = math.nan
    if vr.run is not None and vr.run.n_recorded:
        out["tracking_rms_m"] = vr.run.tracking_rms()  # every sample, streamed or not
        tt = vr.run.trigger_table()
        out["trigger_savings_pct"] = float(tt[tt.axis == "both"].rate_pct.mean())
        out.update(channel_measures(vr.run))

    # context (not headline metrics)
    out["bg_vehicles"] = int(len(bg))
    out["bg_vehicle_steps"] = int(samples)
    out["collisions_own"] = int((col.collider.isin(own) | col.victim.isin(own)).sum()) \
        if len(col) and own else 0
    out["cleared"] = len(cleared)
    out["warmup_sha"] = digest
    if vr.kind == "traffic":
        out.update(traffic_measures(vr, t0, t_end, k))
    return out


#: The error figure of a channel study is taken after the formation's first transient [s].
ERROR_AFTER_S = 10.0


def channel_measures(run) -> dict[str, Any]:
    """A formation's figures for a channel study: the 95th percentile of the position
    error's norm after ERROR_AFTER_S (every vehicle and sample), the smallest footprint
    gap, the steps with a barrier violated, the released inputs per vehicle and second
    (the input link's messages), the broadcast's delivered share, the 95th percentile of
    the leader information's age and the time on the fallback (per vehicle)."""
    frame = run.to_frame()
    late = frame[frame.time_s >= ERROR_AFTER_S]
    err = np.hypot(late.err_x_m, late.err_y_m)
    m = run.metrics()
    out: dict[str, Any] = {
        "error_p95_m": float(np.percentile(err, 95)) if len(err) else math.nan,
        "min_gap_m": m["min_footprint_gap_m"].get("gap_m", math.nan) or math.nan,
        "barrier_steps": int(m["barrier_violations"]["steps"]),
        "input_msgs_per_s": float(run.update_counts.mean()) / (run.steps * run.dt)
        if run.steps else math.nan,
        "broadcast_delivered_pct": 100.0, "age_p95_s": 0.0, "fallback_s": 0.0}
    if run.channel is not None:
        ch = run.channel.summary(run.steps)
        out["input_msgs_per_s"] = ch["input"]["sent_per_s_per_vehicle"]
        out["broadcast_delivered_pct"] = ch["broadcast"]["delivered_pct"]
        out["age_p95_s"] = ch["broadcast"]["age_s"]["p95"]
        out["fallback_s"] = ch["fallback"]["time_s"] / max(len(run.ids), 1)
    return out


def traffic_measures(vr: VariantRun, t0: float, t_end: float, station: int) -> dict[str, Any]:
    """A ``traffic`` case's measures over every vehicle of the demand (formation vehicles,
    native ones or plain background alike, so that variants of the same demand compare):
    ``travel_time_per_veh_s`` and ``time_loss_per_veh_s`` (tripinfo duration and timeLoss
    plus departDelay, vehicles departing in the window), ``formation_time_loss_per_veh_s``
    (the formation class's, NaN without one), ``speed_drops`` and ``speed_std_mps`` at the
    throughput station (sumo.tables.stop_and_go over its 60 s intervals), the emissions
    of SUMO's emission device per km driven (``co2_g_per_km``, ``nox_g_per_km``,
    ``fuel_g_per_km``; NaN without ``sumo.emissions``)."""
    from ..sumo.tables import stop_and_go

    out: dict[str, Any] = {}
    trips = pd.read_csv(vr.out_dir / "trips.csv")
    win = trips[(trips.depart_s >= t0 - 1e-6) & (trips.depart_s <= t_end + 1e-6)]
    loss = win.time_loss_s + win.depart_delay_s.clip(lower=0.0)
    out["travel_time_per_veh_s"] = float(win.travel_time_s.mean()) if len(win) else math.nan
    out["time_loss_per_veh_s"] = float(loss.mean()) if len(win) else math.nan
    own = win["class"] == "formation"
    out["formation_time_loss_per_veh_s"] = float(loss[own].mean()) if own.any() else math.nan
    km = float(win.route_length_m.sum()) / 1000.0
    for col, name in (("co2_g", "co2_g_per_km"), ("nox_g", "nox_g_per_km"),
                      ("fuel_g", "fuel_g_per_km")):
        vals = win[col]
        out[name] = float(vals.sum()) / km if km > 0 and vals.notna().any() else math.nan
    flow = pd.read_csv(vr.out_dir / "flow.csv")
    sg = stop_and_go(flow).get(str(station), {})
    out["speed_drops"] = int(sg.get("drops_below_60kmh", 0))
    std = sg.get("speed_std_mps")
    out["speed_std_mps"] = math.nan if std is None else float(std)
    out["formation_vehicles"] = int(own.sum())
    # the formations' smallest gap and their channel (summary.json of the run)
    doc = json.loads((vr.out_dir / "summary.json").read_text())
    gap = (doc.get("formations") or {}).get("min_gap_m")
    out["min_gap_m"] = math.nan if gap is None else float(gap)
    ch = doc.get("channel")
    if ch:
        out["input_msgs_per_s"] = ch["input"]["sent_per_s_per_vehicle"]
        out["broadcast_delivered_pct"] = ch["broadcast"]["delivered_pct"]
        out["age_p95_s"] = ch["broadcast"]["age_s"]["p95"]
        vs = ch["vehicle_seconds"] or math.nan
        out["fallback_s"] = ch["fallback"]["time_s"] / vs  # share of the time in use
    return out
