"""Figures, trigger table and animation: what is drawn equals the CSV it came from."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("matplotlib")  # a guard only: matplotlib is a dependency

from PIL import Image  # noqa: E402  (pillow comes with matplotlib)

from sumo_formation import plots  # noqa: E402
from conftest import cli_run  # noqa: E402
from sumo_formation.record import min_footprint_gap  # noqa: E402

PAPER = Path(__file__).resolve().parent.parent / "scenarios" / "paper-standalone.toml"
DURATION = 3.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return cli_run(tmp_path_factory, "plots", PAPER, f"simulation.duration_s={DURATION}")


@pytest.fixture(scope="module")
def data(run_dir) -> plots.RunData:
    return plots.RunData.read(run_dir)


@pytest.fixture(scope="module")
def csv(run_dir):
    """The files as a test reads them, independently of plots.RunData."""
    return (pd.read_csv(run_dir / "vehicles.csv"), pd.read_csv(run_dir / "triggers.csv"),
            pd.read_csv(run_dir / "events.csv"),
            json.loads((run_dir / "summary.json").read_text()))


IDS = ["AV1", "AV2", "AV3", "AV4"]


def by_label(fig):
    """label -> (axes index, x, y); data labels are unique within a figure."""
    out = {}
    for i, label, x, y in plots.plotted_lines(fig):
        if label in ("+q*", "-q*", "ssm_ttc_s"):
            continue  # guides: one (pair) per panel
        assert label not in out, label
        out[label] = (i, x, y)
    return out


def check_columns(fig, veh, columns_by_axes):
    """Every vehicle's column is plotted on its panel, with the CSV's exact values."""
    lines = by_label(fig)
    for ax_index, columns in columns_by_axes.items():
        for vid in IDS:
            g = veh[veh.vehicle == vid]
            for col in columns:
                i, x, y = lines.pop(f"{vid} {col}")
                assert i == ax_index, (vid, col)
                np.testing.assert_array_equal(x, g.time_s.to_numpy())
                np.testing.assert_array_equal(y, g[col].to_numpy())
    return lines  # what is left over


def test_tracking_plots_positions_references_and_errors(data, csv):
    veh = csv[0]
    fig = plots.tracking_figure(data.vehicles, data.summary)
    left = check_columns(fig, veh, {0: ("x_m", "ref_x_m"), 1: ("y_m", "ref_y_m"),
                                    2: ("err_x_m",), 3: ("err_y_m",)})
    assert left == {}
    assert "Fig. 4" in fig.get_suptitle()
    # the 20, 22 and 30 s phase marks of the full scenario do not stretch a 3 s run
    assert all(ax.get_xlim()[1] < DURATION + 0.5 for ax in fig.axes)


def test_velocities_plot_the_csv_and_the_leader(data, csv):
    veh = csv[0]
    fig = plots.velocities_figure(data.vehicles, data.summary)
    left = check_columns(fig, veh, {0: ("vx_mps",), 1: ("vy_mps",)})
    assert sorted(left) == ["leader vx_mps", "leader vy_mps"]
    _, t, vx = left["leader vx_mps"]
    np.testing.assert_allclose(vx, 10.0 + 0.1 * t, rtol=0, atol=1e-12)  # d/dt (0.05 t^2 + 10 t + 35)
    assert np.all(left["leader vy_mps"][2] == 0.0)
    # the leader's polynomial segments: -2 t^2 + 92 t - 785 from 20 s, -0.05 t^2 + 6.2 t + 158.8 from 22 s
    v = plots.leader_velocity(data.summary, np.array([19.9, 21.0, 30.0]))
    np.testing.assert_allclose(v[:, 0], [11.99, 8.0, 3.2], atol=1e-12)


def test_inputs_plot_law_and_applied_input_with_q_star_lines(data, csv):
    veh, _, _, summary = csv
    q = summary["scenario"]["plant"]["saturation_mps2"]
    assert q == 4.5 and data.q_star == q
    fig = plots.inputs_figure(data.vehicles, data.q_star, data.summary)
    assert len(fig.axes) == 8
    lines = by_label(fig)
    for r, vid in enumerate(IDS):
        g = veh[veh.vehicle == vid]
        for c, ax in enumerate("xy"):
            for col in (f"w_{ax}_mps2", f"a_{ax}_mps2"):
                i, x, y = lines.pop(f"{vid} {col}")
                assert i == 2 * r + c
                np.testing.assert_array_equal(x, g.time_s.to_numpy())
                np.testing.assert_array_equal(y, g[col].to_numpy())
    assert lines == {}
    for i, ax in enumerate(fig.axes):
        guides = {ln.get_label(): ln.get_ydata() for ln in ax.lines if "q*" in ln.get_label()}
        assert sorted(guides) == ["+q*", "-q*"], i
        assert np.all(np.asarray(guides["+q*"]) == q) and np.all(np.asarray(guides["-q*"]) == -q)
    # the applied input never leaves the bounds the lines show
    assert veh[["a_x_mps2", "a_y_mps2"]].abs().to_numpy().max() <= q + 1e-12


def test_trigger_intervals_come_from_events_and_match_triggers_csv(data, csv):
    _, tr, ev, _ = csv
    tr = tr.set_index(["vehicle", "axis"])
    fig = plots.trigger_intervals_figure(data.events, data.ids, data.summary)
    assert len(fig.axes) == 8
    lines = by_label(fig)
    for r, vid in enumerate(IDS):
        for c, ax in enumerate("xy"):
            i, x, y = lines.pop(f"{vid} interval_{ax}_s")
            assert i == 2 * r + c
            t = np.sort(ev.time_s[(ev.vehicle == vid) & (ev.axis == ax)].to_numpy())
            np.testing.assert_array_equal(x, t[1:])
            np.testing.assert_array_equal(y, np.diff(t))
            assert x.size + 1 == tr.triggers[vid, ax]
            assert y.min() == pytest.approx(tr.min_interval_s[vid, ax], abs=1e-9)
            # triggers.csv holds mean_interval_s at 6 decimals (fileio.CSV_DECIMALS)
            assert y.mean() == pytest.approx(tr.mean_interval_s[vid, ax], abs=0.5e-6 + 1e-8)
    assert lines == {}


def test_distances_are_pairwise_and_the_gap_is_the_metric(data, csv):
    veh, _, _, summary = csv
    fp = tuple(summary["scenario"]["metrics"]["footprint_m"])
    assert data.footprint == fp == (5.0, 1.8)
    fig = plots.distances_figure(data.vehicles, data.footprint, 0.0, data.summary)
    lines = by_label(fig)
    safe = lines.pop("safe_distance_m")
    assert np.all(np.asarray(safe[2]) == 0.0)
    X = np.stack([veh[veh.vehicle == v][["x_m", "y_m"]].to_numpy() for v in IDS], axis=1)
    t = veh[veh.vehicle == "AV1"].time_s.to_numpy()
    lowest = math.inf
    for a in range(4):
        for b in range(a + 1, 4):
            pair = f"{IDS[a]}-{IDS[b]}"
            i, x, y = lines.pop(f"{pair} centre_distance_m")
            assert i == 0
            np.testing.assert_array_equal(x, t)
            np.testing.assert_allclose(y, np.hypot(*(X[:, a] - X[:, b]).T), rtol=0, atol=1e-12)
            i, x, gap = lines.pop(f"{pair} footprint_gap_m")
            assert i == 1
            # the gap at a sample is record.min_footprint_gap's over that one sample
            for k in (0, len(t) // 2, len(t) - 1):
                assert gap[k] == pytest.approx(min_footprint_gap(X[k:k + 1, [a, b]], fp)[0],
                                               abs=1e-12)
            lowest = min(lowest, gap.min())
    assert lines == {}
    m = summary["metrics"]["min_footprint_gap_m"]
    # the plot's gap is of vehicles.csv's positions, at 4 decimals (fileio.CSV_DECIMALS)
    assert lowest == pytest.approx(m["gap_m"], abs=1.5e-4)
    assert lowest == pytest.approx(min_footprint_gap(X, fp)[0], abs=1e-12)


def test_safe_distance_parameter_moves_the_line(data):
    fig = plots.distances_figure(data.vehicles, data.footprint, safe_distance_m=2.0)
    safe = [ln for ln in fig.axes[1].lines if ln.get_label() == "safe_distance_m"]
    assert len(safe) == 1 and np.all(np.asarray(safe[0].get_ydata()) == 2.0)


def test_snapshots_draw_the_vehicles_and_slots_where_the_csv_has_them(data, csv):
    veh = csv[0]
    times = (0.0, 1.5, DURATION)
    fig = plots.snapshots_figure(data.vehicles, data.footprint, times=times)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == 3
    for ax, t in zip(shown, times):
        now = veh[np.isclose(veh.time_s, t)].set_index("vehicle").loc[IDS]
        pcs = {pc.get_gid(): pc for pc in ax.collections if pc.get_gid()}
        for gid, cols in (("vehicles", ("x_m", "y_m")), ("references", ("ref_x_m", "ref_y_m"))):
            verts = np.array([p.vertices[:4] for p in pcs[gid].get_paths()])  # (4 AVs, 4, 2)
            np.testing.assert_allclose(verts.mean(axis=1), now[list(cols)].to_numpy(), atol=1e-9)
            np.testing.assert_allclose(np.ptp(verts, axis=1), [data.footprint] * 4, atol=1e-9)
        assert len(pcs["background"].get_paths()) == 0
        assert ax.get_title(loc="left") == f"t = {t:g} s"


def test_trigger_table_counts_equal_triggers_csv(run_dir, csv):
    tr = csv[1].set_index(["vehicle", "axis"])
    table = plots.trigger_table(run_dir)
    assert tuple(table.columns) == plots.TABLE_COLUMNS
    assert list(table["No."]) == IDS
    steps = round(DURATION / 0.001)
    for row in table.itertuples(index=False):
        vid = row[0]
        assert row[1] == tr.samples[vid, "x"] == steps and row[2] == tr.samples[vid, "y"] == steps
        assert row[3] == tr.triggers[vid, "x"] and row[4] == tr.triggers[vid, "y"]
        assert row[5] == tr.rate_10ms_pct[vid, "both"] and row[6] == tr.rate_pct[vid, "both"]
        assert math.isnan(row[7]) and math.isnan(row[8])
    # a comparison run fills Rate*: the same run gives the same rates
    comp = plots.trigger_table(run_dir, comparison_dir=run_dir)
    assert list(comp["Rate*"]) == list(comp["Rate"])
    assert list(comp["Rate* (control steps)"]) == list(comp["Rate (control steps)"])


def test_trigger_table_files(run_dir, tmp_path):
    table = plots.trigger_table(run_dir)
    md, csv_path = plots.write_trigger_table(table, tmp_path)
    lines = md.read_text().splitlines()
    assert lines[0] == ("| No. | Continuous-time Longitudinal | Continuous-time Lateral | "
                        "Event-triggered Longitudinal | Event-triggered Lateral | Rate | "
                        "Rate (control steps) | Rate* | Rate* (control steps) |")
    assert lines[1].count("---") == len(plots.TABLE_COLUMNS) and len(lines) == 2 + 4
    first = [c.strip() for c in lines[2].strip("|").split("|")]
    assert first[0] == "AV1" and first[5].endswith(" %") and first[7] == ""
    back = pd.read_csv(csv_path)
    pd.testing.assert_frame_equal(back, table, check_dtype=False)


def test_plot_run_writes_every_file(run_dir):
    paths = plots.plot_run(run_dir)
    out = run_dir / "figures"  # the default folder
    names = sorted(p.name for p in paths)
    assert names == sorted([f"{n}.png" for n in plots.FIGURES]
                           + ["trigger_table.md", "trigger_table.csv"])
    assert all(p.parent == out for p in paths)
    assert sorted(p.name for p in out.iterdir()) == names  # no temporary files left
    for p in paths:
        if p.suffix == ".png":
            with Image.open(p) as im:
                assert im.format == "PNG" and im.width >= 800


def test_not_a_run_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        plots.plot_run(tmp_path)


def test_animation_frame_count(run_dir, tmp_path):
    gif = tmp_path / "f.gif"
    n = plots.animate(run_dir, gif, fps=10, every_s=0.1)
    assert n == math.floor(DURATION / 0.1) + 1 == 31
    assert n == len(plots.frame_times(DURATION, 0.1))
    with Image.open(gif) as im:
        assert im.n_frames == n
        assert im.info["duration"] == 100


def test_animation_with_background_vehicles(run_dir, data, tmp_path):
    # grey vehicles one lane to the right of AV1, sampled every 0.5 s
    veh = data.vehicles[data.vehicles.vehicle == "AV1"]
    sel = veh[np.isclose(veh.time_s % 0.5, 0) | np.isclose(veh.time_s % 0.5, 0.5)]
    bg = pd.DataFrame({"time_s": sel.time_s, "vehicle": "bg0", "x_m": sel.x_m, "y_m": -10.0})
    grey = {}
    for name, background in (("with", bg), ("without", None)):
        gif = tmp_path / f"{name}.gif"
        assert plots.animate(run_dir, gif, fps=5, every_s=0.5, background=background) == 7
        with Image.open(gif) as im:
            assert im.n_frames == 7
            im.seek(0)
            rgb = np.asarray(im.convert("RGB")).reshape(-1, 3).astype(int)
        grey[name] = int((np.abs(rgb - 191).max(axis=1) <= 8).sum())  # facecolor 0.75
    # a 5 m x 1.8 m box at 80 dpi on the 8 in wide view is a few hundred pixels
    assert grey["with"] - grey["without"] > 200


def test_animation_refuses_steps_finer_than_the_record(run_dir, tmp_path):
    with pytest.raises(ValueError, match="finer than the recorded"):
        plots.animate(run_dir, tmp_path / "x.gif", every_s=0.001)


def test_from_result_matches_the_files(run_dir, data):
    from sumo_formation import load
    from sumo_formation.simulation import Simulation

    res = Simulation(load(PAPER, [f"simulation.duration_s={DURATION}"])).run()
    mem = plots.RunData.from_result(res)
    pd.testing.assert_frame_equal(plots.trigger_table(mem), plots.trigger_table(data))
    assert mem.q_star == data.q_star and mem.footprint == data.footprint and mem.ids == data.ids


def test_import_is_cheap_and_pyplot_never_loads(run_dir, tmp_path):
    code = (
        "import sys\n"
        "import sumo_formation.plots as p\n"
        "assert 'matplotlib' not in sys.modules\n"
        f"paths = p.plot_run({str(run_dir)!r}, {str(tmp_path / 'out')!r}, vehicles=['AV1', 'AV3'])\n"
        "assert 'matplotlib' in sys.modules and 'matplotlib.pyplot' not in sys.modules\n"
        "print(len(paths))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) == len(plots.FIGURES) + 2
    assert len(list((tmp_path / "out").iterdir())) == len(plots.FIGURES) + 2


# -- SUMO runs ------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
SUMO_DURATION = 10.0


@pytest.fixture(scope="module")
def sumo_dir(tmp_path_factory) -> Path:
    """A short SUMO run of the main job: 30 s warm-up, 10 s of formation."""
    return cli_run(tmp_path_factory, "plots-sumo", ROOT / "scenarios" / "paper.toml",
                   "sumo.warmup_s=30.0", f"simulation.duration_s={SUMO_DURATION}")


@pytest.fixture(scope="module")
def sumo_data(sumo_dir) -> plots.RunData:
    return plots.RunData.read(sumo_dir)


@pytest.fixture(scope="module")
def sumo_fcd(sumo_dir, sumo_data) -> pd.DataFrame:
    return plots.fcd_road(sumo_dir, sumo_data.summary, sumo_data.ids)


@pytest.fixture(scope="module")
def sumo_figs(sumo_data, sumo_fcd):
    return plots.sumo_figures(sumo_data, fcd=sumo_fcd)


@pytest.mark.sumo
def test_plot_run_of_a_sumo_run_adds_the_sumo_figures(sumo_dir, tmp_path):
    paths = plots.plot_run(sumo_dir, tmp_path)
    names = sorted(p.name for p in paths)
    assert (sumo_dir / "supervisor.csv").is_file()  # on by default in paper.toml
    assert names == sorted([f"{n}.png" for n in plots.FIGURES + plots.SUMO_FIGURES]
                           + ["trigger_table.md", "trigger_table.csv"])
    assert sorted(p.name for p in tmp_path.iterdir()) == names
    for p in paths:
        if p.suffix == ".png":
            with Image.open(p) as im:
                assert im.format == "PNG" and im.width >= 800
            assert p.stat().st_size < 200_000, p.name


@pytest.mark.sumo
def test_flow_figure_plots_the_station_sums_of_flow_csv(sumo_dir, sumo_figs):
    flow = pd.read_csv(sumo_dir / "flow.csv")
    summary = json.loads((sumo_dir / "summary.json").read_text())
    period = summary["scenario"]["detectors"]["period_s"]
    full = flow[np.isclose(flow.end_s - flow.begin_s, period)]
    assert len(full) < len(flow)  # SUMO's last, partial interval is left out
    fig = sumo_figs["flow"]
    lines = by_label(fig)
    stations = sorted(flow.station.unique())
    assert len(stations) == 4
    for st in stations:
        g = full[full.station == st]
        begins = np.sort(g.begin_s.unique())
        mid = [(b + g.end_s[g.begin_s == b].iloc[0]) / 2 for b in begins]
        total = [g.flow_vph[g.begin_s == b].sum() for b in begins]
        speed = []
        for b in begins:
            h = g[(g.begin_s == b) & g.speed_mps.notna()]
            w = h.flow_vph.sum()
            speed.append((h.flow_vph * h.speed_mps).sum() / w if w > 0 else np.nan)
        i, x, y = lines.pop(f"station {st} flow_vph")
        assert i == 0
        np.testing.assert_allclose(x, mid, rtol=0, atol=1e-9)
        np.testing.assert_allclose(y, total, rtol=0, atol=1e-9)
        i, x, y = lines.pop(f"station {st} speed_mps")
        assert i == 1
        np.testing.assert_allclose(x, mid, rtol=0, atol=1e-9)
        np.testing.assert_allclose(y, speed, rtol=0, atol=1e-9, equal_nan=True)
    assert lines == {}
    # the formation's start is marked
    assert any(np.allclose(ln.get_xdata(), 0.0) for ln in fig.axes[0].lines
               if ln.get_label().startswith("_"))


@pytest.mark.sumo
def test_spacetime_formation_is_where_vehicles_csv_has_it(sumo_dir, sumo_fcd, sumo_figs):
    veh = pd.read_csv(sumo_dir / "vehicles.csv")
    veh["time_s"] = veh.time_s.round(6)
    lines = by_label(sumo_figs["spacetime"])
    n_steps = round(SUMO_DURATION / 0.1) + 1
    for vid in IDS:
        i, t, s = lines.pop(f"{vid} x_m")
        assert i == 0 and t.size == n_steps
        g = veh[veh.vehicle == vid].set_index("time_s").loc[np.round(t, 6)]
        assert np.abs(s - g.x_m.to_numpy()).max() < 0.01  # at every SUMO step
        # the lane panels hold the same points, each in exactly one lane
        per_lane = [lines.pop(f"{vid} x_m lane {k}") for k in range(4)]
        assert [p[0] for p in per_lane] == [4, 3, 2, 1]  # panels: lanes 3, 2, 1, 0
        ys = np.stack([p[2] for p in per_lane])
        assert np.all(np.isfinite(ys).sum(axis=0) == 1)
        np.testing.assert_array_equal(np.nanmax(ys, axis=0), s)
        for p in per_lane:
            np.testing.assert_array_equal(p[1], t)
    assert lines == {}  # no collision in this run
    # the background: a segment between consecutive fcd samples of each other vehicle
    from matplotlib.collections import LineCollection

    from sumo_formation.sumo.detectors import read_fcd

    raw = read_fcd(sumo_dir / "sumo" / "fcd.xml")
    t0 = json.loads((sumo_dir / "summary.json").read_text())["sumo"]["sumo_start_s"]
    bg = raw[~raw.id.isin(IDS) & (raw.time_s - t0 >= -10.0 - 1e-9)]
    expected = int(sum(len(g) - 1 for _, g in bg.groupby("id")))
    top = sumo_figs["spacetime"].axes[0]
    (lc,) = [c for c in top.collections if isinstance(c, LineCollection)]
    assert len(lc.get_segments()) == expected > 0
    assert sumo_fcd.formation.sum() == 4 * n_steps


@pytest.mark.sumo
def test_fcd_road_is_the_paper_frame(sumo_dir, sumo_fcd):
    veh = pd.read_csv(sumo_dir / "vehicles.csv")
    veh["time_s"] = veh.time_s.round(6)
    form = sumo_fcd[sumo_fcd.formation].rename(columns={"x_m": "s", "y_m": "d"})
    m = form.merge(veh, on=["time_s", "vehicle"], validate="one_to_one")
    assert len(m) == 4 * (round(SUMO_DURATION / 0.1) + 1)
    assert np.hypot(m.s - m.x_m, m.d - m.y_m).max() < 0.01
    assert set(m.lane) <= {0, 1, 2, 3}
    bg = sumo_fcd[~sumo_fcd.formation]
    assert set(bg.type) <= {"bg_car", "bg_truck"}
    assert set(zip(bg.type, bg.length_m, bg.width_m)) <= {("bg_car", 4.5, 1.8),
                                                         ("bg_truck", 12.0, 2.55)}
    assert bg.time_s.min() == pytest.approx(-30.0)


@pytest.mark.sumo
def test_ttc_figure_data_equal_the_csv(sumo_dir, sumo_figs):
    conf = pd.read_csv(sumo_dir / "conflicts.csv")
    sp = pd.read_csv(sumo_dir / "spacing.csv")
    thr = json.loads((sumo_dir / "summary.json").read_text())["scenario"]["sumo"]["ssm_ttc_s"]
    fig = sumo_figs["ttc"]
    lines = by_label(fig)
    ff = sp[sp.relation.isin(["lead", "follow"]) & sp.ttc_s.notna()]
    expected = {
        "SSM vs formation min_ttc_s": conf.min_ttc_s[conf.foe.isin(IDS)].dropna(),
        "SSM vs background min_ttc_s": conf.min_ttc_s[~conf.foe.isin(IDS)].dropna(),
        "footprint vs formation ttc_s": ff.ttc_s[ff.other.isin(IDS)],
        "footprint vs background ttc_s": ff.ttc_s[~ff.other.isin(IDS)],
    }
    assert len(expected["SSM vs formation min_ttc_s"]) > 0
    assert len(expected["footprint vs background ttc_s"]) > 0
    for key, v in expected.items():
        i, x, y = lines.pop(key)
        assert i == 0
        np.testing.assert_array_equal(x, np.sort(v.to_numpy()))
        np.testing.assert_allclose(y, np.arange(1, len(v) + 1) / len(v), rtol=0, atol=1e-15)
    assert lines == {}
    for ax in fig.axes[:3]:
        (t,) = [ln for ln in ax.lines if ln.get_label() == "ssm_ttc_s"]
        assert np.all(np.asarray(t.get_xdata()) == thr)
    # the histogram of the footprint TTC: counts per 0.25 s bin from 0 to 4 x threshold
    hist = {c.get_label(): c for c in fig.axes[1].containers}
    bins = np.arange(0.0, 4 * thr + 0.125, 0.25)
    for key in ("footprint vs formation ttc_s", "footprint vs background ttc_s"):
        counts, _ = np.histogram(expected[key], bins=bins)
        heights = [p.get_height() for p in hist[key].patches]
        np.testing.assert_array_equal(heights, counts)
        assert sum(heights) == ((expected[key] >= 0) & (expected[key] <= 4 * thr)).sum()
    # every SSM conflict is a bar at its min TTC, lowest on top
    (bars,) = fig.axes[2].containers
    widths = [p.get_width() for p in bars.patches]
    np.testing.assert_array_equal(widths, np.sort(conf.min_ttc_s.dropna().to_numpy()))


@pytest.mark.sumo
def test_supervisor_figure_plots_leader_csv(sumo_dir, sumo_figs):
    lead = pd.read_csv(sumo_dir / "leader.csv")
    lines = by_label(sumo_figs["supervisor"])
    for col, ax in (("nominal_vx_mps", 0), ("governed_vx_mps", 0), ("lag_m", 1)):
        i, x, y = lines.pop(f"leader {col}")
        assert i == ax
        np.testing.assert_array_equal(x, lead.time_s.to_numpy())
        np.testing.assert_array_equal(y, lead[col].to_numpy())
    assert lines == {}


@pytest.mark.sumo
def test_sumo_snapshots_draw_the_traffic_at_the_front_bumpers(sumo_dir, sumo_data, sumo_fcd):
    assert sumo_data.anchor == "front" and plots.RunData.read(sumo_dir).is_sumo
    veh = pd.read_csv(sumo_dir / "vehicles.csv")
    bg = sumo_fcd[~sumo_fcd.formation]
    times = (0.0, 5.0, SUMO_DURATION)
    fig = plots.snapshots_figure(sumo_data.vehicles, sumo_data.footprint, times=times,
                                 anchor="front", background=bg)
    for ax, t in zip([a for a in fig.axes if a.get_visible()], times):
        pcs = {pc.get_gid(): pc for pc in ax.collections if pc.get_gid()}
        now = veh[np.isclose(veh.time_s, t)].set_index("vehicle").loc[IDS]
        verts = np.array([p.vertices[:4] for p in pcs["vehicles"].get_paths()])
        # the position is the front-bumper centre: the box's front edge
        np.testing.assert_allclose(verts[:, :, 0].max(axis=1), now.x_m, atol=1e-9)
        np.testing.assert_allclose(verts[:, :, 1].mean(axis=1), now.y_m, atol=1e-9)
        b = bg[np.isclose(bg.time_s, t)]
        bverts = np.array([p.vertices[:4] for p in pcs["background"].get_paths()])
        assert len(bverts) == len(b) > 0
        np.testing.assert_allclose(bverts[:, :, 0].max(axis=1), b.x_m, atol=1e-9)
        np.testing.assert_allclose(np.ptp(bverts[:, :, 0], axis=1), b.length_m, atol=1e-9)
        np.testing.assert_allclose(np.ptp(bverts[:, :, 1], axis=1), b.width_m, atol=1e-9)


@pytest.mark.sumo
def test_sumo_animation_frame_count_and_grey_traffic(sumo_dir, tmp_path):
    grey = {}
    for flag in (True, False):
        gif = tmp_path / f"{flag}.gif"
        n = plots.animate(sumo_dir, gif, fps=5, every_s=0.5, sumo_background=flag)
        assert n == math.floor(SUMO_DURATION / 0.5) + 1 == 21
        counts = []
        with Image.open(gif) as im:
            assert im.n_frames == n
            for k in range(n):
                im.seek(k)
                rgb = np.asarray(im.convert("RGB")).reshape(-1, 3).astype(int)
                counts.append(int((np.abs(rgb - 191).max(axis=1) <= 8).sum()))
        grey[flag] = np.array(counts)
    # SUMO's traffic shows up in grey in some frames (not every frame has a car in view)
    assert (grey[True] - grey[False]).max() > 200
    assert plots.animate(sumo_dir, tmp_path / "part.gif", every_s=0.5, start_s=2.0,
                         end_s=6.0) == 9


def test_a_one_step_run_is_plotted(tmp_path):
    """A run of one control step has no 10 ms sample: its triggers.csv's rate_10ms_pct is
    empty, which the reader refused ("rate_10ms_pct: empty") though the run wrote it."""
    from sumo_formation import cli

    out = tmp_path / "one"
    assert cli.main(["run", str(PAPER), "--out", str(out), "--set", "simulation.duration_s=0.001",
                     "--set", "simulation.record_interval_s=0.001"]) == 0
    assert pd.read_csv(out / "triggers.csv").rate_10ms_pct.isna().all()
    paths = plots.plot_run(out)
    assert {p.name for p in paths} >= {f"{n}.png" for n in plots.FIGURES}
