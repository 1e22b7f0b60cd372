"""What the run command's process imports and what its writing costs (issue 18, the
whole command): numba without SciPy and PyYAML (cli/run.py: _numba_without_scipy), no
sumo-gui module without a --gui option, no pandas in a standalone run (triggers.csv
written without it, the bytes pandas writes), and switch_completion's leader positions at
once (Leader.block) with Leader.at's bits."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sumo_formation import _jit
from sumo_formation.leader import Leader

REFUSED = ("import sys; from sumo_formation.cli import run; run._numba_without_scipy(); "
           "import numba.np.arraymath; "
           "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'yaml'}))")


@pytest.mark.skipif(not _jit.HAVE_NUMBA, reason="needs numba")
def test_numba_is_loaded_without_scipy_and_yaml(tmp_path):
    done = subprocess.run([sys.executable, "-c", REFUSED], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.skipif(not _jit.HAVE_NUMBA, reason="needs numba")
def test_a_numba_config_file_keeps_yaml(tmp_path):
    pytest.importorskip("yaml")
    (tmp_path / ".numba_config.yaml").write_text("{}\n")
    done = subprocess.run([sys.executable, "-c", REFUSED], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['yaml']"


def test_no_gui_options_import_no_gui_module(tmp_path):
    code = ("import sys, argparse; from pathlib import Path; from sumo_formation.cli import run; "
            "p = run.arguments(argparse.ArgumentParser()); "
            "a = p.parse_args(['x.toml']); assert run.gui_options(a, Path('o')) is None; "
            "print('sumo_formation.sumo.gui' in sys.modules); "
            "a = p.parse_args(['x.toml', '--gui-view', '50']); run.gui_options(a, Path('o')); "
            "print('sumo_formation.sumo.gui' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "True"]


def test_leader_block_has_the_bits_of_leader_at():
    rng = np.random.default_rng(5)
    starts = np.array([0.0, 10.0, 25.5, 40.0])
    coeffs = rng.normal(size=(4, 2, 4)) * [1.0, 10.0, 0.1, 0.01]
    lead = Leader(starts, coeffs)
    ts = np.concatenate([rng.uniform(-5, 60, 200), starts, np.nextafter(starts, -np.inf)])
    at = np.array([lead.at(t)[0] for t in ts])
    block = lead.block(ts)[0]
    assert at.shape == block.shape
    assert at.tobytes() == block.tobytes()


def test_a_standalone_run_imports_no_pandas(tmp_path):
    code = ("import sys; from sumo_formation.cli import main; "
            f"code = main(['run', 'scenarios/paper-standalone.toml', '--out', {str(tmp_path / 'o')!r}, "
            "'--quiet', '--set', 'simulation.duration_s=2']); "
            "print(code, 'pandas' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["0", "False"]
    assert (tmp_path / "o" / "triggers.csv").is_file()


@pytest.mark.parametrize("seed", range(4))
def test_triggers_csv_is_the_text_pandas_writes(seed):
    import io

    import pandas as pd

    from sumo_formation import fileio
    from sumo_formation.record.metrics import TRIGGER_COLUMNS
    from sumo_formation.record.result import trigger_csv_text

    rng = np.random.default_rng(seed)
    specials = [np.nan, np.inf, 0.0, -0.0, 1e-7, 123456.123456789, 100.0, 5e-5]
    rows = []
    for vid in ("AV1", 'we,ird "id"', "Straße", "7")[: seed + 1]:
        for axis in ("x", "y", "both"):
            vals = rng.normal(size=4) * 10.0 ** rng.integers(-6, 4, size=4)
            vals[rng.random(4) < 0.3] = rng.choice(specials)
            rows.append({"vehicle": vid, "axis": axis, "samples": int(rng.integers(0, 10**6)),
                         "triggers": int(rng.integers(0, 1000)), "rate_pct": float(vals[0]),
                         "rate_10ms_pct": float(vals[1]), "min_interval_s": float(vals[2]),
                         "mean_interval_s": float(vals[3])})
    for table in (rows, []):
        buf = io.StringIO()
        fileio.to_csv(pd.DataFrame(table, columns=TRIGGER_COLUMNS), buf)
        assert trigger_csv_text(table) == buf.getvalue()
