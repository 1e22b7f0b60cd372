"""A study file: its model (:class:`Study`, :class:`Variant`, :class:`Case`), reading and
validating it (:func:`load_study`) and the cases it enumerates.

A study file (TOML) names a base scenario, a grid over any scenario keys, the seeds, and
the variants (:mod:`sumo_formation.study.variants`: ``background``, ``native``,
``formation``)::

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

A :class:`Selection` (the command line's ``--seeds``, ``--grid`` and ``--variants``,
:func:`parse_selection`) narrows or changes a study when it is loaded
(``load_study(path, select=...)``): ``seeds`` replaces the seeds; each ``grid`` key replaces
that key's values, or, a scenario key the study does not sweep, adds it as a new grid key
(after the study's own); ``variants`` keeps those variants (in the study's order) and the
comparisons between them (:attr:`Study.dropped` lists the others).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from ..errors import FormationError, ScenarioError
from ..scenario.bounds import MAX_SEED

#: Most seeds of a study (a count or a list): each seed is a case per cell and variant.
MAX_STUDY_SEEDS = 10_000


@dataclass(frozen=True)
class Variant:
    """One variant of a study: a name, its kind and its settings."""

    name: str
    kind: str  # study.variants.KINDS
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
    metrics: Any  # study.metrics.MetricsConfig
    plot_x: str | None
    keep_fcd: bool = False
    seed_key: str = "simulation.seed"
    selection: "Selection | None" = None  # what the command line narrowed (None: the file)
    dropped: tuple[tuple[str, str], ...] = ()  # comparisons of variants the selection dropped
    _cases: tuple[Case, ...] = field(default=(), compare=False, repr=False)

    @property
    def grid_keys(self) -> list[str]:
        return [k for k, _ in self.grid]

    def cases(self) -> list[Case]:
        """Every case, cell by cell, then seed, then variant (the order of cases.csv)."""
        return list(self._cases)

    def with_seeds(self, seeds: Iterable[int]) -> "Study":
        """The study on those of its seeds that are in ``seeds`` (same order, same cases)."""
        from dataclasses import replace

        keep = set(seeds)
        return replace(self, seeds=tuple(s for s in self.seeds if s in keep),
                       _cases=tuple(c for c in self._cases if c.seed in keep))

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

        from ..fileio import jsonable as _jsonable
        from ..sumo.checks import load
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


def _anchored(item: str, folder: Path, file: str) -> str:
    """A study file's ``key=value`` with a relative file name (the scenario's path keys)
    made absolute against the study file's ``folder``, as a scenario file's are
    (scenario.files._resolve_paths); other items as they are."""
    from ..scenario import parse_override
    from ..scenario.files import PATH_KEYS, _resolve_paths, table_at

    key, value = parse_override(item)
    section, _, name = key.rpartition(".")
    if (section, name) not in PATH_KEYS:
        return item
    raw: dict = {name: value}
    for part in reversed(section.split(".")):
        raw = {part: raw}
    _resolve_paths(raw, folder, file)
    return f"{key}={toml_value(table_at(raw, section)[name])}"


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


def fmt_value(value: Any) -> str:
    """A grid value as it reads in case ids, tables and plot labels."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "+".join(fmt_value(v) for v in value)
    return str(value)


# --------------------------------------------------------------------------- selection
@dataclass(frozen=True)
class Selection:
    """What ``sweep STUDY --seeds ... --grid ... --variants ...`` keeps of a study (see the
    module notes); None / empty: the study file's own. Recorded in ``study.json``
    (:meth:`to_dict`) so that ``report`` and ``plot`` read the study as it was run."""

    seeds: tuple[int, ...] | None = None
    grid: tuple[tuple[str, tuple], ...] = ()
    variants: tuple[str, ...] | None = None

    def __bool__(self) -> bool:
        return self.seeds is not None or bool(self.grid) or self.variants is not None

    def to_dict(self) -> dict:
        return {"seeds": None if self.seeds is None else list(self.seeds),
                "grid": {k: list(v) for k, v in self.grid},
                "variants": None if self.variants is None else list(self.variants)}

    @classmethod
    def from_dict(cls, data: dict) -> "Selection":
        seeds, variants = data.get("seeds"), data.get("variants")
        return cls(None if seeds is None else tuple(seeds),
                   tuple((k, tuple(v)) for k, v in (data.get("grid") or {}).items()),
                   None if variants is None else tuple(variants))

    def describe(self) -> str:
        """One line: ``seeds 0; traffic.demand_vph = 1600; variants background, formation``."""
        parts = []
        if self.seeds is not None:
            parts.append("seeds " + ", ".join(map(str, self.seeds)))
        parts += [f"{k} = {', '.join(fmt_value(v) for v in vals)}" for k, vals in self.grid]
        if self.variants is not None:
            parts.append("variants " + ", ".join(self.variants))
        return "; ".join(parts)


def _option_error(option: str, problem: str) -> FormationError:
    return FormationError(f"{option}: {problem}")


def _split_list(option: str, text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if not text.strip():
        raise _option_error(option, f"an empty list; give one or more {what}, separated "
                            "by commas")
    if "" in items:
        raise _option_error(option, f"{text!r} has an empty item; give {what} separated by "
                            "single commas")
    dup = next((t for i, t in enumerate(items) if t in items[:i]), None)
    if dup is not None:
        raise _option_error(option, f"{dup!r} is given twice")
    return items


def _split_top(option: str, text: str) -> list[str]:
    """``text`` split at the commas outside quotes, brackets and braces."""
    items, depth, quote, start = [], 0, "", 0
    for i, c in enumerate(text):
        if quote:
            if c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            items.append(text[start:i].strip())
            start = i + 1
    items.append(text[start:].strip())
    if "" in items:
        raise _option_error(option, f"{text!r} has an empty item; give values separated by "
                            "single commas")
    return items


def _grid_values(option: str, text: str) -> tuple:
    """``v1,v2,...`` as TOML values: the whole as the items of a TOML array (so that
    ``[1, 2],[3, 4]`` or ``"a,b"`` read as TOML reads them), else item by item, each a
    TOML value or, when it is none, a string (as ``--set`` reads a value)."""
    if not text.strip():
        raise _option_error(option, "no values; give one or more, separated by commas")
    try:
        values = tomllib.loads(f"v = [{text}]")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        values = []
        for item in _split_top(option, text):
            try:
                values.append(tomllib.loads(f"v = {item}")["v"])
            except (tomllib.TOMLDecodeError, RecursionError):
                values.append(item)
    if not values:
        raise _option_error(option, "no values; give one or more, separated by commas")
    if _too_deep({"v": values}) is not None:
        raise _option_error(option, f"values nested deeper than {MAX_NESTING - 1} levels, "
                            "more than any study needs")
    if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
        raise _option_error(option, f"repeats a value ({text})")
    return tuple(values)


def parse_selection(seeds: str | None = None, grid: Iterable[str] = (),
                    variants: str | None = None) -> Selection:
    """The command line's ``--seeds 0,1``, ``--grid KEY=V1,V2`` (repeatable) and
    ``--variants a,b`` as a :class:`Selection`; what is wrong with their text as a
    one-line :class:`~sumo_formation.errors.FormationError` naming the option (whether
    the keys and variants exist is checked by :func:`load_study`)."""
    seed_list = None
    if seeds is not None:
        seed_list = []
        for item in _split_list("--seeds", seeds, "seeds (integers >= 0)"):
            if not item.isdigit() or not item.isascii():
                raise _option_error("--seeds", f"{item!r} is not a seed (an integer >= 0)")
            if len(item) > 10 or int(item) > MAX_SEED:
                raise _option_error("--seeds", f"{item} is above the largest seed SUMO "
                                    f"takes ({MAX_SEED})")
            seed_list.append(int(item))
        if len(set(seed_list)) != len(seed_list):
            raise _option_error("--seeds", f"{seeds!r} repeats a seed")
    cells: list[tuple[str, tuple]] = []
    for item in grid:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise _option_error("--grid", f"{item!r}: expected KEY=V1,V2,... (a scenario key "
                                "and its values), e.g. traffic.demand_vph=800,1600")
        if any(k == key for k, _ in cells):
            raise _option_error(f"--grid {key}", "given twice; give all its values in one "
                                f"--grid {key}=V1,V2,...")
        cells.append((key, _grid_values(f"--grid {key}", text)))
    var_list = None
    if variants is not None:
        var_list = tuple(_split_list("--variants", variants, "variant names"))
    return Selection(None if seed_list is None else tuple(seed_list), tuple(cells), var_list)


def _scenario_value(sc: Any, key: str) -> Any:
    """The value at a dotted scenario key of a loaded scenario (``to_dict``), or None when
    it is not found there (the dict flattens some tables)."""
    node: Any = sc.to_dict()
    for part in key.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, (list, tuple)) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return node


def _select_grid(grid: list[tuple[str, tuple]], select: Selection, scenario: Path,
                 fixed: tuple[str, ...], seed_key: str) -> list[tuple[str, tuple]]:
    """The study's grid with the selection's keys: a key the study sweeps gets the given
    values (a number equal to one of the study's values is that value, so that 1600
    names the case 1600.0 names), any other is added after them. Every value is checked
    against the base scenario here, so that a bad one is reported as ``--grid KEY``."""
    from ..sumo.checks import load

    out = list(grid)
    own = dict(grid)
    base = None
    for key, values in select.grid:
        option = f"--grid {key}"
        if key == seed_key:
            raise _option_error(option, "the seed is set by --seeds")
        if key in own:
            study_vals = own[key]
            floats = all(isinstance(v, float) for v in study_vals)
        else:
            if base is None:
                base = load(scenario, list(fixed))
            current = _scenario_value(base, key)
            floats = isinstance(current, float)
            study_vals = ()

        def typed(v: Any) -> Any:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                same = [s for s in study_vals if isinstance(s, (int, float))
                        and not isinstance(s, bool) and s == v]
                if same:
                    return same[0]
                if floats and isinstance(v, int):
                    return float(v)
            return v

        values = tuple(typed(v) for v in values)
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise _option_error(option, "repeats a value")
        for v in values:
            try:
                load(scenario, [*fixed, f"{key}={toml_value(v)}"])
            except ScenarioError as exc:
                problem = exc.problem.removesuffix(" (from --set)")
                if exc.key == key or exc.key.startswith(key + "."):
                    if problem.startswith("unknown key"):
                        raise _option_error(option, problem.replace(
                            "unknown key", f"not a key of the scenario {scenario.name}", 1)
                            ) from None
                    raise _option_error(f"{option}={fmt_value(v)}", problem) from None
                raise
        if key in own:
            out = [(k, values if k == key else vals) for k, vals in out]
        else:
            out.append((key, values))
    return out


#: What a case id or file name may not hold (replaced by ``_``).
UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def case_id(variant: str, keys: Iterable[tuple[str, Any]], seed: int,
            short_names: dict[str, str]) -> str:
    """Deterministic, readable case id: ``<variant>__<key>-<value>...__seed-<n>``."""
    parts = [variant] + [f"{short_names[k]}-{fmt_value(v)}" for k, v in keys] + [f"seed-{seed}"]
    return UNSAFE.sub("_", "__".join(parts))


#: Deepest nesting of arrays and tables in a study file (the bundled one: 3). Deeper
#: data is refused before anything walks it (its repr or its flattening would recurse).
MAX_NESTING = 16


def _too_deep(raw: dict) -> str | None:
    """The dotted key of the first value nested deeper than MAX_NESTING, None when there
    is none (walked without recursion)."""
    stack = [(raw, "", 1)]
    while stack:
        node, key, depth = stack.pop()
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in items:
            if isinstance(v, (dict, list)):
                where = f"{key}.{k}" if key else str(k)
                if depth >= MAX_NESTING:
                    return where.split(".")[0] if len(where) > 80 else where
                stack.append((v, where, depth + 1))
    return None


def load_study(path: str | Path, overrides: Iterable[str] = (),
               select: Selection | None = None) -> Study:
    """Read and validate a study file; ``overrides`` (``key=value``) apply to every case;
    ``select`` narrows or changes its seeds, grid and variants (the module notes; what
    does not fit the study is a one-line FormationError naming the option).

    Every case's scenario is loaded and validated here, so that a bad grid value or
    override is reported (as a one-line :class:`~sumo_formation.errors.ScenarioError`)
    before anything runs.
    """
    from ..scenario import parse_override, read_text
    from .metrics import MetricsConfig
    from .variants import KINDS, NativeConfig

    path = Path(path)
    file = str(path)
    try:
        raw = tomllib.loads(read_text(path, file, "(file)", what="study"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "(syntax)", f"not valid TOML: {exc}") from None
    except RecursionError:  # tomllib on arrays or inline tables nested thousands deep
        raise ScenarioError(file, "(syntax)", f"arrays or tables nested deeper than "
                            f"{MAX_NESTING}, more than any study needs") from None
    if (deep := _too_deep(raw)) is not None:
        raise ScenarioError(file, deep, f"arrays or tables nested deeper than {MAX_NESTING}, "
                            "more than any study needs")

    def fail(key: str, problem: str) -> ScenarioError:
        return ScenarioError(file, key, problem)

    known = {"name", "description", "scenario", "set", "seeds", "seed_key", "baseline",
             "comparisons", "plot_x", "keep_fcd", "grid", "variants", "metrics"}
    for key in raw:
        if key not in known:
            raise fail(key, f"unknown key (expected one of: {', '.join(sorted(known))})")
    name = raw.get("name", path.stem)
    description = raw.get("description", "")
    if not isinstance(name, str) or not name or UNSAFE.search(name):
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

    # the study file's own file names are relative to it; those of --set to the working
    # folder (scenario.load resolves them)
    fixed = tuple(_anchored(item, path.parent, file)
                  for item in str_list("set", raw.get("set", []))) + tuple(overrides)

    seeds_raw = raw.get("seeds", [0])
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if not 1 <= seeds_raw <= MAX_STUDY_SEEDS:
            raise fail("seeds", f"a count must be in 1..{MAX_STUDY_SEEDS}, got {seeds_raw}")
        seeds = tuple(range(seeds_raw))
    elif (isinstance(seeds_raw, list) and seeds_raw
          and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_raw)):
        seeds = tuple(seeds_raw)
        if len(set(seeds)) != len(seeds):
            raise fail("seeds", f"must not repeat a seed, got {seeds_raw}")
        if max(seeds) > MAX_SEED or len(seeds) > MAX_STUDY_SEEDS:
            raise fail("seeds", f"at most {MAX_STUDY_SEEDS} seeds, each at most {MAX_SEED} "
                       f"(SUMO's largest), got {len(seeds)} up to {max(seeds)}")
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
    if select:
        if select.seeds is not None:
            seeds = tuple(select.seeds)
        grid = _select_grid(grid, select, scenario, fixed, seed_key)
        typed = dict(grid)  # the values as the cases take them (1600 -> the study's 1600.0)
        select = Selection(select.seeds, tuple((k, typed[k]) for k, _ in select.grid),
                           select.variants)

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
        if UNSAFE.search(vname) or "__" in vname:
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
    if select and select.variants is not None:
        for v in select.variants:
            if v not in names:
                raise _option_error("--variants", f"{v!r} is not a variant of {name} "
                                    f"(its variants: {', '.join(names)})")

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

    dropped: tuple[tuple[str, str], ...] = ()
    if select and select.variants is not None:
        keep = set(select.variants)
        dropped = tuple(c for c in comparisons if not set(c) <= keep)
        comparisons = tuple(c for c in comparisons if set(c) <= keep)
        variants = [v for v in variants if v.name in keep]

    m_raw = raw.get("metrics", {})
    if not isinstance(m_raw, dict):
        raise fail("metrics", "must be a table")
    for key in m_raw:
        if key not in ("throughput_station_m", "ttc_thresholds_s", "headline"):
            raise fail(f"metrics.{key}", "unknown key (expected throughput_station_m, "
                       "ttc_thresholds_s, headline)")
    station = m_raw.get("throughput_station_m")
    if station is not None and (isinstance(station, bool) or not isinstance(station, (int, float))):
        raise fail("metrics.throughput_station_m", f"must be a route position [m], got {station!r}")
    thr = m_raw.get("ttc_thresholds_s", list(MetricsConfig().ttc_thresholds_s))
    if (not isinstance(thr, list) or not thr
            or not all(isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0
                       for t in thr)):
        raise fail("metrics.ttc_thresholds_s", f"must be an array of times > 0 [s], got {thr!r}")
    kinds = {v.kind for v in variants}
    if "traffic" in kinds and kinds != {"traffic"}:
        raise fail("variants", "a study of formations in the demand runs every variant as "
                   "kind 'traffic' (set formations.control per variant)")
    from .metrics import ChannelMetricsConfig, ChannelTrafficMetricsConfig, TrafficMetricsConfig

    headline = m_raw.get("headline", "traffic" if kinds == {"traffic"} else "formation")
    if headline not in ("traffic", "formation", "channel"):
        raise fail("metrics.headline", f'must be "formation", "traffic" or "channel", got '
                   f"{headline!r}")
    if headline == "traffic" and kinds != {"traffic"}:
        raise fail("metrics.headline", '"traffic" is for studies of formations in the '
                   "demand (every variant of kind 'traffic')")
    if headline == "channel" and kinds == {"traffic"}:
        headline = "channel-traffic"
    metrics = {"traffic": TrafficMetricsConfig, "formation": MetricsConfig,
               "channel": ChannelMetricsConfig,
               "channel-traffic": ChannelTrafficMetricsConfig}[headline](
        None if station is None else float(station), tuple(float(t) for t in thr))

    plot_x = raw.get("plot_x", grid[0][0] if grid else None)
    if plot_x is not None and plot_x not in [k for k, _ in grid]:
        raise fail("plot_x", f"must be one of the grid keys, got {plot_x!r}")
    keep_fcd = raw.get("keep_fcd", False)
    if not isinstance(keep_fcd, bool):
        raise fail("keep_fcd", "must be true or false")

    study = Study(name, description, path.resolve(), scenario, fixed, tuple(grid), seeds,
                  tuple(variants), comparisons, metrics, plot_x, keep_fcd, seed_key,
                  selection=select or None, dropped=dropped)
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
    from ..sumo.checks import load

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


def cell_value(value: Any) -> Any:
    """A grid value as a cell of cases.csv / effects.csv (lists and tables as text)."""
    return fmt_value(value) if isinstance(value, (list, tuple, dict)) else value
