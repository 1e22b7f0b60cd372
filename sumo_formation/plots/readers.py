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

