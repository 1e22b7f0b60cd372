"""The progress bar (cli/console.py: tqdm, steps weighted by their cost) and where it
goes: stderr on a terminal, nowhere else, never stdout."""

from __future__ import annotations

import io
import sys
import time
from pathlib import Path

import pytest

from sumo_formation.cli import main
from sumo_formation.cli.console import STEP_COST, Progress, run_phases

ROOT = Path(__file__).resolve().parent.parent
STANDALONE = ROOT / "scenarios" / "paper-standalone.toml"


def test_phase_weights_sum_to_the_whole():
    phases = run_phases(1200, 501, "formation")
    assert phases == (("warm-up", 1200, STEP_COST["warm-up"]),
                      ("formation", 501, STEP_COST["formation"]))
    bar = Progress("x", False, phases=phases)
    total = 1200 * STEP_COST["warm-up"] + 501 * STEP_COST["formation"]
    # the end of the warm-up: its share of the cost, not of the steps (70 %)
    assert bar.weighted(1200 / 1701) == pytest.approx(1200 * STEP_COST["warm-up"] / total)
    assert bar.weighted(1200 / 1701) < 0.25 < 1200 / 1701
    assert bar.weighted(0.0) == 0.0 and bar.weighted(1.0) == pytest.approx(1.0)
    # half the formation's steps: the warm-up's cost and half the formation's
    half = (1200 + 250.5) / 1701
    assert bar.weighted(half) == pytest.approx(
        (1200 * STEP_COST["warm-up"] + 250.5 * STEP_COST["formation"]) / total)
    fracs = [k / 1701 for k in range(0, 1702, 17)]
    shares = [bar.weighted(f) for f in fracs]
    assert shares == sorted(shares)  # never goes back
    assert Progress("x", False).weighted(0.3) == 0.3  # no phases: as given
    assert run_phases(0, 501, "traffic") == (("traffic", 501, STEP_COST["traffic"]),)


def test_silent_when_not_enabled(capsys):
    bar = Progress("quiet", False, phases=run_phases(10, 10, "formation"))
    for k in range(21):
        bar(k / 20)
    bar.count(3, 5)
    bar.newline()
    bar.close()
    out, err = capsys.readouterr()
    assert out == "" and err == ""


def test_on_a_terminal_it_shows_an_eta():
    stream = io.StringIO()
    bar = Progress("paper", True, phases=run_phases(100, 50, "formation"), file=stream,
                   mininterval=0.0)
    for k in range(0, 151, 10):
        bar(k / 150)
        time.sleep(0.03)
    text = stream.getvalue()
    bar.close()
    assert "paper" in text and "elapsed" in text
    etas = [part.split("ETA ")[1][:5] for part in text.split("\r") if "ETA " in part]
    assert any(e[:2].isdigit() for e in etas), etas  # a time, not "?"
    # the share shown at the end of the warm-up is its share of the cost: 100 of 550
    assert round(100 * bar.weighted(100 / 150)) == 18
    assert " 18%|" in text


def test_count_leaves_earlier_items_out_of_the_rate():
    stream = io.StringIO()
    bar = Progress("study", True, file=stream, smoothing=0.0)
    bar.count(8, 10)  # a resumed sweep: 8 done before this run
    time.sleep(0.25)
    bar.count(9, 10)
    fmt = bar.bar.format_dict
    bar.close()
    # one case in about 0.25 s: 4 per second, not 9 / 0.25 = 36
    assert fmt["initial"] == 8 and fmt["n"] == 9
    assert (fmt["n"] - fmt["initial"]) / fmt["elapsed"] < 8


def test_run_off_a_terminal_prints_no_bar(tmp_path, capfd):
    assert main(["run", str(STANDALONE), "--out", str(tmp_path / "r"),
                 "--set", "simulation.duration_s=0.5"]) == 0
    out, err = capfd.readouterr()
    assert "paper" in out.lower() or out  # the headline
    assert "ETA" not in err and "ETA" not in out


def test_run_on_a_terminal_bar_goes_to_stderr_only(tmp_path, capfd, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert main(["run", str(STANDALONE), "--out", str(tmp_path / "r"),
                 "--set", "simulation.duration_s=0.5"]) == 0
    out, err = capfd.readouterr()
    assert "ETA" in err and "100%" in err
    assert "ETA" not in out and "%|" not in out
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert main(["run", str(STANDALONE), "--out", str(tmp_path / "q"), "--quiet",
                 "--set", "simulation.duration_s=0.5"]) == 0
    out, err = capfd.readouterr()
    assert "ETA" not in err and out == ""
