"""The bundled scenarios and networks: ``scenarios/`` and ``networks/`` of the repository,
shipped inside a built wheel as the package data ``sumo_formation/_data/scenarios/`` and
``sumo_formation/_data/networks/`` (setup.py).

Both are found through :mod:`importlib.resources`: in an installed wheel they are inside
the package; in a checkout or an editable install (where the package is the repository's
``sumo_formation/`` folder) they are the repository's folders beside it. Either way the two
folders lie side by side, so that a scenario's ``network = "../networks/..."`` holds.
"""

from __future__ import annotations

import shutil
import tomllib
from importlib.resources import files
from pathlib import Path

from ..errors import FormationError

#: What ``sumo-formation run`` runs without a scenario argument.
DEFAULT_SCENARIO = "paper.toml"


class BundledError(FormationError):
    """A bundled scenario that is not there, or a copy that would overwrite a file."""


def data_root() -> Path:
    """The folder that holds ``scenarios/`` and ``networks/``: ``sumo_formation/_data``
    of an installed wheel, else the repository (the package's parent folder)."""
    package = files("sumo_formation")
    for root in (package / "_data", package / ".."):
        scenarios = root / "scenarios"
        if scenarios.is_dir():  # a folder on disk (a wheel installs unpacked)
            return Path(str(root)).resolve()
    raise BundledError(f"the bundled scenarios are not installed (neither {package}/_data/"
                       "scenarios nor a repository's scenarios/ beside the package)")


def scenarios_dir() -> Path:
    """The bundled scenarios' folder."""
    return data_root() / "scenarios"


def networks_dir() -> Path:
    """The bundled networks' folder."""
    return data_root() / "networks"


def bundled_scenario(name: str) -> Path:
    """The bundled scenario (or study) file ``name`` (``paper.toml``; ``paper`` too)."""
    folder = scenarios_dir()
    file = name if name.endswith(".toml") else f"{name}.toml"
    bundled = {p.name for p in folder.glob("*.toml")}
    path = folder / file
    if file not in bundled:  # a bundled name only: no path, no '..', nothing outside
        import difflib

        names = [p.stem for p in sorted(folder.glob("*.toml"))]
        near = difflib.get_close_matches(Path(name).stem, names, n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else f"; bundled: {', '.join(names)}"
        raise BundledError(f"no bundled scenario '{name}'{hint}")
    return path


def kind(raw: dict) -> str:
    """What a bundled file is: a ``study`` (sweep), an ``explore`` design sweep or a
    ``scenario`` (run)."""
    if "variants" in raw or "grid" in raw:
        return "study"
    if "keys" in raw and "method" in raw:
        return "explore"
    return "scenario"


#: The command that runs each kind of bundled file.
COMMAND = {"scenario": "run", "study": "sweep", "explore": "explore"}


def listing() -> list[tuple[str, str, str]]:
    """``(name, kind, description)`` of every bundled file, by name."""
    out = []
    for path in sorted(scenarios_dir().glob("*.toml")):
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
        out.append((path.stem, kind(raw), str(raw.get("description", "")).strip()))
    return out


def _needs(path: Path) -> list[Path]:
    """The bundled scenario files ``path`` reads: itself, the file it ``extends`` and a
    study's or explore file's ``scenario``, recursively."""
    out, todo = [], [path]
    while todo:
        p = todo.pop()
        if p in out:
            continue
        out.append(p)
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
        for key in ("extends", "scenario"):
            if isinstance(raw.get(key), str):
                need = (p.parent / raw[key]).resolve()
                if need.parent != path.parent.resolve():
                    raise BundledError(f"{p.name}: {key} = {raw[key]!r} is not a bundled "
                                       "scenario file")
                todo.append(need)
    return out


def copy_out(name: str, dest: str | Path) -> tuple[Path, list[Path], int]:
    """Copy the bundled ``name`` into ``dest`` as ``dest/scenarios/<name>.toml``, with the
    scenario files it reads beside it and the bundled ``networks/`` beside that folder
    (the layout its relative paths expect). A file already there with the same bytes is
    left; one with other bytes is never overwritten (BundledError, nothing copied).
    Returns (the copied scenario, the files written, how many were there already)."""
    src_root = data_root()
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise BundledError(f"{dest}: exists and is not a folder")
    main = bundled_scenario(name)
    pairs = [(p, dest / "scenarios" / p.name) for p in _needs(main)]
    nets = src_root / "networks"
    pairs += [(p, dest / "networks" / p.relative_to(nets)) for p in sorted(nets.rglob("*"))
              if p.is_file() and "__pycache__" not in p.parts]
    todo = []
    for src, dst in pairs:
        for part in [dst, *dst.parents]:  # a symlink inside DIR writes elsewhere
            if part == dest:
                break
            if part.is_symlink():
                raise BundledError(f"{part}: is a symbolic link; not written through "
                                   "(choose another folder)")
        if dst.exists():
            if not dst.is_file() or dst.read_bytes() != src.read_bytes():
                raise BundledError(f"{dst}: exists and differs from the bundled file; "
                                   "not overwritten (choose another folder)")
            continue
        todo.append((src, dst))
    for src, dst in todo:
        dst.parent.mkdir(parents=True, exist_ok=True)
        _copy_new(src, dst)
    return dest / "scenarios" / main.name, [dst for _, dst in todo], len(pairs) - len(todo)


def _copy_new(src: Path, dst: Path) -> None:
    """``src`` to ``dst``, whole or not at all: written to a temporary file beside it and
    linked into place, which fails where anything (a file, a link) has appeared at
    ``dst`` meanwhile; a full disk leaves no cut copy behind."""
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".part", dir=dst.parent)
    try:
        with os.fdopen(fd, "wb") as f, open(src, "rb") as s:
            shutil.copyfileobj(s, f)
        try:
            os.link(tmp, dst)
        except FileExistsError:
            raise BundledError(f"{dst}: appeared while copying; not overwritten") from None
    finally:
        os.unlink(tmp)
