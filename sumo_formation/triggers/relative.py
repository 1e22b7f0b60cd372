"""A purely relative threshold: update when ``|w - u| >= rho |u|`` (eq. 6 without its
absolute part ``phi``; with ``u = 0`` held, any change of the law triggers)."""

from .._jit import jitable

NAME = "relative"
PARAMS = ("rho",)  # [-]


@jitable
def fire(w, u, p):
    return abs(w - u) >= p[0] * abs(u)
