"""Update every control step: the continuous-time controller."""

from .._jit import jitable

NAME = "continuous"
PARAMS = ()


@jitable
def fire(w, u, p):
    return True
