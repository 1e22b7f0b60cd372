#!/usr/bin/env python3
"""Rebuild the SUMO road networks of ``sumo_formation`` from their plain-XML sources.

Usage (works from any working directory)::

    python networks/build.py                      # rebuild every *.net.xml in networks/
    python networks/build.py straight             # rebuild one network
    python networks/build.py motorway             # the motorway with the on-ramp
    python networks/build.py --out-dir /tmp/nets  # write the nets somewhere else
    python networks/build.py --regenerate-sources # rewrite *.nod.xml/*.edg.xml from the
                                                  # section tables below, then build

``straight`` and ``curved`` are four lanes of 5.0 m, speed limit 33.33 m/s (120 km/h),
split into the same four consecutive edges ``e0`` .. ``e3`` joined at nodes ``n1`` ..
``n3``; ``motorway`` is three lanes of 3.75 m at 36.11 m/s (130 km/h) with an on-ramp
(80 km/h) joining a 300 m acceleration lane; see ``networks/README.md`` for ids, lane
indices and lengths.

The plain-XML node/edge sources of the four-lane roads are generated from
:data:`SECTIONS` by :func:`generate_sources` (the arcs of the curved network need
hundreds of shape points) and committed; the motorway's sources (:data:`HAND_WRITTEN`:
nodes, edges and the lane-to-lane connections of the merge) are hand-written and
committed; :func:`build` only runs netconvert on the committed sources.

netconvert is located through the ``sumo`` Python package (``eclipse-sumo`` on PyPI),
falling back to ``netconvert`` on ``PATH`` and then to ``$SUMO_HOME/bin``; no
``SUMO_HOME`` environment variable is required.

The output is deterministic: netconvert's ``<!-- generated on DATE ... -->`` header
(date, option values, output path) is replaced by a fixed comment naming the sources,
the options and the netconvert version.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

#: Directory holding the sources and the committed nets (the directory of this file).
NETWORK_DIR = Path(__file__).resolve().parent

#: Shared edge type file (4 lanes, 5.0 m, 33.33 m/s, lanes spread around the edge line).
TYPE_FILE = "highway4.typ.xml"
#: Edge type id used by every edge.
EDGE_TYPE = "highway4"

#: Nominal spacing of the shape points on the arcs [m] (edge line).
ARC_POINT_SPACING_M = 2.0
#: Radius of the arcs of the curved network, measured on the edge line (the boundary
#: between SUMO lanes 1 and 2) [m].  Lane centre radii are this -7.5/-2.5/+2.5/+7.5 m.
CURVE_RADIUS_M = 800.0

#: Section tables: per network, a list of (edge id, kind, length on the edge line [m]).
#: kind is "straight", "left" (arc turning left, radius CURVE_RADIUS_M) or "right".
SECTIONS: dict[str, list[tuple[str, str, float]]] = {
    "straight": [
        ("e0", "straight", 500.0),
        ("e1", "straight", 1000.0),
        ("e2", "straight", 1000.0),
        ("e3", "straight", 1500.0),
    ],
    "curved": [
        ("e0", "straight", 500.0),
        ("e1", "left", 1000.0),
        ("e2", "right", 1000.0),
        ("e3", "straight", 1500.0),
    ],
}

#: Networks whose sources are hand-written plain XML (not generated): per network its
#: source files, in the order netconvert reads them.
HAND_WRITTEN: dict[str, tuple[str, ...]] = {
    "motorway": ("motorway.nod.xml", "motorway.edg.xml", "motorway.con.xml"),
}

#: Networks whose node/edge sources :func:`generate_sources` writes.
GENERATED: tuple[str, ...] = tuple(SECTIONS)
#: Names of the networks that :func:`build_all` builds.
NETWORKS: tuple[str, ...] = GENERATED + tuple(HAND_WRITTEN)

#: netconvert's option per kind of source file.
_SOURCE_OPTION = {".nod.xml": "--node-files", ".edg.xml": "--edge-files",
                  ".typ.xml": "--type-files", ".con.xml": "--connection-files"}

#: netconvert options (besides the input/output files).  Why each one:
#:
#: * ``--offset.disable-normalization``: keep the coordinates of the sources (the road
#:   starts at x = 0, y = 0) instead of shifting the net to a zero lower-left corner.
#: * ``--no-internal-links``: the nodes between edges are plain continuations with
#:   zero area, so internal lanes would be degenerate (0 m of geometry but a nominal
#:   length of 0.1 m each).  They add nothing, make SUMO's lane positions/odometer run
#:   0.1 m per junction ahead of the geometry, and zero-shape internal lanes are a
#:   known corner case of ``moveToXY`` (eclipse-sumo/sumo#7459).  Without them the lane
#:   of edge k ends where the same lane of edge k+1 starts.
#: * ``--no-turnarounds``: no U-turn connections (there are no reverse edges anyway).
#: * ``--precision 6``: write coordinates with 1 um resolution; the default (0.01 m)
#:   would add ~5 mrad of heading noise to the 2 m segments of the arcs.
NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization", "true",
    "--no-internal-links", "true",
    "--no-turnarounds", "true",
    "--precision", "6",
)

#: netconvert options of the motorway.  Unlike the four-lane roads it keeps netconvert's
#: internal (junction) lanes: its junctions are not zero-area continuations (m1: 3 m where
#: the ramp's lane becomes the acceleration lane, m2: 8 m where the acceleration lane
#: ends into the right lane with an S-curve), and without internal lanes SUMO would set
#: every lane's length to the node-to-node distance (1500/300/2200 m) while its geometry
#: is 1.5-4 m shorter at each end, i.e. the gaps would be driven in no time at all.
#: The internal lanes carry the junction logic of the merge at m2 (the acceleration
#: lane's link yields to the right lane's).
MOTORWAY_NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization", "true",
    "--no-turnarounds", "true",
    "--precision", "6",
)

#: netconvert options per network; :data:`NETCONVERT_OPTIONS` for those not listed.
NETWORK_OPTIONS: dict[str, tuple[str, ...]] = {"motorway": MOTORWAY_NETCONVERT_OPTIONS}


def network_options(name: str) -> tuple[str, ...]:
    """The netconvert options :func:`build` uses for ``name`` by default."""
    return NETWORK_OPTIONS.get(name, NETCONVERT_OPTIONS)


_HEADER_RE = re.compile(r"<!-- generated on .*?-->", re.DOTALL)
_VERSION_RE = re.compile(r"by Eclipse SUMO netconvert (\S+)")


# --------------------------------------------------------------------------- sources


def _fmt(value: float) -> str:
    """Format a coordinate [m] with 6 decimals, without trailing zeros."""
    text = f"{value:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _arc_points(x0: float, y0: float, h0: float, radius: float, length: float,
                sign: float, spacing: float) -> tuple[list[tuple[float, float]], float]:
    """Shape points of a circular arc as its circumscribed tangent polygon.

    The polygon's segments are tangent to the circle at their midpoints; the first and
    the last (half-length) segments are tangent at the arc's end points, so the edge
    joins the neighbouring edges without a kink and netconvert builds zero-size
    junctions.  The curvature of the polygon in the discrete Frenet sense used by
    :class:`sumo_formation.sumo.road.RoadFrame` is exactly ``1/radius``.

    Parameters
    ----------
    x0, y0 : float
        Start point [m].
    h0 : float
        Heading at the start, counter-clockwise from east [rad].
    radius : float
        Arc radius [m].
    length : float
        Arc length [m].
    sign : float
        +1 for a left turn, -1 for a right turn.
    spacing : float
        Nominal segment length [m].

    Returns
    -------
    points : list of (float, float)
        Polygon vertices including both end points [m].
    h1 : float
        Heading at the end [rad].
    """
    n = max(1, math.ceil(length / spacing))
    delta = length / radius / n
    cx = x0 - sign * radius * math.sin(h0)
    cy = y0 + sign * radius * math.cos(h0)
    outer = radius / math.cos(delta / 2.0)
    points = [(x0, y0)]
    for k in range(n):
        a = h0 + sign * (k + 0.5) * delta
        points.append((cx + sign * outer * math.sin(a), cy - sign * outer * math.cos(a)))
    h1 = h0 + sign * n * delta
    points.append((cx + sign * radius * math.sin(h1), cy - sign * radius * math.cos(h1)))
    return points, h1


def generate_sources(name: str) -> dict[str, str]:
    """Plain-XML node and edge files of a network, generated from :data:`SECTIONS`.

    Parameters
    ----------
    name : str
        Network name, a key of :data:`SECTIONS`.

    Returns
    -------
    dict
        ``{"<name>.nod.xml": text, "<name>.edg.xml": text}``.
    """
    sections = SECTIONS[name]
    x, y, h = 0.0, 0.0, 0.0
    nodes = [(x, y)]
    edges = []  # (edge id, shape or None)
    for edge_id, kind, length in sections:
        if kind == "straight":
            x, y = x + length * math.cos(h), y + length * math.sin(h)
            shape = None
        elif kind in ("left", "right"):
            sign = 1.0 if kind == "left" else -1.0
            shape, h = _arc_points(x, y, h, CURVE_RADIUS_M, length, sign,
                                   ARC_POINT_SPACING_M)
            x, y = shape[-1]
        else:
            raise ValueError(f"unknown section kind {kind!r}")
        nodes.append((x, y))
        edges.append((edge_id, shape))

    # (no "--" inside XML comments)
    note = (f"<!-- generated from SECTIONS[{name!r}] of networks/build.py; do not edit by "
            "hand: change the table and rerun build.py with its regenerate-sources "
            "option -->\n")
    nod = [note, "<nodes>\n"]
    for i, (nx, ny) in enumerate(nodes):
        nod.append(f'    <node id="n{i}" x="{_fmt(nx)}" y="{_fmt(ny)}" type="priority"/>\n')
    nod.append("</nodes>\n")
    edg = [note, "<edges>\n"]
    for i, (edge_id, shape) in enumerate(edges):
        attrs = f'id="{edge_id}" from="n{i}" to="n{i + 1}" type="{EDGE_TYPE}"'
        if shape is not None:
            pts = " ".join(f"{_fmt(px)},{_fmt(py)}" for px, py in shape)
            attrs += f' shape="{pts}"'
        edg.append(f"    <edge {attrs}/>\n")
    edg.append("</edges>\n")
    return {f"{name}.nod.xml": "".join(nod), f"{name}.edg.xml": "".join(edg)}


def write_sources(name: str, src_dir: str | os.PathLike | None = None) -> list[Path]:
    """Write the generated node/edge files of a network into ``src_dir``.

    Parameters
    ----------
    name : str
        Network name.
    src_dir : path-like, optional
        Target directory; default :data:`NETWORK_DIR`.

    Returns
    -------
    list of Path
        The files written.
    """
    src = Path(src_dir) if src_dir is not None else NETWORK_DIR
    written = []
    for fname, text in generate_sources(name).items():
        path = src / fname
        path.write_text(text, encoding="utf-8", newline="\n")
        written.append(path)
    return written


def source_files(name: str) -> list[str]:
    """File names (relative to the source directory) netconvert reads for ``name``."""
    if name in HAND_WRITTEN:
        return list(HAND_WRITTEN[name])
    return [f"{name}.nod.xml", f"{name}.edg.xml", TYPE_FILE]


# --------------------------------------------------------------------------- netconvert


def find_netconvert() -> str:
    """Path of the netconvert executable.

    Looked up in the ``sumo`` Python package (``sumo.SUMO_HOME/bin``), then on
    ``PATH``, then in ``$SUMO_HOME/bin``.

    Raises
    ------
    FileNotFoundError
        If none is found.
    """
    exe = "netconvert.exe" if os.name == "nt" else "netconvert"
    candidates = []
    try:
        import sumo  # the eclipse-sumo wheel

        candidates.append(os.path.join(sumo.SUMO_HOME, "bin", exe))
    except (ImportError, AttributeError):
        pass
    which = shutil.which("netconvert")
    if which:
        candidates.append(which)
    if os.environ.get("SUMO_HOME"):
        candidates.append(os.path.join(os.environ["SUMO_HOME"], "bin", exe))
    for cand in candidates:
        if os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    raise FileNotFoundError(
        "netconvert not found: install eclipse-sumo (pip install eclipse-sumo) "
        "or put netconvert on PATH")


def netconvert_version(netconvert: str | None = None) -> str:
    """Version string of netconvert, e.g. ``"1.28.0"``."""
    exe = netconvert or find_netconvert()
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True)
    match = re.search(r"netconvert\s+(?:Version\s+)?v?(\S+)", out.stdout)
    return match.group(1) if match else "unknown"


def _header(name: str, version: str, options: Sequence[str]) -> str:
    return ("<!-- generated by networks/build.py with Eclipse SUMO netconvert "
            f"{version}\n     sources: {' '.join(source_files(name))}\n"
            f"     options: {_options_text(options)} -->")


def _options_text(options: Sequence[str]) -> str:
    """Options as ``name=value`` pairs (an XML comment must not contain "--")."""
    opts = list(options)
    if len(opts) % 2:
        raise ValueError(f"options must be (name, value) pairs: {opts}")
    return " ".join(f"{k.lstrip('-')}={v}" for k, v in zip(opts[::2], opts[1::2]))


def strip_header(text: str) -> str:
    """``text`` of a net file without its first ``<!-- generated ... -->`` comment."""
    return re.sub(r"<!-- generated .*?-->", "", text, count=1, flags=re.DOTALL)


def header_version(text: str) -> str | None:
    """netconvert version recorded in the header comment of a net file's text."""
    match = re.search(r"<!-- generated .*?netconvert (\S+)", text, flags=re.DOTALL)
    return match.group(1) if match else None


def build(name: str, out_dir: str | os.PathLike | None = None, *,
          src_dir: str | os.PathLike | None = None,
          options: Sequence[str] | None = None) -> Path:
    """Run netconvert on the committed plain-XML sources of one network.

    Parameters
    ----------
    name : str
        Network name (one of :data:`NETWORKS`).
    out_dir : path-like, optional
        Where ``<name>.net.xml`` is written; default :data:`NETWORK_DIR`.
    src_dir : path-like, optional
        Where the sources are read; default :data:`NETWORK_DIR`.
    options : sequence of str, optional
        netconvert options as (name, value) pairs, replacing the network's default
        (:func:`network_options`; tests use this to build variants, e.g. with internal links).  netconvert
        rejects an option given twice.

    Returns
    -------
    Path
        The written net file.
    """
    if name not in NETWORKS:
        raise ValueError(f"unknown network {name!r}; known: {', '.join(NETWORKS)}")
    src = Path(src_dir).resolve() if src_dir is not None else NETWORK_DIR
    out = Path(out_dir).resolve() if out_dir is not None else NETWORK_DIR
    out.mkdir(parents=True, exist_ok=True)
    for fname in source_files(name):
        if not (src / fname).is_file():
            raise FileNotFoundError(src / fname)
    options = tuple(network_options(name) if options is None else options)
    _options_text(options)  # fail early unless (name, value) pairs
    exe = find_netconvert()
    with tempfile.TemporaryDirectory(prefix="sumo_formation_net_") as tmp:
        tmp_out = Path(tmp) / f"{name}.net.xml"
        cmd = [exe]
        for fname in source_files(name):
            kind = next(k for k in _SOURCE_OPTION if fname.endswith(k))
            cmd += [_SOURCE_OPTION[kind], fname]
        cmd += ["--output-file", str(tmp_out), *options]
        proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True)
        if proc.returncode != 0 or not tmp_out.is_file():
            raise RuntimeError(f"netconvert failed for {name!r} (exit {proc.returncode}):\n"
                               f"{proc.stdout}\n{proc.stderr}")
        text = tmp_out.read_text(encoding="utf-8")
    version_match = _VERSION_RE.search(text)
    version = version_match.group(1) if version_match else "unknown"
    text, count = _HEADER_RE.subn(lambda _m: _header(name, version, options), text, count=1)
    if count != 1:
        raise RuntimeError("netconvert output has no '<!-- generated on' header")
    target = out / f"{name}.net.xml"
    target.write_text(text, encoding="utf-8", newline="\n")
    return target


def build_all(out_dir: str | os.PathLike | None = None, *,
              src_dir: str | os.PathLike | None = None,
              names: Iterable[str] = NETWORKS) -> list[Path]:
    """Build every network (see :func:`build`); returns the written net files."""
    return [build(name, out_dir, src_dir=src_dir) for name in names]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"networks to build (default: all of {', '.join(NETWORKS)})")
    parser.add_argument("--out-dir", default=None,
                        help="directory for the .net.xml files (default: networks/)")
    parser.add_argument("--regenerate-sources", action="store_true",
                        help="rewrite <name>.nod.xml/<name>.edg.xml in networks/ from "
                             "the section tables in this script before building (the "
                             "generated networks only; the motorway's are hand-written)")
    args = parser.parse_args(argv)
    names = args.names or list(NETWORKS)
    unknown = [n for n in names if n not in NETWORKS]
    if unknown:
        parser.error(f"unknown network(s) {', '.join(unknown)}; known: {', '.join(NETWORKS)}")
    for name in names:
        if args.regenerate_sources and name in SECTIONS:
            for path in write_sources(name):
                print(f"wrote {path}")
        path = build(name, args.out_dir)
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
