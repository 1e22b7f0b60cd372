"""``--set key=value`` overrides: a TOML value (else a string) put into the raw data at a
dotted key, array entries by index (``vehicles.0.mass_kg=2000``)."""

from __future__ import annotations

import tomllib
from typing import Any

from ..errors import ScenarioError
from .bounds import MAX_NESTING
from .files import _parse_toml, _TooDeep


def parse_override(item: str, file: str = "--set") -> tuple[str, Any]:
    """Split ``key=value``; the value is read as a TOML value, else taken as a string."""
    if "=" not in item:
        raise ScenarioError("--set", item, "expected key=value")
    key, text = (s.strip() for s in item.split("=", 1))
    if not key:
        raise ScenarioError("--set", item, "expected key=value")
    try:
        value = _parse_toml(f"v = {text}")["v"]
    except _TooDeep:
        raise ScenarioError(file, key, f"the value nests arrays or tables deeper than "
                            f"{MAX_NESTING - 1} levels, more than any scenario needs "
                            "(from --set)") from None
    except tomllib.TOMLDecodeError:
        value = text
    return key, value


def apply_override(raw: dict, item: str, file: str = "--set") -> str:
    """Apply one ``key=value`` override to the raw TOML data in place; return the key."""
    key, value = parse_override(item, file)
    parts = key.split(".")
    if len(parts) > MAX_NESTING:
        raise ScenarioError(file, key[:60] + "...", f"a key of {len(parts)} parts, more than "
                            f"any scenario nests ({MAX_NESTING}) (from --set)")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            node = _list_item(node, part, where, file)
        else:
            node = node.setdefault(part, {})
        if not isinstance(node, (dict, list)):
            raise ScenarioError(file, where, f"is not a table, cannot set {key} (from --set)")
    last = parts[-1]
    if isinstance(node, list):
        idx = _list_index(node, last, key, file)
        node[idx] = value
    else:
        node[last] = value
    return key


def _list_index(node: list, part: str, where: str, file: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ScenarioError(file, where, f"no entry {part!r} in an array of {len(node)} (from --set)")
    return int(part)


def _list_item(node: list, part: str, where: str, file: str) -> Any:
    return node[_list_index(node, part, where, file)]
