"""Plant: saturation, drag, delay line, and the integration against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sumo_formation import plant

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(hnp.arrays(np.float64, (7, 2), elements=finite), st.floats(0.1, 20.0))
def test_saturation_bounds(u, q):
    s = plant.saturate(u, q)
    assert np.all(np.abs(s) <= q)
    inside = np.abs(u) <= q
    assert np.array_equal(s[inside], u[inside])  # identity inside the bounds
    assert np.all(np.sign(s[~inside]) == np.sign(u[~inside]))
    assert np.all(np.abs(s[~inside]) == q)  # sign(u) q* outside, eq. (2)


@given(hnp.arrays(np.float64, (5, 2), elements=st.floats(-50, 50)))
def test_drag_opposes_motion(v):
    k = np.full((5, 1), 0.5 * 1.206 * 5.58 * 0.3 / 2450.0)
    r = plant.drag(v, k)
    assert np.all(r * v <= 0)  # never pushes the car forward
    np.testing.assert_allclose(r, -k * v * np.abs(v))


@settings(max_examples=50)
@given(st.integers(0, 40), st.integers(1, 120), st.integers(0, 2**31 - 1))
def test_delay_line_is_exact(delay, n, seed):
    rng = np.random.default_rng(seed)
    seq = rng.normal(size=(n, 3, 2))
    line = plant.DelayLine(delay, (3, 2))
    out = np.array([line.push(u) for u in seq])
    for k in range(n):
        expected = seq[k - delay] if k >= delay else np.zeros((3, 2))
        assert np.array_equal(out[k], expected)  # exactly, not approximately


def test_delay_line_returns_copies():
    line = plant.DelayLine(1, (1, 2))
    u = np.ones((1, 2))
    line.push(u)
    u[:] = 5.0  # the caller mutating its array must not change what was stored
    assert np.array_equal(line.push(u), np.ones((1, 2)))


def test_constant_acceleration_closed_form():
    """x = x0 + v0 t + a t^2 / 2 and v = v0 + a t, exactly for a held input."""
    dt, n = 1e-3, 2000
    x = np.array([[0.0, 1.0]])
    v = np.array([[20.0, -0.5]])
    a = np.array([[1.5, 0.25]])
    for _ in range(n):
        plant.advance(x, v, a, dt)
    t = n * dt
    np.testing.assert_allclose(x, [[20.0 * t + 0.75 * t * t, 1.0 - 0.5 * t + 0.125 * t * t]],
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(v, [[20.0 + 1.5 * t, -0.5 + 0.25 * t]], rtol=0, atol=1e-10)


def test_two_seconds_at_20mps_is_40m():
    x, v = np.zeros((1, 2)), np.array([[20.0, 0.0]])
    for _ in range(2000):
        plant.advance(x, v, np.zeros((1, 2)), 1e-3)
    assert x[0, 0] == pytest.approx(40.0, abs=1e-9)


def test_coasting_against_drag_closed_form():
    """v' = -k v|v| gives v = v0 / (1 + k v0 t), x = ln(1 + k v0 t) / k."""
    k = 0.5 * 1.206 * 5.58 * 0.3 / 2135.0
    kk = np.full((1, 1), k)
    dt, n, v0 = 1e-3, 50_000, 30.0
    x, v = np.zeros((1, 2)), np.array([[v0, 0.0]])
    for _ in range(n):
        plant.advance(x, v, plant.drag(v, kk), dt)
    t = n * dt
    assert v[0, 0] == pytest.approx(v0 / (1 + k * v0 * t), rel=1e-5)
    assert x[0, 0] == pytest.approx(np.log1p(k * v0 * t) / k, rel=1e-5)
    assert v[0, 1] == 0.0


def test_disturbance_matches_formula():
    p = plant.PlantParams(mass=np.array([2000.0]), drag_k=np.zeros((1, 1)), q_star=4.5,
                          delay_steps=0, dist_amp=np.array([200.0, 100.0, 100.0]),
                          dist_omega=np.array([0.5, 1.0, 0.4]),
                          dist_phase=np.array([0.0, np.pi / 2, 1.0]),
                          dist_axis=np.array([0, 0, 1]))
    for t in (0.0, 1.3, 17.0):
        f = plant.disturbance_force(t, p)
        assert f[0] == pytest.approx(200 * np.sin(0.5 * t) + 100 * np.cos(t))
        assert f[1] == pytest.approx(100 * np.sin(0.4 * t + 1))


def test_braking_stops_the_vehicle_it_does_not_reverse_it():
    """Braking at 3 m/s^2 from 1.5 m/s: at rest after 0.5 s, 0.375 m on (v^2 / 2|a|),
    and there it stays while the brake is held; the lateral axis is free to go either
    way. The steps held are reported."""
    dt = 1e-3
    x, v = np.zeros((2, 2)), np.array([[1.5, -0.2], [10.0, 0.0]])
    a = np.array([[-3.0, -1.0], [-3.0, 0.0]])
    held_steps = 0
    for k in range(1000):
        held = plant.advance(x, v, a, dt)
        if held is not None:
            assert held.tolist() == [True, False]
            held_steps += 1
    assert v[0, 0] == 0.0 and x[0, 0] == pytest.approx(0.375, abs=1e-12)
    assert held_steps == 500  # the steps from the stop on (the first ends exactly at 0)
    assert v[0, 1] < -1.0  # sideways: a velocity of either sign
    assert v[1, 0] == pytest.approx(7.0) and x[1, 0] == pytest.approx(8.5)
    # a step that ends below zero stops at v^2 / 2|a| within the step
    x, v = np.zeros((1, 2)), np.array([[0.001, 0.0]])
    assert plant.advance(x, v, np.array([[-3.0, 0.0]]), dt).tolist() == [True]
    assert v[0, 0] == 0.0 and x[0, 0] == pytest.approx(0.001 ** 2 / 6.0, rel=1e-12)
