"""sumo_formation: adaptive, event-triggered formation control of autonomous vehicles,
standalone and as a SUMO co-simulation plugin.

The control law (``controller``), the event triggers (``trigger``) and the plant
(``plant``) are pure functions over ``(n_vehicles, 2)`` arrays with no SUMO import;
``simulation`` closes the loop and ``results`` writes what it measured.
"""

__version__ = "0.1.0"

from .errors import FormationError, ScenarioError  # noqa: E402
from .scenario import Scenario, load  # noqa: E402

__all__ = ["FormationError", "Scenario", "ScenarioError", "__version__", "load"]
