"""Reading a run folder back: ``vehicles.csv``, ``triggers.csv``, ``events.csv`` and
``summary.json`` (:class:`RunData`), the CSV files a SUMO run adds (:class:`SumoData`) and
SUMO's own outputs in the paper frame (:func:`fcd_road`, through the run's
:func:`road_frame`); and which vehicles a figure draws (:func:`select_vehicles`).

Every file is checked as it is read, before anything is drawn: a damaged run folder
(an empty, truncated or non-CSV table, a column missing, a value that is not a number, a
summary.json that is not a JSON object or lacks a key the figures need, a truncated
SUMO output) raises :class:`RunFolderError`, one line naming the file and what is wrong.
A run that ended early (summary.json ``status`` ``failed`` or ``interrupted``) may have
been cut while its files were streamed: there the cut last line of a table, an
incomplete last sample of ``vehicles.csv`` and the unfinished last time step of
``sumo/fcd.xml`` are dropped and said (:attr:`RunData.notes`, :attr:`SumoData.notes`);
in a finished run the same damage is refused.

No matplotlib here.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pandas as pd

from ..errors import FormationError

if TYPE_CHECKING:  # pragma: no cover
    from ..record import RunResult

#: Vehicles drawn by default; more make the per-vehicle grids illegible.
MAX_VEHICLES = 8

#: SUMO's default vehicle size, for a vType the route file does not define [m].
_DEFAULT_SIZE = (5.0, 1.8)



# -- checking what is read -----------------------------------------------------------------

class RunFolderError(FormationError):
    """A run folder (or a file in it) that cannot be plotted; ``str()`` is one line,
    ``<file>: <problem>`` or ``<file>: <key>: <problem>`` (a key of summary.json).
    The CLI prints it as ``sumo-formation: error: ...`` with exit code 2."""

    def __init__(self, file: str | Path, problem: str, key: str | None = None):
        self.file, self.key, self.problem = str(file), key, problem
        super().__init__(f"{self.file}: {key}: {problem}" if key else f"{self.file}: {problem}")


class NotARunFolder(RunFolderError, FileNotFoundError):
    """The folder is not a run folder (no such folder, or one of the four files missing);
    also a :class:`FileNotFoundError`, so that ``except FileNotFoundError`` catches a
    missing run folder as it catches a missing file."""


#: summary.json ``status`` of a run that ended early: its streamed files may be cut.
ENDED_EARLY = ("failed", "interrupted")

#: The columns the figures read, per file (a file may have more).
VEHICLES_COLUMNS = ("time_s", "vehicle", "x_m", "y_m", "vx_mps", "vy_mps", "ref_x_m",
                    "ref_y_m", "err_x_m", "err_y_m", "w_x_mps2", "w_y_mps2", "a_x_mps2",
                    "a_y_mps2")
TRIGGERS_COLUMNS = ("vehicle", "axis", "samples", "triggers", "rate_pct", "rate_10ms_pct")
EVENTS_COLUMNS = ("time_s", "vehicle", "axis")
SUMO_COLUMNS = {
    "flow.csv": ("station", "station_m", "lane", "begin_s", "end_s", "flow_vph", "speed_mps",
                 "occupancy_pct"),
    "spacing.csv": ("time_s", "vehicle", "relation", "other", "ttc_s"),
    "conflicts.csv": ("ego", "foe", "min_ttc_s", "min_ttc_time_s"),
    "supervisor.csv": ("time_s", "vehicle", "kind", "duration_s"),
    "leader.csv": ("time_s", "nominal_vx_mps", "governed_vx_mps", "lag_m"),
    "collisions.csv": ("time_s", "collider", "victim"),
}
#: Columns that hold text (every other column read is numeric).
_TEXT_COLUMNS = {"vehicle", "axis", "relation", "other", "ego", "foe", "kind", "collider",
                 "victim"}


def ended_early(summary: dict | None) -> str | None:
    """``"the run failed (<reason>)"`` (or ``interrupted``) for a run that ended early,
    from summary.json ``status`` and ``reason`` (else ``message``); None otherwise."""
    status = (summary or {}).get("status")
    if status not in ENDED_EARLY:
        return None
    why = summary.get("reason") or summary.get("message")
    return f"the run {status}" + (f" ({why})" if isinstance(why, str) and why else "")


def read_table(path: str | Path, columns: Sequence[str], *, rows: bool = True,
               required: Sequence[str] = (), early: str | None = None,
               notes: list[str] | None = None) -> pd.DataFrame:
    """Read a CSV table the package wrote, checking what the figures need of it.

    ``columns`` must be in the header (numeric unless a text column), every row must have
    as many fields as the header, ``required`` columns must not be empty, and with
    ``rows`` there must be at least one row. A last line without its line end is cut: in
    a run that ended early (``early``, :func:`ended_early`) it is dropped and said in
    ``notes``, otherwise refused. Raises :class:`RunFolderError`."""
    p = Path(path)
    if not p.is_file():
        raise RunFolderError(p, "missing" + (f": {early}" if early else ""))
    raw = p.read_bytes()
    if not raw:
        raise RunFolderError(p, "empty (0 bytes)" + (f": {early}" if early else ""))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RunFolderError(p, f"not UTF-8 text (byte {exc.start})") from None
    if "\0" in text:
        raise RunFolderError(p, "not a CSV table (holds NUL bytes)")
    if not text.endswith("\n"):
        last = text.count("\n") + 1
        if last == 1 or not early:
            raise RunFolderError(p, f"line {last}: cut short (no line end): the file is "
                                    "truncated" + (f"; {early}" if early else ""))
        text = text[:text.rfind("\n") + 1]
        if notes is not None:
            notes.append(f"{p}: line {last} is cut short ({early}): dropped")
    reader = csv.reader(io.StringIO(text, newline=""))
    n_rows = 0
    try:
        header = next(reader, [])
        missing = [c for c in columns if c not in header]
        if missing:
            raise RunFolderError(p, f"missing column{'s' if len(missing) > 1 else ''} "
                                    f"{', '.join(missing)}")
        for row in reader:  # one row at a time: a big file is not held twice as lists
            n_rows += 1
            if len(row) != len(header):
                raise RunFolderError(p, f"line {reader.line_num}: {len(row)} fields, the "
                                        f"header has {len(header)}")
    except csv.Error as exc:
        raise RunFolderError(p, f"line {reader.line_num}: not a CSV table ({exc})") from None
    if rows and n_rows == 0:
        raise RunFolderError(p, "no rows (only the header)" + (f": {early}" if early else ""))
    try:
        df = pd.read_csv(io.StringIO(text))
    except (pd.errors.ParserError, ValueError) as exc:  # pragma: no cover - checked above
        raise RunFolderError(p, f"not a CSV table ({exc})") from None
    for c in columns:
        col = df[c]
        if c not in _TEXT_COLUMNS and len(col) and not pd.api.types.is_numeric_dtype(col):
            num = pd.to_numeric(col, errors="coerce")
            bad = np.flatnonzero((num.isna() & col.notna()).to_numpy())
            if bad.size:
                raise RunFolderError(p, f"line {int(bad[0]) + 2}: {c}: not a number: "
                                        f"{col.iloc[int(bad[0])]!r}")
            df[c] = num
    for c in required:
        empty = np.flatnonzero(df[c].isna().to_numpy())
        if empty.size:
            raise RunFolderError(p, f"line {int(empty[0]) + 2}: {c}: empty")
    return df


def read_summary(path: str | Path) -> dict:
    """summary.json as a dict; :class:`RunFolderError` if it is empty, not JSON (e.g.
    truncated) or not a JSON object."""
    p = Path(path)
    raw = p.read_bytes()
    if not raw.strip():
        raise RunFolderError(p, f"empty ({len(raw)} bytes)")
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RunFolderError(p, f"not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        end = raw.rstrip()[-1:]
        cut = " (truncated?)" if end not in (b"}", b"]") else ""
        raise RunFolderError(p, f"not valid JSON{cut}: {exc.msg.removesuffix(' at')} at "
                                f"line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise RunFolderError(p, "not valid JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise RunFolderError(p, f"not a JSON object (a {_json_kind(data)})")
    return data


def _json_kind(value) -> str:
    return {dict: "object", list: "list", str: "string", bool: "boolean",
            type(None): "null"}.get(type(value), "number")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def _need(data: dict, key: str, kind: str, file: Path):
    """``data`` at dotted ``key``, checked to be ``kind``: "number", "numbers" (a list of
    numbers), "pair" (two numbers), "object", "list" (non-empty), "string", "strings",
    "int"."""
    value = data
    for part in key.split("."):
        if isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        elif isinstance(value, dict) and part in value:
            value = value[part]
        else:
            raise RunFolderError(file, "missing", key)
    ok = {"number": _is_number,
          "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "numbers": lambda v: isinstance(v, list) and all(map(_is_number, v)),
          "pair": lambda v: isinstance(v, list) and len(v) == 2 and all(map(_is_number, v)),
          "object": lambda v: isinstance(v, dict),
          "list": lambda v: isinstance(v, list) and len(v) > 0,
          "items": lambda v: isinstance(v, list),
          "string": lambda v: isinstance(v, str) and v != "",
          "strings": lambda v: isinstance(v, list) and len(v) > 0
          and all(isinstance(x, str) for x in v)}[kind](value)
    if not ok:
        what = {"number": "a number", "int": "an integer", "numbers": "a list of numbers",
                "pair": "two numbers", "object": "a JSON object", "list": "a non-empty list",
                "items": "a list",
                "string": "a non-empty string", "strings": "a list of strings"}[kind]
        shown = json.dumps(value)
        raise RunFolderError(file, f"must be {what}, got "
                                   f"{shown if len(shown) <= 40 else shown[:37] + '...'}", key)
    return value


def check_summary(summary: dict, file: str | Path) -> None:
    """The keys of summary.json the figures read, with their types
    (:class:`RunFolderError` naming the first one missing or wrong)."""
    f = Path(file)
    _need(summary, "scenario", "object", f)
    _need(summary, "scenario.plant.saturation_mps2", "number", f)
    _need(summary, "scenario.metrics.footprint_m", "pair", f)
    for k, _ in enumerate(_need(summary, "scenario.leader", "list", f)):
        _need(summary, f"scenario.leader.{k}", "object", f)
        _need(summary, f"scenario.leader.{k}.t_start_s", "number", f)
        _need(summary, f"scenario.leader.{k}.x_m", "numbers", f)
        _need(summary, f"scenario.leader.{k}.y_m", "numbers", f)
    for k, _ in enumerate(_need(summary, "scenario.formation", "items", f)):
        _need(summary, f"scenario.formation.{k}.t_s", "number", f)
        if "transition_s" in summary["scenario"]["formation"][k]:
            _need(summary, f"scenario.formation.{k}.transition_s", "number", f)
    if "simulated_time_s" in summary:
        _need(summary, "simulated_time_s", "number", f)
    else:
        _need(summary, "scenario.duration_s", "number", f)
    if summary["scenario"].get("road") and "sumo" in summary:
        _need(summary, "scenario.road", "object", f)
        _need(summary, "scenario.road.network", "string", f)
        _need(summary, "scenario.road.route", "strings", f)
        _need(summary, "scenario.road.reference_lane", "int", f)
        _need(summary, "scenario.road.start_m", "number", f)
        _need(summary, "sumo.sumo_start_s", "number", f)
        _need(summary, "scenario.sumo.step_length_s", "number", f)
        _need(summary, "scenario.sumo.ssm_ttc_s", "number", f)
        _need(summary, "scenario.detectors.period_s", "number", f)
        _need(summary, "scenario.detectors.stations_m", "numbers", f)


def _check_samples(vehicles: pd.DataFrame, file: Path, summary: dict, early: str | None,
                   notes: list[str]) -> pd.DataFrame:
    """Every vehicle of ``vehicles.csv`` at every sample time, once; an incomplete last
    sample of a run that ended early is dropped (said in ``notes``), of a finished run
    refused; a finished run's record reaches summary.json ``simulated_time_s``."""
    dup = np.flatnonzero(vehicles.duplicated(["time_s", "vehicle"]).to_numpy())
    if dup.size:
        r = vehicles.iloc[int(dup[0])]
        raise RunFolderError(file, f"line {int(dup[0]) + 2}: {r.vehicle} at t = "
                                   f"{r.time_s:g} s a second time")
    n = vehicles.vehicle.nunique()
    per_time = vehicles.groupby("time_s", sort=True).size()
    short = per_time[per_time != n]
    if len(short):
        t, k = float(short.index[0]), int(short.iloc[0])
        last = t == float(per_time.index[-1]) and len(short) == 1
        if last and early:
            notes.append(f"the incomplete last sample (t = {t:g} s, {k} of the {n} "
                         "vehicles) is dropped")
            vehicles = vehicles[vehicles.time_s != t].reset_index(drop=True)
        else:
            raise RunFolderError(file, f"t = {t:g} s holds {k} of the {n} vehicles"
                                 + (": the file is cut" if last else ""))
    status = summary.get("status")
    sim = summary.get("simulated_time_s")
    sc = summary.get("scenario") or {}
    rec, dt = sc.get("record_interval_s"), sc.get("dt_s")
    dur = sc.get("duration_s")
    if len(vehicles):
        # no sample after the run's end: the record can hold no later time (a crafted one
        # would size the animation's frames from it)
        end = float(vehicles.time_s.max())
        limit = next((float(x) for x in (sim, dur) if _is_number(x)), None)
        if limit is not None and end > limit + 1e-6:
            raise RunFolderError(file, f"t = {end:g} s is after the run's end "
                                       f"({limit:g} s, summary.json): not this run's record")
        if not np.isfinite(vehicles.time_s.to_numpy()).all() or float(vehicles.time_s.min()) < 0:
            raise RunFolderError(file, "a time_s that is negative or not finite")
    if status == "finished" and _is_number(sim) and _is_number(rec) and _is_number(dt):
        # samples at multiples of record_interval_s (a multiple of dt_s): the last one is
        # at most record_interval_s - dt_s before the end of a finished run
        end = float(vehicles.time_s.max())
        if end < float(sim) - (float(rec) - 0.5 * float(dt)):
            raise RunFolderError(file, f"ends at t = {end:g} s, but the run simulated "
                                       f"{float(sim):g} s (summary.json): the file is cut")
    return vehicles.reset_index(drop=True)


def _check_triggers(triggers: pd.DataFrame, file: Path) -> None:
    """Each vehicle of triggers.csv has its rows of axis x, y and both (the table's)."""
    have = set(zip(triggers.vehicle, triggers.axis))
    for vid in pd.unique(triggers.vehicle):
        for axis in ("x", "y", "both"):
            if (vid, axis) not in have:
                raise RunFolderError(file, f"no row of vehicle {vid} axis {axis}")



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
    notes : tuple of str
        What was dropped reading a run that ended early (a cut last line, an incomplete
        last sample), one line each; empty for a complete folder.
    """

    vehicles: pd.DataFrame
    triggers: pd.DataFrame
    events: pd.DataFrame
    summary: dict
    run_dir: Path | None = None
    notes: tuple[str, ...] = ()

    @classmethod
    def read(cls, run_dir: str | Path) -> "RunData":
        """Read a run folder, checking every file as the figures need it (module doc):
        :class:`RunFolderError` (:class:`NotARunFolder` if it is not a run folder) names
        the file and what is wrong."""
        d = Path(run_dir)
        if not d.exists():
            raise NotARunFolder(d, "no such folder")
        if not d.is_dir():
            raise NotARunFolder(d, "not a folder")
        names = ("vehicles.csv", "triggers.csv", "events.csv")
        if not (d / "summary.json").is_file():
            missing = [n for n in names + ("summary.json",) if not (d / n).is_file()]
            raise NotARunFolder(d, f"not a run folder (missing {', '.join(missing)})")
        summary = read_summary(d / "summary.json")
        early = ended_early(summary)
        missing = [n for n in names if not (d / n).is_file()]
        if missing and early:
            part = d / f".{missing[0]}.part"
            raise RunFolderError(d / missing[0], "missing"
                                 + (f" (only the unfinished {part.name})" if part.is_file()
                                    else "") + f": {early}")
        if missing:
            raise NotARunFolder(d, f"not a run folder (missing {', '.join(missing)})")
        check_summary(summary, d / "summary.json")
        notes: list[str] = []
        vfile = d / "vehicles.csv"
        cut: list[str] = []
        vehicles = read_table(vfile, VEHICLES_COLUMNS, required=("time_s", "vehicle"),
                              early=early, notes=cut)
        dropped: list[str] = []
        vehicles = _check_samples(vehicles, vfile, summary, early, dropped)
        if cut or dropped:  # one line for the file
            parts = [c[len(str(vfile)) + 2:] for c in cut] + dropped
            if not cut:
                parts[0] += f" ({early})"
            notes.append(f"{vfile}: {'; '.join(parts)}; plotting up to t = "
                         f"{float(vehicles.time_s.max()):g} s")
        # rate_10ms_pct is empty in a run shorter than one 10 ms sample: not required
        triggers = read_table(d / "triggers.csv", TRIGGERS_COLUMNS,
                              required=TRIGGERS_COLUMNS[:-1], early=early, notes=notes)
        _check_triggers(triggers, d / "triggers.csv")
        events = read_table(d / "events.csv", EVENTS_COLUMNS, rows=False,
                            required=EVENTS_COLUMNS, early=early, notes=notes)
        return cls(vehicles, triggers, events, summary, d, tuple(notes))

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
    notes: tuple[str, ...] = ()

    @classmethod
    def read(cls, run_dir: str | Path, summary: dict | None = None) -> "SumoData":
        """Read and check the files (as :meth:`RunData.read` does; ``summary``: the run's
        summary.json, whose ``status`` decides whether a cut last line is dropped)."""
        d = Path(run_dir)
        early = ended_early(summary)
        missing = [n for n in ("flow.csv", "spacing.csv", "conflicts.csv")
                   if not (d / n).is_file()]
        if missing and early:
            raise RunFolderError(d / missing[0], f"missing: {early}")
        if missing:
            raise NotARunFolder(d, f"not a SUMO run folder (missing {', '.join(missing)})")
        notes: list[str] = []
        read = lambda n: read_table(d / n, SUMO_COLUMNS[n], rows=False,  # noqa: E731
                                    early=early, notes=notes)
        opt = lambda n: read(n) if (d / n).is_file() else None  # noqa: E731
        out = [read("flow.csv"), read("spacing.csv"), read("conflicts.csv"),
               opt("supervisor.csv"), opt("leader.csv"), opt("collisions.csv")]
        return cls(*out, notes=tuple(notes))



def _network_file(road: dict) -> Path:
    """The run's network: ``scenario.road.network`` as resolved when it ran, else the
    file of that name among the bundled networks (a run folder moved elsewhere)."""
    net = Path(road["network"])
    if net.is_file():
        return net
    bundled = Path(__file__).resolve().parent.parent.parent / "networks" / net.name
    if bundled.is_file():
        return bundled
    raise RunFolderError("summary.json", f"{net} not found (nor a bundled network of "
                                         "that name)", "scenario.road.network")



def road_frame(summary: dict):
    """The run's :class:`~sumo_formation.sumo.road.RoadFrame` (SUMO x, y -> paper x, y), from
    ``summary.json`` ``scenario.road``."""
    from ..sumo.netread import NetReadError
    from ..sumo.road import RoadFrame

    road = summary["scenario"]["road"]
    net = _network_file(road)
    try:
        return RoadFrame.from_net(net, road["route"], road["reference_lane"], road["start_m"])
    except NetReadError as exc:
        raise RunFolderError(net, f"the run's network cannot be read ({exc})") from None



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
    ``straighten=False`` keeps the lines as mapped. Lanes closed to the formation's
    vehicles (a sidewalk, a bike or rail lane: road.FORMATION_VCLASS) are not drawn as
    road."""
    if not summary or not (summary.get("scenario") or {}).get("road"):
        return paper_road()
    from ..sumo.netread import load_net
    from ..sumo.road import FORMATION_VCLASS

    frame = road_frame(summary)
    net = load_net(frame.net_file, frame.route_edges)
    borders, lane_lines, surfaces = [], [], []
    for eid in frame.route_edges:
        lanes = sorted((ln for ln in net.getEdge(eid).getLanes()
                        if ln.allows(FORMATION_VCLASS)), key=lambda ln: ln.getIndex())
        if not lanes:
            continue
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
    closed = {i for i, _ in frame.edge_lanes[0].closed}
    centres = tuple(float(c) for k, c in enumerate(frame.lane_centres_d) if k not in closed
                    )[::-1]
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
        open_lanes = frame.n_lanes - len(frame.edge_lanes[0].closed)
        if covered and len(levels) == open_lanes + 1:
            return RoadLines.horizontal(levels, centres)
    return road


def vtype_sizes(routes_file: str | Path) -> dict[str, tuple[float, float]]:
    """Length and width of every vType of a SUMO route file [m] (SUMO's defaults, 5 m and
    1.8 m, where an attribute is missing)."""
    import xml.etree.ElementTree as ET

    out = {}
    p = Path(routes_file)
    if p.is_file():
        try:
            for el in ET.parse(p).getroot().iter("vType"):
                out[el.get("id")] = (float(el.get("length", _DEFAULT_SIZE[0])),
                                     float(el.get("width", _DEFAULT_SIZE[1])))
        except ET.ParseError as exc:
            raise RunFolderError(p, f"not a complete XML file ({exc})") from None
        except ValueError as exc:
            raise RunFolderError(p, f"a vType's length or width is not a number ({exc})"
                                 ) from None
    return out



def _read_fcd(path: Path, early: str | None, notes: list[str] | None) -> pd.DataFrame:
    """:func:`~sumo_formation.sumo.detectors.read_fcd`, with a damaged file refused in one
    line; in a run that ended early (``early``) a file cut short (SUMO stopped while
    writing it) is read up to its last complete time step, said in ``notes``."""
    import tempfile
    import xml.etree.ElementTree as ET

    from ..sumo import SumoError
    from ..sumo.detectors import read_fcd

    if not path.is_file():
        raise RunFolderError(path, "missing" + (f": {early}" if early else ""))
    if path.stat().st_size == 0:
        raise RunFolderError(path, "empty (0 bytes)" + (f": {early}" if early else ""))
    try:
        return read_fcd(path)
    except SumoError as exc:
        cause = exc.__cause__ if isinstance(exc.__cause__, ET.ParseError) else exc
        if not early:
            raise RunFolderError(path, f"not a complete SUMO output ({cause})") from None
    except (ValueError, KeyError) as exc:
        raise RunFolderError(path, f"a vehicle's x or y is missing or not a number ({exc})"
                             ) from None
    raw = path.read_bytes()
    end = raw.rfind(b"</timestep>")
    if end < 0:
        raise RunFolderError(path, f"not a complete SUMO output and no complete time step "
                                   f"({cause}): {early}")
    with tempfile.TemporaryDirectory() as tmp:
        fixed = Path(tmp) / "fcd.xml"
        fixed.write_bytes(raw[:end + len(b"</timestep>")] + b"\n</fcd-export>\n")
        try:
            fcd = read_fcd(fixed)
        except (SumoError, ValueError, KeyError):
            raise RunFolderError(path, f"not a complete SUMO output ({cause}): {early}"
                                 ) from None
    if not len(fcd):
        raise RunFolderError(path, f"no complete time step ({cause}): {early}")
    if notes is not None:
        notes.append(f"{path}: cut short ({early}): plotting its time steps up to SUMO "
                     f"t = {float(fcd.time_s.max()):g} s")
    return fcd



def fcd_road(run_dir: str | Path, summary: dict | None = None,
             ids: Sequence[str] | None = None, notes: list[str] | None = None
             ) -> pd.DataFrame:
    """``sumo/fcd.xml`` of a SUMO run, every vehicle at every SUMO step, in the paper frame.

    Columns: ``time_s`` (fcd time minus ``summary.json`` ``sumo.sumo_start_s``, rounded to
    1 us: the paper's t, negative in the warm-up), ``sumo_time_s``, ``vehicle``, ``type``,
    ``x_m``, ``y_m`` (the front-bumper centre in road coordinates: route position minus
    ``road.start_m`` and lateral offset from the reference lane, through the run's
    RoadFrame), ``speed_mps``, ``lane`` (SUMO index of the lane containing ``y_m``),
    ``length_m``, ``width_m`` (of its vType in ``sumo/routes.rou.xml``; the formation's
    ``metrics.footprint_m``) and ``formation`` (a vehicle of ``ids``; default: of SUMO
    type ``formation``). Parsed once (about 0.3 s for the 12 MB of the default run).

    A damaged fcd.xml raises :class:`RunFolderError`; in a run that ended early, one
    cut short is read up to its last complete time step (said in ``notes``).
    """
    d = Path(run_dir)
    if summary is None:
        summary = read_summary(d / "summary.json")
    frame = road_frame(summary)
    fcd = _read_fcd(d / "sumo" / "fcd.xml", ended_early(summary), notes)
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

