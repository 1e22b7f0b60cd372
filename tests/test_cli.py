"""The command line as a user meets it: exit codes, one-line errors, the output files."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation.cli import main
from sumo_formation.record import TRIGGER_COLUMNS, VEHICLE_COLUMNS


def cli(*args):
    return subprocess.run([sys.executable, "-m", "sumo_formation", *args],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("override,key", [
    ("trigger.rho=1.5", "trigger.rho"),
    ("trigger.rho_bar=3.0", "trigger.rho_bar"),
    ("vehicles.0.mass_kg=-1.0", "vehicles.0.mass_kg"),
    ("plant.tau_s=0.0105", "plant.tau_s"),
    ("controller.typo=1", "controller.typo"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, override, key):
    out = tmp_path / "out"
    for cmd in (["validate", str(PAPER)], ["run", str(PAPER), "--out", str(out)]):
        proc = cli(*cmd, "--set", override)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr
        assert f": {key}: " in lines[0]
        assert proc.stdout == ""
    assert not out.exists()  # nothing written


def test_validate_ok():
    proc = cli("validate", str(PAPER))
    assert proc.returncode == 0 and "ok" in proc.stdout


def test_run_writes_complete_outputs(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(PAPER), "--out", str(out), "--quiet",
                 "--set", "simulation.duration_s=2.0"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["events.csv", "summary.json",
                                                     "triggers.csv", "vehicles.csv"]
    veh = pd.read_csv(out / "vehicles.csv")
    assert tuple(veh.columns) == VEHICLE_COLUMNS
    assert len(veh) == 4 * 201 and veh.time_s.iloc[-1] == 2.0
    # each of the three written at 4 decimals (fileio.CSV_DECIMALS): 3 half units
    assert (veh.err_x_m - (veh.x_m - veh.ref_x_m)).abs().max() < 1.5e-4 + 1e-9
    tr = pd.read_csv(out / "triggers.csv")
    assert tuple(tr.columns) == TRIGGER_COLUMNS
    assert list(tr.axis[:3]) == ["x", "y", "both"]
    ev = pd.read_csv(out / "events.csv")
    both = tr[tr.axis == "both"].set_index("vehicle").triggers
    assert (ev.groupby("vehicle").size() == both).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished"
    assert summary["scenario"]["controller"]["vm"] == 1.0
    assert summary["versions"]["numpy"]
    assert summary["simulated_time_s"] == 2.0


def test_no_progress_bar_when_not_a_terminal(tmp_path):
    proc = cli("run", str(PAPER), "--out", str(tmp_path / "o"), "--set", "simulation.duration_s=0.5")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # a pipe gets no progress bar
    assert "wrote" in proc.stdout
    quiet = cli("run", str(PAPER), "--out", str(tmp_path / "q"), "--quiet",
                "--set", "simulation.duration_s=0.5")
    assert quiet.stdout == "" and quiet.stderr == ""


def test_overwrite_refuses_a_folder_holding_what_no_run_wrote(tmp_path, capsys):
    """--overwrite replaces a run's outputs; a folder holding the user's own files (or a
    sumo/ folder that is not a run's) is refused, naming one, and left untouched."""
    from sumo_formation import cli

    for name in ("notes.txt", "sumo/their.net.xml", "figures/draft.svg"):
        out = tmp_path / name.replace("/", "_")
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text("mine\n")
        code = cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                         "--overwrite", "--set", "simulation.duration_s=0.1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert name.split("/")[0] in err[0] and "no run of sumo-formation wrote" in err[0]
        assert (out / name).read_text() == "mine\n"


def test_a_scenario_name_never_leaves_runs(tmp_path, monkeypatch):
    from sumo_formation import cli

    monkeypatch.chdir(tmp_path)
    for name, folder in (("../escaped", "_escaped"), ("/abs/x", "_abs_x"), ("ok-name", "ok-name")):
        code = cli.main(["run", str(PAPER), "--quiet", "--set", f'name="{name}"',
                         "--set", "simulation.duration_s=0.1"])
        assert code == 0
        assert (tmp_path / "runs" / folder / "summary.json").is_file()
    assert not (tmp_path / "escaped").exists() and not (tmp_path.parent / "escaped").exists()


def test_broken_pipe_is_no_traceback(monkeypatch, capsys):
    """A reader that goes away (``sumo-formation report DIR | head``) ends the command
    quietly, exit 0, instead of a BrokenPipeError traceback."""
    import sumo_formation.cli as cli

    def gone(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setitem(cli.COMMANDS, "report", gone)
    monkeypatch.setattr(cli, "_quiet_stdout", lambda: None)  # keep pytest's stdout
    assert cli.main(["report", "somewhere"]) == cli.EXIT_OK
    assert "Traceback" not in capsys.readouterr().err


def test_headline_rate_never_nan():
    from sumo_formation.cli.run import _pct

    assert _pct(float("nan")) == "n/a" and _pct(None) == "n/a"
    assert _pct(95.154) == "95.15 %"


@pytest.mark.parametrize("name", ["sumo", "vehicles.csv", "figures"])
def test_overwrite_never_follows_a_symlink(tmp_path, capsys, name):
    """--overwrite removed a run's outputs through a symlink planted in --out (rmtree of
    the folder it pointed to, or a traceback): a symlink is refused, what it points to
    kept."""
    from sumo_formation import cli

    out = tmp_path / "out"
    out.mkdir()
    target = tmp_path / "precious"
    target.mkdir()
    (target / "keep.txt").write_text("mine\n")
    (out / "summary.json").write_text("{}")
    (out / name).symlink_to(target)
    code = cli.main(["run", str(ROOT / "scenarios" / "paper-standalone.toml"), "--out",
                     str(out), "--overwrite", "--quiet", "--set", "simulation.duration_s=0.1"])
    assert code == 2
    assert f"holds '{name}', which no run of sumo-formation wrote" in capsys.readouterr().err
    assert (target / "keep.txt").read_text() == "mine\n" and (out / name).is_symlink()
