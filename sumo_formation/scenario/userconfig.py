"""A user's SUMO configuration named by ``sumo.config``, as a scenario reads it: the file
checked (a regular file of bounded size, its route and additional files present), its
options (read by :mod:`sumo_formation.sumo.sumocfg`) as the defaults of ``[road]`` and
``[sumo]``, and the ``[sumo]`` keys whose option the config may keep (:data:`DEFERRABLE`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from ..sumo.sumocfg import read_sumocfg, sumocfg_files
from .files import read_text
from .reader import _show

#: ``[sumo]`` keys whose SUMO option the user's config may set instead: when the scenario
#: does not set the key, the config's value holds (the option is not given to SUMO).
#: What the package needs to measure (outputs, SSM device, precision, the collision
#: gap rule) is always the package's; step length and seed are passed resolved.
DEFERRABLE = {"lateral_resolution_m": "lateral-resolution",
              "collision_action": "collision.action",
              "collision_check_junctions": "collision.check-junctions",
              "time_to_teleport_s": "time-to-teleport"}


def _user_config(file: str, table: Any) -> tuple[Path, dict] | None:
    """``sumo.config`` read: (resolved path, its options), None when not set."""
    if not isinstance(table, dict) or table.get("config", "") == "":
        return None
    value = table["config"]
    if not isinstance(value, str):
        raise ScenarioError(file, "sumo.config", f"must be a file name, got {_show(value)}")
    path = Path(value)
    # a regular file of at most MAX_FILE_BYTES (a FIFO or a device is not opened)
    read_text(path, file, "sumo.config", what="SUMO configuration")
    try:
        opts = read_sumocfg(path)
    except (OSError, ValueError) as exc:
        raise ScenarioError(file, "sumo.config", f"{path}: cannot be read as a SUMO "
                            f"configuration: {exc}") from None
    for key in ("route-files", "additional-files"):
        for p in sumocfg_files(path, opts.get(key, "")):
            if not p.is_file():
                raise ScenarioError(file, "sumo.config", f"{path}: {key} names {p}: no such file")
    return path, opts


def _config_network(file: str, user: tuple[Path, dict]) -> Path:
    path, opts = user
    nets = sumocfg_files(path, opts.get("net-file", ""))
    if len(nets) != 1:
        raise ScenarioError(file, "sumo.config", f"{path}: names no network (net-file)")
    if not nets[0].is_file():
        raise ScenarioError(file, "sumo.config", f"{path}: its net-file {nets[0]}: no such file")
    return nets[0]


def _config_float(file: str, user: tuple[Path, dict], option: str) -> float:
    text = user[1][option]
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value):
        raise ScenarioError(file, "sumo.config", f"{user[0]}: {option} must be a number of "
                            f"seconds, got {text!r}")
    return value


def _config_int(file: str, user: tuple[Path, dict], option: str) -> int:
    value = _config_float(file, user, option)
    if value != int(value) or value < 0:
        raise ScenarioError(file, "sumo.config", f"{user[0]}: {option} must be an integer "
                            f">= 0, got {user[1][option]!r}")
    return int(value)
