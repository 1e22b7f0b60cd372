"""Running a study's cases: each in a fresh Python process, N at a time on this machine
or as tasks of a Dask distributed cluster, resuming what a rerun finds finished.

Each case runs in its own process (``python -m sumo_formation.study run-case CASE_DIR``:
libsumo allows one simulation per process, and a crash costs one case), N at a time
locally or, with a ``scheduler``, as tasks of a Dask distributed cluster (each task
starts the same process on its worker; the output folder must be on a file system the
workers share). A case writes its run folder ``DIR/cases/<case id>/`` and last its marker
``case.json`` (:mod:`~sumo_formation.study.layout`). A rerun skips cases whose marker says
finished for the same inputs (a fingerprint of the resolved scenario, the variant and the
metric settings) and redoes all others. At the end ``DIR/cases.csv``, ``DIR/effects.csv``,
``DIR/plots/*.png`` (:mod:`~sumo_formation.study.report`) and ``DIR/study.json`` are
written from the markers.

Progress is reported through the ``progress(done, total, marker)`` callback of
:func:`sweep`; drawing it is the caller's business (the command line draws a bar).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from ..errors import FormationError
from .layout import CASES_DIR, ERROR_FILE, LOG, MARKER, SPEC, jsonable, read_marker, write_json
from .report import Tables, write_tables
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
        vr = run_variant(var["kind"], sc, case_dir, native)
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


def run_case_process(case_dir: str, python: str | None = None) -> dict:
    """Run a case in a fresh Python process and wait; returns its marker. The task a
    Dask worker runs (importable, so the cluster pickles it by reference)."""
    case_dir = Path(case_dir)
    with open(case_dir / LOG, "wb") as log:
        proc = subprocess.run(_command(case_dir, python), stdout=log, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, env=child_env())
    return _collect(case_dir, proc.returncode)


# --------------------------------------------------------------------------- executors
def _run_local(dirs: list[Path], workers: int, done: Callable[[dict], None]) -> None:
    """At most ``workers`` case processes at a time, each case in a fresh process."""
    queue = list(dirs)
    running: dict[subprocess.Popen, tuple[Path, Any]] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                d = queue.pop(0)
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


def _run_dask(dirs: list[Path], address: Any, done: Callable[[dict], None]) -> None:
    """Every case as a task of a Dask distributed cluster (``address``: a scheduler
    address, or a ``distributed`` cluster object)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise FormationError("--scheduler needs Dask distributed: pip install "
                             "'sumo-formation[dask]'") from None
    try:
        client = Client(address, timeout="30s")
    except (OSError, TimeoutError) as exc:
        raise FormationError(f"--scheduler {address}: cannot connect: {exc}") from None
    try:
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
    finally:
        client.close()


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


def _study_json(study: Study, result: SweepResult | None) -> dict:
    from dataclasses import asdict

    data = {"name": study.name, "description": study.description,
            "study_file": str(study.source), "scenario": str(study.scenario),
            "set": list(study.overrides), "grid": {k: list(v) for k, v in study.grid},
            "seeds": list(study.seeds), "seed_key": study.seed_key,
            "variants": [v.to_dict() for v in study.variants],
            "comparisons": [list(c) for c in study.comparisons],
            "metrics": asdict(study.metrics),
            "plot_x": study.plot_x, "keep_fcd": study.keep_fcd,
            "cases": [c.id for c in study.cases()]}
    if result is not None:
        data["last_sweep"] = {"ran": result.ran, "skipped": result.skipped,
                              "finished": result.finished, "failed": result.failed,
                              "pending": result.pending,
                              "wall_time_s": round(result.wall_time_s, 3)}
    return jsonable(data)


def load_swept(out: str | Path, overrides: Iterable[str] = (),
               study_file: str | Path | None = None) -> Study:
    """The study a sweep into ``out`` ran, from its ``study.json``: its study file (or
    ``study_file``) with the sweep's own overrides, then ``overrides``."""
    from .spec import load_study

    path = Path(out) / "study.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormationError(f"{out}: not a sweep's output folder (no study.json)") from None
    except (OSError, ValueError) as exc:
        raise FormationError(f"{path}: cannot be read: {exc}") from None
    source = study_file if study_file is not None else data["study_file"]
    study = load_study(source)
    swept = list(data.get("set", []))
    own = list(study.overrides)  # the study file's own set; the sweep's --set follow it
    extra = swept[len(own):] if swept[:len(own)] == own else swept
    if not extra and not overrides:
        return study
    return load_study(source, [*extra, *overrides])
