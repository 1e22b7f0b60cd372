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


def backward_steps(fcd: Path, ids) -> list[tuple[str, float, float]]:
    """Where a vehicle of ``ids`` (a set or list of ids, or a tuple of id prefixes) drove
    backwards in SUMO's fcd.xml: (vehicle, time, metres) for every step whose lane
    position is behind the step before's on the same lane."""
    import xml.etree.ElementTree as ET

    wanted = (lambda v: v.startswith(tuple(ids))) if isinstance(ids, tuple) else \
        (lambda v: v in ids)
    last: dict[str, tuple[str, float]] = {}
    out = []
    for _, el in ET.iterparse(fcd):
        if el.tag != "timestep":
            continue
        t = float(el.get("time"))
        for v in el:
            vid = v.get("id", "")
            if not wanted(vid):
                continue
            lane, pos = v.get("lane"), float(v.get("pos"))
            if vid in last and last[vid][0] == lane and pos < last[vid][1]:
                out.append((vid, t, last[vid][1] - pos))
            last[vid] = (lane, pos)
        el.clear()
    return out
