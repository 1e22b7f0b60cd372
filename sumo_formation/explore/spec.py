"""An explore file: a standalone design sweep over scenario keys (:func:`load_explore`)
and the candidates it samples (:func:`sample`).

An explore file (TOML)::

    name = "explore-paper"
    scenario = "paper-standalone.toml"  # relative to this file; standalone (no SUMO)
    set = ["simulation.stream=false"]   # overrides of every candidate (as --set)
    method = "lhs"                      # "grid", "random", "lhs" (Latin hypercube) or
                                        # "oat" (one key at a time, the others as given)
    samples = 2000                      # candidates of random / lhs
    seed = 0                            # the sampler's seed
    settle_s = 10.0                     # "after settling": the measures from here on [s]
    batch = 25                          # candidates a process (or a Dask task) runs at once

    [keys]                              # the swept keys and their ranges
    "trigger.phi" = {min = 0.3, max = 3.0, log = true}
    "controller.o1" = {min = 3.0, max = 12.0}
    "controller.rbf_nodes" = {min = 5, max = 15, integer = true}
    "trigger.rule" = {values = ["dynamic", "relative"]}   # a set of values
    "trigger.rho_bar" = {min = 1.2, max = 4.0, scale = "trigger.phi"}  # 1.2 .. 4 times phi
    # grid, oat: {values = [...]} or {min, max, steps (, log)}; random / lhs: {min, max (, log,
    # integer)} or {values = [...]} (drawn uniformly); scale: the drawn value times the
    # candidate's value of an earlier key

    [reference]                         # optional: a per-vehicle figure to beat
    rate_10ms_pct = {AV1 = 95.15, AV2 = 91.86}   # gives the column rate_margin_pct

    [targets]                           # optional: the column meets_targets
    rate_margin_pct = {min = 0.0}
    err_max_m = {max = 0.02}

Every candidate is the base scenario with ``set`` and its own ``key=value`` overrides;
each is loaded and validated before anything runs (a bad range or value is reported as
one line naming the file and the key).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from ..errors import ScenarioError

METHODS = ("grid", "random", "lhs", "oat")
#: Most candidates an explore file may ask for (a grid's product included; each one's
#: scenario is loaded and validated before anything runs, a few ms each).
MAX_CANDIDATES = 200_000


@dataclass(frozen=True)
class KeyRange:
    """One swept key: a set of ``values``, or ``lo``..``hi`` (log scale, integers)."""

    key: str
    values: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    log: bool = False
    integer: bool = False
    steps: int | None = None  # grid points of a min..max range
    scale: str | None = None  # the value is this factor times the candidate's value of scale

    def grid(self) -> list:
        """The grid values of this key."""
        if self.values is not None:
            return list(self.values)
        n = self.steps
        return [self.at((i + 0.5) / n if n == 1 else i / (n - 1)) for i in range(n)]

    def at(self, u: float) -> Any:
        """The value at ``u`` in [0, 1] of the range (a set: its ``floor(u n)``-th value)."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        if self.log:
            x = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            x = self.lo + u * (self.hi - self.lo)
        if self.integer:
            return int(min(max(round(x), self.lo), self.hi))
        return float(x)


@dataclass(frozen=True)
class Candidate:
    """One point of the design space."""

    id: str
    keys: tuple[tuple[str, Any], ...]
    overrides: tuple[str, ...]  # everything applied to the base scenario, in order
    marker: str = ""  # '' for a sampled candidate; 'paper', 'preset:<name>' for the markers

    @property
    def values(self) -> dict[str, Any]:
        return dict(self.keys)


@dataclass(frozen=True)
class ExploreSpec:
    """An explore file, validated: see the module notes."""

    name: str
    description: str
    source: Path
    scenario: Path
    overrides: tuple[str, ...]
    method: str
    samples: int
    seed: int
    settle_s: float
    batch: int
    keys: tuple[KeyRange, ...]
    reference: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    targets: tuple[tuple[str, float | None, float | None], ...] = ()  # column, min, max
    # SHA-256 of each candidate's resolved scenario, by its overrides (filled at load)
    resolved: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def key_names(self) -> list[str]:
        return [k.key for k in self.keys]

    def candidates(self) -> list[Candidate]:
        """The sampled candidates, in the order of candidates.csv."""
        rows = [scaled(self.keys, row) for row in
                sample(self.keys, self.method, self.samples, self.seed)]
        width = len(str(max(len(rows) - 1, 0)))
        out = []
        for n, row in enumerate(rows):
            keys = tuple((k, v) for k, v in zip(self.key_names, row) if v is not None)
            out.append(Candidate(f"c{n:0{width}d}", keys, self.overrides + tuple(
                f"{k}={toml_value(v)}" for k, v in keys)))
        return out

    def markers(self) -> list[Candidate]:
        """The points marked on the figures: the base scenario as given ('paper') and each
        controller preset on it ('preset:<name>', ``controller.preset=<name>``)."""
        from ..scenario import PRESETS

        out = [Candidate("paper", (), self.overrides, "paper")]
        for p in PRESETS:
            out.append(Candidate(f"preset-{p}", (), self.overrides + (f"controller.preset={p}",),
                                 f"preset:{p}"))
        return out

    def fingerprint(self, cand: Candidate) -> str:
        """SHA-256 of what a candidate's row depends on: its resolved scenario (every
        constant, whichever file, preset or override it came from), the measure settings
        and the reference figures."""
        data = {"scenario": self.resolved[cand.overrides], "settle_s": self.settle_s,
                "reference": [list(r) for r in self.reference],
                "measures": MEASURES_VERSION}
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description,
                "explore_file": str(self.source), "scenario": str(self.scenario),
                "set": list(self.overrides), "method": self.method, "samples": self.samples,
                "seed": self.seed, "settle_s": self.settle_s, "batch": self.batch,
                "keys": {k.key: ({"values": list(k.values)} if k.values is not None else
                                 {"min": k.lo, "max": k.hi, "log": k.log,
                                  "integer": k.integer, "steps": k.steps, "scale": k.scale})
                         for k in self.keys},
                "reference": {c: dict(v) for c, v in self.reference},
                "targets": {c: {"min": lo, "max": hi} for c, lo, hi in self.targets}}


#: Bumped when what a candidate measures changes (a rerun then measures every candidate).
MEASURES_VERSION = 1


def toml_value(value: Any) -> str:
    from ..study.spec import toml_value as _tv

    return _tv(value)


# ------------------------------------------------------------------------------ sampling
def scaled(keys: Iterable[KeyRange], row: tuple) -> tuple:
    """A sampled row with every ``scale`` key's factor multiplied by the value of the key
    it scales (``rho_bar`` as a multiple of ``phi``: a valid pair wherever phi lands)."""
    keys = list(keys)
    vals = dict(zip((k.key for k in keys), row))
    for k in keys:
        if k.scale is not None and vals[k.key] is not None and vals[k.scale] is not None:
            vals[k.key] = float(vals[k.key] * vals[k.scale])
    return tuple(vals[k.key] for k in keys)


def sample(keys: Iterable[KeyRange], method: str, samples: int, seed: int) -> list[tuple]:
    """The value rows of a design: ``grid`` the product of every key's grid (``samples``
    unused), ``oat`` each key's grid with every other key None (left as the scenario
    gives it), ``random`` ``samples`` independent uniform draws, ``lhs`` a Latin hypercube
    of ``samples`` rows (each key's range cut into ``samples`` strata, one draw in each,
    the strata paired at random). Seeded: the same arguments give the same rows."""
    import numpy as np

    keys = list(keys)
    if method == "grid":
        return [tuple(row) for row in itertools.product(*[k.grid() for k in keys])]
    if method == "oat":
        return [tuple(v if j == i else None for j in range(len(keys)))
                for i, k in enumerate(keys) for v in k.grid()]
    rng = np.random.default_rng(seed)
    d = len(keys)
    if method == "random":
        u = rng.random((samples, d))
    elif method == "lhs":
        u = np.empty((samples, d))
        for j in range(d):
            u[:, j] = (rng.permutation(samples) + rng.random(samples)) / samples
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return [tuple(k.at(float(u[i, j])) for j, k in enumerate(keys)) for i in range(samples)]


# ------------------------------------------------------------------------------ reading
_KNOWN = ("name", "description", "scenario", "set", "method", "samples", "seed", "settle_s",
          "batch", "keys", "reference", "targets")


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def load_explore(path: str | Path, overrides: Iterable[str] = ()) -> ExploreSpec:
    """Read and validate an explore file; ``overrides`` (``key=value``) apply to every
    candidate. Every candidate's scenario is validated here (ScenarioError naming the
    file and the key, before anything runs)."""
    from ..scenario import parse_override, read_text

    path = Path(path)
    file = str(path)
    try:
        raw = tomllib.loads(read_text(path, file, "(file)", what="explore file"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "(syntax)", f"not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(file, "(syntax)", "arrays or tables nested too deep") from None

    def fail(key: str, problem: str) -> ScenarioError:
        return ScenarioError(file, key, problem)

    for key in raw:
        if key not in _KNOWN:
            raise fail(key, f"unknown key (expected one of: {', '.join(_KNOWN)})")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise fail("name", f"must be a non-empty string, got {name!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise fail("description", "must be a string")
    base = raw.get("scenario")
    if not isinstance(base, str):
        raise fail("scenario", "is required: the base scenario file (relative to this file)")
    scenario = (path.parent / base).resolve()
    if not scenario.is_file():
        raise fail("scenario", f"no such file: {scenario}")
    fixed = raw.get("set", [])
    if not isinstance(fixed, list) or not all(isinstance(x, str) for x in fixed):
        raise fail("set", f"must be an array of 'key=value' strings, got {fixed!r}")
    for item in fixed:
        try:
            parse_override(item)
        except ScenarioError as exc:
            raise fail("set", f"{item!r}: {exc.problem}") from None
    fixed = tuple(fixed) + tuple(overrides)

    method = raw.get("method", "lhs")
    if method not in METHODS:
        raise fail("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    samples = raw.get("samples", 100)
    if (not isinstance(samples, int) or isinstance(samples, bool)
            or not 1 <= samples <= MAX_CANDIDATES):
        raise fail("samples", f"must be an integer in 1..{MAX_CANDIDATES}, got {samples!r}")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise fail("seed", f"must be an integer >= 0, got {seed!r}")
    settle = raw.get("settle_s", 10.0)
    if not _number(settle) or settle < 0:
        raise fail("settle_s", f"must be a time >= 0 [s], got {settle!r}")
    batch = raw.get("batch", 25)
    if not isinstance(batch, int) or isinstance(batch, bool) or not 1 <= batch <= 10_000:
        raise fail("batch", f"must be an integer in 1..10000, got {batch!r}")

    keys_raw = raw.get("keys")
    if not isinstance(keys_raw, dict) or not keys_raw:
        raise fail("keys", "is required: a table of swept scenario keys and their ranges")
    before: dict[str, KeyRange] = {}
    for k, v in _flatten_keys(keys_raw):
        before[k] = _key_range(file, k, v, method, before)
    keys = list(before.values())
    sizes = [len(k.values) if k.values is not None else k.steps or 0 for k in keys]
    total = (math.prod(sizes) if method == "grid" else
             sum(sizes) if method == "oat" else samples)
    if total > MAX_CANDIDATES:
        raise fail("keys", f"the grid has {total} candidates, more than {MAX_CANDIDATES}")

    reference = []
    ref_raw = raw.get("reference", {})
    if not isinstance(ref_raw, dict):
        raise fail("reference", "must be a table")
    for col, table in ref_raw.items():
        if col != "rate_10ms_pct":
            raise fail(f"reference.{col}", "unknown key (expected rate_10ms_pct)")
        if not isinstance(table, dict) or not table or not all(_number(v) for v in table.values()):
            raise fail(f"reference.{col}", "must be a table of vehicle id = number")
        reference.append((col, tuple((str(k), float(v)) for k, v in table.items())))

    targets = []
    tg_raw = raw.get("targets", {})
    if not isinstance(tg_raw, dict):
        raise fail("targets", "must be a table")
    from .measure import COLUMNS_DOC

    for col, table in tg_raw.items():
        where = f"targets.{col}"
        if col not in COLUMNS_DOC and not col.startswith(("rate_", "err_")):
            raise fail(where, "not a column of candidates.csv (e.g. "
                       f"{', '.join(list(COLUMNS_DOC)[:6])})")
        if (not isinstance(table, dict) or not table or set(table) - {"min", "max"}
                or not all(_number(v) for v in table.values())):
            raise fail(where, "must be a table {min = number} and / or {max = number}")
        targets.append((col, table.get("min"), table.get("max")))

    spec = ExploreSpec(name, description, path.resolve(), scenario, fixed, method, samples,
                       seed, float(settle), batch, tuple(keys), tuple(reference),
                       tuple(targets))
    _check(spec, file)
    return spec


def _flatten_keys(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """``keys`` as (dotted key, range table): a table holding a range key is a range."""
    out = []
    for key, val in table.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(val, dict) and not ({"values", "min", "max"} & set(val)):
            out += _flatten_keys(val, full)
        else:
            out.append((full, val))
    return out


def _key_range(file: str, key: str, table: Any, method: str,
               before: dict[str, KeyRange]) -> KeyRange:
    where = f"keys.{key}"

    def fail(problem: str) -> ScenarioError:
        return ScenarioError(file, where, problem)

    if not isinstance(table, dict):
        raise fail(f"must be a range {{min, max}} or a set {{values = [...]}}, got {table!r}")
    allowed = ({"values"} if "values" in table
               else {"min", "max", "log", "integer", "steps", "scale"})
    for k in table:
        if k not in allowed:
            raise fail(f"unknown key {k!r} (a range: min, max, log, integer, steps, scale; "
                       "a set: values)")
    if "values" in table:
        vals = table["values"]
        if not isinstance(vals, list) or not vals:
            raise fail(f"values must be a non-empty array, got {vals!r}")
        if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
            raise fail(f"values must not repeat a value, got {vals!r}")
        return KeyRange(key, values=tuple(vals))
    lo, hi = table.get("min"), table.get("max")
    if not _number(lo) or not _number(hi):
        raise fail(f"min and max must be finite numbers, got min = {lo!r}, max = {hi!r}")
    if hi < lo:
        raise fail(f"max must be >= min, got min = {lo!r}, max = {hi!r}")
    log, integer = table.get("log", False), table.get("integer", False)
    if not isinstance(log, bool) or not isinstance(integer, bool):
        raise fail("log and integer must be true or false")
    if log and lo <= 0:
        raise fail(f"a log range needs min > 0, got {lo!r}")
    steps = table.get("steps")
    if method in ("grid", "oat"):
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
            raise fail(f"a {method} range needs steps = an integer >= 1, got {steps!r}")
        if steps > MAX_CANDIDATES:  # before its values are listed (MemoryError at 1e9)
            raise fail(f"steps = {steps} gives more than {MAX_CANDIDATES} candidates")
    elif steps is not None:
        raise fail(f"steps is for method = \"grid\" or \"oat\" (method is {method!r})")
    if integer and math.ceil(lo) > math.floor(hi):
        raise fail(f"holds no integer between min = {lo!r} and max = {hi!r}")
    scale = table.get("scale")
    if scale is not None:
        if not isinstance(scale, str) or scale not in before or before[scale].values is not None:
            raise fail(f"scale must name a numeric range key given before this one (of: "
                       f"{', '.join(k for k, r in before.items() if r.values is None) or 'none'})"
                       f", got {scale!r}")
        if integer:
            raise fail("a scaled key cannot be integer")
        if method == "oat":
            raise fail("a scaled key needs the key it scales in the same candidate: not "
                       "with method = \"oat\"")
    return KeyRange(key, lo=float(lo), hi=float(hi), log=log, integer=integer, steps=steps,
                    scale=scale)


def _check(spec: ExploreSpec, file: str) -> None:
    """Every candidate's scenario (and the markers') loads: the first error names the
    candidate; each one's resolved scenario is hashed into ``spec.resolved``. The scenario
    runs standalone (a [road] is not used)."""
    from ..fileio import jsonable as _jsonable
    from ..scenario import load

    for cand in spec.markers() + spec.candidates():
        if cand.overrides in spec.resolved:
            continue
        try:
            sc = load(spec.scenario, list(cand.overrides))
            text = json.dumps(_jsonable(sc.to_dict()), sort_keys=True, default=str)
            spec.resolved[cand.overrides] = hashlib.sha256(text.encode()).hexdigest()
        except ScenarioError as exc:
            what = (f"candidate {cand.id}: " + ", ".join(f"{k} = {v!r}" for k, v in cand.keys)
                    if cand.keys else f"marker {cand.id}")
            raise ScenarioError(exc.file, exc.key, f"{exc.problem} (explore file {file}, "
                                f"{what})") from None
