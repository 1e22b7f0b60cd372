"""The study's case workers (study/runner.py): cases forked one after another from a
worker that imported everything once. A case killed in the middle costs that case only
(the worker runs the next one), a dead worker answers None (the runner replaces it), and
a case run by a worker writes the same bytes as one run in a fresh process."""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
from pathlib import Path

import pytest

from sumo_formation import study as st
from sumo_formation.study import runner
from sumo_formation.study.layout import MARKER, SPEC, read_marker, write_json
from test_study import write_study

pytestmark = [pytest.mark.sumo,
              pytest.mark.skipif(not hasattr(os, "fork") or not Path("/proc").is_dir(),
                                 reason="case workers fork; the test reads /proc")]


def prepared(tmp_path: Path, name: str) -> list[Path]:
    path = write_study(tmp_path, name, variants='["formation"]',
                       grid='"traffic.demand_vph" = [800.0, 1600.0]')
    study = st.load_study(path)
    dirs = []
    for case in study.cases():
        d = tmp_path / "out" / "cases" / case.id
        d.mkdir(parents=True)
        write_json(d / SPEC, {**study.spec(case), "fingerprint": study.fingerprint(case)})
        dirs.append(d)
    return dirs


def children(pid: int) -> list[int]:
    """Processes forked from ``pid`` (its children with its command line)."""
    own = (Path("/proc") / str(pid) / "cmdline").read_bytes()
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                fields = (p / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and (p / "cmdline").read_bytes() == own:
                out.append(int(p.name))
    return out


def test_a_killed_case_costs_that_case_and_the_worker_runs_the_next(tmp_path):
    first, second = prepared(tmp_path, "crash")
    worker = runner.CaseWorker(first.parent)
    try:
        worker.send(first)
        deadline = time.time() + 60
        kids = []
        while not kids and time.time() < deadline:
            kids = children(worker.proc.pid)
            time.sleep(0.02)
        assert kids, "the worker forked no case process"
        time.sleep(0.1)  # inside the case (a short one: a case can end within 0.5 s)
        os.kill(kids[0], signal.SIGKILL)
        code = worker.answer()
        assert code == -signal.SIGKILL
        rec = runner._collect(first, code)
        assert rec["status"] == "failed" and "code -9" in rec["error"]
        assert worker.alive()
        assert worker.run(second) == 0
        assert read_marker(second)["status"] == "finished"
        assert read_marker(second)["pid"] != worker.proc.pid  # a process of its own
    finally:
        worker.stop()
    assert not worker.alive()


def test_a_dead_worker_answers_none(tmp_path):
    first, _ = prepared(tmp_path, "dead")
    worker = runner.CaseWorker(first.parent)
    try:
        worker.send(first)
        time.sleep(1.0)
        worker.proc.kill()
        assert worker.answer() is None
        assert runner._collect(first, None)["status"] == "failed"
    finally:
        worker.stop()


def test_a_case_from_a_worker_is_byte_identical_to_a_fresh_process(tmp_path):
    case, _ = prepared(tmp_path, "same")
    fresh = tmp_path / "fresh" / "cases" / case.name
    fresh.mkdir(parents=True)
    shutil.copy(case / SPEC, fresh / SPEC)
    assert runner.run_case_process(str(fresh), fresh=True)["status"] == "finished"
    assert runner.run_case_process(str(case))["status"] == "finished"  # a pooled worker
    files = sorted(p.relative_to(fresh) for p in fresh.rglob("*.csv"))
    assert files and files == sorted(p.relative_to(case) for p in case.rglob("*.csv"))
    for f in files:
        assert (case / f).read_bytes() == (fresh / f).read_bytes(), f
    a, b = (json.loads((d / MARKER).read_text()) for d in (case, fresh))
    for k in ("pid", "wall_time_s"):
        a.pop(k), b.pop(k)
    assert a == b


def test_a_pooled_worker_ends_with_the_process_that_pooled_it(tmp_path):
    import subprocess
    import sys

    case, _ = prepared(tmp_path, "atexit")
    script = ("import sys\n"
              "from sumo_formation.study import runner\n"
              "assert runner.run_case_process(sys.argv[1])['status'] == 'finished'\n"
              "print(runner._POOL[0].proc.pid)\n")
    proc = subprocess.run([sys.executable, "-c", script, str(case)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    pid = int(proc.stdout.split()[-1])
    # ended and reaped at the pooling process's exit, not half a second later when its
    # parent watch would notice
    assert not Path(f"/proc/{pid}").exists()
