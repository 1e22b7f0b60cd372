"""The formation runtime: one ``traci.StepListener`` that drives every formation of a run
inside a running SUMO simulation, whatever the formations' source.

The scenario says where the formations come from (:func:`source_for`): ``[formations]``
puts many formations in the demand, each entering over time with its cruising leader
(:class:`~.demand.Demand`); otherwise one formation is placed on its route with the
scenario's leader and switches (:class:`~.placed.PlacedFormation`, the paper's). Both
are driven the same way: :meth:`FormationListener.attach` lets them enter, SUMO calls
:meth:`FormationListener.step` after every simulation step, and the listener turns
inactive when the source is done. ``cosim.run_cosim`` registers it in the package's own
runs; :func:`attach` hands it to a user's simulation (libsumo or traci)::

    import libsumo
    from sumo_formation import attach

    libsumo.start(["sumo", "-c", "my.sumocfg"])
    formation = attach("scenarios/paper.toml", libsumo)   # inserts the formation now
    while formation.active:
        libsumo.simulationStep()
    formation.write("runs/mine")

Only ``traci.step`` (the StepListener base class) is imported from traci here, plain
Python; every write to SUMO goes through the actuator.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

from traci.step import StepListener

from ...scenario import Scenario
from .. import SumoStepError
from ..checks import load
from ..road import RoadFrame
from .demand import Demand
from .placed import PlacedFormation


def source_for(scenario: Scenario, conn: Any, road: RoadFrame | None = None,
               **kwargs) -> "Demand | PlacedFormation":
    """The formations of a scenario in a running simulation: its demand's
    (``[formations]``) or its one placed formation; ``kwargs`` go to PlacedFormation
    (``measure``, ``on_finish``, ``stream_to``, ...)."""
    if not scenario.cosim:
        raise ValueError("the scenario has no [road]: it runs standalone, not in SUMO")
    road = road or RoadFrame.from_net(scenario.road.network, scenario.road.route,
                                      scenario.road.reference_lane, scenario.road.start_m)
    if scenario.formations is not None:  # stream_to: their vehicles.csv streams there
        return Demand(scenario, conn, road, float(conn.simulation.getDeltaT()),
                      stream_to=kwargs.get("stream_to"))
    return PlacedFormation(scenario, conn, road, **kwargs)


def source_type(scenario: Scenario) -> type:
    """The class :func:`source_for` builds for a scenario (its ``prepare`` is what the
    run's SUMO inputs need before SUMO starts)."""
    return Demand if scenario.formations is not None else PlacedFormation


class FormationListener(StepListener):
    """Drive a run's formations inside a running SUMO simulation.

    Parameters
    ----------
    scenario : Scenario
        A co-simulation scenario (with ``[road]``); its ``[sumo]`` step length must equal
        the running simulation's.
    conn : module or traci connection
        ``libsumo``, ``traci`` or a ``traci.connection.Connection``.
    road : RoadFrame, optional
        Built from ``scenario.road`` when not given.
    start_s : float, optional
        SUMO time at which the formations enter [s]; default: at :meth:`attach`.
    **kwargs
        For one placed formation: ``measure``, ``on_finish``, ``type_id``, ``route_id``,
        ``stream_to`` (:class:`~.placed.PlacedFormation`).

    Attributes
    ----------
    source : Demand or PlacedFormation
        The formations (:func:`source_for`).
    active : bool
        False once the scenario has ended (or a formation vehicle was lost).
    wall_s : float
        Wall time spent in :meth:`step`: the coupling's own share of the run [s].

    Any other attribute is the source's (``road``, ``ids``, ``scenario``, ``spacing()``,
    and for one placed formation ``insertion``, ``lost``, ``supervisor``).
    """

    def __init__(self, scenario: Scenario, conn: Any, road: RoadFrame | None = None, *,
                 start_s: float | None = None, **kwargs):
        self.source = source_for(scenario, conn, road, **kwargs)
        self.conn = conn
        self.start_s = start_s
        self.active = True
        self.entered = False
        self.wall_s = 0.0
        self.registered = False
        self._ID = None  # set by addStepListener

    def __getattr__(self, name: str):
        # what the formations' source knows (road, ids, scenario, insertion, lost,
        # spacing(), ...), read through the listener as a user's script reads it
        if name.startswith("__") or name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)

    @property
    def sim(self):
        """The controller's Simulation (every formation vehicle's plant and law)."""
        return self.source.sim

    @property
    def result(self):
        """The controller's RunResult."""
        return self.source.sim.result

    @property
    def t(self) -> float:
        """The formation clock [s] (0: the entry)."""
        return self.source.t

    def attach(self) -> None:
        """The formations enter now (at SUMO's current time)."""
        self.source.enter()
        self.entered = True

    def step(self, t: float = 0) -> bool:
        """Called by SUMO after every simulation step; returns False when done."""
        if not self.active:
            return False
        start = time.perf_counter()
        try:
            return self._step()
        finally:
            self.wall_s += time.perf_counter() - start

    def _step(self) -> bool:
        if not self.entered:
            if self.start_s is not None and \
                    self.conn.simulation.getTime() + 1e-9 >= self.start_s:
                self.attach()
            return True
        try:
            more = self.source.step()
        except SumoStepError:  # a formation vehicle lost: nothing more to drive
            self.active = False
            raise
        if not more:
            self.active = False
        return more

    def setID(self, ID) -> None:
        """Called by ``addStepListener``."""
        super().setID(ID)
        self.registered = True

    def cleanUp(self) -> None:
        """Called by ``removeStepListener`` (also when :meth:`step` returned False)."""
        self.registered = False

    def write(self, out_dir: str | Path) -> Path:
        """The formation's files into ``out_dir`` (:meth:`PlacedFormation.write`)."""
        if not isinstance(self.source, PlacedFormation):
            raise NotImplementedError("writing formations in the demand from attach(): "
                                      "their record needs SUMO's outputs (run them with "
                                      "sumo-formation run)")
        return self.source.write(out_dir, listener_s=self.wall_s)


def attach(scenario: Scenario | str, conn: Any, *, start_s: float | None = None,
           overrides: list[str] | tuple[str, ...] = (), **kwargs) -> FormationListener:
    """Attach a formation to a simulation that is already running, in one call.

    Parameters
    ----------
    scenario : Scenario or path
        A co-simulation scenario (with ``[road]`` naming the network the simulation runs).
    conn : module or traci connection
        ``libsumo`` or ``traci`` after ``start()``, or a traci connection.
    start_s : float, optional
        SUMO time at which the formation enters [s]; default now.

    Returns
    -------
    FormationListener
        Registered with ``conn.addStepListener``; ``.active`` turns False at the end.
    """
    sc = load(scenario, list(overrides)) if not isinstance(scenario, Scenario) else scenario
    warn_setup(conn)
    listener = FormationListener(sc, conn, start_s=start_s, **kwargs)
    if start_s is None:
        listener.attach()
    conn.addStepListener(listener)
    return listener


def setup_problems(conn: Any) -> list[str]:
    """What a running simulation lacks for the formation to be measured right (empty:
    nothing). Reads SUMO's options through ``simulation.getOption``."""
    def option(name: str) -> str | None:
        try:
            return str(conn.simulation.getOption(name))
        except Exception:  # an older SUMO without getOption: nothing to say
            return None

    problems = []
    lat = option("lateral-resolution")
    if lat is not None and not _positive(lat):
        problems.append("no sublane model (--lateral-resolution not set): SUMO's lane-based "
                        "collision check reports collisions between formation vehicles side "
                        "by side that never touch, and background vehicles see a formation "
                        "vehicle on one lane only; start SUMO with --lateral-resolution 0.8")
    return problems


def _positive(text: str) -> bool:
    try:
        return float(text) > 0
    except ValueError:
        return False


def warn_setup(conn: Any) -> None:
    """One warning (``warnings.warn``, once per problem) naming what the running
    simulation lacks (:func:`setup_problems`)."""
    problems = setup_problems(conn)
    if problems:
        warnings.warn("sumo_formation.attach: the simulation lacks what the formation needs "
                      "to be measured right: " + "; ".join(problems), RuntimeWarning,
                      stacklevel=3)
