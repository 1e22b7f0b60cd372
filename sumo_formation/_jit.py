"""The package's one door to numba, with no side effects on import.

Importing this module imports no numba (``import numba`` costs about 0.4 s and a ctypes
probe): loading and validating a scenario, plotting or reading a run never pays for the
compiler. Two decorators, for the two kinds of compiled code:

:func:`njit`
    a function called from Python (``supervisor._plan``, ``record``'s folds, ...): it is
    compiled the first time it is called, with numba's options (``cache=True`` and so
    on); without numba it runs as plain Python.
:func:`jitable`
    a block's *compiled entry* (a trigger rule's ``fire``, the controller's scalar law,
    the plant's scalar update, the leader's Horner step): a plain function, callable
    from Python and, once numba is loaded, from compiled code (numba's
    ``register_jitable``), where :mod:`sumo_formation.kernel` composes the entries into
    its step loop. The function object stays the one defined, so the NumPy reference
    of a block may call it too.

``numba()`` imports numba (once) and registers every entry; ``HAVE_NUMBA`` says whether
it is installed, found without importing it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import os

#: Whether numba is installed (looked up, not imported).
HAVE_NUMBA = importlib.util.find_spec("numba") is not None

_ENTRIES: list = []
_NUMBA = None


def numba():
    """The numba module, imported on first use; every :func:`jitable` entry is then
    registered with it. Raises ImportError where numba is not installed."""
    global _NUMBA
    if _NUMBA is None:
        import numba as nb
        from numba.extending import register_jitable

        for fn in _ENTRIES:
            register_jitable(fn)
        _register_lazy(nb)
        _NUMBA = nb
    return _NUMBA


def jitable(fn):
    """Mark ``fn`` as a compiled entry: returned unchanged, callable from compiled code
    once :func:`numba` ran (now, if numba is already loaded)."""
    _ENTRIES.append(fn)
    if _NUMBA is not None:
        from numba.extending import register_jitable

        register_jitable(fn)
    return fn


def fingerprint(*fns) -> int:
    """A number that changes with the source of ``fns`` (and of this package's numba
    setting): part of a composed kernel's closure, so that numba's cache, which keys a
    function on its own file only, compiles it again when an entry it calls changed."""
    h = hashlib.sha256(os.environ.get("SUMO_FORMATION_KERNEL_LIBM", "").encode())
    for fn in fns:
        h.update(fn.__module__.encode() + b":" + fn.__qualname__.encode())
        h.update(inspect.getsource(fn).encode())
    return int.from_bytes(h.digest()[:7], "little")


class LazyJit:
    """A function compiled by numba on its first call (see :func:`njit`)."""

    def __init__(self, py_func, options: dict):
        self.py_func = py_func
        self.options = options
        self._compiled = None
        functools.update_wrapper(self, py_func)

    def compiled(self):
        """The numba dispatcher (compiled or loaded from the cache on first call), or the
        Python function where numba is not installed."""
        if self._compiled is None:
            self._compiled = (numba().njit(**self.options)(self.py_func) if HAVE_NUMBA
                              else self.py_func)
        return self._compiled

    def __call__(self, *args):
        return (self._compiled or self.compiled())(*args)


def njit(*args, **options):
    """``numba.njit`` compiled on first call: ``@njit`` or ``@njit(cache=True, ...)``."""
    if args and callable(args[0]) and not options:
        return LazyJit(args[0], {})
    return lambda fn: LazyJit(fn, options)


def _register_lazy(nb) -> None:
    """Compiled code that calls a :class:`LazyJit` function sees its dispatcher."""
    from numba.extending import typeof_impl

    @typeof_impl.register(LazyJit)
    def _typeof_lazy(val, c):
        return nb.typeof(val.compiled())
