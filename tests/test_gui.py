"""`run --gui`: the same run through traci and sumo-gui. Needs an X server: the test
starts Xvfb when it is installed (Debian package xvfb) and is skipped otherwise."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pandas as pd
import pytest

from conftest import ROOT

pytestmark = [pytest.mark.sumo,
              pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb")]


@pytest.fixture(scope="module")
def display():
    proc = subprocess.Popen(["Xvfb", ":97", "-screen", "0", "1024x768x24"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    yield ":97"
    proc.terminate()
    proc.wait(timeout=10)


def test_gui_run_equals_headless_run(tmp_path, display):
    sets = ["--set", "simulation.duration_s=5.0", "--set", "sumo.warmup_s=20.0"]
    env = {**os.environ, "DISPLAY": display}
    for name, extra in (("gui", ["--gui"]), ("headless", [])):
        proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run",
                               str(ROOT / "scenarios" / "paper.toml"), "--out",
                               str(tmp_path / name), "--quiet", *extra, *sets],
                              capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
    gui = pd.read_csv(tmp_path / "gui" / "vehicles.csv")
    headless = pd.read_csv(tmp_path / "headless" / "vehicles.csv")
    pd.testing.assert_frame_equal(gui, headless)  # the same code path, the same run
    summary = json.loads((tmp_path / "gui" / "summary.json").read_text())
    assert summary["status"] == "finished"
