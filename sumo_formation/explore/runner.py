"""Running an explore file's candidates: in batches, on N local worker processes or as
tasks of a Dask distributed cluster, resuming what a rerun finds done.

The candidates are cut into batches of ``batch`` (the explore file); each batch runs in
one process, candidate after candidate on the compiled kernel (the kernel is compiled or
loaded from numba's cache once a process). Batches cannot share one kernel call: the
kernel takes one set of law and trigger constants a run, and candidates differ in those.
A finished batch is written to ``DIR/results/<time>-<first id>.json`` (atomically) as it
comes:
a rerun into the same ``DIR`` reads those files and runs only the candidates without a
finished result for the same inputs (:meth:`ExploreSpec.fingerprint`: the candidate's
resolved scenario and the measure settings). At the end ``candidates.csv``,
``pareto.csv``, the figures and ``report.md`` are written (:mod:`.report`).

The local processes and the Dask client follow ``sumo-formation sweep``
(:mod:`sumo_formation.study.runner`): the same thread settings a process
(:data:`~sumo_formation.study.runner.CHILD_ENV`), the same lock on the output folder,
the same errors for a cluster that cannot be reached.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import FormationError
from ..study.layout import jsonable, write_json
from ..study.runner import CHILD_ENV, _lock, dask_client
from .measure import run_batch
from .spec import Candidate, ExploreSpec

RESULTS_DIR = "results"


def _init_worker() -> None:
    """A local worker process: one thread per numerical library (as a sweep's case)."""
    os.environ.update(CHILD_ENV)


@dataclass
class ExploreResult:
    """What an explore did; the tables are in ``out``."""

    total: int = 0
    ran: int = 0
    skipped: int = 0  # a finished result found in the folder
    same: int = 0  # the same resolved scenario as a candidate run now (one run for both)
    failed: int = 0
    wall_time_s: float = 0.0
    run_time_s: float = 0.0  # the batches' own time (from the first to the last result)
    files: list[str] = field(default_factory=list)


def read_results(out: Path) -> dict[str, dict]:
    """Every recorded candidate row in ``out/results``, by its fingerprint (the later file
    wins)."""
    rows: dict[str, dict] = {}
    folder = out / RESULTS_DIR
    if not folder.is_dir():
        return rows
    for path in sorted(folder.glob("*.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue  # a torn file: its candidates run again
        found = data.get("rows") if isinstance(data, dict) else None
        for row in found if isinstance(found, list) else ():
            # a row that is not a finished candidate's whole record (a damaged file's)
            # is left out: its candidate runs again
            if (isinstance(row, dict) and isinstance(row.get("fingerprint"), str)
                    and (row.get("status") != "finished" or _complete(row))):
                rows[row["fingerprint"]] = row
    return rows


def _complete(row: dict) -> bool:
    """Whether a finished row holds every measured column (explore.measure)."""
    from .measure import COLUMNS_DOC

    return all(k in row for k in COLUMNS_DOC)


def _task(spec: ExploreSpec, batch: list[Candidate]) -> tuple[str, list[dict], dict]:
    payload = [{"id": c.id, "marker": c.marker, "overrides": list(c.overrides),
                "keys": dict(c.keys), "fingerprint": spec.fingerprint(c)} for c in batch]
    ref = dict(spec.reference[0][1]) if spec.reference else None
    return str(spec.scenario), payload, {"settle_s": spec.settle_s, "reference": ref}


def _run_local(tasks, workers: int, done: Callable[[list[dict]], None]) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # a clean interpreter: no state forked from the caller
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
    try:
        pending = {pool.submit(run_batch, path, batch, kw["settle_s"], kw["reference"])
                   for path, batch, kw in tasks}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(fut.result())
    except BaseException:
        # the workers, taken before shutdown() forgets them (its _processes is then None)
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:  # stop what runs now
            with contextlib.suppress(Exception):
                proc.terminate()
        raise
    pool.shutdown(wait=True)


def _run_dask(tasks, address: Any, done: Callable[[list[dict]], None]) -> None:
    with dask_client(address) as (client, as_completed):
        futures = [client.submit(run_batch, path, batch, kw["settle_s"], kw["reference"],
                                 pure=False) for path, batch, kw in tasks]
        try:
            for fut in as_completed(futures):
                try:
                    rows = fut.result()
                except Exception as exc:  # the task itself failed (worker lost, ...)
                    raise FormationError(f"Dask: a batch failed: {exc}") from None
                done(rows)
        except BaseException:
            client.cancel(futures)
            raise


def explore(spec: ExploreSpec, out: str | Path, *, workers: int = 1, scheduler: Any = None,
            progress: Callable[[int, int, list[dict] | None], None] | None = None,
            plots: bool = True) -> ExploreResult:
    """Run every candidate (and marker) of ``spec`` not yet done in ``out``, then write
    the tables, figures and report.

    ``progress(done, total, rows)`` is called after each batch (rows None at the start).
    """
    from .report import write_outputs

    start = time.perf_counter()
    out = Path(out)
    if (out.is_dir() and not {p.name for p in out.iterdir()} <= {RESULTS_DIR, ".sweep.lock"}
            and not (out / "explore.json").is_file()):
        raise FormationError(f"--out {out}: holds files that are not an explore's (no "
                             "explore.json); explore writes into a new or empty folder, or "
                             "resumes its own")
    out.mkdir(parents=True, exist_ok=True)
    (out / RESULTS_DIR).mkdir(exist_ok=True)
    cands = spec.markers() + spec.candidates()
    fps = {c.id: spec.fingerprint(c) for c in cands}
    res = ExploreResult(total=len(cands))
    with _lock(out):
        have = read_results(out)
        todo, queued = [], set()
        for c in cands:  # a scenario once, however many candidates resolve to it
            if have.get(fps[c.id], {}).get("status") == "finished":
                res.skipped += 1
            elif fps[c.id] in queued:
                res.same += 1
            else:
                todo.append(c)
                queued.add(fps[c.id])
        info = {**spec.to_dict(), "candidates": len(cands) - len(spec.markers()),
                "markers": [c.id for c in spec.markers()]}
        write_json(out / "explore.json", jsonable(info))
        count = [res.skipped + res.same]
        if progress is not None:
            progress(count[0], res.total, None)
        tasks = [_task(spec, todo[i:i + spec.batch]) for i in range(0, len(todo), spec.batch)]
        t_run = time.perf_counter()

        def done(rows: list[dict]) -> None:
            name = f"{time.time_ns()}-{rows[0]['id'] if rows else 'empty'}"  # later wins
            write_json(out / RESULTS_DIR / f"{name}.json", jsonable({"rows": rows}))
            count[0] += len(rows)
            res.ran += len(rows)
            if progress is not None:
                progress(count[0], res.total, rows)

        if tasks:
            if scheduler is not None:
                _run_dask(tasks, scheduler, done)
            else:
                _run_local(tasks, max(int(workers), 1), done)
        res.run_time_s = time.perf_counter() - t_run
        have = read_results(out)
        rows = [{**have[fps[c.id]], "id": c.id, "marker": c.marker, "keys": dict(c.keys)}
                if fps[c.id] in have else
                {"id": c.id, "marker": c.marker, "keys": dict(c.keys), "status": "pending"}
                for c in cands]
        res.failed = sum(r.get("status") not in ("finished", "pending") for r in rows)
        res.wall_time_s = time.perf_counter() - start
        res.files = write_outputs(spec, out, rows, res, plots=plots)
        res.wall_time_s = time.perf_counter() - start
        info["last_run"] = {k: getattr(res, k) for k in ("total", "ran", "skipped", "same",
                                                         "failed")}
        info["last_run"].update(run_time_s=round(res.run_time_s, 3),
                                wall_time_s=round(res.wall_time_s, 3))
        write_json(out / "explore.json", jsonable(info))
    return res
