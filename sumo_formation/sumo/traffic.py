"""Background demand and the formation's vehicle type and route, as a SUMO route file.

No libsumo / traci here: the functions write XML that SUMO loads with ``-r``.

Randomness (type draws from the ``vTypeDistribution``, speed factors, ``"random"``
depart lanes, Poisson arrivals) is drawn by SUMO itself and is therefore reproducible
through the run's ``--seed`` (:attr:`sumo_formation.sumo.settings.SumoOptions.seed`);
the files written here contain no random numbers.

SUMO semantics used (route-file reference, "Definition of Vehicles, Vehicle Types, and
Routes"): ``<flow vehsPerHour=...>`` inserts vehicles equally spaced in time,
``period="exp(rate)"`` gives Poisson arrivals with ``rate`` [1/s]; ``departSpeed``
``"desired"`` is speed limit x the vehicle's speed factor, ``"max"`` the highest safe
speed, a number is used as is; ``departLane`` is an index, ``"best"``, ``"random"``,
``"free"``, ``"allowed"`` or ``"first"``. A flow whose ``type`` is the id of a
``vTypeDistribution`` draws each vehicle's type by the members' ``probability``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence
from xml.sax.saxutils import quoteattr

#: Car-following models accepted by :class:`VehicleTypeSpec` (SUMO names).
CAR_FOLLOW_MODELS = ("Krauss", "IDM", "EIDM", "ACC", "CACC", "KraussPS", "W99")
#: Lane-change models; SL2015 is required for (and the default with) the sublane model.
LANE_CHANGE_MODELS = ("LC2013", "SL2015")
#: ``departLane`` keywords.
DEPART_LANE_KEYWORDS = ("best", "random", "free", "allowed", "first")
#: ``departSpeed`` keywords.
DEPART_SPEED_KEYWORDS = ("desired", "max", "avg", "speedLimit", "random", "last")


def _num(value: float) -> str:
    value = float(value)
    return str(int(value)) if value.is_integer() else repr(value)


@dataclass(frozen=True)
class VehicleTypeSpec:
    """One SUMO ``<vType>``.

    Parameters
    ----------
    id : str
        vType id.
    vclass : str
        SUMO vehicle class (``passenger``, ``truck``, ...).
    length_m, width_m : float
        Vehicle dimensions [m].
    min_gap_m : float
        Standstill gap to the leader [m].
    max_speed_mps : float
        Maximum speed [m/s].
    accel_mps2, decel_mps2, emergency_decel_mps2 : float
        Maximum acceleration, comfortable and emergency deceleration [m/s^2].
    tau_s : float
        Desired time headway [s].
    sigma : float
        Driver imperfection (Krauss), 0..1.
    speed_factor : float
        Mean of the speed factor (desired speed / speed limit).
    speed_dev : float
        Standard deviation of the speed factor.
    car_follow_model : str
        ``"Krauss"`` (SUMO default), ``"IDM"``, ... (:data:`CAR_FOLLOW_MODELS`).
    lane_change_model : str or None
        ``"LC2013"`` or ``"SL2015"``; ``None``: SUMO's choice (SL2015 when the sublane
        model is on, else LC2013).
    probability : float
        Weight inside a ``vTypeDistribution``.
    color : str
        SUMO colour, e.g. ``"1,1,0"`` or ``"yellow"``.
    params : mapping
        ``<param key value>`` children (e.g. ``{"has.ssm.device": "true"}``).
    attributes : mapping
        Further vType attributes verbatim, e.g. ``{"lcKeepRight": "0.5"}``.
    """

    id: str
    vclass: str = "passenger"
    length_m: float = 4.5
    width_m: float = 1.8
    min_gap_m: float = 2.5
    max_speed_mps: float = 55.0
    accel_mps2: float = 2.6
    decel_mps2: float = 4.5
    emergency_decel_mps2: float = 9.0
    tau_s: float = 1.0
    sigma: float = 0.5
    speed_factor: float = 1.0
    speed_dev: float = 0.1
    car_follow_model: str = "Krauss"
    lane_change_model: str | None = None
    probability: float = 1.0
    color: str | None = None
    params: Mapping[str, str] = field(default_factory=dict)
    attributes: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.car_follow_model not in CAR_FOLLOW_MODELS:
            raise ValueError(f"vType {self.id!r}: car_follow_model must be one of "
                             f"{CAR_FOLLOW_MODELS}, got {self.car_follow_model!r}")
        if self.lane_change_model is not None and self.lane_change_model not in LANE_CHANGE_MODELS:
            raise ValueError(f"vType {self.id!r}: lane_change_model must be one of "
                             f"{LANE_CHANGE_MODELS} or None, got {self.lane_change_model!r}")
        for name in ("length_m", "width_m", "max_speed_mps", "accel_mps2", "decel_mps2",
                     "emergency_decel_mps2", "tau_s", "speed_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"vType {self.id!r}: {name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.sigma <= 1:
            raise ValueError(f"vType {self.id!r}: sigma must be in [0, 1], got {self.sigma}")
        if self.min_gap_m < 0 or self.speed_dev < 0 or self.probability < 0:
            raise ValueError(f"vType {self.id!r}: min_gap_m, speed_dev, probability must be >= 0")

    def to_xml(self, indent: str = "    ", in_distribution: bool = False) -> str:
        """The ``<vType>`` element (with ``probability`` inside a distribution)."""
        attrs = {
            "id": self.id, "vClass": self.vclass, "length": _num(self.length_m),
            "width": _num(self.width_m), "minGap": _num(self.min_gap_m),
            "maxSpeed": _num(self.max_speed_mps), "accel": _num(self.accel_mps2),
            "decel": _num(self.decel_mps2), "emergencyDecel": _num(self.emergency_decel_mps2),
            "tau": _num(self.tau_s), "sigma": _num(self.sigma),
            "speedFactor": _num(self.speed_factor), "speedDev": _num(self.speed_dev),
            "carFollowModel": self.car_follow_model,
        }
        if self.lane_change_model is not None:
            attrs["laneChangeModel"] = self.lane_change_model
        if self.color is not None:
            attrs["color"] = self.color
        if in_distribution:
            attrs["probability"] = _num(self.probability)
        attrs.update({str(k): str(v) for k, v in self.attributes.items()})
        head = f"{indent}<vType " + " ".join(f"{k}={quoteattr(str(v))}" for k, v in attrs.items())
        if not self.params:
            return head + "/>"
        body = "".join(f"\n{indent}    <param key={quoteattr(str(k))} value={quoteattr(str(v))}/>"
                       for k, v in self.params.items())
        return head + ">" + body + f"\n{indent}</vType>"


def default_background_vtypes(car_share: float = 0.9, car_follow_model: str = "Krauss",
                              lane_change_model: str | None = None,
                              min_gap_lat_m: float | None = None) -> tuple[VehicleTypeSpec, ...]:
    """Motorway mix: passenger cars and trucks.

    Parameters
    ----------
    car_share : float
        Probability of a car; trucks get ``1 - car_share``.
    car_follow_model : str
        For both types (``"Krauss"`` or ``"IDM"``, ...).
    lane_change_model : str or None
        For both types (``"LC2013"``, ``"SL2015"`` or ``None``).
    min_gap_lat_m : float or None
        Lateral gap the sublane model keeps to other vehicles (vType ``minGapLat``) [m];
        None: SUMO's default (0.6 m).

    Returns
    -------
    tuple of VehicleTypeSpec
        ``bg_car`` (4.5 m x 1.8 m, speed factor 1.0 +- 0.1) and ``bg_truck`` (12 m x
        2.55 m, max 25 m/s, speed factor 0.9 +- 0.05).
    """
    if not 0 <= car_share <= 1:
        raise ValueError(f"car_share must be in [0, 1], got {car_share}")
    lat = {} if min_gap_lat_m is None else {"minGapLat": _num(min_gap_lat_m)}
    car = VehicleTypeSpec(id="bg_car", vclass="passenger", length_m=4.5, width_m=1.8,
                          max_speed_mps=55.0, accel_mps2=2.6, decel_mps2=4.5,
                          probability=car_share, color="0.8,0.8,0.8",
                          car_follow_model=car_follow_model, lane_change_model=lane_change_model,
                          attributes=lat)
    truck = VehicleTypeSpec(id="bg_truck", vclass="truck", length_m=12.0, width_m=2.55,
                            min_gap_m=2.5, max_speed_mps=25.0, accel_mps2=1.0, decel_mps2=4.0,
                            emergency_decel_mps2=7.0, speed_factor=0.9, speed_dev=0.05,
                            probability=1.0 - car_share, color="0.4,0.4,0.6",
                            car_follow_model=car_follow_model, lane_change_model=lane_change_model,
                            attributes=lat)
    return tuple(t for t in (car, truck) if t.probability > 0)


def formation_vtype(id: str = "formation", *, length_m: float = 5.0, width_m: float = 1.8,
                    max_speed_mps: float = 70.0, color: str = "1,0,0", ssm: bool = True,
                    fcd: bool = True) -> VehicleTypeSpec:
    """vType of the formation vehicles (driven by the actuator, not by SUMO's models).

    Parameters
    ----------
    id : str
        vType id.
    length_m, width_m : float
        Dimensions [m] (5.0 x 1.8 by default).
    max_speed_mps : float
        Must exceed every plant speed [m/s]: moveToXY warns when the implied speed is
        above it.
    color : str
        SUMO colour.
    ssm : bool
        Equip every formation vehicle with an SSM device (vType param ``has.ssm.device``).
    fcd : bool
        Give them an FCD device (vType param ``has.fcd.device``), so they are in fcd.xml
        also when ``SumoOptions.fcd_all_vehicles`` is False.

    Returns
    -------
    VehicleTypeSpec
        Speed factor exactly 1 (no deviation), sigma 0, minGap 0.5 m; accel / decel
        bounds are not used (speed mode 32) but are reported to SUMO as 5 / 9 m/s^2.
    """
    params = {}
    if ssm:
        params["has.ssm.device"] = "true"
    if fcd:
        params["has.fcd.device"] = "true"
    return VehicleTypeSpec(id=id, vclass="passenger", length_m=length_m, width_m=width_m,
                           min_gap_m=0.5, max_speed_mps=max_speed_mps, accel_mps2=5.0,
                           decel_mps2=9.0, emergency_decel_mps2=9.0, sigma=0.0,
                           speed_factor=1.0, speed_dev=0.0, color=color, params=params)


@dataclass(frozen=True)
class FlowSpec:
    """One background ``<flow>``.

    Parameters
    ----------
    vehs_per_hour : float
        Demand [veh/h].
    depart_lane : int or str
        Lane index (0 = rightmost) or a keyword of :data:`DEPART_LANE_KEYWORDS`.
    depart_speed : float or str
        [m/s], or a keyword of :data:`DEPART_SPEED_KEYWORDS` (``"desired"`` default).
    arrivals : {"uniform", "poisson"}
        Equally spaced departures (``vehsPerHour``) or Poisson arrivals
        (``period="exp(rate)"``, drawn by SUMO).
    vtype : str or None
        vType or vTypeDistribution id; ``None``: the distribution of
        :func:`write_routes`.
    id : str or None
        Flow id; ``None``: ``bg_<lane index>``, or ``bg_<keyword>_<n>`` for a keyword
        lane (n = position in the flow list). SUMO names the vehicles ``<flow id>.<k>``.
    depart_pos : str
        ``departPos`` (``"base"``: the vehicle fully on the lane at its start).
    begin_s, end_s : float or None
        The flow's own time window [s]; None: :func:`write_routes`' ``begin_s`` /
        ``end_s``.
    """

    vehs_per_hour: float
    depart_lane: int | str = "best"
    depart_speed: float | str = "desired"
    arrivals: str = "uniform"
    vtype: str | None = None
    id: str | None = None
    depart_pos: str = "base"
    begin_s: float | None = None  # its own time window [s]; None: write_routes' window
    end_s: float | None = None

    def __post_init__(self) -> None:
        if not self.vehs_per_hour >= 0:
            raise ValueError(f"vehs_per_hour must be >= 0, got {self.vehs_per_hour}")
        if isinstance(self.depart_lane, str) and self.depart_lane not in DEPART_LANE_KEYWORDS:
            raise ValueError(f"depart_lane must be a lane index or one of "
                             f"{DEPART_LANE_KEYWORDS}, got {self.depart_lane!r}")
        if isinstance(self.depart_lane, int) and self.depart_lane < 0:
            raise ValueError(f"depart_lane must be >= 0, got {self.depart_lane}")
        if isinstance(self.depart_speed, str):
            if self.depart_speed not in DEPART_SPEED_KEYWORDS:
                raise ValueError(f"depart_speed must be [m/s] or one of "
                                 f"{DEPART_SPEED_KEYWORDS}, got {self.depart_speed!r}")
        elif not self.depart_speed >= 0:
            raise ValueError(f"depart_speed must be >= 0, got {self.depart_speed}")
        if self.arrivals not in ("uniform", "poisson"):
            raise ValueError(f"arrivals must be 'uniform' or 'poisson', got {self.arrivals!r}")


def per_lane_flows(vehs_per_hour_per_lane: float | Sequence[float], n_lanes: int | None = None,
                   **kwargs) -> tuple[FlowSpec, ...]:
    """One flow per lane, departing on that lane.

    Parameters
    ----------
    vehs_per_hour_per_lane : float or sequence of float
        Demand per lane [veh/h]; a scalar is used for each of ``n_lanes`` lanes, a
        sequence gives lane 0 (rightmost), 1, ...
    n_lanes : int, optional
        Number of lanes (required with a scalar demand).
    **kwargs
        Further :class:`FlowSpec` fields (``depart_speed``, ``arrivals``, ``vtype``).

    Returns
    -------
    tuple of FlowSpec
        Flow ``bg_<lane>`` with ``depart_lane=<lane>``; lanes with zero demand omitted.
    """
    if isinstance(vehs_per_hour_per_lane, (int, float)):
        if n_lanes is None:
            raise ValueError("n_lanes is required with a scalar demand")
        demand = [float(vehs_per_hour_per_lane)] * int(n_lanes)
    else:
        demand = [float(q) for q in vehs_per_hour_per_lane]
        if n_lanes is not None and len(demand) != n_lanes:
            raise ValueError(f"{len(demand)} lane demands for n_lanes={n_lanes}")
    return tuple(FlowSpec(vehs_per_hour=q, depart_lane=i, id=f"bg_{i}", **kwargs)
                 for i, q in enumerate(demand) if q > 0)


def split_total_flow(total_vehs_per_hour: float, n_lanes: int,
                     shares: Sequence[float] | None = None, **kwargs) -> tuple[FlowSpec, ...]:
    """Split a total demand over lanes.

    Parameters
    ----------
    total_vehs_per_hour : float
        Demand over all lanes [veh/h].
    n_lanes : int
        Number of lanes.
    shares : sequence of float, optional
        Share of each lane (0 = rightmost), normalised to sum 1; default equal shares.
    **kwargs
        Further :class:`FlowSpec` fields.

    Returns
    -------
    tuple of FlowSpec
        As :func:`per_lane_flows`.
    """
    if n_lanes < 1:
        raise ValueError(f"n_lanes must be >= 1, got {n_lanes}")
    w = [1.0] * n_lanes if shares is None else [float(s) for s in shares]
    if len(w) != n_lanes or min(w) < 0 or sum(w) <= 0:
        raise ValueError(f"shares must be {n_lanes} non-negative numbers with a positive sum")
    total = sum(w)
    return per_lane_flows([total_vehs_per_hour * s / total for s in w], **kwargs)


def write_routes(path: str | os.PathLike, route_edges: Sequence[str],
                 flows: Sequence[FlowSpec] = (),
                 vtypes: Sequence[VehicleTypeSpec] | None = None, *,
                 begin_s: float = 0.0, end_s: float = 3600.0,
                 background_route_id: str = "background",
                 distribution_id: str = "background_mix",
                 formation_type: VehicleTypeSpec | None = None,
                 formation_route_id: str = "formation",
                 formation_route_edges: Sequence[str] | None = None,
                 more_routes: Sequence[tuple[str, Sequence[str], Sequence[FlowSpec]]] = (),
                 vtypes_more: Sequence[VehicleTypeSpec] = ()) -> Path:
    """Write a SUMO route file: background vTypes, flows, formation vType and route.

    Parameters
    ----------
    path : path-like
        Output ``.rou.xml``.
    route_edges : sequence of str
        Edge ids of the background route, in driving order.
    flows : sequence of FlowSpec
        Background flows (e.g. :func:`per_lane_flows`); may be empty.
    vtypes : sequence of VehicleTypeSpec, optional
        Background types, written as ``vTypeDistribution`` ``distribution_id`` (weights:
        ``probability``); default :func:`default_background_vtypes`.
    begin_s, end_s : float
        Time window of the flows [s].
    background_route_id : str
        Id of the background route.
    distribution_id : str
        Id of the vType distribution (the default ``type`` of every flow).
    formation_type : VehicleTypeSpec, optional
        Default :func:`formation_vtype`.
    formation_route_id : str
        Id of the formation route.
    formation_route_edges : sequence of str, optional
        Edges of the formation route; default ``route_edges``.
    more_routes : sequence of (route id, edges, flows)
        Further background routes (an on-ramp's) and their flows (flow ids must differ
        from the main route's).
    vtypes_more : sequence of VehicleTypeSpec
        Further vTypes outside the background distribution (e.g. the vehicles of a
        penetration study's native formations).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if not route_edges:
        raise ValueError("route_edges must not be empty")
    if not end_s > begin_s:
        raise ValueError(f"end_s must be > begin_s, got {end_s} <= {begin_s}")
    vtypes = tuple(default_background_vtypes() if vtypes is None else vtypes)
    formation_type = formation_type or formation_vtype()
    ids = [t.id for t in vtypes] + [formation_type.id, distribution_id] + [
        t.id for t in vtypes_more]
    if len(set(ids)) != len(ids):
        raise ValueError(f"vType / distribution ids must be unique, got {ids}")
    if flows and not vtypes:
        raise ValueError("flows need at least one background vType")
    lines = ["<?xml version=\"1.0\" encoding=\"UTF-8\"?>",
             "<!-- written by sumo_formation.sumo.traffic.write_routes -->",
             "<routes xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" "
             "xsi:noNamespaceSchemaLocation=\"http://sumo.dlr.de/xsd/routes_file.xsd\">",
             formation_type.to_xml()] + [t.to_xml() for t in vtypes_more]
    if vtypes:
        lines.append(f"    <vTypeDistribution id={quoteattr(distribution_id)}>")
        lines += [t.to_xml(indent="        ", in_distribution=True) for t in vtypes]
        lines.append("    </vTypeDistribution>")
    lines.append(f"    <route id={quoteattr(background_route_id)} "
                 f"edges={quoteattr(' '.join(route_edges))}/>")
    f_edges = route_edges if formation_route_edges is None else formation_route_edges
    if formation_route_id == background_route_id and list(f_edges) != list(route_edges):
        raise ValueError("formation_route_id equals background_route_id but the edges differ")
    if formation_route_id != background_route_id:
        lines.append(f"    <route id={quoteattr(formation_route_id)} "
                     f"edges={quoteattr(' '.join(f_edges))}/>")
    for rid, edges, _ in more_routes:
        lines.append(f"    <route id={quoteattr(rid)} edges={quoteattr(' '.join(edges))}/>")
    seen = set()
    routed = [(background_route_id, fl) for fl in flows] + [
        (rid, fl) for rid, _, fls in more_routes for fl in fls]
    flow_lines: list[tuple[float, int, str]] = []
    for n, (route_of, fl) in enumerate(routed):
        if fl.id:
            fid = fl.id
        elif isinstance(fl.depart_lane, int):
            fid = f"bg_{fl.depart_lane}"
        else:
            fid = f"bg_{fl.depart_lane}_{n}"
        if fid in seen:
            fid = f"{fid}_{n}"
        seen.add(fid)
        if fl.vehs_per_hour <= 0:
            continue
        rate = (f'vehsPerHour="{_num(fl.vehs_per_hour)}"' if fl.arrivals == "uniform"
                else f'period="exp({_num(fl.vehs_per_hour / 3600.0)})"')
        speed = fl.depart_speed if isinstance(fl.depart_speed, str) else _num(fl.depart_speed)
        begin = begin_s if fl.begin_s is None else fl.begin_s
        flow_lines.append((begin, len(flow_lines),
            f"    <flow id={quoteattr(fid)} type={quoteattr(fl.vtype or distribution_id)} "
            f"route={quoteattr(route_of)} "
            f"begin=\"{_num(begin)}\" "
            f"end=\"{_num(end_s if fl.end_s is None else fl.end_s)}\" {rate} departLane=\"{fl.depart_lane}\" "
            f"departPos={quoteattr(fl.depart_pos)} departSpeed=\"{speed}\"/>"))
    # SUMO reads a route file in departure order (--route-steps ahead of its clock): a
    # flow written after one that begins later is read after its own begin and dropped,
    # so the flows go out sorted by begin (stable: flows of one begin keep their order)
    lines += [line for _, _, line in sorted(flow_lines)]
    lines.append("</routes>")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
