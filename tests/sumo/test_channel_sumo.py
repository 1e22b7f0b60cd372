"""The channel in both SUMO runtimes (docs/channel.md): one placed formation (the
paper's) and the formations of the demand (each slot in use has its links); the record
in summary.json, channel.csv and channel_events.csv, the fallback seeing SUMO's leader,
the same seed giving the same files, and the CLI's line."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from conftest import ROOT, assert_valid_summary
from sumo_formation import cli, load
from sumo_formation.channel import sumo_radar
from sumo_formation.sumo.cosim import run_cosim

PAPER = ROOT / "scenarios" / "paper.toml"
MOTORWAY = ROOT / "scenarios" / "motorway.toml"
LOSSY = ['channel.broadcast.generation="periodic"', "channel.broadcast.loss_p=0.5",
         'channel.broadcast.loss="gilbert_elliott"', "channel.broadcast.burst_s=0.5",
         "channel.input.loss_p=0.2", "channel.input.latency_s=0.02",
         "channel.fallback_age_s=0.3"]

pytestmark = pytest.mark.sumo


def test_the_paper_in_sumo_on_a_lossy_channel(tmp_path, capfd):
    args = ["run", str(PAPER), "--out", str(tmp_path / "a"), "--set", "sumo.warmup_s=5.0",
            "--set", "simulation.duration_s=8.0"]
    for item in LOSSY:
        args += ["--set", item]
    assert cli.main(args) == 0
    out = capfd.readouterr().out
    assert "channel: broadcast 10.0 msg/s per follower" in out and "fallback (" in out
    doc = assert_valid_summary(tmp_path / "a")
    ch = doc["channel"]
    assert ch["broadcast"]["sent"] == 4 * 80  # 10 Hz over 8 s, four followers
    assert 0 < ch["broadcast"]["delivered"] < ch["broadcast"]["sent"]
    assert ch["input"]["delivered"] < ch["input"]["sent"]
    assert ch["fallback"]["entries"] > 0 and ch["fallback"]["time_s"] > 0
    table = pd.read_csv(tmp_path / "a" / "channel.csv")
    assert list(table.link.unique()) == ["broadcast", "input"]
    assert table.sent.sum() == ch["broadcast"]["sent"] + ch["input"]["sent"]
    events = pd.read_csv(tmp_path / "a" / "channel_events.csv")
    assert set(events.event) <= {"fallback_enter", "fallback_exit"}
    assert (events.event == "fallback_enter").sum() == ch["fallback"]["entries"]
    # the same seed: the same files
    assert cli.main([*args[:3], str(tmp_path / "b"), *args[4:]]) == 0
    for name in ("vehicles.csv", "channel.csv", "channel_events.csv", "triggers.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_formations_in_the_demand_have_their_own_links(tmp_path):
    sc = load(MOTORWAY, ["sumo.warmup_s=5.0", "simulation.duration_s=20.0", *LOSSY])
    run = run_cosim(sc, tmp_path)
    run.write(tmp_path)
    doc = assert_valid_summary(tmp_path)
    ch = doc["channel"]
    table = pd.read_csv(tmp_path / "channel.csv")
    # only the slots a formation used are rows, their rates over the time in use
    assert set(table.vehicle) and all(v.startswith("slot") for v in table.vehicle)
    assert ch["vehicle_seconds"] > 0
    assert ch["broadcast"]["sent_per_s_per_vehicle"] == pytest.approx(10.0, abs=0.2)
    assert ch["fallback"]["entries"] > 0


def test_the_fallback_sees_sumos_leader(tmp_path):
    # the radar reads SUMO: a vehicle ahead gives its bumper-to-bumper gap and speed
    class Veh:
        def getLeader(self, vid, dist):
            return {"a": ("b", 7.5), "b": None}[vid]

        def getMinGap(self, vid):
            return 2.5

        def getSpeed(self, vid):
            return 12.0

    class Conn:
        vehicle = Veh()

    gap, speed = sumo_radar(Conn(), lambda: ["a", "b", None], 150.0)(None)
    assert gap[0] == 10.0 and speed[0] == 12.0
    assert np.isnan(gap[1:]).all() and np.isnan(speed[1:]).all()


def test_distance_loss_in_the_demand_grows_along_the_formation(tmp_path):
    # each member's distance is its layout slot's from the formation's leader point: at a
    # 40 m range the column's members (0, 20, 40, 60 m back) receive less and less
    sc = load(MOTORWAY, ["sumo.warmup_s=5.0", "simulation.duration_s=30.0",
                         'channel.broadcast.generation="periodic"',
                         'channel.broadcast.loss="distance"', "channel.broadcast.range_m=40.0"])
    run_cosim(sc, tmp_path).write(tmp_path)
    table = pd.read_csv(tmp_path / "channel.csv")
    pct = table[table.link == "broadcast"].delivered_pct.tolist()
    assert pct[0] == 100.0 and pct == sorted(pct, reverse=True) and pct[-1] < 50.0
