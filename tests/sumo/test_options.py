"""The policy for ``sumo.extra_args`` (sumo_formation/sumo/options.py, docs/sumo-options.md):
SUMO's own table of options; refused options named in one line with the key to use,
before anything is written; relative outputs inside the run's sumo/; inputs against the
scenario's folder; the user's .sumocfg without ports; the study's options unchanged."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from sumo_formation import cli, load
from sumo_formation.errors import ScenarioError
from sumo_formation.sumo import cosim, detectors
from sumo_formation.sumo import options as po
from sumo_formation.sumo.session import SumoSession
from sumo_formation.sumo.settings import OUTPUT_FILES, SumoOptions
from sumo_formation.study import variants

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper.toml"
NET = ROOT / "networks" / "straight.net.xml"


def validate(capsys, args: list[str], *sets: str) -> tuple[int, list[str]]:
    """``sumo-formation validate paper.toml --set sumo.extra_args=<args>``: exit code and
    stderr's lines."""
    argv = ["validate", str(PAPER), "--set", f"sumo.extra_args={json.dumps(args)}"]
    for s in sets:
        argv += ["--set", s]
    code = cli.main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


def refused(capsys, args: list[str], *fragments: str) -> str:
    code, lines = validate(capsys, args)
    assert code == 2 and len(lines) == 1, lines
    line = lines[0]
    assert line.startswith(f"sumo-formation: error: {PAPER}: sumo.extra_args: "), line
    assert "Traceback" not in line
    for f in fragments:
        assert f in line, (f, line)
    return line


# ----------------------------------------------------------------------------- the table
def test_the_table_is_sumos():
    t = po.table()
    assert t["step-length"].type == "TIME" and t["step-length"].section == "time"
    assert t["verbose"] is t["v"] and t["verbose"].type == "BOOL"
    assert t["c"].name == "configuration-file" and t["summary"].name == "summary-output"
    assert t["remote-port"].section == "traci_server"
    assert t["summary-output"].is_output and t["log"].is_output
    assert t["device.toc.file"].is_output  # a STR option naming an output
    assert t["weight-files"].is_input and not t["fcd-output.filter-edges.input-file"].is_output
    assert len({o.name for o in t.values()}) > 400  # SUMO 1.28: 482 options


def test_run_files_are_the_modules_names():
    own = set(OUTPUT_FILES.values()) | {cosim.ROUTES_FILE, cosim.DETECTORS_FILE,
                                        cosim.REPLAY_FILE, detectors.E1_FILE,
                                        detectors.EDGEDATA_FILE, variants.NATIVE_FILE,
                                        "console.log"}
    assert own <= po.RUN_FILES and cosim.REPLAY_PREFIX in po.RUN_PREFIXES


# ----------------------------------------------------------------------------- the issue
def test_remote_port_is_refused_before_anything_is_written(tmp_path):
    """Today: the run never ends, SUMO listening on 0.0.0.0:47813."""
    out = tmp_path / "out"
    port = 'sumo.extra_args=["--remote-port","47813"]'
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", str(PAPER), "--out",
                           str(out), "--quiet", "--set", port],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "sumo.extra_args: --remote-port opens a TraCI server port" in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, fragments", [
    # loads an outside configuration (today: accepted, outputs outside --out; a missing
    # file: SUMO's refusal without the scenario's file or key)
    (["-c", "other.sumocfg"], ("-c (--configuration-file) loads another SUMO configuration",
                               "sumo.config")),
    # today: outputs into the working folder, then FileNotFoundError ... e1.xml
    (["--output-prefix", "../../x"], ("--output-prefix renames every output",)),
    # today: saved.sumocfg written into the working folder
    (["--save-configuration", "saved.sumocfg"], ("--save-configuration saves a SUMO "
                                                 "configuration",)),
    # today: a ValueError traceback
    (["--step-length", "0.2"], ("--step-length sets what sumo.step_length_s sets; use that key",)),
    (["--step-length=0.2"], ("--step-length sets what sumo.step_length_s sets",)),
    # today: silently drops the package's --collision.action warn
    (["--collision.action"], ("--collision.action sets what sumo.collision_action sets",)),
    (["--num-clients", "2"], ("--num-clients waits for TraCI clients",)),
    (["--seed", "3"], ("simulation.seed",)),
    (["--end", "100"], ("--end ends SUMO", "simulation.duration_s")),
    (["-n", "x.net.xml"], ("-n (--net-file) sets what road.network sets",)),
    (["--additional", "a.xml"], ("sumo.additional_files",)),
    (["--device.ssm.thresholds", "1 1 1"], ("sumo.ssm_ttc_s",)),
    (["--fcd-output", "f.xml"], ("--fcd-output changes what the package measures from "
                                 "(sumo/fcd.xml)",)),
    (["--tripinfo-output.write-undeparted"], ("(sumo/tripinfo.xml)",)),
    (["--help"], ("makes SUMO print its help and exit",)),
], ids=lambda v: v[0] if isinstance(v, list) else "")
def test_refused_with_the_option_and_the_key(capsys, args, fragments):
    refused(capsys, args, *fragments, "(from --set)")


@pytest.mark.parametrize("args, fragments", [
    (["--summary-output", "/tmp/summary.xml"], ("--summary-output /tmp/summary.xml: outside "
                                                "the run folder",)),
    (["--summary", "../summary.xml"], ("--summary (--summary-output) ../summary.xml: outside",)),
    (["--log", "fcd.xml"], ("the run's own sumo/fcd.xml",)),
    (["--threads"], ("--threads needs a value (INT) and is the last argument",)),
    (["--threads", "--no-warnings"], ("--threads needs a value (INT) and is followed by "
                                      "--no-warnings",)),
    (["--verbose", "loud"], ("--verbose takes true or false",)),
    (["--step-lenght", "0.2"], ("--step-lenght is not a SUMO option (did you mean "
                                "--step-length?)",)),
    (["summary.xml"], ("'summary.xml' is not an option where one is expected",)),
    (["--queue-output", "q.xml", "--queue-output", "r.xml"], ("given twice",)),
    (["-vW"], ("-vW: one letter after a single -",)),
    (["--weight-files", "no-such.xml"], ("--weight-files no-such.xml: no such file",)),
], ids=lambda v: v[0] if isinstance(v, list) else "")
def test_malformed_or_outside(capsys, args, fragments):
    refused(capsys, args, *fragments)


def test_allowed_options_validate(capsys):
    args = ["--summary-output", "summary.xml", "-W", "--lanechange.duration", "2",
            "--aggregate-warnings", "-1", "--verbose", "false"]
    code, lines = validate(capsys, args)
    assert code == 0, lines


def test_sumo_options_refuses_them_too(tmp_path):
    with pytest.raises(ValueError, match="--remote-port opens a TraCI server port"):
        SumoOptions(extra_args=("--remote-port", "47813"))
    with pytest.raises(ValueError, match="-W .--no-warnings. is set by the fields above|"
                                         "--no-warnings is set by the fields above"):
        SumoOptions(no_warnings=True, extra_args=("-W",))
    o = SumoOptions(extra_args=("--summary", "s.xml", "--emission-output", "sub/e.xml"))
    assert o.to_args(tmp_path)[-4:] == ["--summary-output", str((tmp_path / "s.xml").resolve()),
                                        "--emission-output",
                                        str((tmp_path / "sub" / "e.xml").resolve())]
    assert o.extra_outputs(tmp_path) == [(tmp_path / "s.xml").resolve(),
                                         (tmp_path / "sub" / "e.xml").resolve()]


def test_input_files_are_the_scenario_folders(tmp_path, monkeypatch):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "w.xml").write_text("<meandata/>\n")
    path = folder / "mine.toml"
    path.write_text(f'extends = "{PAPER}"\n[sumo]\nextra_args = ["--weight-files", "w.xml"]\n')
    monkeypatch.chdir(tmp_path)  # not the scenario's folder
    sc = load(path)
    assert cosim.sumo_options(sc).extra_args == ("--weight-files", str(folder / "w.xml"))
    (folder / "w.xml").unlink()
    with pytest.raises(ScenarioError) as info:
        load(path)
    assert info.value.key == "sumo.extra_args" and f"no such file: {folder / 'w.xml'}" in str(
        info.value)


def test_users_config_without_ports_or_saving(tmp_path, capsys):
    def scenario(inner: str) -> Path:
        (tmp_path / "their.sumocfg").write_text(
            f'<configuration><input><net-file value="{NET}"/></input>{inner}</configuration>\n')
        path = tmp_path / "mine.toml"
        path.write_text(f'extends = "{PAPER}"\n[sumo]\nconfig = "their.sumocfg"\n'
                        '[traffic]\nenabled = false\n')
        return path

    for inner, name in (('<traci_server><remote-port value="47813"/></traci_server>',
                         "remote-port = '47813' opens a TraCI server port"),
                        ('<save-configuration value="saved.sumocfg"/>',
                         "save-configuration = 'saved.sumocfg' saves a SUMO configuration"),
                        ('<C value="saved.sumocfg"/>', "C = 'saved.sumocfg' saves")):
        path = scenario(inner)
        assert cli.main(["validate", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{path}: sumo.config: {tmp_path / 'their.sumocfg'}: " \
            f"{name}" in err[0], err
    # at their defaults (as a saved configuration lists them) they do nothing: accepted
    path = scenario('<remote-port value="0"/><save-commented value="false"/>')
    assert cli.main(["validate", str(path)]) == 0


# ----------------------------------------------------------------------------- the study
def test_study_command_line_is_what_it_was(tmp_path):
    """The study's SUMO options are SumoOptions fields now, not extra_args: the same
    options and values on the command line as when with_study_options appended
    STUDY_SUMO_ARGS to extra_args (which replaced the package's own of those names)."""
    sc = load(PAPER)
    study = variants.with_study_options(sc)
    assert study.sumo.extra_args == ()
    new = cosim.sumo_options(study).to_args(tmp_path)
    plain = cosim.sumo_options(sc).to_args(tmp_path)
    old_pairs = dict(zip(plain[::2], plain[1::2]))
    old_pairs.update(zip(variants.STUDY_SUMO_ARGS[::2], variants.STUDY_SUMO_ARGS[1::2]))
    assert len(new) == len(plain) + 2 and dict(zip(new[::2], new[1::2])) == old_pairs
    # the replay names them too, after the run's own options, as before
    sess = SumoSession(sc.road.network, [], [], cosim.sumo_options(study), tmp_path)
    root = ET.parse(cosim.write_replay(study, sess, tmp_path / "run.sumocfg")).getroot()
    keys = [(el.tag, el.get("value")) for el in root.find("options")]
    assert keys[-4:] == [("device.ssm.probability", "1"),
                         ("tripinfo-output.write-undeparted", "true"),
                         ("end", keys[-2][1]), ("output-prefix", "replay.")]
    # a user's extra args come before them, as they did
    mine = replace(study, sumo=replace(study.sumo, extra_args=("--summary", "s.xml")))
    sess = SumoSession(sc.road.network, [], [], cosim.sumo_options(mine), tmp_path)
    root = ET.parse(cosim.write_replay(mine, sess, tmp_path / "run.sumocfg")).getroot()
    keys = [(el.tag, el.get("value")) for el in root.find("options")]
    assert keys[-5:-2] == [("summary-output", "s.xml"), ("device.ssm.probability", "1"),
                           ("tripinfo-output.write-undeparted", "true")]


# ----------------------------------------------------------------------------- a run
@pytest.mark.sumo
def test_relative_output_lands_in_the_runs_sumo_folder(tmp_path):
    """Today SUMO writes a relative output into the working folder."""
    cwd, out = tmp_path / "cwd", tmp_path / "out"
    cwd.mkdir()
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", str(PAPER), "--out",
                           str(out), "--quiet", "--set", "sumo.warmup_s=10.0", "--set",
                           "simulation.duration_s=2.0", "--set",
                           'sumo.extra_args=["--summary-output","summary.xml",'
                           '"--statistic-output","more/stats.xml"]'],
                          capture_output=True, text=True, timeout=600, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    assert list(cwd.iterdir()) == []
    assert ET.parse(out / "sumo" / "summary.xml").getroot().tag == "summary"
    assert ET.parse(out / "sumo" / "more" / "stats.xml").getroot().tag == "statistics"
    # the replay names them relative to itself (a replay writes replay.summary.xml)
    opts = {el.tag: el.get("value") for el in
            ET.parse(out / "sumo" / "run.sumocfg").getroot().find("options")}
    assert opts["summary-output"] == "summary.xml"
    assert opts["statistic-output"] == "more/stats.xml"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"]["sumo"]["extra_args"][:2] == ["--summary-output", "summary.xml"]


@pytest.mark.parametrize("args, words", [
    (["--xml-validation", "always"], "may make SUMO fetch an input file's schema"),
    (["-X", "auto"], "may make SUMO fetch"),
    (["--xml-validation.routes", "always"], "may make SUMO fetch"),
    (["--output.format", "csv"], "changes the format of the outputs the package reads"),
    (["--output.compression", "gzip"], "compresses the outputs the package reads"),
])
def test_options_allowed_with_some_values_only(args, words):
    """--output.format csv ran, then the package could not read its own outputs and
    deleted the folder; --xml-validation always with a schema URL in an input file made
    SUMO fetch it from the network."""
    from sumo_formation.sumo import options

    with pytest.raises(options.OptionError, match=words):
        options.check(args)
    with pytest.raises(options.OptionError, match=words):
        options.check_config({args[0].lstrip("-").replace("X", "xml-validation"): args[1]})
    assert options.check(["--xml-validation", "never"])  # allowed values pass
    options.check_config({"xml-validation": "local", "output.format": "xml"})


@pytest.mark.parametrize("value", ["/../../../../tmp/evil.xml", "../x.xml", "sub/x.xml",
                                   "~x.xml", "C:x.xml", "a\\..\\b.xml"])
def test_an_output_name_fragment_holds_no_folder(value):
    """--save-state.suffix (prefix + time + suffix) combined with an allowed output's
    folder wrote outside the run folder; every STR option of the output section named
    *prefix or *suffix is such a fragment."""
    from sumo_formation.sumo import options

    with pytest.raises(options.OptionError, match="may hold no folder"):
        options.check(["--save-state.times", "130", "--save-state.suffix", value])
    with pytest.raises(options.OptionError, match="may hold no folder"):
        options.check_config({"save-state.suffix": value})
    assert options.check(["--save-state.times", "130", "--save-state.suffix", ".xml.gz"])
    assert options.path_fragment(options.table()["save-state.suffix"])
    assert not options.path_fragment(options.table()["scale-suffix"])  # an id, no file


@pytest.mark.parametrize("value", ["~", "out/~s.xml", "~x"])
def test_a_config_output_the_run_cannot_name_is_refused_at_load(value):
    """<summary-output value="~"/> in a user's .sumocfg became --summary-output ~ on the
    run's command line, which SumoOptions then refused with a ValueError traceback."""
    from sumo_formation.sumo import options

    with pytest.raises(options.OptionError, match="name the file otherwise"):
        options.check_config({"summary-output": value})
    options.check_config({"summary-output": "out/summary.xml"})
    assert options.config_outputs({"summary-output": "out/summary.xml"}) == [
        "--summary-output", "summary.xml"]


def test_a_gui_settings_file_that_writes_a_snapshot_is_refused(tmp_path, capsys):
    """A sumo-gui settings file given by --gui-settings or sumo.extra_args with a
    <snapshot file="/abs/x.png"/> made sumo-gui write a picture outside the run folder."""
    from sumo_formation.sumo import options

    bad = tmp_path / "gs.xml"
    bad.write_text('<viewsettings><snapshot file="/tmp/x.png" time="5"/></viewsettings>')
    good = tmp_path / "ok.xml"
    good.write_text('<viewsettings><viewport zoom="100" x="0" y="0"/></viewsettings>')
    with pytest.raises(options.OptionError, match="<snapshot file='/tmp/x.png'>"):
        options.check(["--gui-settings-file", str(bad)])
    options.check(["--gui-settings-file", str(good)])
    (tmp_path / "no.xml").write_text("<x")
    with pytest.raises(options.OptionError, match="not a sumo-gui settings file"):
        options.check_gui_settings(tmp_path / "no.xml")
    out = tmp_path / "out"
    assert cli.main(["run", str(PAPER), "--gui-settings", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--gui-settings" in err and "<snapshot" in err
    assert not out.exists()
