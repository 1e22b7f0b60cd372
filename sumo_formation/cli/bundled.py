"""The scenarios shipped in the repository's ``scenarios/`` folder."""

from __future__ import annotations

from pathlib import Path

#: What ``sumo-formation run`` runs without a scenario argument.
DEFAULT_SCENARIO = "paper.toml"


def bundled_scenario(name: str) -> Path:
    """A scenario shipped in the repository's ``scenarios/`` folder."""
    here = Path(__file__).resolve().parents[2] / "scenarios" / name
    return here if here.exists() else Path("scenarios") / name
