"""Road frame: the paper's (x, y) road coordinates on a SUMO network.

The controller works in a road-aligned frame:

* ``s`` (the paper's *x*) [m] runs along a reference path in the driving direction;
* ``d`` (the paper's *y*) [m] is lateral, **positive to the left** of the driving
  direction, ``d = 0`` on the centreline of the reference lane.

The reference path is the centreline of one lane (``ref_lane_index``, a SUMO lane
index: 0 is the rightmost lane) along a route, read from the network with
:mod:`sumolib`; no coordinates are hard-coded.  For the paper's four-lane road the
reference lane is the second lane from the left, SUMO index 2 of 0..3, so the lane
centres are at ``d = +5`` (index 3), ``0`` (2), ``-5`` (1) and ``-10`` m (0).

Origin of ``s``
---------------
The *path position* ``p`` [m] is the arc length along the reference polyline from the
start of the first route edge's reference lane.  The frame coordinate is
``s = p - s_origin_m``: a scenario that says "the formation starts at route position
S0" builds the frame with ``s_origin_m=S0`` and then paper ``x = 0`` is at path position
S0 (``s`` is negative on the part of the route before it).

Geometry
--------
The reference polyline ``P_0 .. P_{N-1}`` (vertices closer than ``merge_tol_m`` merged)
carries a discrete Frenet frame.  On segment ``i`` with unit tangent ``t_i``, left normal
``n_i`` and length ``L_i``, at fraction ``u = (p - p_i)/L_i``::

    X(p, d) = P_i + u (P_{i+1} - P_i) + d ((1 - u) m_i + u m_{i+1})

with the miter vectors ``m_j = (n_{j-1} + n_j) / (1 + n_{j-1} . n_j)`` at interior
vertices (``m = n`` at the two ends).  Because ``m_i . n_i = m_{i+1} . n_i = 1``:

* a line of constant ``d`` is the polyline offset by ``d`` with miter joints, exactly
  the way netconvert builds the other lanes from the edge line, so the centre of a
  lane ``k`` is a line of constant ``d`` (to the precision of the net file);
* ``d`` is the perpendicular distance to the segment's line, and the map is
  continuous across vertices and has an exact closed-form inverse (:meth:`to_road`);
  ``|d|`` is also the distance to the polyline, except in the thin wedge outside each
  kink, where the nearest polyline point is the vertex and the distance exceeds
  ``|d|`` by at most ``|d| kink^2 / 8`` (1.2e-5 m at ``|d| = 15`` m on the curved net);
* ``dX/dp = t_i (1 - kappa_i d)`` with ``kappa_i = -((m_{i+1} - m_i) . t_i) / L_i``
  [1/m], the discrete curvature (exactly ``1/R`` for the tangent polygons of the arcs
  of ``networks/curved.*``).

Beyond both ends the path continues straight along the end segments.  The path
heading returned by :meth:`to_xy` is the segment heading, i.e. piecewise constant; on
``networks/curved.net.xml`` it steps by 2.5 mrad (0.14 deg) every 2 m.

Accuracy measured on the committed networks (``tests/test_road.py``, grid over the
whole route +-20 m and ``|d| <= 15`` m): the round trip ``to_road(to_xy(s, d))``
reproduces ``(s, d)`` to 5e-13 m on both networks (tested < 1e-9 m), and the vertices
of the SUMO lane shapes of index 3, 2, 1, 0 map to ``d = +5, 0, -5, -10`` m exactly on
the straight net and within 1.4e-5 m on the curved one (net coordinates have 1e-6 m
resolution).  Driving vehicles through ``traci.vehicle.moveToXY`` with positions from
:meth:`to_xy` and angles from :meth:`vehicle_angle_deg`, SUMO reports back the same
position (< 1e-12 m through :meth:`to_road`), lane and angle.

The net is read by :mod:`sumo_formation.sumo.netread` (plain or gzipped, only the route's
part, cached per process); no SUMO runtime (libsumo/traci).
"""

from __future__ import annotations

import bisect
import math
import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["RoadFrame", "heading_to_sumo_angle_deg", "sumo_angle_to_heading_rad"]

#: Largest direction change accepted between consecutive segments of the path [rad].
MAX_KINK_RAD = math.pi / 2.0

# Query points processed at once by the brute-force searches of to_road (memory bound).
_CHUNK_ELEMENTS = 2_000_000
# Relative tolerance on the segment fraction u when selecting a segment in to_road.
U_TOL = 1e-9


def heading_to_sumo_angle_deg(heading_rad):
    """SUMO vehicle angle of a heading.

    Parameters
    ----------
    heading_rad : array_like
        Heading, counter-clockwise from the +X axis (east) [rad].

    Returns
    -------
    numpy.ndarray
        SUMO angle, clockwise from north (0 = north, 90 = east), in [0, 360) [deg].
    """
    angle = np.mod(90.0 - np.degrees(np.asarray(heading_rad, dtype=float)), 360.0)
    return np.where(angle >= 360.0, angle - 360.0, angle)


def sumo_angle_to_heading_rad(angle_deg):
    """Heading of a SUMO vehicle angle (inverse of :func:`heading_to_sumo_angle_deg`).

    Parameters
    ----------
    angle_deg : array_like
        SUMO angle, clockwise from north [deg].

    Returns
    -------
    numpy.ndarray
        Heading, counter-clockwise from east, in (-pi, pi] [rad].
    """
    h = np.radians(90.0 - np.asarray(angle_deg, dtype=float))
    return np.pi - np.mod(np.pi - h, 2.0 * np.pi)


def _merge_points(shapes: Sequence[np.ndarray], tol: float) -> tuple[np.ndarray, list[int]]:
    """Concatenate polylines, dropping points closer than ``tol`` [m] to the last kept one.

    Returns the merged vertices and, per input shape, the index of the merged vertex
    that stands for its first point.
    """
    kept: list[np.ndarray] = []
    starts: list[int] = []
    for shape in shapes:
        for j, q in enumerate(np.asarray(shape, dtype=float)[:, :2]):
            if kept and math.hypot(q[0] - kept[-1][0], q[1] - kept[-1][1]) < tol:
                if j == 0:
                    starts.append(len(kept) - 1)
                continue
            if j == 0:
                starts.append(len(kept))
            kept.append(q)
    return np.array(kept, dtype=float).reshape(-1, 2), starts


def _centres(widths: np.ndarray, ref_index: int) -> np.ndarray:
    """``d`` of each lane centre, by SUMO index, from the lane widths, the reference lane
    at ``d = 0`` [m]."""
    centres = np.zeros(len(widths))
    for k in range(ref_index + 1, len(widths)):
        centres[k] = centres[k - 1] + 0.5 * (widths[k - 1] + widths[k])
    for k in range(ref_index - 1, -1, -1):
        centres[k] = centres[k + 1] - 0.5 * (widths[k + 1] + widths[k])
    return centres


def _worst_lane(lanes, offsets, centres, tol: float):
    """(lane, its vertex's d, the d expected) of the first lane with a vertex more than
    ``tol`` [m] from ``centres``; None when every vertex is within it."""
    for lane, d in zip(lanes, offsets):
        if d.size == 0:
            continue
        expected = centres[lane.getIndex()]
        worst = float(d[np.argmax(np.abs(d - expected))])
        if abs(worst - expected) > tol:
            return lane, worst, float(expected)
    return None


def _even_spacing(lanes, offsets, ref_index: int, tol: float) -> float | None:
    """The spacing [m] of lanes that lie evenly spaced, each parallel to the reference
    lane (every vertex within ``tol`` of its lane's median ``d``, the medians'
    differences equal within ``tol`` and at least each lane's width less ``tol``); None
    otherwise."""
    if len(lanes) < 2 or any(d.size == 0 for d in offsets):
        return None
    med = np.array([float(np.median(d)) for d in offsets])
    if any(np.abs(d - m).max() > tol for d, m in zip(offsets, med)):
        return None
    gaps = np.diff(med)
    widths = np.array([lane.getWidth() for lane in lanes])
    if gaps.max() - gaps.min() > tol or (gaps < 0.5 * (widths[:-1] + widths[1:]) - tol).any():
        return None
    return round(float(gaps.mean()), 3)


#: SUMO's vehicle class of the formation's vehicles (traffic.formation_vtype): a lane
#: closed to it (SUMO's allow / disallow) is no road for a formation.
FORMATION_VCLASS = "passenger"


@dataclass(frozen=True)
class EdgeLanes:
    """The lanes of one route edge in the road frame.

    Attributes
    ----------
    edge : str
    ref_index : int
        SUMO index, on this edge, of the lane the reference path follows.
    widths_m, centres_d : ndarray, shape (n_lanes,)
        Lane widths and the ``d`` of their centres, by SUMO index [m].
    closed : tuple of (int, str)
        The lanes closed to FORMATION_VCLASS, with their permissions.
    """

    edge: str
    ref_index: int
    widths_m: np.ndarray
    centres_d: np.ndarray
    #: (SUMO index, its allow / disallow) of each lane closed to the formation's
    #: vehicle class (FORMATION_VCLASS): a sidewalk, a bike or bus lane, rail
    closed: tuple = ()

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Right and left boundary ``d`` of each lane [m]."""
        return self.centres_d - 0.5 * self.widths_m, self.centres_d + 0.5 * self.widths_m

    def lane_at(self, d: float) -> int | None:
        """SUMO index of the lane holding ``d`` (boundaries included), None off the road."""
        lo, hi = self.bounds
        hit = np.flatnonzero((d >= lo - 1e-9) & (d <= hi + 1e-9))
        return int(hit[0]) if hit.size else None


class RoadFrame:
    """Road-aligned frame (s, d) along the reference lane of a route.

    Usually built with :meth:`from_net`.  All methods are vectorised over numpy arrays
    of any (broadcastable) shape and return arrays of the broadcast shape (0-d arrays
    for scalar input).

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Vertices of the reference path (the reference lane centreline) in network
        coordinates [m], in the driving direction, N >= 2.
    lane_widths_m : sequence of float
        Width of each lane, by SUMO lane index (0 = rightmost) [m].
    ref_lane_index : int
        SUMO index of the reference lane (the lane of ``d = 0``).
    s_origin_m : float, optional
        Path position of ``s = 0`` [m] (see the module docstring).  Default 0.
    route_edges : sequence of str, optional
        Edge ids of the route (informative; used by :meth:`edge_index_at`).
    edge_start_path_m : sequence of float, optional
        Path position of the start of each route edge [m]; default: one edge from 0.
    merge_tol_m : float, optional
        Consecutive vertices closer than this are merged [m].  Default 1e-3.

    Attributes
    ----------
    points : numpy.ndarray, shape (N, 2)
        Merged vertices of the reference path [m].
    path_pos_m : numpy.ndarray, shape (N,)
        Path position of each vertex [m] (0 at the first vertex).
    length_m : float
        Length of the reference path [m].
    s_origin_m : float
        Path position of ``s = 0`` [m].
    s_min, s_max : float
        ``s`` at the start and the end of the path [m].
    lane_widths_m : numpy.ndarray
        Lane widths by SUMO lane index [m].
    lane_centres_d : numpy.ndarray
        ``d`` of each lane centre by SUMO lane index [m].
    lane_bounds_d : numpy.ndarray, shape (n_lanes + 1,)
        ``d`` of the lane boundaries, from the right edge of lane 0 to the left edge
        of the leftmost lane [m].
    route_edges : tuple of str
        Route edge ids.
    edge_start_path_m : numpy.ndarray
        Path position of the start of each route edge [m].
    """

    def __init__(self, points, lane_widths_m: Sequence[float], ref_lane_index: int,
                 s_origin_m: float = 0.0, *, route_edges: Sequence[str] = (),
                 edge_start_path_m: Sequence[float] | None = None,
                 merge_tol_m: float = 1e-3):
        pts, _ = _merge_points([np.asarray(points, dtype=float)], merge_tol_m)
        if len(pts) < 2:
            raise ValueError("the reference path needs at least two distinct points")
        widths = np.asarray(lane_widths_m, dtype=float)
        if widths.ndim != 1 or len(widths) == 0 or np.any(widths <= 0):
            raise ValueError(f"invalid lane widths {lane_widths_m!r}")
        if not 0 <= ref_lane_index < len(widths):
            raise ValueError(f"ref_lane_index {ref_lane_index} not in 0..{len(widths) - 1}")

        self.points = pts
        edge_vec = np.diff(pts, axis=0)
        seg_len = np.hypot(edge_vec[:, 0], edge_vec[:, 1])
        tangent = edge_vec / seg_len[:, None]
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # left normal
        cos_kink = np.sum(normal[:-1] * normal[1:], axis=1)
        if np.any(cos_kink <= math.cos(MAX_KINK_RAD) + 1e-12):
            j = int(np.argmin(cos_kink)) + 1
            raise ValueError(f"reference path kinks by more than {math.degrees(MAX_KINK_RAD):g}"
                             f" deg at vertex {j} {tuple(pts[j])}")
        miter = np.empty_like(pts)
        miter[0] = normal[0]
        miter[-1] = normal[-1]
        miter[1:-1] = (normal[:-1] + normal[1:]) / (1.0 + cos_kink)[:, None]

        self._edge_vec = edge_vec
        self._seg_len = seg_len
        self._tangent = tangent
        self._normal = normal
        self._miter = miter
        self._heading = np.arctan2(tangent[:, 1], tangent[:, 0])
        # along-segment components of the miter vectors of the segment's two vertices
        self._a_t = np.sum(miter[:-1] * tangent, axis=1)
        self._b_t = np.sum(miter[1:] * tangent, axis=1) - self._a_t
        self.path_pos_m = np.concatenate([[0.0], np.cumsum(seg_len)])
        self.length_m = float(self.path_pos_m[-1])
        self.s_origin_m = float(s_origin_m)
        self.s_min = -self.s_origin_m
        self.s_max = self.length_m - self.s_origin_m

        self.ref_lane_index = int(ref_lane_index)
        self._set_lanes(widths)
        self.route_edges = tuple(route_edges)
        if edge_start_path_m is None:
            edge_start_path_m = [0.0] * max(1, len(self.route_edges))
        self.edge_start_path_m = np.asarray(edge_start_path_m, dtype=float)
        self.net_file: str | None = None
        #: Per route edge, its lanes in the frame (from_net); one table for all otherwise.
        self.edge_lanes: list[EdgeLanes] = [
            EdgeLanes("", self.ref_lane_index, self.lane_widths_m, self.lane_centres_d)]

    def _set_lanes(self, widths: np.ndarray) -> None:
        """The frame's lane table (the first route edge's): widths, centres, bounds."""
        self.lane_widths_m = widths
        centres = _centres(widths, self.ref_lane_index)
        self.lane_centres_d = centres
        self.lane_bounds_d = np.concatenate([centres - 0.5 * widths,
                                             [centres[-1] + 0.5 * widths[-1]]])

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_net(cls, net_file: str | os.PathLike, route_edges: Sequence[str],
                 ref_lane_index: int, s_origin_m: float = 0.0, *,
                 merge_tol_m: float = 1e-3,
                 check_lanes_tol_m: float | None = 0.1) -> "RoadFrame":
        """Build the frame from a SUMO network.

        The reference path is the shape of lane ``ref_lane_index`` of the first route
        edge, followed from edge to edge through its connections (a lane added or dropped
        on the right shifts SUMO's indices), concatenated in route order; each edge keeps
        its own lane table (:attr:`edge_lanes`); when the net has internal lanes, the internal
        (junction) lanes of the connections between consecutive route edges are
        inserted, so the path is continuous either way.

        Parameters
        ----------
        net_file : path-like
            SUMO ``.net.xml`` (or ``.net.xml.gz``) file.
        route_edges : sequence of str
            Ids of consecutive (connected) edges in driving order.
        ref_lane_index : int
            SUMO index of the reference lane (0 = rightmost); 2 for the paper's road.
        s_origin_m : float, optional
            Path position of ``s = 0`` [m], measured from the start of the first route
            edge's reference lane.  Default 0.
        merge_tol_m : float, optional
            Consecutive shape points closer than this are merged [m].  Default 1e-3
            (netconvert leaves ~1e-5 m overlaps between consecutive edges).
        check_lanes_tol_m : float, optional
            Every vertex of every lane's shape on the route's edges must lie at the ``d``
            its edge's lane widths imply (the reference lane at 0) within this
            tolerance [m], else ``ValueError`` naming the edge; ``None`` skips the
            check.  Default 0.1 (netconvert and OSM imports leave lanes millimetres to
            centimetres off their nominal offsets).

        Returns
        -------
        RoadFrame
        """
        from .netread import load_net  # the route's part of the net, cached; no SUMO runtime

        route_edges = list(route_edges)
        if not route_edges:
            raise ValueError("route_edges is empty")
        net = load_net(net_file, route_edges)
        edges = []
        for eid in route_edges:
            if not net.hasEdge(eid):
                raise ValueError(f"edge {eid!r} not in {net_file}")
            edges.append(net.getEdge(eid))
        n_lanes = edges[0].getLaneNumber()
        if not 0 <= ref_lane_index < n_lanes:
            raise ValueError(f"reference lane {ref_lane_index} not on edge {route_edges[0]!r}, "
                             f"which has lanes 0..{n_lanes - 1}")
        first = edges[0].getLane(ref_lane_index)
        if not first.allows(FORMATION_VCLASS):
            raise ValueError(f"reference lane {ref_lane_index} ({first.getID()}) is closed to "
                             f"{FORMATION_VCLASS} vehicles ({first.permissions()}): the "
                             "reference lane must be one the formation may drive")
        widths = [lane.getWidth() for lane in edges[0].getLanes()]
        # the reference lane, followed from edge to edge through its connections (a lane
        # added or dropped on the right shifts SUMO's indices)
        ref_lanes = [edges[0].getLane(ref_lane_index)]
        for edge in edges[1:]:
            ref_lanes.append(cls._next_lane(ref_lanes[-1], edge))

        shapes = []
        edge_shape_index = []
        for k, lane in enumerate(ref_lanes):
            edge_shape_index.append(len(shapes))
            shapes.append(np.asarray(lane.getShape(), dtype=float))
            if k + 1 < len(edges):
                for via in cls._via_lanes(net, lane, ref_lanes[k + 1]):
                    shapes.append(np.asarray(via.getShape(), dtype=float))
        points, starts = _merge_points(shapes, merge_tol_m)
        frame = cls(points, widths, ref_lane_index, s_origin_m, route_edges=route_edges,
                    merge_tol_m=merge_tol_m)
        frame.edge_start_path_m = frame.path_pos_m[[starts[i] for i in edge_shape_index]]
        frame.net_file = os.fspath(net_file)
        frame.edge_lanes = []
        for k, (edge, ref) in enumerate(zip(edges, ref_lanes)):
            lo = float(frame.edge_start_path_m[k])
            part = (lo, lo + float(ref.getLength()))
            frame.edge_lanes.append(frame._lane_table(edge, ref.getIndex(), check_lanes_tol_m,
                                                      part))
        first = frame.edge_lanes[0].widths_m
        if not np.array_equal(first, frame.lane_widths_m):  # lanes spaced by their shapes
            frame._set_lanes(first)
            frame.edge_lanes[0] = EdgeLanes(route_edges[0], ref_lane_index, first,
                                            frame.lane_centres_d, frame.edge_lanes[0].closed)
        return frame

    def _lane_table(self, edge, ref_index: int, tol: float | None,
                    part: tuple[float, float] | None = None) -> "EdgeLanes":
        """The lanes of a route edge in the frame: their ``d`` implied by the widths (the
        reference lane at 0), checked against the lane shapes within ``tol`` [m]. With
        ``part`` (the path positions of the edge's own stretch of the reference lane [m])
        only the vertices that project onto that stretch are checked: a vertex at the
        edge's end may project onto the next edge's part of the path, where a lane drop's
        S-curve (an acceleration lane ending) bends the reference path away."""
        lanes = edge.getLanes()
        closed = tuple((lane.getIndex(), lane.permissions()) for lane in lanes
                       if not lane.allows(FORMATION_VCLASS))
        widths = np.array([lane.getWidth() for lane in lanes], dtype=float)
        centres = _centres(widths, ref_index)
        if tol is None:
            return EdgeLanes(edge.getID(), ref_index, widths, centres, closed)
        offsets = [self._lane_offsets(lane, part) for lane in lanes]
        if _worst_lane(lanes, offsets, centres, 0.5 * tol) is None:
            return EdgeLanes(edge.getID(), ref_index, widths, centres, closed)
        # lanes where their shapes put them: a network written by netconvert before SUMO
        # 1.0 spaces its lanes 3.3 m apart whatever their widths (3.2 m by default), and
        # SUMO drives them there. Evenly spaced lanes, each parallel to the reference
        # lane: the frame's lanes are that spacing wide, centred on SUMO's lanes.
        spaced = _even_spacing(lanes, offsets, ref_index, tol)
        if spaced is not None:
            eff = np.full(len(lanes), spaced)
            if _worst_lane(lanes, offsets, _centres(eff, ref_index), tol) is None:
                return EdgeLanes(edge.getID(), ref_index, eff, _centres(eff, ref_index), closed)
        worst = _worst_lane(lanes, offsets, centres, tol)
        if worst is None:  # within the tolerance of the widths' offsets after all
            return EdgeLanes(edge.getID(), ref_index, widths, centres, closed)
        lane, at, expected = worst
        raise ValueError(
            f"edge {edge.getID()!r}: lane {lane.getID()!r} lies at d = {at:.3f} m where its "
            f"width implies {expected:.3f} m (more than {tol:g} m off), and the edge's lanes "
            f"are not evenly spaced parallel to the reference lane; if the network's lane "
            f"shapes are out of date, `netconvert -s {self.net_file or 'NET'} -o "
            f"repaired.net.xml` writes them where SUMO's lane widths put them")

    def _lane_offsets(self, lane, part: tuple[float, float] | None) -> np.ndarray:
        """``d`` of the lane's shape vertices [m], those projecting onto ``part`` (the
        edge's stretch of the reference path) only when given."""
        shape = np.asarray(lane.getShape(), dtype=float)
        s_v, d = self.to_road(shape[:, 0], shape[:, 1])
        d = np.atleast_1d(np.asarray(d, dtype=float))
        if part is not None:
            p = np.atleast_1d(np.asarray(s_v, dtype=float)) + self.s_origin_m
            d = d[(p >= part[0] - 1e-6) & (p <= part[1] + 1e-6)]
        return d

    @staticmethod
    def _next_lane(lane, edge):
        """The lane of ``edge`` that ``lane`` continues into (its connection; straight on
        where there are several)."""
        conns = [c for c in lane.getOutgoing() if c.getToLane().getEdge() is edge]
        if not conns:
            raise ValueError(f"edge {edge.getID()!r}: no connection from lane "
                             f"{lane.getID()!r} (the reference lane) into it; route edges "
                             "must be consecutive")
        straight = [c for c in conns if c.getDirection() == "s"] or conns
        return straight[0].getToLane()

    @staticmethod
    def _via_lanes(net, from_lane, to_lane) -> list:
        """Internal lanes of the connection from ``from_lane`` to ``to_lane`` (maybe none)."""
        conns = [c for c in from_lane.getOutgoing() if c.getToLane() is to_lane]
        if not conns:
            raise ValueError(f"no connection from lane {from_lane.getID()!r} to lane "
                             f"{to_lane.getID()!r}: route edges must be consecutive")
        vias = []
        via_id = conns[0].getViaLaneID()
        while via_id and len(vias) < 16:
            try:
                via = net.getLane(via_id)
            except (KeyError, ValueError):
                break  # internal lanes not loaded
            vias.append(via)
            nxt = [c for c in via.getOutgoing() if c.getViaLaneID()
                   and c.getTo() is to_lane.getEdge()]
            via_id = nxt[0].getViaLaneID() if nxt else ""
        return vias

    # ------------------------------------------------------------------ helpers

    @property
    def n_lanes(self) -> int:
        """Number of lanes."""
        return len(self.lane_widths_m)

    def _locate(self, s):
        """Segment index, fraction u (unclipped) and clipped fraction w of positions s."""
        p = np.asarray(s, dtype=float) + self.s_origin_m
        n_seg = len(self._seg_len)
        i = np.clip(np.searchsorted(self.path_pos_m, p, side="right") - 1, 0, n_seg - 1)
        u = (p - self.path_pos_m[i]) / self._seg_len[i]
        return i, u, np.clip(u, 0.0, 1.0)

    # ------------------------------------------------------------------ mapping

    def to_xy(self, s, d):
        """Network coordinates of road coordinates.

        Parameters
        ----------
        s : array_like
            Longitudinal road coordinate (paper x) [m]; path position ``s + s_origin_m``.
            Outside ``[s_min, s_max]`` the end segments are extended straight.
        d : array_like
            Lateral road coordinate (paper y), positive to the left [m].

        Returns
        -------
        X, Y : numpy.ndarray
            Network coordinates [m].
        heading : numpy.ndarray
            Heading of the reference path at ``s`` (of the segment), counter-clockwise
            from +X, in (-pi, pi] [rad].  Lines of constant ``d`` have this heading.
        """
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        i, u, w = self._locate(s)
        m = self._miter[i] * (1.0 - w)[..., None] + self._miter[i + 1] * w[..., None]
        xy = self.points[i] + u[..., None] * self._edge_vec[i] + d[..., None] * m
        heading = np.where(np.isnan(u), np.nan, self._heading[i])
        return xy[..., 0], xy[..., 1], heading

    def _solve(self, qx, qy, seg):
        """Inverse map restricted to segments ``seg`` (same shape as qx): (u, d, ok)."""
        last = len(self._seg_len) - 1
        rx = qx - self.points[seg, 0]
        ry = qy - self.points[seg, 1]
        d = rx * self._normal[seg, 0] + ry * self._normal[seg, 1]
        r_t = rx * self._tangent[seg, 0] + ry * self._tangent[seg, 1]
        a_t = self._a_t[seg]
        b_t = self._b_t[seg]
        length = self._seg_len[seg]
        denom = length + d * b_t
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(denom > 0.0, (r_t - d * a_t) / denom, np.nan)
        ok = (denom > 0.0) & (u >= -U_TOL) & (u <= 1.0 + U_TOL)
        # straight extensions before the first and after the last vertex
        u_lo = (r_t - d * a_t) / length
        lo = (seg == 0) & (u_lo < 0.0)
        u_hi = (r_t - d * (a_t + b_t)) / length
        hi = (seg == last) & (u_hi > 1.0)
        u = np.where(lo, u_lo, np.where(hi, u_hi, u))
        ok = ok | lo | hi
        return u, d, ok

    def _pick(self, qx, qy, seg):
        """Best candidate segment per point (rows of ``seg``): (seg, u, d, found)."""
        u, d, ok = self._solve(qx[:, None], qy[:, None], seg)
        score = np.where(ok, np.abs(d), np.inf)
        k = np.argmin(score, axis=1)
        rows = np.arange(len(qx))
        return seg[rows, k], u[rows, k], d[rows, k], ok[rows, k]

    def to_road(self, X, Y):
        """Road coordinates of network coordinates (inverse of :meth:`to_xy`).

        Exact inverse of the piecewise-bilinear map of :meth:`to_xy`: where several
        segments contain the point (only possible farther from the path than its
        radius of curvature), the one with the smallest ``|d|`` is taken.

        Parameters
        ----------
        X, Y : array_like
            Network coordinates [m].

        Returns
        -------
        s : numpy.ndarray
            Longitudinal road coordinate [m].
        d : numpy.ndarray
            Lateral road coordinate, positive to the left [m].
        """
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        shape = X.shape
        qx = X.ravel()
        qy = Y.ravel()
        n_pts = len(qx)
        n_vert = len(self.points)
        n_seg = n_vert - 1
        seg_out = np.zeros(n_pts, dtype=np.intp)
        u_out = np.zeros(n_pts)
        d_out = np.zeros(n_pts)
        found = np.zeros(n_pts, dtype=bool)
        chunk = max(1, _CHUNK_ELEMENTS // n_vert)
        window = np.arange(-3, 3)
        for lo in range(0, n_pts, chunk):
            sl = slice(lo, min(n_pts, lo + chunk))
            cx, cy = qx[sl], qy[sl]
            dist2 = ((cx[:, None] - self.points[None, :, 0]) ** 2
                     + (cy[:, None] - self.points[None, :, 1]) ** 2)
            nearest = np.argmin(dist2, axis=1)
            cand = np.clip(nearest[:, None] + window[None, :], 0, n_seg - 1)
            seg_out[sl], u_out[sl], d_out[sl], found[sl] = self._pick(cx, cy, cand)
        missing = np.flatnonzero(~found)
        if len(missing):  # far from the path: try every segment
            chunk = max(1, _CHUNK_ELEMENTS // n_seg)
            all_seg = np.arange(n_seg)
            for lo in range(0, len(missing), chunk):
                idx = missing[lo:lo + chunk]
                cand = np.broadcast_to(all_seg, (len(idx), n_seg))
                res = self._pick(qx[idx], qy[idx], cand)
                seg_out[idx], u_out[idx], d_out[idx], found[idx] = res
        missing = np.flatnonzero(~found)
        if len(missing):  # not covered (beyond a centre of curvature): nearest point
            seg_out[missing], u_out[missing], d_out[missing] = self._nearest(
                qx[missing], qy[missing])
        s = self.path_pos_m[seg_out] + u_out * self._seg_len[seg_out] - self.s_origin_m
        return s.reshape(shape), d_out.reshape(shape)

    def _nearest(self, qx, qy):
        """Fallback: orthogonal projection on the nearest segment (clamped)."""
        rx = qx[:, None] - self.points[None, :-1, 0]
        ry = qy[:, None] - self.points[None, :-1, 1]
        u = np.clip((rx * self._edge_vec[None, :, 0] + ry * self._edge_vec[None, :, 1])
                    / self._seg_len[None, :] ** 2, 0.0, 1.0)
        ex = rx - u * self._edge_vec[None, :, 0]
        ey = ry - u * self._edge_vec[None, :, 1]
        k = np.argmin(ex ** 2 + ey ** 2, axis=1)
        rows = np.arange(len(qx))
        d = rx[rows, k] * self._normal[k, 0] + ry[rows, k] * self._normal[k, 1]
        return k, u[rows, k], d

    # ------------------------------------------------------------------ kinematics

    def curvature(self, s):
        """Discrete curvature of the reference path at ``s``.

        Parameters
        ----------
        s : array_like
            Longitudinal road coordinate [m].

        Returns
        -------
        numpy.ndarray
            Curvature, positive for left turns [1/m]; 0 on the straight extensions.
        """
        i, u, _ = self._locate(s)
        kappa = -self._b_t[i] / self._seg_len[i]
        return np.where((u >= 0.0) & (u <= 1.0), kappa, 0.0)

    def s_rate_scale(self, s, d):
        """Ratio of the speed along a line of constant ``d`` to the rate of ``s``.

        A point moving with ``ds/dt = vs`` at constant ``d`` moves at
        ``s_rate_scale(s, d) * vs`` in the plane; equals ``1 - curvature(s) * d``.

        Parameters
        ----------
        s : array_like
            Longitudinal road coordinate [m].
        d : array_like
            Lateral road coordinate [m].

        Returns
        -------
        numpy.ndarray
            Scale factor [-].
        """
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        return 1.0 - self.curvature(s) * d

    def velocity_to_xy(self, s, d, vs, vd):
        """Network-frame velocity of a point moving in the road frame (exact Jacobian).

        Parameters
        ----------
        s, d : array_like
            Road coordinates [m].
        vs, vd : array_like
            Rates ``ds/dt`` and ``dd/dt`` [m/s].

        Returns
        -------
        vX, vY : numpy.ndarray
            Velocity in network coordinates [m/s].
        """
        s, d, vs, vd = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                             for a in (s, d, vs, vd)))
        i, u, w = self._locate(s)
        along = vs * (1.0 - self.curvature(s) * d)
        m = self._miter[i] * (1.0 - w)[..., None] + self._miter[i + 1] * w[..., None]
        v = along[..., None] * self._tangent[i] + vd[..., None] * m
        return v[..., 0], v[..., 1]

    @staticmethod
    def sumo_angle_deg(path_heading_rad, vs, vd, s_rate_scale=1.0):
        """SUMO angle of a vehicle moving with road-frame velocity ``(vs, vd)``.

        The vehicle heading is ``path_heading + atan2(vd, s_rate_scale * vs)``.  With
        the default ``s_rate_scale = 1`` curvature is ignored (relative error of the
        along-path speed ``curvature * d``, e.g. 1.25 % at ``d = -10`` m on a 800 m
        radius, i.e. < 0.01 deg for ``vd/vs = 0.1``); pass
        :meth:`s_rate_scale` for the heading of the exact map up to < 1.3 mrad * vd/vs,
        or use :meth:`vehicle_angle_deg`.  A stopped vehicle (vs = vd = 0) gets the
        path heading.

        Parameters
        ----------
        path_heading_rad : array_like
            Path heading, e.g. the third output of :meth:`to_xy` [rad].
        vs, vd : array_like
            Road-frame velocity components ``ds/dt``, ``dd/dt`` [m/s].
        s_rate_scale : array_like, optional
            ``1 - curvature * d`` [-]; default 1.

        Returns
        -------
        numpy.ndarray
            SUMO angle, clockwise from north (0 = north, 90 = east), in [0, 360) [deg].
        """
        vs = np.asarray(vs, dtype=float)
        vd = np.asarray(vd, dtype=float)
        heading = np.asarray(path_heading_rad, dtype=float) + np.arctan2(
            vd, np.asarray(s_rate_scale, dtype=float) * vs)
        return heading_to_sumo_angle_deg(heading)

    def vehicle_angle_deg(self, s, d, vs, vd):
        """SUMO angle of the direction of motion, from the exact map Jacobian.

        Parameters
        ----------
        s, d : array_like
            Road coordinates [m].
        vs, vd : array_like
            Rates ``ds/dt``, ``dd/dt`` [m/s].

        Returns
        -------
        numpy.ndarray
            SUMO angle in [0, 360) [deg]; path direction where the velocity is zero.
        """
        vx, vy = self.velocity_to_xy(s, d, vs, vd)
        _, _, path_heading = self.to_xy(s, d)
        moving = (vx != 0.0) | (vy != 0.0)
        heading = np.where(moving, np.arctan2(vy, vx), path_heading)
        return heading_to_sumo_angle_deg(heading)

    # ------------------------------------------------------------------ lanes and edges

    def lane_centre_d(self, lane_index):
        """``d`` of the centre of SUMO lane(s) ``lane_index``.

        Parameters
        ----------
        lane_index : array_like of int
            SUMO lane index, 0 = rightmost.

        Returns
        -------
        numpy.ndarray
            Lateral coordinate of the lane centre [m].
        """
        idx = np.asarray(lane_index)
        if not np.issubdtype(idx.dtype, np.integer):
            raise TypeError(f"lane_index must be integer, got {idx.dtype}")
        if np.any((idx < 0) | (idx >= self.n_lanes)):
            raise IndexError(f"lane index out of range 0..{self.n_lanes - 1}: {lane_index}")
        return self.lane_centres_d[idx]

    def lane_index_at(self, d):
        """SUMO index of the lane containing lateral position(s) ``d``.

        Positions beyond the outer lane boundaries map to the outermost lane; a
        position exactly on a boundary belongs to the lane on its left.

        Parameters
        ----------
        d : array_like
            Lateral road coordinate [m].

        Returns
        -------
        numpy.ndarray of int
            SUMO lane index (0 = rightmost).
        """
        return np.searchsorted(self.lane_bounds_d[1:-1], np.asarray(d, dtype=float),
                               side="right")

    def edge_index_at(self, s):
        """Index into :attr:`route_edges` of the edge at road coordinate(s) ``s``.

        Parameters
        ----------
        s : array_like
            Longitudinal road coordinate [m].

        Returns
        -------
        numpy.ndarray of int
            Edge index (clipped to the route).
        """
        p = np.asarray(s, dtype=float) + self.s_origin_m
        return np.clip(np.searchsorted(self.edge_start_path_m, p, side="right") - 1,
                       0, len(self.edge_start_path_m) - 1)

    def edge_index_of(self, s: float) -> int:
        """:meth:`edge_index_at` of one position, as an int, without NumPy's scalar
        machinery (the formations in the demand ask it every step): ``bisect_right`` is
        searchsorted's ``side="right"`` on the same doubles (a NaN position too goes
        past the last edge), the index clipped to the route as there."""
        starts = self.edge_start_path_m
        cached = self.__dict__.get("_edge_starts")
        if cached is None or cached[0] is not starts:  # from_net sets the array later
            cached = self._edge_starts = (starts, starts.tolist())
        i = bisect.bisect_right(cached[1], float(s) + self.s_origin_m) - 1
        last = len(cached[1]) - 1
        return 0 if i < 0 else (last if i > last else i)

    def lanes_at(self, s: float) -> EdgeLanes:
        """The lanes of the route edge at road coordinate ``s`` [m]."""
        return self.edge_lanes[self.edge_index_of(s)]

    def edge_id_at(self, s):
        """Edge id(s) at road coordinate(s) ``s`` (object array of str)."""
        if not self.route_edges:
            raise ValueError("frame has no route edges")
        return np.asarray(self.route_edges, dtype=object)[self.edge_index_at(s)]

    def edge_start_s(self, edge_id: str) -> float:
        """Road coordinate ``s`` of the start of a route edge [m]."""
        return float(self.edge_start_path_m[self.route_edges.index(edge_id)]
                     - self.s_origin_m)

    def __repr__(self) -> str:
        return (f"RoadFrame(net={self.net_file!r}, edges={list(self.route_edges)}, "
                f"ref_lane={self.ref_lane_index}, length={self.length_m:.3f} m, "
                f"s_origin={self.s_origin_m:g} m, vertices={len(self.points)})")
