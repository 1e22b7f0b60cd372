"""Detectors (E1 induction loops, edgeData) and streaming parsers of SUMO's XML outputs.

No libsumo / traci here. The parsers stream with :func:`xml.etree.ElementTree.iterparse`
(elements are cleared as soon as they are read, so memory stays flat for big fcd files)
and return :class:`pandas.DataFrame` with snake_case columns carrying the unit.

Output formats (SUMO docs, Simulation/Output/*):

* E1 ``<interval begin end id nVehContrib flow occupancy speed harmonicMeanSpeed length
  nVehEntered>``; ``flow`` [veh/h] is the number of vehicles that *completely passed*
  the loop extrapolated to an hour, ``speed`` is -1 when no vehicle was collected
  (read here as NaN);
* SSM ``<conflict begin end ego foe>`` with children ``minTTC``, ``maxDRAC``, ``PET``
  (``maxMDRAC``) carrying ``time position type value``; "NA" where undefined;
* collisions ``<collision time type lane pos collider victim colliderType victimType
  colliderSpeed victimSpeed>``;
* tripinfo ``<tripinfo id depart arrival duration routeLength timeLoss vType ...>``;
* fcd ``<timestep time><vehicle id x y angle type speed pos lane .../></timestep>``; x, y
  is the front-bumper centre, angle navigational [deg];
* edgeData ``<interval begin end><edge id sampledSeconds traveltime density ...>``.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Iterable, Iterator, Sequence
from xml.sax.saxutils import quoteattr

import pandas as pd

from . import SumoError

#: Detector id pattern written by :func:`write_detectors`: station index and lane index.
E1_ID_FORMAT = "e1_s{station}_l{lane}"
_E1_ID_RE = re.compile(r"^e1_s(\d+)_l(\d+)$")
#: Default output file names (inside ``out_dir``).
E1_FILE = "e1.xml"
EDGEDATA_FILE = "edgedata.xml"


def _num(value: float) -> str:
    value = float(value)
    return str(int(value)) if value.is_integer() else repr(value)


# --------------------------------------------------------------------------- network
def read_route_lanes(net_file: str | os.PathLike, route_edges: Sequence[str]) -> pd.DataFrame:
    """Lanes of the route edges with their offsets along the route.

    Parameters
    ----------
    net_file : path-like
        SUMO ``.net.xml`` or ``.net.xml.gz`` (read through :func:`~.netread.load_net`).
    route_edges : sequence of str
        Edge ids in driving order.

    Returns
    -------
    pandas.DataFrame
        One row per lane: ``edge``, ``lane_id``, ``lane_index`` (0 = rightmost),
        ``length_m``, ``offset_m`` (route distance of the lane start, summed per lane
        index over the preceding edges; internal junction lanes are not counted).

    Raises
    ------
    ValueError
        If a route edge is not in the network.
    """
    from .netread import load_net  # plain or gzipped, read once per process

    net = load_net(net_file, route_edges)
    lanes: dict[str, list[tuple[str, int, float]]] = {
        e: [(ln.getID(), ln.getIndex(), ln.getLength()) for ln in net.getEdge(e).getLanes()]
        if net.hasEdge(e) and not net.getEdge(e).isSpecial() else [] for e in route_edges}
    missing = [e for e in route_edges if not lanes[e]]
    if missing:
        raise ValueError(f"{net_file}: route edges not in the network: {missing}")
    rows, offset = [], {}
    for e in route_edges:
        for lane_id, idx, length in lanes[e]:
            rows.append((e, lane_id, idx, length, offset.get(idx, 0.0)))
        for lane_id, idx, length in lanes[e]:
            offset[idx] = offset.get(idx, 0.0) + length
    return pd.DataFrame(rows, columns=["edge", "lane_id", "lane_index", "length_m", "offset_m"])


# --------------------------------------------------------------------------- writing
def write_detectors(path: str | os.PathLike, net_file: str | os.PathLike,
                    route_edges: Sequence[str], stations_m: Sequence[float],
                    out_dir: str | os.PathLike, period_s: float = 60.0, *,
                    edgedata_period_s: float | None = None, lanes: Sequence[int] | None = None,
                    e1_file: str = E1_FILE, edgedata_file: str | None = EDGEDATA_FILE,
                    vtypes: Sequence[str] | None = None, frame=None) -> pd.DataFrame:
    """Write an additional file: E1 loops on every lane at each station, plus edgeData.

    Parameters
    ----------
    path : path-like
        Output ``.add.xml``.
    net_file : path-like
        The network (lane ids and lengths are read from it).
    route_edges : sequence of str
        Edges in driving order; stations are distances along them.
    stations_m : sequence of float
        Station positions [m] along the route (from the start of ``route_edges[0]``).
    out_dir : path-like
        Directory of the detector outputs (absolute paths are written, since SUMO
        resolves relative ``file`` attributes against the additional file).
    period_s : float
        E1 aggregation period [s] (``period``, alias ``freq``).
    edgedata_period_s : float, optional
        edgeData aggregation period [s]; default ``period_s``.
    lanes : sequence of int, optional
        Lane indices to equip; default every lane.
    e1_file : str
        E1 output file name in ``out_dir`` (all loops write into it).
    edgedata_file : str or None
        edgeData output file name in ``out_dir``; ``None``: no edgeData.
    vtypes : sequence of str, optional
        Count only these vTypes (E1 ``vTypes``); default all vehicles.
    frame : RoadFrame, optional
        The route's frame (:class:`~sumo_formation.sumo.road.RoadFrame` of these edges):
        then an edge's lanes start where the frame's reference path enters the edge
        (junction lanes included), whatever their SUMO index, and a station's position
        on a lane is scaled by the lane's length against the reference lane's (a curve's
        outer lane is longer). Without it each lane index sums the lengths of the lanes
        of that index before it, which is right only where every edge has the same lanes
        (an acceleration lane or a lane drop shifts SUMO's indices).

    Returns
    -------
    pandas.DataFrame
        Detector layout: ``detector``, ``station``, ``station_m``, ``edge``,
        ``lane_id``, ``lane_index``, ``pos_m`` (position on the lane).

    Raises
    ------
    ValueError
        If a station lies outside the route.
    """
    if not period_s > 0:
        raise ValueError(f"period_s must be > 0, got {period_s}")
    table = read_route_lanes(net_file, route_edges)
    if frame is not None:
        starts = dict(zip(frame.route_edges, frame.edge_start_path_m.tolist()))
        ref_len = {}
        for e, nxt in zip(frame.route_edges, list(frame.route_edges[1:]) + [None]):
            end = starts[nxt] if nxt is not None else float(frame.path_pos_m[-1])
            ref_len[e] = end - starts[e]
        table = table.assign(offset_m=table["edge"].map(starts).astype(float))
        table = table.assign(scale=table["length_m"] / table["edge"].map(
            {e: min(ref_len[e], float(table.loc[table.edge == e, "length_m"].max()))
             if ref_len[e] > 0 else 1.0 for e in ref_len}).astype(float))
        table = table.assign(length_m=table["length_m"] / table["scale"])
    if lanes is not None:
        table = table[table["lane_index"].isin(list(lanes))]
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    e1_path = out / e1_file
    rows = []
    for k, s in enumerate(stations_m):
        s = float(s)
        found = False
        for idx, group in table.groupby("lane_index", sort=True):
            end = group["offset_m"] + group["length_m"]
            hit = group[(group["offset_m"] <= s) & (s < end)]
            if hit.empty and math.isclose(s, float(end.max()), abs_tol=1e-9):
                hit = group[end == end.max()]
            if hit.empty:
                continue
            r = hit.iloc[0]
            pos = min(max(s - float(r["offset_m"]), 0.0), float(r["length_m"]))
            if frame is not None:
                pos = pos * float(r["scale"])
            rows.append((E1_ID_FORMAT.format(station=k, lane=int(idx)), k, s, r["edge"],
                         r["lane_id"], int(idx), pos))
            found = True
        if not found:
            raise ValueError(f"station {s} m is outside the route "
                             f"(0 .. {float((table['offset_m'] + table['length_m']).max())} m)")
    layout = pd.DataFrame(rows, columns=["detector", "station", "station_m", "edge",
                                         "lane_id", "lane_index", "pos_m"])
    types = "" if not vtypes else f" vTypes={quoteattr(' '.join(vtypes))}"
    lines = ["<?xml version=\"1.0\" encoding=\"UTF-8\"?>",
             "<!-- written by sumo_formation.sumo.detectors.write_detectors -->",
             "<additional xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" "
             "xsi:noNamespaceSchemaLocation=\"http://sumo.dlr.de/xsd/additional_file.xsd\">"]
    for r in layout.itertuples(index=False):
        lines.append(f"    <inductionLoop id={quoteattr(r.detector)} lane={quoteattr(r.lane_id)} "
                     f"pos=\"{r.pos_m:.6f}\" period=\"{_num(period_s)}\" "
                     f"file={quoteattr(str(e1_path))} friendlyPos=\"true\"{types}/>")
    if edgedata_file is not None:
        ep = edgedata_period_s if edgedata_period_s is not None else period_s
        lines.append(f"    <edgeData id=\"edgedata\" period=\"{_num(ep)}\" "
                     f"file={quoteattr(str(out / edgedata_file))} excludeEmpty=\"false\"/>")
    lines.append("</additional>")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return layout


# --------------------------------------------------------------------------- parsing
def _iter_elements(path: str | os.PathLike, tags: Iterable[str],
                   starts: Iterable[str] = ()) -> Iterator[ET.Element]:
    """Yield completed elements with one of ``tags``; clear everything after use.

    Elements with one of ``starts`` (the intervals or time steps that hold the others)
    are yielded when they open, with their attributes only."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"SUMO output {p} does not exist")
    tags, starts = set(tags), set(starts)
    try:
        context = ET.iterparse(str(p), events=("start", "end"))
        root = None
        for event, el in context:
            if root is None:
                root = el
            if event == "start":
                if el.tag in starts:
                    yield el
            elif el.tag in tags:
                yield el
                el.clear()
                if root is not None and el is not root:
                    root.clear()
    except ET.ParseError as exc:
        raise SumoError(f"{p}: not a complete SUMO output ({exc}); was the SUMO session "
                        "closed before reading?") from exc


def _f(value: str | None) -> float:
    """SUMO number text to float; missing / ``NA`` -> NaN."""
    if value is None or value in ("NA", ""):
        return math.nan
    return float(value)


def _xy(value: str | None) -> tuple[float, float]:
    if value is None or value in ("NA", ""):
        return math.nan, math.nan
    x, y = value.split(",")[:2]
    return float(x), float(y)


def _frame(rows: list[tuple], columns: Sequence[str], dtypes: dict[str, str] | None = None) -> pd.DataFrame:
    df = pd.DataFrame.from_records(rows, columns=list(columns))
    for col, dt in (dtypes or {}).items():
        df[col] = df[col].astype(dt)
    return df


E1_COLUMNS = ("detector", "station", "lane", "begin_s", "end_s", "n_veh", "flow_vph",
              "speed_mps", "harmonic_speed_mps", "occupancy_pct", "length_m", "n_veh_entered")


def read_e1(path: str | os.PathLike) -> pd.DataFrame:
    """E1 (induction loop) output.

    Parameters
    ----------
    path : path-like
        E1 output file.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`E1_COLUMNS`: ``station`` / ``lane`` parsed from ids written by
        :func:`write_detectors` (``<NA>`` for other ids), ``flow_vph`` [veh/h],
        ``speed_mps`` / ``harmonic_speed_mps`` / ``length_m`` NaN for intervals without
        vehicles (SUMO writes -1), ``occupancy_pct`` [%].
    """
    rows = []
    for el in _iter_elements(path, ("interval",)):
        a = el.attrib
        did = a.get("id", "")
        m = _E1_ID_RE.match(did)
        speed, hspeed, length = _f(a.get("speed")), _f(a.get("harmonicMeanSpeed")), _f(a.get("length"))
        rows.append((did, int(m.group(1)) if m else None, int(m.group(2)) if m else None,
                     _f(a.get("begin")), _f(a.get("end")), int(float(a.get("nVehContrib", 0))),
                     _f(a.get("flow")), math.nan if speed < 0 else speed,
                     math.nan if hspeed < 0 else hspeed, _f(a.get("occupancy")),
                     math.nan if length < 0 else length, int(float(a.get("nVehEntered", 0)))))
    return _frame(rows, E1_COLUMNS, {"station": "Int64", "lane": "Int64"})


_SSM_CHILDREN = {"minTTC": "min_ttc_s", "maxDRAC": "max_drac_mps2", "PET": "pet_s",
                 "maxMDRAC": "max_mdrac_mps2"}
SSM_COLUMNS = ("ego", "foe", "begin_s", "end_s") + tuple(
    c for v in _SSM_CHILDREN.values() for c in
    (v, v.rsplit("_", 1)[0] + "_time_s", v.rsplit("_", 1)[0] + "_x_m",
     v.rsplit("_", 1)[0] + "_y_m", v.rsplit("_", 1)[0] + "_type"))


def read_ssm(path: str | os.PathLike, missing_ok: bool = False) -> pd.DataFrame:
    """SSM device conflicts (one row per ``<conflict>``).

    Parameters
    ----------
    path : path-like
        SSM output (``ssm.xml``).
    missing_ok : bool
        Return an empty frame if the file does not exist (SUMO writes no SSM file when
        no vehicle carries an SSM device).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`SSM_COLUMNS`: ``ego`` (the equipped vehicle), ``foe``,
        ``begin_s``, ``end_s``; per measure the extreme value (``min_ttc_s``,
        ``max_drac_mps2``, ``pet_s``, ``max_mdrac_mps2``), its time (``*_time_s``),
        conflict-point position (``*_x_m``, ``*_y_m``) and encounter type code
        (``*_type``, float; NaN where SUMO wrote "NA" or the measure is off).
    """
    if missing_ok and not Path(path).is_file():
        return _frame([], SSM_COLUMNS)
    rows = []
    for el in _iter_elements(path, ("conflict",)):
        a = el.attrib
        vals: dict[str, tuple] = {}
        for child in el:
            key = _SSM_CHILDREN.get(child.tag)
            if key is None:
                continue
            c = child.attrib
            vals[key] = (_f(c.get("value")), _f(c.get("time")), *_xy(c.get("position")),
                         _f(c.get("type")))
        row = [a.get("ego"), a.get("foe"), _f(a.get("begin")), _f(a.get("end"))]
        for key in _SSM_CHILDREN.values():
            row += list(vals.get(key, (math.nan,) * 5))
        rows.append(tuple(row))
    return _frame(rows, SSM_COLUMNS)


COLLISION_COLUMNS = ("time_s", "type", "lane", "pos_m", "collider", "victim",
                     "collider_type", "victim_type", "collider_speed_mps", "victim_speed_mps")


def read_collisions(path: str | os.PathLike) -> pd.DataFrame:
    """Collision output (``--collision-output``).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLLISION_COLUMNS`; ``type`` is SUMO's collision type
        (``collision`` = rear-end, leader is the victim; ``frontal``; ``junction``; ...).
    """
    rows = [(_f(a.get("time")), a.get("type"), a.get("lane"), _f(a.get("pos")),
             a.get("collider"), a.get("victim"), a.get("colliderType"), a.get("victimType"),
             _f(a.get("colliderSpeed")), _f(a.get("victimSpeed")))
            for a in (el.attrib for el in _iter_elements(path, ("collision",)))]
    return _frame(rows, COLLISION_COLUMNS)


TRIPINFO_COLUMNS = ("id", "vtype", "depart_s", "arrival_s", "duration_s", "time_loss_s",
                    "route_length_m", "depart_delay_s", "waiting_time_s", "depart_lane",
                    "arrival_lane", "depart_speed_mps", "arrival_speed_mps", "finished")


def read_tripinfo(path: str | os.PathLike) -> pd.DataFrame:
    """Trip info output (``--tripinfo-output``).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`TRIPINFO_COLUMNS`. Vehicles still running at the end (written with
        ``--tripinfo-output.write-unfinished``) have ``finished`` False and
        ``arrival_s`` NaN (SUMO writes -1).
    """
    rows = []
    for el in _iter_elements(path, ("tripinfo",)):
        a = el.attrib
        arrival = _f(a.get("arrival"))
        finished = arrival >= 0
        rows.append((a.get("id"), a.get("vType"), _f(a.get("depart")),
                     arrival if finished else math.nan, _f(a.get("duration")),
                     _f(a.get("timeLoss")), _f(a.get("routeLength")), _f(a.get("departDelay")),
                     _f(a.get("waitingTime")), a.get("departLane"), a.get("arrivalLane"),
                     _f(a.get("departSpeed")), _f(a.get("arrivalSpeed")) if finished else math.nan,
                     finished))
    return _frame(rows, TRIPINFO_COLUMNS, {"finished": "bool"})


FCD_COLUMNS = ("time_s", "id", "x_m", "y_m", "angle_deg", "speed_mps", "accel_mps2",
               "lane", "pos_m", "type")


def read_fcd(path: str | os.PathLike, ids: Sequence[str] | None = None) -> pd.DataFrame:
    """Floating car data (``--fcd-output``), one row per vehicle and time step.

    Parameters
    ----------
    path : path-like
        fcd.xml.
    ids : sequence of str, optional
        Keep only these vehicles (saves memory on big files).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`FCD_COLUMNS`: ``x_m``, ``y_m`` front-bumper centre [m],
        ``angle_deg`` navigational, ``accel_mps2`` NaN unless
        ``--fcd-output.acceleration``, ``lane`` lane id, ``pos_m`` position on it.
    """
    keep = None if ids is None else set(ids)
    cols: dict[str, list] = {c: [] for c in FCD_COLUMNS}
    t = math.nan
    for el in _iter_elements(path, ("vehicle",), starts=("timestep",)):
        a = el.attrib
        if el.tag == "timestep":
            t = float(a.get("time"))
            continue
        vid = a.get("id")
        if keep is None or vid in keep:
            cols["time_s"].append(t)
            cols["id"].append(vid)
            cols["x_m"].append(float(a["x"]))
            cols["y_m"].append(float(a["y"]))
            cols["angle_deg"].append(_f(a.get("angle")))
            cols["speed_mps"].append(_f(a.get("speed")))
            cols["accel_mps2"].append(_f(a.get("acceleration")))
            cols["lane"].append(a.get("lane"))
            cols["pos_m"].append(_f(a.get("pos")))
            cols["type"].append(a.get("type"))
    df = pd.DataFrame(cols)
    for c in ("time_s", "x_m", "y_m", "angle_deg", "speed_mps", "accel_mps2", "pos_m"):
        df[c] = df[c].astype(float)
    return df


_EDGEDATA_ATTRS = {"sampledSeconds": "sampled_seconds", "traveltime": "travel_time_s",
                   "density": "density_vpkm", "laneDensity": "lane_density_vpkm",
                   "occupancy": "occupancy_pct", "speed": "speed_mps",
                   "waitingTime": "waiting_time_s", "timeLoss": "time_loss_s",
                   "departed": "departed", "arrived": "arrived", "entered": "entered",
                   "left": "left", "laneChangedFrom": "lane_changed_from",
                   "laneChangedTo": "lane_changed_to"}
EDGEDATA_COLUMNS = ("begin_s", "end_s", "interval_id", "edge") + tuple(_EDGEDATA_ATTRS.values())


def read_edgedata(path: str | os.PathLike) -> pd.DataFrame:
    """edgeData output (meanData per edge and interval).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`EDGEDATA_COLUMNS`; ``density_vpkm`` [veh/km],
        ``speed_mps`` / ``travel_time_s`` NaN for empty edges (SUMO omits them).
    """
    rows = []
    begin = end = math.nan
    iid = None
    for el in _iter_elements(path, ("edge",), starts=("interval",)):
        a = el.attrib
        if el.tag == "interval":
            begin, end, iid = _f(a.get("begin")), _f(a.get("end")), a.get("id")
        else:
            rows.append((begin, end, iid, a.get("id"), *(_f(a.get(k)) for k in _EDGEDATA_ATTRS)))
    return _frame(rows, EDGEDATA_COLUMNS)
