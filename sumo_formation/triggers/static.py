"""A fixed threshold: update when ``|w - u| >= threshold`` (the comparison strategy
behind the paper's Rate* column)."""

from .._jit import jitable

NAME = "static"
PARAMS = ("threshold",)  # [m/s^2]


@jitable
def fire(w, u, p):
    return abs(w - u) >= p[0]
