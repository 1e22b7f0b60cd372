"""The paper's scenario end to end through the CLI, checked from the files it writes."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from conftest import PAPER
from sumo_formation.fileio import csv_decimals, csv_round
from sumo_formation.cli import main
from sumo_formation.record import min_footprint_gap

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One CLI run per variant, each read back from its output folder."""
    out = {}
    for name, sets in {"consistent": [], "literal": ["controller.preset=literal"],
                       "continuous": ["trigger.rule=continuous"],
                       "static": ["trigger.rule=static"]}.items():
        d = tmp_path_factory.mktemp(name)
        args = ["run", str(PAPER), "--out", str(d), "--quiet"]
        for s in sets:
            args += ["--set", s]
        assert main(args) == 0
        out[name] = {
            "vehicles": pd.read_csv(d / "vehicles.csv"),
            "triggers": pd.read_csv(d / "triggers.csv"),
            "events": pd.read_csv(d / "events.csv"),
            "summary": json.loads((d / "summary.json").read_text()),
        }
    return out


def test_consistent_preset_meets_the_paper(runs):
    r = runs["consistent"]
    veh, tr, summary = r["vehicles"], r["triggers"], r["summary"]
    assert summary["status"] == "finished"
    veh["err"] = np.hypot(veh.err_x_m, veh.err_y_m)
    for t in (20.0, 29.9, 50.0):
        at = veh[np.isclose(veh.time_s, t)]
        assert len(at) == 4
        assert (at.err < 0.05).all(), (t, at.err.tolist())
    # applied input within q* on both axes, at every recorded sample and every step
    assert veh[["a_x_mps2", "a_y_mps2"]].abs().to_numpy().max() <= 4.5
    for per_axis in summary["metrics"]["max_abs_applied_mps2"].values():
        assert max(per_axis.values()) <= 4.5
    # ... while the unsaturated law exceeds it (the paper's Fig. 6)
    assert veh[["w_x_mps2", "w_y_mps2"]].abs().to_numpy().max() > 4.5
    # no overlap of 5.0 m x 1.8 m footprints, recomputed from the CSV
    pos = veh.pivot(index="time_s", columns="vehicle", values=["x_m", "y_m"])
    xy = np.stack([pos["x_m"].to_numpy(), pos["y_m"].to_numpy()], axis=-1)
    gap, _, _ = min_footprint_gap(xy, (5.0, 1.8))
    assert gap > 0
    # the CSV's positions are at 0.1 mm (fileio.CSV_DECIMALS): the gap within two of them
    assert summary["metrics"]["min_footprint_gap_m"]["gap_m"] == pytest.approx(gap, abs=2e-4)
    both = tr[tr.axis == "both"]
    assert (both.rate_10ms_pct >= 92).all() and (both.rate_pct >= 99).all()
    assert (both.samples == 100_000).all()
    assert summary["metrics"]["barrier_violations"]["steps"] == 0


def test_literal_preset_triggers_more_longitudinally(runs):
    r = runs["literal"]
    assert r["summary"]["status"] == "finished"
    tr = r["triggers"].set_index(["vehicle", "axis"]).triggers
    for vid in ("AV1", "AV2", "AV3", "AV4"):
        assert tr[vid, "x"] > tr[vid, "y"]


def test_continuous_rule_triggers_every_sample(runs):
    tr = runs["continuous"]["triggers"]
    assert (tr.triggers == tr.samples).all()
    assert (tr.rate_pct == 0).all()


def test_static_rule_holds_until_the_fixed_threshold(runs):
    r = runs["static"]
    assert r["summary"]["status"] == "finished"
    ev = r["events"]
    assert len(ev) == r["triggers"][r["triggers"].axis == "both"].triggers.sum()
    # between triggers the held command is constant (the law moved less than threshold)
    veh = r["vehicles"]
    for vid, g in veh.groupby("vehicle"):
        e = ev[(ev.vehicle == vid) & (ev.axis == "x")]
        steps = np.round(e.time_s.to_numpy() * 1000).astype(int)
        rec = np.round(g.time_s.to_numpy()[:-1] * 1000).astype(int)
        last = np.searchsorted(steps, rec, side="right") - 1
        # vehicles.csv holds u at its column's decimals, events.csv's value all of them
        held = csv_round(e.value.to_numpy()[last], csv_decimals("u_x_mps2"))
        assert np.array_equal(g.u_x_mps2.to_numpy()[:-1], held)


def test_event_counts_match_the_table(runs):
    for r in runs.values():
        ev, tr = r["events"], r["triggers"]
        per = ev.groupby(["vehicle", "axis"]).size()
        for row in tr[tr.axis != "both"].itertuples():
            assert per.get((row.vehicle, row.axis), 0) == row.triggers
