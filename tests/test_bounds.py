"""Bounds of a scenario (issue 14): sizes, step counts, files, nesting, ids and formation
footprints are refused at load time, as one line naming the file and the key, before
anything is allocated or written; what used to hang or end in a traceback is run through
the CLI here, in a subprocess with a timeout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER, ROOT
from sumo_formation import load
from sumo_formation import scenario as scn
from sumo_formation.errors import ScenarioError
from sumo_formation.scenario import checks as scenario_checks
from sumo_formation.scenario import files as scenario_files
from sumo_formation.scenario import memory as scenario_memory

COSIM = ROOT / "scenarios" / "paper.toml"


def cli(*args: str, cwd: Path | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "sumo_formation", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env=env)


def refused(tmp_path: Path, scenario: str | Path, *overrides: str, key: str) -> str:
    """``run`` refuses: exit 2, one line naming the key, no traceback, nothing written."""
    out = tmp_path / "out"
    sets = [a for o in overrides for a in ("--set", o)]
    proc = cli("run", str(scenario), *sets, "--out", str(out))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert lines[0].startswith(f"sumo-formation: error: {scenario}: {key}: "), lines[0]
    assert not out.exists()
    return lines[0]


# -- sizes and step counts (they hung, or raised MemoryError, ValueError, OverflowError) --

@pytest.mark.parametrize("scenario,override,key,words", [
    (PAPER, "fleet.copies=1000000000", "fleet.copies", "at most 100,000"),
    (COSIM, "fleet.copies=1000000000", "fleet.copies", "at most 100,000"),
    (PAPER, "controller.rbf_nodes=1000000000", "controller.rbf_nodes", "<= 10,000"),
    (PAPER, "simulation.dt_s=1e-300", "simulation.duration_s", "5e+301 control steps"),
    (PAPER, "simulation.duration_s=1e308", "simulation.duration_s", "control steps"),
    (COSIM, "sumo.warmup_s=1e308", "sumo.warmup_s", "milliseconds"),
    (COSIM, "traffic.demand_vph=1e308", "traffic.demand_vph", "veh/h per lane"),
], ids=["copies", "copies-sumo", "rbf-nodes", "dt", "duration", "warmup", "demand"])
def test_sizes_beyond_any_scenario_are_refused_in_one_line(tmp_path, scenario, override,
                                                          key, words):
    assert words in refused(tmp_path, scenario, override, key=key)


@pytest.mark.parametrize("override,key", [
    ("simulation.record_interval_s=1e308", "simulation.record_interval_s"),
    ("plant.tau_s=1e308", "plant.tau_s"),
    ("sumo.warmup_s=1e12", "sumo.warmup_s"),  # SUMO stepped it for ever
    ("sumo.step_length_s=1e300", "sumo.step_length_s"),
    ("sumo.time_to_teleport_s=1e308", "sumo.time_to_teleport_s"),
    ("detectors.period_s=1e-300", "detectors.period_s"),
    ("detectors.period_s=1e308", "detectors.period_s"),
    ("traffic.lane_demand_vph=[400.0, 400.0, 1e9, 400.0]", "traffic.lane_demand_vph"),
    ("detectors.stations_m=[" + ", ".join(["100.0"] * 1001) + "]", "detectors.stations_m"),
], ids=lambda v: v[:40])
def test_numbers_that_reach_sumo_or_a_step_count_are_bounded(override, key):
    with pytest.raises(ScenarioError) as info:
        load(COSIM, [override])
    assert info.value.key == key and "\n" not in str(info.value)


MOTORWAY_PEN = ROOT / "scenarios" / "motorway-penetration.toml"


@pytest.mark.parametrize("scenario,overrides,key,words", [
    # every case then failed in SUMO (its --seed is a C int)
    (PAPER, ["simulation.seed=4294967296"], "simulation.seed", "must be <= 2147483647"),
    # built the whole schedule of formations first: it hung
    (MOTORWAY_PEN, ["formations.share=0.0", "formations.rate_vph=1e12"],
     "formations.rate_vph", "about 1e+12 formations"),
    (MOTORWAY_PEN, ["simulation.dt_s=0.1", "simulation.record_interval_s=0.1",
                    "simulation.duration_s=1e7"], "formations.share", "formations over"),
], ids=["seed", "rate", "share-over-a-long-run"])
def test_counts_that_size_a_run_are_bounded(scenario, overrides, key, words):
    with pytest.raises(ScenarioError) as info:
        load(scenario, overrides)
    assert info.value.key == key and words in str(info.value), str(info.value)


def test_a_studys_seeds_are_bounded(tmp_path):
    from sumo_formation import study as st

    path = tmp_path / "s.toml"
    for seeds, words in (("1000000000", "a count must be in 1..10000"),
                         ("[0, 4294967296]", "each at most 2147483647")):
        path.write_text(f'name = "s"\nscenario = "{COSIM}"\nseeds = {seeds}\n'
                        'variants = ["background"]\n[grid]\n"traffic.demand_vph" = [800.0]\n')
        with pytest.raises(ScenarioError, match=words):
            st.load_study(path)
    from sumo_formation.study.spec import parse_selection

    with pytest.raises(Exception, match="above the largest seed SUMO takes"):
        parse_selection(seeds="3,99999999999")


# -- memory: what the run's arrays need, against what the machine holds -----------------

def test_memory_needs_follow_the_array_shapes():
    # the bounds leave the bundled scenarios and large fleets alone
    for path in (PAPER, COSIM, ROOT / "scenarios" / "hamburg.toml"):
        load(path)
    load(PAPER, ["fleet.copies=25000"])  # 100 000 vehicles, the bound itself
    load(PAPER, ["controller.rbf_nodes=10000", "simulation.duration_s=1.0"])
    # bench/scaling.py's largest co-simulation: 250 formations 50 m apart (on its own,
    # longer road: the network's checks left out here)
    scn.load(COSIM, ["fleet.copies=250", "fleet.shift_m=[-50.0, 0.0]"])
    sc = load(PAPER, ["fleet.copies=250", "controller.rbf_nodes=1000"])
    needs = scn.memory_needs(sc)
    n, m = 1000, 1000
    assert needs["weights"][0] >= 16 * n * m  # w_hat (n, 2, m) float64
    assert needs["delay"][0] == 16 * n * 100  # tau_s / dt_s = 100 steps, (100, n, 2)
    assert needs["record"][0] >= 112 * n * 5001  # 7 arrays (samples, n, 2) and times
    assert "1,000 nodes" in needs["weights"][1]


def test_memory_needs_are_about_what_a_simulation_allocates():
    """The estimate against tracemalloc's peak while a Simulation is built (its arrays
    are all allocated there): not below it, not ten times above it."""
    import tracemalloc

    from sumo_formation.simulation import Simulation

    for over in (["fleet.copies=100", "controller.rbf_nodes=5000"],
                 ["fleet.copies=500", "plant.tau_s=2.0"]):
        sc = load(PAPER, over + ["simulation.duration_s=0.2"])
        needs = scn.memory_needs(sc)
        estimate = sum(b for k, (b, _, _) in needs.items() if k != "stream")
        tracemalloc.start()
        Simulation(sc, backend="numpy")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak <= estimate <= 10 * peak, (over, peak, needs)


def test_auto_streams_a_record_that_would_not_fit(monkeypatch):
    over = ["fleet.copies=50"]  # 200 vehicles x 5001 samples: below STREAM_AUTO_SAMPLES
    sc = load(PAPER, over)
    assert not sc.streams
    needs = scn.memory_needs(sc)
    base = sum(b for k, (b, _, _) in needs.items() if k not in ("record", "stream"))
    assert needs["stream"][0] < needs["record"][0]
    limit = base + (needs["stream"][0] + needs["record"][0]) / 2
    monkeypatch.setattr(scenario_memory, "machine_memory", lambda: int(limit))
    assert scn.load(PAPER, over).streams  # "auto": to disk, as it would not fit
    with pytest.raises(ScenarioError) as info:
        scn.load(PAPER, over + ["simulation.stream=false"])
    assert info.value.key == "simulation.stream"
    assert "in-memory record" in info.value.problem and "this machine has" in info.value.problem


def test_a_run_that_does_not_fit_even_streamed_names_its_largest_array(monkeypatch):
    monkeypatch.setattr(scenario_memory, "machine_memory", lambda: 8 * 2**30)  # an 8 GiB machine
    with pytest.raises(ScenarioError) as info:
        scn.load(PAPER, ["fleet.copies=25000", "controller.rbf_nodes=10000"])
    assert info.value.key == "controller.rbf_nodes"
    assert "GiB of it for the RBF weights (100,000 vehicles x 2 axes x 10,000 nodes)" \
        in info.value.problem
    assert "this machine has 8.0 GiB" in info.value.problem
    with pytest.raises(ScenarioError) as info:
        scn.load(PAPER, ["fleet.copies=25000", "plant.tau_s=10.0", "simulation.dt_s=0.0001",
                         "simulation.duration_s=20.0", "simulation.record_interval_s=0.01"])
    assert info.value.key == "plant.tau_s" and "delay line" in info.value.problem


def test_mirrored_sizes_equal_the_modules_they_come_from():
    from sumo_formation import kernel
    from sumo_formation.sumo import lanes

    assert scenario_memory.KERNEL_BLOCK_ENTRIES == kernel.MAX_BLOCK_ENTRIES
    assert scenario_memory.KERNEL_VEHICLE_BLOCK == kernel.VEHICLE_BLOCK
    assert scenario_memory.CHECK_STEP_S == lanes.CHECK_STEP_S


# -- files that are not scenario files, nesting -----------------------------------------

@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/dev/zero: Linux")
def test_a_device_is_refused_before_it_is_read(tmp_path):
    assert "a device, not a regular file" in refused(tmp_path, "/dev/zero", key="(file)")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mkfifo: Linux")
def test_a_fifo_is_refused_without_opening_it(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    assert "FIFO" in refused(tmp_path, fifo, key="(file)")
    ext = tmp_path / "ext.toml"
    ext.write_text('extends = "pipe.toml"\n')
    assert "pipe.toml is a FIFO" in refused(tmp_path, ext, key="extends")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/dev/zero, mkfifo: Linux")
def test_a_study_file_that_is_a_device_or_fifo_is_refused(tmp_path):
    """sweep /dev/zero read until the kernel killed it (exit 137)."""
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    for study, kind in (("/dev/zero", "a device"), (str(fifo), "a FIFO")):
        out = tmp_path / "sweep"
        proc = cli("sweep", study, "--out", str(out), "--quiet")
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        assert lines[0].startswith(f"sumo-formation: error: {study}: (file): {kind}")
        assert lines[0].endswith("not a regular file: a study is read from a regular file only")
        assert not out.exists()


def test_a_folder_and_a_huge_file_are_refused(tmp_path):
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    assert "a folder" in refused(tmp_path, folder, key="(file)")
    big = tmp_path / "big.toml"
    big.write_text(PAPER.read_text() + "#" * scn.MAX_FILE_BYTES)
    assert "larger than 1 MiB" in refused(tmp_path, big, key="(file)")
    ext = tmp_path / "ext.toml"
    ext.write_text('extends = "big.toml"\n')
    assert "big.toml: larger than 1 MiB" in refused(tmp_path, ext, key="extends")


@pytest.mark.parametrize("depth", [2000, 100_000])
@pytest.mark.parametrize("kind", ["array", "table"])
def test_deep_nesting_is_one_line(tmp_path, depth, kind):
    inner = ("[" * depth + "]" * depth if kind == "array"
             else "{a = " * depth + "1" + "}" * depth)
    path = tmp_path / "deep.toml"
    path.write_text(f'extends = "{PAPER}"\nname = {inner}\n')
    assert "nested deeper than" in refused(tmp_path, path, key="(syntax)")
    if len(inner) < 100_000:  # (a longer argument is beyond the OS's limit of one)
        line = refused(tmp_path, PAPER, f"name={inner}", key="name")
        assert "nests arrays or tables deeper than" in line and "(from --set)" in line
    with pytest.raises(ScenarioError) as info:
        load(PAPER, [f"name={inner}"])
    assert info.value.key == "name" and "deeper than" in info.value.problem


def test_nesting_a_scenario_needs_still_loads(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(f'extends = "{PAPER}"\n[metrics]\nfootprint_m = [5.0, 1.8]\n')
    load(path)
    assert scenario_files._depth({"a": [[[[1]]]]}) == 5
    with pytest.raises(ScenarioError):
        load(PAPER, ["name=" + "[" * scn.MAX_NESTING + "]" * scn.MAX_NESTING])


# -- vehicle ids ------------------------------------------------------------------------

@pytest.mark.parametrize("vid", ["AV<1", "A&B", 'A"B', "A'B", "A\tB", "A B", "A\x01B", "AVé",
                                 ".AV", "-AV", "", "A" * 65, "A,B", "A/B", "A:B"])
def test_ids_sumo_cannot_carry_are_refused(tmp_path, vid):
    with pytest.raises(ScenarioError) as info:
        load(COSIM, [f"vehicles.1.id={json.dumps(vid)}"])
    assert info.value.key == "vehicles.1.id"
    assert "letters, digits, '_', '.' or '-'" in info.value.problem


def test_an_id_with_markup_is_refused_through_the_cli(tmp_path):
    assert "SUMO writes ids unescaped" in refused(tmp_path, COSIM, 'vehicles.1.id="AV<2>&"',
                                                  key="vehicles.1.id")
    sc = load(COSIM, ['vehicles.0.id="car-1.a_B"', 'vehicles.1.id="2"', 'vehicles.2.id="_x"',
                      "vehicles.3.id=" + '"' + "A" * 64 + '"'])  # safe ids load
    assert sc.vehicles[0].id == "car-1.a_B"




def test_a_copy_id_that_clashes_with_a_vehicle_is_refused(tmp_path):
    line = refused(tmp_path, PAPER, 'vehicles.1.id="AV1.1"', "fleet.copies=2",
                   key="fleet.copies")
    assert "'AV1.1'" in line and "vehicles.1" in line and "'AV1'" in line
    with pytest.raises(ScenarioError) as info:
        load(COSIM, ['vehicles.3.id="AV2.2"', "fleet.copies=3"])
    assert info.value.key == "fleet.copies"
    load(PAPER, ['vehicles.1.id="AV1.1"'])  # without copies there is no clash
    load(PAPER, ['vehicles.1.id="AV1.x"', "fleet.copies=2"])


@pytest.mark.sumo
def test_a_run_with_safe_ids_reads_sumos_outputs(tmp_path):
    out = tmp_path / "out"
    proc = cli("run", str(COSIM), "--set", 'vehicles.0.id="car-1.a_B"', "--set",
               "simulation.duration_s=1.0", "--set", "sumo.warmup_s=1.0", "--out", str(out),
               "--quiet", timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "car-1.a_B" in (out / "vehicles.csv").read_text()


# -- formation footprints ---------------------------------------------------------------

def test_two_vehicles_on_one_slot_are_refused_naming_them_and_the_phase(tmp_path):
    slots = "formation.1.offsets_m=[[-10.0, 0.0], [-10.0, -5.0], [-30.0, 0.0], [-10.0, -5.0]]"
    line = refused(tmp_path, COSIM, slots, key="formation.1.offsets_m")
    assert "at t = 30 s the offsets of AV2 and AV4 put their footprints on top of each " \
           "other (gap -1.80 m" in line
    with pytest.raises(ScenarioError) as info:  # overlapping, not identical
        load(PAPER, ["formation.0.offsets_m=[[-10.0, 0.0], [-14.0, 1.0], [-30.0, 0.0], "
                     "[-40.0, 0.0]]"])
    assert info.value.key == "formation.0.offsets_m" and "gap -0.80 m" in info.value.problem
    # bumper to bumper (gap 0) and side by side in the next lane are slots
    load(PAPER, ["formation.0.offsets_m=[[-10.0, 0.0], [-15.0, 0.0], [-15.0, -1.8], "
                 "[-40.0, 0.0]]"])


def test_the_footprint_is_the_scenarios():
    slots = "formation.1.offsets_m=[[-10.0, 0.0], [-10.0, -5.0], [-30.0, 0.0], [-30.0, -5.0]]"
    load(PAPER, [slots])
    with pytest.raises(ScenarioError) as info:  # 5.5 m wide vehicles, lanes 5 m apart
        load(PAPER, [slots, "metrics.footprint_m=[5.0, 5.5]"])
    assert info.value.key == "formation.1.offsets_m" and "5 x 5.5 m" in info.value.problem


def test_start_positions_on_top_of_each_other_are_refused():
    with pytest.raises(ScenarioError) as info:
        load(PAPER, ["vehicles.1.position_m=[33.0, -4.0]"])
    assert info.value.key == "vehicles.1.position_m"
    assert "AV1 and AV2" in info.value.problem


def test_fleet_copies_on_the_road_must_not_overlap_standalone_ones_may():
    with pytest.raises(ScenarioError) as info:
        load(COSIM, ["fleet.copies=2", "fleet.shift_m=[-20.0, 0.0]"])
    assert info.value.key == "fleet.shift_m" and "AV1.1" in info.value.problem
    with pytest.raises(ScenarioError) as info:
        load(COSIM, ["fleet.copies=2", "fleet.shift_m=[0.0, 0.0]"])
    assert info.value.key == "fleet.shift_m"
    load(COSIM, ["fleet.copies=2"])  # 100 m behind: clear
    load(PAPER, ["fleet.copies=50", "fleet.shift_m=[0.0, 0.0]"])  # stacked, never meet


def test_the_grid_search_finds_what_comparing_every_pair_finds():
    rng = np.random.default_rng(0)
    for trial in range(60):
        n = int(rng.integers(129, 400))
        spread = rng.uniform(5, 400)
        pts = np.column_stack([rng.uniform(-spread, spread, n) * 4,
                               rng.uniform(-spread, spread, n) / 4])
        pts = np.round(pts * 2) / 2  # ties on the grid's edges
        i, j = np.triu_indices(n, 1)
        gx = np.abs(pts[i, 0] - pts[j, 0]) - 5.0
        gy = np.abs(pts[i, 1] - pts[j, 1]) - 1.8
        gap = np.where((gx > 0) & (gy > 0), np.hypot(gx, gy), np.maximum(gx, gy))
        found = scenario_checks._overlap(pts, 5.0, 1.8)
        if (gap < -scn.OVERLAP_TOLERANCE_M).any():
            assert found is not None, trial
            a, b, g = found
            d = np.abs(pts[a] - pts[b])
            assert a < b and d[0] < 5.0 and d[1] < 1.8 and g < 0
        else:
            assert found is None, (trial, found)


def test_slots_mapped_onto_narrower_lanes_are_checked_there():
    """Hamburg's 3.2 m lanes: 2.5 m apart in the paper's 5 m lanes is 1.6 m on the road,
    less than the 1.8 m footprint."""
    hamburg = ROOT / "scenarios" / "hamburg.toml"
    slots = "formation.1.offsets_m=[[-10.0, 0.0], [-10.0, -5.0], [-30.0, 0.0], [-30.0, -2.5]]"
    scn.load(hamburg, [slots])  # in the scenario's frame they are clear
    with pytest.raises(ScenarioError) as info:
        load(hamburg, [slots])
    assert info.value.key == "formation.1.offsets_m"
    assert "AV3 and AV4 put their footprints on top of each other on the network's lanes" \
        in info.value.problem


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mkfifo: Linux")
def test_a_sumo_config_that_is_a_fifo_is_named_as_one(tmp_path):
    """It was refused as 'no such file'."""
    fifo = tmp_path / "their.sumocfg"
    os.mkfifo(fifo)
    line = refused(tmp_path, ROOT / "scenarios" / "hamburg.toml", f'sumo.config="{fifo}"',
                   key="sumo.config")
    assert f"{fifo} is a FIFO" in line
