"""spacing.py: the compiled per-step spacing rows against their definition, and chunking."""

import math

import numpy as np
import pandas as pd
import pytest

from sumo_formation.sumo.spacing import SPACING_COLUMNS, SpacingRecorder

FOOT = (5.0, 1.8)


def reference_rows(ids, s, d, v, length, width, n):
    """The rows by their definition, one vehicle at a time (plain Python; hypot is the C
    library's, as NumPy's: Python's math.hypot rounds differently in the last bit)."""
    rows = []
    for i in range(n):
        ahead = [(s[j] - s[i], j) for j in range(len(s)) if j != i
                 and abs(d[j] - d[i]) < (width[j] + width[i]) / 2 and s[j] - s[i] >= 0]
        behind = [(s[i] - s[j], j) for j in range(len(s)) if j != i
                  and abs(d[j] - d[i]) < (width[j] + width[i]) / 2 and s[j] - s[i] < 0]
        for kind, cand in (("lead", ahead), ("follow", behind)):
            if not cand:
                continue
            j = min(cand)[1]  # nearest; the first of equals
            front, rear = (j, i) if kind == "lead" else (i, j)
            gap = s[front] - length[front] - s[rear]
            closing = v[rear] - v[front]
            rows.append((ids[i], kind, ids[j], gap, gap / v[rear] if v[rear] > 0.1 else math.nan,
                         gap / closing if closing > 1e-6 else math.nan,
                         np.hypot(s[j] - s[i], d[j] - d[i])))
        for j in range(i + 1, n):
            gx, gy = abs(s[j] - s[i]) - FOOT[0], abs(d[j] - d[i]) - FOOT[1]
            gap = np.hypot(gx, gy) if gx > 0 and gy > 0 else max(gx, gy)
            rows.append((ids[i], "formation", ids[j], gap, math.nan, math.nan,
                         np.hypot(s[j] - s[i], d[j] - d[i])))
    return rows


def random_step(rng, n=4, m=12):  # noqa: D103
    s = rng.uniform(0, 200, m)
    s[n + 1] = s[n]  # two background vehicles side by side in the same lane: a tie
    d = rng.choice([-10.0, -5.0, 0.0, 5.0], m) + rng.uniform(-0.8, 0.8, m)
    d[n + 1] = d[n]
    v = rng.uniform(0, 30, m)
    v[0] = 0.05  # a formation vehicle at (almost) standstill: no headway
    length = rng.choice([5.0, 12.0], m)
    width = rng.choice([1.8, 2.5], m)
    ids = [f"AV{k + 1}" for k in range(n)] + [f"bg{k}" for k in range(m - n)]
    return ids, s, d, v, length, width


def test_rows_match_their_definition():
    rng = np.random.default_rng(7)
    ids0 = [f"AV{k + 1}" for k in range(4)]
    rec = SpacingRecorder(ids0, FOOT)
    expected = []
    for step in range(50):
        ids, s, d, v, length, width = random_step(rng)
        rec.add(100.0 + step / 10, step / 10, ids, s, d, v, length, width)
        expected += [(step / 10, 100.0 + step / 10, *r)
                     for r in reference_rows(ids, s, d, v, length, width, 4)]
    got = rec.frame()
    want = pd.DataFrame(expected, columns=list(SPACING_COLUMNS))
    assert list(got.columns) == list(SPACING_COLUMNS)
    assert len(got) == len(want) > 50 * 6
    pd.testing.assert_frame_equal(got, want, check_exact=True)


def test_small_buffers_and_streaming_give_the_same_table(tmp_path):
    rng = np.random.default_rng(3)
    steps = [random_step(rng) for _ in range(40)]
    one = SpacingRecorder([f"AV{k + 1}" for k in range(4)], FOOT)
    small = SpacingRecorder([f"AV{k + 1}" for k in range(4)], FOOT, buffer_rows=20)
    streamed = SpacingRecorder([f"AV{k + 1}" for k in range(4)], FOOT, stream_to=tmp_path,
                               buffer_rows=20)
    for k, (ids, s, d, v, length, width) in enumerate(steps):
        for rec in (one, small, streamed):
            rec.add(120.0 + k / 10, k / 10, ids, s, d, v, length, width)
    assert len(small._chunks) > 5  # flushed along the way
    pd.testing.assert_frame_equal(small.frame(), one.frame(), check_exact=True)
    streamed.finish(tmp_path / "spacing.csv")
    one.finish(tmp_path / "memory.csv")  # the in-memory writer (fileio.write_csv)
    assert (tmp_path / "spacing.csv").read_bytes() == (tmp_path / "memory.csv").read_bytes()
    assert not (tmp_path / ".spacing.csv.part").exists()


def test_nobody_around_gives_only_the_formation_pairs():
    rec = SpacingRecorder(["A", "B"], FOOT)
    rec.add(1.0, 0.0, ["A", "B"], np.array([0.0, 20.0]), np.array([0.0, 5.0]),
            np.array([10.0, 10.0]), np.array([5.0, 5.0]), np.array([1.8, 1.8]))
    fr = rec.frame()
    assert list(fr.relation) == ["formation"]
    assert fr.gap_m.iloc[0] == pytest.approx(np.hypot(15.0, 3.2))


def test_a_fleet_pairs_vehicles_within_each_formation_only():
    rng = np.random.default_rng(11)
    ids, s, d, v, length, width = random_step(rng, n=6, m=14)
    rec = SpacingRecorder(ids[:6], FOOT, group=3)
    rec.add(0.0, 0.0, ids, s, d, v, length, width)
    pairs = rec.frame().query("relation == 'formation'")
    assert sorted(zip(pairs.vehicle, pairs.other)) == [
        ("AV1", "AV2"), ("AV1", "AV3"), ("AV2", "AV3"), ("AV4", "AV5"), ("AV4", "AV6"),
        ("AV5", "AV6")]
    with pytest.raises(ValueError, match="group"):
        SpacingRecorder(ids[:6], FOOT, group=4)
