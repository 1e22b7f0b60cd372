"""SUMO co-simulation layer of ``sumo_formation``.

Modules
-------
cosim
    :func:`~sumo_formation.sumo.cosim.run_cosim`, a SUMO run: inputs, warm-up, the
    listener, SUMO's outputs as CSV.
road
    :class:`~sumo_formation.sumo.road.RoadFrame`, the road frame (s, d) <-> SUMO x, y and
    heading, from the network through sumolib (no SUMO runtime).
roadjit
    The road frame's per-step maps compiled with numba (needs numba).
listener
    :class:`~sumo_formation.sumo.formations.runtime.FormationListener`, the StepListener plugin.
spacing
    ``spacing.csv`` rows, compiled.
settings
    :class:`~sumo_formation.sumo.settings.SumoOptions`, a run's SUMO command line, and
    the names of its raw outputs.
session
    The :class:`~sumo_formation.sumo.session.SumoSession` context manager (starts
    libsumo, or traci + sumo-gui, writes SUMO's raw outputs into one directory).
actuator
    :class:`~sumo_formation.sumo.actuator.FormationActuator`, the only writer of SUMO
    vehicle state: drives the formation vehicles with ``vehicle.moveToXY``.
traffic
    Background demand and the formation vehicle type / route as a SUMO route file.
detectors
    E1 induction loops and edgeData as an additional file, and streaming parsers of
    SUMO's XML outputs into :class:`pandas.DataFrame`.
sumocfg
    A user's ``.sumocfg`` read as options (ElementTree, no sumolib): the scenario layer
    reads it while it loads a scenario that names one (``sumo.config``).

Importing this package (or ``traffic``, ``detectors``, ``road``, ``roadjit``,
``cosim``) does not import libsumo or traci (``listener`` imports traci's plain-Python
``traci.step`` and ``traci.constants``); only :mod:`~sumo_formation.sumo.session` and
:mod:`~sumo_formation.sumo.actuator` start libsumo or traci, lazily, when a session is
started.
"""

from __future__ import annotations

try:  # the project's base error, so the CLI reports SUMO problems as one line
    from ..errors import FormationError as _BaseError
except ImportError:  # pragma: no cover - only if the package is used stand-alone
    _BaseError = Exception


class SumoError(_BaseError):
    """A SUMO problem (start, step or output); ``str()`` is one line naming it."""


class SumoStartError(SumoError):
    """SUMO could not be started: missing input file, bad option, SUMO load error.

    The message is one line and carries SUMO's own error text where SUMO gave one,
    e.g. ``SUMO failed to start: File '/x/net.xml' is not accessible (No such file or
    directory).``
    """


class SumoStepError(SumoError):
    """A SUMO call failed while the simulation was running (one-line message)."""


__all__ = ["SumoError", "SumoStartError", "SumoStepError"]
