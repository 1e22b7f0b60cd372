"""SUMO's outputs as the run folder's tables (sumo/tables.py), on a tripinfo.xml written
as SUMO writes it with --tripinfo-output.write-unfinished: no SUMO started."""

from __future__ import annotations

import math

import pandas as pd

from sumo_formation.fileio import csv_text
from sumo_formation.sumo.tables import TRIP_COLUMNS, class_trips, trips_table

TRIPINFO = """<tripinfos>
  <tripinfo id="c0" depart="1.00" departDelay="0.50" arrival="61.00" duration="60.00"
   routeLength="900.00" waitingTime="0.00" timeLoss="4.00" vType="car"/>
  <tripinfo id="c2" depart="3.00" departDelay="0.00" arrival="83.00" duration="80.00"
   routeLength="900.00" waitingTime="0.00" timeLoss="24.00" vType="car"/>
  <tripinfo id="c1" depart="50.00" departDelay="0.00" arrival="-1" duration="70.00"
   routeLength="300.00" waitingTime="30.00" timeLoss="40.00" vType="car"/>
  <tripinfo id="F0.0" depart="10.00" departDelay="0.00" arrival="-1" duration="110.00"
   routeLength="1500.00" waitingTime="0.00" timeLoss="10.00" vType="formation"/>
</tripinfos>
"""


def test_unfinished_trips_are_kept_apart(tmp_path):
    """A trip still driving at the end is marked, has no arrival, and stays out of its
    class's mean travel time and time loss (36 trips still driving once gave a mean of
    88 s beside 151 s of finished ones); it is counted as unfinished."""
    path = tmp_path / "tripinfo.xml"
    path.write_text(TRIPINFO)
    trips = trips_table(path, {"F0.0": "F0"})
    assert list(trips.columns) == list(TRIP_COLUMNS)
    assert trips.finished.tolist() == [True, True, False, False]
    assert trips.arrival_s.isna().tolist() == [False, False, True, True]
    back = pd.read_csv(pd.io.common.StringIO(csv_text(trips)))
    assert back.finished.tolist() == [True, True, False, False]
    c = class_trips(trips)
    assert c["car"] == {**c["car"], "vehicles": 3, "finished": 2, "unfinished": 1,
                        "mean_travel_time_s": 70.0, "mean_time_loss_s": 14.0}
    assert c["formation"]["finished"] == 0 and c["formation"]["unfinished"] == 1
    assert c["formation"]["mean_travel_time_s"] is None
    # no emission device: no emissions, not zero emissions
    assert c["car"]["co2_g_per_km"] is None and math.isnan(trips.co2_g.iloc[0])


def test_the_terminal_says_what_the_means_are_of():
    from sumo_formation.cli.run import _background_loss, _trips

    line = _trips({"vehicles": 473, "finished": 259, "unfinished": 214,
                   "mean_travel_time_s": 151.3, "mean_time_loss_s": 20.0})
    assert line == ("473 trips, 259 finished (mean travel time 151.3 s, time loss 20.0 s), "
                    "214 still driving at the end")
    assert _trips({"vehicles": 36, "finished": 0, "unfinished": 36,
                   "mean_travel_time_s": None, "mean_time_loss_s": None}) == \
        "36 trips, none finished, 36 still driving at the end"
    assert _background_loss({"finished": 5, "unfinished": 0, "mean_time_loss_s": 2.0}) == \
        "5 finished, mean time loss 2.0 s"


def test_the_terminal_names_a_phase_that_never_completed():
    from sumo_formation.cli.run import _unfinished_phases

    sup = {"switch": [{"phase_start_s": 0.0, "band_m": 0.5, "completed_after_s": 8.2},
                      {"phase_start_s": 30.0, "band_m": 0.5, "completed_after_s": None}]}
    assert _unfinished_phases(sup) == [
        "formation phase 2 (from 30 s) never completed: a vehicle was still more than 0.5 m "
        "from its slot at the end (see supervisor.csv for the lane changes the supervisor "
        "held)"]
    assert _unfinished_phases(None) == [] and _unfinished_phases({"switch": []}) == []
