"""Run a co-simulation scenario: SUMO with background traffic, the formation attached as a
step listener, and SUMO's own measurements turned into CSV files.

Sequence: write the route and detector files into ``OUT/sumo/``; start SUMO; run the
warm-up (background traffic only) for ``sumo.warmup_s``; attach the formation (the
insertion policy clears its footprints); step until the scenario ends; close SUMO, which
flushes its outputs; parse them. Every CSV's ``time_s`` counts from the formation's start
(the paper's t); ``sumo_time_s`` is SUMO's clock.
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
import os
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .. import safepoint
from ..errors import ScenarioError
from ..fileio import atomic_write
from ..scenario import Scenario, read_sumocfg, sumocfg_files
from . import detectors as det
from . import traffic as trf
from . import SumoError, SumoStepError
from . import options as sumo_args
from .result import CoSimResult, TrafficRun  # noqa: F401 - the records of run_cosim
from .session import SumoSession, stderr_to_file
from .settings import SumoOptions, _fmt

ROUTES_FILE, DETECTORS_FILE = "routes.rou.xml", "detectors.add.xml"
#: The run folder's replayable SUMO configuration (in ``OUT/sumo/``) and the prefix of
#: the outputs a replay writes (SUMO's ``--output-prefix``: the run's stay as they are).
REPLAY_FILE, REPLAY_PREFIX = "run.sumocfg", "replay."
#: SUMO options of a run that the replay repeats (besides its input files).
REPLAY_OPTIONS = ("begin", "end", "step-length", "seed", "lateral-resolution",
                  "collision.action", "collision.check-junctions", "collision.mingap-factor",
                  "time-to-teleport", "precision")

def sumo_options(sc: Scenario) -> SumoOptions:
    """SUMO settings of a scenario. With a user's ``sumo.config``: its begin, an end
    just past the run's last step (SUMO must not end the run early), and the options
    the scenario leaves to the config (``SumoConfig.deferred``) not given at all.
    ``sumo.extra_args``' input files are resolved against the scenario file's folder;
    ``SumoConfig.package_options`` (a study's) are SumoOptions fields."""
    su = sc.sumo
    extra = dict(su.package_options)
    if su.emissions:
        extra["emissions"] = True
    if not su.fcd_all:
        extra["fcd_all_vehicles"] = False
    if su.fcd_period_s:
        extra["fcd_period_s"] = su.fcd_period_s
    if su.config:
        n = steps(sc)[0] + steps(sc)[1] + 10
        extra.update(begin_s=su.begin_s, end_s=su.begin_s + n * su.step_length_s,
                     deferred=su.deferred)
    extra_args = sumo_args.resolve_inputs(su.extra_args, sumo_args.folder_of(sc.source))
    if su.config:  # the config's own outputs land in the run's sumo/ too
        extra_args = tuple(extra_args) + tuple(sumo_args.config_outputs(
            read_sumocfg(su.config), sumo_args.names(su.extra_args)))
    return SumoOptions(
        step_length_s=su.step_length_s, seed=sc.seed,
        lateral_resolution_m=su.lateral_resolution_m or None,
        collision_action=su.collision_action,
        collision_check_junctions=su.collision_check_junctions,
        time_to_teleport_s=su.time_to_teleport_s, output_precision=su.output_precision,
        ssm_ttc_s=su.ssm_ttc_s, ssm_drac_mps2=su.ssm_drac_mps2, ssm_pet_s=su.ssm_pet_s,
        extra_args=extra_args, **extra)


def steps(sc: Scenario) -> tuple[int, int]:
    """SUMO steps of a run: the warm-up's and the formation's."""
    step = sc.sumo.step_length_s
    return int(round(sc.sumo.warmup_s / step)), int(round(sc.duration_s / step)) + 1


def user_files(sc: Scenario) -> tuple[list[Path], list[Path]]:
    """The user's route and additional files: the config's first (as SUMO reads them),
    then ``sumo.route_files`` / ``sumo.additional_files``."""
    su = sc.sumo
    opts = read_sumocfg(su.config) if su.config else {}
    routes = sumocfg_files(su.config, opts.get("route-files", "")) if su.config else []
    adds = sumocfg_files(su.config, opts.get("additional-files", "")) if su.config else []
    return (routes + [Path(p) for p in su.route_files],
            adds + [Path(p) for p in su.additional_files])


def _ids(path: Path) -> set[str]:
    """Every id a SUMO input file defines (plain or gzipped, as SUMO reads both)."""
    from .netread import open_net

    with open_net(path) as f:
        return {el.get("id") for _, el in ET.iterparse(f) if el.get("id")}


#: How deep a user's input file may nest ``<include href>`` (SUMO follows them).
MAX_INCLUDE_DEPTH = 8


def _first_clash(path: Path, own: set[str], depth: int = 0) -> str | None:
    """The first id of ``own`` that ``path`` defines, streamed element by element (each
    dropped once read: memory stays flat however large the file, or what its gzip
    unpacks to), in the files its ``<include href="...">`` elements name too (relative to
    it, as SUMO resolves them); None when it defines none."""
    from .netread import open_net

    if depth > MAX_INCLUDE_DEPTH:
        raise ValueError(f"<include> nested deeper than {MAX_INCLUDE_DEPTH}")
    with open_net(path) as f:
        for _, el in ET.iterparse(f):
            vid = el.get("id")
            if vid is not None and vid in own:
                return vid
            if el.tag == "include" and el.get("href"):
                inner = _first_clash((path.parent / el.get("href")).resolve(), own, depth + 1)
                if inner is not None:
                    return inner
            el.clear()
    return None


def check_user_ids(sc: Scenario, ours: list[Path], theirs: list[Path]) -> None:
    """A user's file must not define an id of the package's own inputs (vType, route,
    detector) nor of a formation vehicle: SUMO would refuse the run, or mix the two."""
    own = set().union(*(_ids(p) for p in ours)) | {v.id for v in sc.expanded().vehicles}
    for p in theirs:
        try:
            clash = _first_clash(Path(p), own)
        except (OSError, ET.ParseError, EOFError, ValueError) as exc:
            raise ScenarioError(sc.source, _key_of(sc, p), f"{p}: cannot be read: {exc}") from None
        if clash is not None:
            raise ScenarioError(sc.source, _key_of(sc, p), f"{p}: id {clash!r} is one of the "
                                "formation's own (its vehicles, vType, route, detectors); "
                                "rename it")


def _key_of(sc: Scenario, path: Path) -> str:
    su = sc.sumo
    if str(path) in su.route_files:
        return "sumo.route_files"
    if str(path) in su.additional_files:
        return "sumo.additional_files"
    return "sumo.config"


def write_inputs(sc: Scenario, sumo_dir: Path, frame=None, *, keep: float = 1.0,
                 vtypes_more: tuple = (), formation_type=None,
                 routes_more: tuple = ()) -> tuple[Path, Path, pd.DataFrame]:
    """The route file (background flows, an on-ramp's flows, formation vType and route)
    and the detector file (E1 loops on every lane at each station, edge data) for a
    scenario. With a user's SUMO setup the background is theirs: no background vTypes
    are written (their ids could be the user's). ``frame``: the route's RoadFrame (the
    detectors' lane positions follow it, see ``detectors.write_detectors``); ``keep``:
    the share of the background demand written (the rest travels in formations,
    sumo/formations/demand.py); ``vtypes_more``: further vTypes (native formation vehicles);
    ``formation_type``: the formation vType (default ``traffic.formation_vtype()``);
    ``routes_more``: further routes ``(id, edges, flows)`` (the ramp formations')."""
    tr, road = sc.traffic, sc.road
    n_lanes = len(det.read_route_lanes(road.network, road.route[:1]))
    flows: tuple = ()
    ramp: tuple = ()
    if tr.enabled:
        # the scenario holds SUMO's word or a number as text ('25.0'): FlowSpec wants m/s
        kw = {"depart_speed": tr.depart_speed if tr.depart_speed in trf.DEPART_SPEED_KEYWORDS
              else float(tr.depart_speed)}
        # the package's traffic departs on the lanes open to cars only (not a sidewalk)
        closed = {i for i, _ in frame.edge_lanes[0].closed} if frame is not None else set()
        flows = (trf.per_lane_flows([q * keep for q in tr.lane_demand_vph], **kw)
                 if tr.lane_demand_vph
                 else trf.per_lane_flows(tr.demand_vph * keep / n_lanes, n_lanes, **kw)
                 if not closed else
                 trf.per_lane_flows([0.0 if i in closed else
                                     tr.demand_vph * keep / (n_lanes - len(closed))
                                     for i in range(n_lanes)], **kw))
        if tr.ramp_route and tr.ramp_demand_vph * keep > 0:
            ramp = (("ramp", tr.ramp_route, (trf.FlowSpec(
                tr.ramp_demand_vph * keep, depart_lane=0, id="ramp_0", **kw),)),)
        if keep < 1.0:  # the whole demand in the warm-up, the formations' share after it
            t0 = sc.sumo.warmup_s
            full = (trf.per_lane_flows(list(tr.lane_demand_vph), **kw) if tr.lane_demand_vph
                    else trf.per_lane_flows(tr.demand_vph / n_lanes, n_lanes, **kw)
                    if not closed else
                    trf.per_lane_flows([0.0 if i in closed else
                                        tr.demand_vph / (n_lanes - len(closed))
                                        for i in range(n_lanes)], **kw))
            flows = tuple(replace(f, id=f"{f.id}w", end_s=t0) for f in full) + tuple(
                replace(f, begin_s=t0) for f in flows)
            if tr.ramp_route and tr.ramp_demand_vph > 0:
                rflows = (trf.FlowSpec(tr.ramp_demand_vph, depart_lane=0, id="ramp_0w",
                                       end_s=t0, **kw),)
                if ramp:
                    rflows += tuple(replace(f, begin_s=t0) for f in ramp[0][2])
                ramp = (("ramp", tr.ramp_route, rflows),)
    vtypes = (trf.default_background_vtypes(tr.car_share, tr.car_following,
                                            tr.lane_change or None, tr.min_gap_lat_m)
              if not sc.sumo.config else ())
    end = sc.sumo.warmup_s + sc.duration_s + 10 * sc.sumo.step_length_s
    routes = trf.write_routes(sumo_dir / ROUTES_FILE, road.route, flows, vtypes, begin_s=0.0,
                              end_s=end, more_routes=ramp + tuple(routes_more),
                              vtypes_more=vtypes_more,
                              formation_type=formation_type)
    layout = det.write_detectors(sumo_dir / DETECTORS_FILE, road.network, road.route,
                                 sc.detectors.stations_m, sumo_dir, sc.detectors.period_s,
                                 frame=frame)
    return routes, sumo_dir / DETECTORS_FILE, layout


def write_replay(sc: Scenario, sess: SumoSession, path: Path) -> Path:
    """``run.sumocfg``: the run's background traffic for ``sumo -c`` / ``sumo-gui -c`` (the
    formation, driven by the controller, is not in it). The user's config's options
    first, then the run's network, route and additional files (paths relative to this
    file) and options (:data:`REPLAY_OPTIONS`, ``extra_args``; the end is the run's last
    step); outputs get the prefix :data:`REPLAY_PREFIX`, so a replay in the run folder
    writes ``replay.e1.xml`` and leaves the run's own files alone."""
    base = path.parent.resolve()

    def rel(p: str | os.PathLike) -> str:
        return Path(os.path.relpath(Path(p).resolve(), base)).as_posix()

    opts: dict[str, str] = {}
    if sc.sumo.config:  # the user's options, their file names made relative to here
        cfg = Path(sc.sumo.config)
        for key, value in read_sumocfg(cfg).items():
            if key in ("net-file", "route-files", "additional-files", "configuration-file"):
                continue
            if key.endswith(("-file", "-files", "-output", ".file", "output-file")) and value:
                value = ",".join(rel(p) for p in sumocfg_files(cfg, value))
            opts[key] = value
    args = sess.options.to_args(sess.out_dir)
    pairs = dict(zip(args[0::2], args[1::2]))
    for key in REPLAY_OPTIONS:
        if "--" + key in pairs:
            opts[key] = pairs["--" + key]
    for key, value, kind in sumo_args.resolved(sess.options.extra_args, sess.out_dir):
        opts[key] = ",".join(rel(p) for p in value.split(",")) if kind else value
    if sess.options.ssm_probability:  # a study's (SumoConfig.package_options)
        opts["device.ssm.probability"] = _fmt(sess.options.ssm_probability)
    if sess.options.tripinfo_write_undeparted:
        opts["tripinfo-output.write-undeparted"] = "true"
    n_warm, n_run = steps(sc)
    opts["end"] = _fmt(round(sess.options.begin_s + (n_warm + n_run) * sess.step_length_s, 9))
    opts["output-prefix"] = REPLAY_PREFIX + opts.get("output-prefix", "")
    root = ET.Element("configuration")
    root.text = "\n    "
    section = ET.SubElement(root, "input")
    ET.SubElement(section, "net-file", value=rel(sess.net_file))
    if sess.route_files:
        ET.SubElement(section, "route-files", value=",".join(rel(p) for p in sess.route_files))
    if sess.additional_files:
        ET.SubElement(section, "additional-files",
                      value=",".join(rel(p) for p in sess.additional_files))
    other = ET.SubElement(root, "options")
    for key, value in opts.items():
        ET.SubElement(other, key, value=value)
    ET.indent(root)
    text = ("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
            f"<!-- {sc.name}: the background traffic of this run (sumo_formation); "
            f"replay with: sumo -c {path.name} -->\n" + ET.tostring(root, encoding="unicode") + "\n")
    atomic_write(path, lambda f: f.write(text))
    return path


class StoppedInWarmup(Exception):
    """The run stopped before the formation entered (interrupted, or a SUMO step
    failed in the warm-up): SUMO is closed, its outputs so far are in ``OUT/sumo/``, and
    there is no formation record to write. ``status``, ``message``, ``sumo_time_s``
    (SUMO's clock when it stopped), ``wall_time_s``."""

    def __init__(self, status: str, message: str, sumo_time_s: float, wall_time_s: float):
        super().__init__(message)
        self.status, self.message = status, message
        self.sumo_time_s, self.wall_time_s = sumo_time_s, wall_time_s


def open_session(sc: Scenario, sumo_dir: Path, routes: Path, adds: Path, *,
                 gui: "bool | GuiOptions" = False) -> SumoSession:
    """The run's SUMO session (not started): the package's route and detector files after
    the user's own (``sumo.config``'s, ``sumo.route_files``, ``sumo.additional_files``; ids
    checked not to clash), the scenario's SUMO options; ``run.sumocfg`` written beside.
    SUMO's command line replaces a config's list options: the merged lists, theirs first."""
    their_routes, their_adds = user_files(sc)
    check_user_ids(sc, [routes, adds], their_routes + their_adds)
    session = SumoSession(sc.road.network, their_routes + [routes], their_adds + [adds],
                          sumo_options(sc), sumo_dir, gui=gui,
                          config_file=sc.sumo.config or None)
    write_replay(sc, session, sumo_dir / REPLAY_FILE)
    return session


def warmup_time_s(options: SumoOptions, beat: np.ndarray) -> float:
    """SUMO's clock after the warm-up steps the heartbeat counts (``beat[1]``) [s]."""
    return options.begin_s + beat[1] * options.step_length_s


def warm_up(sess: SumoSession, n_warm: int, beat: np.ndarray,
            progress: Callable[[float], None] | None, total: int) -> None:
    """SUMO's warm-up steps (background only): the heartbeat's phase 1 and its count,
    the progress every 50 steps as a share of ``total`` steps."""
    beat[0], beat[1] = 1, 0
    for k in range(n_warm):
        sess.step()
        beat[1] = k + 1
        if progress is not None and k % 50 == 0:
            progress(k / total)


def run_cosim(sc: Scenario, out_dir: str | Path, *, gui: "bool | GuiOptions" = False,
              progress: Callable[[float], None] | None = None,
              heartbeat: np.ndarray | None = None) -> "CoSimResult | TrafficRun":
    """Run a scenario in SUMO headless (or in sumo-gui) and collect its outputs: the one
    driver of every run in SUMO, whatever its formations' source (the runtime's
    :func:`~.formations.runtime.source_for`: one placed formation, or formations in the
    demand).

    Parameters
    ----------
    sc : Scenario
        With ``[road]``.
    out_dir : path
        SUMO's raw outputs go to ``out_dir/sumo/``.
    gui : bool or GuiOptions
        Run in sumo-gui through traci (the same code path), the view on the formation
        (:mod:`sumo_formation.sumo.gui`; ``True``: its defaults, the window left open
        at the end until it is closed).
    progress : callable, optional
        Called with the fraction done.
    heartbeat : numpy.ndarray, optional
        Two float64 slots written every SUMO step: the phase (1 warm-up, 2 formation)
        and the steps of it done (what a guarding parent process reports if this one
        dies).

    Raises
    ------
    StoppedInWarmup
        Interrupted (Ctrl-C, SIGTERM) or a SUMO step failed before the formations
        entered.
    """
    from .formations.runtime import FormationListener, source_type
    from .road import RoadFrame

    start = time.perf_counter()
    road = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                              sc.road.start_m)
    kind = source_type(sc)
    inputs = kind.prepare(sc, road)  # before SUMO starts: refused here or nowhere
    sumo_dir = Path(out_dir) / "sumo"
    sumo_dir.mkdir(parents=True, exist_ok=True)
    safepoint.check()  # a signal noted while the network was read (safepoint.py)
    routes, adds, layout = write_inputs(sc, sumo_dir, road, **inputs)
    session = open_session(sc, sumo_dir, routes, adds, gui=gui)
    options = session.options
    n_warm, n_run = steps(sc)
    total = n_warm + n_run
    # SUMO's warnings go to sumo/sumo.log and, with libsumo, what it prints (its
    # loading messages, a user configuration's verbose log) to sumo/console.log, not over
    # the terminal
    quiet = (contextlib.nullcontext() if gui else
             stderr_to_file(sumo_dir / "console.log", stdout=True))
    listener = None
    t_run = None  # when the formations' SUMO steps began
    status, message = "finished", ""
    beat = heartbeat if heartbeat is not None else np.zeros(2)
    stopped = None  # (status, message) of a stop in the warm-up
    with quiet, session as sess:
        if sess.view is not None:  # where the formation will enter
            sess.view.look_at(*(float(c) for c in road.to_xy(
                float(np.mean([v.position_m[0] for v in sc.vehicles])), 0.0)[:2]))
        try:
            warm_up(sess, n_warm, beat, progress, total)
            # a long run streams its record into out_dir as it goes (simulation.stream)
            listener = FormationListener(sc, sess.conn, road,
                                         stream_to=Path(out_dir) if sc.streams else None)
            listener.attach()
            sess.follow(listener.source.ids)  # sumo-gui's view (nothing headless)
            sess.conn.addStepListener(listener)
            t_run = time.perf_counter()
            beat[0], beat[1] = 2, 0
            for k in range(n_run):
                if not listener.active:  # the source is done
                    break
                sess.step()
                beat[1] = k + 1
                if progress is not None and k % 20 == 0:
                    progress((n_warm + k) / total)
        except KeyboardInterrupt:
            status = "interrupted"
            sess.keep_open = False  # sumo-gui closes (and writes its outputs) at once
            if listener is None:  # in the warm-up: SUMO's outputs so far, and when
                stopped = (status, "interrupted in the warm-up at SUMO time "
                           f"{warmup_time_s(options, beat):.3f} s, "
                           f"before the {kind.NOUN} entered")
            else:
                message = f"interrupted at t = {listener.t:.3f} s"
        except SumoError as exc:
            if listener is None and not isinstance(exc, SumoStepError):
                raise  # SUMO did not start or the formations could not enter: bad input
            status = "failed"
            if listener is None:
                stopped = (status, f"{exc} (in the warm-up at SUMO time "
                           f"{warmup_time_s(options, beat):.3f} s)")
            else:
                message = f"{exc} (at t = {listener.t:.3f} s)"
        finally:
            t_end = time.perf_counter()
            if listener is not None:
                t_run = t_end if t_run is None else t_run
                timing = {"warmup_s": round(t_run - start, 3),
                          "formation_steps_s": round(t_end - t_run, 3),
                          "listener_s": round(listener.wall_s, 3)}
            if listener is not None and listener.registered:
                listener.active = False  # libsumo's step listeners are process-global
                with contextlib.suppress(Exception):
                    sess.conn.removeStepListener(listener.getID())
        if listener is not None:
            listener.source.closing(sess)  # what SUMO still answers before it closes
    if stopped is not None:  # SUMO is closed: its outputs are complete
        raise StoppedInWarmup(*stopped, sumo_time_s=warmup_time_s(options, beat),
                              wall_time_s=time.perf_counter() - start)
    return listener.source.record(sess, layout, status=status, message=message,
                                  start=start, timing=timing)
