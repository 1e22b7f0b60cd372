"""Numbers in CSV (fileio.CSV_DECIMALS, csv_round, to_csv): each float column rounded to
the decimals of its name's unit suffix and written as the shortest repr of the rounded
value, no -0.0, NaN an empty field, ints as they are; a real run's files hold no value
with more decimals than its column keeps."""

from __future__ import annotations

import csv
import io

import numpy as np
import pandas as pd
import pytest

from sumo_formation import fileio
from sumo_formation.fileio import CSV_DECIMALS, csv_decimals, csv_round, csv_text


@pytest.mark.parametrize("name, decimals", [
    ("x_m", 4), ("gap_m", 4), ("station_m", 4), ("vx_mps", 6), ("a_y_mps2", 6),
    ("jerk_mps3", 6), ("time_s", 6), ("bg_time_loss_per_veh_s", 6), ("heading_deg", 4),
    ("rate_pct", 4), ("co2_g", 4), ("value", None), ("flow_vph", None),
    ("density_vehpkm", None), ("traffic.demand_vph", None), ("seed", None), ("vehicle", None),
])
def test_decimals_by_unit_suffix(name, decimals):
    assert csv_decimals(name) == decimals


def test_table_is_the_documented_one():
    assert CSV_DECIMALS == {"_m": 4, "_mps": 6, "_mps2": 6, "_mps3": 6, "_s": 6,
                            "_deg": 4, "_pct": 4, "_g": 4}


def _rows(frame: pd.DataFrame) -> list[list[str]]:
    return list(csv.reader(io.StringIO(csv_text(frame))))


def test_rounded_to_the_column_and_written_shortest():
    frame = pd.DataFrame({
        "time_s": [98.60000000000001, 0.30000000000000004, 5.0, 1.2345675e-3],
        "x_m": [0.30000000000000004, 1.23456, 12.34564999, -7.00004],
        "vx_mps": [1.0 / 3, -2.0 / 3, 29.999999999, 1e-7],
        "value": [0.30000000000000004, 1.0 / 3, 5.0, 1e-300],
    })
    rows = _rows(frame)
    assert rows[0] == ["time_s", "x_m", "vx_mps", "value"]
    assert rows[1] == ["98.6", "0.3", "0.333333", "0.30000000000000004"]
    assert rows[2] == ["0.3", "1.2346", "-0.666667", "0.3333333333333333"]
    assert rows[3] == ["5.0", "12.3456", "30.0", "5.0"]
    assert rows[4] == ["0.001235", "-7.0", "0.0", "1e-300"]


def test_no_negative_zero():
    frame = pd.DataFrame({"x_m": [-0.0, -0.00004, -1e-12, 0.0],
                          "value": [-0.0, 0.0, -1e-12, -0.0],
                          "a_x_mps2": [-4e-7, -0.0, 4e-7, -5e-6]})
    text = csv_text(frame)
    assert "-0.0" not in text
    assert _rows(frame)[1:] == [["0.0", "0.0", "0.0"], ["0.0", "0.0", "0.0"],
                                ["0.0", "-1e-12", "0.0"], ["0.0", "0.0", "-5e-06"]]


def test_nan_is_an_empty_field_and_infinities_stay():
    frame = pd.DataFrame({"ttc_s": [np.nan, np.inf, -np.inf], "value": [np.nan, 1.5, np.nan]})
    assert _rows(frame)[1:] == [["", ""], ["inf", "1.5"], ["-inf", ""]]


def test_ints_bools_and_strings_untouched():
    frame = pd.DataFrame({"count_s": np.array([12345678901234567, -3], dtype=np.int64),
                          "ended": [True, False], "reason": ["gap 0.30000000000000004 m", "x,y"],
                          "x_m": [1.00001, 2.0]})
    assert _rows(frame)[1:] == [["12345678901234567", "True", "gap 0.30000000000000004 m", "1.0"],
                                ["-3", "False", "x,y", "2.0"]]
    before = frame.copy()
    csv_text(frame)
    pd.testing.assert_frame_equal(frame, before)  # the caller's frame is not rounded


def test_rounding_is_within_half_a_unit_and_idempotent():
    rng = np.random.default_rng(7)
    x = rng.normal(size=20_000) * 10.0 ** rng.integers(-6, 7, size=20_000)
    for k in (4, 6):
        r = csv_round(x, k)
        assert np.all(np.abs(r - x) <= 0.5 * 10.0 ** -k * (1 + 1e-9) + 1e-12 * np.abs(x))
        assert np.array_equal(csv_round(r, k), r)
        # the shortest repr of a rounded value has at most k decimals
        assert max(len(repr(v).split(".")[1]) for v in r.tolist() if "e" not in repr(v)) <= k


def test_huge_values_kept():
    x = np.array([1e16, -3.0e20, 2.0 ** 52 + 0.5])
    assert np.array_equal(csv_round(x, 6), np.array([1e16, -3.0e20, 2.0 ** 52 + 0.5]))


def test_write_csv_writes_csv_text(tmp_path):
    frame = pd.DataFrame({"time_s": [0.1 + 0.2], "vehicle": ["AV1"], "x_m": [-0.0]})
    fileio.write_csv(tmp_path / "t.csv", frame)
    assert (tmp_path / "t.csv").read_text(encoding="utf-8") == csv_text(frame)
    assert csv_text(frame) == "time_s,vehicle,x_m\n0.3,AV1,0.0\n"


def _check_file(path):
    """Every numeric field of ``path`` has no more decimals than its column keeps and is
    not a negative zero; the number of such fields checked."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader)
        dec = [csv_decimals(c) for c in header]
        checked = 0
        for row in reader:
            for field, d in zip(row, dec):
                try:
                    v = float(field)
                except ValueError:
                    continue
                assert not (v == 0.0 and field.startswith("-")), (path.name, field)
                if d is not None and "." in field and "e" not in field:
                    assert len(field.split(".")[1]) <= d, (path.name, field)
                checked += 1
    return checked


def test_a_real_runs_files_keep_their_decimals(paper_run, tmp_path):
    paper_run.write(tmp_path)
    assert _check_file(tmp_path / "vehicles.csv") > 100_000
    assert _check_file(tmp_path / "events.csv") > 1_000
    assert _check_file(tmp_path / "triggers.csv") > 10
    text = (tmp_path / "vehicles.csv").read_text()
    assert ",-0.0," not in text and ",-0.0\n" not in text
    # at the column's decimals, vehicles.csv holds the recorded samples
    back = pd.read_csv(tmp_path / "vehicles.csv")
    mem = paper_run.to_frame()
    for col in ("time_s", "x_m", "vy_mps", "err_x_m", "u_y_mps2"):
        k = csv_decimals(col)
        assert np.allclose(back[col], mem[col], rtol=0, atol=0.5 * 10.0 ** -k + 1e-9)


def test_text_a_spreadsheet_would_run_is_guarded():
    """CSV injection: a vehicle id from a user's route file or a study value that starts
    with =, +, -, @, a tab or a CR reached trips.csv and cases.csv verbatim, where a
    spreadsheet runs it. Such text cells get a leading ' (OWASP's guard); numbers,
    negative ones included, are untouched."""
    import pandas as pd

    from sumo_formation.fileio import FORMULA_STARTS, csv_text

    cells = ["=cmd|' /C calc'!A0", "+1+1", "-2+3", "@SUM(A1)", "\tx", "bg_0.1", None]
    frame = pd.DataFrame({"vehicle": cells, "gap_m": [-1.5] * len(cells),
                          "n": range(len(cells))})
    text = csv_text(frame)
    back = pd.read_csv(pd.io.common.StringIO(text), keep_default_na=False)
    got = back.vehicle.tolist()
    assert got[:5] == ["'" + c for c in cells[:5]] and got[5:] == ["bg_0.1", ""]
    assert csv_text(pd.DataFrame({"v": ["\rx"]})) == "v\n'\rx\n"
    assert (back.gap_m == -1.5).all() and back.n.tolist() == list(range(len(cells)))
    assert all(not line.startswith(FORMULA_STARTS) for line in text.splitlines())
    # a table with nothing to guard is written as it is
    safe = pd.DataFrame({"vehicle": ["AV1", "bg_2"], "x_m": [1.0, 2.0]})
    assert csv_text(safe) == "vehicle,x_m\nAV1,1.0\nbg_2,2.0\n"
