"""The paper's relative threshold, eq. (6): update when ``|w - u| >= rho |u| + phi``."""

from .._jit import jitable

NAME = "dynamic"
PARAMS = ("rho", "phi")  # [-], [m/s^2]


@jitable
def fire(w, u, p):
    return abs(w - u) >= p[0] * abs(u) + p[1]
