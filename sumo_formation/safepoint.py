"""Safe points: where a run stops when it is asked to (Ctrl-C, SIGTERM).

A signal handler that raises ``KeyboardInterrupt`` raises it wherever the main thread is
at that moment, and some of those places turn it into something else. numba compiling a
function on its first call (the first steps on a fresh install, before its cache exists)
catches it and leaves the function without a compiled object: the step then fails with
"no compiled object yet" and the run is recorded as failed, exit 1. A finalizer or a
weakref callback it lands in prints "Exception ignored" and the run goes on.

So inside :func:`deferred` the handlers of the run command (``cli/guard.py``) and of a
study's case process only note the signal (:func:`ask`), and the run's loops take it at
their next :func:`check`, between two steps: before every SUMO step
(``SumoSession.step``), before every block of a standalone run, and between the parts of
starting a co-simulation. There a ``KeyboardInterrupt`` stops the run as an interrupt,
with its record. A signal still noted when the block ends (it came in the run's last
step) is the caller's to take (:func:`take`). Outside :func:`deferred` (a library user's
own process, the parts of a command around the run) nothing changes.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

_depth = 0  # how many deferred() blocks the process is in
_asked: int | None = None  # the signal noted, until a check() or take() takes it


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Inside, :func:`ask` notes a signal for the next :func:`check` instead of letting
    the handler raise. A block left by an exception forgets a signal still noted (the
    run has stopped anyway)."""
    global _depth, _asked
    _depth += 1
    try:
        yield
    except BaseException:
        if _depth == 1:
            _asked = None
        raise
    finally:
        _depth -= 1


def ask(signum: int) -> bool:
    """From a signal handler: inside :func:`deferred`, note ``signum`` (the first one
    noted is kept) and return True; outside, return False (the handler acts at once)."""
    global _asked
    if not _depth:
        return False
    if _asked is None:
        _asked = signum
    return True


def check() -> None:
    """A safe point: raise ``KeyboardInterrupt`` if a signal was noted (and forget it)."""
    global _asked
    if _asked is not None:
        _asked = None
        raise KeyboardInterrupt


def take() -> int | None:
    """The signal noted and not yet taken (then forgotten), or None."""
    global _asked
    signum, _asked = _asked, None
    return signum
