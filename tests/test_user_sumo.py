"""A user's own SUMO setup: ``[sumo] config`` (their .sumocfg), ``route_files``,
``additional_files``; the run folder's replayable ``sumo/run.sumocfg``; the refusals; and
``attach()`` on a user's simulation (its warning, its files)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from conftest import ROOT, assert_valid_summary
from sumo_formation.errors import ScenarioError
from sumo_formation.sumo.checks import load
from sumo_formation.sumo.session import sumo_binary, sumo_env

PAPER = ROOT / "scenarios" / "paper.toml"
NET = ROOT / "networks" / "straight.net.xml"
SHORT = ["simulation.duration_s=4.0", "sumo.warmup_s=40.0"]


def user_setup(folder: Path, *, step: str = "0.1", extra: str = "") -> Path:
    """A user's SUMO setup on the bundled straight network: a routes file (a vType and
    three flows), an additional file (an E1 loop), a .sumocfg naming them."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "traffic.rou.xml").write_text(
        '<routes>\n'
        '  <vType id="userCar" length="4.5" maxSpeed="33" color="0,0,255"/>\n'
        '  <route id="userRoute" edges="e0 e1 e2 e3"/>\n'
        '  <flow id="userFlowA" type="userCar" route="userRoute" begin="0" end="400" '
        'vehsPerHour="500" departLane="0" departSpeed="desired"/>\n'
        '  <flow id="userFlowB" type="userCar" route="userRoute" begin="0" end="400" '
        'vehsPerHour="400" departLane="1" departSpeed="desired"/>\n'
        '  <flow id="userFlowC" type="userCar" route="userRoute" begin="0" end="400" '
        'vehsPerHour="300" departLane="3" departSpeed="desired"/>\n'
        '</routes>\n')
    (folder / "loops.add.xml").write_text(
        '<additional>\n'
        '  <inductionLoop id="userLoop" lane="e1_0" pos="50" period="10" '
        'file="user_loop.xml"/>\n'
        '</additional>\n')
    cfg = folder / "their.sumocfg"
    cfg.write_text(
        '<configuration>\n'
        '  <input>\n'
        f'    <net-file value="{NET}"/>\n'
        '    <route-files value="traffic.rou.xml"/>\n'
        '    <additional-files value="loops.add.xml"/>\n'
        '  </input>\n'
        f'  <time><begin value="0"/><end value="30"/><step-length value="{step}"/></time>\n'
        f'  <processing><time-to-teleport value="300"/>{extra}</processing>\n'
        '  <random_number><seed value="7"/></random_number>\n'
        '</configuration>\n')
    return cfg


def scenario_file(folder: Path, body: str) -> Path:
    """A scenario extending the paper's, in ``folder`` (its paths relative to it)."""
    path = folder / "mine.toml"
    path.write_text(f'extends = "{PAPER}"\nname = "mine"\n' + body)
    return path


def with_config(folder: Path, cfg: Path, network: bool = False, more: str = "") -> Path:
    road = f'[road]\nnetwork = "{NET}"\n' if network else ""
    return scenario_file(folder, f'{road}[sumo]\nconfig = "{cfg.name}"\n{more}'
                                 '[traffic]\nenabled = false\n')


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_formation", "run", *args, "--quiet"],
                          capture_output=True, text=True, cwd=ROOT)


# ----------------------------------------------------------------------------- loading
def test_config_supplies_network_seed_and_options(tmp_path):
    cfg = user_setup(tmp_path)
    # the paper's [road] names the bundled network: the config's, accepted as is
    sc = load(with_config(tmp_path, cfg))
    assert sc.sumo.config == str(cfg.resolve())
    assert sc.road.network == str(NET.resolve())
    assert sc.seed == 0  # the paper sets its seed: the scenario's over the config's 7
    # the paper sets every [sumo] key explicitly: none left to the config
    assert sc.sumo.deferred == ()
    assert not sc.traffic.enabled
    assert sc.to_dict()["sumo"]["config"] == str(cfg.resolve())


def test_config_network_from_the_config_and_deferred_options(tmp_path):
    cfg = user_setup(tmp_path, step="0.2")
    path = tmp_path / "own.toml"
    base = (ROOT / "scenarios" / "paper-standalone.toml").resolve()
    path.write_text(f'extends = "{base}"\n[road]\nroute = ["e0", "e1", "e2", "e3"]\n'
                    f'[sumo]\nconfig = "{cfg.name}"\nwarmup_s = 20.0\n')
    sc = load(path)
    assert sc.road.network == str(NET.resolve())  # omitted: the config's
    assert sc.sumo.step_length_s == 0.2  # not set: the config's step length
    assert "time-to-teleport" in sc.sumo.deferred  # the config's 300 s holds
    assert "lateral-resolution" not in sc.sumo.deferred  # not in the config: the package's
    assert not sc.traffic.enabled  # no [traffic]: off with a config
    from sumo_formation.sumo.cosim import sumo_options

    args = sumo_options(sc).to_args(tmp_path)
    assert "--time-to-teleport" not in args and "--lateral-resolution" in args


def test_a_config_brings_its_network_over_the_one_extended(tmp_path):
    """README's own pattern: a scenario that extends paper.toml (its road.network is the
    straight road) and names a config on another network, no network of its own, runs on
    the config's network; so does --set sumo.config; a network named beside it must still
    be the config's."""
    curved = (ROOT / "networks" / "curved.net.xml").resolve()
    cfg = user_setup(tmp_path)
    cfg.write_text(cfg.read_text().replace(str(NET), str(curved)))
    path = tmp_path / "mine.toml"
    path.write_text(f'extends = "{PAPER.resolve()}"\n[sumo]\nconfig = "{cfg.name}"\n'
                    'warmup_s = 20.0\n[traffic]\nenabled = false\n')
    assert load(path).road.network == str(curved)
    sc = load(PAPER, [f'sumo.config="{cfg}"', "traffic.enabled=false"])
    assert sc.road.network == str(curved)
    assert load(PAPER, ['sumo.config=""']).road.network == str(NET.resolve())  # no config
    for order in ((f'sumo.config="{cfg}"', f'road.network="{NET}"'),
                  (f'road.network="{NET}"', f'sumo.config="{cfg}"')):
        with pytest.raises(ScenarioError, match="is not road.network"):
            load(PAPER, [*order, "traffic.enabled=false"])
    child = tmp_path / "child.toml"  # extends it, keeps its config: keeps its network
    child.write_text(f'extends = "{path.name}"\n[sumo]\nwarmup_s = 30.0\n')
    assert load(child).road.network == str(curved)
    named = tmp_path / "named.toml"  # names the straight road beside the curved config
    named.write_text(path.read_text() + f'[road]\nnetwork = "{NET}"\n')
    with pytest.raises(ScenarioError, match="is not road.network"):
        load(named)


def test_defaults_leave_summary_keys_alone():
    sc = load(PAPER)
    assert not {"config", "route_files", "additional_files", "deferred",
                "begin_s"} & set(sc.to_dict()["sumo"])


@pytest.mark.parametrize("case, problem", [
    ("missing", "no such file"),
    ("unreadable", "cannot be read as a SUMO configuration"),
    ("not_config", "not a SUMO configuration"),
    ("other_network", "is not road.network"),
    ("no_network", "names no network"),
])
def test_bad_config_is_one_line(tmp_path, case, problem):
    cfg = user_setup(tmp_path)
    if case == "missing":
        cfg.unlink()
    elif case == "unreadable":
        cfg.write_text("<configuration><input>")
    elif case == "not_config":
        cfg.write_text("<routes/>")
    elif case == "no_network":
        cfg.write_text('<configuration><input><route-files value="traffic.rou.xml"/>'
                       '</input></configuration>')
    path = with_config(tmp_path, cfg)
    if case == "other_network":
        path.write_text(path.read_text() + f'[road]\nnetwork = "{ROOT / "networks" / "curved.net.xml"}"\n')
    with pytest.raises(ScenarioError) as err:
        load(path)
    assert err.value.key == "sumo.config" and problem in str(err.value)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    out = tmp_path / "out"
    proc = run_cli(str(path), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "sumo.config" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_own_traffic_with_a_config_only_by_the_file_being_run(tmp_path):
    """traffic.enabled = true inherited from paper.toml was refused beside a config the
    user named, though the user never wrote it: the config's background, the package's
    traffic off. Written in the file being run, it is refused as before."""
    cfg = user_setup(tmp_path)
    path = scenario_file(tmp_path, f'[sumo]\nconfig = "{cfg.name}"\n')  # paper: enabled
    assert load(path).traffic.enabled is False
    path = scenario_file(tmp_path, f'[sumo]\nconfig = "{cfg.name}"\n[traffic]\n'
                                   'enabled = true\n')
    with pytest.raises(ScenarioError) as err:
        load(path)
    assert err.value.key == "traffic.enabled" and "sumo.config" in str(err.value)


def test_set_paths_are_relative_to_the_working_folder(tmp_path, monkeypatch):
    """--set road.network resolved against the scenario's folder while --set sumo.config
    resolved against the working folder; now every path --set gives is relative to the
    working folder, every path a file gives relative to that file."""
    cfg = user_setup(tmp_path / "cfg")
    monkeypatch.chdir(tmp_path)
    sc = load(PAPER, ["sumo.config=\"cfg/their.sumocfg\"",
                      f'road.network="{os.path.relpath(NET, tmp_path)}"',
                      "detectors.stations_m=[100.0]"])
    assert Path(sc.sumo.config) == cfg.resolve()
    assert Path(sc.road.network) == Path(NET).resolve()
    # the config's own network named by --set, relative to the working folder: accepted
    assert sc.traffic.enabled is False  # paper.toml's own traffic gives way to the config


def test_a_study_files_paths_are_relative_to_it(tmp_path):
    from sumo_formation import study as st

    cfg = user_setup(tmp_path / "data")
    path = tmp_path / "s.toml"
    path.write_text(f'name = "s"\nscenario = "{PAPER}"\nset = ["sumo.config=\\"data/'
                    f'{cfg.name}\\"", "detectors.stations_m=[100.0]"]\n'
                    'variants = ["background"]\n[grid]\n"traffic.demand_vph" = [800.0]\n')
    study = st.load_study(path)
    assert f'sumo.config="{cfg.resolve()}"' in study.overrides


def test_missing_route_file_is_refused(tmp_path):
    path = scenario_file(tmp_path, '[sumo]\nroute_files = ["nowhere.rou.xml"]\n')
    with pytest.raises(ScenarioError) as err:
        load(path)
    assert err.value.key == "sumo.route_files" and "nowhere.rou.xml" in str(err.value)


# ----------------------------------------------------------------------------- runs
@pytest.fixture(scope="module")
def config_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("user")
    # outputs of their own config: SUMO would write them beside the config
    # and SUMO's verbose log, which it prints on stdout
    cfg = user_setup(folder, extra='<summary-output value="their_summary.xml"/>'
                                   '<log value="logs/their.log"/><verbose value="true"/>')
    path = with_config(folder, cfg)
    out = folder / "run"
    proc = run_cli(str(path), "--out", str(out), *sum((["--set", s] for s in SHORT), []))
    assert proc.returncode == 0, proc.stderr
    # what SUMO prints lands in the run's sumo/console.log, not on the terminal
    assert proc.stdout == "", proc.stdout
    assert "Loading net-file" in (out / "sumo" / "console.log").read_text()
    return folder, out


@pytest.mark.sumo
def test_run_on_a_users_config(config_run):
    folder, out = config_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished"
    assert (folder / "user_loop.xml").is_file()  # the user's detector, where they put it
    # the config's own outputs land in the run's sumo/, by their file names
    assert (out / "sumo" / "their_summary.xml").is_file()
    assert (out / "sumo" / "their.log").is_file()
    assert not (folder / "their_summary.xml").exists() and not (folder / "logs").exists()
    for name in ("vehicles.csv", "spacing.csv", "flow.csv", "supervisor.csv",
                 "sumo/fcd.xml", "sumo/tripinfo.xml", "sumo/ssm.xml", "sumo/e1.xml"):
        assert (out / name).is_file(), name
    trips = ET.parse(out / "sumo" / "tripinfo.xml").getroot()
    types = {t.get("vType") for t in trips.iter("tripinfo")}
    ids = {t.get("id") for t in trips.iter("tripinfo")}
    assert "userCar" in types and any(i.startswith("userFlowA.") for i in ids)
    assert {"AV1", "AV2", "AV3", "AV4"} <= ids
    assert summary["sumo"]["background"]["vehicles"] > 0
    # the scenario's options over the config's: its seed, step and end
    assert summary["scenario"]["seed"] == 0
    assert summary["sumo"]["sumo_start_s"] == 40.0


@pytest.mark.sumo
def test_run_sumocfg_replays(config_run):
    _, out = config_run
    cfg = out / "sumo" / "run.sumocfg"
    root = ET.parse(cfg).getroot()
    opts = {el.tag: el.get("value") for el in root.iter() if el.get("value") is not None}
    assert opts["seed"] == "0" and opts["step-length"] == "0.1" and opts["end"] == "44.1"
    assert "traffic.rou.xml" in opts["route-files"] and "loops.add.xml" in opts["additional-files"]
    assert not any(Path(p).is_absolute() for k in ("net-file", "route-files", "additional-files")
                   for p in opts[k].split(","))
    proc = subprocess.run([str(sumo_binary("sumo")), "-c", cfg.name, "--no-step-log",
                           "--tripinfo-output", "trips.xml",
                           "--tripinfo-output.write-unfinished", "true"], cwd=cfg.parent,
                          capture_output=True, text=True, env=sumo_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    trips = ET.parse(out / "sumo" / "replay.trips.xml").getroot()
    ids = {t.get("id") for t in trips.iter("tripinfo")}
    assert any(i.startswith("userFlowA.") for i in ids) and "AV1" not in ids
    run = {t.get("id"): float(t.get("depart"))
           for t in ET.parse(out / "sumo" / "tripinfo.xml").getroot().iter("tripinfo")}
    replay = {t.get("id"): float(t.get("depart")) for t in trips.iter("tripinfo")}
    early = {v: d for v, d in run.items() if d < 39.0 and not v.startswith("AV")}
    assert early and all(replay.get(v) == d for v, d in early.items())  # the same traffic
    assert (out / "sumo" / "replay.e1.xml").is_file()  # the run's own e1.xml untouched


@pytest.mark.sumo
def test_bundled_run_sumocfg_replays(tmp_path):
    from sumo_formation.sumo.checks import load as load_checked
    from sumo_formation.sumo.cosim import run_cosim

    sc = load_checked(PAPER, SHORT)
    run_cosim(sc, tmp_path)
    cfg = tmp_path / "sumo" / "run.sumocfg"
    proc = subprocess.run([str(sumo_binary("sumo")), "-c", str(cfg), "--no-step-log",
                           "--tripinfo-output", str(tmp_path / "trips.xml"),
                           "--tripinfo-output.write-unfinished", "true"],
                          capture_output=True, text=True, env=sumo_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    replay = {t.get("id"): t.get("depart")
              for t in ET.parse(tmp_path / "replay.trips.xml").getroot().iter("tripinfo")}
    run = {t.get("id"): t.get("depart")
           for t in ET.parse(tmp_path / "sumo" / "tripinfo.xml").getroot().iter("tripinfo")}
    # the warm-up, before the formation entered, is the same traffic: same ids, same times
    early = {v: d for v, d in run.items() if float(d) < 39.0 and not v.startswith("AV")}
    assert early and all(float(replay.get(v, "nan")) == float(d) for v, d in early.items())
    assert not any(v.startswith("AV") for v in replay)


@pytest.mark.sumo
def test_route_and_additional_files_are_added(tmp_path):
    user_setup(tmp_path)
    path = scenario_file(tmp_path, '[sumo]\nroute_files = ["traffic.rou.xml"]\n'
                                   'additional_files = ["loops.add.xml"]\n')
    out = tmp_path / "run"
    proc = run_cli(str(path), "--out", str(out), *sum((["--set", s] for s in SHORT), []))
    assert proc.returncode == 0, proc.stderr
    trips = ET.parse(out / "sumo" / "tripinfo.xml").getroot()
    types = {t.get("vType") for t in trips.iter("tripinfo")}
    assert "userCar" in types and len(types) > 2  # theirs and the package's background
    assert (tmp_path / "user_loop.xml").is_file()
    sc = load(path)
    assert sc.sumo.route_files == (str((tmp_path / "traffic.rou.xml").resolve()),)


@pytest.mark.sumo
def test_id_clash_is_refused(tmp_path):
    cfg = user_setup(tmp_path)
    rou = tmp_path / "traffic.rou.xml"
    rou.write_text(rou.read_text().replace('id="userRoute"', 'id="formation"')
                   .replace('route="userRoute"', 'route="formation"'))
    path = with_config(tmp_path, cfg)
    out = tmp_path / "run"
    proc = run_cli(str(path), "--out", str(out), *sum((["--set", s] for s in SHORT), []))
    assert proc.returncode == 2, proc.stderr
    assert "'formation'" in proc.stderr and "sumo.config" in proc.stderr
    assert not out.exists()


# ----------------------------------------------------------------------------- attach
@pytest.mark.sumo
def test_attach_warns_and_writes_what_run_writes(tmp_path):
    import libsumo

    from sumo_formation.sumo.formations.runtime import attach

    cfg = user_setup(tmp_path)
    libsumo.start([str(sumo_binary("sumo")), "-c", str(cfg), "--no-step-log", "--no-warnings",
                   "--end", "100"])
    try:
        for _ in range(300):
            libsumo.simulationStep()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            formation = attach(PAPER, libsumo, overrides=["simulation.duration_s=3.0"])
        lateral = [w for w in caught if "lateral-resolution" in str(w.message)]
        assert len(lateral) == 1 and issubclass(lateral[0].category, RuntimeWarning)
        while formation.active:
            libsumo.simulationStep()
        out = formation.write(tmp_path / "mine")
    finally:
        libsumo.close()
    names = {p.name for p in out.iterdir()}
    assert {"vehicles.csv", "triggers.csv", "events.csv", "spacing.csv", "summary.json",
            "supervisor.csv", "leader.csv"} <= names
    assert not {"flow.csv", "collisions.csv"} & names  # SUMO's outputs: the user's
    summary = assert_valid_summary(out)
    assert summary["kind"] == "attached"
    sumo = summary["sumo"]
    assert sumo["sumo_start_s"] == 30.0 and sumo["supervisor"]["interventions"] >= 0
    assert sumo["collisions"] is None and sumo["background"] is None
    assert set(sumo) == {"sumo_start_s", "insertion", "supervisor", "collisions",
                         "conflicts", "background"}
    assert list(pd.read_csv(out / "supervisor.csv").columns)  # the run's header


@pytest.mark.sumo
def test_attach_with_sublane_model_does_not_warn(tmp_path):
    import libsumo

    from sumo_formation.sumo.formations.runtime import attach

    cfg = user_setup(tmp_path, extra='<lateral-resolution value="0.8"/>')
    libsumo.start([str(sumo_binary("sumo")), "-c", str(cfg), "--no-step-log", "--no-warnings"])
    try:
        for _ in range(100):
            libsumo.simulationStep()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            formation = attach(PAPER, libsumo, overrides=["simulation.duration_s=0.5"])
        while formation.active:
            libsumo.simulationStep()
    finally:
        libsumo.close()


def test_an_id_clash_behind_an_include_is_found(tmp_path):
    """<include href> in a route file slipped past the formation-id check (the run failed
    late, in SUMO): the included files are read too, relative to the file that names
    them, element by element (a gzipped file's elements dropped as read)."""
    import gzip

    from sumo_formation.sumo.cosim import _first_clash

    (tmp_path / "sub").mkdir()
    with gzip.open(tmp_path / "sub" / "more.rou.xml.gz", "wt") as f:
        f.write('<routes>' + "".join(f'<vehicle id="bg{k}" depart="0"/>' for k in range(5000))
                + '<vehicle id="AV1" depart="1"/></routes>')
    (tmp_path / "main.rou.xml").write_text(
        '<routes><vType id="userCar"/><include href="sub/more.rou.xml.gz"/></routes>')
    assert _first_clash(tmp_path / "main.rou.xml", {"AV1", "formation"}) == "AV1"
    assert _first_clash(tmp_path / "main.rou.xml", {"nobody"}) is None
    (tmp_path / "loop.rou.xml").write_text('<routes><include href="loop.rou.xml"/></routes>')
    with pytest.raises(ValueError, match="nested deeper than"):
        _first_clash(tmp_path / "loop.rou.xml", {"AV1"})
