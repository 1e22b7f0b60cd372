"""Shared fixtures: the bundled scenarios and cached runs of the paper's scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

from sumo_formation import scenario as scn
from sumo_formation.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper-standalone.toml"


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


def run_paper(*overrides: str):
    return Simulation(scn.load(PAPER, list(overrides))).run()


@pytest.fixture(scope="session")
def paper_run():
    """The paper's scenario, consistent preset, dynamic trigger: 50 s at 1 ms."""
    return run_paper()
