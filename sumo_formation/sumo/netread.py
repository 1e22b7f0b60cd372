"""A fast, partial reader of SUMO networks: only what the road frame needs.

:func:`read_net` streams a ``.net.xml`` or ``.net.xml.gz`` (gzip told by its magic bytes,
not its name) with :func:`xml.etree.ElementTree.iterparse`, clearing every element once
seen, and keeps:

* the given route edges: id, from / to node, lanes (id, index, width, speed, length and
  the shape as a ``(k, 2)`` float array);
* the connections leaving those edges' lanes, with their ``via`` (internal) lanes; the
  internal edges of the junctions at the route edges' ends, with their lanes' shapes, and
  the connections leaving those internal lanes (the chain of a junction's internal lanes);
* the ``location`` element (netOffset, convBoundary, origBoundary, projParameter).

The objects answer the subset of :mod:`sumolib`'s Net API that
:meth:`~sumo_formation.sumo.road.RoadFrame.from_net` and the other readers of the package
use (``hasEdge``, ``getEdge``, ``getLane``, ``edge.getLanes`` ..., ``lane.getShape`` ...,
``connection.getToLane`` / ``getViaLaneID`` / ``getTo``), with sumolib's semantics
(a lane's width defaults to 3.2 m, shapes drop z; each lane and edge is one object, so
``is`` comparisons hold).

:func:`load_net` is the cached entry: one read per (resolved path, mtime, size, route)
per process, so a run (the checks at load time, the co-simulation, the recorder, the
plots) reads its network once.

A file that is not a SUMO network (garbage, a truncated gzip, no ``<net>`` root) raises
:class:`NetReadError`, a :class:`ValueError` naming the file.
"""

from __future__ import annotations

import gzip
import os
import threading
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Iterable, Sequence

import numpy as np

__all__ = ["NetReadError", "SubNet", "Location", "open_net", "read_net", "load_net",
           "clear_cache", "cache_stats", "is_gzip", "GZIP_ERRORS"]

_GZIP_MAGIC = b"\x1f\x8b"
#: Networks kept by :func:`load_net` (least recently used dropped first).
CACHE_SIZE = 8
#: What reading a broken gzip raises (truncated: EOFError).
GZIP_ERRORS = (EOFError, gzip.BadGzipFile, zlib.error)
# The other children of <net>, dropped once read.
_OTHER_TOP = frozenset(("junction", "tlLogic", "type", "roundabout", "prohibition",
                        "crossing", "walkingArea"))


class NetReadError(ValueError):
    """A file that cannot be read as a SUMO network."""


# --------------------------------------------------------------------------- objects
@dataclass(frozen=True)
class Location:
    """The net's ``<location>``: netOffset (x, y), convBoundary and origBoundary
    (xmin, ymin, xmax, ymax) [m], projParameter (``"!"``: none)."""

    net_offset: tuple[float, float] = (0.0, 0.0)
    conv_boundary: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    orig_boundary: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    proj_parameter: str = "!"


class Node:
    """A junction, by id only (the reader does not keep junctions)."""

    __slots__ = ("_id",)

    def __init__(self, node_id: str):
        self._id = node_id

    def getID(self) -> str:  # noqa: N802 (sumolib's names)
        return self._id


class Lane:
    """A lane: id, index, width, speed, length, shape ``(k, 2)`` [m], its edge, the
    vehicle classes it is open to (SUMO's ``allow`` / ``disallow``) and the connections
    leaving it (those the reader kept)."""

    __slots__ = ("_id", "_index", "_width", "_speed", "_length", "_shape", "_edge",
                 "_outgoing", "_allow", "_disallow")

    def __init__(self, lane_id, index, width, speed, length, shape, edge,
                 allow: str | None = None, disallow: str | None = None):
        self._id, self._index, self._width = lane_id, index, width
        self._speed, self._length, self._shape, self._edge = speed, length, shape, edge
        self._outgoing: list[Connection] = []
        self._allow = None if allow is None else frozenset(allow.split())
        self._disallow = frozenset((disallow or "").split())

    def allows(self, vclass: str) -> bool:  # sumolib's Lane.allows
        """Whether vehicles of SUMO class ``vclass`` may drive on the lane: those the
        ``allow`` list names (``all``: every class), else every class but those of
        ``disallow`` (``all``: none)."""
        if self._allow is not None:
            return "all" in self._allow or vclass in self._allow
        return "all" not in self._disallow and vclass not in self._disallow

    def permissions(self) -> str:
        """The lane's ``allow`` or ``disallow`` as the network writes it (messages)."""
        if self._allow is not None:
            return f'allow="{" ".join(sorted(self._allow))}"'
        return f'disallow="{" ".join(sorted(self._disallow))}"' if self._disallow else ""

    def getID(self) -> str:  # noqa: N802
        return self._id

    def getIndex(self) -> int:  # noqa: N802
        return self._index

    def getWidth(self) -> float:  # noqa: N802
        return self._width

    def getSpeed(self) -> float:  # noqa: N802
        return self._speed

    def getLength(self) -> float:  # noqa: N802
        return self._length

    def getShape(self) -> np.ndarray:  # noqa: N802
        """The lane's shape, shape (k, 2) [m] (a read-only array)."""
        return self._shape

    def getEdge(self) -> "Edge":  # noqa: N802
        return self._edge

    def getOutgoing(self) -> list["Connection"]:  # noqa: N802
        return self._outgoing

    def __repr__(self) -> str:
        return f"Lane({self._id!r}, width={self._width:g}, points={len(self._shape)})"


class Edge:
    """An edge: id, from / to node, function (``""`` normal, ``"internal"``), lanes."""

    __slots__ = ("_id", "_from", "_to", "_function", "_lanes")

    def __init__(self, edge_id, from_id, to_id, function=""):
        self._id, self._function = edge_id, function
        self._from, self._to = Node(from_id or ""), Node(to_id or "")
        self._lanes: list[Lane] = []

    def getID(self) -> str:  # noqa: N802
        return self._id

    def getFunction(self) -> str:  # noqa: N802
        return self._function

    def isSpecial(self) -> bool:  # noqa: N802
        return self._function != ""

    def getFromNode(self) -> Node:  # noqa: N802
        return self._from

    def getToNode(self) -> Node:  # noqa: N802
        return self._to

    def getLanes(self) -> list[Lane]:  # noqa: N802
        return self._lanes

    def getLaneNumber(self) -> int:  # noqa: N802
        return len(self._lanes)

    def getLane(self, index: int) -> Lane:  # noqa: N802
        return self._lanes[index]

    def getLength(self) -> float:  # noqa: N802
        return self._lanes[0].getLength()

    def __repr__(self) -> str:
        return f"Edge({self._id!r}, lanes={len(self._lanes)})"


class Connection:
    """A connection between two lanes, held by the lane it leaves (``getOutgoing``): the
    lane and edge it leads to, its ``via`` lane and direction; ``from_lane_id`` (for
    its repr) names the lane it leaves."""

    __slots__ = ("_to_edge", "_to_lane", "_via", "_dir", "_from_lane_id")

    def __init__(self, to_edge, to_lane, via, direction, from_lane_id):
        self._to_edge, self._to_lane = to_edge, to_lane
        self._via, self._dir, self._from_lane_id = via, direction, from_lane_id

    def getTo(self) -> Edge:  # noqa: N802
        return self._to_edge

    def getToLane(self) -> Lane:  # noqa: N802
        return self._to_lane

    def getViaLaneID(self) -> str:  # noqa: N802
        return self._via

    def getDirection(self) -> str:  # noqa: N802
        return self._dir

    def __repr__(self) -> str:
        return (f"Connection({self._from_lane_id!r} -> {self._to_lane.getID()!r}"
                f"{', via ' + repr(self._via) if self._via else ''})")


class SubNet:
    """The part of a network :func:`read_net` keeps, with sumolib's Net methods."""

    def __init__(self, path: str, route_edges: Sequence[str], edges: dict[str, Edge],
                 location: Location, version: str):
        self.path = path
        self.route_edges = tuple(route_edges)
        self._edges = edges
        self.location = location
        self.version = version

    def hasEdge(self, edge_id: str) -> bool:  # noqa: N802
        return edge_id in self._edges

    def getEdge(self, edge_id: str) -> Edge:  # noqa: N802
        """The edge (KeyError if not kept: not a route edge nor an internal edge at one)."""
        return self._edges[edge_id]

    def getEdges(self, withInternal: bool = True) -> list[Edge]:  # noqa: N802, N803
        return [e for e in self._edges.values() if withInternal or not e.isSpecial()]

    def getLane(self, lane_id: str) -> Lane:  # noqa: N802
        """The lane (KeyError if its edge was not kept, IndexError for a bad index)."""
        edge_id, index = lane_id.rsplit("_", 1)
        return self._edges[edge_id].getLane(int(index))

    def getLocation(self) -> Location:  # noqa: N802
        return self.location

    def getLocationOffset(self) -> tuple[float, float]:  # noqa: N802
        return self.location.net_offset

    def getBoundary(self) -> list[float]:  # noqa: N802
        return list(self.location.conv_boundary)

    def __repr__(self) -> str:
        return f"SubNet({self.path!r}, route={list(self.route_edges)}, edges={len(self._edges)})"


# --------------------------------------------------------------------------- reading
def is_gzip(path: str | os.PathLike) -> bool:
    """Whether the file starts with gzip's magic bytes."""
    with open(path, "rb") as f:
        return f.read(2) == _GZIP_MAGIC


def open_net(path: str | os.PathLike) -> IO[bytes]:
    """The network file opened for binary reading, gunzipped when it is gzip (by its magic
    bytes, whatever its name)."""
    f = open(path, "rb")
    if f.read(2) == _GZIP_MAGIC:
        f.seek(0)
        return gzip.GzipFile(fileobj=f, mode="rb")  # type: ignore[return-value]
    f.seek(0)
    return f


def _shape(text: str | None) -> np.ndarray:
    """``"x,y[,z] x,y[,z] ..."`` as a read-only (k, 2) float array (z dropped)."""
    if not text:
        out = np.zeros((0, 2))
    else:
        out = np.array([[float(v) for v in p.split(",")[:2]] for p in text.split()],
                       dtype=float).reshape(-1, 2)
    out.setflags(write=False)
    return out


def _floats(text: str | None, n: int) -> tuple[float, ...]:
    if not text:
        return (0.0,) * n
    return tuple(float(v) for v in text.split(","))


def _junction_of(internal_edge_id: str) -> str:
    """``:J_3`` -> ``J`` (sumolib's convention)."""
    return internal_edge_id[1:internal_edge_id.rfind("_")]


def _lane(el, edge: Edge) -> Lane:
    get = el.get
    return Lane(get("id"), int(get("index")), float(get("width", 3.2)), float(get("speed")),
                float(get("length")), _shape(get("shape")), edge, get("allow"),
                get("disallow"))


def read_net(path: str | os.PathLike, route_edges: Iterable[str]) -> SubNet:
    """Read the part of a network that the road frame of ``route_edges`` needs (uncached;
    :func:`load_net` caches).

    Parameters
    ----------
    path : path-like
        SUMO ``.net.xml``, plain or gzipped.
    route_edges : iterable of str
        Edge ids. Ids not in the network are simply absent (``hasEdge`` is False).

    Returns
    -------
    SubNet

    Raises
    ------
    NetReadError
        (a ValueError) if the file is not a well-formed SUMO network.
    OSError
        If it cannot be opened.
    """
    path = os.fspath(path)
    route = tuple(route_edges)
    wanted = set(route)
    edges: dict[str, Edge] = {}
    internal: dict[str, list] = {}  # internal edge id -> raw lane elements' attributes
    conns: list[tuple] = []  # (from, fromLane, to, toLane, via, dir)
    location = Location()
    version = ""
    root = None
    try:
        with open_net(path) as f:
            for event, el in ET.iterparse(f, events=("start", "end")):
                if root is None:
                    root = el
                    if el.tag != "net":
                        raise NetReadError(f"{path}: not a SUMO network (root element "
                                           f"<{el.tag}>, expected <net>)")
                    version = el.get("version", "")
                    continue
                if event == "start":
                    continue
                tag = el.tag
                if tag == "edge":
                    eid = el.get("id")
                    function = el.get("function", "")
                    if eid in wanted and function == "":
                        edge = Edge(eid, el.get("from"), el.get("to"))
                        edge._lanes = [_lane(ln, edge) for ln in el.iter("lane")]
                        edges[eid] = edge
                    elif function == "internal":
                        internal[eid] = [dict(ln.attrib) for ln in el.iter("lane")]
                    root.clear()
                elif tag == "connection":
                    get = el.get
                    frm, to = get("from"), get("to")
                    if frm in wanted or frm[:1] == ":":  # from a lane that may be kept
                        conns.append((frm, int(get("fromLane")), to, int(get("toLane")),
                                      get("via", ""), get("dir", "")))
                    root.clear()
                elif tag == "location":
                    get = el.get
                    location = Location(_floats(get("netOffset"), 2),
                                        _floats(get("convBoundary"), 4),
                                        _floats(get("origBoundary"), 4),
                                        get("projParameter", "!"))
                    root.clear()
                elif tag in _OTHER_TOP:
                    root.clear()
    except NetReadError:
        raise
    except ET.ParseError as exc:
        raise NetReadError(f"{path}: not a readable SUMO network (XML: {exc})") from None
    except GZIP_ERRORS as exc:
        raise NetReadError(f"{path}: not a readable SUMO network (gzip: {exc or 'truncated'})"
                           ) from None
    if root is None:
        raise NetReadError(f"{path}: not a SUMO network (empty)")

    # the internal edges of the junctions at the ends of the route edges
    nodes = {e.getFromNode().getID() for e in edges.values()} \
        | {e.getToNode().getID() for e in edges.values()}
    for eid, lanes in internal.items():
        if _junction_of(eid) in nodes:
            j = _junction_of(eid)
            edge = Edge(eid, j, j, "internal")
            edge._lanes = [Lane(a["id"], int(a["index"]), float(a.get("width", 3.2)),
                                float(a["speed"]), float(a["length"]), _shape(a.get("shape")),
                                edge, a.get("allow"), a.get("disallow")) for a in lanes]
            edges[eid] = edge
    for frm, from_lane, to, to_lane, via, direction in conns:
        from_edge = edges.get(frm)
        if from_edge is None or from_lane >= from_edge.getLaneNumber():
            continue  # held by the lane it leaves, which is not kept
        to_edge = edges.get(to)
        if to_edge is None:
            if frm[:1] == ":":
                continue  # from an internal lane kept, to an edge not kept
            to_edge = Edge(to, None, None)  # a stub: the edge beyond the route's ends
        if to_lane < to_edge.getLaneNumber():
            tl = to_edge.getLane(to_lane)
        else:
            tl = Lane(f"{to}_{to_lane}", to_lane, 3.2, 0.0, 0.0, _shape(None), to_edge)
        from_edge.getLane(from_lane)._outgoing.append(
            Connection(to_edge, tl, via, direction, f"{frm}_{from_lane}"))
    return SubNet(path, route, edges, location, version)


# --------------------------------------------------------------------------- cache
_cache: dict[tuple, SubNet] = {}
_lock = threading.Lock()
_stats = {"reads": 0, "hits": 0}


def _key(path: str | os.PathLike, route: tuple[str, ...]) -> tuple:
    p = Path(path).resolve()
    st = p.stat()
    return (str(p), st.st_mtime_ns, st.st_size, route)


def load_net(path: str | os.PathLike, route_edges: Iterable[str]) -> SubNet:
    """:func:`read_net`, cached: one read per (resolved path, mtime, size, route) per
    process (the same :class:`SubNet` object is returned; do not modify it). A net
    already read for a route holding every edge of ``route_edges`` answers too (it holds
    all this route needs: a SubNet is a view of the file, not of one route)."""
    route = tuple(route_edges)
    key = _key(path, route)
    with _lock:
        hit = _cache.pop(key, None)
        if hit is None:  # a net read for a longer route holds everything of this one
            wanted = set(route)
            key = next((k for k in reversed(_cache) if k[:3] == key[:3]
                        and wanted <= set(k[3])), key)
            hit = _cache.pop(key, None)
        if hit is not None:
            _cache[key] = hit  # most recently used last
            _stats["hits"] += 1
            return hit
    net = read_net(path, route)
    with _lock:
        _stats["reads"] += 1
        _cache[key] = net
        while len(_cache) > CACHE_SIZE:
            _cache.pop(next(iter(_cache)))
    return net


def clear_cache() -> None:
    """Forget every cached network (and zero :func:`cache_stats`)."""
    with _lock:
        _cache.clear()
        _stats.update(reads=0, hits=0)


def cache_stats() -> dict[str, int]:
    """``{"reads": files read, "hits": answered from the cache, "size": networks held}``."""
    with _lock:
        return dict(_stats, size=len(_cache))
