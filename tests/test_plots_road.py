"""The top-down figures draw the run's lanes from its network (plots.road_lines)."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from sumo_formation import plots  # noqa: E402
from conftest import cli_run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper-standalone.toml"
ROUTE = ["e0", "e1", "e2", "e3"]


def _build_module():
    spec = importlib.util.spec_from_file_location("nets_build", ROOT / "networks" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def nets_32(tmp_path_factory) -> dict[str, Path]:
    """networks/straight and curved rebuilt with four 3.2 m lanes (plain XML sources)."""
    nb = _build_module()
    d = tmp_path_factory.mktemp("nets32")
    for name in ("straight", "curved"):
        for f in nb.source_files(name):
            shutil.copy(ROOT / "networks" / f, d / f)
    typ = d / nb.TYPE_FILE
    typ.write_text(typ.read_text().replace('width="5.0"', 'width="3.2"'))
    return {name: nb.build(name, d, src_dir=d) for name in ("straight", "curved")}


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> plots.RunData:
    return plots.RunData.read(cli_run(tmp_path_factory, "run", PAPER, "simulation.duration_s=2.0"))


def _as_sumo_run(run: plots.RunData, net: Path, ref: int = 2) -> plots.RunData:
    """The run's tables with a summary that says it ran on ``net`` (a SUMO run's)."""
    summary = json.loads(json.dumps(run.summary))
    summary["scenario"]["road"] = {"network": str(net), "route": ROUTE,
                                   "reference_lane": ref, "start_m": 500.0}
    summary["sumo"] = {"sumo_start_s": 0.0}
    return plots.RunData(run.vehicles, run.triggers, run.events, summary)


def _drawn_lines(ax) -> tuple[set[float], set[float]]:
    """y of the solid road edges (lw 1.5) and of the dashed lane lines (lw 1.2)."""
    from matplotlib.collections import LineCollection

    solid, dashed = set(), set()
    for c in ax.collections:
        if isinstance(c, LineCollection):
            ys = {round(float(y), 9) for seg in c.get_segments() for y in seg[:, 1]}
            (solid if c.get_linewidth()[0] == 1.5 else dashed).update(ys)
    return solid, dashed


def test_standalone_keeps_the_paper_road(run):
    road = plots.road_lines(run.summary)
    assert road.straight == plots.LANE_LINES_M
    assert road.centres == plots.LANE_CENTRES_M
    fig = plots.figures(run)["snapshots"]
    ax = fig.axes[0]
    assert _drawn_lines(ax) == ({7.5, -12.5}, {2.5, -2.5, -7.5})
    assert tuple(ax.get_yticks()) == plots.LANE_CENTRES_M


@pytest.mark.parametrize("name", ["straight", "curved"])
def test_bundled_networks_are_the_paper_road(run, name):
    road = plots.road_lines(_as_sumo_run(run, ROOT / "networks" / f"{name}.net.xml").summary)
    assert road.straight == plots.LANE_LINES_M and road.centres == plots.LANE_CENTRES_M


@pytest.mark.parametrize("name", ["straight", "curved"])
def test_lanes_of_3_2_m(run, nets_32, name):
    d = _as_sumo_run(run, nets_32[name])
    road = plots.road_lines(d.summary)
    assert road.straight == (4.8, 1.6, -1.6, -4.8, -8.0)  # reference lane 2 at y = 0
    assert np.allclose(road.centres, (3.2, 0.0, -3.2, -6.4))
    # every lane's two boundaries, from its shape through RoadFrame.to_road, on the curves
    mapped = plots.road_lines(d.summary, straighten=False)
    assert mapped.straight is None and len(mapped.surfaces) == 4 * len(ROUTE)
    for poly in mapped.surfaces:
        n = len(poly) // 2
        np.testing.assert_allclose(poly[n:][::-1, 1] - poly[:n, 1], 3.2, atol=1e-12)
        assert min(abs(np.mean(poly[:, 1]) - c) for c in road.centres) < 1e-4
    for line in mapped.borders + mapped.lane_lines:  # constant y within 0.1 mm
        assert np.ptp(line[:, 1]) < 1e-4
        assert min(abs(line[0, 1] - y) for y in road.straight) < 1e-4
    figs = plots.figures(d)
    for ax in [a for a in figs["snapshots"].axes if a.get_visible()]:
        assert _drawn_lines(ax) == ({4.8, -8.0}, {1.6, -1.6, -4.8})
        assert np.allclose(ax.get_yticks(), road.centres)
        assert ax.get_ylim() == pytest.approx((-10.0, 6.8))
    assert np.allclose(figs["tracking"].axes[1].get_yticks(), road.centres)
    # the reference lane elsewhere: the lines move with it
    road3 = plots.road_lines(_as_sumo_run(run, nets_32[name], ref=3).summary)
    assert road3.straight == (1.6, -1.6, -4.8, -8.0, -11.2)


def test_a_road_that_is_not_straight_is_drawn_as_it_lies():
    """Lines whose y varies along x: polygons and polylines, dashes on the lines."""
    from sumo_formation.plots.style import new_figure
    from sumo_formation.plots.topdown import RoadView

    x = np.linspace(-100.0, 300.0, 81)
    wobble = 0.5 * np.sin(x / 40.0)
    lines = [np.column_stack([x, y0 + wobble]) for y0 in (3.2, 0.0, -3.2)]
    road = plots.RoadLines((lines[0], lines[2]), (lines[1],),
                           (np.concatenate([lines[1], lines[0][::-1]]),
                            np.concatenate([lines[2], lines[1][::-1]])), (1.6, -1.6))
    assert road.straight is None and road.top == pytest.approx(3.7, abs=1e-3)
    ax = new_figure(6, 2).subplots()
    RoadView(ax, ["AV1"], (0.0, 100.0), 50.0, (5.0, 1.8), (5.0, 1.8), road=road)
    from matplotlib.collections import LineCollection

    dashes = [c for c in ax.collections if isinstance(c, LineCollection)
              and c.get_linewidth()[0] == 1.2][0].get_segments()
    assert len(dashes) > 10
    for seg in dashes:  # each dash follows the middle line
        np.testing.assert_allclose(seg[:, 1], np.interp(seg[:, 0], x, wobble), atol=1e-12)
    assert tuple(ax.get_yticks()) == (1.6, -1.6) or np.allclose(ax.get_yticks(), (-1.6, 1.6))
