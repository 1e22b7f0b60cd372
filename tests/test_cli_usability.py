"""Issue 17's command-line conveniences: ``validate`` prints the resolved scenario as
TOML that loads back as the same scenario, "did you mean" for mistyped keys, sections,
values, commands and options, help on every argument and each command's own examples,
``sumo-formation scenarios`` (list, copy out), and ``Simulation`` refusing a scenario
that runs in SUMO."""

from __future__ import annotations

import argparse
import dataclasses
import tomllib

import pytest

from conftest import ROOT
from sumo_formation import ScenarioError, load
from sumo_formation.cli import COMMAND_EXAMPLES, main, make_parser
from sumo_formation.cli import bundled
from sumo_formation.cli.validate import dumps

PAPER = ROOT / "scenarios" / "paper.toml"
STANDALONE = ROOT / "scenarios" / "paper-standalone.toml"
ERROR = "sumo-formation: error: "

#: The bundled files that are scenarios (not studies or explore files).
SCENARIOS = [name for name, kind, _ in bundled.listing() if kind == "scenario"]


def same(a, b) -> bool:
    """Two scenarios equal but for the file they came from."""
    return dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


def validate_out(capsys, *args) -> str:
    assert main(["validate", *map(str, args)]) == 0
    return capsys.readouterr().out


# ------------------------------------------------------------------ validate: resolved TOML


def test_bundled_scenarios_are_listed():
    assert {"paper", "paper-standalone", "hamburg", "motorway", "motorway-penetration"} <= \
        set(SCENARIOS)


@pytest.mark.parametrize("name", SCENARIOS)
def test_validate_prints_toml_that_loads_back_the_same(name, tmp_path, capsys):
    path = ROOT / "scenarios" / f"{name}.toml"
    text = validate_out(capsys, path)
    assert text.startswith(f"# {path}: ok (")
    raw = tomllib.loads(text)
    assert "extends" not in raw
    assert raw["simulation"]["seed"] == load(path).seed  # defaults written out
    printed = tmp_path / "resolved.toml"
    printed.write_text(text)
    again = load(printed)
    assert same(again, load(path))
    # and printing the printed file gives the same keys again (a fixed point)
    assert tomllib.loads(validate_out(capsys, printed)) == raw


@pytest.mark.parametrize("sets", [
    ["controller.preset=literal"],  # vm and rate_limit are inf
    ["traffic.depart_speed=12.5", "trigger.rule=static", "simulation.seed=3"],
    ['name="a \\"quoted\\" name\\twith a tab"', "plant.disturbance=[]"],
    ["fleet.copies=2", "fleet.shift_m=[-200.0, 0.0]", "supervisor.courtesy_after_s=inf"],
], ids=["literal", "depart-number", "strings", "fleet"])
def test_overrides_survive_the_round_trip(sets, tmp_path, capsys):
    want = load(PAPER, sets)
    printed = tmp_path / "resolved.toml"
    printed.write_text(validate_out(capsys, PAPER, *[a for s in sets for a in ("--set", s)]))
    assert same(load(printed), want)


def test_options_left_to_a_users_config_stay_left_to_it(tmp_path, capsys):
    """A .sumocfg that sets collision.check-junctions: a scenario that does not set
    sumo.collision_check_junctions leaves it to the config, and so does its printed form."""
    from test_user_sumo import user_setup, with_config

    cfg = user_setup(tmp_path, extra='<collision.check-junctions value="false"/>')
    scenario = with_config(tmp_path, cfg)
    want = load(scenario)
    assert "collision.check-junctions" in want.sumo.deferred
    text = validate_out(capsys, scenario)
    assert "collision_check_junctions" not in tomllib.loads(text)["sumo"]
    printed = tmp_path / "resolved.toml"
    printed.write_text(text)
    assert same(load(printed), want)


def test_validate_quiet_is_the_one_line_ok(capsys):
    assert main(["validate", str(PAPER), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out == (f"{PAPER}: ok (4 vehicles, 50 s at dt = 0.001 s, preset consistent, "
                   "trigger dynamic)\n")


def test_dumps_writes_what_tomllib_reads():
    data = {"a": 1, "b": -2.5e-07, "c": float("inf"), "d": "x\"\\\n\x7f\u00e9", "e": [[1.0, 2.0]],
            "t": {"k": True, "u": {"v": [], "w": "x"}},
            "rows": [{"i": 0, "x": [0.0]}, {"i": 1, "x": [1.5, 2.0]}]}
    assert tomllib.loads(dumps(data)) == data


# ---------------------------------------------------------------------- did you mean


@pytest.mark.parametrize("override,key,words", [
    ("controler.preset=x", "controler", "unknown section 'controler' (did you mean 'controller'?)"),
    ("simulation.duraton_s=5", "simulation.duraton_s",
     "unknown key 'duraton_s' (did you mean 'duration_s'?)"),
    ("controller.preset=consistant", "controller.preset", "(did you mean 'consistent'?)"),
    ("trigger.rule=dinamic", "trigger.rule", "(did you mean 'dynamic'?)"),
])
def test_did_you_mean_for_keys_sections_and_values(capsys, override, key, words):
    assert main(["validate", str(PAPER), "--set", override]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{ERROR}{PAPER}: {key}: ")
    assert words in err and err.rstrip().endswith("(from --set)")


def test_no_near_name_lists_the_known_ones(capsys):
    assert main(["validate", str(STANDALONE), "--set", "zzqq.x=1"]) == 2
    err = capsys.readouterr().err
    assert "unknown section 'zzqq' (expected one of: channel, controller, description," in err
    assert "did you mean" not in err


@pytest.mark.parametrize("argv,words", [
    (["rnu"], "unknown command 'rnu' (did you mean 'run'?"),
    (["valdate", "x.toml"], "unknown command 'valdate' (did you mean 'validate'?"),
    (["run", "--ovewrite"], "run: unrecognized argument: --ovewrite (did you mean '--overwrite'?)"),
    (["validate", str(PAPER), "--quite"], "(did you mean '--quiet'?)"),
])
def test_did_you_mean_for_commands_and_options(capsys, argv, words):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(ERROR) and words in err, err


# ------------------------------------------------------------------------- help texts


def subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = make_parser()
    return parser.commands


def test_every_argument_of_every_command_has_help():
    missing = [f"{name} {a.dest}" for name, p in subparsers().items() for a in p._actions
               if not a.help]
    assert missing == []


def test_each_command_shows_its_own_examples():
    epilogs = {name: p.epilog for name, p in subparsers().items()}
    assert set(epilogs) == set(COMMAND_EXAMPLES)
    assert len(set(epilogs.values())) == len(epilogs)  # no two the same list
    for name, text in epilogs.items():
        lines = [ln.strip() for ln in text.splitlines() if ln.startswith("  sumo-formation")]
        assert lines, name
        # each example line is this command's (run's last line feeds validate's output)
        assert all(ln.split()[1] == name for ln in lines[:1]), (name, lines)


def test_help_shows_the_examples(capsys):
    with pytest.raises(SystemExit):
        main(["validate", "--help"])
    out = capsys.readouterr().out
    assert "--quiet" in out and "sumo-formation validate scenarios/paper.toml --quiet" in out


# -------------------------------------------------------------------- bundled scenarios


def test_scenarios_lists_name_command_and_description(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert str(bundled.scenarios_dir()) in out
    for name, kind, text in bundled.listing():
        line = next(ln for ln in out.splitlines() if ln.startswith(f"  {name} "))
        assert bundled.COMMAND[kind] in line and text in line
    assert "--copy NAME DIR" in out


def test_scenarios_copy_gives_a_runnable_copy(tmp_path, capsys):
    assert main(["scenarios", "--copy", "hamburg", str(tmp_path)]) == 0
    assert "sumo-formation run " in capsys.readouterr().out
    copied = tmp_path / "scenarios" / "hamburg.toml"
    for f in ("hamburg.toml", "paper.toml", "paper-standalone.toml"):  # its extends chain
        assert (tmp_path / "scenarios" / f).read_bytes() == \
            (ROOT / "scenarios" / f).read_bytes()
    sc = load(copied)  # its relative paths hold: the copied networks
    assert sc.road.network.startswith(str(tmp_path / "networks"))
    assert sc.sumo.config.startswith(str(tmp_path / "networks" / "tavf-hamburg"))
    # again: identical files are left alone; a changed one is never overwritten
    assert main(["scenarios", "--copy", "paper", str(tmp_path)]) == 0
    capsys.readouterr()
    (tmp_path / "scenarios" / "paper.toml").write_text("# mine\n")
    assert main(["scenarios", "--copy", "paper", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists and differs" in err
    assert (tmp_path / "scenarios" / "paper.toml").read_text() == "# mine\n"


def test_scenarios_copy_of_an_unknown_name(tmp_path, capsys):
    assert main(["scenarios", "--copy", "papr", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no bundled scenario 'papr' (did you mean 'paper'?)" in err
    assert not any(tmp_path.iterdir())


def test_the_bundled_files_are_found_beside_the_package_in_a_checkout():
    assert bundled.data_root() == ROOT
    assert bundled.bundled_scenario("paper") == ROOT / "scenarios" / "paper.toml"
    assert bundled.networks_dir() == ROOT / "networks"


# --------------------------------------------------------- Simulation and a [road]


def test_simulation_refuses_a_scenario_that_runs_in_sumo():
    from sumo_formation.simulation import Simulation

    sc = load(PAPER, ["simulation.duration_s=0.1"])
    with pytest.raises(ScenarioError) as info:
        Simulation(sc)
    text = str(info.value)
    assert info.value.key == "road" and "\n" not in text
    assert "run_cosim" in text and "attach" in text
    # a caller that couples it to SUMO says so
    sim = Simulation(sc, backend="numpy", coupled=True)
    sim.advance(1)
    assert sim.k == 1


def test_the_standalone_scenario_still_runs():
    from sumo_formation.simulation import Simulation

    res = Simulation(load(STANDALONE, ["simulation.duration_s=0.1"])).run()
    assert res.status == "finished"


# ------------------------------------------------- the round trip, on drawn overrides

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

#: Keys and values a scenario accepts, drawn together (the standalone scenario).
DRAWN = {
    "controller.preset": st.sampled_from(["consistent", "literal", "comfort"]),
    "trigger.rule": st.sampled_from(["dynamic", "static", "continuous", "relative"]),
    "trigger.rho": st.floats(0.001, 0.05),
    "plant.saturation_mps2": st.floats(0.5, 1e6),
    "plant.drag_coefficient": st.floats(0.0, 2.0),
    "simulation.seed": st.integers(0, 2**40),
    "metrics.error_times_s": st.lists(st.floats(0.0, 1e4), max_size=5),
    "vehicles.0.mass_kg": st.floats(1.0, 1e5),
    "name": st.text(max_size=20),
    "description": st.text(max_size=40),
    "plant.disturbance": st.just([]),
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.fixed_dictionaries({}, optional=DRAWN))
def test_drawn_overrides_survive_the_round_trip(tmp_path, capsys, drawn):
    sets = []
    for key, value in drawn.items():
        text = dumps({"v": value}).removeprefix("v = ").strip()
        sets.append(f"{key}={text}")
    try:
        want = load(STANDALONE, sets)
    except ScenarioError:  # a combination the scenario refuses (e.g. rho_bar too small)
        return
    printed = tmp_path / "resolved.toml"
    printed.write_text(validate_out(capsys, STANDALONE, *[a for s in sets for a in ("--set", s)]))
    assert same(load(printed), want)


@pytest.mark.parametrize("name", ["../scenarios/paper", "/etc/hostname", "scenarios/paper",
                                  "..", "paper.toml/../paper"])
def test_scenarios_copy_takes_bundled_names_only(tmp_path, capsys, name):
    """A path or '..' as NAME copied that file and everything its extends named."""
    assert main(["scenarios", "--copy", name, str(tmp_path / "out")]) == 2
    assert f"no bundled scenario '{name}'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("link", ["scenarios", "scenarios/paper.toml", "networks"])
def test_scenarios_copy_never_writes_through_a_symlink(tmp_path, capsys, link):
    """A dangling symlink planted in the target folder was written through."""
    dest = tmp_path / "dest"
    planted = dest / link
    planted.parent.mkdir(parents=True, exist_ok=True)
    target = tmp_path / "elsewhere"
    planted.symlink_to(target)
    assert main(["scenarios", "--copy", "paper", str(dest)]) == 2
    assert f"{planted}: is a symbolic link; not written through" in capsys.readouterr().err
    assert not target.exists()
    # a symlinked DIR itself is the user's own choice of folder
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "alias").symlink_to(real)
    assert main(["scenarios", "--copy", "paper", str(tmp_path / "alias")]) == 0
    assert (real / "scenarios" / "paper.toml").is_file()
    assert not list(real.rglob("*.part"))
