"""The adaptive formation control law of the paper, vectorized over vehicles and axes.

The equations are those of ``shared/design/controller.md`` (the paper taken to a complete,
self-consistent set; equation numbers are the paper's). Every quantity is an array of shape
``(n_vehicles, 2)`` (axis 1: longitudinal x, lateral y), except the RBF weights, shaped
``(n_vehicles, 2, n_nodes)``; every operation is element-wise, so that the law of one
vehicle does not depend on how many others are computed beside it.

Three presets:

``consistent`` (default)
    command-filtered backstepping in its standard form: the filtered virtual control is
    ``x*``, its derivative ``c * v*`` is the feed-forward of U, and the command filter has
    magnitude and rate limits (Farrell et al. 2009) that prevent wind-up.
``literal``
    the paper's text at face value: ``xi2 = v - v* - v^r - psi2``, ``eta1`` driven by
    ``v* - alpha``, U's feed-forward ``+v^r``, the unlimited filter of eq. (9).
``comfort``
    consistent's equations with softer gains and a finer trigger (its constants in
    ``scenario.PRESET_DEFAULTS`` and ``PRESET_TRIGGER_DEFAULTS``), chosen from the explored
    design space (docs/design-space.md); every form but ``literal``'s is consistent's.

No SUMO import here: the law is pure functions over arrays, the state is explicit.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ._jit import jitable

from .scenario import PRESET_DEFAULTS, PRESETS  # noqa: E402,F401 - the presets' constants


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
    """Gaussian activations ``exp(-(v - c_k)^2 / zeta^2)``, shape (n, 2, n_nodes).

    One exp per node. The centres are equally spaced, so the nodes' exponentials also
    follow a recurrence (3 exps per vehicle and axis instead of 11, bench/
    kernel_recurrence.py); measured, it is slower in the kernel than NumPy's vectorised
    exp over the 11 nodes (bench/RESULTS.md part 3a) and 14x slower here, so neither
    path uses it."""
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


# -- the compiled entries: the law for one (vehicle, axis) entry ---------------------------
# The same equations as evaluate() / integrate() above, operand by operand, on scalars:
# sumo_formation.kernel composes them into its step loop (tests/test_kernel.py holds the
# two paths bit-equal). ``k`` is the tuple law_constants() makes once per kernel call.

def law_constants(p: LawParams) -> tuple[float, ...]:
    """The law's constants for the entries below, derived ones computed once."""
    two_delta = 2.0 * p.delta
    sig2 = p.sigma2 * p.sigma2
    return (p.o1, p.o2, p.b1, p.b2, p.g, p.s, p.l, p.sigma2, p.vm, p.rate_limit, p.c,
            p.delta, p.width, p.rho, p.rho_bar, sig2, 1e-6 * sig2, -(1.0 + p.rho), two_delta,
            -two_delta * p.c, p.c / two_delta, p.s * p.l)


(K_O1, K_O2, K_B1, K_B2, K_G, K_S, K_L, K_SIGMA2, K_VM, K_RATE, K_C, K_DELTA, K_WIDTH, K_RHO,
 K_RHO_BAR, K_SIG2, K_FLOOR, K_GAIN_W, K_TWO_DELTA, K_NEG_TWO_DELTA_C, K_C_OVER_TWO_DELTA,
 K_S_L) = range(22)


@jitable
def rbf_argument(v, centre, width):
    """The exponent of a Gaussian node, ``-((v - c) / zeta)^2`` (as rbf_basis)."""
    d = (v - centre) / width
    return -d * d


@jitable
def law_entry(literal, k, x, v, x_r, v_r, psi1, psi2, xs, vs, eta1, eta2, h_hat, f_hat):
    """evaluate() up to eq. (5)'s tanh, for one entry: returns alpha, S_M, z2, the
    barrier term, whether |z2| >= sigma2, and U [m/s, m/s, m/s, s/m, -, m/s^2]."""
    xi1 = x - x_r - psi1
    alpha = -k[K_O1] * xi1 - k[K_B1] * psi1 + v_r
    vm = k[K_VM]
    lim = alpha - v_r
    lim = -vm if lim < -vm else lim
    lim = vm if lim > vm else lim
    if literal:
        xi2 = v - vs - v_r - psi2
        feed_forward = v_r
    else:
        xi2 = v - xs - psi2
        feed_forward = k[K_C] * vs
    z2 = xi2 - eta2
    d_hat = h_hat + k[K_G] * v
    denom = k[K_SIG2] - z2 * z2
    floor = k[K_FLOOR]
    barrier = z2 / (denom if (denom > floor or denom != denom) else floor)
    U = (-k[K_O2] * xi2 - k[K_B2] * psi2 + feed_forward - eta1 - d_hat - barrier - f_hat)
    return alpha, v_r + lim, z2, barrier, denom <= 0.0, U


@jitable
def command_entry(k, U, tanh_u, tanh_rho):
    """eq. (5): ``w = -(1 + rho) (U tanh(U z2 / eps) + rho_bar tanh(rho_bar z2 / eps))``,
    from the two tanh values [m/s^2]."""
    return k[K_GAIN_W] * (U * tanh_u + k[K_RHO_BAR] * tanh_rho)


@jitable
def integrate_entry(literal, k, dt, v, psi1, psi2, xs, vs, eta1, eta2, h_hat, alpha, s_m,
                    f_hat, sat_u, applied):
    """integrate() for one entry but the RBF weights: the new psi1, psi2, x*, v*, eta1,
    eta2, h_hat after a forward-Euler step of ``dt`` [s]."""
    c = k[K_C]
    dpsi1 = psi2 - k[K_B1] * psi1
    dpsi2 = -k[K_B2] * psi2 - sat_u + applied
    if literal:
        dxs = c * vs
        dvs = k[K_NEG_TWO_DELTA_C] * vs - c * (xs - alpha)
        deta1 = -k[K_O1] * eta1 + eta2 + (vs - alpha)
    else:
        rate_limit = k[K_RATE]
        rate = k[K_C_OVER_TWO_DELTA] * (s_m - xs)
        rate = -rate_limit if rate < -rate_limit else rate
        rate = rate_limit if rate > rate_limit else rate
        dxs = c * vs
        dvs = k[K_TWO_DELTA] * (rate - c * vs)
        deta1 = -k[K_O1] * eta1 + eta2 + (xs - alpha)
    deta2 = -k[K_O2] * eta2 - eta1
    g = k[K_G]
    dh = -g * h_hat - g * (g * v + f_hat + applied)
    return (psi1 + dt * dpsi1, psi2 + dt * dpsi2, xs + dt * dxs, vs + dt * dvs,
            eta1 + dt * deta1, eta2 + dt * deta2, h_hat + dt * dh)


@jitable
def weight_entry(k, dt, w, barrier, activation):
    """One RBF weight after a forward-Euler step: ``w + dt (s barrier K - s l w)``."""
    return w + dt * (k[K_S] * (barrier * activation) - k[K_S_L] * w)
