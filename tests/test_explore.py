"""sumo-formation explore: the explore file and its errors, the samplers, the Pareto front,
a small real explore with its resume, and the comfort preset on the paper's scenario."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import PAPER, ROOT
from sumo_formation.explore import (KeyRange, explore, load_explore, pareto_mask,
                                    read_results, sample)
from sumo_formation.explore.runner import RESULTS_DIR


def cli(*args):
    return subprocess.run([sys.executable, "-m", "sumo_formation", *args],
                          capture_output=True, text=True, timeout=600)


def write_spec(tmp_path: Path, body: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'scenario = "{PAPER}"\n' + body, encoding="utf-8")
    return path


TINY = """
name = "tiny"
set = ["simulation.duration_s=20.5"]
method = "random"
samples = 4
seed = 3
settle_s = 5.0
batch = 2
[keys]
"trigger.phi" = {min = 0.5, max = 3.0, log = true}
"trigger.rho_bar" = {min = 1.5, max = 3.0, scale = "trigger.phi"}
"plant.saturation_mps2" = {min = 3.5, max = 5.0}
[reference]
rate_10ms_pct = {AV1 = 95.15, AV2 = 91.86, AV3 = 94.33, AV4 = 92.71}
[targets]
err_max_m = {max = 0.05}
"""


# ----------------------------------------------------------------------------- the file
def test_bundled_explore_file_loads():
    spec = load_explore(ROOT / "scenarios" / "explore-paper.toml")
    cands = spec.candidates()
    assert len(cands) >= 2000
    assert spec.method == "lhs" and spec.scenario.name == "paper-standalone.toml"
    assert len({c.overrides for c in cands}) == len(cands)  # no candidate twice
    assert [m.id for m in spec.markers()][:1] == ["paper"]
    assert {"preset-consistent", "preset-literal", "preset-comfort"} <= {
        m.id for m in spec.markers()}


@pytest.mark.parametrize("body,key", [
    ('method = "sobol"\n[keys]\n"trigger.phi" = {min = 1.0, max = 2.0}\n', "method"),
    ('samples = 0\n[keys]\n"trigger.phi" = {min = 1.0, max = 2.0}\n', "samples"),
    ('typo = 1\n[keys]\n"trigger.phi" = {min = 1.0, max = 2.0}\n', "typo"),
    ("samples = 3\n", "keys"),
    ('[keys]\n"trigger.phi" = {min = 2.0, max = 1.0}\n', "keys.trigger.phi"),
    ('[keys]\n"trigger.phi" = {min = 0.0, max = 1.0, log = true}\n', "keys.trigger.phi"),
    ('[keys]\n"trigger.phi" = {min = 1.0, max = 2.0, step = 3}\n', "keys.trigger.phi"),
    ('method = "grid"\n[keys]\n"trigger.phi" = {min = 1.0, max = 2.0}\n', "keys.trigger.phi"),
    ('[keys]\n"trigger.rho_bar" = {min = 1.0, max = 2.0, scale = "trigger.phi"}\n',
     "keys.trigger.rho_bar"),
    ('[keys]\n"trigger.phi" = {values = []}\n', "keys.trigger.phi"),
    # a key the scenario does not have, a value it refuses: named as the scenario names it
    ('samples = 2\n[keys]\n"trigger.phii" = {min = 1.0, max = 2.0}\n', "trigger.phii"),
    ('samples = 2\n[keys]\n"trigger.rho" = {min = 1.5, max = 2.0}\n', "trigger.rho"),
    ('samples = 2\n[keys]\n"trigger.phi" = {min = 1.0, max = 2.0}\n[targets]\n'
     'nonsense = {max = 1}\n', "targets.nonsense"),
])
def test_bad_explore_file_is_one_line_exit_2(tmp_path, body, key):
    spec = write_spec(tmp_path, body)
    out = tmp_path / "out"
    proc = cli("explore", str(spec), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f": {key}: " in lines[0], lines[0]
    assert not out.exists()


def test_missing_scenario_and_syntax(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "nowhere.toml"\n[keys]\n"trigger.phi" = {min = 1.0, max = 2.0}\n')
    proc = cli("explore", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and f"{bad}: scenario: no such file" in proc.stderr
    bad.write_text("scenario = \n")
    proc = cli("explore", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and f"{bad}: (syntax): " in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


# ----------------------------------------------------------------------------- sampling
KEYS = (KeyRange("a", lo=1.0, hi=2.0), KeyRange("b", lo=0.1, hi=10.0, log=True),
        KeyRange("n", lo=1, hi=5, integer=True), KeyRange("r", values=("dynamic", "static")))


def test_grid_is_the_product():
    keys = (KeyRange("a", lo=1.0, hi=3.0, steps=3), KeyRange("r", values=("x", "y")),
            KeyRange("b", lo=1.0, hi=100.0, log=True, steps=3))
    rows = sample(keys, "grid", 0, 0)
    assert len(rows) == 18
    assert rows[0] == (1.0, "x", 1.0) and rows[-1] == (3.0, "y", pytest.approx(100.0))
    assert sorted({r[2] for r in rows}) == pytest.approx([1.0, 10.0, 100.0])


@pytest.mark.parametrize("method", ["random", "lhs"])
def test_samplers_are_seeded_and_in_range(method):
    a = sample(KEYS, method, 200, seed=7)
    assert a == sample(KEYS, method, 200, seed=7)  # reproducible
    assert a != sample(KEYS, method, 200, seed=8)
    assert len(a) == 200
    arr = np.array([r[:3] for r in a], dtype=float)
    assert (arr[:, 0] >= 1.0).all() and (arr[:, 0] <= 2.0).all()
    assert (arr[:, 1] >= 0.1).all() and (arr[:, 1] <= 10.0).all()
    assert set(arr[:, 2]) <= {1, 2, 3, 4, 5} and all(isinstance(r[2], int) for r in a)
    assert {r[3] for r in a} == {"dynamic", "static"}


def test_lhs_fills_every_stratum_once():
    n = 50
    rows = sample(KEYS[:2], "lhs", n, seed=1)
    u_a = (np.array([r[0] for r in rows]) - 1.0)  # in [0, 1)
    u_b = (np.log(np.array([r[1] for r in rows])) - np.log(0.1)) / (np.log(10.0) - np.log(0.1))
    for u in (u_a, u_b):
        assert sorted(np.floor(u * n).astype(int)) == list(range(n))
    # random draws are not stratified: some stratum holds two of 50
    r = sample(KEYS[:1], "random", n, seed=1)
    assert len(set(np.floor((np.array([x[0] for x in r]) - 1.0) * n).astype(int))) < n


def test_scaled_key_keeps_rho_bar_above_phi(tmp_path):
    spec = load_explore(write_spec(tmp_path, TINY))
    for c in spec.candidates():
        v = c.values
        phi, rho_bar = v["trigger.phi"], v["trigger.rho_bar"]
        assert 1.5 * phi - 1e-12 <= rho_bar <= 3.0 * phi + 1e-12


# ----------------------------------------------------------------------------- pareto
def test_pareto_on_a_known_set():
    # savings (max), error (min), jerk (min)
    pts = np.array([
        [95.0, 0.01, 10.0],   # 0 front
        [94.0, 0.02, 11.0],   # 1 dominated by 0
        [96.0, 0.05, 30.0],   # 2 front (best savings)
        [90.0, 0.001, 50.0],  # 3 front (best error)
        [95.0, 0.01, 10.0],   # 4 equal to 0: kept
        [93.0, 0.03, 5.0],    # 5 front (best jerk)
        [95.0, 0.01, 10.5],   # 6 dominated by 0 (one worse, none better)
        [np.nan, 0.0, 0.0],   # 7 NaN: never on the front
    ])
    mask = pareto_mask(pts, ["max", "min", "min"])
    assert mask.tolist() == [True, False, True, True, True, True, False, False]


def test_pareto_against_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.integers(0, 6, size=(300, 3)).astype(float)  # many ties
    senses = ["max", "min", "min"]
    mask = pareto_mask(pts, senses)
    cost = pts * np.array([-1, 1, 1])
    brute = [not any(np.all(cost[j] <= cost[i]) and np.any(cost[j] < cost[i])
                     for j in range(len(pts))) for i in range(len(pts))]
    assert mask.tolist() == brute


# ----------------------------------------------------------------------------- a real run
def test_tiny_explore_and_resume(tmp_path):
    spec = load_explore(write_spec(tmp_path, TINY))
    out = tmp_path / "out"
    seen = []
    res = explore(spec, out, workers=2, progress=lambda d, t, r: seen.append((d, t)))
    cands = spec.markers() + spec.candidates()
    n = len(cands)
    # the scenario as given and the consistent preset on it are one scenario: run once
    assert spec.fingerprint(cands[0]) == spec.fingerprint(cands[1])
    assert (res.total, res.ran, res.skipped, res.same, res.failed) == (n, n - 1, 0, 1, 0)
    assert seen[0] == (1, n) and seen[-1] == (n, n)
    df = pd.read_csv(out / "candidates.csv")
    assert list(df.id[:4]) == ["c0", "c1", "c2", "c3"] and "preset-consistent" in set(df.id)
    assert (df.status == "finished").all()
    for col in ("rate_10ms_pct_AV1_both", "rate_pct_AV4_y", "savings_min_pct",
                "rate_margin_pct", "err_20_max_m", "err_rms_settled_m", "settle_x_s",
                "settle_y_s", "peak_applied_mps2", "peak_law_mps2", "barrier_steps",
                "switches_per_s", "jerk_rms_mps3", "jerk_peak_mps3", "peak_lat_speed_mps",
                "peak_heading_deg", "min_gap_m", "pareto", "meets_targets"):
        assert col in df, col
    # the markers are the runs `sumo-formation run` makes of the same scenario
    from sumo_formation import load
    from sumo_formation.explore import measure
    from sumo_formation.simulation import Simulation

    sc = load(PAPER, [*spec.overrides, "simulation.stream=false"])
    ref = measure(Simulation(sc, backend="numba").run(), spec.settle_s)
    row = df.set_index("id").loc["preset-consistent"]
    from sumo_formation.fileio import csv_decimals, csv_round

    for col in ("rate_10ms_pct_AV2_both", "err_20_max_m", "min_gap_m", "barrier_steps"):
        want = ref[col] if csv_decimals(col) is None else csv_round(ref[col], csv_decimals(col))
        assert row[col] == pytest.approx(want, abs=1e-9), col  # at candidates.csv's decimals
    assert row.jerk_rms_mps3 == pytest.approx(ref["jerk_rms_mps3"], rel=1e-6, abs=0.5e-6)
    front = pd.read_csv(out / "pareto.csv")
    assert set(front.id) == set(df[df.pareto].id) and len(front) >= 1
    assert (out / "plots" / "pareto.png").stat().st_size > 10_000
    assert (out / "plots" / "jerk_rms_mps3.png").exists()
    text = (out / "report.md").read_text()
    assert "## The front" in text and "preset-literal" in text

    # rerun: nothing to do, the same table (the wall times of the runs included)
    res2 = explore(spec, out, workers=1, plots=False)
    assert res2.ran == 0 and res2.skipped == n
    assert pd.read_csv(out / "candidates.csv").equals(df)
    # a lost batch: only its candidates run again, the numbers the same
    files = sorted((out / RESULTS_DIR).glob("*.json"))
    lost = json.loads(files[1].read_text())["rows"]
    files[1].unlink()
    res3 = explore(spec, out, workers=1, plots=False)
    assert res3.ran == len(lost) and res3.ran + res3.skipped + res3.same == n
    again = pd.read_csv(out / "candidates.csv")
    cols = [c for c in df if c != "wall_time_s"]
    pd.testing.assert_frame_equal(again[cols], df[cols])
    assert len(read_results(out)) == n - 1
    # other fixed overrides: every candidate is new
    spec2 = load_explore(write_spec(tmp_path, TINY), ["plant.tau_s=0.05"])
    c1, c2 = spec.candidates()[0], spec2.candidates()[0]
    assert c1.values == c2.values and spec2.fingerprint(c2) != spec.fingerprint(c1)


def test_cli_explore_prints_and_exits_0(tmp_path):
    spec = write_spec(tmp_path, TINY.replace("samples = 4", "samples = 2"))
    out = tmp_path / "out"
    proc = cli("explore", str(spec), "--out", str(out), "--workers", "1", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert ("tiny: 6 candidates (markers included): 5 run now on 1 local process, 0 "
            "already done, 1 the same scenario as another, 0 failed") in proc.stdout
    assert not (out / "plots").exists() and (out / "report.md").exists()
    proc = cli("explore", str(spec), "--out", str(out), "--workers", "0")
    assert proc.returncode == 2 and "--workers must be >= 1" in proc.stderr


# ----------------------------------------------------------------------------- comfort
#: Table I of the paper: Rate [%], 10 ms basis (docs/paper-fidelity.md).
PAPER_RATE = {"AV1": 95.15, "AV2": 91.86, "AV3": 94.33, "AV4": 92.71}


def test_comfort_preset_resolves_on_the_paper_scenario():
    from sumo_formation import load
    from sumo_formation.scenario import PRESET_DEFAULTS, PRESET_TRIGGER_DEFAULTS

    sc = load(PAPER, ["controller.preset=comfort"])
    c, t = sc.controller, sc.trigger
    assert (c.o1, c.o2, t.rho_bar) == (PRESET_DEFAULTS["comfort"]["o1"],
                                       PRESET_DEFAULTS["comfort"]["o2"],
                                       PRESET_DEFAULTS["comfort"]["rho_bar"])
    assert (t.phi, t.eps1, t.eps2) == tuple(PRESET_TRIGGER_DEFAULTS["comfort"][k]
                                            for k in ("phi", "eps1", "eps2"))
    # the paper's constants are the consistent preset's, wherever they come from
    base = load(PAPER)
    assert (base.controller.o1, base.controller.o2, base.trigger.phi, base.trigger.rho_bar,
            base.trigger.eps1) == (9.0, 1.2, 3.0, 8.0, 4.0)
    lit = load(PAPER, ["controller.preset=literal"])
    assert (lit.controller.o1, lit.trigger.phi, lit.trigger.rho_bar) == (9.0, 3.0, 6.0)
    # a key given wins over the preset's
    own = load(PAPER, ["controller.preset=comfort", "trigger.phi=1.0", "controller.o1=5.0"])
    assert (own.trigger.phi, own.controller.o1, own.trigger.rho_bar) == (1.0, 5.0, 4.5)


def test_comfort_preset_meets_its_targets():
    """On the paper's scenario (its steps unchanged): every AV's Rate above the paper's
    (10 ms basis), the largest error at 20 / 29.9 / 50 s below 0.02 m, the RMS jerk of
    the applied input after 10 s at most a fifth of consistent's, no barrier violation,
    no footprint overlap."""
    from sumo_formation import load
    from sumo_formation.explore import measure
    from sumo_formation.simulation import Simulation

    def run(*sets):
        sc = load(PAPER, [*sets, "simulation.stream=false"])
        return measure(Simulation(sc, backend="auto").run(), 10.0)

    comfort, consistent = run("controller.preset=comfort"), run()
    for vid, paper in PAPER_RATE.items():
        assert comfort[f"rate_10ms_pct_{vid}_both"] > paper, vid
    assert set(PAPER_RATE) == {k.split("_")[3] for k in comfort if k.startswith("rate_10ms")}
    for t in ("20", "29.9", "50"):
        assert comfort[f"err_{t}_max_m"] < 0.02, t
    assert comfort["jerk_rms_mps3"] <= consistent["jerk_rms_mps3"] / 5
    assert comfort["barrier_steps"] == 0
    assert comfort["min_gap_m"] > 0
    # and the consistent preset is what the paper-fidelity table says it is
    assert consistent["rate_10ms_pct_AV1_both"] == pytest.approx(94.62)
    assert consistent["jerk_rms_mps3"] == pytest.approx(69.0, abs=0.05)


def test_dask_gives_the_local_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = load_explore(write_spec(tmp_path, TINY.replace("samples = 4", "samples = 2")))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = explore(spec, tmp_path / "dask", scheduler=cluster.scheduler_address,
                      plots=False)
    assert res.ran == 5 and res.failed == 0
    explore(spec, tmp_path / "local", workers=1, plots=False)
    a, b = (pd.read_csv(tmp_path / d / "candidates.csv") for d in ("dask", "local"))
    cols = [c for c in a if c != "wall_time_s"]
    pd.testing.assert_frame_equal(a[cols], b[cols])


def test_comfort_preset_runs_the_same_on_both_backends():
    """The comfort preset is the consistent preset's equations: the kernel and the NumPy
    path agree on it as tests/test_kernel.py holds them to on the others."""
    from sumo_formation import load
    from sumo_formation.simulation import Simulation

    sc = load(PAPER, ["controller.preset=comfort", "simulation.duration_s=6.0",
                      "simulation.stream=false"])
    fast, ref = (Simulation(sc, backend=b).run() for b in ("numba", "numpy"))
    assert np.array_equal(fast.trigger_counts, ref.trigger_counts)
    np.testing.assert_allclose(fast.x, ref.x, atol=1e-6, rtol=0)
    np.testing.assert_allclose(fast.a, ref.a, atol=1e-9, rtol=0)


def test_explore_never_writes_over_a_users_folder(tmp_path, capsys):
    """explore --out wrote its tables over files of the user's (their own report.md,
    candidates.csv); a folder no explore made is refused in one line."""
    from sumo_formation import cli

    out = tmp_path / "mine"
    out.mkdir()
    (out / "report.md").write_text("my notes\n")
    code = cli.main(["explore", str(ROOT / "scenarios" / "explore-paper.toml"), "--out",
                     str(out), "--quiet"])
    assert code == 2
    assert "holds files that are not an explore's (no explore.json)" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]
    assert (out / "report.md").read_text() == "my notes\n"


@pytest.mark.parametrize("keys, words", [
    ('"trigger.phi" = {min = 0.2, max = 3.0, steps = 1000000000}', "steps = 1000000000 gives"),
    ('"trigger.phi" = {min = 0.2, max = 3.0, steps = 1000}\n'
     '"trigger.rho" = {min = 0.005, max = 0.05, steps = 1000}', "the grid has 1000000"),
])
def test_a_grid_is_counted_before_it_is_built(tmp_path, keys, words):
    """steps = 1e9 listed every value before the 200,000 bound (MemoryError)."""
    from sumo_formation.errors import ScenarioError
    from sumo_formation.explore.spec import load_explore

    path = tmp_path / "e.toml"
    path.write_text(f'name = "e"\nscenario = "{PAPER}"\nmethod = "grid"\n[keys]\n{keys}\n')
    with pytest.raises(ScenarioError, match=words):
        load_explore(path)


def test_ctrl_c_during_explore_is_an_interrupt(tmp_path):
    """Ctrl-C while the candidates ran ended in an AttributeError traceback and exit
    code 1 (the pool's workers read after its shutdown had forgotten them): now exit code
    130, one line, the done candidates kept for a resume."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    spec = tmp_path / "e.toml"
    spec.write_text(f'name = "e"\nscenario = "{PAPER}"\nset = ["simulation.duration_s=2.0"]\n'
                    'method = "random"\nsamples = 400\nbatch = 1\nsettle_s = 1.0\n'
                    '[keys]\n"trigger.phi" = {min = 0.5, max = 3.0}\n')
    # a terminal's Ctrl-C reaches a process whose SIGINT is at its default: a pytest-xdist
    # worker ignores SIGINT, and a child inherits an ignored signal (Python then installs
    # no KeyboardInterrupt for it)
    proc = subprocess.Popen([sys.executable, "-m", "sumo_formation", "explore", str(spec),
                             "--out", str(out), "--workers", "2", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 240
    results = out / "results"
    # the workers run: their first batch is back (the pool then holds live workers)
    while not (results.is_dir() and any(results.iterdir())) and proc.poll() is None:
        assert time.monotonic() < deadline, "no batch came back"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted; rerun the same command" in err


def test_damaged_result_files_are_left_out_and_rerun(tmp_path):
    """A results/*.json holding a list, rows that are not objects, or a finished row
    missing its measures raised AttributeError / KeyError on resume; their candidates now
    simply run again."""
    from sumo_formation.explore import RESULTS_DIR, read_results
    from sumo_formation.explore.measure import COLUMNS_DOC

    folder = tmp_path / RESULTS_DIR
    folder.mkdir()
    (folder / "1.json").write_text("[1, 2]")
    (folder / "2.json").write_text('{"rows": [3, "x", {"fingerprint": 7}]}')
    (folder / "3.json").write_text('{"rows": {"fingerprint": "a"}}')
    (folder / "4.json").write_text('{"rows": [{"fingerprint": "b", "status": "finished"}]}')
    whole = {"fingerprint": "c", "status": "finished", **{k: 1.0 for k in COLUMNS_DOC}}
    failed = {"fingerprint": "d", "status": "failed", "error": "x"}
    (folder / "5.json").write_text(json.dumps({"rows": [whole, failed]}))
    assert set(read_results(tmp_path)) == {"c", "d"}
