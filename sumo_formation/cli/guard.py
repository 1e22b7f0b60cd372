"""What keeps a run's record whatever happens to the process: signals at any moment, and
SUMO dying under it.

:class:`Interrupts` handles SIGINT and SIGTERM of a run. The first stops the run: a
``KeyboardInterrupt``, which the run turns into status ``interrupted``, raised at once
or, inside the run's steps (:func:`sumo_formation.safepoint.deferred`), at the next safe
point between two steps, so that it never lands inside numba compiling a kernel or in a
finalizer. Every later one, one that the run's last step left noted, and any that
arrives while the outputs are being written (:meth:`Interrupts.shield`), is held: the
atomic writes finish first, then the command exits with 130.

:func:`run_guarded` runs a co-simulation in a child process (``os.fork``; libsumo runs
SUMO inside the process that calls it, and a SUMO that segfaults takes that process with
it). The parent only waits and passes SIGINT / SIGTERM on. When the child dies of a
signal the parent keeps what the child streamed (the ``.NAME.part`` files become
``NAME`` up to their last complete line), writes summary.json with status ``failed``,
the signal and the simulated time the child had reached (a heartbeat in shared memory),
and says so in one line. Where ``os.fork`` does not exist the run is not guarded.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import signal
import sys
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from .. import safepoint

#: Heartbeat slots (float64): the phase (0 starting, 1 warm-up, 2 formation, 3 writing)
#: and the SUMO steps of that phase done.
PHASES = ("starting", "warm-up", "formation", "writing")
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupts:
    """SIGINT / SIGTERM of one run: the first raises ``KeyboardInterrupt`` (at the next
    safe point inside :func:`safepoint.deferred`), the others (and any during
    :meth:`shield`) are held (:attr:`held`)."""

    def __init__(self) -> None:
        self.count = 0
        self.shielded = 0
        self.armed = True
        self.held: int | None = None
        self.held_at_end = False  # the held one came in the run's last step
        self._previous: dict[int, object] = {}

    def handler(self, signum, frame) -> None:
        self.count += 1
        if self.shielded or not self.armed or self.count > 1:
            self.held = signum
            return
        if safepoint.ask(signum):  # in the run's steps: taken between two of them
            return
        raise KeyboardInterrupt

    def disarm(self) -> None:
        """From now on (the run has returned) signals are held, never raised; one the
        run's last step left noted is held too."""
        self.armed = False
        noted = safepoint.take()
        if noted is not None and self.held is None:
            self.held, self.held_at_end = noted, True

    def install(self) -> "Interrupts":
        for s in STOP_SIGNALS:
            self._previous[s] = signal.signal(s, self.handler)
        return self

    def restore(self) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()

    @contextlib.contextmanager
    def shield(self) -> Iterator[None]:
        """Signals that arrive inside are held, not raised: what is being written is
        written whole."""
        self.shielded += 1
        try:
            yield
        finally:
            self.shielded -= 1


class Heartbeat:
    """Where the run is, in memory shared with the parent: (phase, steps of the phase)."""

    def __init__(self) -> None:
        self._map = mmap.mmap(-1, 16)  # anonymous and shared: survives os.fork
        self.slots = np.frombuffer(self._map, dtype=np.float64)
        self.slots[:] = 0.0

    def at(self, step_s: float) -> tuple[str, float]:
        """(phase, the time reached [s]: SUMO steps of the phase x the step length)."""
        phase = int(self.slots[0])
        return PHASES[min(max(phase, 0), len(PHASES) - 1)], float(self.slots[1]) * step_s


def _die_with_parent() -> None:
    """Linux: the child gets SIGTERM (stops and keeps its outputs) if the parent dies."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def signal_name(signum: int) -> str:
    with contextlib.suppress(ValueError):
        return signal.Signals(signum).name
    return f"signal {signum}"


def run_guarded(child: Callable[[Heartbeat], int], on_crash: Callable[[int, Heartbeat], int]
                ) -> int:
    """``child(heartbeat)`` in a forked process; its exit code, or ``on_crash(signum,
    heartbeat)`` when it died of a signal."""
    if not hasattr(os, "fork"):  # pragma: no cover - not Linux / macOS
        return child(Heartbeat())
    beat = Heartbeat()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: the whole run, then exit without unwinding the parent's stack
        code = 1
        try:
            _die_with_parent()
            if os.getppid() != parent:  # the parent died before the prctl
                os._exit(1)
            code = child(beat)
        except SystemExit as exc:  # pragma: no cover
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # pragma: no cover - as an unguarded process would end
            import traceback

            traceback.print_exc()
        finally:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            os._exit(code)

    def forward(signum, frame):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signum)

    previous = {s: signal.signal(s, forward) for s in STOP_SIGNALS}
    try:
        while True:
            try:
                _, status = os.waitpid(pid, 0)
                break
            except ChildProcessError:  # pragma: no cover
                return 1
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    if os.WIFSIGNALED(status):
        return on_crash(os.WTERMSIG(status), beat)
    return os.waitstatus_to_exitcode(status)


def keep_streamed(out: Path) -> list[str]:
    """The ``.NAME.part`` files of a run that died, as ``NAME``, cut after their last
    complete line (a line half written when the process died is dropped). Returns the
    names kept."""
    kept = []
    for part in sorted(out.glob(".*.part")):
        name = part.name[1:-len(".part")]
        with open(part, "rb+") as f:
            f.truncate(_last_line_end(f))
        os.replace(part, out / name)
        kept.append(name)
    return kept


def _last_line_end(f, chunk: int = 1 << 16) -> int:
    """The offset just past the last newline of a file open for binary reading, read
    backwards a chunk at a time (a streamed record may be gigabytes); 0 if none."""
    end = f.seek(0, os.SEEK_END)
    while end > 0:
        start = max(end - chunk, 0)
        f.seek(start)
        at = f.read(end - start).rfind(b"\n")
        if at >= 0:
            return start + at + 1
        end = start
    return 0


def crash_message(signum: int, phase: str, t: float) -> str:
    where = {"starting": "while SUMO was starting",
             "warm-up": f"in the warm-up, {t:.3f} s of SUMO time into it",
             "formation": f"at t = {t:.3f} s",
             "writing": "while the outputs were being written"}[phase]
    return (f"the simulation process (SUMO and the controller) died of signal {signum} "
            f"({signal_name(signum)}) {where}")
