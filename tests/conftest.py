"""Shared fixtures: the bundled scenarios and cached runs of the paper's scenario; and
the suite's default of running on every core (pytest-xdist)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sumo_formation import scenario as scn
from sumo_formation.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper-standalone.toml"


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """Plain ``python -m pytest`` runs the tests on every core: pytest-xdist's ``-n auto
    --dist loadfile``, set here rather than in pyproject's addopts so that
    ``-p no:xdist`` (or pytest without xdist installed) still runs the suite in one
    process. ``-n N`` / ``-n0``, ``--tx`` and ``--dist`` given on the command line win;
    ``--pdb``, ``--collect-only`` and ``--looponfail`` stay in one process.
    ``loadfile``: a file's tests run in one worker, so that a module-scoped fixture (a
    SUMO run that several tests read, the wheel's venv) is made once, not once per
    worker; a session-scoped one is made once per worker that uses it."""
    opt = config.option
    if (getattr(opt, "numprocesses", False) is not None or opt.tx
            or getattr(opt, "looponfail", False) or hasattr(config, "workerinput")
            or os.environ.get("PYTEST_XDIST_WORKER") or opt.collectonly or opt.usepdb):
        return
    opt.numprocesses = "auto"
    if opt.dist == "no" and not opt.distload:
        opt.dist = "loadfile"


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


def cli_run(tmp_path_factory, name: str, scenario: Path, *sets: str) -> Path:
    """``sumo-formation run SCENARIO --out <fresh folder>/run --quiet --set ...`` in this
    process (asserting exit code 0); the run folder."""
    from sumo_formation.cli import main

    out = tmp_path_factory.mktemp(name) / "run"
    args = ["run", str(scenario), "--out", str(out), "--quiet"]
    for kv in sets:
        args += ["--set", kv]
    assert main(args) == 0
    return out


def run_paper(*overrides: str):
    return Simulation(scn.load(PAPER, list(overrides))).run()


@pytest.fixture(scope="session")
def paper_run():
    """The paper's scenario, consistent preset, dynamic trigger: 50 s at 1 ms."""
    return run_paper()


def assert_valid_summary(path: Path) -> dict:
    """summary.json at ``path`` (or in the folder ``path``) against the shipped JSON
    Schema (sumo_formation/record/summary.schema.json); its content."""
    import json

    import jsonschema

    from sumo_formation.record.summary import schema

    path = Path(path)
    if path.is_dir():
        path = path / "summary.json"
    doc = json.loads(path.read_text())
    errors = sorted(jsonschema.Draft202012Validator(schema()).iter_errors(doc),
                    key=lambda e: list(e.absolute_path))
    assert not errors, "; ".join(f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
                                 for e in errors[:5])
    return doc
