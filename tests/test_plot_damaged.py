"""`sumo-formation plot` on damaged run folders (issue 14): one line naming the file and what
is wrong, exit code 2, no traceback, nothing written; a run that ended early is plotted
from its complete rows, saying what was dropped."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")  # a guard only: matplotlib is a dependency

from sumo_formation.cli import main  # noqa: E402
from conftest import cli_run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper-standalone.toml"
FAILED = "SUMO died (signal 11, SIGSEGV) at t = 0.5 s"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A finished standalone run of 1 s (4 vehicles, 101 samples)."""
    return cli_run(tmp_path_factory, "damaged", PAPER, "simulation.duration_s=1.0")


@pytest.fixture(scope="module")
def sumo_dir(tmp_path_factory) -> Path:
    """A short SUMO run: 5 s warm-up, 2 s of formation."""
    return cli_run(tmp_path_factory, "damaged-sumo", ROOT / "scenarios" / "paper.toml",
                   "sumo.warmup_s=5.0", "simulation.duration_s=2.0")


def copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst


def listing(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


def plot(capsys, *args) -> tuple[int, str, str]:
    code = main(["plot", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, d: Path, file: str, problem: str, *extra) -> None:
    """``plot d`` exits 2 with one line naming ``d/file`` and ``problem``; nothing written."""
    before = listing(d)
    code, out, err = plot(capsys, d, *extra)
    assert code == 2, err
    assert out == ""
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"sumo-formation: error: {d / file}: "), err
    assert problem in err, err
    assert listing(d) == before  # no figures/ folder, no temporary file


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def edit_csv(path: Path, line: int, column: str, value: str) -> None:
    """Set ``column`` of 1-based ``line`` (line 1 is the header) to ``value``."""
    ls = lines(path)
    k = ls[0].rstrip("\n").split(",").index(column)
    fields = ls[line - 1].rstrip("\n").split(",")
    fields[k] = value
    ls[line - 1] = ",".join(fields) + "\n"
    path.write_text("".join(ls))


def drop_column(path: Path, column: str) -> None:
    rows = [ln.rstrip("\n").split(",") for ln in lines(path)]
    k = rows[0].index(column)
    path.write_text("".join(",".join(r[:k] + r[k + 1:]) + "\n" for r in rows))


def cut_mid_row(path: Path) -> None:
    """The file as a crash while streaming leaves it: the last line cut in the middle."""
    raw = path.read_bytes()
    start = raw.rstrip(b"\n").rfind(b"\n") + 1
    path.write_bytes(raw[:start + (len(raw) - start) // 2])


def set_summary(d: Path, **changes) -> None:
    s = json.loads((d / "summary.json").read_text())
    s.update(changes)
    (d / "summary.json").write_text(json.dumps(s))


# -- vehicles.csv, triggers.csv, events.csv ----------------------------------------------------

CSV_CASES = {
    "vehicles-empty": ("vehicles.csv", lambda p: p.write_bytes(b""), "empty (0 bytes)"),
    "vehicles-header-only": ("vehicles.csv", lambda p: p.write_text(lines(p)[0]),
                             "no rows (only the header)"),
    "vehicles-cut-mid-row": ("vehicles.csv", cut_mid_row,
                             "line 405: cut short (no line end): the file is truncated"),
    "vehicles-column-missing": ("vehicles.csv", lambda p: drop_column(p, "err_y_m"),
                                "missing column err_y_m"),
    "vehicles-not-a-number": ("vehicles.csv", lambda p: edit_csv(p, 7, "x_m", "12.3abc"),
                              "line 7: x_m: not a number: '12.3abc'"),
    "vehicles-no-vehicle": ("vehicles.csv", lambda p: edit_csv(p, 9, "vehicle", ""),
                            "line 9: vehicle: empty"),
    "vehicles-extra-field": ("vehicles.csv", lambda p: edit_csv(p, 5, "x_m", "1.0,2.0"),
                             "line 5: 17 fields, the header has 16"),
    "vehicles-last-sample-incomplete": (
        "vehicles.csv", lambda p: p.write_text("".join(lines(p)[:-1])),
        "t = 1 s holds 3 of the 4 vehicles: the file is cut"),
    "vehicles-cut-between-samples": (
        "vehicles.csv", lambda p: p.write_text("".join(lines(p)[:-4])),
        "ends at t = 0.99 s, but the run simulated 1 s (summary.json): the file is cut"),
    "vehicles-not-utf8": ("vehicles.csv",
                          lambda p: p.write_bytes(p.read_bytes()[:100] + b"\xff\xfe"),
                          "not UTF-8 text (byte 100)"),
    "triggers-empty": ("triggers.csv", lambda p: p.write_bytes(b""), "empty (0 bytes)"),
    "triggers-header-only": ("triggers.csv", lambda p: p.write_text(lines(p)[0]),
                             "no rows (only the header)"),
    "triggers-cut-mid-row": ("triggers.csv", cut_mid_row, "cut short (no line end)"),
    "triggers-column-missing": ("triggers.csv", lambda p: drop_column(p, "rate_10ms_pct"),
                                "missing column rate_10ms_pct"),
    "triggers-not-a-number": ("triggers.csv", lambda p: edit_csv(p, 2, "samples", "many"),
                              "line 2: samples: not a number: 'many'"),
    "triggers-row-missing": ("triggers.csv",
                             lambda p: p.write_text("".join(lines(p)[:3] + lines(p)[4:])),
                             "no row of vehicle AV1 axis both"),
    "events-empty": ("events.csv", lambda p: p.write_bytes(b""), "empty (0 bytes)"),
    "events-cut-mid-row": ("events.csv", cut_mid_row, "cut short (no line end)"),
    "events-column-missing": ("events.csv", lambda p: drop_column(p, "axis"),
                              "missing column axis"),
    "events-not-a-number": ("events.csv", lambda p: edit_csv(p, 3, "time_s", "soon"),
                            "line 3: time_s: not a number: 'soon'"),
}


@pytest.mark.parametrize("case", list(CSV_CASES))
def test_damaged_table_is_one_line(run_dir, tmp_path, capsys, case):
    file, damage, problem = CSV_CASES[case]
    d = copy(run_dir, tmp_path)
    damage(d / file)
    refused(capsys, d, file, problem)


def test_events_with_only_the_header_are_a_run_without_triggers(run_dir, tmp_path):
    """Not damage: a run may trigger never. Read, not refused, nothing dropped (figures
    not drawn here)."""
    from sumo_formation.plots import RunData

    d = copy(run_dir, tmp_path)
    (d / "events.csv").write_text(lines(d / "events.csv")[0])
    data = RunData.read(d)
    assert len(data.events) == 0 and data.notes == ()


# -- summary.json ------------------------------------------------------------------------------

def _without(key: str):
    def damage(p: Path) -> None:
        s = json.loads(p.read_text())
        *head, last = key.split(".")
        node = s
        for k in head:
            node = node[int(k)] if isinstance(node, list) else node[k]
        del node[last]
        p.write_text(json.dumps(s))
    return damage


def _with(key: str, value):
    def damage(p: Path) -> None:
        s = json.loads(p.read_text())
        *head, last = key.split(".")
        node = s
        for k in head:
            node = node[k]
        node[last] = value
        p.write_text(json.dumps(s))
    return damage


SUMMARY_CASES = {
    "empty": (lambda p: p.write_bytes(b""), "summary.json: empty (0 bytes)"),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[:300]),
                  "summary.json: not valid JSON (truncated?): "),
    "not-an-object": (lambda p: p.write_text("[1, 2, 3]\n"),
                      "summary.json: not a JSON object (a list)"),
    "no-scenario": (_without("scenario"), "summary.json: scenario: missing"),
    "no-saturation": (_without("scenario.plant.saturation_mps2"),
                      "summary.json: scenario.plant.saturation_mps2: missing"),
    "no-leader": (_without("scenario.leader"), "summary.json: scenario.leader: missing"),
    "bad-footprint": (_with("scenario.metrics.footprint_m", "big"),
                      'summary.json: scenario.metrics.footprint_m: must be two numbers, '
                      'got "big"'),
    "bad-simulated-time": (_with("simulated_time_s", None),
                           "summary.json: simulated_time_s: must be a number, got null"),
}


@pytest.mark.parametrize("case", list(SUMMARY_CASES))
def test_damaged_summary_is_one_line(run_dir, tmp_path, capsys, case):
    damage, problem = SUMMARY_CASES[case]
    d = copy(run_dir, tmp_path)
    damage(d / "summary.json")
    refused(capsys, d, "summary.json", problem.split(": ", 1)[1])


def test_a_run_that_failed_before_recording_names_the_reason(tmp_path, capsys):
    """A run whose SUMO crashed before any record: summary.json and nothing else."""
    d = tmp_path / "run"
    d.mkdir()
    (d / "summary.json").write_text(json.dumps(
        {"scenario": "paper", "status": "failed", "reason": FAILED, "simulated_time_s": 0.5}))
    refused(capsys, d, "vehicles.csv", f"missing: the run failed ({FAILED})")
    (d / ".vehicles.csv.part").write_text("time_s,vehicle\n")
    refused(capsys, d, "vehicles.csv", "missing (only the unfinished .vehicles.csv.part): "
                                       f"the run failed ({FAILED})")


def test_not_a_run_folder(tmp_path, capsys):
    refused(capsys, tmp_path, "", "not a run folder (missing vehicles.csv, triggers.csv, "
                                  "events.csv, summary.json)")
    code, _, err = plot(capsys, tmp_path / "nowhere")
    assert code == 2 and err == f"sumo-formation: error: {tmp_path / 'nowhere'}: no such folder\n"
    (tmp_path / "file").write_text("x")
    code, _, err = plot(capsys, tmp_path / "file")
    assert code == 2 and err == f"sumo-formation: error: {tmp_path / 'file'}: not a folder\n"


def test_comparison_folder_is_checked_before_writing(run_dir, tmp_path, capsys):
    comp = copy(run_dir, tmp_path)
    cut_mid_row(comp / "triggers.csv")
    out = tmp_path / "figs"
    code, _, err = plot(capsys, run_dir, "--out", out, "--comparison", comp)
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"sumo-formation: error: {comp / 'triggers.csv'}: line ")
    assert not out.exists()


# -- --out -------------------------------------------------------------------------------------

def test_out_naming_an_existing_file(run_dir, tmp_path, capsys):
    target = tmp_path / "figures.png"
    target.write_bytes(b"keep me")
    code, out, err = plot(capsys, run_dir, "--out", target)
    assert code == 2 and out == ""
    assert err == (f"sumo-formation: error: {target}: cannot write the figures there: "
                   "exists and is not a folder\n")
    assert target.read_bytes() == b"keep me"
    assert not (run_dir / "figures").exists()


def test_out_under_a_file(run_dir, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    target = tmp_path / "afile" / "sub" / "figs"
    code, _, err = plot(capsys, run_dir, "--out", target)
    assert code == 2
    assert err == (f"sumo-formation: error: {target}: cannot write the figures there: "
                   f"{tmp_path / 'afile'} is a file, not a folder\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_no_empty_folder_left_when_drawing_fails(run_dir, tmp_path, monkeypatch):
    """A failure after the folder was made (here: the first figure) removes the folders
    plot made, as long as they are empty; the folder that existed stays."""
    from sumo_formation import plots
    from sumo_formation.plots import write

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(write, "figures", broken)
    with pytest.raises(RuntimeError, match="boom"):
        plots.plot_run(run_dir, tmp_path / "a" / "b")
    assert list(tmp_path.iterdir()) == []


# -- through the command line, in a subprocess -------------------------------------------------

@pytest.mark.parametrize("case", ["vehicles-cut-mid-row", "vehicles-empty"])
def test_subprocess_exit_2_one_line_no_traceback(run_dir, tmp_path, case):
    file, damage, problem = CSV_CASES[case]
    d = copy(run_dir, tmp_path)
    damage(d / file)
    (d / "summary.json").write_bytes((d / "summary.json").read_bytes())
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "plot", str(d)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr == f"sumo-formation: error: {d / file}: {problem}\n"
    assert not (d / "figures").exists()


def test_subprocess_truncated_summary(run_dir, tmp_path):
    d = copy(run_dir, tmp_path)
    (d / "summary.json").write_bytes((d / "summary.json").read_bytes()[:1000])
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "plot", str(d), "--out",
                           str(tmp_path / "figs")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith(f"sumo-formation: error: {d / 'summary.json'}: not valid "
                                  "JSON (truncated?): ")
    assert proc.stderr.count("\n") == 1
    assert not (tmp_path / "figs").exists()


# -- a run that ended early ------------------------------------------------------------------

def test_failed_run_cut_mid_row_is_plotted_from_its_complete_rows(run_dir, tmp_path):
    """The policy: in a run whose summary says failed (or interrupted), the cut last line
    and the incomplete sample it leaves are dropped, said in one warning line, and the
    complete samples are plotted (exit 0). A finished run with the same file is refused
    (test_damaged_table_is_one_line)."""
    d = copy(run_dir, tmp_path)
    cut_mid_row(d / "vehicles.csv")
    set_summary(d, status="failed", reason=FAILED)
    proc = subprocess.run([sys.executable, "-m", "sumo_formation", "plot", str(d)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == (
        f"sumo-formation: warning: {d / 'vehicles.csv'}: line 405 is cut short (the run "
        f"failed ({FAILED})): dropped; the incomplete last sample (t = 1 s, 3 of the 4 "
        "vehicles) is dropped; plotting up to t = 0.99 s\n")
    written = sorted(p.name for p in (d / "figures").iterdir())
    assert "tracking.png" in written and "trigger_table.md" in written
    assert not [n for n in written if n.startswith(".")]  # no temporary files


def test_interrupted_run_drops_the_cut_line_of_events(run_dir, tmp_path):
    from sumo_formation.plots import RunData

    d = copy(run_dir, tmp_path)
    n_events = len(lines(d / "events.csv")) - 1
    cut_mid_row(d / "events.csv")
    set_summary(d, status="interrupted", message="interrupted (SIGINT) at t = 1 s")
    data = RunData.read(d)
    assert len(data.events) == n_events - 1
    assert data.notes == (f"{d / 'events.csv'}: line {n_events + 1} is cut short (the run "
                          "interrupted (interrupted (SIGINT) at t = 1 s)): dropped",)


# -- a SUMO run: its CSV files and SUMO's own outputs ------------------------------------------

def _cut_xml(p: Path) -> None:
    """The file cut two thirds in, inside an element's start tag (an unclosed token,
    wherever the cut would fall: SUMO's header holds the run folder's path, so the
    length before the cut differs from one temporary folder to another)."""
    raw = p.read_bytes()
    cut = raw.rfind(b"<", 0, len(raw) * 2 // 3)
    p.write_bytes(raw[:cut + 4])


SUMO_CASES = {
    "fcd-truncated": ("sumo/fcd.xml", _cut_xml, "not a complete SUMO output (unclosed "
                                                "token: line "),
    "fcd-empty": ("sumo/fcd.xml", lambda p: p.write_bytes(b""), "empty (0 bytes)"),
    "fcd-missing": ("sumo/fcd.xml", lambda p: p.unlink(), "missing"),
    "routes-truncated": ("sumo/routes.rou.xml", _cut_xml, "not a complete XML file ("),
    "flow-cut-mid-row": ("flow.csv", cut_mid_row, "cut short (no line end)"),
    "flow-empty": ("flow.csv", lambda p: p.write_bytes(b""), "empty (0 bytes)"),
    "flow-not-a-number": ("flow.csv", lambda p: edit_csv(p, 2, "flow_vph", "lots"),
                          "line 2: flow_vph: not a number: 'lots'"),
    "spacing-column-missing": ("spacing.csv", lambda p: drop_column(p, "ttc_s"),
                               "missing column ttc_s"),
    "spacing-cut-mid-row": ("spacing.csv", cut_mid_row, "cut short (no line end)"),
    "leader-empty": ("leader.csv", lambda p: p.write_bytes(b""), "empty (0 bytes)"),
}


@pytest.mark.sumo
@pytest.mark.parametrize("case", list(SUMO_CASES))
def test_damaged_sumo_output_is_one_line(sumo_dir, tmp_path, capsys, case):
    file, damage, problem = SUMO_CASES[case]
    d = copy(sumo_dir, tmp_path)
    damage(d / file)
    refused(capsys, d, file, problem)


@pytest.mark.sumo
def test_sumo_summary_without_its_sumo_keys(sumo_dir, tmp_path, capsys):
    d = copy(sumo_dir, tmp_path)
    _without("sumo.sumo_start_s")(d / "summary.json")
    refused(capsys, d, "summary.json", "sumo.sumo_start_s: missing")


@pytest.mark.sumo
def test_failed_sumo_run_reads_fcd_up_to_its_last_complete_step(sumo_dir, tmp_path):
    from sumo_formation.plots import RunData, fcd_road

    d = copy(sumo_dir, tmp_path)
    full = fcd_road(d)
    _cut_xml(d / "sumo" / "fcd.xml")
    set_summary(d, status="failed", reason=FAILED)
    data = RunData.read(d)
    notes: list[str] = []
    part = fcd_road(d, data.summary, data.ids, notes=notes)
    last = float(part.sumo_time_s.max())
    assert 0 < len(part) < len(full)
    # every time step kept is complete: as in the whole file
    keep = full[full.sumo_time_s <= last]
    assert part.vehicle.tolist() == keep.vehicle.tolist()
    assert notes == [f"{d / 'sumo' / 'fcd.xml'}: cut short (the run failed ({FAILED})): "
                     f"plotting its time steps up to SUMO t = {last:g} s"]


def _append_late_sample(d: Path, t: str) -> None:
    rows = (d / "vehicles.csv").read_text().splitlines()
    with open(d / "vehicles.csv", "a") as fh:
        for r in rows[-4:]:
            fh.write(",".join([t] + r.split(",")[1:]) + "\n")


def test_a_sample_after_the_runs_end_is_one_line(run_dir, tmp_path, capsys):
    """A crafted vehicles.csv whose last sample is at t = 1e9 s sized the animation's
    frames from it: a MemoryError traceback (74.5 GiB of frame times)."""
    d = copy(run_dir, tmp_path)
    _append_late_sample(d, "1e9")
    refused(capsys, d, "vehicles.csv", "t = 1e+09 s is after the run's end (1 s, summary.json)")


def test_an_animation_of_too_many_frames_is_one_line(run_dir, tmp_path, capsys):
    # the summary crafted to match: the frame count is bounded before frames are made
    d = copy(run_dir, tmp_path)
    _append_late_sample(d, "1e9")
    doc = json.loads((d / "summary.json").read_text())
    doc["simulated_time_s"] = doc["scenario"]["duration_s"] = 1e9
    (d / "summary.json").write_text(json.dumps(doc))
    code, out, err = plot(capsys, str(d), "--animate", "--format", "gif", "--quiet")
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "frames; at most 100000" in err
