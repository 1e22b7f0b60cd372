"""Checks of a scenario against its SUMO network, before SUMO starts.

:func:`load` is :func:`sumo_formation.scenario.load` with these checks: what the CLI,
:func:`~sumo_formation.sumo.formations.runtime.attach` and the studies load a scenario with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from . import SumoStartError
from . import options as sumo_args
from .lanes import check_on_road, to_network
from .netread import NetReadError
from .road import RoadFrame
from .sumocfg import read_sumocfg
from ..scenario import MAX_LANE_DEMAND_VPH, Scenario, check_footprints
from ..scenario import load as _load_file


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load, override and validate a scenario file, its ``[road]`` checked against its
    network (:func:`check_network`), its further SUMO options against the policy
    (:func:`check_sumo_options`); errors as :func:`sumo_formation.scenario.load`."""
    return _load_file(path, overrides, checks=(check_network, check_sumo_options))


def check_formations(sc: Scenario, frame: RoadFrame) -> None:
    """``[formations]`` against the network: the lanes of its layout on the route's first
    edge, the on-ramp's edges (consecutive, joining the route)."""
    file, fm, tr = sc.source, sc.formations, sc.traffic
    n = frame.lanes_at(0.0).widths_m.size
    top = fm.lane + (1 if fm.layout == "pairs" else 0)
    if top >= n:
        raise ScenarioError(file, "formations.lane", f"layout {fm.layout!r} from lane "
                            f"{fm.lane} needs lane {top}; the route's first edge has lanes "
                            f"0..{n - 1}")
    if tr.ramp_route and fm.ramp_share > 0:  # formations enter from the ramp
        from .netread import load_net

        check_ramp_entry(sc, frame, load_net(sc.road.network, list(tr.ramp_route)))


def check_ramp_route(sc: Scenario, frame: RoadFrame) -> None:
    """``traffic.ramp_route`` against the network, whatever else the scenario holds: its
    edges exist, it starts off ``road.route``, joins it, and each edge follows the one
    before it."""
    from .netread import load_net

    file, tr = sc.source, sc.traffic
    net = load_net(sc.road.network, list(tr.ramp_route))
    missing = [e for e in tr.ramp_route if not net.hasEdge(e)]
    if missing:
        raise ScenarioError(file, "traffic.ramp_route", f"edges not in the network: "
                            f"{missing}")
    joined = [e for e in tr.ramp_route if e in frame.route_edges]
    if not joined or tr.ramp_route[0] in frame.route_edges:
        raise ScenarioError(file, "traffic.ramp_route", "must start off road.route and "
                            f"join it; road.route is {list(frame.route_edges)}")
    for a, b in zip(tr.ramp_route, tr.ramp_route[1:]):
        if not any(c.getTo() is net.getEdge(b) for ln in net.getEdge(a).getLanes()
                   for c in ln.getOutgoing()):
            raise ScenarioError(file, "traffic.ramp_route", f"edge {b!r} does not follow "
                                f"{a!r}: route edges must be consecutive")


#: How far the lane a ramp formation enters on may lie from where the road frame puts it
#: (beside the main carriageway, at the acceleration lane's d) [m].
RAMP_ENTRY_TOL_M = 0.5


def ramp_formation_route(sc: Scenario, road: RoadFrame) -> tuple[str, ...]:
    """The ramp formations' route: ``traffic.ramp_route`` from its last edge before it
    joins ``road.route`` (the edge formations enter on) to its end."""
    ramp = list(sc.traffic.ramp_route)
    k = next((i for i, e in enumerate(ramp) if e in road.route_edges), None)
    if k is None:
        raise ScenarioError(sc.source, "traffic.ramp_route",
                            f"shares no edge with road.route {list(road.route_edges)}")
    if k == 0:
        raise ScenarioError(sc.source, "traffic.ramp_route",
                            "must start before it joins road.route")
    return tuple(ramp[k - 1:])


def ramp_join(sc: Scenario, frame: RoadFrame) -> tuple[str, str, float, float]:
    """Where ramp formations join ``road.route``: the ramp edge they enter on (the last
    before road.route), the first ramp edge on it, where that edge starts on the route
    [m] and the ``d`` of its rightmost lane (the acceleration lane) there [m]."""
    entry, merge = ramp_formation_route(sc, frame)[:2]
    s_merge = frame.edge_start_s(merge)
    return entry, merge, s_merge, float(frame.lanes_at(s_merge + 1.0).centres_d[0])


#: The rearmost slot of an entering formation starts this far past its route's start [m]
#: (the on-ramp's first edge for a ramp formation; the demand places it so).
ENTRY_CLEAR_M = 30.0


def check_ramp_column(sc: Scenario, entry_len: float, accel_len: float, entry: str,
                      merge: str) -> None:
    """A ramp formation enters in single file on the ramp's last edge and its
    acceleration lane: the column (``formations.spacing_m`` apart, the rearmost member
    ENTRY_CLEAR_M past the edge's start) must end on that lane, else its front members
    would be placed past the lane's end, on no lane."""
    fm = sc.formations
    n = len(sc.vehicles)
    length = float(sc.metrics.footprint_m[0])
    need = ENTRY_CLEAR_M + (n - 1) * fm.spacing_m + length
    room = entry_len + accel_len
    if need > room:
        most = (room - ENTRY_CLEAR_M - length) / (n - 1) if n > 1 else 0.0
        raise ScenarioError(sc.source, "formations.spacing_m", (
            f"{fm.spacing_m:g} m puts a ramp formation's {n} members past the on-ramp's "
            f"end: single file from {ENTRY_CLEAR_M:g} m into edge {entry!r} they need "
            f"{need:.0f} m, and {entry!r} with the acceleration lane of {merge!r} holds "
            f"{room:.0f} m; at most {most:.1f} m here (or formations.ramp_share = 0)"))


def check_ramp_entry(sc: Scenario, frame: RoadFrame, net) -> None:
    """Ramp formations are placed in the main road's frame, on the acceleration lane's
    ``d``, over the ramp edge before it joins ``road.route``: that edge must run beside
    the main carriageway there. A ramp that meets the road at an angle (a real
    interchange's) is refused before SUMO starts, naming the edge: its members would be
    put tens of metres off any lane, where SUMO cannot place them."""
    entry, merge, _, d_ramp = ramp_join(sc, frame)
    lane = net.getEdge(entry).getLanes()[0]
    check_ramp_column(sc, float(lane.getLength()),
                      float(net.getEdge(merge).getLanes()[0].getLength()), entry, merge)
    shape = np.asarray(lane.getShape(), dtype=float)
    # the shape every 5 m, so that a bend between two vertices counts
    seg = np.hypot(*np.diff(shape, axis=0).T)
    at = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, at[-1], max(2, int(at[-1] / 5.0) + 1))
    pts = np.column_stack([np.interp(u, at, shape[:, 0]), np.interp(u, at, shape[:, 1])])
    s, d = (np.asarray(a, dtype=float) for a in frame.to_road(pts[:, 0], pts[:, 1]))
    off = np.abs(d - d_ramp)
    worst = int(np.argmax(off))
    if off[worst] > RAMP_ENTRY_TOL_M:
        raise ScenarioError(sc.source, "traffic.ramp_route", (
            f"formations cannot enter from edge {entry!r}: its lane {lane.getID()!r} does "
            f"not run beside the main carriageway before joining {merge!r} (it lies up to "
            f"{off[worst]:.1f} m from the acceleration lane's line, {u[worst]:.0f} m along "
            f"it); ramp formations are driven in the main road's frame, so the ramp's last "
            f"edge before road.route must run parallel to it (set formations.ramp_share = "
            f"0 to keep every formation on the main road)"))


def check_network(sc: Scenario) -> None:
    """What can only be checked against the network: the route's edges, the reference
    lane, the start and the stations on the route, one demand per lane."""
    if sc.road is None:
        return
    file, road, traffic, detectors = sc.source, sc.road, sc.traffic, sc.detectors

    try:
        frame = RoadFrame.from_net(road.network, road.route, road.reference_lane, road.start_m)
    except NetReadError as exc:  # a ValueError, but of the file, not of the route
        raise ScenarioError(file, "road.network", " ".join(str(exc).split())) from None
    except ValueError as exc:
        text = " ".join(str(exc).split())
        key = "road.reference_lane" if text.startswith("reference lane") else "road.route"
        raise ScenarioError(file, key, text) from None
    except Exception as exc:  # an unreadable network
        raise ScenarioError(file, "road.network", f"cannot be read as a SUMO network: "
                            f"{' '.join(str(exc).split())}") from None
    length = frame.length_m
    if road.start_m >= length:
        raise ScenarioError(file, "road.start_m", f"must lie on the route (0 .. {length:.0f} m), "
                            f"got {road.start_m}")
    for x in detectors.stations_m:
        if x > length:
            raise ScenarioError(file, "detectors.stations_m", f"every station must lie on the "
                                f"route (0 .. {length:.0f} m), got {x}")
    check_demand(sc, frame.n_lanes)
    if traffic.ramp_route:
        check_ramp_route(sc, frame)
    if traffic.lane_demand_vph and len(traffic.lane_demand_vph) != frame.n_lanes:
        raise ScenarioError(file, "traffic.lane_demand_vph", f"must give one demand per lane "
                            f"({frame.n_lanes}), got {len(traffic.lane_demand_vph)}")
    closed = dict(frame.edge_lanes[0].closed)  # (the reference lane is open: road.py)
    if traffic.enabled and len(closed) == frame.n_lanes:
        raise ScenarioError(file, "traffic.enabled", f"the route's first edge "
                            f"{frame.edge_lanes[0].edge!r} has no lane open to cars for the "
                            f"package's traffic")
    for i, q in enumerate(traffic.lane_demand_vph or ()):
        if q > 0 and i in closed and traffic.enabled:
            raise ScenarioError(file, "traffic.lane_demand_vph", f"lane {i} "
                                f"({frame.edge_lanes[0].edge}_{i}) is closed to cars "
                                f"({closed[i]}): its demand must be 0, got {q:g}")
    if sc.formations is not None:
        check_formations(sc, frame)
        return
    # the lateral coordinates on the real lanes, the whole reference on the road
    mapped = to_network(sc, frame)
    if mapped is not sc:  # lanes narrower than the frame's can bring slots together
        check_footprints(mapped, " on the network's lanes")
    check_on_road(mapped, frame)


def check_demand(sc: Scenario, n_lanes: int) -> None:
    """``traffic.demand_vph`` split over the route's first lanes: at most
    MAX_LANE_DEMAND_VPH a lane (SUMO refuses the flow of a larger one without naming
    the scenario's key)."""
    traffic = sc.traffic
    if traffic is None or not traffic.enabled or traffic.lane_demand_vph:
        return
    per_lane = traffic.demand_vph / max(n_lanes, 1)
    if per_lane > MAX_LANE_DEMAND_VPH:
        raise ScenarioError(sc.source, "traffic.demand_vph", f"gives {per_lane:.3g} veh/h per "
                            f"lane over the route's {n_lanes} lanes; at most "
                            f"{MAX_LANE_DEMAND_VPH:g} (more than any lane carries), got "
                            f"{traffic.demand_vph:g}")


def check_sumo_options(sc: Scenario) -> None:
    """``sumo.extra_args`` under the policy of :mod:`sumo_formation.sumo.options`
    (docs/sumo-options.md; relative input files against the scenario file's folder), and
    the user's ``sumo.config``: no port, no saved configuration, no renamed outputs."""
    if sc.sumo is None:
        return
    file, su = sc.source, sc.sumo
    for key, what in (("sumo.extra_args", su.extra_args), ("sumo.config", su.config)):
        if not what:
            continue
        try:
            if key == "sumo.extra_args":
                sumo_args.check(what, base=sumo_args.folder_of(file))
            else:
                sumo_args.check_config(read_sumocfg(what))
        except sumo_args.OptionError as exc:
            prefix = f"{what}: " if key == "sumo.config" else ""
            raise ScenarioError(file, key, f"{prefix}{exc}") from None
        except SumoStartError as exc:
            raise ScenarioError(file, key, f"cannot be checked: {exc}") from None
