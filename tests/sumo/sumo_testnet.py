"""Test network of the SUMO layer tests: a small straight 4-lane network from netconvert.

Imported by the test modules (``from sumo_testnet import ...``), deliberately not a
``conftest.py``: the project's tests import names from ``tests/conftest.py`` as module
``conftest``, which a second, non-package ``conftest.py`` here would shadow.

The network is built from plain XML, so these tests do not depend on
``networks/straight.net.xml``. It mirrors that network's layout: lanes of 5.0 m,
33.33 m/s, ``spreadType="center"`` (edge line = boundary between lanes 1 and 2, lane
centres at y = -7.5, -2.5, 2.5, 7.5 m for lane index 0..3), no internal junction lanes,
but only two edges ``e0`` (x 0..1000 m) and ``e1`` (x 1000..2000 m).
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from sumo_formation.sumo.session import sumo_binary, sumo_env

N_LANES = 4
LANE_WIDTH_M = 5.0
EDGE_LENGTH_M = 1000.0
ROUTE = ("e0", "e1")


@dataclass(frozen=True)
class StraightNet:
    """The test network: file, route and geometry."""

    path: Path
    route: tuple[str, ...] = ROUTE
    n_lanes: int = N_LANES
    lane_width_m: float = LANE_WIDTH_M
    length_m: float = EDGE_LENGTH_M * len(ROUTE)

    def lane_y(self, lane_index):
        """y of the centre of lane ``lane_index`` (0 = rightmost) [m]."""
        return (lane_index - (self.n_lanes - 1) / 2.0) * self.lane_width_m


def build_straight_net(directory: Path) -> StraightNet:
    """Run netconvert on plain-XML sources in ``directory``; returns the network."""
    d = Path(directory)
    (d / "t.nod.xml").write_text(
        "<nodes>\n"
        + "".join(f'    <node id="n{i}" x="{i * EDGE_LENGTH_M:.1f}" y="0.0" type="priority"/>\n'
                  for i in range(len(ROUTE) + 1))
        + "</nodes>\n")
    (d / "t.edg.xml").write_text(
        "<edges>\n"
        + "".join(f'    <edge id="{e}" from="n{i}" to="n{i + 1}" numLanes="{N_LANES}" '
                  f'speed="33.33" width="{LANE_WIDTH_M}" spreadType="center"/>\n'
                  for i, e in enumerate(ROUTE))
        + "</edges>\n")
    net = d / "t.net.xml"
    cmd = [str(sumo_binary("netconvert")), "--node-files", str(d / "t.nod.xml"),
           "--edge-files", str(d / "t.edg.xml"), "--output-file", str(net),
           "--offset.disable-normalization", "true", "--no-internal-links", "true",
           "--no-turnarounds", "true", "--precision", "6"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env())
    assert proc.returncode == 0, proc.stderr
    return StraightNet(path=net)


@pytest.fixture(scope="module")
def straight_net(tmp_path_factory) -> StraightNet:
    """The test network, built once per test module that imports this fixture."""
    return build_straight_net(tmp_path_factory.mktemp("net"))


def pair_in_demand(path: Path, network, route, *, reference_lane: int = 0,
                   duration_s: float = 20.0, record_interval_s: float = 1.0,
                   sumo: str = "warmup_s = 30.0", traffic: str = "enabled = false",
                   stations_m=(50.0, 600.0), lane: int = 1, cruise_mps: float = 13.0,
                   at_s: float = 1.0) -> Path:
    """A scenario file at ``path``: one formation of two cars in the demand
    (``[formations]``, column layout, 15 m apart) on ``network``'s ``route``, entering at
    ``at_s`` on ``lane``; ``sumo`` and ``traffic`` the bodies of those sections."""
    path.write_text(f"""[simulation]
dt_s = 0.01
duration_s = {duration_s}
record_interval_s = {record_interval_s}
[[vehicles]]
id = "A"
mass_kg = 2000.0
[[vehicles]]
id = "B"
mass_kg = 2000.0
[controller]
rbf_v_min = -10.0
rbf_v_max = 30.0
[road]
network = "{network}"
route = {json.dumps(list(route))}
reference_lane = {reference_lane}
start_m = 0.0
[sumo]
{sumo}
[traffic]
{traffic}
[detectors]
stations_m = {json.dumps(list(stations_m))}
[formations]
at_s = [{at_s}]
lane = {lane}
spacing_m = 15.0
cruise_mps = {cruise_mps}
capacity = 1
""")
    return path


def netconvert(folder: Path, name: str, nodes: str, edges: str, *options: str) -> Path:
    """``folder/<name>.net.xml`` built by netconvert from plain-XML ``nodes`` and ``edges``
    (the files' text), with ``--no-turnarounds`` and any further ``options``; the
    network's path (netconvert's errors fail the test)."""
    folder = Path(folder)
    (folder / f"{name}.nod.xml").write_text(nodes)
    (folder / f"{name}.edg.xml").write_text(edges)
    net = folder / f"{name}.net.xml"
    proc = subprocess.run([str(sumo_binary("netconvert")), "--node-files",
                           str(folder / f"{name}.nod.xml"), "--edge-files",
                           str(folder / f"{name}.edg.xml"), "-o", str(net),
                           "--no-turnarounds", "true", *options],
                          capture_output=True, text=True, env=sumo_env())
    assert proc.returncode == 0, proc.stderr
    return net
