"""sumo_formation: adaptive, event-triggered formation control of autonomous vehicles,
standalone and as a SUMO co-simulation plugin.

The public face::

    from sumo_formation import load, Scenario, Simulation, RunResult, attach

``load`` reads and validates a scenario (its ``[road]`` checked against the network);
``Simulation`` runs one standalone and returns a ``RunResult``; ``attach`` plugs the
formation into a SUMO simulation you started (libsumo or traci). Importing the package
imports neither numba nor SUMO: each comes when it is first used. The layers behind
these names: docs/architecture.md.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import FormationError, ScenarioError
from .scenario import Scenario

__all__ = ["FormationError", "RunResult", "Scenario", "ScenarioError", "Simulation",
           "__version__", "attach", "load"]


def load(path, overrides=()) -> Scenario:
    """Load, override and validate a scenario file, its ``[road]`` (if any) checked
    against its SUMO network; :class:`ScenarioError` naming the file, key and problem.
    See :func:`sumo_formation.scenario.load`."""
    from .sumo.checks import load as _load

    return _load(path, overrides)


def __getattr__(name: str):
    # the heavier names, imported when first asked for
    if name == "Simulation":
        from .simulation import Simulation

        return Simulation
    if name == "RunResult":
        from .record import RunResult

        return RunResult
    if name == "attach":
        from .sumo.formations.runtime import attach

        return attach
    raise AttributeError(f"module 'sumo_formation' has no attribute {name!r}")
