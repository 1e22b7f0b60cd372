"""Fuzz test (issue 14): hypothesis-driven mutations of the bundled scenarios through
``validate``, a short standalone ``run``, a few short SUMO runs and the study loader.

Every mutant (a value replaced by one of another type or a hostile one, a key deleted,
an unknown key inserted, a string replaced by unicode, a list grown, shrunk or emptied,
a table nested deep, a size set huge or tiny) is written as TOML into a temporary folder
(or given as ``--set`` overrides of the bundled file). Whatever it is, the command must
end with exit 0, 1 or 2 (validate: 0 or 2), no traceback, exactly one line
``sumo-formation: error: <file>: ...`` on 2, nothing written on 2 and nothing outside
the run's output folder otherwise.

Each command runs in a forked child of the test process (the modules, the networks and
the compiled kernel stay loaded: a validate costs a tenth of a second, a standalone run
of at most RUN_STEPS steps about one), bounded in time and memory, so that a
hang, a memory bomb or a crash is reported as that example's failure instead of taking
pytest with it; SUMO runs are subprocesses with a timeout. The tests collect every
failing example (no shrinking, the budget stays fixed) and fail at the end with one
line per class of failure: its smallest reproducing mutation and the last line of its
traceback.

Budget: ``SUMO_FORMATION_FUZZ_EXAMPLES`` (default 120) examples through validate and
as many through run; a sixth through the study loader;
``SUMO_FORMATION_FUZZ_SUMO`` (default 3) SUMO runs. Examples are derandomized: the same
mutants on every machine.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import io
import json
import math
import os
import re
import resource
import select
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import traceback
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
STANDALONE = SCENARIOS / "paper-standalone.toml"
ROAD = (SCENARIOS / "paper.toml", SCENARIOS / "hamburg.toml")
STUDY = SCENARIOS / "study-switch-impact.toml"
BUNDLED = sorted(p for p in SCENARIOS.glob("*.toml") if p != STUDY)

EXAMPLES = int(os.environ.get("SUMO_FORMATION_FUZZ_EXAMPLES", "120"))
SUMO_RUNS = int(os.environ.get("SUMO_FORMATION_FUZZ_SUMO", "3"))
RUN_STEPS = 400  # control steps of a short standalone run (the duration is capped to it)
SUMO_SECONDS = 1.0  # simulated seconds of a short SUMO run
SUMO_WARMUP_S = 2.0  # warm-up cap of a short SUMO run [s]
VALIDATE_TIMEOUT_S = 20.0
RUN_TIMEOUT_S = 40.0
SUMO_TIMEOUT_S = 90.0
MEMORY_HEADROOM = 3 << 30  # a child may allocate this much address space beyond the parent's

ERROR_PREFIX = "sumo-formation: error: "

needs_fork = pytest.mark.skipif(not hasattr(os, "fork"), reason="forks a child per example")


def fuzz_settings(n: int):
    return settings(max_examples=max(int(n), 1), deadline=None, derandomize=True,
                    database=None, phases=(Phase.explicit, Phase.generate),
                    suppress_health_check=list(HealthCheck), print_blob=False)


# ---------------------------------------------------------------------------------------
# TOML: the bundled files resolved, and a writer of the mutants
# ---------------------------------------------------------------------------------------

#: Keys holding file names, relative to the file that sets them (scenario/files.py's PATH_KEYS).
PATH_KEYS = (("road", "network"), ("sumo", "config"), ("sumo", "route_files"),
             ("sumo", "additional_files"))


def _absolute(raw: dict, folder: Path) -> dict:
    def resolve(v):
        return v if not isinstance(v, str) or not v or Path(v).is_absolute() \
            else str((folder / v).resolve())

    for section, key in PATH_KEYS:
        table = raw.get(section)
        if isinstance(table, dict) and key in table:
            val = table[key]
            table[key] = [resolve(v) for v in val] if isinstance(val, list) else resolve(val)
    if isinstance(raw.get("extends"), str):
        raw["extends"] = resolve(raw["extends"])
    if isinstance(raw.get("scenario"), str):  # a study's base scenario
        raw["scenario"] = resolve(raw["scenario"])
    return raw


def _merge(into: dict, over: dict) -> dict:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = v
    return into


def top_table(path: Path) -> dict:
    """The file's own table, its paths (and ``extends``) made absolute."""
    return _absolute(tomllib.loads(path.read_text(encoding="utf-8")), path.parent)


def resolved_table(path: Path) -> dict:
    """The file's table with its ``extends`` chain merged in (as scenario.load does)."""
    raw = top_table(path)
    base = raw.pop("extends", None)
    return _merge(resolved_table(Path(base)), raw) if base else raw


class Deep:
    """A table nested ``depth`` deep, written without recursion: inline
    ``{a = {a = ... 1}}`` or as a dotted key ``k.a.a.a = 1``."""

    def __init__(self, depth: int, dotted: bool):
        self.depth, self.dotted = depth, dotted

    def __repr__(self) -> str:
        return f"<table nested {self.depth} deep{' (dotted key)' if self.dotted else ''}>"


BARE = re.compile(r"[A-Za-z0-9_-]+")


def toml_str(s: str) -> str:
    out = []
    for c in s:
        if c in '"\\':
            out.append("\\" + c)
        elif (ord(c) < 0x20 and c != "\t") or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def toml_key(k: str) -> str:
    return k if BARE.fullmatch(k) else toml_str(k)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return toml_str(v)
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, Deep):
        return "{a = " * v.depth + "1" + "}" * v.depth
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(toml_entry(k, x) for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_entry(k: str, v) -> str:
    if isinstance(v, Deep) and v.dotted:
        return toml_key(k) + ".a" * v.depth + " = 1"
    return f"{toml_key(k)} = {toml_value(v)}"


def toml_dumps(table: dict) -> str:
    """The table as TOML: one ``key = value`` line per top-level key, inline below."""
    return "".join(toml_entry(k, v) + "\n" for k, v in table.items())


def test_writer_round_trips():
    table = {"a": [1, -0.0, 1e308, "x\x00\n\u202e<&\"'>"], "b b": {"c": {"d": True}},
             "t": [{"x": 1}, {"y": [[]]}], "": datetime.date(2020, 1, 2), "é": "\x7f"}
    assert tomllib.loads(toml_dumps(table)) == table
    f = tomllib.loads(toml_dumps({"n": float("nan"), "i": float("-inf")}))
    assert math.isnan(f["n"]) and f["i"] == float("-inf")
    deep = tomllib.loads(toml_dumps({"k": Deep(3, True), "m": Deep(2, False)}))
    assert deep == {"k": {"a": {"a": {"a": 1}}}, "m": {"a": {"a": 1}}}


# ---------------------------------------------------------------------------------------
# Mutations
# ---------------------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")
ODD_VALUES = [
    0, -1, 1, 2, 2**31, 2**63, -(2**63), 10**30, -(10**30),
    0.0, -0.0, 0.5, -0.5, 1e308, -1e308, 1.7976931348623157e308, 5e-324, 1e-300, INF,
    -INF, NAN, "nan", "inf", "-inf", "1e308", "0", "", "true", "AV1", "dynamic",
    True, False, [], [0], [[]], [1.0, 2.0], [1.0, 2.0, 3.0], ["a"], [NAN], [INF, 0.0],
    [{}], {}, {"x": 1}, {"a": {"b": {}}},
    datetime.datetime(2020, 1, 1, 12, 0), datetime.date(1979, 5, 27), datetime.time(7, 32),
]
ODD_STRINGS = [
    "", " ", "\x00", "a\x00b", "\x01\x02\x1f", "\x7f", "\t", "\n", "\r\n", "line\nbreak",
    "<&\"'>", "AV<1>", "A&B", "\"quoted\"", "'", "\u202eRTL\u202c", "\u200f\u05d0\u05d1",
    "\u2028", "\u0085", "\ufeff", "é", "🚗", "x" * 1000, "y" * 100_000, "../escaped", "/tmp",
    ".", "..", "-", "--remote-port", "nan", "inf", "1e308", "AV1.1", "AV1", "con", "CON.txt",
    "a b", "a,b", "%s%n", "{0}", "${HOME}", "\\", "\ufffd", "\U0010ffff",
]
#: Size-like keys (section, key) and the extremes tried for them.
SIZE_KEYS = [("simulation", "dt_s"), ("simulation", "duration_s"),
             ("simulation", "record_interval_s"), ("fleet", "copies"),
             ("controller", "rbf_nodes"), ("sumo", "warmup_s"), ("sumo", "step_length_s"),
             ("traffic", "demand_vph"), ("plant", "tau_s"), ("detectors", "period_s"),
             ("sumo", "output_precision"), ("simulation", "seed"), ("road", "start_m"),
             ("road", "reference_lane")]
SIZES = [0, 1, 2, 3, -1, 1000, 10**6, 10**9, 10**18, 2**63, 10**30,
         0.0, -0.0, 1e-300, 5e-324, 1e-12, 1e-6, 1e-3, 0.1, 1e6, 1e9, 1e15, 1e308, INF]
KEY_NAMES = ["typo", "extends", "name", "simulation", "road", "sumo", "id", "copies",
             "dt_s", "__proto__", "", " ", "é", "🚗", "a.b", "a=b", "\x00", "\n", "x" * 300,
             "<&>", "0", "-1"]

unicode_text = st.one_of(st.sampled_from(ODD_STRINGS), st.text(max_size=40),
                         st.text(st.characters(max_codepoint=0x7F), max_size=10))
odd_value = st.one_of(st.sampled_from(ODD_VALUES), unicode_text, st.integers(),
                      st.floats(), st.lists(st.floats(allow_nan=False), max_size=4),
                      st.booleans())
new_key = st.one_of(st.sampled_from(KEY_NAMES), st.text(min_size=1, max_size=12))


def paths(node, prefix=()) -> list[tuple]:
    """The paths of every value below ``node`` (dict keys and list indices)."""
    out = []
    items = node.items() if isinstance(node, dict) else (
        enumerate(node) if isinstance(node, list) else ())
    for k, v in items:
        out.append(prefix + (k,))
        if len(out) < 5000:
            out.extend(paths(v, prefix + (k,)))
    return out


def get(node, path):
    for p in path:
        node = node[p]
    return node


def dotted(path) -> str:
    return ".".join(str(p) for p in path) if path else "(top)"


def short(v) -> str:
    text = repr(v)
    return text if len(text) <= 50 else text[:40] + f"...<{len(text)} chars>"


class Mutant:
    """Operations on a scenario's table, kept as text to report them."""

    def __init__(self, tree: dict):
        self.tree = tree
        self.ops: list[tuple] = []  # ("set", path, value) | ("del", path)

    def set(self, path, value):
        get(self.tree, path[:-1])[path[-1]] = value
        self.ops.append(("set", tuple(path), value))

    def delete(self, path):
        parent = get(self.tree, path[:-1])
        if isinstance(parent, list):
            parent.pop(path[-1])
        else:
            del parent[path[-1]]
        self.ops.append(("del", tuple(path)))

    def describe(self) -> str:
        return "; ".join(f"{dotted(op[1])} = {short(op[2])}" if op[0] == "set"
                         else f"del {dotted(op[1])}" for op in self.ops)

    def overrides(self) -> list[str] | None:
        """The operations as ``--set`` overrides, None when one cannot be one."""
        out = []
        for op in self.ops:
            if op[0] != "set" or isinstance(op[2], Deep) and op[2].dotted:
                return None
            parts = [str(p) for p in op[1]]
            if not all(BARE.fullmatch(p) for p in parts):
                return None
            out.append(f"{'.'.join(parts)}={toml_value(op[2])}")
        return out


KINDS = ("retype", "delete", "insert", "unicode", "list", "nest", "size", "number")
number = st.one_of(st.sampled_from(SIZES), st.integers(-10, 100), st.floats(-1e3, 1e3),
                   st.floats())


def mutate(data, tree: dict, kinds=KINDS) -> Mutant:
    m = Mutant(tree)
    for _ in range(data.draw(st.integers(1, 3), label="n_ops")):
        kind = data.draw(st.sampled_from(kinds), label="kind")
        every = paths(m.tree)
        tables = [()] + [p for p in every if isinstance(get(m.tree, p), dict)]
        if kind == "retype" and every:
            m.set(data.draw(st.sampled_from(every)), data.draw(odd_value))
        elif kind == "delete" and every:
            m.delete(data.draw(st.sampled_from(every)))
        elif kind == "insert":
            where = data.draw(st.sampled_from(tables))
            m.set(where + (data.draw(new_key),), data.draw(odd_value))
        elif kind == "unicode":
            strings = [p for p in every if isinstance(get(m.tree, p), str)] or every
            if strings:
                m.set(data.draw(st.sampled_from(strings)), data.draw(unicode_text))
        elif kind == "list":
            lists = [p for p in every if isinstance(get(m.tree, p), list)]
            if lists:
                where = data.draw(st.sampled_from(lists))
                old = get(m.tree, where)
                how = data.draw(st.sampled_from(("grow", "shrink", "empty", "wrap", "reverse")))
                if how == "grow" and old:
                    k = data.draw(st.sampled_from((1, 2, 10, 1000)))
                    new = old + [copy.deepcopy(old[-1]) for _ in range(k)]
                elif how == "shrink":
                    new = old[:-1]
                elif how == "wrap":
                    new = [old]
                elif how == "reverse":
                    new = old[::-1]
                else:
                    new = []
                m.set(where, new)
        elif kind == "nest":
            where = data.draw(st.sampled_from(tables))
            depth = data.draw(st.sampled_from((1, 2, 10, 100, 500, 1000, 2000, 5000)))
            value = Deep(depth, data.draw(st.booleans()))
            if data.draw(st.booleans()) and every:  # a value replaced by the table
                m.set(data.draw(st.sampled_from(every)), value)
            else:
                m.set(where + (data.draw(new_key),), value)
        elif kind == "number":  # a number replaced by another (often still valid)
            nums = [p for p in every if isinstance(get(m.tree, p), (int, float))
                    and not isinstance(get(m.tree, p), bool)]
            if nums:
                m.set(data.draw(st.sampled_from(nums)), data.draw(number))
        elif kind == "size":
            section, key = data.draw(st.sampled_from(SIZE_KEYS))
            if not isinstance(m.tree.get(section, {}), dict):
                continue
            if section not in m.tree:
                m.set((section,), {})
            m.set((section, key), data.draw(st.sampled_from(SIZES)))
    return m


#: The mutations of the run tests: those that leave a scenario valid often enough to run.
RUN_KINDS = ("number", "unicode", "delete", "size", "list", "number", "unicode")


def draw_mutant(data, tmp: Path, sources, kinds=KINDS) -> tuple[Path, list[str], Mutant, str]:
    """A mutant of one of ``sources``: (file to give the command, --set overrides, the
    mutation, how it is given). Modes: the resolved table written inline; the file's own
    table written with its ``extends`` (absolute); the mutations as ``--set``."""
    src = data.draw(st.sampled_from(sources), label="scenario")
    mode = data.draw(st.sampled_from(("inline", "extends", "set")), label="mode")
    if mode == "set":
        m = mutate(data, resolved_table(src), kinds=tuple(k for k in kinds if k != "delete"))
        sets = m.overrides()
        if sets is not None:
            return src, sets, m, f"{src.name} --set"
        mode = "inline"  # not expressible as --set: write it
    tree = top_table(src) if mode == "extends" else resolved_table(src)
    m = mutate(data, tree, kinds)
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / "scenario.toml"
    path.write_text(toml_dumps(m.tree), encoding="utf-8")
    return path, [], m, f"{src.name} {mode}"


# ---------------------------------------------------------------------------------------
# Running a command in a forked child, bounded
# ---------------------------------------------------------------------------------------


def _vm_size() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def in_child(fn, cwd: Path, timeout: float) -> dict:
    """``fn()`` in a forked child with ``cwd`` as its working folder, at most ``timeout``
    seconds and MEMORY_HEADROOM more address space. Returns ``{"rc": ..., "stdout",
    "stderr", "fd_output", "info"}`` or ``{"exception": traceback}``, ``{"timeout":
    True}``, ``{"signal": n}``. ``fn`` returns an exit code or (code, info)."""
    limit = _vm_size() + MEMORY_HEADROOM
    log = cwd.parent / f".{cwd.name}.fd.log"
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        res: dict = {}
        try:
            os.close(r)
            with contextlib.suppress(ValueError, OSError):
                resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            os.chdir(cwd)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    got = fn()
                    rc, info = got if isinstance(got, tuple) else (got, None)
                    res.update(rc=rc, info=info)
                except SystemExit as exc:
                    res.update(rc=exc.code, system_exit=True)
                except BaseException:
                    res["exception"] = traceback.format_exc()
            res.update(stdout=out.getvalue(), stderr=err.getvalue())
        except BaseException:
            res["exception"] = traceback.format_exc()
        finally:
            try:
                data = json.dumps(res, default=repr).encode()
                view = memoryview(data)
                while view:
                    view = view[os.write(w, view):]
            finally:
                os._exit(0)
    os.close(w)
    chunks, deadline, timed_out = [], time.monotonic() + timeout, False
    with os.fdopen(r, "rb") as pipe:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                timed_out = True
                break
            ready, _, _ = select.select([pipe], [], [], left)
            if ready:
                chunk = os.read(pipe.fileno(), 1 << 16)
                if not chunk:
                    break
                chunks.append(chunk)
    if timed_out:
        os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    fd_output = log.read_text(errors="replace") if log.exists() else ""
    log.unlink(missing_ok=True)
    if timed_out:
        return {"timeout": True, "fd_output": fd_output}
    if os.WIFSIGNALED(status):
        return {"signal": os.WTERMSIG(status), "fd_output": fd_output}
    try:
        res = json.loads(b"".join(chunks))
    except ValueError:
        return {"exception": f"the child's report is unreadable (exit {status})",
                "fd_output": fd_output}
    res["fd_output"] = fd_output
    return res


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() \
        else []


# ---------------------------------------------------------------------------------------
# Outcomes
# ---------------------------------------------------------------------------------------


class Log:
    """The outcomes of one test's examples and its failures, by class."""

    def __init__(self, name: str):
        self.name, self.start = name, time.perf_counter()
        self.counts: dict[str, int] = {}
        self.failures: dict[str, list[tuple[str, str]]] = {}
        self.notes: list[str] = []

    def note(self, text: str) -> None:
        self.notes.append(text[:200])

    def count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def fail(self, kind: str, detail: str, where: str, m: Mutant) -> None:
        text = detail.strip().splitlines()
        line = text[-1] if text else ""
        frames = [ln.strip() for ln in text if ln.strip().startswith('File "')]
        if frames:  # where it was raised: the innermost frame of this package
            own = [f for f in frames if "sumo_formation" in f] or frames
            line += "  @ " + re.sub(r'File ".*?([^/]+/[^/]+\.py)"', r"\1", own[-1])
        key = re.sub(r"\d+(\.\d+)?(e[-+]?\d+)?", "N", f"{kind}: {line}")[:160]
        key = re.sub(r"'[^']*'|\"[^\"]*\"", "S", key)
        self.failures.setdefault(key, []).append((f"[{where}] {m.describe()}", line[:300]))
        self.count("FAILED")

    def summary(self) -> str:
        elapsed = time.perf_counter() - self.start
        counts = ", ".join(f"{k}: {v}" for k, v in sorted(self.counts.items()))
        head = (f"fuzz {self.name}: {self.counts.get('examples', 0)} examples in "
                f"{elapsed:.1f} s ({counts})")
        lines = [head] + [f"  note: {n}" for n in self.notes[:10]]
        for key, cases in sorted(self.failures.items()):
            repro, last = min(cases, key=lambda c: len(c[0]))
            lines.append(f"  {len(cases)} x {key}\n      e.g. {repro}\n      -> {last}")
        return "\n".join(lines)

    def report(self, capsys) -> None:
        text = self.summary()
        with capsys.disabled():
            print("\n" + text)
        assert not self.failures, text


def check_command(log: Log, res: dict, where: str, m: Mutant, file: str, allowed,
                  before: list[str], cwd: Path, folder: Path, phase: str = "validate"
                  ) -> int | None:
    """Check one outcome; returns the exit code when it was a clean one."""
    fd = res.get("fd_output", "")
    if res.get("timeout"):
        log.fail("timeout", f"no end after the timeout {fd[-200:]}", where, m)
        return None
    if "signal" in res:
        log.fail("killed", f"signal {res['signal']} {fd[-200:]}", where, m)
        return None
    if "exception" in res:
        log.fail("traceback", res["exception"], where, m)
        return None
    rc, err = res["rc"], res["stderr"]
    if res.get("system_exit"):
        log.fail("SystemExit", f"SystemExit({rc!r}) {err}", where, m)
        return None
    if rc not in allowed:
        log.fail(f"exit {rc!r}", err or res["stdout"], where, m)
        return None
    if "Traceback" in err + fd:
        log.fail("traceback printed", err + fd, where, m)
        return None
    lines = err.splitlines()
    errors = [ln for ln in lines if ln.startswith(ERROR_PREFIX)]
    if rc == 2:
        if len(lines) != 1 or len(errors) != 1:
            log.fail("not one error line", f"{len(lines)} lines: {err[:300]!r}", where, m)
            return None
        if file not in lines[0] and "--out" not in lines[0]:
            log.fail("error names no file", lines[0], where, m)
            return None
        if listing(cwd):
            log.fail("wrote on exit 2", ", ".join(listing(cwd)[:5]), where, m)
            return None
    elif errors:
        log.fail(f"error line on exit {rc}", errors[0], where, m)
        return None
    elif phase == "validate" and not res["stdout"].startswith(f"# {file}: ok ("):
        log.fail("validate said no ok", res["stdout"][:200], where, m)
        return None
    if listing(folder) != before:
        log.fail("wrote beside the scenario", ", ".join(sorted(set(listing(folder)) -
                                                                set(before)))[:200], where, m)
        return None
    log.count(f"{phase} exit {rc}")
    if rc == 2 and phase == "run":  # a valid scenario the command refused: say why
        log.note(lines[0])
    return rc


def fresh(tmp: Path) -> tuple[Path, Path]:
    """(input folder, working folder) for one example, empty."""
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "in").mkdir(parents=True)
    (tmp / "cwd").mkdir()
    return tmp / "in", tmp / "cwd"


def _validate(path, sets, want_info=False):
    def fn():
        from sumo_formation.cli import main

        rc = main(["validate", str(path), *[a for s in sets for a in ("--set", s)]])
        if rc != 0 or not want_info:
            return rc
        from sumo_formation.sumo.checks import load

        sc = load(path, sets)
        info = {"cosim": sc.cosim, "dt": sc.dt_s, "duration": sc.duration_s,
                "n_steps": sc.n_steps, "vehicles": len(sc.vehicles) * sc.fleet.copies,
                "step": sc.sumo.step_length_s if sc.sumo else None,
                "warmup": sc.sumo.warmup_s if sc.sumo else None}
        return rc, info
    return fn


# ---------------------------------------------------------------------------------------
# The tests
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module", autouse=True)
def _loaded():
    """The modules (and the standalone kernel) loaded once, before any child forks."""
    from sumo_formation import scenario as scn
    from sumo_formation.cli import main  # noqa: F401
    from sumo_formation.simulation import Simulation
    from sumo_formation.study import load_study  # noqa: F401
    from sumo_formation.sumo import checks

    Simulation(scn.load(STANDALONE, ["simulation.duration_s=0.01"])).run()
    for path in ROAD:  # their networks read (and cached) once, not in every child
        checks.load(path)


@needs_fork
def test_fuzz_validate(tmp_path, capsys):
    """Mutants of every bundled scenario through ``validate``: exit 0 or 2, one line
    naming the file on 2, nothing written."""
    log = Log("validate")

    @fuzz_settings(EXAMPLES)
    @given(st.data())
    def case(data):
        tmp = tmp_path / "case"
        folder, cwd = fresh(tmp)
        path, sets, m, where = draw_mutant(data, folder, BUNDLED)
        log.count("examples")
        before = listing(folder)
        res = in_child(_validate(path, sets), cwd, VALIDATE_TIMEOUT_S)
        check_command(log, res, where, m, str(path), (0, 2), before, cwd, folder)

    case()
    log.report(capsys)


@needs_fork
def test_fuzz_run(tmp_path, capsys):
    """Mutants of the standalone scenario that validate, run for at most RUN_STEPS
    control steps: exit 0, 1 or 2, no traceback; on 2 no output folder; a finished run
    has its summary.json; nothing written outside its output folder (runs/<name>
    without --out)."""
    log = Log("run")

    @fuzz_settings(EXAMPLES)
    @given(st.data())
    def case(data):
        tmp = tmp_path / "case"
        folder, cwd = fresh(tmp)
        path, sets, m, where = draw_mutant(data, folder, [STANDALONE], RUN_KINDS)
        default_out = data.draw(st.booleans(), label="default out")
        quiet = data.draw(st.booleans(), label="quiet")
        log.count("examples")
        before = listing(folder)
        res = in_child(_validate(path, sets, want_info=True), cwd, VALIDATE_TIMEOUT_S)
        if check_command(log, res, where, m, str(path), (0, 2), before, cwd,
                         folder) != 0 or res["info"] is None:
            return
        info = res["info"]
        cap = list(sets)
        if info["n_steps"] > RUN_STEPS:
            duration = info["dt"] * RUN_STEPS
            if not math.isfinite(duration):
                log.count("not run (duration)")
                return
            cap.append(f"simulation.duration_s={duration!r}")
        argv = ["run", str(path), *[a for s in cap for a in ("--set", s)]]
        if not default_out:
            argv += ["--out", "out"]
        if quiet:
            argv.append("--quiet")

        def run():
            from sumo_formation.cli import main

            return main(argv)

        log.count("runs")
        res = in_child(run, cwd, RUN_TIMEOUT_S)
        rc = check_command(log, res, where + " run", m, str(path), (0, 1, 2), before, cwd,
                           folder, phase="run")
        if rc in (0, 1):
            written = listing(cwd)
            top = {w.split("/")[0] for w in written}
            want = {"runs"} if default_out else {"out"}
            if top != want or (default_out and len({w.split("/")[1] for w in written
                                                    if w.count("/") >= 1}) != 1):
                log.fail("wrote outside its folder", ", ".join(written[:5]), where, m)
                return
            out = cwd / "out" if not default_out else next((cwd / "runs").iterdir())
            summary = out / "summary.json"
            if rc == 0:
                status = json.loads(summary.read_text())["status"] if summary.is_file() else None
                if status != "finished":
                    log.fail("exit 0 without a finished summary", str(status), where, m)

    case()
    log.report(capsys)


@needs_fork
def test_fuzz_study(tmp_path, capsys):
    """Mutants of the bundled study through the study loader (``sweep`` reads it so
    before it runs anything): it loads or raises a one-line FormationError naming the
    file, nothing else."""
    log = Log("study")

    @fuzz_settings(max(EXAMPLES // 6, 1))
    @given(st.data())
    def case(data):
        tmp = tmp_path / "case"
        folder, cwd = fresh(tmp)
        m = mutate(data, top_table(STUDY))
        path = folder / "study.toml"
        path.write_text(toml_dumps(m.tree), encoding="utf-8")
        log.count("examples")
        before = listing(folder)

        def load():  # as ``sweep`` does before it runs anything
            from sumo_formation.cli.console import error
            from sumo_formation.errors import FormationError
            from sumo_formation.study import load_study

            try:
                load_study(path)
            except FormationError as exc:
                error(str(exc))  # as main() prints it
                return 2
            return 0

        res = in_child(load, cwd, VALIDATE_TIMEOUT_S)
        check_command(log, res, "study", m, str(path), (0, 2), before, cwd, folder,
                      phase="study")

    case()
    log.report(capsys)


@needs_fork
@pytest.mark.sumo
def test_fuzz_sumo_run(tmp_path, capsys):
    """At most SUMO_RUNS mutants of the SUMO scenarios that validate, run in SUMO for
    SUMO_SECONDS after a warm-up of at most SUMO_WARMUP_S (a subprocess with a timeout:
    a SUMO crash must not take pytest with it): exit 0, 1 or 2, no traceback, on 2 no
    output folder."""
    log = Log("sumo run")
    ran = [0]

    @fuzz_settings(max(8 * SUMO_RUNS, 1))
    @given(st.data())
    def case(data):
        tmp = tmp_path / "case"
        folder, cwd = fresh(tmp)
        path, sets, m, where = draw_mutant(data, folder, list(ROAD), RUN_KINDS)
        if ran[0] >= SUMO_RUNS:  # drawn all the same: the examples stay reproducible
            return
        log.count("examples")
        before = listing(folder)
        res = in_child(_validate(path, sets, want_info=True), cwd, VALIDATE_TIMEOUT_S)
        if check_command(log, res, where, m, str(path), (0, 2), before, cwd,
                         folder) != 0 or not (res["info"] or {}).get("cosim"):
            return
        info = res["info"]
        cap = list(sets)
        step = info["step"]
        if info["duration"] > SUMO_SECONDS:
            k = max(1, math.ceil(SUMO_SECONDS / step))
            cap.append(f"simulation.duration_s={k * step!r}")
        if info["warmup"] > SUMO_WARMUP_S:
            cap.append(f"sumo.warmup_s={math.floor(SUMO_WARMUP_S / step) * step!r}")
        ran[0] += 1
        log.count("runs")
        argv = [sys.executable, "-m", "sumo_formation", "run", str(path), "--out", "out",
                "--quiet", *[a for s in cap for a in ("--set", s)]]
        env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep
               + os.environ.get("PYTHONPATH", "")}
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True,
                                  timeout=SUMO_TIMEOUT_S, env=env, errors="replace")
        except subprocess.TimeoutExpired:
            log.fail("timeout", f"SUMO run beyond {SUMO_TIMEOUT_S} s", where, m)
            return
        finally:
            log.note(f"SUMO run {ran[0]}: {time.perf_counter() - t0:.1f} s")
        rc, err = proc.returncode, proc.stderr
        if rc not in (0, 1, 2):
            log.fail(f"exit {rc}", err[-300:], where + " sumo run", m)
        elif "Traceback" in err:
            log.fail("traceback", err, where + " sumo run", m)
        elif rc == 2 and (cwd / "out").exists():
            log.fail("wrote on exit 2", ", ".join(listing(cwd)[:5]), where + " sumo run", m)
        elif rc == 2 and len(errors := [ln for ln in err.splitlines()
                                        if ln.startswith(ERROR_PREFIX)]) != 1:
            log.fail("not one error line", err[-300:], where + " sumo run", m)
        elif rc == 2 and str(path) not in errors[0] and "--out" not in errors[0]:
            log.fail("error names no scenario file", errors[0], where + " sumo run", m)
        elif {p.name for p in cwd.iterdir()} - {"out"}:
            log.fail("wrote outside --out", ", ".join(listing(cwd)[:5]), where + " sumo run", m)
        else:
            log.count(f"sumo run exit {rc}")
            if rc == 2:
                log.note(err.strip().splitlines()[-1])

    case()
    log.report(capsys)


# ---------------------------------------------------------------------------------------
# What the fuzz test found, fixed outside the scenario loader
# ---------------------------------------------------------------------------------------


def test_an_error_line_stays_one_line_whatever_the_key_holds(tmp_path, capsys):
    """An unknown key named with a line break, a carriage return and a right-to-left
    override (found by test_fuzz_validate): the error is still one line, the characters
    written as escapes."""
    from sumo_formation.cli import main

    table = resolved_table(STANDALONE)
    table["a\rb\nc\u202ed\x00"] = 1
    path = tmp_path / "s.toml"
    path.write_text(toml_dumps(table), encoding="utf-8")
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{ERROR_PREFIX}{path}: ")
    assert "a\\rb\\nc\\u202ed\\x00: unknown key" in err


@pytest.mark.parametrize("nesting", ["dotted", "inline", "array"])
def test_a_study_nested_too_deep_is_one_line(tmp_path, nesting):
    """A study whose name is a table nested 2000 deep (found by test_fuzz_study: its
    repr recursed) or holding arrays nested 2000 deep: one ScenarioError naming the
    file, no RecursionError."""
    from sumo_formation.errors import ScenarioError
    from sumo_formation.study import load_study

    table = top_table(STUDY)
    deep = {"dotted": "name" + ".a" * 2000 + " = 1\n",
            "inline": "name = " + "{a = " * 2000 + "1" + "}" * 2000 + "\n",
            "array": "seeds = " + "[" * 2000 + "]" * 2000 + "\n"}[nesting]
    del table["name"], table["seeds"]
    path = tmp_path / "study.toml"
    path.write_text(deep + toml_dumps(table), encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_study(path)
    assert str(info.value).startswith(f"{path}: ") and "nested deeper than 16" in str(info.value)
    assert "\n" not in str(info.value)
