"""Reading one table of a scenario's raw TOML data: :class:`_Reader` (the keys it used,
errors naming the file and the key) and the value checks the section readers share."""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any, Callable, Sequence

from ..errors import ScenarioError
from .bounds import MAX_STEPS
from .config import SECTIONS


class _Reader:
    """Reads one table of the raw TOML, remembering which keys were used."""

    def __init__(self, file: str, prefix: str, table: Any):
        self.file, self.prefix = file, prefix
        if not isinstance(table, dict):
            raise ScenarioError(file, prefix, f"must be a table, got {_tname(table)}")
        self.table = table
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, problem: str) -> ScenarioError:
        return ScenarioError(self.file, self.key(name), problem)

    def raw(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name in self.table:
            return self.table[name]
        if default is ...:
            raise self.fail(name, "is required")
        return default

    def number(self, name: str, default: Any = ..., *, check: Callable[[float], str | None] | None = None,
               allow_inf: bool = False) -> float:
        val = self.raw(name, default)
        out = _as_float(val, allow_inf)
        if out is None:
            kind = "a finite number" if not allow_inf else "a number"
            raise self.fail(name, f"must be {kind}, got {_show(val)}")
        if check is not None and (msg := check(out)):
            raise self.fail(name, f"{msg}, got {_show(val)}")
        return out

    def integer(self, name: str, default: Any = ..., *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        val = self.raw(name, default)
        if isinstance(val, bool) or not isinstance(val, int):
            raise self.fail(name, f"must be an integer, got {_show(val)}")
        if minimum is not None and val < minimum:
            raise self.fail(name, f"must be >= {minimum}, got {val}")
        if maximum is not None and val > maximum:
            raise self.fail(name, f"must be <= {maximum}, got {val}")
        return val

    def text(self, name: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        val = self.raw(name, default)
        if not isinstance(val, str):
            raise self.fail(name, f"must be a string, got {_show(val)}")
        if choices is not None and val not in choices:
            near = difflib.get_close_matches(val, choices, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise self.fail(name, f"must be one of {', '.join(choices)}; got {val!r}{hint}")
        return val

    def vector(self, name: str, default: Any = ..., *, length: int | None = None,
               min_length: int = 1) -> tuple[float, ...]:
        val = self.raw(name, default)
        return _vector(val, length, min_length, lambda p: self.fail(name, p))

    def table_list(self, name: str) -> list:
        val = self.raw(name)
        if not isinstance(val, list) or not val or not all(isinstance(x, dict) for x in val):
            raise self.fail(name, "must be a non-empty array of tables")
        return val

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            name = unknown[0]
            # the top level's known names are every section's, whatever this file uses
            known = sorted(set(SECTIONS) | self.used) if not self.prefix else sorted(self.used)
            value = self.table[name]
            section = not self.prefix and (isinstance(value, dict) or (
                isinstance(value, list) and value and all(isinstance(x, dict) for x in value)))
            raise self.fail(name, f"unknown {'section' if section else 'key'} {name!r} "
                            f"{did_you_mean(name, known)}")


def did_you_mean(name: str, known: Sequence[str]) -> str:
    """``(did you mean 'x'?)`` for the known name closest to a mistyped ``name``
    (difflib), else ``(expected one of: ...)`` listing them."""
    near = difflib.get_close_matches(name, known, n=1)
    if near:
        return f"(did you mean {near[0]!r}?)"
    return f"(expected one of: {', '.join(known)})"


def _tname(val: Any) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(val), type(val).__name__)


def _show(val: Any) -> str:
    text = repr(val)
    return text if len(text) <= 60 else text[:57] + "..."


def _as_float(val: Any, allow_inf: bool) -> float | None:
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        return None
    out = float(val)
    if math.isnan(out) or (math.isinf(out) and not allow_inf):
        return None
    return out


def _vector(val: Any, length: int | None, min_length: int, fail: Callable[[str], ScenarioError]):
    want = f"{length} numbers" if length else f"at least {min_length} number(s)"
    if not isinstance(val, list):
        raise fail(f"must be an array of {want}, got {_show(val)}")
    nums = [_as_float(x, False) for x in val]
    if any(x is None for x in nums):
        raise fail(f"must be an array of finite numbers, got {_show(val)}")
    if (length is not None and len(nums) != length) or len(nums) < min_length:
        raise fail(f"must be an array of {want}, got {len(nums)}")
    return tuple(nums)


def _positive(x: float) -> str | None:
    return None if x > 0 else "must be > 0"


def _non_negative(x: float) -> str | None:
    return None if x >= 0 else "must be >= 0"


def _multiple(value: float, step: float) -> bool:
    ratio = value / step
    if not math.isfinite(ratio) or abs(ratio) > 2.0 ** 62:  # no count of steps
        return False
    k = round(ratio)
    return k >= 0 and abs(k * step - value) <= 1e-9 * max(1.0, abs(value))


def _count(r: "_Reader", name: str, value: float, step: float, step_key: str,
           what: str) -> None:
    """Refuse ``value / step`` above MAX_STEPS (before it is rounded or allocated)."""
    ratio = value / step
    if not ratio <= MAX_STEPS:  # (also inf)
        raise r.fail(name, f"gives {ratio:.3g} {what} ({r.key(name)} / {step_key}); at most "
                     f"{MAX_STEPS:.0e}, got {value:g}")


def _at_most(r: "_Reader", name: str, value: float, limit: float, why: str) -> None:
    if value > limit:
        raise r.fail(name, f"must be <= {limit:g} ({why}), got {value:g}")



def _string_list(r: _Reader, name: str, default: Any = ...) -> tuple[str, ...]:
    val = r.raw(name, default)
    if not isinstance(val, list) or not all(isinstance(x, str) and x for x in val):
        raise r.fail(name, f"must be an array of non-empty strings, got {_show(val)}")
    return tuple(val)


def _boolean(r: _Reader, name: str, default: Any = ...) -> bool:
    val = r.raw(name, default)
    if not isinstance(val, bool):
        raise r.fail(name, f"must be true or false, got {_show(val)}")
    return val


def _file_list(r: _Reader, name: str) -> tuple[str, ...]:
    files = _string_list(r, name, [])
    for f in files:
        if not Path(f).is_file():
            raise r.fail(name, f"no such file: {f}")
    return files
