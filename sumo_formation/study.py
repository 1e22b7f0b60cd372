"""Traffic-impact studies: paired sweeps over scenario keys and variants, their effect
tables and plots, run on local processes or a Dask cluster.

    sumo-formation sweep STUDY --out DIR [--workers N] [--scheduler ADDRESS] [--set K=V]

A study file (TOML) names a base scenario, a grid over any scenario keys, the seeds, and
the variants (:mod:`sumo_formation.variants`: ``background``, ``native``, ``formation``)::

    name = "switch-impact"
    scenario = "paper.toml"             # relative to the study file
    set = ["simulation.duration_s=50"]  # overrides of every case (as --set)
    seeds = [0, 1, 2]                   # simulation.seed; or a count: seeds = 3
    comparisons = [["formation", "background"], ["formation", "native"]]  # [variant, baseline]
    # or baseline = ["background"]: every other variant against each (default: the first)
    plot_x = "traffic.demand_vph"       # x axis of the plots (default: the first grid key)
    keep_fcd = false                    # delete each case's sumo/fcd.xml once measured

    [grid]
    "traffic.demand_vph" = [800.0, 1600.0, 3200.0]

    [variants.background]
    kind = "background"
    [variants.native]
    kind = "native"
    car_following = "CACC"              # and any NativeConfig key
    [variants.formation]
    kind = "formation"
    set = []                            # overrides of this variant only

    [metrics]
    throughput_station_m = 1100.0
    ttc_thresholds_s = [1.5, 3.0]

(``variants = ["background", "native", "formation"]`` is short for the three tables.)
Cases are the product grid cell x seed x variant. The seed is the scenario's
``simulation.seed`` and so SUMO's ``--seed``: every variant of a (cell, seed) sees the same
background traffic (checked: ``warmup_sha`` in ``cases.csv``).

Each case runs in a fresh Python process (``python -m sumo_formation.study run-case
CASE_DIR``: libsumo allows one simulation per process, and a crash costs one case), N at
a time locally or, with ``--scheduler``, as tasks of a Dask distributed cluster (each
task starts the same process on its worker; ``DIR`` must be on a file system the workers
share). A case writes its run folder ``DIR/cases/<case id>/`` and last its marker
``case.json`` (``status`` ``finished`` with the metrics, or ``failed`` with the error).
A rerun skips cases whose marker says finished for the same inputs (a fingerprint of the
resolved scenario, the variant and the metric settings) and redoes all others. At the
end ``DIR/cases.csv``, ``DIR/effects.csv``, ``DIR/plots/*.png`` and ``DIR/study.json``
are written from the markers.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from .errors import FormationError, ScenarioError

CASES_DIR = "cases"
MARKER = "case.json"
SPEC = "spec.json"
LOG = "worker.log"
ERROR_FILE = "error.txt"
INFO_COLUMNS = ("bg_vehicles", "cleared", "collisions_own", "warmup_sha")
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: Thread pools of numerical libraries: one per case, so that N cases use N cores and
#: every case computes in the same environment wherever it runs.
CHILD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
             "NUMBA_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


# --------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class Variant:
    """One variant of a study: a name, its kind and its settings."""

    name: str
    kind: str  # variants.KINDS
    overrides: tuple[str, ...] = ()
    native: dict | None = None  # NativeConfig fields (kind 'native')

    def to_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "overrides": list(self.overrides),
                "native": self.native}


@dataclass(frozen=True)
class Case:
    """One SUMO run of a study: a grid cell, a seed and a variant."""

    id: str
    variant: Variant
    keys: tuple[tuple[str, Any], ...]  # grid key -> value
    seed: int
    overrides: tuple[str, ...]  # everything applied to the base scenario, in order

    @property
    def cell(self) -> dict[str, Any]:
        return dict(self.keys)


@dataclass(frozen=True)
class Study:
    """A study file, validated: see the module notes."""

    name: str
    description: str
    source: Path
    scenario: Path
    overrides: tuple[str, ...]
    grid: tuple[tuple[str, tuple], ...]
    seeds: tuple[int, ...]
    variants: tuple[Variant, ...]
    comparisons: tuple[tuple[str, str], ...]  # (variant, baseline) pairs of effects.csv
    metrics: Any  # variants.MetricsConfig
    plot_x: str | None
    keep_fcd: bool = False
    seed_key: str = "simulation.seed"
    _cases: tuple[Case, ...] = field(default=(), compare=False, repr=False)

    @property
    def grid_keys(self) -> list[str]:
        return [k for k, _ in self.grid]

    def cases(self) -> list[Case]:
        """Every case, cell by cell, then seed, then variant (the order of cases.csv)."""
        return list(self._cases)

    def spec(self, case: Case) -> dict:
        """What a case's process needs to run it (spec.json)."""
        from dataclasses import asdict

        return {"id": case.id, "study": self.name, "variant": case.variant.to_dict(),
                "keys": {k: v for k, v in case.keys}, "seed": case.seed,
                "scenario": str(self.scenario), "overrides": list(case.overrides),
                "metrics": asdict(self.metrics), "keep_fcd": self.keep_fcd}

    def fingerprint(self, case: Case) -> str:
        """SHA-256 of everything that determines a case's result: the resolved scenario
        (with the study's SUMO options), the variant and the metric settings."""
        from dataclasses import asdict

        from .fileio import jsonable as _jsonable
        from .scenario import load
        from .variants import with_study_options

        memo = (str(self.scenario), case.overrides, json.dumps(case.variant.to_dict()),
                repr(self.metrics), self.keep_fcd)
        if memo not in _FINGERPRINTS:
            sc = with_study_options(load(self.scenario, list(case.overrides)))
            data = {"scenario": _jsonable(sc.to_dict()), "variant": case.variant.to_dict(),
                    "metrics": asdict(self.metrics), "keep_fcd": self.keep_fcd}
            text = json.dumps(data, sort_keys=True, default=str)
            _FINGERPRINTS[memo] = hashlib.sha256(text.encode()).hexdigest()
        return _FINGERPRINTS[memo]


_FINGERPRINTS: dict[tuple, str] = {}


def toml_value(value: Any) -> str:
    """A Python value as TOML text (for a ``key=value`` override)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(v)}"
                               for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _flatten(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for key, val in table.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(val, dict):
            out += _flatten(val, full)
        else:
            out.append((full, val))
    return out


def _fmt_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "+".join(_fmt_value(v) for v in value)
    return str(value)


_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def case_id(variant: str, keys: Iterable[tuple[str, Any]], seed: int,
            short_names: dict[str, str]) -> str:
    """Deterministic, readable case id: ``<variant>__<key>-<value>...__seed-<n>``."""
    parts = [variant] + [f"{short_names[k]}-{_fmt_value(v)}" for k, v in keys] + [f"seed-{seed}"]
    return _UNSAFE.sub("_", "__".join(parts))


def load_study(path: str | Path, overrides: Iterable[str] = ()) -> Study:
    """Read and validate a study file; ``overrides`` (``key=value``) apply to every case.

    Every case's scenario is loaded and validated here, so that a bad grid value or
    override is reported (as a one-line :class:`~sumo_formation.errors.ScenarioError`)
    before anything runs.
    """
    from .scenario import parse_override
    from .variants import KINDS, MetricsConfig, NativeConfig

    path = Path(path)
    file = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(file, "(file)", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(file, "(file)", f"cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "(syntax)", f"not valid TOML: {exc}") from None

    def fail(key: str, problem: str) -> ScenarioError:
        return ScenarioError(file, key, problem)

    known = {"name", "description", "scenario", "set", "seeds", "seed_key", "baseline",
             "comparisons", "plot_x", "keep_fcd", "grid", "variants", "metrics"}
    for key in raw:
        if key not in known:
            raise fail(key, f"unknown key (expected one of: {', '.join(sorted(known))})")
    name = raw.get("name", path.stem)
    description = raw.get("description", "")
    if not isinstance(name, str) or not name or _UNSAFE.search(name):
        raise fail("name", f"must be a name of letters, digits, '.', '_', '+', '-', got {name!r}")
    if not isinstance(description, str):
        raise fail("description", "must be a string")
    base = raw.get("scenario")
    if not isinstance(base, str):
        raise fail("scenario", "is required: the base scenario file (relative to the study)")
    scenario = (path.parent / base).resolve()
    if not scenario.is_file():
        raise fail("scenario", f"no such file: {scenario}")

    def str_list(key: str, val: Any) -> tuple[str, ...]:
        if not isinstance(val, list) or not all(isinstance(x, str) for x in val):
            raise fail(key, f"must be an array of 'key=value' strings, got {val!r}")
        for item in val:
            try:
                parse_override(item)
            except ScenarioError as exc:
                raise fail(key, f"{item!r}: {exc.problem}") from None
        return tuple(val)

    fixed = str_list("set", raw.get("set", [])) + tuple(overrides)

    seeds_raw = raw.get("seeds", [0])
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if seeds_raw < 1:
            raise fail("seeds", f"a count must be >= 1, got {seeds_raw}")
        seeds = tuple(range(seeds_raw))
    elif (isinstance(seeds_raw, list) and seeds_raw
          and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_raw)):
        seeds = tuple(seeds_raw)
        if len(set(seeds)) != len(seeds):
            raise fail("seeds", f"must not repeat a seed, got {seeds_raw}")
    else:
        raise fail("seeds", f"must be a count or a non-empty array of integers >= 0, "
                   f"got {seeds_raw!r}")
    seed_key = raw.get("seed_key", "simulation.seed")
    if not isinstance(seed_key, str) or not seed_key:
        raise fail("seed_key", "must be a dotted scenario key")

    grid_raw = raw.get("grid", {})
    if not isinstance(grid_raw, dict):
        raise fail("grid", "must be a table of scenario keys and arrays of values")
    grid = []
    for key, values in _flatten(grid_raw):
        if not isinstance(values, list) or not values:
            raise fail(f"grid.{key}", f"must be a non-empty array of values, got {values!r}")
        if key == seed_key:
            raise fail(f"grid.{key}", "the seed is set by 'seeds'")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise fail(f"grid.{key}", f"must not repeat a value, got {values!r}")
        grid.append((key, tuple(values)))

    var_raw = raw.get("variants", ["background", "native", "formation"])
    if isinstance(var_raw, list):
        if not all(isinstance(v, str) for v in var_raw):
            raise fail("variants", "must be an array of variant kinds or a table of variants")
        var_raw = {v: {"kind": v} for v in var_raw}
    if not isinstance(var_raw, dict) or not var_raw:
        raise fail("variants", "must name at least one variant")
    variants = []
    for vname, table in var_raw.items():
        where = f"variants.{vname}"
        if _UNSAFE.search(vname) or "__" in vname:
            raise fail(where, "a variant name may hold letters, digits, '.', '+' and "
                       "single '_' or '-'")
        if not isinstance(table, dict):
            raise fail(where, "must be a table with 'kind'")
        table = dict(table)
        kind = table.pop("kind", vname)
        if kind not in KINDS:
            raise fail(f"{where}.kind", f"must be one of {', '.join(KINDS)}; got {kind!r}")
        vset = str_list(f"{where}.set", table.pop("set", []))
        native = None
        if kind == "native":
            cfg = NativeConfig.from_dict(table, lambda k, p: fail(f"{where}.{k}", p))
            native = {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}
        elif table:
            raise fail(f"{where}.{next(iter(table))}", "unknown key (expected kind, set"
                       + (")" if kind != "native" else ", or a native setting)"))
        variants.append(Variant(vname, kind, vset, native))
    names = [v.name for v in variants]

    base_raw = raw.get("baseline", [names[0]])
    if isinstance(base_raw, str):
        base_raw = [base_raw]
    if not isinstance(base_raw, list) or not all(isinstance(b, str) for b in base_raw):
        raise fail("baseline", "must be a variant name or an array of them")
    for b in base_raw:
        if b not in names:
            raise fail("baseline", f"{b!r} is not a variant (variants: {', '.join(names)})")
    if "comparisons" in raw:
        comp = raw["comparisons"]
        if (not isinstance(comp, list) or not comp
                or not all(isinstance(c, list) and len(c) == 2 for c in comp)):
            raise fail("comparisons", "must be an array of [variant, baseline] pairs")
        for pair in comp:
            for v in pair:
                if v not in names:
                    raise fail("comparisons", f"{v!r} is not a variant (variants: "
                               f"{', '.join(names)})")
            if pair[0] == pair[1]:
                raise fail("comparisons", f"compares {pair[0]!r} with itself")
        comparisons = tuple((a, b) for a, b in comp)
    else:  # every variant against each baseline (a pair once)
        comparisons = tuple((v, b) for i, b in enumerate(base_raw) for v in names
                            if v != b and v not in base_raw[:i])

    m_raw = raw.get("metrics", {})
    if not isinstance(m_raw, dict):
        raise fail("metrics", "must be a table")
    for key in m_raw:
        if key not in ("throughput_station_m", "ttc_thresholds_s"):
            raise fail(f"metrics.{key}", "unknown key (expected throughput_station_m, "
                       "ttc_thresholds_s)")
    station = m_raw.get("throughput_station_m")
    if station is not None and (isinstance(station, bool) or not isinstance(station, (int, float))):
        raise fail("metrics.throughput_station_m", f"must be a route position [m], got {station!r}")
    thr = m_raw.get("ttc_thresholds_s", list(MetricsConfig().ttc_thresholds_s))
    if (not isinstance(thr, list) or not thr
            or not all(isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0
                       for t in thr)):
        raise fail("metrics.ttc_thresholds_s", f"must be an array of times > 0 [s], got {thr!r}")
    metrics = MetricsConfig(None if station is None else float(station),
                            tuple(float(t) for t in thr))

    plot_x = raw.get("plot_x", grid[0][0] if grid else None)
    if plot_x is not None and plot_x not in [k for k, _ in grid]:
        raise fail("plot_x", f"must be one of the grid keys, got {plot_x!r}")
    keep_fcd = raw.get("keep_fcd", False)
    if not isinstance(keep_fcd, bool):
        raise fail("keep_fcd", "must be true or false")

    study = Study(name, description, path.resolve(), scenario, fixed, tuple(grid), seeds,
                  tuple(variants), comparisons, metrics, plot_x, keep_fcd, seed_key)
    cases = _enumerate(study)
    _check_cases(study, cases, file)
    return Study(**{**study.__dict__, "_cases": tuple(cases)})


def _enumerate(study: Study) -> list[Case]:
    keys = study.grid_keys
    last = [k.rsplit(".", 1)[-1] for k in keys]
    short = {k: (s if last.count(s) == 1 else k.replace(".", "-")) for k, s in zip(keys, last)}
    out, seen = [], {}
    for values in itertools.product(*[vals for _, vals in study.grid]):
        cell = tuple(zip(keys, values))
        for seed in study.seeds:
            for var in study.variants:
                overrides = (study.overrides
                             + tuple(f"{k}={toml_value(v)}" for k, v in cell)
                             + (f"{study.seed_key}={seed}",) + var.overrides)
                cid = case_id(var.name, cell, seed, short)
                if cid in seen:  # two values that read the same after sanitising
                    digest = hashlib.sha256(json.dumps([cell, seed, var.name], default=str)
                                            .encode()).hexdigest()[:8]
                    cid = f"{cid}__{digest}"
                seen[cid] = True
                out.append(Case(cid, var, cell, seed, overrides))
    return out


def _check_cases(study: Study, cases: list[Case], file: str) -> None:
    """Load every case's scenario (errors name the case) and check the metric settings."""
    from .scenario import load

    checked: dict[tuple, Any] = {}
    for case in cases:
        key = case.overrides
        if key in checked:
            continue
        try:
            sc = load(study.scenario, list(case.overrides))
        except ScenarioError as exc:
            raise ScenarioError(exc.file, exc.key, f"{exc.problem} (study {file}, case "
                                f"{case.id})") from None
        checked[key] = sc
        if not sc.cosim:
            raise ScenarioError(file, "scenario", f"{study.scenario} has no [road]: a study "
                                "runs in SUMO")
        stations = sc.detectors.stations_m
        st = study.metrics.throughput_station_m
        if st is not None and not any(abs(s - st) < 1e-6 for s in stations):
            raise ScenarioError(file, "metrics.throughput_station_m",
                                f"{st:g} m is not an E1 station (detectors.stations_m = "
                                f"{list(stations)}; case {case.id})")
        worst = max(study.metrics.ttc_thresholds_s)
        if worst > sc.sumo.ssm_ttc_s + 1e-12:
            raise ScenarioError(file, "metrics.ttc_thresholds_s",
                                f"{worst:g} s is above sumo.ssm_ttc_s = {sc.sumo.ssm_ttc_s:g} s"
                                f": SSM records no such conflicts (case {case.id})")


# --------------------------------------------------------------------------- one case
def read_marker(case_dir: Path) -> dict | None:
    """A case's marker (case.json), or None when there is none or it is unreadable."""
    try:
        return json.loads((Path(case_dir) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _write_json(path: Path, data: dict) -> None:
    from .fileio import atomic_write

    text = json.dumps(data, indent=2, allow_nan=False, sort_keys=False) + "\n"
    atomic_write(path, lambda f: f.write(text))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _watch_parent() -> None:
    """Exit when the process that started this one dies (a killed sweep leaves no case
    running in the background)."""
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def run_case(case_dir: str | Path) -> dict:
    """Run the case described by ``case_dir/spec.json`` in this process and write its
    marker; returns the marker. A failure is recorded in the marker (``status`` failed,
    ``error`` one line; the traceback in ``error.txt``), not raised."""
    from .scenario import load
    from .variants import MetricsConfig, NativeConfig, jsonable, measure, run_variant, \
        with_study_options

    case_dir = Path(case_dir)
    spec = json.loads((case_dir / SPEC).read_text(encoding="utf-8"))
    start = time.perf_counter()
    var = spec["variant"]
    record = {"id": spec["id"], "variant": var["name"], "kind": var["kind"],
              "keys": spec["keys"], "seed": spec["seed"], "fingerprint": spec["fingerprint"],
              "status": "failed", "error": None, "host": socket.gethostname(),
              "pid": os.getpid()}
    try:
        sc = with_study_options(load(spec["scenario"], spec["overrides"]))
        native = NativeConfig(**var["native"]) if var.get("native") else None
        vr = run_variant(var["kind"], sc, case_dir, native)
        if vr.status == "interrupted":  # stopped, not failed: no marker, redone next time
            raise KeyboardInterrupt
        if vr.status != "finished":
            raise RuntimeError(f"the run {vr.status}: {vr.message}")
        m = spec["metrics"]
        metrics = measure(vr, MetricsConfig(m["throughput_station_m"],
                                            tuple(m["ttc_thresholds_s"])))
        record.update(status="finished", metrics=jsonable(metrics),
                      sumo_start_s=vr.sumo_start_s, cleared_ids=list(vr.cleared),
                      notes=jsonable(vr.notes))
        fcd = vr.sumo_dir / "fcd.xml"
        if not spec.get("keep_fcd") and fcd.exists():
            fcd.unlink()
    except Exception as exc:  # recorded; the sweep goes on
        record["error"] = _one_line(exc)
        (case_dir / ERROR_FILE).write_text(traceback.format_exc(), encoding="utf-8")
    record["wall_time_s"] = round(time.perf_counter() - start, 3)
    _write_json(case_dir / MARKER, record)  # last: the completion marker
    return record


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(CHILD_ENV)
    here = str(Path(__file__).resolve().parent.parent)  # this package, wherever it is
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if here not in paths:
        env["PYTHONPATH"] = os.pathsep.join([here] + paths)
    return env


def _command(case_dir: Path, python: str | None = None) -> list[str]:
    return [python or sys.executable, "-m", "sumo_formation.study", "run-case", str(case_dir)]


def _collect(case_dir: Path, returncode: int | None) -> dict:
    """The marker of a case whose process ended; a failed one when it wrote none."""
    rec = read_marker(case_dir)
    if rec is not None and rec.get("status") in ("finished", "failed"):
        return rec
    spec = json.loads((case_dir / SPEC).read_text(encoding="utf-8"))
    tail = ""
    with contextlib.suppress(OSError):
        lines = (case_dir / LOG).read_text(errors="replace").strip().splitlines()
        tail = f": {lines[-1].strip()}" if lines else ""
    rec = {"id": spec["id"], "variant": spec["variant"]["name"],
           "kind": spec["variant"]["kind"], "keys": spec["keys"], "seed": spec["seed"],
           "fingerprint": spec["fingerprint"], "status": "failed",
           "error": f"the case's process exited with code {returncode} before it "
                    f"finished{tail}"[:500]}
    _write_json(case_dir / MARKER, rec)
    return rec


def run_case_process(case_dir: str, python: str | None = None) -> dict:
    """Run a case in a fresh Python process and wait; returns its marker. The task a
    Dask worker runs (importable, so the cluster pickles it by reference)."""
    case_dir = Path(case_dir)
    with open(case_dir / LOG, "wb") as log:
        proc = subprocess.run(_command(case_dir, python), stdout=log, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, env=_child_env())
    return _collect(case_dir, proc.returncode)


# --------------------------------------------------------------------------- executors
def _run_local(dirs: list[Path], workers: int, done: Callable[[dict], None]) -> None:
    """At most ``workers`` case processes at a time, each case in a fresh process."""
    queue = list(dirs)
    running: dict[subprocess.Popen, tuple[Path, Any]] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                d = queue.pop(0)
                log = open(d / LOG, "wb")
                proc = subprocess.Popen(_command(d), stdout=log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, env=_child_env())
                running[proc] = (d, log)
            ended = [p for p in running if p.poll() is not None]
            if not ended:
                time.sleep(0.05)
                continue
            for p in ended:
                d, log = running.pop(p)
                log.close()
                done(_collect(d, p.returncode))
    finally:  # interrupted: stop the cases still running (they stay unfinished)
        for p, (d, log) in running.items():
            with contextlib.suppress(OSError):
                p.terminate()
        for p, (d, log) in running.items():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            log.close()


def _run_dask(dirs: list[Path], address: Any, done: Callable[[dict], None]) -> None:
    """Every case as a task of a Dask distributed cluster (``address``: a scheduler
    address, or a ``distributed`` cluster object)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise FormationError("--scheduler needs Dask distributed: pip install "
                             "'sumo-formation[dask]'") from None
    try:
        client = Client(address, timeout="30s")
    except (OSError, TimeoutError) as exc:
        raise FormationError(f"--scheduler {address}: cannot connect: {exc}") from None
    try:
        futures = {client.submit(run_case_process, str(d), pure=False): d for d in dirs}
        try:
            for fut in as_completed(futures):
                d = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # the task itself failed (worker lost, ...)
                    rec = _collect(d, None)
                    rec["error"] = f"Dask: {_one_line(exc)}"[:500]
                    _write_json(d / MARKER, rec)
                done(rec)
        except BaseException:
            client.cancel(list(futures))
            raise
    finally:
        client.close()


@contextlib.contextmanager
def _lock(out: Path):
    """One sweep at a time in an output folder."""
    path = out / ".sweep.lock"
    fh = open(path, "w")
    try:
        try:
            import fcntl

            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX: no lock
            pass
        except OSError:
            raise FormationError(f"--out {out}: another sweep is running in it") from None
        yield
    finally:
        fh.close()


@dataclass
class SweepResult:
    """What a sweep did; the tables are in ``out``."""

    out: Path
    cases: Any  # pandas DataFrame, as cases.csv
    effects: Any  # pandas DataFrame, as effects.csv
    ran: int
    skipped: int
    finished: int
    failed: int
    pending: int
    wall_time_s: float
    plots: list[Path]


def sweep(study: Study, out: str | Path, *, workers: int = 1, scheduler: Any = None,
          progress: Callable[[int, int, dict | None], None] | None = None,
          plots: bool = True) -> SweepResult:
    """Run every unfinished case of a study into ``out`` and write the tables.

    Parameters
    ----------
    study : Study
        From :func:`load_study`.
    out : path
        Output folder (created); a rerun into the same folder resumes.
    workers : int
        Local case processes at a time (ignored with ``scheduler``).
    scheduler : str or distributed cluster, optional
        Run the cases on this Dask cluster instead.
    progress : callable, optional
        ``progress(done, total, marker)`` after each case (marker None at the start).
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / CASES_DIR).mkdir(exist_ok=True)
    cases = study.cases()
    with _lock(out):
        todo, skipped = [], 0
        for case in cases:
            d = out / CASES_DIR / case.id
            fp = study.fingerprint(case)
            rec = read_marker(d)
            if rec is not None and rec.get("status") == "finished" and rec.get("fingerprint") == fp:
                skipped += 1
                continue
            if d.exists():  # unfinished, failed or stale: start afresh
                shutil.rmtree(d)
            d.mkdir(parents=True)
            _write_json(d / SPEC, {**study.spec(case), "fingerprint": fp})
            todo.append(d)
        total = len(cases)
        count = [skipped]
        if progress is not None:
            progress(skipped, total, None)

        def done(rec: dict) -> None:
            count[0] += 1
            if progress is not None:
                progress(count[0], total, rec)

        _write_json(out / "study.json", _study_json(study, None))
        if todo:
            if scheduler is not None:
                _run_dask(todo, scheduler, done)
            else:
                _run_local(todo, max(int(workers), 1), done)
        result = write_tables(study, out, plots=plots)
    result.ran, result.skipped = len(todo), skipped
    result.wall_time_s = time.perf_counter() - start
    _write_json(out / "study.json", _study_json(study, result))
    return result


def _study_json(study: Study, result: SweepResult | None) -> dict:
    from dataclasses import asdict

    data = {"name": study.name, "description": study.description,
            "study_file": str(study.source), "scenario": str(study.scenario),
            "set": list(study.overrides), "grid": {k: list(v) for k, v in study.grid},
            "seeds": list(study.seeds), "seed_key": study.seed_key,
            "variants": [v.to_dict() for v in study.variants],
            "comparisons": [list(c) for c in study.comparisons],
            "metrics": asdict(study.metrics),
            "plot_x": study.plot_x, "keep_fcd": study.keep_fcd,
            "cases": [c.id for c in study.cases()]}
    if result is not None:
        data["last_sweep"] = {"ran": result.ran, "skipped": result.skipped,
                              "finished": result.finished, "failed": result.failed,
                              "pending": result.pending,
                              "wall_time_s": round(result.wall_time_s, 3)}
    from .variants import jsonable

    return jsonable(data)


# --------------------------------------------------------------------------- tables
def case_table(study: Study, out: Path):
    """cases.csv: one row per case from its marker (``pending`` when it has none)."""
    import numpy as np
    import pandas as pd

    headline = study.metrics.headline()
    rows = []
    for case in study.cases():
        rec = read_marker(out / CASES_DIR / case.id) or {}
        status = rec.get("status", "pending")
        if status == "finished" and rec.get("fingerprint") != study.fingerprint(case):
            status = "stale"
        m = rec.get("metrics") or {}
        row = {"case_id": case.id, "variant": case.variant.name, "kind": case.variant.kind}
        row.update({k: _cell_value(v) for k, v in case.keys})
        row["seed"] = case.seed
        row["status"] = status
        for name in headline:
            val = m.get(name) if status == "finished" else None
            row[name] = np.nan if val is None else val
        for name in INFO_COLUMNS:
            val = m.get(name) if status == "finished" else None
            row[name] = (val[:16] if name == "warmup_sha" and val else
                         (np.nan if val is None else val))
        row["error"] = rec.get("error") or "" if status == "failed" else ""
        row["run_dir"] = f"{CASES_DIR}/{case.id}"
        rows.append(row)
    return pd.DataFrame(rows)


def _cell_value(value: Any) -> Any:
    return _fmt_value(value) if isinstance(value, (list, tuple, dict)) else value


def effect_table(study: Study, cases):
    """effects.csv: per grid cell, variant, baseline and headline metric, the paired
    differences (variant minus baseline, same seed, same warm-up) over the seeds: their
    mean, standard deviation and 95 % confidence interval (Student's t, n - 1 degrees of
    freedom; NaN for n < 2), with both means and n."""
    import numpy as np
    import pandas as pd
    from scipy import stats

    keys = study.grid_keys
    headline = study.metrics.headline()
    ok = cases[cases.status == "finished"]
    rows = []
    cells = [tuple(_cell_value(v) for v in vals)
             for vals in itertools.product(*[vals for _, vals in study.grid])]
    for cell in cells:
        sel = ok
        for k, v in zip(keys, cell):
            sel = sel[sel[k] == v]
        for name, base in study.comparisons:
            b = sel[sel.variant == base].set_index("seed")
            x = sel[sel.variant == name].set_index("seed")
            seeds = [s for s in study.seeds if s in b.index and s in x.index]
            paired = [s for s in seeds if b.at[s, "warmup_sha"] == x.at[s, "warmup_sha"]]
            for metric in headline:
                bv = b.loc[paired, metric].astype(float) if paired else pd.Series(dtype=float)
                xv = x.loc[paired, metric].astype(float) if paired else pd.Series(dtype=float)
                good = np.isfinite(bv.to_numpy()) & np.isfinite(xv.to_numpy())
                if not good.any():
                    continue
                d = xv.to_numpy()[good] - bv.to_numpy()[good]
                n = int(d.size)
                mean = float(d.mean())
                sd = float(d.std(ddof=1)) if n > 1 else math.nan
                half = (float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
                        if n > 1 else math.nan)
                row = dict(zip(keys, cell))
                row.update({"variant": name, "baseline": base, "metric": metric, "n": n,
                            "baseline_mean": float(bv.to_numpy()[good].mean()),
                            "variant_mean": float(xv.to_numpy()[good].mean()),
                            "diff_mean": mean, "diff_sd": sd,
                            "ci95_low": mean - half, "ci95_high": mean + half,
                            "unpaired": len(seeds) - len(paired)})
                rows.append(row)
    cols = keys + ["variant", "baseline", "metric", "n", "baseline_mean", "variant_mean",
                   "diff_mean", "diff_sd", "ci95_low", "ci95_high", "unpaired"]
    return pd.DataFrame(rows, columns=cols)


def write_tables(study: Study, out: str | Path, plots: bool = True) -> SweepResult:
    """Write cases.csv, effects.csv and the plots from the markers in ``out``."""
    from .fileio import atomic_write

    out = Path(out)
    cases = case_table(study, out)
    effects = effect_table(study, cases)
    atomic_write(out / "cases.csv", lambda f: cases.to_csv(f, index=False))
    atomic_write(out / "effects.csv", lambda f: effects.to_csv(f, index=False))
    paths = plot_study(study, cases, effects, out / "plots") if plots else []
    counts = cases.status.value_counts()
    return SweepResult(out, cases, effects, 0, 0, int(counts.get("finished", 0)),
                       int(counts.get("failed", 0)),
                       int(len(cases) - counts.get("finished", 0) - counts.get("failed", 0)),
                       0.0, paths)


# --------------------------------------------------------------------------- plots
def _mean_ci(values) -> tuple[float, float]:
    import numpy as np
    from scipy import stats

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), math.nan
    half = float(stats.t.ppf(0.975, v.size - 1)) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return float(v.mean()), half


def _axis_values(study: Study) -> tuple[list, bool]:
    vals = list(dict(study.grid)[study.plot_x]) if study.plot_x else [None]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
    return [_cell_value(v) for v in vals], numeric


def _series(study: Study, frame, by: str):
    """(label, sub-frame) per value of ``by`` and combination of the other grid keys."""
    others = [k for k in study.grid_keys if k != study.plot_x]
    combos = list(itertools.product(*[dict(study.grid)[k] for k in others])) or [()]
    names = ([v.name for v in study.variants] if by == "variant" else list(frame[by].unique()))
    for name in names:
        sub = frame[frame[by] == name]
        for combo in combos:
            s = sub
            for k, v in zip(others, combo):
                s = s[s[k] == _cell_value(v)]
            if not len(s):
                continue
            extra = ", ".join(f"{k.rsplit('.', 1)[-1]}={_fmt_value(v)}"
                              for k, v in zip(others, combo))
            yield (f"{name} ({extra})" if extra else name), s


def plot_study(study: Study, cases, effects, folder: Path) -> list[Path]:
    """One PNG per headline metric against ``plot_x``, a line per variant (mean over the
    seeds, 95 % t interval as error bars), and per baseline one PNG of the paired effects
    (difference against the baseline, mean and 95 % interval) of every metric."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .fileio import atomic_save
    from .variants import UNITS

    folder.mkdir(parents=True, exist_ok=True)
    xs, numeric = _axis_values(study)
    pos = {x: (float(x) if numeric else i) for i, x in enumerate(xs)}
    xlabel = study.plot_x or ""
    ok = cases[cases.status == "finished"]
    paths = []

    def unit(metric: str) -> str:
        u = UNITS.get(metric, "")
        return f"{metric} [{u}]" if u else metric

    def save(fig, name: str) -> None:
        path = folder / name
        atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
        paths.append(path)

    def style_x(ax) -> None:
        ax.set_xlabel(xlabel)
        if not numeric:
            ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        else:
            ax.set_xticks([float(x) for x in xs])
        ax.grid(True, alpha=0.3)

    n_series = max(len(list(_series(study, ok, "variant"))), 1)
    span = (max(pos.values()) - min(pos.values())) if len(pos) > 1 else 1.0
    step = (0.012 if numeric else 0.04) * (span or 1.0)

    def dodge(i: int) -> float:  # side by side, so that the error bars stay readable
        return (i - (n_series - 1) / 2) * step

    for metric in study.metrics.headline():
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        drawn = 0
        for i, (label, s) in enumerate(_series(study, ok, "variant")):
            pts = []
            for x in xs:
                vals = s[s[study.plot_x] == x][metric] if study.plot_x else s[metric]
                mean, half = _mean_ci(vals)
                if np.isfinite(mean):
                    pts.append((pos[x] + dodge(i), mean, half))
            if not pts:
                continue
            px, py, pe = zip(*pts)
            ax.errorbar(px, py, yerr=[0 if not np.isfinite(e) else e for e in pe],
                        marker="o", capsize=4, label=label)
            drawn += 1
        ax.set_ylabel(unit(metric))
        ax.set_title(f"{study.name}: {metric} (mean, 95 % CI over seeds)", fontsize=10)
        style_x(ax)
        if drawn:
            ax.legend(fontsize=8)
        save(fig, f"{_UNSAFE.sub('_', metric)}.png")

    for base in dict.fromkeys(b for _, b in study.comparisons):
        eff = effects[effects.baseline == base]
        metrics = [m for m in study.metrics.headline() if m in set(eff.metric)]
        if not metrics:
            continue
        ncol = 3
        nrow = math.ceil(len(metrics) / ncol)
        fig = Figure(figsize=(4.2 * ncol, 3.2 * nrow), layout="constrained")
        FigureCanvasAgg(fig)
        for i, metric in enumerate(metrics):
            ax = fig.add_subplot(nrow, ncol, i + 1)
            em = eff[eff.metric == metric]
            for j, (label, s) in enumerate(_series(study, em, "variant")):
                pts = [(pos[x] + dodge(j), r.diff_mean, (r.ci95_high - r.diff_mean))
                       for x in xs for r in (s[s[study.plot_x] == x] if study.plot_x else s)
                       .itertuples()]
                if not pts:
                    continue
                px, py, pe = zip(*pts)
                ax.errorbar(px, py, yerr=[0 if not np.isfinite(e) else e for e in pe],
                            marker="o", capsize=3, label=label)
            ax.axhline(0.0, color="0.3", lw=0.8)
            ax.set_ylabel(f"diff {unit(metric)}", fontsize=8)
            style_x(ax)
            ax.legend(fontsize=7)
        fig.suptitle(f"{study.name}: paired difference against {base} (mean, 95 % CI)",
                     fontsize=10)
        save(fig, f"effects-vs-{_UNSAFE.sub('_', base)}.png")
    return paths


# --------------------------------------------------------------------------- report
REPORT_BEGIN, REPORT_END = "<!-- study:begin -->", "<!-- study:end -->"


def _num(x: float, nd: int) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _digits(metric: str) -> int:
    return 0 if metric in ("throughput_vph", "bg_time_loss_s") else \
        2 if metric in ("bg_mean_speed_mps", "tracking_rms_m", "bg_time_loss_per_veh_s") else 1


def report(study: Study, out: str | Path) -> str:
    """Markdown of a finished sweep: the levels (mean over seeds per cell and variant) and
    the effects (paired differences with 95 % intervals) of the headline metrics."""
    import pandas as pd

    out = Path(out)
    cases = pd.read_csv(out / "cases.csv", keep_default_na=True)
    effects = pd.read_csv(out / "effects.csv")
    keys = study.grid_keys
    headline = study.metrics.headline()
    ok = cases[cases.status == "finished"]
    short = {m: m for m in headline}
    lines = [f"Study `{study.name}`: {len(cases)} cases, {int((cases.status == 'finished').sum())} "
             f"finished; seeds {', '.join(map(str, study.seeds))}.", "",
             "Levels (mean over the seeds):", "",
             "| " + " | ".join(keys + ["variant"] + [short[m] for m in headline]) + " |",
             "| " + " | ".join(["---"] * (len(keys) + 1 + len(headline))) + " |"]
    for vals in itertools.product(*[v for _, v in study.grid]):
        cell = ok
        for k, v in zip(keys, vals):
            cell = cell[cell[k] == _cell_value(v)]
        for var in study.variants:
            sub = cell[cell.variant == var.name]
            if not len(sub):
                continue
            means = [_num(float(sub[m].mean()), _digits(m)) if sub[m].notna().any() else "n/a"
                     for m in headline]
            lines.append("| " + " | ".join([_fmt_value(v) for v in vals] + [var.name] + means)
                         + " |")
    eff_metrics = [m for m in headline if m in set(effects.metric)]
    lines += ["", "Effects (variant minus baseline, paired by seed: mean [95 % CI], n = "
              f"{len(study.seeds)} unless noted):", "",
              "| " + " | ".join(keys + ["variant - baseline"] + eff_metrics) + " |",
              "| " + " | ".join(["---"] * (len(keys) + 1 + len(eff_metrics))) + " |"]
    for name, base in study.comparisons:
        for vals in itertools.product(*[v for _, v in study.grid]):
            sel = effects[(effects.variant == name) & (effects.baseline == base)]
            for k, v in zip(keys, vals):
                sel = sel[sel[k] == _cell_value(v)]
            if not len(sel):
                continue
            cells = []
            for m in eff_metrics:
                r = sel[sel.metric == m]
                if not len(r):
                    cells.append("")
                    continue
                r = r.iloc[0]
                nd = _digits(m)
                txt = (f"{r.diff_mean:+.{nd}f} [{_num(r.ci95_low, nd)}, {_num(r.ci95_high, nd)}]")
                if int(r.n) != len(study.seeds):
                    txt += f" (n={int(r.n)})"
                cells.append(txt)
            lines.append("| " + " | ".join([_fmt_value(v) for v in vals] + [f"{name} - {base}"]
                                           + cells) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- command line
def sweep_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation sweep`` (shared with ``python -m
    sumo_formation.study sweep``)."""
    p.add_argument("study", metavar="STUDY", help="study file (TOML), e.g. "
                   "scenarios/study-switch-impact.toml")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder; rerunning into it resumes (finished cases are skipped)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="cases run at a time on this machine, each in its own process "
                   "(default: the number of CPUs)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the cases on a Dask distributed cluster, e.g. "
                   "tcp://127.0.0.1:8786 (DIR must be shared with its workers)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a scenario key in every case "
                   "(repeatable), e.g. --set simulation.duration_s=20")
    p.add_argument("--no-plots", action="store_true", help="write the tables only")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sumo-formation sweep``: exit 0 when every case finished, 1 when some failed,
    2 on a bad study file, 130 when interrupted (rerun to resume)."""
    from .cli import Progress

    study = load_study(args.study, args.overrides)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"sumo-formation: error: --out {out}: exists and is not a folder",
              file=sys.stderr)
        return EXIT_USAGE
    if args.workers is not None and args.workers < 1:
        print(f"sumo-formation: error: --workers must be >= 1, got {args.workers}",
              file=sys.stderr)
        return EXIT_USAGE
    workers = args.workers or os.cpu_count() or 1
    quiet = getattr(args, "quiet", False)
    bar = Progress(study.name, enabled=not quiet and sys.stderr.isatty())
    failed: list[str] = []

    def progress(done: int, total: int, rec: dict | None) -> None:
        if rec is not None and rec.get("status") == "failed":
            failed.append(rec["id"])
            if bar.enabled:
                bar.stream.write("\n")
            print(f"sumo-formation: case {rec['id']} failed: {rec.get('error')}",
                  file=sys.stderr)
        bar.label = f"{study.name} {done}/{total} cases" + (f", {len(failed)} failed"
                                                            if failed else "")
        bar(done / total if total else 1.0)

    try:
        res = sweep(study, out, workers=workers, scheduler=args.scheduler, progress=progress,
                    plots=not getattr(args, "no_plots", False))
    except KeyboardInterrupt:
        bar.close()
        with contextlib.suppress(Exception):
            write_tables(study, out, plots=False)
        print(f"sumo-formation: interrupted; rerun the same command to resume "
              f"(finished cases are kept in {out}/{CASES_DIR})", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        bar.close()
    if not quiet:
        where = (f"Dask at {args.scheduler}" if args.scheduler
                 else f"{workers} local process{'es' if workers != 1 else ''}")
        print(f"{study.name}: {len(res.cases)} cases: {res.finished} finished, "
              f"{res.failed} failed, {res.pending} pending ({res.ran} run now on {where}, "
              f"{res.skipped} already finished) in {res.wall_time_s:.1f} s")
        print(f"  wrote {out}/cases.csv, {out}/effects.csv"
              + (f", {len(res.plots)} plots in {out}/plots/" if res.plots else "")
              + f", run folders in {out}/{CASES_DIR}/")
    return EXIT_OK if res.failed == 0 and res.pending == 0 else EXIT_FAILED


def _sigterm(signum, frame):  # pragma: no cover - exercised in a subprocess test
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """``python -m sumo_formation.study sweep ...`` (as ``sumo-formation sweep``) and the
    internal ``run-case CASE_DIR`` (one case in this process)."""
    p = argparse.ArgumentParser(prog="python -m sumo_formation.study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    sweep_arguments(sub.add_parser("sweep", help="run a study"))
    rep = sub.add_parser("report", help="Markdown tables of a finished sweep")
    rep.add_argument("study", metavar="STUDY")
    rep.add_argument("--out", required=True, metavar="DIR", help="the sweep's output folder")
    rep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    rep.add_argument("--write", type=Path, metavar="FILE", help="replace the block between "
                     f"{REPORT_BEGIN} and {REPORT_END} in FILE")
    rc = sub.add_parser("run-case", help="run one prepared case (internal)")
    rc.add_argument("case_dir")
    args = p.parse_args(argv)
    if args.command == "report":
        text = report(load_study(args.study, args.overrides), args.out)
        print(text)
        if args.write is not None:
            doc = args.write.read_text(encoding="utf-8")
            head, rest = doc.split(REPORT_BEGIN, 1)
            _, tail = rest.split(REPORT_END, 1)
            args.write.write_text(f"{head}{REPORT_BEGIN}\n{text}\n{REPORT_END}{tail}",
                                  encoding="utf-8")
            print(f"wrote {args.write}", file=sys.stderr)
        return EXIT_OK
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm)  # as Ctrl-C: stop the cases, keep the rest
    if args.command == "run-case":
        _watch_parent()
        rec = run_case(args.case_dir)
        return EXIT_OK if rec["status"] in ("finished", "failed") else EXIT_FAILED
    try:
        return cmd_sweep(args)
    except FormationError as exc:
        print(f"sumo-formation: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
