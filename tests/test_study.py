"""Traffic-impact studies: the study file, paired seeds, the same cases.csv from one
process, two processes and a Dask cluster, a failed case recorded, resuming a killed
sweep, and the effect table's statistics.

The SUMO cases are short (30 s warm-up, 10 s of formation with its switch moved to 5 s),
so the file runs in about a minute on two cores.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_formation import study as st
from sumo_formation.errors import ScenarioError
from sumo_formation.study.metrics import MetricsConfig, merged_conflicts

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper.toml"
BUNDLED = ROOT / "scenarios" / "study-switch-impact.toml"
SHORT = ['"sumo.warmup_s=30.0"', '"simulation.duration_s=10.0"', '"formation.1.t_s=5.0"']


def write_study(folder: Path, name: str = "mini", grid: str = '"traffic.demand_vph" = [800.0, 2400.0]',
                seeds: str = "[0]", variants: str = '["background", "native", "formation"]',
                extra: str = "") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\nscenario = "{PAPER}"\nset = [{", ".join(SHORT)}]\n'
                    f"seeds = {seeds}\nvariants = {variants}\n{extra}\n[grid]\n{grid}\n")
    return path


def sweep_cmd(study: Path, out: Path, *more: str) -> list[str]:
    return [sys.executable, "-m", "sumo_formation", "sweep", str(study), "--out", str(out),
            *more]


# --------------------------------------------------------------------------- no SUMO
def test_bundled_study_loads_with_its_grid():
    s = st.load_study(BUNDLED)
    cases = s.cases()
    demands = dict(s.grid)["traffic.demand_vph"]
    assert len(demands) >= 3 and len(s.seeds) >= 3
    kinds = {v.kind for v in s.variants}
    assert {"background", "native", "formation"} <= kinds
    assert len(cases) == len(demands) * len(s.seeds) * len(s.variants)
    assert len({c.id for c in cases}) == len(cases)
    c = cases[0]
    assert c.id == "background__demand_vph-800__seed-0"
    assert c.overrides[-2:] == ("traffic.demand_vph=800.0", "simulation.seed=0")
    # deterministic: the same ids and fingerprints from a second load
    again = st.load_study(BUNDLED)
    assert [x.id for x in again.cases()] == [x.id for x in cases]
    assert again.fingerprint(again.cases()[5]) == s.fingerprint(cases[5])
    # an override changes the fingerprint (a rerun redoes the case)
    other = st.load_study(BUNDLED, ["sumo.warmup_s=60.0"])
    assert other.fingerprint(other.cases()[0]) != s.fingerprint(cases[0])


@pytest.mark.parametrize("text,key", [
    ('grid = { "traffic.demand_vph" = [] }', "grid.traffic.demand_vph"),
    ('[grid]\n"traffic.demand_vph" = [-5.0]', "traffic.demand_vph"),
    ('variants = ["background", "nativ"]', "variants.nativ.kind"),
    ('[variants.native]\nkind = "native"\ncar_following = "Bogus"', "variants.native.car_following"),
    ('[variants.native]\nkind = "native"\ntypo = 1', "variants.native.typo"),
    ('baseline = "nothing"', "baseline"),
    ('[metrics]\nthroughput_station_m = 1234.0', "metrics.throughput_station_m"),
    ('[metrics]\nttc_thresholds_s = [5.0]', "metrics.ttc_thresholds_s"),
    ("seeds = 0", "seeds"),
    ("unknown = 1", "unknown"),
])
def test_bad_study_is_one_line_exit_2(tmp_path, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(f'scenario = "{PAPER}"\n{text}\n')
    with pytest.raises(ScenarioError) as err:
        st.load_study(path)
    assert f": {key}: " in str(err.value)
    out = tmp_path / "out"
    proc = subprocess.run(sweep_cmd(path, out), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr and f": {key}: " in lines[0]
    assert not out.exists()


def test_toml_values_round_trip():
    import tomllib

    for v in (800.0, 3, True, "static", [[1.0, 2.0], [3.0, 4.5]], 1e-3, "a \"q\""):
        assert tomllib.loads(f"v = {st.toml_value(v)}")["v"] == v


def test_effects_are_paired_differences_with_t_intervals():
    from scipy import stats

    study = st.load_study(BUNDLED)
    seeds = list(study.seeds)
    base = np.array([10.0, 12.0, 11.0, 13.0, 9.0])[: len(seeds)]
    diff = np.array([1.0, 3.0, 2.0, 2.5, 1.5])[: len(seeds)]
    rows = []
    for demand in dict(study.grid)["traffic.demand_vph"]:
        for i, seed in enumerate(seeds):
            for v in study.variants:
                m = {name: np.nan for name in study.metrics.headline()}
                m["bg_time_loss_s"] = base[i] + (diff[i] if v.name == "formation" else 0.0)
                rows.append({"case_id": f"{v.name}-{demand}-{seed}", "variant": v.name,
                             "kind": v.kind, "traffic.demand_vph": demand, "seed": seed,
                             "status": "finished", "warmup_sha": f"sha{seed}", **m})
    cases = pd.DataFrame(rows)
    eff = st.effect_table(study, cases)
    row = eff[(eff.variant == "formation") & (eff.baseline == "background")
              & (eff.metric == "bg_time_loss_s") & (eff["traffic.demand_vph"] == 800.0)]
    assert len(row) == 1
    r = row.iloc[0]
    n = len(seeds)
    half = stats.t.ppf(0.975, n - 1) * diff.std(ddof=1) / math.sqrt(n)
    assert r.n == n and r.diff_mean == pytest.approx(diff.mean())
    assert r.ci95_low == pytest.approx(diff.mean() - half)
    assert r.ci95_high == pytest.approx(diff.mean() + half)
    assert r.baseline_mean == pytest.approx(base.mean())
    # a metric missing in the baseline (tracking RMS of 'background') gives no row
    assert not ((eff.baseline == "background") & (eff.metric == "tracking_rms_m")).any()
    # a pair whose warm-ups differ is not a pair
    cases.loc[(cases.variant == "formation") & (cases.seed == seeds[0]), "warmup_sha"] = "other"
    eff = st.effect_table(study, cases)
    r = eff[(eff.variant == "formation") & (eff.baseline == "background")
            & (eff.metric == "bg_time_loss_s") & (eff["traffic.demand_vph"] == 800.0)].iloc[0]
    assert r.n == n - 1 and r.unpaired == 1


def test_one_sided_ssm_records_are_one_conflict():
    ssm = pd.DataFrame({
        "ego": ["a", "b", "a", "c"], "foe": ["b", "a", "b", "a"],
        "begin_s": [10.0, 10.1, 30.0, 12.0], "end_s": [14.0, 14.0, 31.0, 13.0],
        "min_ttc_s": [1.2, 1.1, 2.5, np.nan], "min_ttc_time_s": [12.0, 12.1, 30.5, np.nan]})
    m = merged_conflicts(ssm)
    assert len(m) == 3  # (a, b) at 10-14 s once, (a, b) at 30 s, (a, c)
    first = m[(m.a == "a") & (m.b == "b")].sort_values("begin_s").iloc[0]
    assert first.min_ttc_s == 1.1 and first.end_s == 14.0
    assert MetricsConfig().conflict_names() == ["conflicts_ttc_lt_1.5s", "conflicts_ttc_lt_3s"]


# --------------------------------------------------------------------------- SUMO


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    """The mini study run with two local processes."""
    folder = tmp_path_factory.mktemp("study")
    path = write_study(folder, extra="[metrics]\nthroughput_station_m = 1100.0")
    out = folder / "w2"
    proc = subprocess.run(sweep_cmd(path, out, "--workers", "2"), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return path, out, proc


@pytest.mark.sumo
def test_sweep_writes_cases_effects_plots_and_run_folders(mini):
    path, out, proc = mini
    study = st.load_study(path)
    cases = pd.read_csv(out / "cases.csv")
    assert list(cases.case_id) == [c.id for c in study.cases()]
    assert (cases.status == "finished").all()
    for name in study.metrics.headline():
        assert name in cases.columns
    # formation-only metrics
    form = cases[cases.kind == "formation"]
    assert form.tracking_rms_m.notna().all() and (form.trigger_savings_pct > 50).all()
    assert cases[cases.kind != "formation"].tracking_rms_m.isna().all()
    assert (cases.throughput_vph > 0).all() and (cases.bg_mean_speed_mps > 5).all()
    for run_dir in cases.run_dir:
        d = out / run_dir
        marker = json.loads((d / "case.json").read_text())
        assert marker["status"] == "finished"
        assert (d / "flow.csv").exists() and (d / "sumo" / "tripinfo.xml").exists()
        assert not (d / "sumo" / "fcd.xml").exists()  # keep_fcd = false
    assert (out / cases.run_dir[cases.kind == "formation"].iloc[0] / "vehicles.csv").exists()
    # the native vehicles entered at the start, where the formation's do
    for run_dir in cases.run_dir[cases.kind == "native"]:
        notes = json.loads((out / run_dir / "case.json").read_text())["notes"]["native"]
        assert notes["departed_late"] == {} and notes["not_departed"] == []
        assert {r["vehicle"] for r in notes["lane_requests"]} == {"AV1", "AV2", "AV3", "AV4"}
    eff = pd.read_csv(out / "effects.csv")
    assert set(eff.baseline) == {"background"}
    assert set(eff.variant) == {"native", "formation"}
    assert (eff.n == 1).all() and eff.ci95_low.isna().all()  # one seed: no interval
    for name in study.metrics.headline():
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000
    assert (out / "plots" / "effects-vs-background.png").exists()
    assert "6 finished" in proc.stdout
    text = st.report_markdown(study, out)
    assert "| 2400 | formation - background |" in text and "Levels" in text


@pytest.mark.sumo
def test_variants_see_the_same_background_until_the_start(mini):
    """Same seed: the warm-up (every fcd timestep before the formation's start) is the
    same byte for byte in all three variants; afterwards they differ."""
    _, out, _ = mini
    cases = pd.read_csv(out / "cases.csv")
    for demand, cell in cases.groupby("traffic.demand_vph"):
        assert cell.warmup_sha.nunique() == 1, cell[["variant", "warmup_sha"]]
        assert cell.bg_vehicles.nunique() == 1 and cell.cleared.nunique() == 1
        markers = [json.loads((out / d / "case.json").read_text()) for d in cell.run_dir]
        assert len({tuple(m["cleared_ids"]) for m in markers}) == 1
        assert len({m["sumo_start_s"] for m in markers}) == 1
    # the demands differ, and the variants differ after the start
    assert cases.warmup_sha.nunique() == 2
    heavy = cases[cases["traffic.demand_vph"] == 2400.0].set_index("variant")
    assert heavy.bg_time_loss_s["native"] != heavy.bg_time_loss_s["background"]
    assert heavy.bg_time_loss_s["formation"] != heavy.bg_time_loss_s["background"]


@pytest.mark.sumo
def test_cases_csv_identical_for_one_two_workers_and_dask(mini):
    """The same cases give the same rows, byte for byte, whether the sweep ran them on
    two local workers (the mini study's whole grid), one, or a Dask cluster (its heavier
    demand's cell, ``--grid``, so that the cluster's three cases run beside each other)."""
    distributed = pytest.importorskip("distributed")
    path, out2, _ = mini
    cell = ("--grid", "traffic.demand_vph=2400.0")
    out1 = out2.parent / "w1"
    proc = subprocess.run(sweep_cmd(path, out1, "--workers", "1", "--quiet", *cell),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    outd = out2.parent / "dask"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        proc = subprocess.run(sweep_cmd(path, outd, "--scheduler", cluster.scheduler_address,
                                        *cell), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "Dask at tcp://127.0.0.1" in proc.stdout

    def rows(folder: Path, name: str) -> list[str]:
        head, *body = (folder / name).read_text().splitlines()
        return [head] + [r for r in body if "2400" in r]

    ref = rows(out2, "cases.csv")
    assert len(ref) == 4  # the header and the cell's three variants
    assert (out1 / "cases.csv").read_text().splitlines() == ref
    assert (outd / "cases.csv").read_text().splitlines() == ref
    assert (outd / "effects.csv").read_bytes() == (out1 / "effects.csv").read_bytes()
    assert rows(outd, "effects.csv") == rows(out2, "effects.csv")


@pytest.mark.sumo
def test_failed_case_is_recorded_and_the_sweep_goes_on(tmp_path):
    # valid as a scenario, refused by SUMO when the case starts it
    path = write_study(tmp_path, "failing", grid='"sumo.extra_args" = [[], ["--max-num-vehicles", "abc"]]',
                       variants='["background"]')
    out = tmp_path / "out"
    proc = subprocess.run(sweep_cmd(path, out, "--workers", "2", "--no-plots"),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    cases = pd.read_csv(out / "cases.csv", keep_default_na=False)
    good, bad = cases.iloc[0], cases.iloc[1]
    assert good.status == "finished" and bad.status == "failed"
    assert "SUMO failed to start" in bad.error and "abc" in bad.error
    assert f"case {bad.case_id} failed" in proc.stderr
    assert (out / bad.run_dir / "error.txt").exists()
    # a rerun redoes the failed case only
    before = (out / good.run_dir / "case.json").stat().st_mtime_ns
    proc = subprocess.run(sweep_cmd(path, out, "--workers", "2", "--no-plots"),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and "1 run now" in proc.stdout and "1 already finished" in proc.stdout
    assert (out / good.run_dir / "case.json").stat().st_mtime_ns == before


def _case_processes(out: Path) -> list[int]:
    """pids of processes running a case of this output folder."""
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            cmd = (p / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"run-case" in cmd and any(str(out).encode() in c for c in cmd):
            pids.append(int(p.name))
    return pids


@pytest.mark.sumo
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the case processes")
def test_killed_sweep_resumes_without_redoing_finished_cases(tmp_path):
    path = write_study(tmp_path, "killed", seeds="[0, 1]", variants='["background", "formation"]',
                       grid='"traffic.demand_vph" = [1600.0]')
    out = tmp_path / "out"
    proc = subprocess.Popen(sweep_cmd(path, out, "--workers", "1", "--quiet"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        finished = []
        while time.time() < deadline and not finished:
            finished = [m for m in (out / "cases").glob("*/case.json")
                        if json.loads(m.read_text()).get("status") == "finished"]
            time.sleep(0.05)
        assert finished, "no case finished within 2 minutes"
        assert proc.poll() is None, "the sweep ended before it could be killed"
        proc.send_signal(signal.SIGKILL)  # the sweep only: its case process must follow
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.time() + 10
    while _case_processes(out) and time.time() < deadline:
        time.sleep(0.1)
    assert not _case_processes(out), "a case process outlived its killed sweep"
    done = {m.parent.name: (m.stat().st_mtime_ns, m.read_bytes())
            for m in (out / "cases").glob("*/case.json")
            if json.loads(m.read_text()).get("status") == "finished"}
    assert 1 <= len(done) < 4
    rerun = subprocess.run(sweep_cmd(path, out, "--workers", "1", "--no-plots"),
                           capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(done)} already finished" in rerun.stdout
    assert f"{4 - len(done)} run now" in rerun.stdout
    for name, (mtime, content) in done.items():
        marker = out / "cases" / name / "case.json"
        assert marker.stat().st_mtime_ns == mtime and marker.read_bytes() == content
    cases = pd.read_csv(out / "cases.csv")
    assert (cases.status == "finished").all() and len(cases) == 4


def test_cli_sweep_bad_study_is_one_line_exit_2(tmp_path, capsys):
    from sumo_formation import cli

    path = write_study(tmp_path, "bad", variants='["background", "nativ"]')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "variants.nativ.kind" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.sumo
def test_cli_report_of_a_finished_sweep(mini, tmp_path, capsys):
    from sumo_formation import cli

    path, out, _ = mini
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "report", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = st.report_markdown(st.load_study(path), out)
    assert proc.stdout == text + "\n"
    doc = tmp_path / "doc.md"
    doc.write_text(f"before\n{st.REPORT_BEGIN}\nold\n{st.REPORT_END}\nafter\n")
    md = tmp_path / "rep" / "report.md"
    assert cli.main(["report", str(out), "--out", str(md), "--write", str(doc)]) == 0
    from sumo_formation.cli.report import REPORT_MARK

    assert md.read_text() == text + "\n" + REPORT_MARK + "\n"
    assert cli.main(["report", str(out), "--out", str(md)]) == 0  # its own: replaced
    mine = tmp_path / "mine.md"
    mine.write_text("my notes\n")
    capsys.readouterr()
    assert cli.main(["report", str(out), "--out", str(mine)]) == 2  # the user's: kept
    assert "exists and is not a report this command wrote" in capsys.readouterr().err
    assert mine.read_text() == "my notes\n"
    assert doc.read_text() == f"before\n{st.REPORT_BEGIN}\n{text}\n{st.REPORT_END}\nafter\n"
    capsys.readouterr()
    assert cli.main(["report", str(tmp_path)]) == 2  # not a sweep's folder
    assert "no study.json" in capsys.readouterr().err


def test_pytest_runs_with_the_package_importable():
    # the case processes import the package from where this test imported it
    env = st.child_env()
    assert str(ROOT) in env["PYTHONPATH"].split(os.pathsep)
    assert env["OMP_NUM_THREADS"] == "1"


def test_a_sweep_never_replaces_another_studys_folder_or_a_users_files(tmp_path):
    """Sweeping another study into a sweep folder deleted its finished cases as stale,
    without a word; a folder of the user's own files was written over. Both refused in
    one line (exit code 2), before anything is touched."""
    out = tmp_path / "out"
    (out / "cases" / "background__demand_vph-800__seed-0").mkdir(parents=True)
    kept = out / "cases" / "background__demand_vph-800__seed-0" / "case.json"
    kept.write_text('{"status": "finished"}')
    (out / "study.json").write_text(json.dumps({"name": "theirs",
                                                "study_file": "/elsewhere/theirs.toml"}))
    mine = write_study(tmp_path, "mine")
    proc = subprocess.run(sweep_cmd(mine, out, "--no-plots"), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (f"sumo-formation: error: --out {out}: holds the sweep of study "
                           "'theirs' (/elsewhere/theirs.toml); sweeping 'mine' into it would "
                           "delete its cases: choose another folder\n")
    assert kept.read_text() == '{"status": "finished"}'
    users = tmp_path / "users"
    users.mkdir()
    (users / "cases.csv").write_text("my own table\n")
    proc = subprocess.run(sweep_cmd(mine, users, "--no-plots"), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "holds files that are not a sweep's" in proc.stderr
    assert (users / "cases.csv").read_text() == "my own table\n"
    assert sorted(p.name for p in users.iterdir()) == ["cases.csv"]


def test_a_damaged_marker_or_study_record_is_one_line_or_a_rerun(tmp_path):
    """A case.json holding a JSON list made a resumed sweep raise AttributeError; a
    study.json that is not UTF-8 was called "no study.json"."""
    from sumo_formation.errors import FormationError
    from sumo_formation.study.layout import read_marker
    from sumo_formation.study.runner import check_sweep_folder

    case = tmp_path / "cases" / "c"
    case.mkdir(parents=True)
    for text in ("[]", '"x"', '{"status": "finished", "metrics": [1]}', '{"id": 3'):
        (case / "case.json").write_text(text)
        assert read_marker(case) is None  # the case runs again
    (case / "case.json").write_text('{"status": "finished", "metrics": {}}')
    assert read_marker(case) == {"status": "finished", "metrics": {}}
    (tmp_path / "study.json").write_bytes(b"\xff\xfe")
    with pytest.raises(FormationError, match="its study.json cannot be read: 'utf-8'"):
        check_sweep_folder(None, tmp_path)
    (tmp_path / "study.json").write_text("[1, 2]")
    with pytest.raises(FormationError, match="its study.json is not a sweep's record"):
        check_sweep_folder(None, tmp_path)
