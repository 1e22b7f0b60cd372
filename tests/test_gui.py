"""`run --gui`: the same run through traci and sumo-gui, the view on the formation,
screenshots, the delay, the window left open at the end. Needs an X server: the tests
that start sumo-gui start Xvfb when it is installed (Debian package xvfb) and are
skipped otherwise."""

from __future__ import annotations

import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest

from conftest import ROOT

PAPER = ROOT / "scenarios" / "paper.toml"
SHORT = ["--set", "simulation.duration_s=5.0", "--set", "sumo.warmup_s=20.0"]


@pytest.fixture(scope="module")
def display():
    """An Xvfb of its own: Xvfb picks a free display number and writes it to a pipe."""
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x800x24"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            pass_fds=(w,))
    os.close(w)
    with os.fdopen(r) as pipe:
        number = pipe.readline().strip()  # once the server is ready
    if not number:  # pragma: no cover
        proc.kill()
        pytest.skip("Xvfb did not start")
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def run_cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "sumo_formation", "run", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def png_size(path) -> tuple[int, int]:
    """Width and height from a PNG's signature and IHDR chunk (ValueError if not a PNG)."""
    head = path.read_bytes()[:24]
    if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise ValueError(f"{path} is not a PNG")
    return struct.unpack(">II", head[16:24])


# ---------------------------------------------------------------------------- sumo-gui
@pytest.mark.sumo
@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb")
def test_gui_run_equals_headless_run_with_frames_and_delay(tmp_path, display):
    env = {**os.environ, "DISPLAY": display}
    gui = ["--gui", "--gui-quit-on-end", "--screenshot-every", "2", "--screenshot-size",
           "640x360", "--gui-delay", "40"]
    for name, extra in (("gui", gui), ("headless", [])):
        proc = run_cli(PAPER, "--out", tmp_path / name, "--quiet", *extra, *SHORT, env=env)
        assert proc.returncode == 0, proc.stderr
        assert "Retrying" not in proc.stderr and "Could not connect" not in proc.stderr
        if name == "gui":
            assert proc.stderr == "", proc.stderr  # nothing leaks: traci's retries, SUMO's
    g = pd.read_csv(tmp_path / "gui" / "vehicles.csv")
    h = pd.read_csv(tmp_path / "headless" / "vehicles.csv")
    pd.testing.assert_frame_equal(g, h)  # the same code path, the same run
    for f in ("spacing.csv", "traffic.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "gui" / f),
                                      pd.read_csv(tmp_path / "headless" / f))
    summary = json.loads((tmp_path / "gui" / "summary.json").read_text())
    assert summary["status"] == "finished"
    # a frame at t = 0, 2, 4 s (5 s run), each a PNG of the size asked for
    shots = sorted(p.name for p in (tmp_path / "gui" / "screenshots").iterdir())
    assert shots == ["gui-0000.0s.png", "gui-0002.0s.png", "gui-0004.0s.png"]
    for name in shots:
        assert png_size(tmp_path / "gui" / "screenshots" / name) == (640, 360)
    assert not (tmp_path / "headless" / "screenshots").exists()
    # --gui-delay 40: the formation's 50 SUMO steps took at least 50 x 40 ms
    assert summary["timing"]["formation_steps_s"] >= 0.95 * 50 * 0.040


@pytest.mark.sumo
@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb")
def test_view_follows_the_formation_in_its_colours(tmp_path, display, monkeypatch):
    """In this process (traci): after every formation step the view's centre is the
    middle of the four vehicles, close to the leader AV1, zoomed to ~view_m across; the
    vehicles in the plots' colours, the background by class; the delay kept."""
    from sumo_formation.plots.style import vehicle_colours
    from sumo_formation.sumo import gui as G
    from sumo_formation.sumo.checks import load
    from sumo_formation.sumo.cosim import run_cosim

    monkeypatch.setenv("DISPLAY", display)
    seen, starts = [], []
    after, before = G.GuiView.after_step, G.GuiView.before_step

    def spy_before(self, sumo_time_s):
        before(self, sumo_time_s)
        if self.t0 is not None:
            starts.append(time.perf_counter())  # when the step begins, after the delay

    def spy(self):
        after(self)
        if self.t0 is None or not self._zoomed:
            return
        c = self.conn
        pos = {v: c.vehicle.getPosition(v) for v in self.ids}
        (x0, y0), (x1, y1) = c.gui.getBoundary(G.VIEW)
        seen.append({"offset": c.gui.getOffset(G.VIEW), "pos": pos, "width": x1 - x0,
                     "colour": {v: tuple(c.vehicle.getColor(v)) for v in self.ids},
                     "bg": {t: tuple(c.vehicletype.getColor(t)) for t in
                            {c.vehicle.getTypeID(v) for v in c.vehicle.getIDList()
                             if v not in pos}}})

    monkeypatch.setattr(G.GuiView, "after_step", spy)
    monkeypatch.setattr(G.GuiView, "before_step", spy_before)
    sc = load(PAPER, ["simulation.duration_s=3.0", "sumo.warmup_s=20.0"])
    res = run_cosim(sc, tmp_path, gui=G.GuiOptions(quit_on_end=True, view_m=100.0,
                                                   delay_ms=60.0))
    assert res.run.status == "finished"
    assert len(seen) >= 25
    for s in seen:
        xy = np.array(list(s["pos"].values()))
        centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
        assert np.hypot(*(np.array(s["offset"]) - centre)) < 0.5  # set after each step
        lead = np.array(s["pos"]["AV1"])
        assert np.hypot(*(np.array(s["offset"]) - lead)) < 30.0  # the leader in view
        assert 95.0 < s["width"] < 140.0  # ~100 m of road across (the window's aspect)
    ids = ("AV1", "AV2", "AV3", "AV4")
    want = {v: tuple(int(round(255 * c)) for c in rgba)
            for v, rgba in vehicle_colours(list(ids)).items()}
    assert seen[-1]["colour"] == want and len(set(want.values())) == 4
    bg = {t: col for s in seen for t, col in s["bg"].items()}  # the types' colours
    assert bg and all(col == G.CLASS_COLOURS["passenger" if t == "bg_car" else "truck"]
                      for t, col in bg.items())
    # the view moved along with the formation (not left where it started)
    assert seen[-1]["offset"][0] - seen[0]["offset"][0] > 15.0
    # the delay: each formation step began at least 60 ms after the one before
    assert len(starts) >= 25 and np.diff(starts).min() >= 0.060 - 1e-3


@pytest.mark.sumo
@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb")
def test_window_stays_open_until_closed(tmp_path, display):
    """Without --gui-quit-on-end the run waits for sumo-gui at its end; Ctrl-C (SIGINT to
    the terminal's process group, as closing the window) ends it, and the run stands."""
    env = {**os.environ, "DISPLAY": display}
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sumo_formation", "run", str(PAPER),
                             "--out", str(out), "--gui", "--quiet",
                             "--set", "simulation.duration_s=1.0", "--set", "sumo.warmup_s=5.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        t0 = time.monotonic()
        while (not any("stays open" in ln for ln in lines) and proc.poll() is None
               and time.monotonic() - t0 < 240):
            time.sleep(0.2)
        assert any("stays open" in ln for ln in lines), lines
        time.sleep(2.0)
        assert proc.poll() is None  # still waiting for the window
        assert not (out / "summary.json").exists()
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:  # pragma: no cover
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    reader.join(5)
    assert proc.returncode == 0, lines
    assert json.loads((out / "summary.json").read_text())["status"] == "finished"
    assert (out / "sumo" / "fcd.xml").read_text().rstrip().endswith("</fcd-export>")
    assert not any("Retrying" in ln or "Traceback" in ln for ln in lines), lines


@pytest.mark.parametrize("n", [4, 10, 11, 25])
def test_formation_colours_are_the_plots(n):
    from sumo_formation.plots.style import vehicle_colours
    from sumo_formation.sumo.gui import formation_colours

    ids = [f"AV{k + 1}" for k in range(n)]
    want = {v: tuple(int(round(255 * c)) for c in rgba)
            for v, rgba in vehicle_colours(ids).items()}
    assert formation_colours(ids) == want


# --------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize("args, words", [
    (["--screenshot-every", "0"], "--screenshot-every: must be seconds > 0"),
    (["--gui-delay", "-5"], "--gui-delay: must be a number of milliseconds >= 0"),
    (["--screenshot-size", "big"], "--screenshot-size: must be WIDTHxHEIGHT"),
    (["--gui-view", "0"], "--gui-view: must be metres > 0"),
    (["--gui-settings", "no-such.xml"], "--gui-settings no-such.xml: no such file"),
])
def test_bad_gui_arguments_are_one_line(tmp_path, args, words):
    proc = run_cli(PAPER, "--out", tmp_path / "o", *args, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and words in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "o").exists()


@pytest.mark.sumo
def test_no_display_is_one_line(tmp_path):
    env = {**os.environ, "DISPLAY": ":6543"}  # no X server there (unset means :0)
    proc = run_cli(PAPER, "--out", tmp_path / "o", "--gui", "--gui-quit-on-end", *SHORT,
                   env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "sumo-gui cannot open a display" in proc.stderr
    assert "Retrying" not in proc.stderr and not (tmp_path / "o").exists()


def test_gui_options_need_a_road(tmp_path):
    """--screenshot-every implies --gui; a standalone scenario has no SUMO to show."""
    proc = run_cli(ROOT / "scenarios" / "paper-standalone.toml", "--out", tmp_path / "o",
                   "--screenshot-every", "5", timeout=120)
    assert proc.returncode == 2 and "has no [road]" in proc.stderr, proc.stderr
