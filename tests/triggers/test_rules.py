"""Trigger rules: semantics of eq. (6) element-wise, the static and continuous rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sumo_formation.triggers import RULES, Trigger


def trigger_mask(w, u, first, trig):
    return trig.mask(w, u, first)

vals = hnp.arrays(np.float64, (6, 2), elements=st.floats(-30, 30))
DYN = Trigger("dynamic", (0.01, 3.0))


def test_first_step_always_triggers():
    for rule in RULES:
        thr = Trigger(rule, (0.5, 3.0)[:len(__import__("sumo_formation.triggers", fromlist=["module"]).module(rule).PARAMS)])
        assert trigger_mask(np.zeros((3, 2)), np.zeros((3, 2)), True, thr).all()


@given(vals, vals)
def test_dynamic_rule_is_eq6_per_axis(w, u):
    mask = trigger_mask(w, u, False, DYN)
    assert np.array_equal(mask, np.abs(w - u) >= 0.01 * np.abs(u) + 3.0)


def test_dynamic_threshold_boundary():
    u = np.array([[10.0, -10.0]])
    edge = 0.01 * 10.0 + 3.0  # 3.1
    just_below = trigger_mask(u + np.array([[edge - 1e-9, -(edge - 1e-9)]]), u, False, DYN)
    at_edge = trigger_mask(u + np.array([[edge + 1e-12, 0.0]]), u, False, DYN)
    assert not just_below.any()
    assert at_edge.tolist() == [[True, False]]  # the axes trigger independently


@given(vals, vals, st.floats(0.1, 10))
def test_static_rule(w, u, thr):
    mask = trigger_mask(w, u, False, Trigger("static", (thr,)))
    assert np.array_equal(mask, np.abs(w - u) >= thr)


@given(vals, vals)
def test_continuous_rule_always(w, u):
    assert trigger_mask(w, u, False, Trigger("continuous")).all()


def test_unknown_rule():
    with pytest.raises(ValueError, match="unknown trigger rule"):
        trigger_mask(np.zeros((1, 2)), np.zeros((1, 2)), False, Trigger("sometimes"))
