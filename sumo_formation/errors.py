"""Project exceptions. Each carries enough to print one line that names the problem."""

from __future__ import annotations


class FormationError(Exception):
    """Base class of the errors the CLI reports as one line with exit code 2."""


class ScenarioError(FormationError):
    """A scenario file (or a ``--set`` override) is invalid.

    Parameters
    ----------
    file : str
        The scenario file (or ``--set``) the key came from.
    key : str
        Dotted key, e.g. ``trigger.rho``.
    problem : str
        What is wrong, e.g. ``must be in (0, 1), got 1.5``.
    """

    def __init__(self, file: str, key: str, problem: str):
        self.file, self.key, self.problem = str(file), key, problem
        super().__init__(f"{self.file}: {key}: {problem}")


class RunFailed(FormationError):
    """The run cannot go on: a non-finite state, or a barrier violation under
    ``simulation.on_barrier = "stop"``. The run ends with status ``failed``."""
