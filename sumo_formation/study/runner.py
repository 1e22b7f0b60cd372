"""Running a study's cases: each in a process of its own, N at a time on this machine
or as tasks of a Dask distributed cluster, resuming what a rerun finds finished.

Each case runs in a process of its own (libsumo allows one simulation per process, and a
crash costs one case): a *case worker* (``python -m sumo_formation.study run-case
--worker CASES_DIR``, :class:`CaseWorker`) imports the package, SUMO and numba once and
loads numba's cache, then runs the cases it is given one after another, each in a
process forked from it (libsumo started and closed in that process; the case's log, its
marker and its outputs exactly as a fresh ``run-case`` process writes them). A case that
crashes takes its forked process only; a worker that dies is replaced. N workers run
locally or, with a ``scheduler``, each task of a Dask distributed cluster hands its case
to a worker of the Dask worker's process (the output folder must be on a file system the
workers share). ``python -m sumo_formation.study run-case CASE_DIR`` still runs one case
in a fresh process (``run_case_process(..., fresh=True)``). A case writes its run folder
``DIR/cases/<case id>/`` and last its marker ``case.json``
(:mod:`~sumo_formation.study.layout`). A rerun skips cases whose marker says finished for
the same inputs (a fingerprint of the resolved scenario, the variant and the metric
settings) and redoes all others. At the end ``DIR/cases.csv``, ``DIR/effects.csv``,
``DIR/plots/*.png`` (:mod:`~sumo_formation.study.report`) and ``DIR/study.json`` are
written from the markers.

Progress is reported through the ``progress(done, total, marker)`` callback of
:func:`sweep`; drawing it is the caller's business (the command line draws a bar).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from .. import safepoint
from ..errors import FormationError, ScenarioError
from .layout import CASES_DIR, ERROR_FILE, LOG, MARKER, SPEC, jsonable, read_marker, write_json
from .report import Tables, case_table, effect_table, plot_study, write_tables
from .spec import Study

#: Thread pools of numerical libraries: one per case, so that N cases use N cores and
#: every case computes in the same environment wherever it runs.
CHILD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
             "NUMBA_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


# --------------------------------------------------------------------------- one case
def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def watch_parent() -> None:
    """Exit when the process that started this one dies (a killed sweep leaves no case
    running in the background)."""
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def run_case(case_dir: str | Path) -> dict:
    """Run the case described by ``case_dir/spec.json`` in this process and write its
    marker; returns the marker. A failure is recorded in the marker (``status`` failed,
    ``error`` one line; the traceback in ``error.txt``), not raised."""
    from ..sumo.checks import load
    from .metrics import MetricsConfig, measure
    from .variants import NativeConfig, run_variant, with_study_options

    case_dir = Path(case_dir)
    spec = json.loads((case_dir / SPEC).read_text(encoding="utf-8"))
    start = time.perf_counter()
    var = spec["variant"]
    record = {"id": spec["id"], "variant": var["name"], "kind": var["kind"],
              "keys": spec["keys"], "seed": spec["seed"], "fingerprint": spec["fingerprint"],
              "status": "failed", "error": None, "host": socket.gethostname(),
              "pid": os.getpid()}
    try:
        sc = with_study_options(load(spec["scenario"], spec["overrides"]))
        native = NativeConfig(**var["native"]) if var.get("native") else None
        with safepoint.deferred():  # a signal stops the run between two steps
            vr = run_variant(var["kind"], sc, case_dir, native)
        safepoint.take()  # one the last step left noted: the run had finished
        if vr.status == "interrupted":  # stopped, not failed: no marker, redone next time
            raise KeyboardInterrupt
        if vr.status != "finished":
            raise RuntimeError(f"the run {vr.status}: {vr.message}")
        m = spec["metrics"]
        metrics = measure(vr, MetricsConfig(m["throughput_station_m"],
                                            tuple(m["ttc_thresholds_s"])))
        record.update(status="finished", metrics=jsonable(metrics),
                      sumo_start_s=vr.sumo_start_s, cleared_ids=list(vr.cleared),
                      notes=jsonable(vr.notes))
        fcd = vr.sumo_dir / "fcd.xml"
        if not spec.get("keep_fcd") and fcd.exists():
            fcd.unlink()
    except Exception as exc:  # recorded; the sweep goes on
        record["error"] = _one_line(exc)
        (case_dir / ERROR_FILE).write_text(traceback.format_exc(), encoding="utf-8")
    record["wall_time_s"] = round(time.perf_counter() - start, 3)
    write_json(case_dir / MARKER, record)  # last: the completion marker
    return record


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(CHILD_ENV)
    here = str(Path(__file__).resolve().parents[2])  # this package, wherever it is
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if here not in paths:
        env["PYTHONPATH"] = os.pathsep.join([here] + paths)
    return env


def _command(case_dir: Path, python: str | None = None) -> list[str]:
    return [python or sys.executable, "-m", "sumo_formation.study", "run-case", str(case_dir)]


def _collect(case_dir: Path, returncode: int | None) -> dict:
    """The marker of a case whose process ended; a failed one when it wrote none."""
    rec = read_marker(case_dir)
    if rec is not None and rec.get("status") in ("finished", "failed"):
        return rec
    spec = json.loads((case_dir / SPEC).read_text(encoding="utf-8"))
    tail = ""
    with contextlib.suppress(OSError):
        lines = (case_dir / LOG).read_text(errors="replace").strip().splitlines()
        tail = f": {lines[-1].strip()}" if lines else ""
    rec = {"id": spec["id"], "variant": spec["variant"]["name"],
           "kind": spec["variant"]["kind"], "keys": spec["keys"], "seed": spec["seed"],
           "fingerprint": spec["fingerprint"], "status": "failed",
           "error": f"the case's process exited with code {returncode} before it "
                    f"finished{tail}"[:500]}
    write_json(case_dir / MARKER, rec)
    return rec


def run_case_process(case_dir: str, python: str | None = None, fresh: bool = False) -> dict:
    """Run a case in a process of its own and wait; returns its marker: forked from a
    case worker of this process (:func:`_pooled_worker`, started on first use), or with
    ``fresh`` (or another ``python``) in a new Python process. The task a Dask worker
    runs (importable, so the cluster pickles it by reference)."""
    case_dir = Path(case_dir)
    if not fresh and python is None and hasattr(os, "fork"):
        worker = _pooled_worker(case_dir.parent)
        try:
            code = worker.run(case_dir)
        finally:
            _release_worker(worker)
        return _collect(case_dir, code)
    with open(case_dir / LOG, "wb") as log:
        proc = subprocess.run(_command(case_dir, python), stdout=log, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, env=child_env())
    return _collect(case_dir, proc.returncode)


# --------------------------------------------------------------------------- case workers
def _worker_command(cases_dir: Path, python: str | None = None) -> list[str]:
    return [python or sys.executable, "-m", "sumo_formation.study", "run-case", "--worker",
            str(cases_dir)]


class CaseWorker:
    """A case worker process (``run-case --worker``, :func:`serve_cases`): it is sent a
    case folder, forks a process that runs that case (:func:`run_case`, its output into
    the case's log), and answers with that process's exit code (negative: the signal
    that ended it)."""

    def __init__(self, cases_dir: Path):
        self.proc = subprocess.Popen(_worker_command(Path(cases_dir)), stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     env=child_env(), text=True, bufsize=1)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def send(self, case_dir: Path) -> None:
        self.proc.stdin.write(f"{case_dir}\n")
        self.proc.stdin.flush()

    def answer(self) -> int | None:
        """The exit code of the case sent last (blocks); None when the worker died."""
        line = self.proc.stdout.readline()
        try:
            return int(line)
        except ValueError:
            return None

    def run(self, case_dir: Path) -> int | None:
        try:
            self.send(case_dir)
        except OSError:  # the worker died
            return None
        return self.answer()

    def stop(self, timeout: float = 10.0) -> None:
        """End the worker (SIGTERM: a case it runs is stopped as Ctrl-C stops it)."""
        if self.proc.poll() is None:
            with contextlib.suppress(OSError):
                self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                f.close()


_POOL: list[CaseWorker] = []
_POOL_LOCK = threading.Lock()


@atexit.register
def _close_pool() -> None:
    """At exit, end the idle case workers kept for the next sweep of this process and
    close their pipes (otherwise each outlives it until it sees its parent gone)."""
    with _POOL_LOCK:
        while _POOL:
            _POOL.pop().stop()


def _pooled_worker(cases_dir: Path) -> CaseWorker:
    """An idle case worker of this process (a Dask worker's), a new one if none is idle
    or the idle one died."""
    with _POOL_LOCK:
        while _POOL:
            w = _POOL.pop()
            if w.alive():
                return w
            w.stop()
    return CaseWorker(cases_dir)


def _release_worker(worker: CaseWorker) -> None:
    with _POOL_LOCK:
        if worker.alive():
            _POOL.append(worker)
        else:
            worker.stop()


def _warm(case_dir: Path) -> None:
    """Import what a case runs and load numba's cache of the kernel, the road maps and
    the network of the first case, so that the forked cases do not (nothing here is
    kept but imports, numba's dispatchers and the network cache: the cases compute what
    a fresh process computes)."""
    try:
        from ..simulation import Simulation
        from ..sumo import cosim, lanes, roadjit  # noqa: F401 - imported once, here
        from ..sumo.checks import load
        from ..sumo.road import RoadFrame
        from . import metrics, variants  # noqa: F401

        spec = json.loads((case_dir / SPEC).read_text(encoding="utf-8"))
        sc = variants.with_study_options(load(spec["scenario"], spec["overrides"]))
        if sc.cosim:
            road = RoadFrame.from_net(sc.road.network, sc.road.route, sc.road.reference_lane,
                                      sc.road.start_m)
            sc = lanes.to_network(sc, road)
        sim = Simulation(sc, coupled=sc.cosim)
        sim.advance(1)
        if sc.cosim and roadjit is not None:
            X, Y, _, _ = roadjit.pose(road, sim.ps.x + sim.origin, sim.ps.v, 0.5)
            roadjit.to_road(road, np.asarray(X), np.asarray(Y))
    except Exception:  # pragma: no cover - a case that cannot warm up fails in its own run
        pass


def serve_cases(lines: Iterable[str], answer: Callable[[int], None]) -> None:
    """The case worker's loop (``run-case --worker``): for every case folder read, fork a
    process that runs it as ``run-case CASE_DIR`` does (stdout and stderr into the
    case's log), wait for it and ``answer`` its exit code. SIGTERM stops the case being
    run (as Ctrl-C) and then the worker; the worker (and so its cases) ends when the
    process that started it dies."""
    child = [0]

    def stop(signum, frame):  # pragma: no cover - exercised in a subprocess test
        if child[0]:
            with contextlib.suppress(OSError):
                os.kill(child[0], signal.SIGTERM)
            with contextlib.suppress(OSError):
                os.waitpid(child[0], 0)
        os._exit(130)

    signal.signal(signal.SIGTERM, stop)
    warm = True
    for line in lines:
        case_dir = Path(line.strip())
        if not line.strip():
            continue
        if warm:
            _warm(case_dir)
            warm = False
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the case's process
            code = 1
            try:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(sig, stop_case)
                fd = os.open(case_dir / LOG, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                os.dup2(fd, 1)
                os.dup2(fd, 2)
                os.close(fd)
                null = os.open(os.devnull, os.O_RDONLY)
                os.dup2(null, 0)
                os.close(null)
                watch_parent()
                rec = run_case(case_dir)
                code = 0 if rec["status"] in ("finished", "failed") else 1
            except KeyboardInterrupt:
                code = 130
            except BaseException:  # pragma: no cover - run_case records its own errors
                traceback.print_exc()
            finally:
                with contextlib.suppress(Exception):
                    sys.stdout.flush()
                    sys.stderr.flush()
                os._exit(code)
        child[0] = pid
        _, status = os.waitpid(pid, 0)
        child[0] = 0
        answer(os.waitstatus_to_exitcode(status))


def stop_case(signum, frame):  # pragma: no cover - exercised in a subprocess test
    """A case process's SIGINT / SIGTERM: stop the run as Ctrl-C does, at its next safe
    point between two steps inside its run (:mod:`sumo_formation.safepoint`), at once
    elsewhere."""
    if not safepoint.ask(signum):
        raise KeyboardInterrupt


# --------------------------------------------------------------------------- executors
def _run_local(dirs: list[Path], workers: int, done: Callable[[dict], None]) -> None:
    """At most ``workers`` cases at a time, each forked from one of ``workers`` case
    workers (:class:`CaseWorker`); a worker that dies is replaced (its case recorded as
    failed). Without ``os.fork``: each case in a fresh process."""
    if not hasattr(os, "fork"):  # pragma: no cover - not POSIX
        return _run_fresh(dirs, workers, done)
    todo = list(dirs)
    answers: queue.SimpleQueue = queue.SimpleQueue()
    busy: dict[CaseWorker, Path] = {}
    idle: list[CaseWorker] = []

    def wait_for(worker: CaseWorker) -> None:
        answers.put((worker, worker.answer()))

    try:
        while todo or busy:
            while todo and len(busy) < workers:
                w = idle.pop() if idle else CaseWorker(todo[0].parent)
                d = todo.pop(0)
                try:
                    w.send(d)
                except OSError:  # died before it could take the case
                    busy[w] = d
                    answers.put((w, None))
                    continue
                busy[w] = d
                threading.Thread(target=wait_for, args=(w,), daemon=True).start()
            w, code = answers.get()
            d = busy.pop(w)
            if code is None:  # the worker itself died: the case is lost, the worker replaced
                w.stop()
            else:
                idle.append(w)
            done(_collect(d, code))
    finally:  # also when interrupted: stop the workers (a case running stays unfinished)
        for w in list(busy) + idle:
            w.stop()


def _run_fresh(dirs: list[Path], workers: int, done: Callable[[dict], None]) -> None:
    """At most ``workers`` case processes at a time, each case in a fresh process."""
    queue_ = list(dirs)
    running: dict[subprocess.Popen, tuple[Path, Any]] = {}
    try:
        while queue_ or running:
            while queue_ and len(running) < workers:
                d = queue_.pop(0)
                log = open(d / LOG, "wb")
                proc = subprocess.Popen(_command(d), stdout=log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, env=child_env())
                running[proc] = (d, log)
            ended = [p for p in running if p.poll() is not None]
            if not ended:
                time.sleep(0.05)
                continue
            for p in ended:
                d, log = running.pop(p)
                log.close()
                done(_collect(d, p.returncode))
    finally:  # interrupted: stop the cases still running (they stay unfinished)
        for p, (d, log) in running.items():
            with contextlib.suppress(OSError):
                p.terminate()
        for p, (d, log) in running.items():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            log.close()


@contextlib.contextmanager
def dask_client(address: Any):
    """A ``distributed`` client of ``address`` (a scheduler address or a cluster object)
    and its ``as_completed``, closed on leaving; one line (FormationError) when Dask is
    not installed or the scheduler cannot be reached. Shared by sweep and explore."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise FormationError("--scheduler needs Dask distributed: pip install "
                             "'sumo-formation[dask]'") from None
    try:
        client = Client(address, timeout="30s")
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: a bad address
        raise FormationError(f"--scheduler {address}: cannot connect: {exc}") from None
    try:
        yield client, as_completed
    finally:
        client.close()


def _run_dask(dirs: list[Path], address: Any, done: Callable[[dict], None]) -> None:
    """Every case as a task of a Dask distributed cluster (``address``: a scheduler
    address, or a ``distributed`` cluster object)."""
    with dask_client(address) as (client, as_completed):
        futures = {client.submit(run_case_process, str(d), pure=False): d for d in dirs}
        try:
            for fut in as_completed(futures):
                d = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # the task itself failed (worker lost, ...)
                    rec = _collect(d, None)
                    rec["error"] = f"Dask: {_one_line(exc)}"[:500]
                    write_json(d / MARKER, rec)
                done(rec)
        except BaseException:
            client.cancel(list(futures))
            raise


@contextlib.contextmanager
def _lock(out: Path):
    """One sweep at a time in an output folder."""
    path = out / ".sweep.lock"
    fh = open(path, "w")
    try:
        try:
            import fcntl

            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX: no lock
            pass
        except OSError:
            raise FormationError(f"--out {out}: another sweep is running in it") from None
        yield
    finally:
        fh.close()


@dataclass
class SweepResult(Tables):
    """What a sweep did; the tables are in ``out``."""

    ran: int = 0
    skipped: int = 0
    wall_time_s: float = 0.0


def sweep(study: Study, out: str | Path, *, workers: int = 1, scheduler: Any = None,
          progress: Callable[[int, int, dict | None], None] | None = None,
          plots: bool = True) -> SweepResult:
    """Run every unfinished case of a study into ``out`` and write the tables.

    Parameters
    ----------
    study : Study
        From :func:`load_study`.
    out : path
        Output folder (created); a rerun into the same folder resumes.
    workers : int
        Local case processes at a time (ignored with ``scheduler``).
    scheduler : str or distributed cluster, optional
        Run the cases on this Dask cluster instead.
    progress : callable, optional
        ``progress(done, total, marker)`` after each case (marker None at the start).
    """
    start = time.perf_counter()
    out = Path(out)
    check_sweep_folder(study, out)
    out.mkdir(parents=True, exist_ok=True)
    (out / CASES_DIR).mkdir(exist_ok=True)
    cases = study.cases()
    with _lock(out):
        todo, skipped = [], 0
        for case in cases:
            d = out / CASES_DIR / case.id
            fp = study.fingerprint(case)
            rec = read_marker(d)
            if rec is not None and rec.get("status") == "finished" and rec.get("fingerprint") == fp:
                skipped += 1
                continue
            if d.exists():  # unfinished, failed or stale: start afresh
                shutil.rmtree(d)
            d.mkdir(parents=True)
            write_json(d / SPEC, {**study.spec(case), "fingerprint": fp})
            todo.append(d)
        total = len(cases)
        count = [skipped]
        if progress is not None:
            progress(skipped, total, None)

        def done(rec: dict) -> None:
            count[0] += 1
            if progress is not None:
                progress(count[0], total, rec)

        write_json(out / "study.json", _study_json(study, None))
        if todo:
            if scheduler is not None:
                _run_dask(todo, scheduler, done)
            else:
                _run_local(todo, max(int(workers), 1), done)
        tables = write_tables(study, out, plots=plots)
    result = SweepResult(**tables.__dict__, ran=len(todo), skipped=skipped,
                         wall_time_s=time.perf_counter() - start)
    write_json(out / "study.json", _study_json(study, result))
    return result


def check_sweep_folder(study: Study, out: Path) -> None:
    """Refuse (FormationError, one line) an ``out`` a sweep of this study would damage:
    a folder that holds another study's sweep (its finished cases would be deleted as
    stale) or files that no sweep wrote (cases.csv, a report of the user's). An empty or
    new folder, or this study's own sweep (resumed, or rerun after a change), is taken."""
    if not out.is_dir() or {p.name for p in out.iterdir()} <= {CASES_DIR, ".sweep.lock"}:
        return  # new, empty, or a sweep stopped before its study.json
    marker = out / "study.json"
    why = "no study.json"
    try:
        mine = json.loads(marker.read_text(encoding="utf-8"))
    except FileNotFoundError:
        mine = None
    except (OSError, ValueError) as exc:
        mine, why = None, f"its study.json cannot be read: {exc}"
    if marker.is_file() and mine is not None and not (isinstance(mine, dict) and "name" in mine):
        why = "its study.json is not a sweep's record"
    if not isinstance(mine, dict) or "name" not in mine:
        raise FormationError(f"--out {out}: holds files that are not a sweep's ({why}); a "
                             "sweep writes into a new or empty folder, or resumes its own")
    if mine.get("name") != study.name or mine.get("study_file") != str(study.source):
        raise FormationError(f"--out {out}: holds the sweep of study {mine.get('name')!r} "
                             f"({mine.get('study_file')}); sweeping {study.name!r} into it "
                             "would delete its cases: choose another folder")


def _study_json(study: Study, result: SweepResult | None) -> dict:
    from dataclasses import asdict

    data = {"name": study.name, "description": study.description,
            "study_file": str(study.source), "scenario": str(study.scenario),
            "set": list(study.overrides), "grid": {k: list(v) for k, v in study.grid},
            "seeds": list(study.seeds), "seed_key": study.seed_key,
            "variants": [v.to_dict() for v in study.variants],
            "comparisons": [list(c) for c in study.comparisons],
            "metrics": asdict(study.metrics),
            "plot_x": study.plot_x, "keep_fcd": study.keep_fcd}
    if study.selection is not None:  # --seeds / --grid / --variants (absent: the file's own)
        data["selection"] = study.selection.to_dict()
        data["dropped_comparisons"] = [list(c) for c in study.dropped]
    data["cases"] = [c.id for c in study.cases()]
    if result is not None:
        data["last_sweep"] = {"ran": result.ran, "skipped": result.skipped,
                              "finished": result.finished, "failed": result.failed,
                              "pending": result.pending,
                              "wall_time_s": round(result.wall_time_s, 3)}
    return jsonable(data)


def load_swept(out: str | Path, overrides: Iterable[str] = (),
               study_file: str | Path | None = None) -> Study:
    """The study a sweep into ``out`` ran, from its ``study.json``: its study file (or
    ``study_file``) with the sweep's own overrides, then ``overrides``, narrowed as the
    sweep's ``--seeds`` / ``--grid`` / ``--variants`` narrowed it (``selection``)."""
    from .spec import Selection, load_study

    path = Path(out) / "study.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormationError(f"{out}: not a sweep's output folder (no study.json)") from None
    except (OSError, ValueError) as exc:
        raise FormationError(f"{path}: cannot be read: {exc}") from None
    if not isinstance(data, dict):
        raise FormationError(f"{path}: not a sweep's study.json (not a JSON object)")
    source = study_file if study_file is not None else data.get("study_file")
    if source is None:
        raise FormationError(f"{path}: names no study_file")
    select = None
    if data.get("selection") is not None:
        try:
            select = Selection.from_dict(data["selection"])
        except (AttributeError, TypeError, ValueError) as exc:
            raise FormationError(f"{path}: selection: cannot be read ({exc})") from None
    study = load_study(source)
    swept = list(data.get("set", []))
    own = list(study.overrides)  # the study file's own set; the sweep's --set follow it
    extra = swept[len(own):] if swept[:len(own)] == own else swept
    if not extra and not overrides and select is None:
        return study
    try:
        return load_study(source, [*extra, *overrides], select=select)
    except FormationError as exc:
        if select is None or isinstance(exc, ScenarioError):
            raise
        raise FormationError(f"{path}: the sweep ran {select.describe()}, which {source} "
                             f"no longer has: {exc}") from None


def plot_swept(out: str | Path, dest: str | Path | None = None,
               overrides: Iterable[str] = ()) -> list[Path]:
    """The study's figures of a sweep's folder (those the sweep draws at its end, from the
    cases' markers) into ``dest`` (default ``out/plots``); the paths written."""
    out = Path(out)
    study = load_swept(out, overrides)
    cases = case_table(study, out)
    effects = effect_table(study, cases)
    return plot_study(study, cases, effects, Path(dest) if dest is not None else out / "plots")
