"""The ``[channel]`` section: the V2X channel's two links and the fallback
(docs/channel.md). Every key's default is the ideal channel, so that a section that sets
nothing is today's exact coupling."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from .bounds import MAX_SEED
from .config import (BETWEEN_MESSAGES, BROADCAST_GENERATION, INPUT_GENERATION,
                     LATENCY_MODELS, LOSS_MODELS, ChannelConfig, LinkConfig)
from .reader import _non_negative, _positive, _Reader

#: Most samples of an empirical latency table (latency_file).
MAX_TABLE_SAMPLES = 1_000_000
#: Longest latency a link may hold in flight [s]: its messages wait in a buffer of
#: max_latency_s / dt slots per vehicle.
MAX_LATENCY_S = 10.0


def _unit(x: float) -> str | None:
    return None if 0.0 <= x <= 1.0 else "must be in [0, 1]"


def _latency_table(r: _Reader, path: str) -> tuple[float, ...]:
    """The samples of an empirical latency table: a CSV file with a ``latency_s`` column
    (one measured latency per row, seconds)."""
    if not path:
        raise r.fail("latency_file", 'is required with latency = "table" (a CSV file with '
                     "a latency_s column)")
    p = Path(path)
    if not p.is_file():
        raise r.fail("latency_file", f"no such file: {path}")
    try:
        with p.open(newline="", encoding="utf-8") as fh:
            rows = csv.DictReader(fh)
            if rows.fieldnames is None or "latency_s" not in rows.fieldnames:
                raise r.fail("latency_file", f"{path}: no latency_s column (got "
                             f"{', '.join(rows.fieldnames or []) or 'no header'})")
            out = []
            for line, row in enumerate(rows, start=2):
                if len(out) >= MAX_TABLE_SAMPLES:
                    raise r.fail("latency_file", f"{path}: more than {MAX_TABLE_SAMPLES} "
                                 "samples")
                try:
                    val = float(row["latency_s"])
                except (TypeError, ValueError):
                    raise r.fail("latency_file", f"{path}, line {line}: latency_s must be "
                                 f"a number, got {row['latency_s']!r}") from None
                if not (math.isfinite(val) and val >= 0.0):
                    raise r.fail("latency_file", f"{path}, line {line}: latency_s must be "
                                 f"a finite number >= 0, got {val!r}")
                out.append(val)
    except UnicodeDecodeError:
        raise r.fail("latency_file", f"{path}: not UTF-8 text") from None
    except OSError as exc:
        raise r.fail("latency_file", f"{path}: {exc.strerror or exc}") from None
    if not out:
        raise r.fail("latency_file", f"{path}: no samples")
    return tuple(out)


def _link(file: str, table: Any, name: str, dt: float) -> LinkConfig:
    r = _Reader(file, f"channel.{name}", table)
    choices = BROADCAST_GENERATION if name == "broadcast" else INPUT_GENERATION
    generation = r.text("generation", choices[0], choices=choices)
    cam = generation == "cam"
    period = r.number("period_s", 0.1, check=_positive)
    cam_max = r.number("cam_max_s", 1.0, check=_positive)
    latency = r.text("latency", "constant", choices=LATENCY_MODELS)
    lat = r.number("latency_s", 0.0, check=_non_negative)
    lat_min = r.number("latency_min_s", 0.0, check=_non_negative)
    lat_max = r.number("latency_max_s", 0.0, check=_non_negative)
    shape = r.number("latency_shape", 2.0, check=_positive)
    lat_file = r.text("latency_file", "")
    max_lat = r.number("max_latency_s", 1.0, check=_non_negative)
    loss = r.text("loss", "bernoulli", choices=LOSS_MODELS)
    loss_p = r.number("loss_p", 0.0, check=_unit)
    burst = r.number("burst_s", 0.5, check=_positive)
    range_m = r.number("range_m", 500.0, check=_positive)
    size = r.integer("message_bytes", 0, minimum=0, maximum=1 << 20)
    r.done()
    if generation == "periodic" or cam:
        if period < dt * (1 - 1e-9):
            raise r.fail("period_s", f"must be >= simulation.dt_s = {dt:g}, got {period:g}")
    if cam and cam_max < period:
        raise r.fail("cam_max_s", f"must be >= channel.{name}.period_s = {period:g}, got "
                     f"{cam_max:g}")
    if max_lat > MAX_LATENCY_S:
        raise r.fail("max_latency_s", f"must be <= {MAX_LATENCY_S:g} s (a link's messages "
                     f"in flight are buffered per vehicle), got {max_lat:g}")
    if latency == "uniform" and lat_max < lat_min:
        raise r.fail("latency_max_s", f"must be >= channel.{name}.latency_min_s = "
                     f"{lat_min:g}, got {lat_max:g}")
    if latency == "gamma" and lat <= 0:
        raise r.fail("latency_s", 'must be > 0 with latency = "gamma" (its mean)')
    table_vals = _latency_table(r, lat_file) if latency == "table" else ()
    if loss == "gilbert_elliott" and loss_p >= 1.0:
        raise r.fail("loss_p", 'must be < 1 with loss = "gilbert_elliott" (the chain must '
                     "leave its bad state)")
    if loss == "distance" and name == "input":
        raise r.fail("loss", 'loss = "distance" is for the broadcast (the input travels '
                     "inside the vehicle, at no distance)")
    return LinkConfig(generation, period, cam_max, latency, lat, lat_min, lat_max, shape,
                      lat_file, table_vals, max_lat, loss, loss_p, burst, range_m, size)


def _channel(file: str, table: Any, seed: int, dt: float) -> ChannelConfig:
    r = _Reader(file, "channel", table)
    own_seed = r.integer("seed", seed, minimum=0, maximum=MAX_SEED)
    broadcast = _link(file, r.raw("broadcast", {}), "broadcast", dt)
    inp = _link(file, r.raw("input", {}), "input", dt)
    between = r.text("between", "predict", choices=BETWEEN_MESSAGES)
    age = r.number("fallback_age_s", math.inf, check=_positive, allow_inf=True)
    gap_t = r.number("fallback_time_gap_s", 1.5, check=_non_negative)
    gap_m = r.number("fallback_gap_m", 5.0, check=_non_negative)
    radar = r.number("radar_range_m", 150.0, check=_positive)
    r.done()
    return ChannelConfig(own_seed, broadcast, inp, between, age, gap_t, gap_m, radar)
