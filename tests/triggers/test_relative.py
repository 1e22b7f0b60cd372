"""The ``relative`` rule, added as a new rule is: one file (sumo_formation/triggers/
relative.py) and this test. Both backends run it, bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sumo_formation import load
from sumo_formation.simulation import Simulation
from sumo_formation.triggers import RULES, Trigger

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper-standalone.toml"


def test_relative_rule_is_registered_and_element_wise():
    assert "relative" in RULES
    w = np.array([[1.0, -2.0], [0.5, 0.0]])
    u = np.array([[1.0, -1.0], [0.0, 0.0]])
    mask = Trigger("relative", (0.5,)).mask(w, u, first=False)
    assert mask.tolist() == [[False, True], [True, True]]  # |w - u| >= 0.5 |u|


def test_relative_rule_runs_bit_equal_on_both_backends():
    sc = load(PAPER, ["trigger.rule=relative", "trigger.rho=0.2", "simulation.duration_s=3.0"])
    fast = Simulation(sc, backend="numba").run()
    ref = Simulation(sc, backend="numpy").run()
    assert fast.status == ref.status == "finished"
    for name in ("x", "v", "err", "w", "u", "a"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(fast.trigger_counts, ref.trigger_counts)
    # a rule of its own: it triggers more than the paper's (no absolute threshold phi)
    dyn = Simulation(load(PAPER, ["simulation.duration_s=3.0"]), backend="numba").run()
    assert fast.trigger_counts.sum() > dyn.trigger_counts.sum()
