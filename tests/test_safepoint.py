"""A signal stops a run between two steps (sumo_formation/safepoint.py), never inside a
place that turns ``KeyboardInterrupt`` into something else: numba compiling a kernel on a
fresh install (its first steps, before the cache exists) raised "no compiled object yet"
there and the interrupted run was recorded as failed, exit 1 (the CI's failure of
tests/test_faults.py's interrupt, reproduced with an empty NUMBA_CACHE_DIR)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation import cli, safepoint
from sumo_formation.simulation import Simulation

COSIM = ROOT / "scenarios" / "paper.toml"


def test_a_signal_outside_the_steps_acts_at_once():
    assert safepoint.ask(signal.SIGINT) is False
    assert safepoint.take() is None  # nothing noted
    safepoint.check()  # nothing noted: no raise


def test_a_signal_inside_is_taken_at_the_next_check_once():
    with safepoint.deferred():
        assert safepoint.ask(signal.SIGTERM) is True
        assert safepoint.ask(signal.SIGINT) is True  # the first one is kept
        with pytest.raises(KeyboardInterrupt):
            safepoint.check()
        safepoint.check()  # taken: no second raise
        assert safepoint.ask(signal.SIGINT) and safepoint.take() == signal.SIGINT
        assert safepoint.take() is None  # taken once


def test_a_block_left_by_an_error_forgets_the_signal():
    with pytest.raises(ValueError), safepoint.deferred():
        safepoint.ask(signal.SIGINT)
        raise ValueError("the run stopped anyway")
    assert safepoint.take() is None
    assert safepoint.ask(signal.SIGINT) is False  # outside again


def test_a_signal_in_the_last_step_is_left_to_the_caller():
    with safepoint.deferred():
        with safepoint.deferred():
            safepoint.ask(signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):  # the inner block ended normally: still noted
            safepoint.check()
        safepoint.ask(signal.SIGTERM)
    assert safepoint.take() == signal.SIGTERM  # the outer one too


def _converting(monkeypatch, cls, name, at: int):
    """``cls.name``'s ``at``-th call receives SIGINT inside a block that turns any
    exception into a RuntimeError, as numba's compiler does with a KeyboardInterrupt."""
    original = getattr(cls, name)
    calls = {"n": 0}

    def wrapped(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == at:
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler runs in here
            except BaseException as exc:  # noqa: BLE001 - the point of the test
                raise RuntimeError("no compiled object yet (simulated)") from exc
        return original(self, *a, **kw)

    monkeypatch.setattr(cls, name, wrapped)
    return calls


def test_ctrl_c_inside_a_converting_block_interrupts_a_standalone_run(tmp_path, monkeypatch,
                                                                       capsys):
    calls = _converting(monkeypatch, Simulation, "advance", at=3)
    out = tmp_path / "out"
    code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "simulation.duration_s=5.0"])
    err = capsys.readouterr().err
    assert calls["n"] >= 3
    assert code == 130, err
    assert "Traceback" not in err and "no compiled object" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted", summary.get("message")
    assert summary["message"].startswith("interrupted at t = ")
    veh = pd.read_csv(out / "vehicles.csv")
    assert 0 < veh.time_s.max() < 5.0  # stopped where it was, its record kept


@pytest.mark.sumo
def test_ctrl_c_inside_a_converting_block_interrupts_a_cosimulation(tmp_path, monkeypatch,
                                                                     capfd):
    from sumo_formation.sumo.formations.runtime import FormationListener

    # inside SUMO's step: the listener is called by simulationStep (the guarded child
    # forked from this process inherits the patch)
    _converting(monkeypatch, FormationListener, "_step", at=20)
    out = tmp_path / "out"
    code = cli.main(["run", str(COSIM), "--out", str(out), "--quiet",
                     "--set", "sumo.warmup_s=2.0", "--set", "simulation.duration_s=5.0"])
    err = capfd.readouterr().err
    assert code == 130, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted", summary.get("message")
    assert summary["message"].startswith("interrupted at t = ")
    assert "sumo" in summary and (out / "flow.csv").is_file()


def test_ctrl_c_in_the_last_step_keeps_the_finished_run(tmp_path, monkeypatch, capsys):
    original = Simulation.finish

    def finish(self):
        os.kill(os.getpid(), signal.SIGINT)  # noted: no step is left to take it
        return original(self)

    monkeypatch.setattr(Simulation, "finish", finish)
    out = tmp_path / "out"
    code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "simulation.duration_s=1.0"])
    assert code == 130
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "in the run's last step" in lines[0], lines
    assert "written completely" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished"
    assert pd.read_csv(out / "vehicles.csv").time_s.max() == 1.0


@pytest.mark.sumo
def test_ctrl_c_while_numba_compiles_the_kernel_is_an_interrupt(tmp_path):
    """The real thing: an empty numba cache, SIGINT as soon as the first sample is on disk
    (the kernel is compiled on the first step after it)."""
    out = tmp_path / "out"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    proc = subprocess.Popen([sys.executable, "-m", "sumo_formation", "run", str(COSIM),
                             "--out", str(out), "--set", "sumo.warmup_s=2.0",
                             "--set", "sumo.step_length_s=0.001",
                             "--set", "simulation.stream=true"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    part = out / ".vehicles.csv.part"
    deadline = time.monotonic() + 240.0

    def sampled() -> bool:
        with contextlib.suppress(FileNotFoundError), open(part) as f:
            return len(f.readlines()) > 1
        return False

    while not sampled() and proc.poll() is None:
        assert time.monotonic() < deadline, "the formation never entered"
        time.sleep(0.02)
    time.sleep(0.5)  # into the kernel's compile (1.5 s and more on a 2-core machine)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted", summary.get("message")
    assert summary["message"].startswith("interrupted at t = ")
    assert (out / "vehicles.csv").is_file() and not list(out.glob(".*.part"))
