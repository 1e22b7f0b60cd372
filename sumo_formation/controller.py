"""The adaptive formation control law of the paper, vectorized over vehicles and axes.

The equations are those of ``shared/design/controller.md`` (the paper taken to a complete,
self-consistent set; equation numbers are the paper's). Every quantity is an array of shape
``(n_vehicles, 2)`` (axis 1: longitudinal x, lateral y), except the RBF weights, shaped
``(n_vehicles, 2, n_nodes)``; every operation is element-wise, so that the law of one
vehicle does not depend on how many others are computed beside it.

Two presets:

``consistent`` (default)
    command-filtered backstepping in its standard form: the filtered virtual control is
    ``x*``, its derivative ``c * v*`` is the feed-forward of U, and the command filter has
    magnitude and rate limits (Farrell et al. 2009) that prevent wind-up.
``literal``
    the paper's text at face value: ``xi2 = v - v* - v^r - psi2``, ``eta1`` driven by
    ``v* - alpha``, U's feed-forward ``+v^r``, the unlimited filter of eq. (9).

No SUMO import here: the law is pure functions over arrays, the state is explicit.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

PRESETS = ("consistent", "literal")

#: Defaults of every controller constant, per preset. Units: o1, o2, b1, b2, g, s, l,
#: c [1/s]; delta, rho, eps [-]; sigma1 [m]; sigma2, vm [m/s]; rate_limit [m/s^2];
#: rbf centres and width [m/s]; rho_bar, phi [m/s^2].
PRESET_DEFAULTS: dict[str, dict[str, float | int]] = {
    "consistent": dict(
        o1=9.0, o2=1.2, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=8.0, vm=1.0, rate_limit=4.2, c=40.0, delta=0.8,
        rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=8.0,
    ),
    "literal": dict(
        o1=9.0, o2=1.2, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=300.0, vm=float("inf"), rate_limit=float("inf"), c=40.0,
        delta=0.8, rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=6.0,
    ),
}


@dataclass(frozen=True)
class LawParams:
    """Constants of the control law (one set for every vehicle and axis).

    Parameters
    ----------
    literal : bool
        True for the ``literal`` preset's equation forms.
    o1, o2 : float
        Backstepping gains [1/s].
    b1, b2 : float
        Auxiliary-system (delay and saturation compensation) gains [1/s].
    g : float
        Observer gain [1/s].
    s, l : float
        RBF adaptation gain and leakage [-].
    sigma2 : float
        Barrier bound on z2 [m/s].
    vm : float
        Magnitude limit of the command filter around v^r [m/s] (inf: none).
    rate_limit : float
        Rate limit of the command filter [m/s^2] (inf: none).
    c : float
        Command filter bandwidth [rad/s].
    delta : float
        Command filter damping [-].
    centres : ndarray, shape (n_nodes,)
        RBF centres [m/s].
    width : float
        RBF width zeta [m/s].
    rho : float
        Relative trigger threshold, in the law's factor ``(1 + rho)`` [-].
    rho_bar : float
        Robustness term of eq. (5) [m/s^2].
    eps : ndarray, shape (2,)
        Smoothing constants eps1 (x), eps2 (y) of eq. (5) [-].
    q_star : float
        Saturation bound, for the auxiliary system [m/s^2].
    """

    literal: bool
    o1: float
    o2: float
    b1: float
    b2: float
    g: float
    s: float
    l: float
    sigma2: float
    vm: float
    rate_limit: float
    c: float
    delta: float
    centres: np.ndarray
    width: float
    rho: float
    rho_bar: float
    eps: np.ndarray
    q_star: float


@dataclass
class ControllerState:
    """Explicit state of the law; every array has shape (n, 2) unless noted.

    Attributes
    ----------
    psi1 [m], psi2 [m/s] : auxiliary system (eq. 10)
    xs [m/s], vs [m/s^2 / c] : command filter states x*, v* (eq. 9)
    eta1 [m], eta2 [m/s] : filter compensation (eq. 11)
    h_hat [m/s^2] : observer state, d_hat = h_hat + g v
    w_hat : RBF weights, shape (n, 2, n_nodes)
    u [m/s^2] : command held by the trigger
    """

    psi1: np.ndarray
    psi2: np.ndarray
    xs: np.ndarray
    vs: np.ndarray
    eta1: np.ndarray
    eta2: np.ndarray
    h_hat: np.ndarray
    w_hat: np.ndarray
    u: np.ndarray

    def copy(self) -> "ControllerState":
        return ControllerState(*(getattr(self, f.name).copy() for f in fields(self)))


@dataclass
class LawOutput:
    """Algebraic quantities of one evaluation of the law, shape (n, 2) each."""

    alpha: np.ndarray  # virtual control [m/s]
    s_m: np.ndarray  # magnitude-limited virtual control [m/s]
    xi1: np.ndarray  # [m]
    z2: np.ndarray  # compensated velocity error [m/s]
    basis: np.ndarray  # RBF activations K(v), shape (n, 2, n_nodes)
    f_hat: np.ndarray  # RBF drag estimate [m/s^2]
    barrier: np.ndarray  # z2 / (sigma2^2 - z2^2), floored denominator [s/m]
    violated: np.ndarray  # bool, |z2| >= sigma2
    U: np.ndarray  # continuous law [m/s^2]
    w: np.ndarray  # law after eq. (5), before the trigger [m/s^2]


def make_params(values: dict, *, preset: str, rho: float, eps: tuple[float, float],
                q_star: float) -> LawParams:
    """Build LawParams from a resolved dict of controller constants (see PRESET_DEFAULTS)."""
    centres = np.linspace(values["rbf_v_min"], values["rbf_v_max"], int(values["rbf_nodes"]))
    return LawParams(
        literal=(preset == "literal"),
        o1=values["o1"], o2=values["o2"], b1=values["b1"], b2=values["b2"], g=values["g"],
        s=values["s"], l=values["l"], sigma2=values["sigma2"], vm=values["vm"],
        rate_limit=values["rate_limit"], c=values["c"], delta=values["delta"],
        centres=centres, width=values["rbf_width"], rho=rho, rho_bar=values["rho_bar"],
        eps=np.asarray(eps, dtype=float), q_star=q_star,
    )


def rbf_basis(v: np.ndarray, p: LawParams) -> np.ndarray:
    """Gaussian activations ``exp(-(v - c_k)^2 / zeta^2)``, shape (n, 2, n_nodes)."""
    d = (v[..., None] - p.centres) / p.width
    return np.exp(-d * d)


def magnitude_limited(alpha: np.ndarray, v_r: np.ndarray, p: LawParams) -> np.ndarray:
    """``S_M = v^r + clip(alpha - v^r, -VM, VM)`` [m/s] (identity with VM = inf)."""
    return v_r + np.clip(alpha - v_r, -p.vm, p.vm)


def virtual_control(x: np.ndarray, x_r: np.ndarray, v_r: np.ndarray, st: ControllerState,
                    p: LawParams) -> tuple[np.ndarray, np.ndarray]:
    """``xi1 = x - x_r - psi1`` and ``alpha = -o1 xi1 - b1 psi1 + v_r`` (eq. 12) [m], [m/s]."""
    xi1 = x - x_r - st.psi1
    alpha = -p.o1 * xi1 - p.b1 * st.psi1 + v_r
    return xi1, alpha


def init_state(x: np.ndarray, v: np.ndarray, x_r: np.ndarray, v_r: np.ndarray, n_nodes: int,
               p: LawParams) -> ControllerState:
    """Initial controller state: psi = eta = 0, v* = 0, x*(0) = S_M(alpha(0)) (literal:
    alpha(0), as eq. 9), h_hat(0) = -g v(0) (so d_hat(0) = 0), W_hat = 0, u = 0."""
    n = x.shape[0]
    zero = np.zeros((n, 2))
    st = ControllerState(zero.copy(), zero.copy(), zero.copy(), zero.copy(), zero.copy(),
                         zero.copy(), -p.g * v, np.zeros((n, 2, n_nodes)), zero.copy())
    _, alpha = virtual_control(x, x_r, v_r, st, p)
    st.xs = alpha.copy() if p.literal else magnitude_limited(alpha, v_r, p)
    return st


def evaluate(x: np.ndarray, v: np.ndarray, x_r: np.ndarray, v_r: np.ndarray,
             st: ControllerState, p: LawParams) -> LawOutput:
    """Evaluate the law at one instant (no state change).

    Parameters
    ----------
    x, v : ndarray, shape (n, 2)
        Vehicle position [m] and velocity [m/s] (paper frame).
    x_r, v_r : ndarray, shape (n, 2)
        Reference of each vehicle (leader plus offset) [m] and leader velocity [m/s].
    st : ControllerState
    p : LawParams
    """
    xi1, alpha = virtual_control(x, x_r, v_r, st, p)
    s_m = magnitude_limited(alpha, v_r, p)
    if p.literal:
        xi2 = v - st.vs - v_r - st.psi2
        feed_forward = v_r
    else:
        xi2 = v - st.xs - st.psi2
        feed_forward = p.c * st.vs
    z2 = xi2 - st.eta2
    basis = rbf_basis(v, p)
    f_hat = np.einsum("ijk,ijk->ij", st.w_hat, basis) / p.g
    d_hat = st.h_hat + p.g * v
    sig2 = p.sigma2 * p.sigma2
    denom = sig2 - z2 * z2
    violated = denom <= 0.0
    barrier = z2 / np.maximum(denom, 1e-6 * sig2)
    U = (-p.o2 * xi2 - p.b2 * st.psi2 + feed_forward - st.eta1 - d_hat - barrier - f_hat)
    w = -(1.0 + p.rho) * (U * np.tanh(U * z2 / p.eps) + p.rho_bar * np.tanh(p.rho_bar * z2 / p.eps))
    return LawOutput(alpha, s_m, xi1, z2, basis, f_hat, barrier, violated, U, w)


def integrate(st: ControllerState, out: LawOutput, v: np.ndarray, sat_u: np.ndarray,
              sat_u_delayed: np.ndarray, dt: float, p: LawParams) -> None:
    """Advance the controller state in place by one forward-Euler step of length dt [s].

    Parameters
    ----------
    st : ControllerState
        Updated in place.
    out : LawOutput
        The law evaluated at the step start.
    v : ndarray, shape (n, 2)
        Vehicle velocity at the step start [m/s].
    sat_u, sat_u_delayed : ndarray, shape (n, 2)
        Saturated held command now and tau ago [m/s^2].
    """
    dpsi1 = st.psi2 - p.b1 * st.psi1
    dpsi2 = -p.b2 * st.psi2 - sat_u + sat_u_delayed
    two_delta = 2.0 * p.delta
    if p.literal:
        dxs = p.c * st.vs
        dvs = -two_delta * p.c * st.vs - p.c * (st.xs - out.alpha)
        deta1 = -p.o1 * st.eta1 + st.eta2 + (st.vs - out.alpha)
    else:
        rate = np.clip((p.c / two_delta) * (out.s_m - st.xs), -p.rate_limit, p.rate_limit)
        dxs = p.c * st.vs
        dvs = two_delta * (rate - p.c * st.vs)
        deta1 = -p.o1 * st.eta1 + st.eta2 + (st.xs - out.alpha)
    deta2 = -p.o2 * st.eta2 - st.eta1
    dh = -p.g * st.h_hat - p.g * (p.g * v + out.f_hat + sat_u_delayed)
    dw = p.s * (out.barrier[..., None] * out.basis) - (p.s * p.l) * st.w_hat

    st.psi1 += dt * dpsi1
    st.psi2 += dt * dpsi2
    st.xs += dt * dxs
    st.vs += dt * dvs
    st.eta1 += dt * deta1
    st.eta2 += dt * deta2
    st.h_hat += dt * dh
    st.w_hat += dt * dw
