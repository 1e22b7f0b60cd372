"""The corpus of bad scenario files (tests/bad/): each one gives one line naming the file
and the key its first line expects, exit code 2, no traceback, nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sumo_formation import load
from sumo_formation.errors import ScenarioError

BAD = sorted((Path(__file__).parent / "bad").glob("*.toml"))


def expected_key(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path
    return first.removeprefix("# expect: ").strip()


def test_corpus_is_large():
    assert len(BAD) >= 30


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_file_names_its_key(path):
    with pytest.raises(ScenarioError) as info:
        load(path)
    assert info.value.key == expected_key(path)
    assert str(info.value).startswith(f"{path}: {info.value.key}: ")
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("path", BAD[::5], ids=[p.stem for p in BAD[::5]])
def test_cli_one_line_exit_2_nothing_written(path, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "run", str(path),
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{path}: {expected_key(path)}: " in lines[0]
    assert not out.exists()
