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
    assert bar.weighted(1200 / 1701) < 0.5 < 1200 / 1701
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


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_on_a_terminal_it_shows_an_eta():
    stream = io.StringIO()
    bar = Progress("paper", True, phases=run_phases(100, 50, "formation"), file=stream,
                   mininterval=0.0, settle_s=0.05)
    for k in range(0, 151, 10):
        bar(k / 150)
        time.sleep(0.03)
    text = stream.getvalue()
    bar.close()
    assert "paper" in text and "elapsed" in text
    etas = [part.split("ETA ")[1][:5] for part in text.split("\r") if "ETA " in part]
    assert etas[0] == "?"  # no rate at the first call
    assert any(e[:2].isdigit() and e[2] == ":" for e in etas), etas  # then a time
    assert "100%" in text


def test_eta_times_each_part_and_guesses_the_next_by_its_cost():
    """Warm-up steps of 10 ms, then formation steps of 50 ms (5 warm-up steps, where
    STEP_COST guesses fewer): before the formation begins, its steps are guessed at the
    warm-up's measured rate times their cost; once it has run settle_s, timed."""
    clock = FakeClock()
    ratio = STEP_COST["formation"] / STEP_COST["warm-up"]
    bar = Progress("run", True, phases=run_phases(100, 50, "formation"), file=io.StringIO(),
                   clock=clock, settle_s=0.5)
    for k in range(0, 101, 5):  # the warm-up: 0.01 s a step
        clock.t = 0.01 * k
        bar(k / 150)
    assert bar.remaining_s == pytest.approx(50 * ratio * 0.01)
    for k in range(0, 51, 5):  # the formation: 0.05 s a step
        clock.t = 1.0 + 0.05 * k
        bar((100 + k) / 150)
        if 0.05 * k >= 0.5 and k < 50:  # settled: its own rate
            assert bar.remaining_s == pytest.approx(0.05 * (50 - k))
            # the bar is the time share, elapsed over elapsed and left, never back
            assert bar._share >= clock.t / 3.5 - 1e-12
            if k >= 30:  # past what the guess showed earlier
                assert bar._share == pytest.approx(clock.t / 3.5)
    assert bar.remaining_s == 0.0 and bar._share == 1.0
    bar.close()


def test_count_leaves_earlier_items_out_of_the_rate():
    clock = FakeClock()
    bar = Progress("study", True, file=io.StringIO(), clock=clock, settle_s=0.0)
    bar.count(8, 12)  # a resumed sweep: 8 done before this run
    clock.t = 2.0
    bar.count(9, 12)
    # one case in 2 s: 3 left, 6 s (not 9 cases in 2 s: 0.7 s)
    assert bar.remaining_s == pytest.approx(6.0)
    assert bar._share == pytest.approx(9 / 12)
    clock.t = 3.0
    bar.count(10, 12)  # two in 3 s
    assert bar.remaining_s == pytest.approx(3.0)
    bar.close()


def test_run_off_a_terminal_prints_no_bar(tmp_path, capfd):
    assert main(["run", str(STANDALONE), "--out", str(tmp_path / "r"),
                 "--set", "simulation.duration_s=0.5"]) == 0
    out, err = capfd.readouterr()
    assert "finished" in out  # the headline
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
