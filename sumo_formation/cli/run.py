"""``sumo-formation run``: run a scenario (standalone or co-simulated in SUMO) and write
its outputs."""

from __future__ import annotations

import argparse
import contextlib
import re
import shutil
import sys
import time
from pathlib import Path

from .. import safepoint
from ..errors import FormationError
from . import guard
from .bundled import DEFAULT_SCENARIO, bundled_scenario
from .console import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Progress,
                      add_overrides_and_quiet, error)

#: What a run writes into its output folder; ``--overwrite`` removes these, nothing else.
OUTPUT_NAMES = ("vehicles.csv", "triggers.csv", "events.csv", "summary.json", "flow.csv",
                "spacing.csv", "conflicts.csv", "collisions.csv", "traffic.csv",
                "supervisor.csv", "leader.csv", "sumo", "figures",
                # formations in the demand (sumo/formations/)
                "formations.csv", "trips.csv",
                # run --screenshot-every (sumo/gui.py)
                "screenshots",
                # a streamed run's files while it runs (simulation.stream)
                ".vehicles.csv.part", ".events.csv.part", ".spacing.csv.part")


def arguments(run: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation run``."""
    run.add_argument("scenario", nargs="?", default=None,
                     help=f"scenario TOML file (default: the bundled {DEFAULT_SCENARIO})")
    run.add_argument("--out", default=None, metavar="DIR",
                     help="output folder, new or empty (default: runs/<scenario name>, or "
                     "runs/<scenario name>-<k> when that holds a run)")
    add_overrides_and_quiet(run, "override a scenario key (repeatable), e.g. --set "
                            "trigger.rule=static")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the outputs of an earlier run in --out")
    run.add_argument("--plot", action="store_true",
                     help="after the run, write the figures into OUT/figures")
    gui = run.add_argument_group("sumo-gui (a scenario with [road]; each option below "
                                 "implies --gui)")
    gui.add_argument("--gui", action="store_true",
                     help="show the run live in sumo-gui (through traci; the same run): the "
                     "view follows the formation, its vehicles in the plots' colours and "
                     "named, the background by vehicle class; the window stays open at the "
                     "end until you close it")
    gui.add_argument("--gui-delay", type=float, default=None, metavar="MS",
                     help="at least MS milliseconds of wall time per SUMO step once the "
                     "formation is on the road (the warm-up runs at full speed)")
    gui.add_argument("--gui-quit-on-end", action="store_true",
                     help="close sumo-gui when the run ends (default: it stays open)")
    gui.add_argument("--gui-view", type=float, default=None, metavar="M",
                     help="metres of road across the view that follows the formation "
                     "(default 120)")
    gui.add_argument("--gui-settings", default=None, metavar="FILE",
                     help="your sumo-gui settings file in place of the package's "
                     "(OUT/sumo/gui-settings.xml)")
    gui.add_argument("--screenshot-every", type=float, default=None, metavar="S",
                     help="save a PNG of the view every S seconds of formation time, from "
                     "t = 0, into OUT/screenshots/ (gui-0025.0s.png: the state at 25 s)")
    gui.add_argument("--screenshot-size", default=None, metavar="WxH",
                     help="size of a screenshot in pixels (default 1280x720)")
    return run


#: The arguments that ask for sumo-gui (each implies --gui).
GUI_ARGUMENTS = ("gui_delay", "gui_quit_on_end", "gui_view", "gui_settings",
                 "screenshot_every", "screenshot_size")


def gui_options(args: argparse.Namespace, out: Path):
    """The :class:`~sumo_formation.sumo.gui.GuiOptions` of the ``--gui*`` and
    ``--screenshot-*`` arguments, None without them; a bad value raises ValueError with
    the line to print (naming the argument)."""
    given = [a for a in GUI_ARGUMENTS
             if getattr(args, a, None) is not None and getattr(args, a) is not False]
    if not (args.gui or given):
        return None
    from ..sumo.gui import SCREENSHOT_DIR, GuiOptions  # only for a run in sumo-gui

    opts: dict = {"quit_on_end": bool(args.gui_quit_on_end),
                  "screenshot_dir": out / SCREENSHOT_DIR}
    if args.gui_delay is not None:
        if not (args.gui_delay >= 0 and args.gui_delay < float("inf")):
            raise ValueError(f"--gui-delay: must be a number of milliseconds >= 0, "
                                f"got {args.gui_delay:g}")
        opts["delay_ms"] = args.gui_delay
    if args.gui_view is not None:
        if not (args.gui_view > 0 and args.gui_view < float("inf")):
            raise ValueError(f"--gui-view: must be metres > 0, got {args.gui_view:g}")
        opts["view_m"] = args.gui_view
    if args.screenshot_every is not None:
        if not (args.screenshot_every > 0 and args.screenshot_every < float("inf")):
            raise ValueError(f"--screenshot-every: must be seconds > 0, got "
                                f"{args.screenshot_every:g}")
        opts["screenshot_every_s"] = args.screenshot_every
    if args.screenshot_size is not None:
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", args.screenshot_size)
        if not m or not (16 <= int(m[1]) <= 8192 and 16 <= int(m[2]) <= 8192):
            raise ValueError(f"--screenshot-size: must be WIDTHxHEIGHT in pixels, 16 to "
                                f"8192 each (e.g. 1280x720), got {args.screenshot_size!r}")
        opts["screenshot_size"] = (int(m[1]), int(m[2]))
    if args.gui_settings is not None:
        settings = Path(args.gui_settings)
        if not settings.is_file():
            raise ValueError(f"--gui-settings {settings}: no such file")
        from ..sumo.options import OptionError, check_gui_settings

        try:
            check_gui_settings(settings)
        except OptionError as exc:
            raise ValueError(f"--gui-settings {exc}") from None
        opts["settings_file"] = settings.resolve()
    return GuiOptions(**opts)


def folder_name(name: str) -> str:
    """A scenario's name as a folder name under runs/: itself when it is a plain name
    (letters, digits, '.', '_', '-', not starting with '.'), else with every other
    character replaced by '_' (never a path that leaves runs/)."""
    if re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9._-]*", name):
        return name
    plain = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".")
    return plain or "run"


def foreign_entry(out: Path) -> str | None:
    """What in ``out`` a run of this package did not write, None when it holds nothing
    else: an entry of another name, a symbolic link (followed, ``--overwrite`` would
    remove or write into what it points to), a ``sumo/`` folder without the inputs a
    co-simulation writes first, a ``figures/`` folder holding anything but figures and
    tables."""
    for p in sorted(out.iterdir()):
        if p.name not in OUTPUT_NAMES and not (p.name.startswith(".") and p.name.endswith(".tmp")):
            return p.name
        if p.is_symlink():  # a run writes files and folders, never links: not followed
            return p.name
    sumo = out / "sumo"
    if sumo.exists() and not (sumo.is_dir() and any((sumo / n).is_file() for n in
                                                   ("run.sumocfg", "routes.rou.xml",
                                                    "detectors.add.xml"))):
        return "sumo"
    shots = out / "screenshots"
    if shots.exists():
        if not shots.is_dir():
            return "screenshots"
        for f in sorted(shots.iterdir()):
            if not (f.is_file() and f.suffix == ".png"):
                return f"screenshots/{f.name}"
    figures = out / "figures"
    if figures.exists():
        if not figures.is_dir():
            return "figures"
        for f in sorted(figures.iterdir()):
            if not (f.is_file() and f.suffix in (".png", ".gif", ".mp4", ".md", ".csv")):
                return f"figures/{f.name}"
    return None


def clear_outputs(out: Path) -> None:
    """Remove an earlier run's outputs from ``out`` so that runs never mix."""
    for name in OUTPUT_NAMES:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def cmd_run(args: argparse.Namespace) -> int:
    """``sumo-formation run``: exit 0 when the run finished, 1 when it failed (or its
    outputs could not be written), 2 on bad input, 130 when interrupted."""
    from ..sumo.checks import load

    path = Path(args.scenario) if args.scenario else bundled_scenario(DEFAULT_SCENARIO)
    sc = load(path, args.overrides)
    if args.out:
        out = Path(args.out)
    else:  # the default folder: runs/<name>, or the first free runs/<name>-<k>
        name = folder_name(sc.name)
        out = Path("runs") / name
        k = 1
        while out.is_dir() and any(out.iterdir()) and not args.overwrite:
            out = Path("runs") / f"{name}-{k}"
            k += 1
    try:
        gui = gui_options(args, out)
    except ValueError as exc:
        error(str(exc))
        return EXIT_USAGE
    if gui is not None and not sc.cosim:
        error(f"--gui: {path} has no [road]: it runs standalone, without SUMO")
        return EXIT_USAGE
    if gui is not None and sc.formations is not None:
        error(f"--gui: {path} has formations in the demand ([formations]); sumo-gui shows "
              "a run of one formation only (e.g. scenarios/paper.toml)")
        return EXIT_USAGE
    args.gui = gui
    if out.exists() and not out.is_dir():
        error(f"--out {out}: exists and is not a folder")
        return EXIT_USAGE
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            error(f"--out {out}: not empty (another run's outputs?); "
                  "choose another folder or pass --overwrite")
            return EXIT_USAGE
        other = foreign_entry(out)
        if other is not None:
            error(f"--out {out}: --overwrite replaces a run's outputs only, and this folder "
                  f"holds '{other}', which no run of sumo-formation wrote; choose another folder")
            return EXIT_USAGE
        clear_outputs(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        error(f"--out {out}: cannot create: {exc.strerror or exc}")
        return EXIT_USAGE
    if sc.cosim:  # SUMO runs in this process (libsumo): a child, so a crash keeps the record
        return guard.run_guarded(lambda beat: _in_child(args, sc, out, created, beat),
                                 lambda signum, beat: _crashed(sc, out, signum, beat))
    return _execute(args, sc, out, created, None)


def _in_child(args, sc, out: Path, created: bool, beat: guard.Heartbeat) -> int:
    """:func:`_execute` in the guarded child, ending as the command would (one line)."""
    try:
        return _execute(args, sc, out, created, beat)
    except FormationError as exc:
        error(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:  # pragma: no cover - _execute keeps the record itself
        print("sumo-formation: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


class _Refused:
    """An import finder that refuses the modules numba looks for but a run never uses
    (see :func:`_numba_without_scipy`)."""

    def __init__(self, names: tuple[str, ...]):
        self.names = names

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in self.names:
            raise ImportError(f"{name}: not imported by sumo-formation run")
        return None


def _numba_without_scipy() -> None:
    """Import numba and its array-math registry with SciPy refused (and PyYAML, unless
    a ``.numba_config.yaml`` is there for numba to read). numba asks once per process
    whether SciPy is there (its version, then its BLAS for np.dot and np.linalg in
    compiled code, which the package's compiled code never calls): importing
    scipy.linalg for that costs about 0.3 s of a run's 4 s; numba's config imports
    PyYAML (20 ms) for that file only. Only in the run command's own process; a library
    user's process is left alone. Nothing when numba is missing or already loaded it."""
    import os

    from .. import _jit

    if not _jit.HAVE_NUMBA or "numba.np.arraymath" in sys.modules:
        return
    if "scipy.linalg.cython_blas" in sys.modules:
        return
    refused: tuple[str, ...] = ("scipy",)
    if "yaml" not in sys.modules and not os.path.exists(".numba_config.yaml"):
        refused += ("yaml",)
    finder = _Refused(refused)
    sys.meta_path.insert(0, finder)
    try:
        _jit.numba()
        import numba.np.arraymath  # noqa: F401 - its BLAS check, with SciPy refused
    except ImportError:  # pragma: no cover - an unexpected numba: it loads as it will
        pass
    finally:
        sys.meta_path.remove(finder)
    _jit.numba()


def _phases(sc) -> tuple:
    """The parts of a run for its progress bar, each step weighted by its cost
    (:func:`console.run_phases`): SUMO's warm-up then the formation's (or the traffic's)
    SUMO steps; a standalone run is one part."""
    from .console import run_phases

    if not sc.cosim:
        return ()
    from ..sumo.cosim import steps
    from ..sumo.formations.runtime import source_type

    return run_phases(*steps(sc), source_type(sc).PHASE)


def _execute(args, sc, out: Path, created: bool, beat: guard.Heartbeat | None) -> int:
    """Run, then write the outputs whatever signal comes (:class:`guard.Interrupts`)."""
    from ..record.result import write_stopped_summary
    from ..simulation import Simulation

    _numba_without_scipy()

    bar = Progress(sc.name, enabled=not args.quiet and sys.stderr.isatty(),
                   phases=_phases(sc))
    ints = guard.Interrupts().install()
    start = time.perf_counter()
    # the run's signals are taken between its steps (safepoint.py); sumo-gui may hold a
    # step for as long as it is paused, so with it a signal interrupts where it lands
    steps_only = contextlib.nullcontext() if args.gui else safepoint.deferred()
    try:
        with steps_only:
            try:
                if sc.cosim:  # every run in SUMO: the formation runtime's
                    from ..sumo.cosim import run_cosim

                    result = run_cosim(sc, out, gui=args.gui, progress=bar,
                                       heartbeat=None if beat is None else beat.slots)
                else:
                    result = Simulation(sc, stream_to=out if sc.streams else None).run(
                        progress=bar)
                if result.status == "finished":
                    bar(1.0)
            finally:  # inside the safe points: a signal noted in the last step is held
                ints.disarm()
                bar.close()
    except FormationError:
        ints.restore()
        if created:  # SUMO refused to start: leave nothing behind
            shutil.rmtree(out, ignore_errors=True)
        raise
    except (KeyboardInterrupt, _stopped_type()) as exc:
        # before the formation entered: SUMO's outputs so far and a summary saying when
        with ints.shield():
            if isinstance(exc, KeyboardInterrupt):
                status = "interrupted"
                message = ("interrupted while SUMO was starting" if sc.cosim else
                           "interrupted before the first step")
                fields = {"phase": "starting"}
            else:
                status, message = exc.status, exc.message
                fields = {"phase": "warm-up", "sumo_time_s": round(exc.sumo_time_s, 9)}
            tables = _header_only_tables(out, sc)
            write_stopped_summary(out, sc, status, message, time.perf_counter() - start,
                                  kind=_kind(sc), **fields)
        ints.restore()
        if not args.quiet:
            print(f"{sc.name}: {status}; {message}; wrote {out}/ "
                  f"({', '.join([*tables, 'summary.json'])}{', sumo/' if sc.cosim else ''})")
        return EXIT_INTERRUPTED if status == "interrupted" else EXIT_FAILED
    try:
        if beat is not None:
            beat.slots[0] = guard.PHASES.index("writing")
        with ints.shield():  # a signal now waits until every file is written
            result.write(out)
    except OSError as exc:
        ints.restore()
        error(f"--out {out}: cannot write {exc.filename or 'the outputs'}: "
              f"{exc.strerror or exc} (summary.json, written last, is not there: the run's "
              "record is incomplete)")
        return EXIT_FAILED
    held = ints.held
    ints.restore()
    if held is not None:
        when = ("in the run's last step (the run had finished)" if ints.held_at_end else
                "while the outputs were being written")
        print(f"sumo-formation: interrupted ({guard.signal_name(held)}) {when}; the outputs were "
              f"written completely into {out}/", file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.plot:
        from ..errors import FormationError as _Refused
        from ..plots import plot_run

        try:
            plot_run(out, warn=lambda line: print(f"sumo-formation: warning: {line}",
                                                  file=sys.stderr))
        except _Refused as exc:  # the run's own status decides the exit code
            print(f"sumo-formation: warning: --plot: {exc}", file=sys.stderr)
        except OSError as exc:  # the record is complete: the figures are what is missing
            print(f"sumo-formation: warning: --plot: cannot write "
                  f"{exc.filename or 'the figures'}: {exc.strerror or exc} (the run's record "
                  "is complete)", file=sys.stderr)
    if not args.quiet:
        _print_run_headline(result, out)
    if result.status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if result.status == "finished" else EXIT_FAILED


def _kind(sc) -> str:
    """summary.json's kind of a run of ``sc`` (record/summary.py)."""
    if not sc.cosim:
        return "standalone"
    from ..sumo.formations.runtime import source_type

    return source_type(sc).KIND


def _stopped_type():
    from ..sumo.cosim import StoppedInWarmup

    return StoppedInWarmup


def _kept_triggers(sc, out: Path) -> dict:
    """triggers.csv of the record a dead run kept, over its kept samples; the summary's
    ``steps`` and ``simulated_time_s`` of that record."""
    import pandas as pd

    from ..fileio import write_csv
    from ..record.result import trigger_table_of

    try:
        times = pd.read_csv(out / "vehicles.csv", usecols=["time_s"]).time_s
        events = pd.read_csv(out / "events.csv")
    except (OSError, ValueError):  # pragma: no cover - the files were kept by line
        return {}
    steps = int(round(float(times.max()) / sc.dt_s)) if len(times) else 0
    if steps == 0:  # the first sample only: no step to count a Rate over
        return {}
    table = trigger_table_of(sc, events, steps)
    write_csv(out / "triggers.csv", table)
    return {"steps": steps, "simulated_time_s": round(steps * sc.dt_s, 9),
            "recording": {"mode": "streamed", "rows": int(len(times)),
                          "events": int((events.time_s < steps * sc.dt_s).sum())}}


def _crashed(sc, out: Path, signum: int, beat: guard.Heartbeat) -> int:
    """The guarded child died of ``signum``: keep what it streamed, summary.json
    ``failed`` with the signal and the time reached, one line."""
    import json

    from ..record.result import write_stopped_summary

    phase, t = beat.at(sc.sumo.step_length_s)
    kept = guard.keep_streamed(out) if out.is_dir() else []
    message = guard.crash_message(signum, phase, t)
    fault = {"signal": signum, "name": guard.signal_name(signum), "phase": phase}
    if phase == "formation":
        fault["time_s"] = round(t, 9)
    elif phase == "warm-up":
        fault["sumo_time_s"] = round(sc.sumo.begin_s + t, 9)
    previous = None
    if phase == "writing" and (out / "summary.json").is_file():
        try:  # the record was written: keep its summary, say how it ended
            previous = json.loads((out / "summary.json").read_text())
        except ValueError:
            previous = None
    if isinstance(previous, dict) and previous.get("kind"):
        from ..record.summary import write_summary

        previous.update(status="failed", message=message, fault=fault)
        write_summary(out, previous)
    elif out.is_dir():
        fields = {"phase": phase, "fault": fault}
        if "vehicles.csv" in kept and "events.csv" in kept:
            fields.update(_kept_triggers(sc, out))
        write_stopped_summary(out, sc, "failed", message, 0.0, kind=_kind(sc), **fields)
    kept += ["triggers.csv"] if (out / "triggers.csv").is_file() and "vehicles.csv" in kept else []
    files = ", ".join(kept + [n for n in ("sumo/",) if (out / "sumo").is_dir()]
                      + ["summary.json"])
    error(f"{message}; the run failed; kept in {out}/: {files}")
    return EXIT_FAILED


def _header_only_tables(out: Path, sc) -> list[str]:
    """The run's tables with their header and no row, for a run stopped before its first
    sample (SUMO's warm-up interrupted): every reader of a run folder finds its files.
    Tables already there are left alone; the names written."""
    from ..fileio import atomic_write
    from ..record.columns import EVENT_COLUMNS, VEHICLE_COLUMNS
    from ..record.metrics import TRIGGER_COLUMNS

    if sc.formations is not None:  # formations in the demand: their own books
        from ..sumo.formations import plan

        tables = {"formations.csv": plan.FORMATION_COLUMNS, "vehicles.csv": plan.VEHICLE_COLUMNS,
                  "triggers.csv": plan.TRIGGER_COLUMNS}
    else:
        tables = {"vehicles.csv": VEHICLE_COLUMNS, "events.csv": EVENT_COLUMNS,
                  "triggers.csv": TRIGGER_COLUMNS}
    written = []
    out.mkdir(parents=True, exist_ok=True)
    for name, columns in tables.items():
        if not (out / name).exists():
            atomic_write(out / name, lambda f, c=columns: f.write(",".join(c) + "\n"))
            written.append(name)
    return written


def _print_run_headline(result, out: Path) -> None:
    """The headline of a run's record, by its kind."""
    from ..sumo.result import CoSimResult, TrafficRun

    if isinstance(result, TrafficRun):
        _print_traffic_headline(result, out)
    elif isinstance(result, CoSimResult):
        _print_headline(result.run, out)
        _print_sumo_headline(result.sumo_summary())
    else:
        _print_headline(result, out)


def _print_headline(result, out: Path) -> None:
    m = result.metrics()
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    print(f"{result.scenario.name}: {result.status}; wrote {out}/ ({', '.join(files)})")
    for vid, tr in m["triggers"].items():
        print(f"  {vid}: triggers x {tr['x']}, y {tr['y']}; Rate {_pct(tr['rate_pct'])} "
              f"(10 ms: {_pct(tr['rate_10ms_pct'])})")
    gap = m["min_footprint_gap_m"]
    if gap["gap_m"] is not None:
        print(f"  min footprint gap {gap['gap_m']:.3f} m ({'/'.join(gap['pair'])} at "
              f"{gap['time_s']:g} s); barrier violations {m['barrier_violations']['steps']}")
    held = m["standstill"]["held_s"]
    if held:
        print(f"  the law asked {len(held)} vehicle(s) to drive backwards: the plant held "
              f"them at standstill ({', '.join(f'{v} {s:g} s' for v, s in held.items())})")
    if result.channel is not None:
        _print_channel(result.channel.summary(result.steps))


def _print_channel(ch: dict) -> None:
    """The channel's line: each link's messages, the leader information's age, the
    fallback (docs/channel.md)."""
    b, i, fb = ch["broadcast"], ch["input"], ch["fallback"]
    age = b["age_s"]

    def rate(x):
        return "-" if x is None else f"{x:.1f}"

    def pct(x):
        return "-" if x is None else f"{x:.1f} %"

    print(f"  channel: broadcast {rate(b['sent_per_s_per_vehicle'])} msg/s per follower, "
          f"{pct(b['delivered_pct'])} delivered, age mean {age['mean'] or 0:.3f} s / p95 "
          f"{age['p95'] or 0:.3f} s / max {age['max'] or 0:.3f} s; inputs "
          f"{rate(i['sent_per_s_per_vehicle'])} msg/s per vehicle, "
          f"{pct(i['delivered_pct'])} delivered")
    if fb["age_s"] is not None:
        print(f"  fallback (leader information older than {fb['age_s']:g} s): "
              f"{fb['entries']} entries, {fb['time_s']:g} vehicle-s on the local law"
              + (f", {fb['in_fallback_at_end']} still on it at the end"
                 if fb["in_fallback_at_end"] else ""))


def _print_traffic_headline(run, out: Path) -> None:
    s = run.summary()
    fm, col = s["formations"], s["sumo"]["collisions"]
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    print(f"{run.sc.name}: {run.status}; wrote {out}/ ({', '.join(files)})")
    print(f"  formations: {fm['due']} due, {fm['entered']} entered, {fm['completed']} "
          f"completed the route; {fm['lane_changes']} lane changes")
    if fm["due"] > fm["entered"]:
        print(f"  {fm['due'] - fm['entered']} formation(s) due never entered (no room on the "
              "road by the run's end): see formations.csv, status 'not entered'")
    c = s["comfort"]
    if c and c.get("peak_lateral_speed_mps"):
        print(f"  comfort: peak lateral speed {c['peak_lateral_speed_mps']['max']:.2f} m/s, "
              f"peak heading {c['peak_heading_deg']['max']:.1f} deg, RMS jerk "
              f"{c['rms_jerk_mps3']['mean'] or 0:.2f} m/s^3 (mean)")
    for cls, v in s["classes"].items():
        print(f"  {cls}: {_trips(v)}")
    if s.get("channel"):
        _print_channel(s["channel"])
    print(f"  SUMO detected {col['total']} collision(s), {col['involving_formation']} with "
          "formation vehicles")
    if fm["standstill_s"]:
        print(f"  the law asked formation vehicles to drive backwards: the plant held them "
              f"at standstill for {fm['standstill_s']:g} s in all")


def _background_loss(bg: dict) -> str:
    """The background's mean time loss, of its finished trips, for the terminal."""
    if not bg["finished"]:
        return "none finished"
    still = f", {bg['unfinished']} still driving" if bg["unfinished"] else ""
    return f"{bg['finished']} finished, mean time loss {bg['mean_time_loss_s']:.1f} s{still}"


def _trips(v: dict) -> str:
    """A trip class's figures for the terminal: the means are of the finished trips,
    and the trips still driving at the end are counted apart."""
    still = f", {v['unfinished']} still driving at the end" if v["unfinished"] else ""
    if not v["finished"]:
        return f"{v['vehicles']} trips, none finished{still}"
    return (f"{v['vehicles']} trips, {v['finished']} finished (mean travel time "
            f"{v['mean_travel_time_s']:.1f} s, time loss {v['mean_time_loss_s']:.1f} s){still}")


def _pct(value) -> str:
    """A Rate for the headline: 'n/a' where none can be counted (a run stopped before
    its first step), never 'nan %'."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "n/a"
    return "n/a" if v != v else f"{v:.2f} %"


def _print_sumo_headline(s: dict) -> None:
    bg, col = s["background"], s["collisions"]
    print(f"  SUMO: formation entered at {s['sumo_start_s']:g} s "
          f"({s['insertion']['cleared']} background vehicle(s) cleared); "
          f"{bg['vehicles']} background vehicles ({_background_loss(bg)}); "
          f"{s['conflicts']['total']} SSM conflict(s)")
    if col["total"]:
        print(f"  SUMO detected {col['total']} collision(s), {col['involving_formation']} with "
              f"formation vehicles: see collisions.csv")
    for line in _unfinished_phases(s.get("supervisor")):
        print(f"  {line}")


def _unfinished_phases(sup: dict | None) -> list[str]:
    """One line per formation phase whose vehicles never all settled within the band of
    their slots before the run ended (sumo.supervisor.switch)."""
    if not sup:
        return []
    return [f"formation phase {p + 1} (from {ph['phase_start_s']:g} s) never completed: a "
            f"vehicle was still more than {ph['band_m']:g} m from its slot at the end "
            "(see supervisor.csv for the lane changes the supervisor held)"
            for p, ph in enumerate(sup.get("switch") or []) if ph["completed_after_s"] is None]
