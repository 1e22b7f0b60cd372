"""The house's layers: every import of the package (top-level, function-level and
type-checking ones) points down the layer order of docs/architecture.md, and no import
cycle closes. A checker of its own test below proves it can fail."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sumo_formation"

#: The layer order, bottom first (docs/architecture.md). A module may import its own
#: layer and those below; the package's face (__init__) and __main__ stand outside. A
#: room is a module or package of the package (``scenario``: scenario/ and every module
#: in it), or a dotted module of a package whose other modules sit higher
#: (``sumo.sumocfg``); the longest room that holds a module is its room.
LAYERS = (
    ("base", ("errors", "_jit", "fileio", "safepoint")),
    ("trigger rules", ("triggers",)),
    # what the scenario layer reads from the packages above it, standard library only:
    # a user's .sumocfg beside the other SUMO readers, the record's tables and row sizes
    ("scenario inputs", ("sumo.sumocfg", "record.columns")),
    ("scenario", ("scenario",)),
    ("core blocks", ("leader", "controller", "plant", "fleet", "supervisor", "channel")),
    ("kernel", ("kernel", "governed", "nploops")),
    ("record", ("record",)),
    ("simulation", ("simulation",)),
    ("sumo", ("sumo",)),
    ("study and plots", ("study", "plots", "explore")),
    ("cli", ("cli",)),
)
FACE = ("__init__", "__main__")
#: The layers inside sumo/, bottom first (docs/architecture.md): SUMO's session, options
#: and network reading with the road frame; what reads and writes SUMO's vehicles and
#: outputs; the formation runtime; the entry that runs a scenario. sumo/__init__ (its
#: error types) stands below them all.
SUMO_LAYERS = (
    ("session and road frame", ("options", "settings", "session", "gui", "netread",
                                "sumocfg", "road", "roadjit", "lanes", "checks")),
    ("vehicles and outputs", ("actuator", "traffic", "detectors", "spacing", "tables",
                              "result")),
    ("formation runtime", ("formations",)),
    ("entry", ("cosim",)),
)


def module_name(path: Path, root: Path, package: str) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = [package, *rel.parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, name: str, modules: set[str]) -> list[tuple[str, int]]:
    """Every module of the package that ``path`` (module ``name``) imports, anywhere in
    the file, with the line."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append((alias.name, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in modules]
            out.extend((sub, node.lineno) for sub in subs)  # `from . import kernel`
            if len(subs) < len(node.names):  # names of the module itself
                out.append((mod, node.lineno))
    root = name.split(".")[0]
    return [(m, ln) for m, ln in out if m == root or m.startswith(root + ".")]


def layer_of(name: str, package: str) -> int | None:
    parts = name.split(".")
    if len(parts) == 1 or parts[1] in FACE:
        return None
    for depth in range(len(parts) - 1, 0, -1):  # the longest room first
        room = ".".join(parts[1:depth + 1])
        for i, (_, rooms) in enumerate(LAYERS):
            if room in rooms:
                return i
    raise AssertionError(f"{name} is in no layer of LAYERS (tests/test_architecture.py)")


def check(root: Path, package: str) -> list[str]:
    """The problems: imports against the layer order, imports of the face from inside,
    import cycles."""
    files = {module_name(p, root, package): p for p in root.rglob("*.py")}
    modules = set(files)
    graph: dict[str, set[str]] = {}
    problems = []
    for name, path in sorted(files.items()):
        mine = layer_of(name, package)
        graph[name] = set()
        for target, line in imports_of(path, name, modules):
            if target not in modules:
                continue
            if target != name:
                graph[name].add(target)
            theirs = layer_of(target, package)
            if mine is None:
                continue
            if theirs is None:
                if target == package and mine < len(LAYERS) - 1:  # the cli may
                    problems.append(f"{path.name}:{line}: {name} imports the package's face")
                continue
            if theirs > mine:
                problems.append(f"{path.relative_to(root.parent)}:{line}: {name} "
                                f"({LAYERS[mine][0]}) imports {target} ({LAYERS[theirs][0]})")
    # cycles: Tarjan's strongly connected components
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def visit(v, counter=[0]):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    problems += [f"import cycle: {' <-> '.join(c)}" for c in sccs]
    return problems


def check_inside(root: Path, package: str, room: str, layers: tuple) -> list[str]:
    """The imports between the modules of one room (a sub-package) against its own
    layer order."""
    files = {module_name(p, root, package): p for p in (root / room).rglob("*.py")}
    modules = {module_name(p, root, package) for p in root.rglob("*.py")}
    prefix = f"{package}.{room}."

    def inner(name: str) -> int | None:
        if not name.startswith(prefix):
            return None  # the room's face (its __init__) or another room
        part = name[len(prefix):].split(".")[0]
        for i, (_, rooms) in enumerate(layers):
            if part in rooms:
                return i
        raise AssertionError(f"{name} is in no layer of the {room} layers "
                             "(tests/test_architecture.py)")

    problems = []
    for name, path in sorted(files.items()):
        mine = inner(name)
        if mine is None:
            continue
        for target, line in imports_of(path, name, modules):
            theirs = inner(target) if target in modules else None
            if theirs is not None and theirs > mine:
                problems.append(f"{path.relative_to(root.parent)}:{line}: {name} "
                                f"({layers[mine][0]}) imports {target} ({layers[theirs][0]})")
    return problems


def test_the_package_follows_its_layers():
    assert check(PACKAGE, "sumo_formation") == []


def test_sumo_follows_its_layers():
    assert check_inside(PACKAGE, "sumo_formation", "sumo", SUMO_LAYERS) == []


def test_the_inner_checker_catches_an_upward_import(tmp_path):
    pkg = tmp_path / "sumo_formation"
    (pkg / "sumo" / "formations").mkdir(parents=True)
    for f in ("__init__.py", "sumo/__init__.py", "sumo/formations/__init__.py"):
        (pkg / f).write_text("")
    (pkg / "sumo" / "actuator.py").write_text("def f():\n    from .formations import placed\n")
    (pkg / "sumo" / "formations" / "placed.py").write_text("from .. import actuator\n")
    (pkg / "sumo" / "cosim.py").write_text("from .formations import placed\n")
    problems = check_inside(pkg, "sumo_formation", "sumo", SUMO_LAYERS)
    assert problems == ["sumo_formation/sumo/actuator.py:2: sumo_formation.sumo.actuator "
                        "(vehicles and outputs) imports sumo_formation.sumo.formations.placed "
                        "(formation runtime)"]


def test_the_checker_catches_an_upward_import_and_a_cycle(tmp_path):
    pkg = tmp_path / "sumo_formation"
    (pkg / "sumo").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sumo" / "__init__.py").write_text("")
    (pkg / "controller.py").write_text("def f():\n    from .sumo import session\n")
    (pkg / "sumo" / "session.py").write_text("from .. import controller\n")
    (pkg / "scenario.py").write_text("from .cli import main\n")
    (pkg / "cli.py").write_text("from . import scenario\n")
    # a dotted room sits in its own layer, below its package's other modules
    (pkg / "sumo" / "sumocfg.py").write_text("from .session import x\n")
    (pkg / "triggers.py").write_text("from .sumo.sumocfg import y\n")
    problems = check(pkg, "sumo_formation")
    text = "\n".join(problems)
    assert ("sumo.sumocfg (scenario inputs) imports sumo_formation.sumo.session (sumo)"
            in text)
    assert ("triggers (trigger rules) imports sumo_formation.sumo.sumocfg (scenario inputs)"
            in text)
    assert "controller (core blocks) imports sumo_formation.sumo.session (sumo)" in text
    assert "scenario (scenario) imports sumo_formation.cli (cli)" in text
    assert "import cycle: sumo_formation.controller <-> sumo_formation.sumo.session" in text
    assert "import cycle: sumo_formation.cli <-> sumo_formation.scenario" in text


def test_loading_a_scenario_imports_no_numba():
    code = ("import sys; from sumo_formation import load; "
            "load('scenarios/paper.toml'); load('scenarios/paper-standalone.toml'); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numba', 'llvmlite', 'matplotlib', 'libsumo', 'traci', 'dask')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "[]"


@pytest.mark.parametrize("name", ["load", "Scenario", "Simulation", "RunResult", "attach"])
def test_the_public_face(name):
    import sumo_formation

    assert name in sumo_formation.__all__
    assert getattr(sumo_formation, name) is not None


#: The longest a module of the package may be: a room one reader can hold in mind.
MAX_MODULE_LINES = 900


def test_no_module_is_over_the_limit():
    long = sorted((len(p.read_text(encoding="utf-8").splitlines()), str(p.relative_to(ROOT)))
                  for p in PACKAGE.rglob("*.py"))
    over = [(n, name) for n, name in long if n > MAX_MODULE_LINES]
    assert over == [], f"modules over {MAX_MODULE_LINES} lines: {over}"
    assert long[-1][0] > MAX_MODULE_LINES // 2  # the files were read
