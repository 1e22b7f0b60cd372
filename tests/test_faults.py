"""Faults during a run: each ends with summary.json saying failed or interrupted, why and
when, every CSV complete up to its last sample, and a non-zero exit code."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation import cli, load
from sumo_formation.record import sinks
from sumo_formation.sumo.cosim import run_cosim
from sumo_formation.sumo import SumoStepError
from sumo_formation.sumo import actuator as act
from sumo_formation.sumo.formations import placed

COSIM = ROOT / "scenarios" / "paper.toml"
SHORT = ["sumo.warmup_s=10.0", "simulation.duration_s=20.0"]


def assert_complete(out, status, words, finite=True):
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == status
    for w in words:
        assert w in summary["message"], summary["message"]
    veh = pd.read_csv(out / "vehicles.csv")
    cols = veh.columns if finite else ["time_s", "vehicle", "x_m", "y_m"]
    assert not veh[cols].isna().any().any()  # no half line, no unrecorded sample
    assert len(veh) % 4 == 0
    return summary, veh


@pytest.mark.sumo
def test_sumo_removes_a_formation_vehicle(tmp_path, monkeypatch):
    original = placed.PlacedFormation.step

    def step(self):
        if self.sumo_steps == 50:
            self.conn.vehicle.remove("AV3")  # as SUMO would after a teleport or a collision
        return original(self)

    monkeypatch.setattr(placed.PlacedFormation, "step", step)
    res = run_cosim(load(COSIM, SHORT), tmp_path)
    res.write(tmp_path)
    summary, veh = assert_complete(tmp_path, "failed", ["AV3", "removed", "t = 5.0"])
    assert veh.time_s.max() == pytest.approx(5.0, abs=0.011)


@pytest.mark.sumo
def test_a_position_on_no_lane_never_reaches_sumo(tmp_path, monkeypatch):
    """A formation vehicle's state 40 m to the side of the road (as a ramp member was put
    on a real interchange, where SUMO died of signal 11): the run stops before SUMO is
    asked, naming the vehicle and where, with its record; no moveToXY was sent for it."""
    from sumo_formation.simulation import Simulation

    original = Simulation.advance
    sent = []
    place = act.FormationActuator.place

    def advance(self, n_steps, prefetch=False):
        out = original(self, n_steps, prefetch=prefetch)
        if self.k >= 2_000:
            self.ps.x[1, 1] += 40.0  # AV2 far off the road's left edge
        return out

    def spy(self, x, y, *a):
        sent.append(float(y[1]))
        return place(self, x, y, *a)

    monkeypatch.setattr(Simulation, "advance", advance)
    monkeypatch.setattr(act.FormationActuator, "place", spy)
    res = run_cosim(load(COSIM, SHORT), tmp_path)
    res.write(tmp_path)
    assert_complete(tmp_path, "failed", ["AV2 would be placed at route position",
                                         "more than 1 m beyond every lane open to it",
                                         "before SUMO is asked"])
    assert len(sent) == 19  # the places before the 20th SUMO step's, none after


@pytest.mark.sumo
def test_move_to_xy_failure(tmp_path, monkeypatch):
    original = act.FormationActuator.place
    calls = {"n": 0}

    def place(self, *a):
        calls["n"] += 1
        if calls["n"] == 30:
            raise SumoStepError("SUMO moveToXY('AV1',) failed: simulated")
        return original(self, *a)

    monkeypatch.setattr(act.FormationActuator, "place", place)
    res = run_cosim(load(COSIM, SHORT), tmp_path)
    res.write(tmp_path)
    assert_complete(tmp_path, "failed", ["moveToXY", "simulated", "t = 3.0"])


@pytest.mark.sumo
@pytest.mark.parametrize("scenario", ["paper.toml", "motorway.toml"])
@pytest.mark.parametrize("fault", ["step-error", "ctrl-c"])
def test_a_fault_in_the_warmup_keeps_sumos_record(tmp_path, monkeypatch, capfd, scenario,
                                                  fault):
    """A SUMO step that fails, or Ctrl-C, in the warm-up: exit 1 or 130 with SUMO's
    outputs and a summary saying when, with one formation or formations in the demand
    (the latter exited 2 as if its input were bad and removed the whole folder)."""
    from sumo_formation.sumo import session as ses

    original = ses.SumoSession.step

    def step(self):
        if self._steps == 50:
            if fault == "ctrl-c":
                os.kill(os.getpid(), signal.SIGINT)
            else:
                raise SumoStepError("SUMO step 51 failed: simulated")
        return original(self)

    monkeypatch.setattr(ses.SumoSession, "step", step)
    out = tmp_path / "out"
    code = cli.main(["run", str(ROOT / "scenarios" / scenario), "--out", str(out), "--quiet",
                     "--set", "sumo.warmup_s=20.0", "--set", "simulation.duration_s=30.0"])
    err = capfd.readouterr().err
    assert code == (130 if fault == "ctrl-c" else 1), err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == ("interrupted" if fault == "ctrl-c" else "failed")
    assert summary["phase"] == "warm-up"
    # 50 steps done: the signal is taken before step 51 (at its safe point), the error
    # is step 51's own
    at = 5.0
    assert summary["sumo_time_s"] == pytest.approx(at, abs=1e-9), summary
    assert f"SUMO time {at:.3f} s" in summary["message"], summary["message"]
    for name in ("fcd.xml", "tripinfo.xml", "e1.xml"):  # SUMO was closed: whole files
        assert ET.parse(out / "sumo" / name).getroot() is not None, name
    # nothing sampled: every table there with its header and no row
    from sumo_formation.record.columns import EVENT_COLUMNS, VEHICLE_COLUMNS
    from sumo_formation.sumo.formations import plan

    tables = ({"formations.csv": plan.FORMATION_COLUMNS, "vehicles.csv": plan.VEHICLE_COLUMNS,
               "triggers.csv": plan.TRIGGER_COLUMNS} if scenario == "motorway.toml" else
              {"vehicles.csv": VEHICLE_COLUMNS, "events.csv": EVENT_COLUMNS})
    for name, columns in tables.items():
        assert (out / name).read_text() == ",".join(columns) + "\n", name


@pytest.mark.sumo
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupted_run_keeps_its_outputs(tmp_path, sig):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sumo_formation", "run", str(COSIM),
                             "--out", str(out), "--set", "sumo.warmup_s=2.0",
                             # 1 ms SUMO steps: a run of about a minute to interrupt
                             "--set", "sumo.step_length_s=0.001",
                             # streamed: .vehicles.csv.part appears when the formation
                             # enters, whatever the machine's speed
                             "--set", "simulation.stream=true"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240.0
    part = out / ".vehicles.csv.part"

    def stepping() -> bool:
        # a sample on disk: the formation's steps run (on a fresh clone the first ones
        # wait for numba to compile the kernel, as long as the sleep below)
        with contextlib.suppress(FileNotFoundError), open(part) as f:
            return len(f.readlines()) > 1
        return False

    while not stepping() and proc.poll() is None:
        assert time.monotonic() < deadline, "the formation never entered"
        time.sleep(0.1)
    time.sleep(2.0)  # into the formation's steps (some 10 s of them at 1 ms)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    summary, veh = assert_complete(out, "interrupted", ["interrupted at t ="])
    assert 0 < veh.time_s.max() < 50.0


def test_disk_full_leaves_no_half_file(tmp_path, monkeypatch, capsys):
    original = sinks.atomic_write

    def full(path, write):
        if path.name == "vehicles.csv":
            with open(path.parent / f".{path.name}.tmp", "w") as f:  # partially written
                f.write("time_s,vehicle\n0.0,AV")
            (path.parent / f".{path.name}.tmp").unlink()
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(path, write)

    monkeypatch.setattr(sinks, "atomic_write", full)
    out = tmp_path / "out"
    code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "simulation.duration_s=1.0"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0]
    assert not (out / "vehicles.csv").exists()
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_output_folder_that_cannot_be_created(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = cli.main(["run", str(PAPER), "--out", str(blocker / "sub"), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot create" in err[0]


def test_non_empty_output_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "vehicles.csv").write_text("an earlier run\n")
    assert cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "simulation.duration_s=0.5"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "vehicles.csv").read_text() == "an earlier run\n"  # untouched
    assert cli.main(["run", str(PAPER), "--out", str(out), "--quiet", "--overwrite",
                     "--set", "simulation.duration_s=0.5"]) == 0
    assert pd.read_csv(out / "vehicles.csv").time_s.max() == 0.5


@pytest.mark.sumo
def test_same_scenario_and_seed_give_byte_identical_csv(tmp_path):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        assert cli.main(["run", str(COSIM), "--out", str(out), "--quiet"] +
                        sum((["--set", s] for s in SHORT), [])) == 0
        outs.append(out)
    names = sorted(p.name for p in outs[0].glob("*.csv"))
    assert len(names) >= 10
    for name in names:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_non_finite_state_stops_the_run(tmp_path):
    out = tmp_path / "out"
    # an absurd adaptation gain makes the RBF weights overflow within a second
    code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "controller.s=1e300", "--set", "simulation.duration_s=5.0"])
    assert code == 1
    # the law itself went non-finite first: its columns say so, the rest is complete
    summary, veh = assert_complete(out, "failed", ["non-finite state", "at t ="], finite=False)
    assert veh.time_s.max() < 5.0
    # the setting 'continue' records it and goes on
    out2 = tmp_path / "out2"
    assert cli.main(["run", str(PAPER), "--out", str(out2), "--quiet",
                     "--set", "controller.s=1e300", "--set", "simulation.duration_s=5.0",
                     "--set", "simulation.on_nonfinite=\"continue\""]) == 0


def test_barrier_violation_record_or_stop(tmp_path):
    sets = ["--set", "controller.sigma2=0.5", "--set", "simulation.duration_s=5.0"]
    out = tmp_path / "rec"
    assert cli.main(["run", str(PAPER), "--out", str(out), "--quiet"] + sets) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["metrics"]["barrier_violations"]["steps"] > 0
    out2 = tmp_path / "stop"
    assert cli.main(["run", str(PAPER), "--out", str(out2), "--quiet", "--set",
                     "simulation.on_barrier=\"stop\""] + sets) == 1
    assert_complete(out2, "failed", ["barrier violated"])


def test_a_full_disk_in_a_sweep_or_an_explore_is_one_line(tmp_path, monkeypatch, capsys):
    """A sweep's or an explore's writer meeting a full disk ended in a traceback; the
    files written before stay whole (every writer replaces its file atomically)."""
    import os

    from sumo_formation import fileio

    real = os.fdopen

    def full_fdopen(fd, *a, **kw):
        f = real(fd, *a, **kw)

        class Full:
            def __enter__(self):
                return self

            def __exit__(self, *exc):
                f.close()

            def write(self, text):
                raise OSError(errno.ENOSPC, "No space left on device")

        return Full()

    monkeypatch.setattr(fileio.os, "fdopen", full_fdopen)
    study = ROOT / "scenarios" / "study-channel.toml"
    code = cli.main(["sweep", str(study), "--out", str(tmp_path / "sw"), "--quiet",
                     "--seeds", "0", "--variants", "dynamic"])
    text = capsys.readouterr().err
    err = [line for line in text.splitlines() if " error: " in line]
    assert code == 1 and len(err) == 1 and "Traceback" not in text, text
    assert err[0].startswith(f"sumo-formation: error: {tmp_path / 'sw'}")  # the file named
    assert err[0].endswith(".json: No space left on device")
    assert not [p for p in (tmp_path / "sw").rglob("*.tmp")]
    explore = ROOT / "scenarios" / "explore-paper.toml"
    code = cli.main(["explore", str(explore), "--out", str(tmp_path / "ex"), "--quiet"])
    text = capsys.readouterr().err
    err = [line for line in text.splitlines() if " error: " in line]
    assert code == 1 and len(err) == 1 and "Traceback" not in text, text
    assert err[0].startswith(f"sumo-formation: error: {tmp_path / 'ex'}")
    assert err[0].endswith(": No space left on device")


def test_a_full_disk_after_the_record_costs_the_figures_only(tmp_path, monkeypatch, capsys):
    """With --plot the figures come after summary.json: a full disk then is a warning
    naming the figure, the run's record stays complete and the exit code is the run's."""
    from sumo_formation.plots import write as plot_write

    def full(path, write):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(plot_write, "atomic_save", full)
    out = tmp_path / "out"
    code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet", "--plot",
                     "--set", "simulation.duration_s=0.5"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "warning: --plot: cannot write " in err and "No space left on device" in err
    assert "(the run's record is complete)" in err and "Traceback" not in err
    assert json.loads((out / "summary.json").read_text())["status"] == "finished"
