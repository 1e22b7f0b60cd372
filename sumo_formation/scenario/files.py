"""A scenario's file as raw TOML data: its text (a regular file of bounded size), parsed
(bounded nesting), ``extends`` (the file it builds on, merged under it) and the file names
in it resolved against the file that names them."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from .bounds import MAX_FILE_BYTES, MAX_NESTING
from .reader import _show


def read_text(path: Path, file: str, key: str, what: str = "scenario") -> str:
    """The text of a scenario (or study: ``what``) file: a regular file of at most
    MAX_FILE_BYTES, checked before anything is read (a FIFO, a device or a folder is
    refused, not read); ScenarioError(file, key, ...) otherwise."""
    import stat

    try:
        mode = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(file, key, "no such file" if key == "(file)"
                            else f"no such file: {path}") from None
    except OSError as exc:
        raise ScenarioError(file, key, f"cannot be read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode.st_mode):
        kind = ("a folder" if stat.S_ISDIR(mode.st_mode) else "a FIFO (named pipe)"
                if stat.S_ISFIFO(mode.st_mode) else "a device" if
                stat.S_ISCHR(mode.st_mode) or stat.S_ISBLK(mode.st_mode) else "a socket"
                if stat.S_ISSOCK(mode.st_mode) else "not a file")
        where = "" if key == "(file)" else f"{path} is "
        raise ScenarioError(file, key, f"{where}{kind}, not a regular file: a {what} is "
                            "read from a regular file only")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(file, key, f"cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        where = "" if key == "(file)" else f"{path}: "
        raise ScenarioError(file, key, f"{where}larger than {MAX_FILE_BYTES / 2**20:g} MiB, more "
                            f"than any {what} needs (not read)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(file, key, f"cannot be read: {exc}") from None


def _parse_toml(text: str) -> dict:
    """tomllib.loads; RecursionError (arrays or tables nested thousands deep) as
    _TooDeep, and a result nested deeper than MAX_NESTING as _TooDeep too."""
    try:
        raw = tomllib.loads(text)
    except RecursionError:
        raise _TooDeep() from None
    if _depth(raw) > MAX_NESTING:
        raise _TooDeep()
    return raw


class _TooDeep(Exception):
    pass


def _depth(value: Any) -> int:
    """How deep arrays and tables nest in ``value`` (a scalar: 0), without recursion."""
    deepest, todo = 0, [(value, 1)]
    while todo:
        val, d = todo.pop()
        if isinstance(val, dict):
            val = list(val.values())
        elif not isinstance(val, list):
            continue
        deepest = max(deepest, d)
        if d <= MAX_NESTING:
            todo.extend((v, d + 1) for v in val)
    return deepest


def _read_toml(path: Path, chain: tuple[Path, ...], key: str = "(file)",
               referrer: str | None = None) -> dict:
    """Parse a scenario file; ``extends = "other.toml"`` (relative to the file) merges it
    over the scenario it names: tables key by key, everything else replaced."""
    file = str(path)
    text = read_text(path, referrer or file, key)
    try:
        raw = _parse_toml(text)
    except _TooDeep:
        raise ScenarioError(file, "(syntax)", f"arrays or tables nested deeper than "
                            f"{MAX_NESTING} levels (more than any scenario needs)") from None
    except tomllib.TOMLDecodeError as exc:
        if text.lstrip().startswith("<") and "<configuration" in text[:4000]:
            raise ScenarioError(file, "(file)", "a SUMO configuration, not a scenario: name it "
                                "in a scenario's [sumo] config = \"...\" (see "
                                "scenarios/hamburg.toml)") from None
        raise ScenarioError(file, "(syntax)", f"not valid TOML: {exc}") from None
    _resolve_paths(raw, path.parent, file)
    base = raw.pop("extends", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ScenarioError(file, "extends", f"must be a file name, got {_show(base)}")
    if "\x00" in base:
        raise ScenarioError(file, "extends", "a file name cannot hold a NUL character")
    base_path = (path.parent / base).resolve()
    if base_path in chain or base_path == path.resolve():
        raise ScenarioError(file, "extends", f"{base} extends itself")
    merged = _read_toml(base_path, chain + (path.resolve(),), "extends", file)
    if _names(raw, "sumo", "config"):
        if not _names(raw, "road", "network"):
            _forget_network(merged)  # this file's config brings its network (README)
        if not _sets(raw, "traffic", "enabled"):
            _forget_traffic(merged)  # and its traffic: the package's is off by default
    _deep_merge(merged, raw)
    return merged


def _sets(raw: dict, section: str, key: str) -> bool:
    """Whether the raw data sets ``section.key`` itself, to any value."""
    table = raw.get(section)
    return isinstance(table, dict) and key in table


def _forget_traffic(raw: dict) -> None:
    """Drop an inherited ``traffic.enabled``: with a ``sumo.config`` named after it the
    background is the config's, and the package's own traffic stays off unless the file
    being run (or ``--set``) turns it on."""
    traffic = raw.get("traffic")
    if isinstance(traffic, dict):
        traffic.pop("enabled", None)


def _names(raw: dict, section: str, key: str) -> bool:
    """Whether the raw data sets ``section.key`` itself (``""``, no config, is not set)."""
    table = raw.get(section)
    return isinstance(table, dict) and table.get(key, "") != ""


def _forget_network(raw: dict) -> None:
    """Drop an inherited ``road.network``: a ``sumo.config`` named after it (in a file
    that extends, or by ``--set``) without a network beside it runs on its own network,
    not on the one of the scenario it extends (paper.toml's straight road)."""
    road = raw.get("road")
    if isinstance(road, dict):
        road.pop("network", None)


#: Keys holding file names; a relative one is relative to the file that sets it, or to
#: the working folder when ``--set`` sets it.
PATH_KEYS = (("road", "network"), ("sumo", "config"), ("sumo", "route_files"),
             ("sumo", "additional_files"), ("channel.broadcast", "latency_file"),
             ("channel.input", "latency_file"))


def table_at(raw: dict, section: str) -> dict | None:
    """The table at a dotted ``section`` of raw scenario data (``channel.input``), or
    None where some part of the path is not a table."""
    table: object = raw
    for part in section.split("."):
        table = table.get(part) if isinstance(table, dict) else None
    return table if isinstance(table, dict) else None


def _resolve_paths(raw: dict, folder: Path, file: str) -> None:
    for section, key in PATH_KEYS:
        table = table_at(raw, section)
        if table is None:
            continue

        def resolve(value: str) -> str:
            if "\x00" in value:  # no file system takes it (os.stat: ValueError)
                raise ScenarioError(file, f"{section}.{key}",
                                    "a file name cannot hold a NUL character")
            return value if not value or Path(value).is_absolute() else \
                str((folder / value).resolve())

        if isinstance(table.get(key), str):
            table[key] = resolve(table[key])
        elif isinstance(table.get(key), list):
            table[key] = [resolve(v) if isinstance(v, str) else v for v in table[key]]


def _deep_merge(into: dict, over: dict) -> None:
    for key, val in over.items():
        if isinstance(val, dict) and isinstance(into.get(key), dict):
            _deep_merge(into[key], val)
        else:
            into[key] = val
