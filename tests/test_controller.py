"""The control law: vectorization contract, initial values, equation forms, barrier."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sumo_formation import controller as ctl


def params(preset="consistent", **over):
    vals = {**ctl.PRESET_DEFAULTS[preset], **over}
    return ctl.make_params(vals, preset=preset, rho=0.01, eps=(4.0, 4.0), q_star=4.5)


def random_state(rng, n, nodes=11):
    r = lambda *s: rng.normal(size=s)  # noqa: E731
    return ctl.ControllerState(r(n, 2), r(n, 2), r(n, 2), r(n, 2), r(n, 2), r(n, 2), r(n, 2),
                               r(n, 2, nodes), r(n, 2))


@pytest.mark.parametrize("preset", ctl.PRESETS)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_one_vehicle_equals_its_row_in_a_fleet(preset, seed):
    """scipy's contract: law(fleet)[i] == law(fleet[i]) for every output."""
    rng = np.random.default_rng(seed)
    n = 9
    p = params(preset)
    x, v, xr, vr = (rng.normal(scale=5, size=(n, 2)) for _ in range(4))
    st_ = random_state(rng, n)
    full = ctl.evaluate(x, v, xr, vr, st_, p)
    for i in (0, 4, 8):
        sl = slice(i, i + 1)
        one_state = ctl.ControllerState(*(getattr(st_, f)[sl] for f in
                                          ("psi1", "psi2", "xs", "vs", "eta1", "eta2", "h_hat",
                                           "w_hat", "u")))
        one = ctl.evaluate(x[sl], v[sl], xr[sl], vr[sl], one_state, p)
        for name in ("alpha", "z2", "f_hat", "U", "w"):
            assert np.array_equal(getattr(one, name)[0], getattr(full, name)[i]), name


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=50, deadline=None)
def test_law_opposes_z2(seed):
    """Eq. (5): both terms carry the sign of z2, so w * z2 <= 0 whatever U is."""
    rng = np.random.default_rng(seed)
    p = params()
    n = 6
    x, v, xr, vr = (rng.normal(scale=5, size=(n, 2)) for _ in range(4))
    out = ctl.evaluate(x, v, xr, vr, random_state(rng, n), p)
    assert np.all(out.w * out.z2 <= 0)


def test_initial_state():
    p = params()
    x = np.array([[35.0, -4.8]])
    v = np.array([[9.0, 0.0]])
    xr = np.array([[25.0, 0.0]])
    vr = np.array([[10.0, 0.0]])
    st_ = ctl.init_state(x, v, xr, vr, 11, p)
    # alpha(0) = -o1 (x - x_r) + v_r = (-80, 43.2); S_M limits it to v_r +- VM
    assert st_.xs.tolist() == [[9.0, 1.0]]
    assert np.array_equal(st_.h_hat + p.g * v, np.zeros((1, 2)))  # d_hat(0) = 0
    lit = ctl.init_state(x, v, xr, vr, 11, params("literal"))
    np.testing.assert_allclose(lit.xs, [[-80.0, 43.2]])  # x*(0) = alpha(0), eq. (9)


def test_equation_forms_of_the_presets():
    rng = np.random.default_rng(1)
    n = 3
    x, v, xr, vr = (rng.normal(size=(n, 2)) for _ in range(4))
    st_ = random_state(rng, n)
    st_.w_hat[:] = 0.0
    for preset in ctl.PRESETS:
        p = params(preset)
        out = ctl.evaluate(x, v, xr, vr, st_, p)
        xi1 = x - xr - st_.psi1
        if preset == "literal":
            xi2, ff = v - st_.vs - vr - st_.psi2, vr
        else:
            xi2, ff = v - st_.xs - st_.psi2, p.c * st_.vs
        z2 = xi2 - st_.eta2
        d_hat = st_.h_hat + p.g * v
        U = -p.o2 * xi2 - p.b2 * st_.psi2 + ff - st_.eta1 - d_hat - z2 / (p.sigma2**2 - z2**2)
        np.testing.assert_allclose(out.xi1, xi1)
        np.testing.assert_allclose(out.z2, z2)
        np.testing.assert_allclose(out.U, U, rtol=1e-12, atol=1e-12)
        w = -(1 + p.rho) * (U * np.tanh(U * z2 / 4.0) + p.rho_bar * np.tanh(p.rho_bar * z2 / 4.0))
        np.testing.assert_allclose(out.w, w, rtol=1e-12, atol=1e-12)


def test_barrier_violation_is_flagged_and_floored():
    p = params(sigma2=1.0)
    n = 1
    st_ = ctl.ControllerState(*(np.zeros((n, 2)) for _ in range(7)), np.zeros((n, 2, 11)),
                              np.zeros((n, 2)))
    v = np.array([[3.0, 0.5]])  # z2 = v - x* = (3, 0.5): x violates, y does not
    out = ctl.evaluate(np.zeros((n, 2)), v, np.zeros((n, 2)), np.zeros((n, 2)), st_, p)
    assert out.violated.tolist() == [[True, False]]
    assert out.barrier[0, 0] == pytest.approx(3.0 / 1e-6)
    assert np.isfinite(out.w).all()


def test_command_filter_limits():
    """With VM and R the filter's output stays within v_r +- VM and moves at <= R."""
    p = params()
    n = 1
    st_ = ctl.ControllerState(*(np.zeros((n, 2)) for _ in range(7)), np.zeros((n, 2, 11)),
                              np.zeros((n, 2)))
    x = np.array([[50.0, -30.0]])  # huge errors: alpha far outside v_r +- VM
    zero = np.zeros((n, 2))
    prev = st_.xs.copy()
    for _ in range(3000):
        out = ctl.evaluate(x, zero, zero, zero, st_, p)
        ctl.integrate(st_, out, zero, zero, zero, 1e-3, p)
        assert np.all(np.abs(st_.xs - prev) <= p.rate_limit * 1e-3 + 1e-12)
        prev = st_.xs.copy()
    np.testing.assert_allclose(st_.xs, [[-1.0, 1.0]], atol=1e-3)
