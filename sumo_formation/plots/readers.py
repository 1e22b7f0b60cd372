"""Reading a run folder back: ``vehicles.csv``, ``triggers.csv``, ``events.csv`` and
``summary.json`` (:class:`RunData`), the CSV files a SUMO run adds (:class:`SumoData`) and
SUMO's own outputs in the paper frame (:func:`fcd_road`, through the run's
:func:`road_frame`); and which vehicles a figure draws (:func:`select_vehicles`).

No matplotlib here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pandas as pd

if TYPE_CHECKING:  # pragma: no cover
    from ..record import RunResult

#: Vehicles drawn by default; more make the per-vehicle grids illegible.
MAX_VEHICLES = 8

#: SUMO's default vehicle size, for a vType the route file does not define [m].
_DEFAULT_SIZE = (5.0, 1.8)



# -- a run ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunData:
    """The four output files of one run, as read (or as a :class:`RunResult` holds them).

    Attributes
    ----------
    vehicles, triggers, events : DataFrame
        ``vehicles.csv``, ``triggers.csv``, ``events.csv``.
    summary : dict
        ``summary.json``.
    run_dir : Path or None
        The folder it was read from (None for a run in memory); a SUMO run's other files
        (:class:`SumoData`) are read from there.
    """

    vehicles: pd.DataFrame
    triggers: pd.DataFrame
    events: pd.DataFrame
    summary: dict
    run_dir: Path | None = None

    @classmethod
    def read(cls, run_dir: str | Path) -> "RunData":
        """Read a run folder."""
        d = Path(run_dir)
        missing = [n for n in ("vehicles.csv", "triggers.csv", "events.csv", "summary.json")
                   if not (d / n).is_file()]
        if missing:
            raise FileNotFoundError(f"{d}: not a run folder (missing {', '.join(missing)})")
        return cls(pd.read_csv(d / "vehicles.csv"), pd.read_csv(d / "triggers.csv"),
                   pd.read_csv(d / "events.csv"),
                   json.loads((d / "summary.json").read_text(encoding="utf-8")), d)

    @classmethod
    def from_result(cls, result: "RunResult") -> "RunData":
        """The same tables from a run in memory, without writing it."""
        return cls(result.to_frame(), result.trigger_table(), result.events(), result.summary())

    @property
    def ids(self) -> list[str]:
        """Vehicle ids in ``vehicles.csv`` order."""
        return list(pd.unique(self.vehicles.vehicle))

    @property
    def scenario(self) -> dict:
        return self.summary["scenario"]

    @property
    def q_star(self) -> float:
        """Input saturation bound q* [m/s^2]."""
        return float(self.scenario["plant"]["saturation_mps2"])

    @property
    def footprint(self) -> tuple[float, float]:
        """Vehicle length and width [m]."""
        length, width = self.scenario["metrics"]["footprint_m"]
        return float(length), float(width)

    @property
    def is_sumo(self) -> bool:
        """A run in SUMO (its scenario has a ``[road]``; ``summary.json`` has ``sumo``)."""
        return bool(self.scenario.get("road")) and "sumo" in self.summary

    @property
    def anchor(self) -> str:
        """Where a vehicle's position sits on its footprint: ``"front"`` (the front-bumper
        centre, SUMO's reference point, in a SUMO run) or ``"centre"`` (standalone)."""
        return "front" if self.is_sumo else "centre"



def read_run(run: "str | Path | RunData") -> RunData:
    return run if isinstance(run, RunData) else RunData.read(run)



def select_vehicles(ids: Sequence[str], vehicles: Sequence[str] | None) -> list[str]:
    if vehicles is None:
        return list(ids)[:MAX_VEHICLES]
    unknown = [v for v in vehicles if v not in ids]
    if unknown:
        raise ValueError(f"unknown vehicle(s) {', '.join(map(str, unknown))}; "
                         f"the run has {', '.join(ids)}")
    return list(vehicles)



# -- a SUMO run ----------------------------------------------------------------------------

def is_sumo_run(run_dir: str | Path) -> bool:
    """Whether a run folder holds a SUMO run (it has ``flow.csv``)."""
    return (Path(run_dir) / "flow.csv").is_file()



@dataclass(frozen=True)
class SumoData:
    """The CSV files a SUMO run adds, as read.

    Attributes
    ----------
    flow, spacing, conflicts : DataFrame
        ``flow.csv``, ``spacing.csv``, ``conflicts.csv``.
    supervisor, leader : DataFrame or None
        ``supervisor.csv``, ``leader.csv`` (None in a run without the supervisor).
    collisions : DataFrame or None
        ``collisions.csv``.
    """

    flow: pd.DataFrame
    spacing: pd.DataFrame
    conflicts: pd.DataFrame
    supervisor: pd.DataFrame | None = None
    leader: pd.DataFrame | None = None
    collisions: pd.DataFrame | None = None

    @classmethod
    def read(cls, run_dir: str | Path) -> "SumoData":
        d = Path(run_dir)
        missing = [n for n in ("flow.csv", "spacing.csv", "conflicts.csv")
                   if not (d / n).is_file()]
        if missing:
            raise FileNotFoundError(f"{d}: not a SUMO run folder (missing {', '.join(missing)})")
        opt = lambda n: pd.read_csv(d / n) if (d / n).is_file() else None  # noqa: E731
        return cls(pd.read_csv(d / "flow.csv"), pd.read_csv(d / "spacing.csv"),
                   pd.read_csv(d / "conflicts.csv"), opt("supervisor.csv"), opt("leader.csv"),
                   opt("collisions.csv"))



def _network_file(road: dict) -> Path:
    """The run's network: ``scenario.road.network`` as resolved when it ran, else the
    file of that name among the bundled networks (a run folder moved elsewhere)."""
    net = Path(road["network"])
    if net.is_file():
        return net
    bundled = Path(__file__).resolve().parent.parent.parent / "networks" / net.name
    if bundled.is_file():
        return bundled
    raise FileNotFoundError(f"network {net} of the run not found")



def road_frame(summary: dict):
    """The run's :class:`~sumo_formation.sumo.road.RoadFrame` (SUMO x, y -> paper x, y), from
    ``summary.json`` ``scenario.road``."""
    from ..sumo.road import RoadFrame

    road = summary["scenario"]["road"]
    return RoadFrame.from_net(_network_file(road), road["route"], road["reference_lane"],
                              road["start_m"])



@dataclass(frozen=True)
class RoadLines:
    """A road drawn top-down in the paper frame (x = s, y = d) [m]: ``borders`` (the road's
    two outer edges, solid), ``lane_lines`` (between two lanes, dashed), ``surfaces``
    (one closed polygon per lane), each an (k, 2) array of (x, y); ``centres``: the lane
    centres, leftmost first (the y ticks). ``straight``: when every line is a line of
    constant y over the whole route, their y from the top down (then drawn as the
    paper's road is: horizontal lines across the whole view), else None."""

    borders: tuple[np.ndarray, ...]
    lane_lines: tuple[np.ndarray, ...]
    surfaces: tuple[np.ndarray, ...]
    centres: tuple[float, ...]
    straight: tuple[float, ...] | None = None

    @classmethod
    def horizontal(cls, lines: Sequence[float], centres: Sequence[float]) -> "RoadLines":
        """Straight lanes of constant y (``lines`` from the top down), over any x."""
        ys = tuple(float(v) for v in lines)
        span = np.array([-1e9, 1e9])
        line = lambda y: np.column_stack([span, [y, y]])  # noqa: E731
        return cls((line(ys[0]), line(ys[-1])), tuple(line(y) for y in ys[1:-1]),
                   tuple(np.array([[span[0], lo], [span[1], lo], [span[1], hi], [span[0], hi]])
                         for hi, lo in zip(ys[:-1], ys[1:])),
                   tuple(float(c) for c in centres), ys)

    @property
    def top(self) -> float:
        return float(max(np.max(b[:, 1]) for b in self.borders + self.lane_lines))

    @property
    def bottom(self) -> float:
        return float(min(np.min(b[:, 1]) for b in self.borders + self.lane_lines))

    @property
    def height_m(self) -> float:
        """Height of a top-down view: the road and 2 m either side [m]."""
        return self.top - self.bottom + 4.0


def paper_road() -> RoadLines:
    """The paper's fixed road: four 5 m lanes (:data:`~.style.LANE_LINES_M`)."""
    from .style import LANE_CENTRES_M, LANE_LINES_M

    return RoadLines.horizontal(LANE_LINES_M, LANE_CENTRES_M)


#: A line whose y varies less than this over the route is drawn as a line of constant y [m].
STRAIGHT_TOL_M = 1e-3


def road_lines(summary: dict | None, straighten: bool = True) -> RoadLines:
    """The run's road, top-down in the paper frame: every lane's two boundaries from its
    shape in the network (each vertex mapped with :meth:`RoadFrame.to_road`, the boundary
    half the lane's width either side of it, so on curves too), per route edge. A
    standalone run (no ``[road]``) or no summary: the paper's road (:func:`paper_road`).

    A boundary whose y stays within :data:`STRAIGHT_TOL_M` of its mean over the whole
    route is taken as straight, at that mean rounded to 0.1 mm (the bundled networks:
    their lanes are exactly the paper's, so their figures are the paper road's);
    ``straighten=False`` keeps the lines as mapped."""
    if not summary or not (summary.get("scenario") or {}).get("road"):
        return paper_road()
    from ..sumo.netread import load_net

    frame = road_frame(summary)
    net = load_net(frame.net_file, frame.route_edges)
    borders, lane_lines, surfaces = [], [], []
    for eid in frame.route_edges:
        lanes = sorted(net.getEdge(eid).getLanes(), key=lambda ln: ln.getIndex())
        bounds = []
        for ln in lanes:
            shape = np.asarray(ln.getShape(), dtype=float)
            s, d = frame.to_road(shape[:, 0], shape[:, 1])
            half = 0.5 * ln.getWidth()
            right = np.column_stack([s, d - half])
            left = np.column_stack([s, d + half])
            bounds.append((right, left))
            surfaces.append(np.concatenate([right, left[::-1]]))
        borders += [bounds[0][0], bounds[-1][1]]
        lane_lines += [left for (_, left) in bounds[:-1]]
    centres = tuple(float(c) for c in frame.lane_centres_d[::-1])
    road = RoadLines(tuple(borders), tuple(lane_lines), tuple(surfaces), centres)
    lines = road.borders + road.lane_lines
    if straighten and all(np.ptp(b[:, 1]) < 2 * STRAIGHT_TOL_M for b in lines):
        levels = sorted({round(float(np.mean(b[:, 1])), 4) for b in lines}, reverse=True)
        covered = all(
            np.min([b[0, 0] for b in lines if abs(round(float(np.mean(b[:, 1])), 4) - y) < 1e-9])
            <= frame.s_min + STRAIGHT_TOL_M
            and np.max([b[-1, 0] for b in lines
                        if abs(round(float(np.mean(b[:, 1])), 4) - y) < 1e-9])
            >= frame.s_max - STRAIGHT_TOL_M for y in levels)
        if covered and len(levels) == frame.n_lanes + 1:
            return RoadLines.horizontal(levels, centres)
    return road


def vtype_sizes(routes_file: str | Path) -> dict[str, tuple[float, float]]:
    """Length and width of every vType of a SUMO route file [m] (SUMO's defaults, 5 m and
    1.8 m, where an attribute is missing)."""
    import xml.etree.ElementTree as ET

    out = {}
    p = Path(routes_file)
    if p.is_file():
        for el in ET.parse(p).getroot().iter("vType"):
            out[el.get("id")] = (float(el.get("length", _DEFAULT_SIZE[0])),
                                 float(el.get("width", _DEFAULT_SIZE[1])))
    return out



def fcd_road(run_dir: str | Path, summary: dict | None = None,
             ids: Sequence[str] | None = None) -> pd.DataFrame:
    """``sumo/fcd.xml`` of a SUMO run, every vehicle at every SUMO step, in the paper frame.

    Columns: ``time_s`` (fcd time minus ``summary.json`` ``sumo.sumo_start_s``, rounded to
    1 us: the paper's t, negative in the warm-up), ``sumo_time_s``, ``vehicle``, ``type``,
    ``x_m``, ``y_m`` (the front-bumper centre in road coordinates: route position minus
    ``road.start_m`` and lateral offset from the reference lane, through the run's
    RoadFrame), ``speed_mps``, ``lane`` (SUMO index of the lane containing ``y_m``),
    ``length_m``, ``width_m`` (of its vType in ``sumo/routes.rou.xml``; the formation's
    ``metrics.footprint_m``) and ``formation`` (a vehicle of ``ids``; default: of SUMO
    type ``formation``). Parsed once (about 0.3 s for the 12 MB of the default run).
    """
    from ..sumo.detectors import read_fcd

    d = Path(run_dir)
    if summary is None:
        summary = json.loads((d / "summary.json").read_text(encoding="utf-8"))
    frame = road_frame(summary)
    fcd = read_fcd(d / "sumo" / "fcd.xml")
    x, y = frame.to_road(fcd.x_m.to_numpy(), fcd.y_m.to_numpy())
    t0 = float(summary["sumo"]["sumo_start_s"])
    formation = (fcd.id.isin(list(ids)) if ids is not None
                 else fcd.type == "formation").to_numpy()
    sizes = vtype_sizes(d / "sumo" / "routes.rou.xml")
    length = np.array(fcd.type.map(lambda k: sizes.get(k, _DEFAULT_SIZE)[0]), dtype=float)
    width = np.array(fcd.type.map(lambda k: sizes.get(k, _DEFAULT_SIZE)[1]), dtype=float)
    fp = summary["scenario"]["metrics"]["footprint_m"]
    length[formation], width[formation] = float(fp[0]), float(fp[1])
    return pd.DataFrame({
        "time_s": (fcd.time_s - t0).round(6).to_numpy(), "sumo_time_s": fcd.time_s.to_numpy(),
        "vehicle": fcd.id.to_numpy(), "type": fcd.type.to_numpy(), "x_m": x, "y_m": y,
        "speed_mps": fcd.speed_mps.to_numpy(), "lane": frame.lane_index_at(y),
        "length_m": length, "width_m": width, "formation": formation})

