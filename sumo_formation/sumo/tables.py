"""SUMO's outputs of a run as the run folder's tables, on the formation clock: flow.csv
(E1 loops), traffic.csv (edge data), collisions and conflicts moved to it
(:func:`shifted`), trips.csv (tripinfo) and the stop-and-go figures of the flow."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from . import detectors as det

FLOW_COLUMNS = ("time_s", "sumo_time_s", "station", "station_m", "lane", "begin_s", "end_s",
                "flow_vph", "speed_mps", "occupancy_pct")
TRAFFIC_COLUMNS = ("time_s", "sumo_time_s", "edge", "begin_s", "end_s", "speed_mps",
                   "density_vehpkm", "occupancy_pct", "time_loss_s", "entered", "left",
                   "sampled_s")
#: The columns of trips.csv (one row per vehicle that drove, SUMO's tripinfo): a trip
#: still driving when the run ended has ``finished`` False, no ``arrival_s`` and its
#: ``travel_time_s`` / ``route_length_m`` so far.
TRIP_COLUMNS = ("vehicle", "class", "formation", "vtype", "depart_s", "arrival_s",
                "finished", "travel_time_s", "route_length_m", "time_loss_s", "waiting_time_s",
                "depart_delay_s", "co2_g", "nox_g", "fuel_g")


def _r(x) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else round(x, 6)


def stop_and_go(flow: pd.DataFrame, threshold_mps: float = 60 / 3.6) -> dict:
    """Per station: the spread of the interval speeds over all lanes (flow-weighted mean
    speed per interval; standard deviation over the intervals) and the number of speed
    drops: intervals whose speed falls below ``threshold_mps`` (60 km/h) after one at or
    above it (a breakdown of the flow)."""
    out = {}
    if not len(flow):
        return out
    for st, g in flow.groupby("station"):
        per = g.groupby("begin_s").apply(
            lambda h: np.average(h.speed_mps.clip(lower=0), weights=h.flow_vph)
            if (h.flow_vph > 0).any() and (h.speed_mps >= 0).any() else np.nan,
            include_groups=False).dropna()
        drops = int(((per.shift(1) >= threshold_mps) & (per < threshold_mps)).sum())
        out[str(int(st))] = {"station_m": float(g.station_m.iloc[0]),
                             "mean_speed_mps": _r(per.mean()) if len(per) else None,
                             "speed_std_mps": _r(per.std()) if len(per) > 1 else None,
                             "drops_below_60kmh": drops,
                             "mean_flow_vph": _r(g.groupby("begin_s").flow_vph.sum().mean())}
    return out


#: SUMO vehicle classes (vClass) as the trip classes of trips.csv and summary.json.
TRIP_CLASSES = {"passenger": "car", "private": "car", "taxi": "car", "evehicle": "car",
                "truck": "truck", "trailer": "truck", "delivery": "truck",
                "bus": "bus", "coach": "bus"}


def trip_class(vclass: str) -> str:
    """A vehicle's class in trips.csv: TRIP_CLASSES, else its SUMO vClass itself."""
    return TRIP_CLASSES.get(vclass, vclass or "car")


def trips_table(tripinfo: Path, formation_ids: dict[str, str],
                vclasses: dict[str, str] | None = None) -> pd.DataFrame:
    """One row per vehicle of SUMO's tripinfo.xml (emissions with the emission device);
    ``vclasses``: vType id -> SUMO vClass (the class of a vehicle not in a formation;
    without it, ``truck`` where its vType id says so, else ``car``)."""
    import xml.etree.ElementTree as ET

    rows = []
    if tripinfo.is_file():
        for _, el in ET.iterparse(tripinfo, events=("end",)):
            if el.tag != "tripinfo":
                continue
            em = el.find("emissions")
            vid = el.get("id")
            vtype = el.get("vType", "")
            fid = formation_ids.get(vid, "")
            if fid:
                cls = "formation"
            elif vclasses is not None and vtype in vclasses:
                cls = trip_class(vclasses[vtype])
            else:
                cls = "truck" if "truck" in vtype else "car"
            g = (lambda k: float(em.get(k)) / 1000.0 if em is not None and em.get(k) else
                 math.nan)  # mg -> g
            arrival = float(el.get("arrival", "-1"))  # SUMO writes -1: still driving
            rows.append((vid, cls, fid, vtype, float(el.get("depart")),
                         arrival if arrival >= 0 else math.nan, arrival >= 0,
                         float(el.get("duration")),
                         float(el.get("routeLength")), float(el.get("timeLoss")),
                         float(el.get("waitingTime")), float(el.get("departDelay")),
                         g("CO2_abs"), g("NOx_abs"), g("fuel_abs")))
            el.clear()
    return pd.DataFrame(rows, columns=list(TRIP_COLUMNS)).astype({"finished": bool})


def class_trips(trips: pd.DataFrame) -> dict[str, dict]:
    """summary.json's ``classes``: per trip class, the trips (``vehicles``), how many
    ``finished`` and how many were still driving at the end (``unfinished``), the mean
    travel time and time loss of the finished trips (None without one), and the
    emissions per km over every trip's distance driven (None without SUMO's emission
    device)."""
    out = {}
    for cls, g in trips.groupby("class"):
        done = g[g.finished]
        km = g.route_length_m.sum()
        out[cls] = {
            "vehicles": int(len(g)), "finished": int(len(done)),
            "unfinished": int(len(g) - len(done)),
            "mean_travel_time_s": _r(done.travel_time_s.mean()),
            "mean_time_loss_s": _r(done.time_loss_s.mean()),
            "co2_g_per_km": _r(1000.0 * g.co2_g.sum(min_count=1) / km) if km > 0 else None,
            "nox_g_per_km": _r(1000.0 * g.nox_g.sum(min_count=1) / km) if km > 0 else None,
            "fuel_g_per_km": _r(1000.0 * g.fuel_g.sum(min_count=1) / km) if km > 0 else None}
    return out


def shifted(frame: pd.DataFrame, t0: float, cols: tuple[str, ...]) -> pd.DataFrame:
    """Add ``time_s`` (from the formation start) and ``sumo_time_s`` as first columns; the
    other time columns are moved to the formation's clock too."""
    frame = frame.copy()
    first = cols[0]
    sumo_t = frame[first].astype(float) if len(frame) else pd.Series(dtype=float)
    for c in cols:
        if c in frame:
            frame[c] = (frame[c].astype(float) - t0).round(9)
    frame.insert(0, "sumo_time_s", sumo_t.to_numpy())
    if "time_s" in frame.columns:
        frame = frame.drop(columns=["time_s"])
    frame.insert(0, "time_s", (sumo_t - t0).round(9).to_numpy())
    return frame


def flow_table(sumo_dir: Path, layout: pd.DataFrame, t0: float) -> pd.DataFrame:
    e1 = det.read_e1(sumo_dir / det.E1_FILE)
    pos = dict(zip(layout.station, layout.station_m)) if "station_m" in layout else {}
    out = pd.DataFrame({
        "time_s": (e1.begin_s - t0).round(9), "sumo_time_s": e1.begin_s,
        "station": e1.station, "station_m": e1.station.map(pos) if pos else np.nan,
        "lane": e1.lane, "begin_s": (e1.begin_s - t0).round(9),
        "end_s": (e1.end_s - t0).round(9), "flow_vph": e1.flow_vph,
        "speed_mps": e1.speed_mps, "occupancy_pct": e1.occupancy_pct})
    return out[list(FLOW_COLUMNS)]


def traffic_table(sumo_dir: Path, t0: float) -> pd.DataFrame:
    ed = det.read_edgedata(sumo_dir / det.EDGEDATA_FILE)
    get = lambda c: ed[c] if c in ed else np.nan  # noqa: E731
    out = pd.DataFrame({
        "time_s": (ed.begin_s - t0).round(9), "sumo_time_s": ed.begin_s, "edge": get("edge"),
        "begin_s": (ed.begin_s - t0).round(9), "end_s": (ed.end_s - t0).round(9),
        "speed_mps": get("speed_mps"), "density_vehpkm": get("density_vpkm"),
        "occupancy_pct": get("occupancy_pct"), "time_loss_s": get("time_loss_s"),
        "entered": get("entered"), "left": get("left"), "sampled_s": get("sampled_seconds")})
    return out[list(TRAFFIC_COLUMNS)]
