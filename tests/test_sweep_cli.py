"""Studies from the command line (issue 17): ``sweep STUDY --seeds --grid --variants``,
``report STUDY --out DIR``, ``plot`` on a sweep's folder and on a case whose fcd.xml the
sweep deleted, and the figures' labels in words with units.

The SUMO cases are short (30 s warm-up, 10 s of formation with its switch at 5 s): the
SUMO tests run two cases, about half a minute on two cores.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sumo_formation import cli
from sumo_formation import study as st
from sumo_formation.errors import FormationError
from sumo_formation.plots.labels import LABELS, difference_label, label, value_label

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper.toml"
BUNDLED = ROOT / "scenarios" / "study-switch-impact.toml"
SHORT = ['"sumo.warmup_s=30.0"', '"simulation.duration_s=10.0"', '"formation.1.t_s=5.0"']


def write_study(folder: Path, name: str = "mini") -> Path:
    """Two demands, three variants (every variant against background), one seed."""
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\nscenario = "{PAPER}"\nset = [{", ".join(SHORT)}]\n'
                    'seeds = [0, 1]\nvariants = ["background", "native", "formation"]\n'
                    '[grid]\n"traffic.demand_vph" = [800.0, 2400.0]\n')
    return path


def run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_formation", *args],
                          capture_output=True, text=True, timeout=timeout)


# --------------------------------------------------------------------------- no SUMO
def test_the_issue_selection_is_two_cases_of_the_full_study():
    sel = st.parse_selection("0", ["traffic.demand_vph=1600"], "background,formation")
    small = st.load_study(BUNDLED, select=sel)
    full = st.load_study(BUNDLED)
    assert [c.id for c in small.cases()] == ["background__demand_vph-1600__seed-0",
                                             "formation__demand_vph-1600__seed-0"]
    # the same cases as the full study's (same ids and inputs): a full sweep into the same
    # folder reuses them, and the other way round
    by_id = {c.id: c for c in full.cases()}
    for case in small.cases():
        assert case.overrides == by_id[case.id].overrides
        assert small.fingerprint(case) == full.fingerprint(by_id[case.id])
    assert small.grid == (("traffic.demand_vph", (1600.0,)),)  # 1600 read as the study's 1600.0
    assert small.comparisons == (("formation", "background"),)
    assert ("formation", "native") in small.dropped and len(small.dropped) == 6
    assert small.selection.to_dict() == {"seeds": [0], "grid": {"traffic.demand_vph": [1600.0]},
                                         "variants": ["background", "formation"]}


def test_a_key_the_study_does_not_sweep_becomes_a_grid_key():
    sel = st.parse_selection(None, ["trigger.rule=static,dynamic", "traffic.demand_vph=800,1200"],
                             "formation")
    s = st.load_study(BUNDLED, select=sel)
    assert s.grid == (("traffic.demand_vph", (800.0, 1200.0)), ("trigger.rule", ("static", "dynamic")))
    assert s.plot_x == "traffic.demand_vph" and s.seeds == (0, 1, 2, 3, 4)
    assert len(s.cases()) == 2 * 2 * 5
    assert s.cases()[0].id == "formation__demand_vph-800__rule-static__seed-0"
    assert 'trigger.rule="static"' in s.cases()[0].overrides


@pytest.mark.parametrize("values, expected", [
    ("1600", (1600,)), ("800,1600.5", (800, 1600.5)), ('"a,b",c', ("a,b", "c")),
    ("static, dynamic", ("static", "dynamic")), ("[1, 2],[3]", ([1, 2], [3])),
    ("true,false", (True, False))])
def test_grid_values_read_as_toml_values(values, expected):
    sel = st.parse_selection(grid=[f"k={values}"])
    assert sel.grid == (("k", expected),)


BAD = [
    (["--seeds", "a"], "--seeds: 'a' is not a seed"),
    (["--seeds", "0,x1"], "--seeds: 'x1' is not a seed"),
    (["--seeds", "-1"], "--seeds: '-1' is not a seed"),
    (["--seeds", ""], "--seeds: an empty list"),
    (["--seeds", "0,,1"], "--seeds: '0,,1' has an empty item"),
    (["--seeds", "1,1"], "--seeds: '1' is given twice"),
    (["--variants", "background,nativ"], "--variants: 'nativ' is not a variant of switch-impact"),
    (["--variants", ""], "--variants: an empty list"),
    (["--grid", "traffic.demnd_vph=800"], "--grid traffic.demnd_vph: not a key of the scenario "
                                          "paper.toml"),
    (["--grid", "traffic.demand_vph="], "--grid traffic.demand_vph: no values"),
    (["--grid", "traffic.demand_vph=-5"], "--grid traffic.demand_vph=-5: must be >= 0"),
    (["--grid", "traffic.demand_vph=800,800.0"], "--grid traffic.demand_vph: repeats a value"),
    (["--grid", "traffic.demand_vph"], "--grid: 'traffic.demand_vph': expected KEY=V1,V2"),
    (["--grid", "simulation.seed=1,2"], "--grid simulation.seed: the seed is set by --seeds"),
    (["--grid", "traffic.demand_vph=800", "--grid", "traffic.demand_vph=1600"],
     "--grid traffic.demand_vph: given twice"),
]


@pytest.mark.parametrize("more, message", BAD, ids=[" ".join(m) for m, _ in BAD])
def test_bad_selection_is_one_line_naming_the_option_exit_2(tmp_path, capsys, more, message):
    out = tmp_path / "out"
    assert cli.main(["sweep", str(BUNDLED), "--out", str(out), *more]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"sumo-formation: error: {message}"), err
    assert not out.exists()


def _fake_sweep(folder: Path, select: st.Selection | None = None) -> tuple[st.Study, Path]:
    """A sweep's folder as a sweep writes it before any case ran (study.json, cases/)."""
    from sumo_formation.study.runner import _study_json

    study = st.load_study(BUNDLED, select=select)
    out = folder / "sweep"
    (out / "cases").mkdir(parents=True)
    (out / "study.json").write_text(json.dumps(_study_json(study, None)))
    return study, out


def test_the_selection_is_read_back_from_study_json(tmp_path):
    sel = st.parse_selection("3", ["traffic.demand_vph=800"], "native,formation")
    study, out = _fake_sweep(tmp_path, sel)
    back = st.load_swept(out)
    assert [c.id for c in back.cases()] == [c.id for c in study.cases()]
    assert back.comparisons == (("formation", "native"),) and back.seeds == (3,)
    # without a selection study.json holds none (a plain sweep's study.json as before)
    _, plain = _fake_sweep(tmp_path / "plain")
    data = json.loads((plain / "study.json").read_text())
    assert "selection" not in data and "dropped_comparisons" not in data
    assert list(data)[-1] == "cases"


def test_plot_on_a_sweep_folder_draws_the_study_figures_with_labels(tmp_path, capsys,
                                                                    monkeypatch):
    from matplotlib.figure import Figure

    _, out = _fake_sweep(tmp_path, st.parse_selection("0", [], "background,formation"))
    drawn: list[list[tuple[str, str]]] = []
    save = Figure.savefig

    def record(fig, fname, *a, **kw):
        drawn.append([(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes])
        return save(fig, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", record)
    assert cli.main(["plot", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert str(out / "plots" / "bg_time_loss_s.png") in printed
    assert (out / "plots" / "throughput_vph.png").stat().st_size > 1000
    assert len(drawn) == len(list((out / "plots").glob("*.png")))
    labels = {lab for axes in drawn for lab in axes}
    assert ("Demand [veh/h]", "Background time loss [s]") in labels
    assert ("Demand [veh/h]", "Collisions [events]") in labels
    assert not any("_" in x or "_" in y for x, y in labels), labels
    assert cli.main(["plot", str(out), "--animate"]) == 2
    assert "sweep's folder" in capsys.readouterr().err


def test_report_of_a_study_file_needs_its_sweep_folder(tmp_path, capsys):
    assert cli.main(["report", str(BUNDLED)]) == 2
    assert "needs --out DIR" in capsys.readouterr().err
    assert cli.main(["report", str(BUNDLED), "--out", str(tmp_path / "none")]) == 2
    assert "--out" in capsys.readouterr().err
    other = tmp_path / "other"
    (other / "cases").mkdir(parents=True)
    (other / "study.json").write_text(json.dumps({"name": "elsewhere", "study_file": "x"}))
    assert cli.main(["report", str(BUNDLED), "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a sweep of the study 'elsewhere'" in err[0]
    _, out = _fake_sweep(tmp_path)  # study.json, but no tables yet
    assert cli.main(["report", str(BUNDLED), "--out", str(out)]) == 2
    assert "no cases.csv" in capsys.readouterr().err


def test_every_metric_and_bundled_grid_key_has_a_label():
    from sumo_formation.explore.measure import COLUMNS_DOC
    from sumo_formation.explore.report import PLOTTED
    from sumo_formation.study.metrics import (ChannelMetricsConfig, MetricsConfig,
                                              TrafficMetricsConfig)

    names = (MetricsConfig().headline() + TrafficMetricsConfig().headline()
             + ChannelMetricsConfig().headline()
             + list(COLUMNS_DOC) + list(PLOTTED))
    for path in sorted((ROOT / "scenarios").glob("study-*.toml")):
        names += st.load_study(path).grid_keys
    for name in names:
        text = label(name)
        assert "_" not in text and text.endswith("]"), (name, text)  # words, with a unit
    assert label("bg_time_loss_s") == "Background time loss [s]"
    assert label("traffic.demand_vph") == "Demand [veh/h]"
    assert label("collisions") == "Collisions [events]"
    assert label("formations.share") == "Share of the demand in formations [-]"
    assert label("conflicts_ttc_lt_1.5s") == "Conflicts with TTC below 1.5 s [events]"
    assert difference_label("bg_time_loss_s") == "Δ background time loss [s]"
    assert value_label("traffic.demand_vph", "1600") == "demand 1600 veh/h"


def test_explore_figures_are_labelled_in_words(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import numpy as np
    from matplotlib.figure import Figure

    from sumo_formation.explore.report import PLOTTED, plot_front

    rng = np.random.default_rng(0)
    n = 12
    df = pd.DataFrame({"id": [f"c{i}" for i in range(n - 1)] + ["paper"],
                       "marker": [""] * (n - 1) + ["paper"],
                       "status": ["finished"] * n, "pareto": [i % 3 == 0 for i in range(n)],
                       "trigger.phi": rng.uniform(0.2, 3.0, n),
                       "controller.o1": rng.uniform(3.0, 12.0, n),
                       **{m: rng.uniform(0.1, 1.0, n) for m in PLOTTED}})
    spec = SimpleNamespace(name="tiny", key_names=["trigger.phi", "controller.o1"],
                           keys=[SimpleNamespace(key="trigger.phi", log=True)])
    seen = []
    save = Figure.savefig

    def record(fig, fname, *a, **kw):  # fname: a temporary name, renamed when written
        seen.append([(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes
                     if ax.get_visible()])
        return save(fig, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", record)
    paths = plot_front(spec, df, tmp_path / "plots")
    drawn = {p.name: axes for p, axes in zip(paths, seen, strict=True)}
    assert drawn["pareto.png"][0] == ("Lowest trigger savings over the vehicles (10 ms "
                                      "basis) [%]", "Largest position error at the error "
                                      "times [m]")
    assert ("Trigger threshold phi [m/s²]", "Jerk after settling, RMS [m/s³]") in \
        drawn["jerk_rms_mps3.png"]
    assert ("Position gain o1 [1/s]", "Smallest footprint gap [m]") in drawn["min_gap_m.png"]
    assert not any("_" in x + y for axes in drawn.values() for x, y in axes)


@pytest.mark.parametrize("name, expected", [
    ("traffic.lane_demand_vph", "Lane demand [veh/h]"), ("sumo.some_gap_m", "Some gap [m]"),
    ("road.start_m", "Start [m]"), ("x.wait_time_s", "Wait time [s]"),
    ("formation.1.t_s", "Formation 1 t [s]"), ("foo.bar_baz", "Bar baz"),
    ("sumo.accel_mps2", "Accel [m/s²]")])
def test_unknown_keys_read_as_words_with_their_unit_suffix(name, expected):
    assert name not in LABELS
    assert label(name) == expected


def _traffic_case(folder: Path, speed: str = "30.0") -> Path:
    """The files plots/traffic.py reads of a case with formations in the demand, without
    sumo/fcd.xml."""
    d = folder / "case"
    (d / "sumo").mkdir(parents=True)
    (d / "summary.json").write_text("{}")
    (d / "formations.csv").write_text(
        "formation,origin,entered_s,status,travel_time_s,time_loss_s,peak_lateral_speed_mps\n"
        "F0,main,1.0,left,60.0,5.0,0.4\nF1,ramp,9.0,left,65.0,7.0,0.6\n")
    (d / "flow.csv").write_text("station,begin_s,flow_vph,speed_mps\n"
                                f"0,0.0,1200.0,{speed}\n0,60.0,1500.0,{speed}\n")
    return d


def test_traffic_case_without_fcd_draws_the_other_figures(tmp_path):
    from sumo_formation.plots.readers import RunFolderError
    from sumo_formation.plots.traffic import traffic_figures

    d = _traffic_case(tmp_path)
    with pytest.raises(RunFolderError, match="fcd.xml: missing"):  # outside a sweep
        traffic_figures(d)
    assert not (d / "figures").exists()
    said: list[str] = []
    paths = traffic_figures(d, warn=said.append, without_fcd="deleted by the sweep")
    assert [p.name for p in paths] == ["stations.png", "formations.png"]
    assert len(said) == 1 and "spacetime.png not drawn" in said[0]
    # drawing that fails before anything is written leaves no figures/ folder
    bad = _traffic_case(tmp_path / "bad", speed="fast")
    with pytest.raises(TypeError):
        traffic_figures(bad, warn=said.append, without_fcd="deleted by the sweep")
    assert not (bad / "figures").exists()


# --------------------------------------------------------------------------- with SUMO
@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reduced")
    path = write_study(folder)
    out = folder / "out"
    proc = run("sweep", str(path), "--seeds", "0", "--grid", "traffic.demand_vph=2400",
               "--variants", "background,formation", "--out", str(out), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    return path, out, proc


@pytest.mark.sumo
def test_sweep_runs_only_the_selected_cases_and_resumes(reduced):
    path, out, proc = reduced
    assert "2 cases: 2 finished" in proc.stdout and "2 run now" in proc.stdout
    assert proc.stderr.strip() == ("sumo-formation: note: --variants drops the comparison "
                                   "native - background (a variant not run); effects.csv "
                                   "compares: formation - background")
    cases = pd.read_csv(out / "cases.csv")
    assert list(cases.case_id) == ["background__demand_vph-2400__seed-0",
                                   "formation__demand_vph-2400__seed-0"]
    assert (cases.status == "finished").all()
    assert sorted(p.name for p in (out / "cases").iterdir()) == list(cases.case_id)
    eff = pd.read_csv(out / "effects.csv")
    assert set(zip(eff.variant, eff.baseline)) == {("formation", "background")}
    data = json.loads((out / "study.json").read_text())
    assert data["selection"]["variants"] == ["background", "formation"]
    assert data["seeds"] == [0] and data["grid"] == {"traffic.demand_vph": [2400.0]}
    again = run("sweep", str(path), "--seeds", "0", "--grid", "traffic.demand_vph=2400",
                "--variants", "background,formation", "--out", str(out), "--no-plots")
    assert again.returncode == 0, again.stderr
    assert "0 run now" in again.stdout and "2 already finished" in again.stdout


@pytest.mark.sumo
def test_report_of_the_study_file_is_the_report_of_the_folder(reduced):
    path, out, _ = reduced
    new = run("report", str(path), "--out", str(out), timeout=120)
    old = run("report", str(out), timeout=120)
    assert new.returncode == 0 and old.returncode == 0, new.stderr + old.stderr
    assert new.stdout == old.stdout
    assert new.stdout.startswith("Study `mini`: 2 cases, 2 finished; seeds 0.")
    assert "| 2400 | formation - background |" in new.stdout
    assert "native" not in new.stdout
    piped = subprocess.run(f"{sys.executable} -m sumo_formation report {path} --out {out} "
                           "| head -1", shell=True, capture_output=True, text=True, timeout=120)
    assert piped.stdout.startswith("Study `mini`") and piped.stderr == ""


@pytest.mark.sumo
def test_plot_on_a_case_without_fcd_draws_what_it_can(reduced, tmp_path):
    _, out, _ = reduced
    case = out / "cases" / "formation__demand_vph-2400__seed-0"
    assert not (case / "sumo" / "fcd.xml").exists()  # keep_fcd = false deleted it
    proc = run("plot", str(case), timeout=300)
    assert proc.returncode == 0, proc.stderr
    written = sorted(p.name for p in (case / "figures").iterdir())
    assert {"tracking.png", "snapshots.png", "flow.png", "ttc.png",
            "trigger_table.md"} <= set(written)
    assert "spacetime.png" not in written
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "fcd.xml: missing" in err[0] and "spacetime.png not drawn" in err[0]
    assert "keep_fcd = true" in err[0]
    # a case with no formation run in it: a pointer to the study's figures, no figures/
    bg = out / "cases" / "background__demand_vph-2400__seed-0"
    proc = run("plot", str(bg), timeout=120)
    assert proc.returncode == 2 and f"sumo-formation plot {out}" in proc.stderr
    assert not (bg / "figures").exists()
    # outside a sweep the same folder without fcd.xml is refused, as a damaged run
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(case), str(copy)], check=True)
    subprocess.run(["rm", "-r", str(copy / "figures")], check=True)
    proc = run("plot", str(copy), timeout=120)
    assert proc.returncode == 2 and "fcd.xml: missing" in proc.stderr
    assert not (copy / "figures").exists()


@pytest.mark.sumo
def test_plot_on_the_sweep_folder_redraws_its_plots(reduced, tmp_path):
    _, out, _ = reduced
    dest = tmp_path / "plots"
    proc = run("plot", str(out), "--out", str(dest), timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in dest.iterdir()) == sorted(p.name for p in (out / "plots").iterdir())


@pytest.mark.parametrize("address", ["foo", "tcp://127.0.0.1", "127.0.0.1:port"])
def test_a_scheduler_that_is_no_address_is_one_line(tmp_path, address):
    """--scheduler foo ended in distributed's ValueError traceback after the sweep had
    made its folder; now one line, exit code 2, nothing written."""
    out = tmp_path / "out"
    for command in ("sweep", "explore"):
        target = BUNDLED if command == "sweep" else ROOT / "scenarios" / "explore-paper.toml"
        proc = subprocess.run([sys.executable, "-m", "sumo_formation", command, str(target),
                               "--out", str(out), "--scheduler", address],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, (command, proc.stderr[-2000:])
        assert proc.stderr == (f"sumo-formation: error: --scheduler {address}: not a Dask "
                               "scheduler address (e.g. tcp://127.0.0.1:8786)\n")
        assert not out.exists()
