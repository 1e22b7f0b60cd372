"""Scenario loading and validation: every bad value names its file and key."""

from __future__ import annotations

import math

import pytest

from conftest import PAPER
from sumo_formation import scenario as scn
from sumo_formation.errors import ScenarioError

BASE = PAPER.read_text()


def test_paper_scenario_is_section_v():
    sc = scn.load(PAPER)
    assert [v.mass_kg for v in sc.vehicles] == [2450, 2135, 2980, 2370]
    assert [v.position_m for v in sc.vehicles] == [(35, -4.8), (30, -9.9), (21, 5.3), (10, -0.2)]
    assert [v.velocity_mps for v in sc.vehicles] == [(9, 0), (8.5, 0), (10.5, 0), (10, 0)]
    assert [f.t_s for f in sc.formation] == [0.0, 30.0]
    assert sc.formation[1].offsets_m == ((-10, 0), (-10, -5), (-30, 0), (-30, -5))
    assert (sc.n_steps, sc.record_every, sc.delay_steps) == (50_000, 10, 100)
    c, t, p = sc.controller, sc.trigger, sc.plant
    assert (c.o1, c.o2, c.b1, c.b2, c.g, c.s, c.l) == (9, 1.2, 1.5, 1.5, 1.2, 8, 5)
    assert (t.rho, t.phi, t.eps1, t.eps2, t.rho_bar) == (0.01, 3, 4, 4, 8)
    assert p.saturation_mps2 == 4.5


def test_literal_preset_defaults():
    sc = scn.load(PAPER, ["controller.preset=literal", "controller.sigma2=300.0",
                          "controller.vm=inf", "controller.rate_limit=inf"])
    assert sc.trigger.rho_bar == 6.0  # the preset's, since the file does not set it
    assert math.isinf(sc.controller.vm)


def write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


BAD = [
    # (replace this, with this, key the message must name, words it must contain)
    ("[trigger]\n", "[trigger]\nbogus = 1\n", "trigger.bogus", "unknown key"),
    ("rho = 0.01", "rho = 1.5", "trigger.rho", "(0, 1)"),
    ("rho = 0.01", "rho = 0.01\nrho_bar = 3.0", "trigger.rho_bar", "must exceed trigger.phi / (1 - trigger.rho)"),
    ("mass_kg = 2135.0", "mass_kg = -2135.0", "vehicles.1.mass_kg", "> 0"),
    ("tau_s = 0.1", "tau_s = 0.1005", "plant.tau_s", "multiple of simulation.dt_s"),
    ("dt_s = 0.001", "dt_s = 0.001\nspeed = 3", "simulation.speed", "unknown key"),
    ('preset = "consistent"', 'preset = "fast"', "controller.preset", "one of"),
    ('rule = "dynamic"', 'rule = "sometimes"', "trigger.rule", "one of"),
    ("b1 = 1.5", 'b1 = "one"', "controller.b1", "number"),
    ("b1 = 1.5", "b1 = nan", "controller.b1", "finite"),
    ("duration_s = 50.0", "duration_s = 50.0005", "simulation.duration_s", "multiple"),
    ("position_m = [35.0, -4.8]", "position_m = [35.0]", "vehicles.0.position_m", "2 numbers"),
    ("t_s = 30.0", "t_s = 0.0", "formation.1.t_s", "increase"),
    ("t_start_s = 22.0", "t_start_s = 19.0", "leader.segments.2.t_start_s", "increasing"),
    ('id = "AV2"', 'id = "AV1"', "vehicles.1.id", "duplicate"),
    ("[[-10.0, 0.0], [-20.0, 0.0], [-30.0, 0.0], [-40.0, 0.0]]",
     "[[-10.0, 0.0], [-20.0, 0.0], [-30.0, 0.0]]", "formation.0.offsets_m", "one [dx, dy]"),
]


@pytest.mark.parametrize("old,new,key,words", BAD, ids=[b[2] for b in BAD])
def test_bad_scenario_names_the_key(tmp_path, old, new, key, words):
    assert old in BASE
    path = write(tmp_path, BASE.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        scn.load(path)
    assert info.value.key == key
    assert words in info.value.problem
    assert str(info.value).startswith(f"{path}: {key}: ")
    assert "\n" not in str(info.value)


def test_unknown_section(tmp_path):
    with pytest.raises(ScenarioError, match="unknown section 'warp'") as info:
        scn.load(write(tmp_path, BASE + "\n[warp]\nfactor = 9\n"))
    assert info.value.key == "warp"


def test_toml_syntax_error(tmp_path):
    with pytest.raises(ScenarioError) as info:
        scn.load(write(tmp_path, BASE + "\n[trigger\n"))
    assert info.value.key == "(syntax)"


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        scn.load(tmp_path / "nope.toml")


def test_overrides():
    sc = scn.load(PAPER, ["trigger.rule=static", "vehicles.2.mass_kg=3000",
                          "plant.tau_s=0.05", "name=renamed"])
    assert (sc.trigger.rule, sc.vehicles[2].mass_kg, sc.plant.tau_s, sc.name) == \
        ("static", 3000.0, 0.05, "renamed")


@pytest.mark.parametrize("item,key", [("trigger.rho=1.5", "trigger.rho"),
                                      ("vehicles.9.mass_kg=1", "vehicles.9"),
                                      ("trigger.nope=1", "trigger.nope"),
                                      ("noequals", "noequals")])
def test_bad_overrides_name_the_key(item, key):
    with pytest.raises(ScenarioError) as info:
        scn.load(PAPER, [item])
    assert info.value.key == key


def test_override_is_marked(tmp_path):
    with pytest.raises(ScenarioError, match=r"\(from --set\)"):
        scn.load(PAPER, ["trigger.rho=1.5"])


def test_resolved_scenario_is_complete():
    d = scn.load(PAPER).to_dict()
    assert set(d["controller"]) >= {"preset", "o1", "sigma2", "vm", "rate_limit", "c", "delta"}
    assert d["trigger"]["rho_bar"] == 8.0 and d["trigger"]["threshold"] == 3.0
    assert len(d["plant"]["disturbance"]) == 3


def test_stream_auto_follows_the_size_of_the_record():
    base = scn.load(PAPER)
    assert base.stream == "auto" and not base.streams  # 4 x 5001 samples: in memory
    assert scn.load(PAPER, ["simulation.stream=true"]).streams
    big = scn.load(PAPER, ["fleet.copies=120", "simulation.duration_s=50.0"])
    assert 480 * 5001 > scn.STREAM_AUTO_SAMPLES and big.streams
    assert not scn.load(PAPER, ["fleet.copies=120", "simulation.stream=false"]).streams
