"""No formation vehicle drives backwards in SUMO: a formation stopped in a jam on the
motorway (seed 3, where the law's chatter about its slot once drove members backwards
at up to 0.2 m/s) is held at standstill by the plant, and the run says so."""

from __future__ import annotations

import json

import pytest

from conftest import ROOT, backward_steps
from sumo_formation import load

pytestmark = pytest.mark.sumo


def test_a_formation_stopped_in_a_jam_never_reverses(tmp_path):
    from sumo_formation.sumo.cosim import run_cosim

    sc = load(ROOT / "scenarios" / "motorway.toml",
              ["simulation.seed=3", "simulation.duration_s=35.0"])
    res = run_cosim(sc, tmp_path)
    res.write(tmp_path)
    assert res.status == "finished", res.message
    s = json.loads((tmp_path / "summary.json").read_text())
    # the case is there: the law asked for backward motion and the plant held them
    assert s["formations"]["standstill_s"] > 1.0
    assert backward_steps(tmp_path / "sumo" / "fcd.xml", ("F",)) == []
