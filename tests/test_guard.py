"""A run keeps its record whatever happens to its process: SUMO dying under it (the CLI's
guarded child), Ctrl-C or SIGTERM in the warm-up, a second Ctrl-C while the outputs are
being written, Ctrl-C from a terminal (delivered to the whole process group)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation import cli
from sumo_formation.record import result as record_result
from sumo_formation.record import summary as record_summary
from sumo_formation.sumo import result as sumo_result

COSIM = ROOT / "scenarios" / "paper.toml"
#: 1 ms SUMO steps: a run long enough to signal at a chosen moment
SLOW = ["--set", "sumo.step_length_s=0.001"]


def start(out: Path, *sets: str, **kw) -> subprocess.Popen:
    args = [a for s in sets for a in ("--set", s)]
    return subprocess.Popen([sys.executable, "-m", "sumo_formation", "run", str(COSIM),
                             "--out", str(out), "--quiet", *SLOW, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc)."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def wait_for(cond, proc, what, timeout=240.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, f"the run ended before {what}: {proc.communicate()}"
        assert time.monotonic() < deadline, f"never {what}"
        time.sleep(0.05)


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.sumo
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGSEGV, signal.SIGKILL], ids=["segv", "kill"])
def test_sumo_dying_ends_as_a_failed_run_with_its_record(tmp_path, sig):
    out = tmp_path / "out"
    proc = start(out, "sumo.warmup_s=5.0", "simulation.stream=true")
    part = out / ".vehicles.csv.part"
    # a streamed record that has handed lines to the OS (record.sinks.SYNC_S: every second)
    wait_for(lambda: part.exists() and part.stat().st_size > 5_000, proc, "synced")
    kids = children(proc.pid)
    assert len(kids) == 1  # the guarded child runs SUMO (libsumo) and the controller
    os.kill(kids[0], sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    line = one_line(err)
    assert signal.Signals(sig).name in line and "died" in line and str(out) in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert summary["fault"]["name"] == signal.Signals(sig).name
    assert summary["fault"]["phase"] == "formation"
    assert 0 < summary["fault"]["time_s"] < 50
    assert f"t = {summary['fault']['time_s']:.3f} s" in summary["message"]
    assert summary["scenario"]["name"] == "paper"
    # the streamed files kept up to their last complete line, under their own names
    assert not list(out.glob(".*.part"))
    veh = pd.read_csv(out / "vehicles.csv")
    # at least one whole sample (the wait above: the first lines handed to the OS)
    assert len(veh) >= 4 and len(veh) % 4 == 0
    assert not veh.isna().any().any()
    assert veh.time_s.max() <= summary["fault"]["time_s"] + 1e-9
    assert (out / "sumo" / "routes.rou.xml").is_file()
    # triggers.csv of the kept record, and the summary's steps are that record's
    assert summary["simulated_time_s"] == pytest.approx(veh.time_s.max(), abs=1e-9)
    events = pd.read_csv(out / "events.csv")
    trig = pd.read_csv(out / "triggers.csv").set_index(["vehicle", "axis"])
    for (vid, axis), n in events[events.time_s < veh.time_s.max()].groupby(
            ["vehicle", "axis"]).size().items():
        assert trig.triggers[vid, axis] == n
    assert "triggers.csv" in line


@pytest.mark.sumo
def test_a_dead_runs_folder_can_be_plotted(tmp_path, capsys):
    out = tmp_path / "out"
    proc = start(out, "sumo.warmup_s=5.0", "simulation.stream=true")
    part = out / ".vehicles.csv.part"
    wait_for(lambda: part.exists() and part.stat().st_size > 5_000, proc, "synced")
    os.kill(children(proc.pid)[0], signal.SIGKILL)
    proc.communicate(timeout=120)
    assert proc.returncode == 1
    assert cli.main(["plot", str(out)]) == 0
    assert (out / "figures" / "tracking.png").is_file()
    assert (out / "figures" / "trigger_table.md").is_file()


@pytest.mark.sumo
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupt_in_the_warmup_keeps_sumos_outputs_and_a_summary(tmp_path, sig):
    out = tmp_path / "out"
    proc = start(out, "sumo.warmup_s=100.0")  # 100 000 SUMO steps of warm-up
    fcd = out / "sumo" / "fcd.xml"
    wait_for(lambda: fcd.exists() and fcd.stat().st_size > 50_000, proc, "warming up")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert summary["phase"] == "warm-up"
    assert 0 < summary["sumo_time_s"] < 100
    assert "warm-up" in summary["message"] and f"{summary['sumo_time_s']:.3f}" in summary["message"]
    root = ET.parse(fcd).getroot()  # SUMO was closed: its outputs are whole
    assert root.tag == "fcd-export" and len(root) > 0
    assert ET.parse(out / "sumo" / "tripinfo.xml").getroot() is not None
    # nothing sampled: every table there with its header and no row
    from sumo_formation.record.columns import EVENT_COLUMNS, VEHICLE_COLUMNS

    assert (out / "vehicles.csv").read_text() == ",".join(VEHICLE_COLUMNS) + "\n"
    assert (out / "events.csv").read_text() == ",".join(EVENT_COLUMNS) + "\n"
    assert (out / "triggers.csv").read_text().count("\n") == 1


@pytest.mark.sumo
def test_ctrl_c_from_a_terminal_reaches_parent_and_child_once_each(tmp_path):
    """A terminal's Ctrl-C signals the whole foreground process group: the guarded child
    gets it twice (its own and the parent's forwarded one); the second is held."""
    out = tmp_path / "out"
    proc = start(out, "sumo.warmup_s=5.0", "simulation.stream=true", start_new_session=True)
    part = out / ".vehicles.csv.part"
    wait_for(lambda: part.exists() and part.stat().st_size > 5_000, proc, "synced")
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "sumo" in summary
    assert pd.read_csv(out / "vehicles.csv").time_s.max() > 0
    assert (out / "flow.csv").is_file() and not list(out.glob(".*.part"))


def _signalling(module, monkeypatch, calls):
    original = module.atomic_write

    def write(path, fn):
        calls.append(path.name)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, again and again, while saving
        return original(path, fn)

    monkeypatch.setattr(module, "atomic_write", write)


def test_second_ctrl_c_while_writing_loses_nothing_standalone(tmp_path, monkeypatch, capsys):
    calls: list[str] = []
    _signalling(record_result, monkeypatch, calls)
    _signalling(record_summary, monkeypatch, calls)
    out = tmp_path / "out"
    code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "simulation.duration_s=2.0"])
    assert code == 130
    assert "triggers.csv" in calls and "summary.json" in calls
    line = one_line(capsys.readouterr().err)
    assert "while the outputs were being written" in line and "completely" in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished"  # the run itself was not interrupted
    assert pd.read_csv(out / "vehicles.csv").time_s.max() == 2.0
    assert (out / "triggers.csv").is_file() and (out / "events.csv").is_file()


@pytest.mark.sumo
def test_ctrl_c_while_writing_a_cosimulation_loses_nothing(tmp_path, monkeypatch, capfd):
    calls: list[str] = []
    _signalling(record_result, monkeypatch, calls)
    _signalling(record_summary, monkeypatch, calls)
    _signalling(sumo_result, monkeypatch, calls)
    out = tmp_path / "out"
    code = cli.main(["run", str(COSIM), "--out", str(out), "--quiet",
                     "--set", "sumo.warmup_s=5.0", "--set", "simulation.duration_s=5.0",
                     "--set", "simulation.stream=true"])
    assert code == 130
    line = one_line(capfd.readouterr().err)
    assert "while the outputs were being written" in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished" and "sumo" in summary and "timing" in summary
    for name in ("vehicles.csv", "events.csv", "spacing.csv", "flow.csv", "traffic.csv",
                 "triggers.csv"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*.part"))


@pytest.mark.parametrize("text", [b"", b"no newline", b"a,b\n", b"a,b\n1,2\n3,", b"h\n" + b"x" * 70_000,
                                  b"h\n" + b"1,2\n" * 20_000 + b"3,4"],
                         ids=["empty", "no-newline", "whole", "cut", "long-cut", "many-lines"])
def test_keep_streamed_cuts_after_the_last_complete_line(tmp_path, text):
    from sumo_formation.cli import guard

    (tmp_path / ".vehicles.csv.part").write_bytes(text)
    assert guard.keep_streamed(tmp_path) == ["vehicles.csv"]
    kept = (tmp_path / "vehicles.csv").read_bytes()
    assert kept == text[:text.rfind(b"\n") + 1]
    assert not list(tmp_path.glob(".*.part"))


@pytest.mark.sumo
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_formations_in_the_demand_stream_and_keep_their_record_when_sumo_dies(tmp_path):
    """simulation.stream = true was refused for [formations] (their books in memory), so
    a SUMO crash lost their vehicles.csv: it now streams, byte-identical to the in-memory
    record, and a dead run keeps it up to its last complete line."""
    motorway = ROOT / "scenarios" / "motorway.toml"
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sumo_formation", "run", str(motorway),
                             "--out", str(out), "--quiet", "--set", "sumo.warmup_s=5.0",
                             "--set", "simulation.stream=true", "--set",
                             "sumo.step_length_s=0.01"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = out / ".vehicles.csv.part"
    wait_for(lambda: part.exists() and part.stat().st_size > 20_000, proc, "streamed")
    os.kill(children(proc.pid)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "SIGKILL" in one_line(err) and "vehicles.csv" in err
    assert json.loads((out / "summary.json").read_text())["status"] == "failed"
    veh = pd.read_csv(out / "vehicles.csv")
    assert len(veh) >= 4 and not veh.isna().any().any() and not list(out.glob(".*.part"))
