"""The closed loop: leader -> controller -> trigger -> delay line -> plant -> record.

:class:`Simulation` owns the state arrays and advances them one control step at a time,
like scipy's ``OdeSolver.step()``; :meth:`Simulation.run` is a thin loop over it.
Everything in the step is vectorized over ``(n_vehicles, 2)``; the per-step update is
:func:`control_step`, a function over state arrays that a compiled kernel can replace.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from . import _jit
from . import controller as ctl
from . import plant as plt_
from . import safepoint
from .errors import RunFailed, ScenarioError
from .fleet import FleetState, PlantState
from .leader import Leader, ReferenceSource, Schedule
from .record import RunResult
from .scenario import Scenario
from .triggers import Trigger

BACKENDS = ("numpy", "numba", "auto")


def resolve_backend(backend: str) -> str:
    """``"numpy"`` or ``"numba"`` for a requested backend (``"auto"``: numba if it is
    installed)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "numba" if _jit.HAVE_NUMBA else "numpy"
    if backend == "numba" and not _jit.HAVE_NUMBA:
        raise ImportError("backend 'numba' needs the numba package (pip install numba)")
    return backend


def build_params(sc: Scenario) -> tuple[ctl.LawParams, Trigger, plt_.PlantParams]:
    """The law, trigger and plant constants of a (fleet-expanded) scenario."""
    c, tr, pl = sc.controller, sc.trigger, sc.plant
    values = {k: getattr(c, k) for k in ctl.PRESET_DEFAULTS[c.preset] if k != "rho_bar"}
    values["rho_bar"] = tr.rho_bar
    law = ctl.make_params(values, preset=c.preset, rho=tr.rho, eps=(tr.eps1, tr.eps2),
                          q_star=pl.saturation_mps2)
    trig = Trigger.from_config(tr)
    mass = np.array([v.mass_kg for v in sc.vehicles])
    k_drag = 0.5 * pl.air_density_kgpm3 * pl.frontal_area_m2 * pl.drag_coefficient / mass
    terms = pl.disturbance
    plant = plt_.PlantParams(
        mass=mass, drag_k=k_drag[:, None], q_star=pl.saturation_mps2,
        delay_steps=sc.delay_steps,
        dist_amp=np.array([t.amplitude_n for t in terms], dtype=float),
        dist_omega=np.array([t.omega_radps for t in terms], dtype=float),
        dist_phase=np.array([t.phase_rad + (np.pi / 2 if t.kind == "cos" else 0.0)
                             for t in terms], dtype=float),
        dist_axis=np.array([0 if t.axis == "x" else 1 for t in terms], dtype=int),
    )
    return law, trig, plant


@dataclass
class StepOutput:
    """What one control step computed, shape (n, 2) each."""

    x_r: np.ndarray  # reference [m]
    v_r: np.ndarray  # leader velocity [m/s]
    law: ctl.LawOutput
    mask: np.ndarray  # bool, which entries triggered
    applied: np.ndarray  # sat(u(t - tau)) [m/s^2]
    held: np.ndarray | None = None  # (n,) bool: held at standstill (plant.advance)


def control_step(first: bool, t: float, dt: float, ps: PlantState, st: ctl.ControllerState,
                 delay: plt_.DelayLine, x_r: np.ndarray, v_r: np.ndarray, law: ctl.LawParams,
                 trig: Trigger, plant: plt_.PlantParams, link=None, k: int = 0) -> StepOutput:
    """Advance plant and controller by one control step, in place.

    Order: the law at the step start, the trigger, the delay line, then forward Euler for
    the controller and the exact zero-order-hold update for the plant. With the channel's
    input ``link`` (sumo_formation/channel, step ``k``) the released inputs travel to the
    actuator, which the plant follows after tau, while the controller's own delay line
    holds what it sent (the kernel's channel build, operand by operand).
    """
    out = ctl.evaluate(ps.x, ps.v, x_r, v_r, st, law)
    if link is not None and link.period:  # released every period, whatever the rule
        mask = np.full(out.w.shape, first or k % link.period == 0)
    else:
        mask = trig.mask(out.w, st.u, first)
    np.copyto(st.u, out.w, where=mask)
    if link is None:
        applied = own = plt_.saturate(delay.push(st.u), plant.q_star)
    else:
        lost, lat = link.block_draws(1)
        act = link.step(k, mask.any(axis=1), st.u, lost[0], lat[0])
        head = delay.head
        own = plt_.saturate(delay.push(st.u), plant.q_star)
        if plant.delay_steps == 0:
            delayed = act.copy()
        else:
            line = link.buf.reshape(plant.delay_steps, -1, 2)
            delayed = line[head].copy()
            line[head] = act
        applied = plt_.saturate(delayed, plant.q_star)
    sat_u = plt_.saturate(st.u, plant.q_star)
    acc = (plt_.drag(ps.v, plant.drag_k) + plt_.disturbance_force(t, plant) / plant.mass[:, None]
           + applied)
    ctl.integrate(st, out, ps.v, sat_u, own, dt, law)
    held = plt_.advance(ps.x, ps.v, acc, dt)
    return StepOutput(x_r, v_r, out, mask, applied, held)


class Simulation:
    """One run of a scenario, standalone (no SUMO).

    Parameters
    ----------
    scenario : Scenario
        Validated scenario; fleet copies are expanded here.
    backend : {'auto', 'numba', 'numpy'}
        What :meth:`advance` (and so :meth:`run`) steps with: the compiled kernel
        (:mod:`sumo_formation.kernel`, equal to the NumPy path to the last bits of the
        transcendental functions) or :func:`control_step`, the reference; ``auto`` takes
        numba when it imports. :meth:`step` is always the NumPy path.
    stream_to : path, optional
        Stream vehicles.csv and events.csv into this folder as they are recorded
        (:meth:`sumo_formation.record.RunResult.open`: memory does not grow with the
        simulated time); ``result.write()`` finishes the files there.
    coupled : bool
        Whether the caller couples this simulation to SUMO and steps it itself (the
        co-simulation's :class:`~sumo_formation.sumo.formations.runtime.FormationListener` and the
        formations of ``[formations]``, sumo/formations/demand.py). A scenario with a ``[road]``
        runs in SUMO: without ``coupled`` it is refused (ScenarioError pointing to
        ``run_cosim`` and ``attach``), never silently run standalone.

    Attributes
    ----------
    status : {'ready', 'running', 'finished', 'failed', 'interrupted'}
    k : int
        Control steps taken.
    origin : ndarray, shape (n, 2)
        Each vehicle's first formation offset [m]; ``ps.x`` is relative to it.
    """

    def __init__(self, scenario: Scenario, backend: str = "auto",
                 stream_to: str | Path | None = None, *, coupled: bool = False):
        if scenario.road is not None and not coupled:
            raise ScenarioError(scenario.source, "road", "the scenario runs in SUMO (it has "
                                "a [road]), and Simulation runs standalone: run it with "
                                "sumo_formation.sumo.cosim.run_cosim(scenario, out_dir) "
                                "(or `sumo-formation run`), or plug it into a SUMO you "
                                "started with sumo_formation.attach(scenario, conn)")
        self.reference_source = None  # set by a co-simulation that governs the references
        base = scenario
        self.scenario = sc = scenario.expanded()
        self.ids = tuple(v.id for v in sc.vehicles)
        self.n = n = len(self.ids)
        self.dt = sc.dt_s
        self.n_steps = sc.n_steps
        self.law, self.trigger, self.plant = build_params(sc)
        self.leader = Leader.from_scenario(sc)
        # Positions are integrated relative to each vehicle's first formation slot: the
        # loop then computes the same numbers wherever on the road a formation is, and
        # keeps full precision kilometres down the road. Fleet copies share the base
        # formation's relative numbers, so each copy tracks bit for bit as the original.
        copies = base.fleet.copies
        offsets = Schedule.from_scenario(base).offsets  # (n_steps, n_base, 2)
        x0 = np.array([v.position_m for v in base.vehicles], dtype=float)
        shifts = np.repeat(np.arange(copies)[:, None] * np.asarray(base.fleet.shift_m), len(x0), 0)
        self.origin = np.tile(offsets[0], (copies, 1)) + shifts
        self.schedule = Schedule(np.array([f.t_s for f in base.formation]),
                                 np.tile(offsets - offsets[0], (1, copies, 1)),
                                 np.array([f.transition_s for f in base.formation]))
        self.ps = PlantState(np.tile(x0 - offsets[0], (copies, 1)),
                             np.array([v.velocity_mps for v in sc.vehicles], dtype=float))
        x_r, v_r = self.reference(0.0)
        self.ctrl = ctl.init_state(self.ps.x, self.ps.v, x_r, v_r, len(self.law.centres), self.law)
        self.delay = plt_.DelayLine(self.plant.delay_steps, (n, 2))
        self.fleet = FleetState(self.ps, self.ctrl, self.delay)
        #: the V2X channel of a non-ideal [channel] (sumo_formation/channel), else None
        self.channel = None
        if sc.channel is not None and not sc.channel.ideal:
            from .channel import Channel

            self.channel = Channel(self, x_r, v_r)
        self.k = 0
        self.status = "ready"
        if stream_to is None:
            self.result = RunResult.allocate(sc, self.ids)
        else:  # streamed to disk, bounded memory
            self.result = RunResult.open(sc, self.ids, stream_to)
        self.result.channel = self.channel
        # backend of advance() (sumo_formation/kernel.py)
        self.backend = resolve_backend(backend)
        if self.backend == "numba":
            from . import kernel  # imports numba: only where the kernel runs

            self._kernel = kernel.Kernel(self)
        else:
            self._kernel = None

    @property
    def reference_source(self) -> ReferenceSource | None:
        """What governs the references in SUMO (:class:`~sumo_formation.leader.
        ReferenceSource`: a co-simulation's supervisor, the formations of the demand), or
        None for the nominal ones; set, it is bound to this simulation's
        :class:`Schedule` (a supervisor's lane changes then see the formation's smooth
        transitions)."""
        return self._reference_source

    @reference_source.setter
    def reference_source(self, source: ReferenceSource | None) -> None:
        if source is not None and not isinstance(source, ReferenceSource):
            raise TypeError(f"a reference source must be a leader.ReferenceSource, got "
                            f"{type(source).__name__}")
        self._reference_source = source
        if source is not None:
            source.bind(self.schedule)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference positions relative to ``origin`` [m] and velocities [m/s], (n, 2):
        the leader plus the offsets in force, and the leader's velocity plus the offsets'
        rate while a formation transition moves them (``Schedule.rate``; nothing added
        otherwise, so the paper's step gives the bits it always gave)."""
        pos, vel = self.leader.at(t)
        offsets = self.schedule.at(t)
        rate = self.schedule.rate(t)
        source = self._reference_source
        if source is not None:  # a governed leader and held slots (supervisor.py)
            pos, vel, offsets = source.adjust(t, pos, vel, offsets)
            held = source.held
            if rate is not None and held is not None and held.any():
                rate = np.where(held[:, None], 0.0, rate)  # a held slot does not move
        if rate is not None:
            return pos + offsets, vel + rate
        return pos + offsets, np.broadcast_to(vel, (self.n, 2))

    def step(self) -> StepOutput:
        """Take one control step; record it if it falls on the recording grid."""
        t = self.k * self.dt
        x_r, v_r = x_true, _ = self.reference(t)
        if self.channel is not None:  # what the followers know of it
            bx, bv = self.channel.references(self, self.k, x_r[None], v_r[None])
            x_r, v_r = bx[0], bv[0]
        rec = self.result
        if self.k % rec.every == 0:  # the slot's own reference is recorded
            x0, v0 = self.ps.x + self.origin, self.ps.v.copy()
            err = self.ps.x - x_true
        link = self.channel.input if self.channel is not None else None
        out = control_step(self.k == 0, t, self.dt, self.ps, self.ctrl, self.delay, x_r, v_r,
                           self.law, self.trigger, self.plant, link, self.k)
        rec.observe_step(self.k, out)
        if self.k % rec.every == 0:
            rec.record(self.k // rec.every, t, x0, v0, x_true + self.origin, err, out.law.w,
                       self.ctrl.u, out.applied)
        self.k += 1
        return out

    def advance(self, n_steps: int, prefetch: bool = False) -> int:
        """Take up to ``n_steps`` control steps (fewer at the scenario's end), recording as
        :meth:`step` does, through the backend; returns the steps taken.

        ``prefetch``: then start computing the next ``n_steps`` in a thread, on a copy of
        the state (numba backend, no supervisor), for the next call to take over: the
        controller runs while the caller steps SUMO (``Kernel.prefetch``)."""
        n_steps = max(min(int(n_steps), self.n_steps - self.k), 0)
        if self._kernel is not None:
            # with prefetch the block's records and events are written while the next
            # block computes (Kernel.advance defer / drain)
            self._kernel.advance(self, n_steps, defer=prefetch)
            try:
                self.check()
                if prefetch:
                    self._kernel.prefetch(self, min(n_steps, self.n_steps - self.k))
            finally:
                self._kernel.drain(self)
        else:
            for _ in range(n_steps):
                self.step()
            self.check()
        return n_steps

    def check(self) -> None:
        """Apply the scenario's fault settings to the state reached: a non-finite plant or
        controller state stops the run (``simulation.on_nonfinite``), a barrier violation stops it
        under ``simulation.on_barrier = "stop"``; both raise :class:`RunFailed`."""
        sc = self.scenario
        if sc.on_nonfinite == "stop":
            # one test over all of them (every SUMO step), the vehicles only when it fails
            if not self.fleet.all_finite():
                names = [self.ids[i] for i in self.fleet.bad_vehicles()[:5]]
                raise RunFailed(f"non-finite state of {', '.join(names)} at t = "
                                f"{self.k * self.dt:.3f} s")
        if sc.on_barrier == "stop" and self.result.barrier_counts.any():
            i, j = np.argwhere(self.result.barrier_counts)[0]
            raise RunFailed(f"barrier violated (velocity error |z2| >= controller.sigma2 = "
                            f"{sc.controller.sigma2:g} m/s, simulation.on_barrier = \"stop\") "
                            f"by {self.ids[i]} on axis {'xy'[j]} by t = {self.k * self.dt:.3f} s")

    def finish(self) -> None:
        """Record the final state at t = duration (the law evaluated, the command held)."""
        t = self.k * self.dt
        x_r, v_r = self.reference(t)
        out = ctl.evaluate(self.ps.x, self.ps.v, x_r, v_r, self.ctrl, self.law)
        held = self.delay.peek() if self.plant.delay_steps else self.ctrl.u
        if self.channel is not None:  # the actuator's, not the controller's
            link = self.channel.input
            held = (link.buf.reshape(self.plant.delay_steps, -1, 2)[self.delay.head].copy()
                    if self.plant.delay_steps else link.act_u.reshape(-1, 2))
        applied = plt_.saturate(held, self.plant.q_star)
        rec = self.result
        if self.k % rec.every == 0:
            rec.record(self.k // rec.every, t, self.ps.x + self.origin, self.ps.v,
                       x_r + self.origin, self.ps.x - x_r, out.w, self.ctrl.u, applied)

    def run(self, progress: Callable[[float], None] | None = None) -> RunResult:
        """Run to the end (or until interrupted) and return the result.

        Parameters
        ----------
        progress : callable, optional
            Called with the fraction done, about 200 times over the run.
        """
        start = time.perf_counter()
        self.status = "running"
        every = max(self.n_steps // 200, 1)
        try:
            while self.k < self.n_steps:
                safepoint.check()  # a signal noted since the last block stops the run here
                self.advance(every - self.k % every)
                if progress is not None:
                    progress(self.k / self.n_steps)
            self.finish()
            self.status = "finished"
        except KeyboardInterrupt:
            self.status = "interrupted"
            self.result.message = f"interrupted at t = {self.k * self.dt:.3f} s"
        except RunFailed as exc:
            self.status = "failed"
            self.result.message = str(exc)
        self.result.finalize(self.status, self.k, time.perf_counter() - start)
        return self.result
