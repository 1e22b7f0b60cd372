"""What the run command's process imports and what its writing costs (issue 18, the
whole command): numba without SciPy and PyYAML (cli/run.py: _numba_without_scipy), no
sumo-gui module without a --gui option, and switch_completion's leader positions at
once (Leader.block) with Leader.at's bits."""

from __future__ import annotations

import argparse
import subprocess
import sys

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
