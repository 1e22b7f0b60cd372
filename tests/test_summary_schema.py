"""summary.json has one schema for every kind of run (sumo_formation/record/summary.py):
a standalone run, one formation in SUMO, formations in SUMO's demand, a run stopped in
SUMO's warm-up and a failed run all validate against the shipped JSON Schema, and the
collisions with formation vehicles sit at the same path in both kinds of SUMO run."""

from __future__ import annotations

import json

import jsonschema
import pytest

from conftest import PAPER, ROOT, assert_valid_summary
from sumo_formation import cli, load
from sumo_formation.record.summary import KINDS, SCHEMA_VERSION, schema
from sumo_formation.sumo import cosim
from sumo_formation.sumo.cosim import run_cosim
from sumo_formation.sumo.formations import placed

COSIM = ROOT / "scenarios" / "paper.toml"
MOTORWAY = ROOT / "scenarios" / "motorway.toml"
SHORT = ["sumo.warmup_s=5.0", "simulation.duration_s=2.0"]


def test_the_schema_is_a_valid_2020_12_schema():
    doc = schema()
    jsonschema.Draft202012Validator.check_schema(doc)
    assert doc["properties"]["schema_version"]["const"] == SCHEMA_VERSION
    assert doc["properties"]["kind"]["enum"] == list(KINDS)


def test_the_schema_refuses_what_it_does_not_describe():
    """The validator is not a rubber stamp: an unknown field, a missing one and a SUMO
    run without its collisions each fail."""
    v = jsonschema.Draft202012Validator(schema())
    base = {"schema_version": 1, "kind": "standalone", "status": "finished", "message": "",
            "steps": 1, "simulated_time_s": 0.001, "wall_time_s": 0.1, "metrics": {},
            "versions": {}, "scenario": {"name": "x"}}
    assert not list(v.iter_errors(base))
    assert list(v.iter_errors({**base, "mode": "formations in the demand"}))
    assert list(v.iter_errors({k: x for k, x in base.items() if k != "steps"}))
    assert list(v.iter_errors({**base, "kind": "formation", "timing": None,
                               "sumo": {"sumo_start_s": 1.0}}))


def test_a_standalone_run(tmp_path):
    out = tmp_path / "out"
    assert cli.main(["run", str(PAPER), "--out", str(out), "--quiet",
                     "--set", "simulation.duration_s=1.0"]) == 0
    doc = assert_valid_summary(out)
    assert doc["kind"] == "standalone" and "sumo" not in doc


@pytest.mark.sumo
def test_both_kinds_of_sumo_run_put_formation_collisions_at_one_path(tmp_path):
    one = run_cosim(load(COSIM, SHORT), tmp_path / "one")
    one.write(tmp_path / "one")
    many = run_cosim(load(MOTORWAY, ["sumo.warmup_s=5.0", "simulation.duration_s=10.0"]),
                     tmp_path / "many")
    many.write(tmp_path / "many")
    docs = [assert_valid_summary(tmp_path / name) for name in ("one", "many")]
    assert [d["kind"] for d in docs] == ["formation", "formations"]
    for d in docs:
        col = d["sumo"]["collisions"]
        assert isinstance(col["involving_formation"], int) and isinstance(col["total"], int)
        assert set(d["timing"]) == {"warmup_s", "formation_steps_s", "listener_s"}
    assert docs[1]["formations"]["control"] == "controller"


@pytest.mark.sumo
def test_a_run_stopped_in_the_warm_up(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cosim, "warm_up", interrupted)  # the guarded child is forked
    out = tmp_path / "out"
    assert cli.main(["run", str(MOTORWAY), "--out", str(out), "--quiet",
                     "--set", "sumo.warmup_s=5.0", "--set", "simulation.duration_s=10.0"]) == 130
    doc = assert_valid_summary(out)
    assert (doc["kind"], doc["status"], doc["phase"]) == ("formations", "interrupted",
                                                          "warm-up")


@pytest.mark.sumo
def test_a_failed_run(tmp_path, monkeypatch):
    original = placed.PlacedFormation.step

    def step(self):
        if self.sumo_steps == 5:
            self.conn.vehicle.remove("AV3")  # as SUMO would after a teleport
        return original(self)

    monkeypatch.setattr(placed.PlacedFormation, "step", step)
    res = run_cosim(load(COSIM, SHORT), tmp_path)
    res.write(tmp_path)
    doc = assert_valid_summary(tmp_path)
    assert (doc["kind"], doc["status"]) == ("formation", "failed")
    assert "AV3" in doc["message"]
    assert json.loads((tmp_path / "summary.json").read_text())["sumo"]["collisions"] is not None

