"""Where a run's samples and trigger events go: held in memory, or streamed to CSV.

A *sample sink* holds rows of ``(sample, vehicle, axis)`` arrays (times, x, v, ref, err,
w, u, a) and feeds every chunk it completes to the run's
:class:`~sumo_formation.record.metrics.RunningMetrics`; an *event sink* keeps the
triggers and feeds them likewise. Both kinds write the same bytes:
:class:`StreamedSamples` formats rows as pandas' ``to_csv`` formats the frame of
:class:`MemorySamples` once :func:`~sumo_formation.fileio.csv_round` has rounded each
column to its kind's decimals (the shortest repr of the rounded value, no ``-0.0``, NaN as
an empty field). Once numba is loaded (a run), vehicles.csv's lines are written by a
compiled twin of that formatter (:func:`_format_samples`, the same bytes), and those of
events.csv by :func:`_format_events` once a process has written a few thousand.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._jit import HAVE_NUMBA, njit
from ..fileio import atomic_write, csv_decimals, csv_round
from .columns import EVENT_COLUMNS, FLUSH_ROWS, VEHICLE_COLUMNS
from .metrics import AXES

if TYPE_CHECKING:  # pragma: no cover - pandas is imported where a table is asked for
    import pandas as pd

#: Wall time [s] after which a streamed file gets the complete lines it holds, full
#: buffer or not: a process that dies loses at most about this much of its record.
SYNC_S = 1.0
_NAMES = ("x", "v", "ref", "err", "w", "u", "a")
#: Decimals of vehicles.csv's time and of each of x ... a (their x columns' names).
_TIME_DEC = csv_decimals("time_s")
_DECIMALS = tuple(csv_decimals(c) for c in ("x_m", "vx_mps", "ref_x_m", "err_x_m",
                                            "w_x_mps2", "u_x_mps2", "a_x_mps2"))
_VALUE_DEC = csv_decimals(EVENT_COLUMNS[3])


def _num(v: float) -> str:
    """A (rounded) float as pandas' to_csv writes it: the shortest repr, NaN as an empty
    field."""
    return "" if v != v else repr(v)


def _field(text: str) -> str:
    """A string field as the csv module quotes it (minimal quoting)."""
    if any(c in text for c in ',"\r\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


def sample_text(times, x, v, ref, err, w, u, a, id_fields) -> str:
    """vehicles.csv's lines of these samples (``times`` rounded, (m,); the rest (m, n,
    2)), as :func:`~sumo_formation.fileio.to_csv` writes their frame: each column rounded
    to its decimals (:data:`~sumo_formation.fileio.CSV_DECIMALS`), the shortest repr, NaN
    an empty field, the ids quoted as the csv module quotes them (``id_fields``)."""
    times = csv_round(times, _TIME_DEC)
    x, v, ref, err, w, u, a = (csv_round(arr, d) for arr, d in
                               zip((x, v, ref, err, w, u, a), _DECIMALS))
    cols = np.stack([x[..., 0], x[..., 1], v[..., 0], v[..., 1], ref[..., 0], ref[..., 1],
                     err[..., 0], err[..., 1], w[..., 0], w[..., 1], u[..., 0], u[..., 1],
                     a[..., 0], a[..., 1]], axis=-1)  # (m, n, 14)
    if "numba" in sys.modules and HAVE_NUMBA and times.size and len(id_fields):
        # a run (numba is loaded): the compiled formatter
        text = _compiled_text(times, cols, id_fields)
        if text is not None:
            return text
    cols = cols.tolist()
    fmt = "%s,%s," + ",".join(["%r"] * 14) + "\n"
    lines = []
    for tt, rows in zip(times.tolist(), cols):
        ts = _num(tt)
        lines.extend([fmt % (ts, vid, *row) for vid, row in zip(id_fields, rows)])
    text = "".join(lines)
    if "nan" in text:  # NaN is an empty field, as pandas writes it
        text = "".join(ts_ + "," + vid + "," + ",".join(map(_num, row)) + "\n"
                       for ts_, rows in zip(map(_num, times.tolist()), cols)
                       for vid, row in zip(id_fields, rows))
    return text


#: Decimals of vehicles.csv's 16 columns (time, then the 14 numbers), for the compiled
#: formatter.
_ROW_DECIMALS = np.array((_TIME_DEC,) + tuple(d for d in _DECIMALS for _ in AXES),
                         dtype=np.int64)


def _compiled_text(times, cols, id_fields) -> str | None:
    """:func:`sample_text`'s lines written by :func:`_format_samples` (compiled), None
    when a value is one it leaves to ``repr`` (infinities, |x| >= 1e8)."""
    ids = [f.encode("utf-8") for f in id_fields]
    id_bytes = np.frombuffer(b"".join(ids) or b"\0", dtype=np.uint8)
    id_end = np.cumsum([len(b) for b in ids], dtype=np.int64)
    m, n = cols.shape[0], cols.shape[1]
    # a line: 16 numbers, 15 commas and the newline, and the vehicle's field
    out = np.empty(m * (n * 16 * (_WIDEST + 1) + int(id_end[-1])), dtype=np.uint8)
    end = _format_samples(np.ascontiguousarray(times, dtype=float),
                          np.ascontiguousarray(cols, dtype=float), _ROW_DECIMALS, id_bytes,
                          id_end, out)
    return None if end < 0 else out[:end].tobytes().decode("utf-8")


#: The most characters :func:`_put_number` writes for one value: '-', 8 digits, '.', 6.
_WIDEST = 16


@njit(cache=True, nogil=True)
def _put_digits(k, out, pos):
    """Write the decimal digits of the integer ``k`` >= 0; the position after them."""
    digits = 1
    t = k
    while t >= 10:
        t //= 10
        digits += 1
    for p in range(digits - 1, -1, -1):
        out[pos + p] = 48 + k % 10
        k //= 10
    return pos + digits


@njit(cache=True, nogil=True)
def _put_number(y, decimals, out, pos):
    """Write ``y`` (a float rounded to ``decimals`` by csv_round) into ``out`` at ``pos``
    as pandas' to_csv writes it (``repr(y)``, NaN an empty field); the position after
    it, or -1 for a value this leaves to ``repr`` (infinities, |y| >= 1e8).

    Why this is repr: y is the double nearest to k / 10**decimals (numpy's round: rint
    of y * 10**decimals, divided by 10**decimals), k an integer below 1e14; a decimal of
    at most 15 significant digits is the only one of that length or shorter that reads
    back as its double, so the shortest repr is k / 10**decimals without its trailing
    zeros, which Python writes positionally from 1e-4 up (one digit kept after the
    point) and below as d.ddde-XX."""
    if y != y:  # NaN: an empty field
        return pos
    if y == 0.0:
        out[pos] = 48
        out[pos + 1] = 46
        out[pos + 2] = 48
        return pos + 3
    a = abs(y)
    if not a < 1e8:
        return -1
    if y < 0.0:
        out[pos] = 45
        pos += 1
    scale = 1
    for _ in range(decimals):
        scale *= 10
    k = np.int64(np.rint(a * scale))
    if a < 1e-4:  # d[.ddd]e-XX: k's digits without trailing zeros
        exponent = decimals
        t = k
        while t >= 10:
            t //= 10
            exponent -= 1
        while k % 10 == 0:
            k //= 10
        first = pos
        pos = _put_digits(k, out, pos + 1)
        out[first] = out[first + 1]  # the first digit, then the point (if any more)
        if pos == first + 2:
            pos -= 1
        else:
            out[first + 1] = 46
        out[pos] = 101
        out[pos + 1] = 45
        out[pos + 2] = 48 + exponent // 10
        out[pos + 3] = 48 + exponent % 10
        return pos + 4
    pos = _put_digits(k // scale, out, pos)
    out[pos] = 46
    frac = k % scale
    if frac == 0:
        out[pos + 1] = 48
        return pos + 2
    keep = decimals
    while frac % 10 == 0:  # trailing zeros dropped
        frac //= 10
        keep -= 1
    for p in range(keep, 0, -1):
        out[pos + p] = 48 + frac % 10
        frac //= 10
    return pos + keep + 1


@njit(cache=True, nogil=True)
def _format_samples(times, cols, decimals, id_bytes, id_end, out):
    """vehicles.csv's lines of ``times`` (m,) and ``cols`` (m, n, 14), each value
    rounded to its column's ``decimals`` (time first), the vehicles' fields ``id_bytes``
    (UTF-8, the i-th ending at ``id_end[i]``), into ``out``: the bytes written, or -1
    when a value is one :func:`_put_number` leaves to ``repr``."""
    pos = 0
    for r in range(cols.shape[0]):
        for i in range(cols.shape[1]):
            pos = _put_number(times[r], decimals[0], out, pos)
            if pos < 0:
                return -1
            out[pos] = 44
            pos += 1
            for b in range(id_end[i - 1] if i > 0 else 0, id_end[i]):
                out[pos] = id_bytes[b]
                pos += 1
            for c in range(cols.shape[2]):
                out[pos] = 44
                pos = _put_number(cols[r, i, c], decimals[c + 1], out, pos + 1)
                if pos < 0:
                    return -1
            out[pos] = 10
            pos += 1
    return pos


def event_text(k, i, j, values, dt: float, id_fields) -> str:
    """events.csv's lines of these triggers (global step, vehicle, axis, value), as
    :func:`~sumo_formation.fileio.to_csv` writes their frame (see :func:`sample_text`).
    Once numba is loaded (a run) and the process has formatted :data:`COMPILED_EVENTS`
    lines, they are written by :func:`_format_events` (compiled, the same bytes)."""
    k = np.asarray(k, dtype=np.int64)
    if "numba" in sys.modules and HAVE_NUMBA:
        if _EVENT_ROWS[0] >= COMPILED_EVENTS or k.size >= COMPILED_EVENTS:
            text = _compiled_event_text(k, i, j, values, dt, id_fields)
            if text is not None:
                return text
        else:
            _EVENT_ROWS[0] += k.size
    # a step's time is formatted once for all its triggers (1000 vehicles: ~10 a step)
    steps, at = np.unique(k, return_inverse=True)
    times = [repr(tt) + "," for tt in csv_round(np.round(steps * dt, 9), _TIME_DEC).tolist()]
    values = csv_round(values, _VALUE_DEC)
    id_axis = [f"{v},{ax}" for v in id_fields for ax in AXES]
    g = (np.asarray(i, dtype=np.int64) * 2 + np.asarray(j, dtype=np.int64)).tolist()
    text = "".join([f"{times[a]}{id_axis[b]},{val!r}\n" for a, b, val in
                    zip(at.tolist(), g, np.asarray(values).tolist())])
    if "nan" in text:  # NaN is an empty field, as pandas writes it
        t = csv_round(np.round(k * dt, 9), _TIME_DEC).tolist()
        text = "".join(f"{_num(tt)},{id_fields[a]},{AXES[b]},{_num(val)}\n" for tt, a, b, val
                       in zip(t, np.asarray(i).tolist(), np.asarray(j).tolist(),
                              np.asarray(values).tolist()))
    return text


def _event_table(id_fields) -> tuple:
    """The ``vehicle,axis`` fields of events.csv (the i-th vehicle's axis j at 2 i + j),
    as UTF-8 bytes and the end of each; the last table built is kept (a run formats its
    triggers with the same fields); None unless the fields are strings."""
    key = tuple(id_fields)
    if _EVENT_TABLE[0] != key:
        if not all(type(v) is str for v in key):
            return None
        cells = [f"{v},{ax}".encode("utf-8") for v in id_fields for ax in AXES]
        tab = np.frombuffer(b"".join(cells) or b"\0", dtype=np.uint8)
        ends = np.cumsum([len(c) for c in cells], dtype=np.int64)
        widest = max((len(c) for c in cells), default=0)
        _EVENT_TABLE[:] = [key, (tab, ends, widest)]
    return _EVENT_TABLE[1]


_EVENT_TABLE: list = [None, None]
#: Lines of events.csv a process formats in Python before the compiled formatter takes
#: over (loading it from numba's cache costs about 10 ms, the Python lines about 0.8
#: us each: a run with few triggers, as the paper scenario's 2 200, never loads it).
COMPILED_EVENTS = 10_000
_EVENT_ROWS = [0]  # the lines formatted in Python so far (with numba loaded)
#: Lines of values left to repr (each its own compiled call) past which a call's lines
#: are all written by the Python formatter.
_LEFT_TO_REPR = 64
#: 5**s for the scales :func:`_put_shortest` uses.
_POW5 = np.array([5 ** s for s in range(28)], dtype=np.uint64)
#: The most characters :func:`_put_shortest` writes for one value ('-0.000' and 17
#: digits; '-d.' 16 digits 'e-XX' is shorter).
_SHORTEST_WIDEST = 24


def _compiled_event_text(k, i, j, values, dt, id_fields) -> str | None:
    """:func:`event_text`'s lines written by :func:`_format_events` (compiled), the
    lines of values it leaves to ``repr`` by :func:`event_text`'s Python lines; None
    for input the Python lines take otherwise (indices out of range, lengths that
    differ)."""
    if k.ndim != 1:
        return None
    m = k.shape[0]
    n = len(id_fields)
    i = np.asarray(i)
    j = np.asarray(j)
    values = np.asarray(values)
    if (i.shape != (m,) or j.shape != (m,) or values.shape != (m,)
            or i.dtype.kind not in "iu" or j.dtype.kind not in "iu" or not m or not n):
        return None
    if i.min() < 0 or i.max() >= n or j.min() < 0 or j.max() > 1:
        return None
    times = csv_round(np.round(k * dt, 9), _TIME_DEC)  # as event_text's Python lines
    vals = csv_round(values, _VALUE_DEC)
    table = _event_table(id_fields)
    if table is None:
        return None
    tab, ends, widest = table
    g = i.astype(np.int64) * 2 + j.astype(np.int64)
    out = np.empty(m * (_WIDEST + widest + _SHORTEST_WIDEST + 3), dtype=np.uint8)
    times = np.ascontiguousarray(times, dtype=float)
    vals = np.ascontiguousarray(vals, dtype=float)
    bits = vals.view(np.uint64)
    dec = -1 if _VALUE_DEC is None else _VALUE_DEC
    parts = []
    r = left = 0
    while True:
        end, r = _format_events(times, _TIME_DEC, g, vals, bits, dec, tab, ends, out, r)
        parts.append(out[:end].tobytes().decode("utf-8"))
        if r >= m:
            break
        # a value the compiled formatter leaves to repr (infinities, huge or tiny
        # values): its line in Python; the Python lines for all if there are many
        left += 1
        if left > _LEFT_TO_REPR:
            return None
        tt, val = times[r].item(), vals[r].item()
        parts.append(f"{_num(tt)},{id_fields[g[r] >> 1]},{AXES[g[r] & 1]},{_num(val)}\n")
        r += 1
        if r >= m:
            break
    return "".join(parts)


@njit(cache=True, nogil=True)
def _mul128(a, b):
    """The product of the uint64 ``a`` and ``b`` as its high and low 64-bit words."""
    mask = np.uint64(0xFFFFFFFF)
    s32 = np.uint64(32)
    a0, a1 = a & mask, a >> s32
    b0, b1 = b & mask, b >> s32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> s32) + (p01 & mask) + (p10 & mask)
    lo = (mid << s32) | (p00 & mask)
    hi = p11 + (p01 >> s32) + (p10 >> s32) + (mid >> s32)
    return hi, lo


@njit(cache=True, nogil=True)
def _shift128(hi, lo, n):
    """(hi, lo) >> n (2 <= n <= 64) as a uint64 (and False: it does not fit), whether
    the bits shifted out are all zero, and those bits compared with half of 2**n (-1,
    0, 1)."""
    one = np.uint64(1)
    if n == 64:
        half = one << np.uint64(63)
        return hi, True, lo == 0, 0 if lo == half else (1 if lo > half else -1)
    un = np.uint64(n)
    if (hi >> un) != 0:
        return np.uint64(0), False, False, 0
    q = (lo >> un) | (hi << np.uint64(64 - n))
    rem = lo & ((one << un) - one)
    half = one << np.uint64(n - 1)
    return q, True, rem == 0, 0 if rem == half else (1 if rem > half else -1)


@njit(cache=True, nogil=True)
def _put_shortest(y, bits, out, pos):
    """Write the float ``y`` (IEEE bits ``bits``) into ``out`` at ``pos`` as ``repr(y)``
    writes it (the shortest decimal that reads back as ``y``, the nearest of those if
    several, the even one of two as near; positional from 1e-4 to below 1e16, else
    d.ddde-XX), NaN an empty field; the position after it, or -1 for a value this
    leaves to ``repr`` (infinities, subnormals, |y| < 1e-11 or >= 1e15).

    Why this is repr: y = M 2**e exactly (M < 2**53), and the decimals that read back as
    y are those strictly inside (y - lower, y + upper), lower and upper half the gaps to
    the neighbouring floats (never hit exactly by a decimal of the scale below: the
    bounds have a factor 2**-n, n >= 2, against an odd or twice odd integer). At the
    scale 10**s where y 10**s has 17 digits, C = 4 M 5**s (and the bounds) times 2**-n
    are exact 128-bit integers shifted; the integers L..U strictly inside are the
    candidates, the most trailing zeros t any of them allows gives the shortest, and the
    candidate of those nearest to y 10**s (of two as near, the even one) is repr's
    digits."""
    if y != y:
        return pos
    expo = np.int64((bits >> np.uint64(52)) & np.uint64(0x7FF))
    mant = bits & np.uint64(0xFFFFFFFFFFFFF)
    if expo == 0:
        if mant != 0:
            return -1  # subnormal
        if bits >> np.uint64(63):
            out[pos] = 45
            pos += 1
        out[pos] = 48
        out[pos + 1] = 46
        out[pos + 2] = 48
        return pos + 3
    a = abs(y)
    if not (a >= 1e-11 and a < 1e15):
        return -1
    e10 = np.int64(math.floor(math.log10(a)))
    s = 16 - e10
    big_m = (np.uint64(1) << np.uint64(52)) | mant
    while True:
        if s > 27 or s < 0:
            return -1
        n = 1077 - expo - s
        if n < 2 or n > 64:  # (1e-11 <= |y| < 1e15: 3 <= n <= 64)
            return -1
        p5 = _POW5[s]
        c_hi, c_lo = _mul128(big_m << np.uint64(2), p5)
        # the lower bound: a quarter ulp below a power of two (the float below is
        # nearer), half an ulp otherwise; the upper half an ulp
        lo_gap = p5 if (mant == 0 and expo > 1) else p5 << np.uint64(1)
        up_gap = p5 << np.uint64(1)
        a_lo = c_lo - lo_gap
        a_hi = c_hi - (np.uint64(1) if a_lo > c_lo else np.uint64(0))
        b_lo = c_lo + up_gap
        b_hi = c_hi + (np.uint64(1) if b_lo < c_lo else np.uint64(0))
        q_a, fit_a, exact_a, _c = _shift128(a_hi, a_lo, n)
        q_b, fit_b, exact_b, _c = _shift128(b_hi, b_lo, n)
        q_c, fit_c, exact_c, cmp_c = _shift128(c_hi, c_lo, n)
        if not (fit_a and fit_b and fit_c) or exact_a or exact_b:
            return -1
        lo_i = q_a + np.uint64(1)  # the bounds are excluded (and never integers)
        hi_i = q_b
        if lo_i <= hi_i:
            break
        s += 1
    # the most trailing zeros a candidate may have
    t = 0
    p = np.uint64(1)
    ten = np.uint64(10)
    while t < 18:
        p10 = p * ten
        first = (lo_i + p10 - np.uint64(1)) // p10
        if first * p10 > hi_i:
            break
        p = p10
        t += 1
    first = (lo_i + p - np.uint64(1)) // p
    last = hi_i // p
    if first == last:
        d = first
    else:  # the candidate nearest to y 10**s / 10**t
        d = q_c // p
        if t == 0:
            tie = cmp_c == 0
            up = cmp_c > 0
        else:
            r = q_c % p
            half = p // np.uint64(2)
            tie = r == half and exact_c
            up = r > half or (r == half and not exact_c)
        if tie:  # exactly halfway: the even one, as repr
            up = (d & np.uint64(1)) == 1
        if up:
            d += np.uint64(1)
        if d < first:
            d = first
        if d > last:
            d = last
    # the digits of d, the point at decpt (y = 0.d1d2... 10**decpt)
    digits = 1
    v = d
    while v >= ten:
        v //= ten
        digits += 1
    decpt = digits + t - s
    if y < 0.0:
        out[pos] = 45
        pos += 1
    if decpt <= -4 or decpt > 16:  # d[.ddd]e-XX, d[.ddd]e+XX
        end = _put_uint(d, digits, out, pos + 1)
        out[pos] = out[pos + 1]  # the first digit, then the point (if any more)
        if digits > 1:
            out[pos + 1] = 46
            pos = end
        else:
            pos += 1
        ex = decpt - 1
        out[pos] = 101
        out[pos + 1] = 45 if ex < 0 else 43
        ex = abs(ex)
        pos += 2
        if ex >= 100:
            out[pos] = 48 + ex // 100
            pos += 1
        out[pos] = 48 + (ex // 10) % 10
        out[pos + 1] = 48 + ex % 10
        return pos + 2
    if decpt <= 0:  # 0.000ddd
        out[pos] = 48
        out[pos + 1] = 46
        pos += 2
        for _ in range(-decpt):
            out[pos] = 48
            pos += 1
        return _put_uint(d, digits, out, pos)
    if decpt >= digits:  # ddd000.0
        pos = _put_uint(d, digits, out, pos)
        for _ in range(decpt - digits):
            out[pos] = 48
            pos += 1
        out[pos] = 46
        out[pos + 1] = 48
        return pos + 2
    end = _put_uint(d, digits, out, pos)  # ddd.ddd: the fraction one place on
    for q in range(end, pos + decpt, -1):
        out[q] = out[q - 1]
    out[pos + decpt] = 46
    return end + 1


@njit(cache=True, nogil=True)
def _put_uint(d, digits, out, pos):
    """Write the ``digits`` decimal digits of the uint64 ``d``; the position after."""
    ten = np.uint64(10)
    for q in range(pos + digits - 1, pos - 1, -1):
        out[q] = 48 + np.int64(d % ten)
        d //= ten
    return pos + digits


@njit(cache=True, nogil=True)
def _format_events(times, time_dec, g, vals, bits, value_dec, tab, ends, out, start):
    """events.csv's lines from row ``start`` on: ``times`` (rounded to the time
    column's decimals), the vehicle-and-axis field ``g`` (the table ``tab`` of UTF-8
    bytes, the g-th ending at ``ends[g]``), ``vals`` (IEEE bits ``bits``; rounded to
    ``value_dec`` decimals, -1: as they are, the shortest repr) into ``out``: the bytes
    written and the row it stopped at, a value left to ``repr`` (or the end)."""
    pos = 0
    prev_t = np.nan
    t_first = 0
    t_len = 0
    for r in range(start, times.shape[0]):
        row = pos
        tt = times[r]
        if tt == prev_t:  # a step's time once (the same bytes)
            for b in range(t_len):
                out[pos + b] = out[t_first + b]
            pos += t_len
        else:
            p = _put_number(tt, time_dec, out, pos)
            if p < 0:
                return row, r
            t_first, t_len, prev_t = pos, p - pos, tt
            pos = p
        out[pos] = 44
        pos += 1
        gi = g[r]
        for b in range(ends[gi - 1] if gi > 0 else 0, ends[gi]):
            out[pos] = tab[b]
            pos += 1
        out[pos] = 44
        pos += 1
        if value_dec < 0:
            p = _put_shortest(vals[r], bits[r], out, pos)
        else:
            p = _put_number(vals[r], value_dec, out, pos)
        if p < 0:
            return row, r
        pos = p
        out[pos] = 10
        pos += 1
    return pos, times.shape[0]


#: Samples formatted at a time when an in-memory record is written.
WRITE_SAMPLES = 5_000
#: Triggers formatted at a time (at least) when an in-memory record is written.
WRITE_EVENTS = 100_000


class _Rows:
    """Arrays of ``rows`` samples: ``times`` (rows,) and x ... a (rows, n, 2)."""

    def _allocate(self, rows: int, n: int) -> None:
        self.times = np.full(rows, np.nan)
        for name in _NAMES:
            setattr(self, name, np.full((rows, n, 2), np.nan))

    def _views(self, start: int, count: int) -> tuple[np.ndarray, ...]:
        sl = slice(start, start + count)
        return (self.times[sl],) + tuple(getattr(self, name)[sl] for name in _NAMES)


class _StreamedFile:
    """A ``.NAME.part`` file in the output folder, renamed to NAME when written."""

    name = ""

    def _open(self, out_dir: Path, header) -> None:
        self.path = out_dir / f".{self.name}.part"
        self._file = open(self.path, "w", encoding="utf-8", newline="")
        self._file.write(",".join(header) + "\n")
        self._file.flush()
        self.closed = False

    def _close_file(self) -> None:
        if not self.closed:
            self._file.close()
            self.closed = True

    def close(self) -> None:
        self._close_file()

    def write(self, out: Path) -> None:
        self.close()
        if self.path != out / self.name:
            os.replace(self.path, out / self.name)
            self.path = out / self.name


class MemorySamples(_Rows):
    """Every sample of the run, preallocated: ``times`` and x ... a hold the whole run."""

    streamed = False

    def __init__(self, n_rec: int, ids: tuple[str, ...], metrics):
        self.ids, self.metrics = ids, metrics
        self._allocate(n_rec, len(ids))
        self.n_recorded = 0
        self._folded = 0

    def record(self, idx: int, t: float, x, v, ref, err, w, u, a) -> None:
        self.times[idx] = t
        self.x[idx], self.v[idx], self.ref[idx], self.err[idx] = x, v, ref, err
        self.w[idx], self.u[idx], self.a[idx] = w, u, a
        self.n_recorded = idx + 1

    def buffers(self, first: int, n_rec: int) -> tuple[np.ndarray, ...]:
        return self._views(first, n_rec)

    def commit(self, first: int, n_rec: int) -> None:
        self.n_recorded = first + n_rec

    def flush(self) -> None:
        """Fold the samples not yet folded into the metrics (all at once)."""
        m = self.n_recorded
        if m > self._folded:
            sl = slice(self._folded, m)
            self.metrics.fold_samples(self._folded, np.round(self.times[sl], 9), self.x[sl],
                                      self.err[sl])
            self._folded = m

    def frame(self) -> pd.DataFrame:
        """The recorded samples as a long table, one row per sample and vehicle."""
        import pandas as pd

        m = self.n_recorded
        n = len(self.ids)
        cols = {
            "time_s": np.repeat(np.round(self.times[:m], 9), n),
            "vehicle": np.tile(np.asarray(self.ids, dtype=object), m),
        }
        for name, arr in (("x_m", self.x), ("vx_mps", self.v), ("ref_x_m", self.ref),
                          ("err_x_m", self.err), ("w_x_mps2", self.w), ("u_x_mps2", self.u),
                          ("a_x_mps2", self.a)):
            for j, ax in enumerate(AXES):
                cols[name.replace("x", ax, 1) if ax == "y" else name] = arr[:m, :, j].reshape(-1)
        return pd.DataFrame(cols, columns=VEHICLE_COLUMNS)

    def chunks(self, rows: int = 200_000):
        """(times [s], x [m] (k, n, 2)) of the recorded samples, in order."""
        m = self.n_recorded
        yield np.round(self.times[:m], 9), self.x[:m]

    def close(self) -> None:
        self.flush()

    def write(self, out: Path) -> None:
        """vehicles.csv: the bytes ``fileio.to_csv(frame(), f)`` writes, formatted as
        the streamed record formats them (:func:`sample_text`, a few times faster)."""
        m = self.n_recorded
        ids = [_field(v) for v in self.ids]

        def write(f) -> None:
            f.write(",".join(VEHICLE_COLUMNS) + "\n")
            for lo in range(0, m, WRITE_SAMPLES):
                hi = min(lo + WRITE_SAMPLES, m)
                f.write(sample_text(np.round(self.times[lo:hi], 9),
                                    *(getattr(self, name)[lo:hi] for name in _NAMES), ids))

        atomic_write(out / "vehicles.csv", write)


class StreamedSamples(_Rows, _StreamedFile):
    """Samples written to ``vehicles.csv`` as they come: ``times`` and x ... a hold the
    rows not yet written, ``base`` the sample index of their first row.

    While the run goes the file is ``.vehicles.csv.part`` in the output folder and holds
    complete lines only; :meth:`write` renames it into place.
    """

    streamed = True
    name = "vehicles.csv"

    def __init__(self, ids: tuple[str, ...], metrics, out_dir: Path, flush_rows: int | None):
        self.ids, self.metrics = ids, metrics
        n = len(ids)
        self.rows = max((FLUSH_ROWS if flush_rows is None else flush_rows) // max(n, 1), 1)
        self._allocate(self.rows, n)
        self.n_recorded = 0
        self.base = 0  # the first sample held (not yet folded into the metrics)
        self.written = 0  # the first sample not yet in the file
        self.rows_written = 0
        self._id_fields = [_field(v) for v in ids]
        self._open(out_dir, VEHICLE_COLUMNS)
        self._synced = time.monotonic()

    def record(self, idx: int, t: float, x, v, ref, err, w, u, a) -> None:
        if idx - self.base >= self.times.shape[0]:
            self.flush()
        r = idx - self.base
        self.times[r] = t
        self.x[r], self.v[r], self.ref[r], self.err[r] = x, v, ref, err
        self.w[r], self.u[r], self.a[r] = w, u, a
        self.n_recorded = idx + 1
        if time.monotonic() - self._synced > SYNC_S:
            self.sync()

    def buffers(self, first: int, n_rec: int) -> tuple[np.ndarray, ...]:
        if first - self.base + n_rec > self.times.shape[0]:
            self.flush()
        if first != self.n_recorded:  # pragma: no cover
            raise ValueError("samples must be recorded in order")
        if n_rec > self.times.shape[0]:  # a long kernel block: grow to it (bounded)
            self._allocate(n_rec, len(self.ids))
        return self._views(first - self.base, n_rec)

    def commit(self, first: int, n_rec: int) -> None:
        self.n_recorded = first + n_rec
        if self.n_recorded - self.base >= self.rows:
            self.flush()
        elif time.monotonic() - self._synced > SYNC_S:
            self.sync()

    def flush(self) -> None:
        """Write the buffered samples (complete lines), fold them into the metrics."""
        m = self.n_recorded - self.base
        if m <= 0:
            return
        self.sync()
        self.metrics.fold_samples(self.base, np.round(self.times[:m], 9), self.x[:m],
                                  self.err[:m])
        self.base = self.n_recorded

    def sync(self) -> None:
        """Write the samples not yet in the file (complete lines) and hand them to the
        OS; they stay buffered for the metrics, which fold whole buffers (the same
        chunks, and so the same sums, whatever the wall clock does)."""
        lo, hi = self.written - self.base, self.n_recorded - self.base
        self._synced = time.monotonic()
        if hi <= lo:
            return
        times = np.round(self.times[lo:hi], 9)
        m = hi - lo
        text = sample_text(times, *(getattr(self, name)[lo:hi] for name in _NAMES),
                           self._id_fields)
        self._file.write(text)
        self._file.flush()
        self.rows_written += m * len(self.ids)
        self.written = self.n_recorded

    def frame(self) -> pd.DataFrame:
        """vehicles.csv read back (everything recorded so far)."""
        import pandas as pd

        if not self.closed:
            self.flush()
        return pd.read_csv(self.path)

    def chunks(self, rows: int = 200_000):
        """(times [s], x [m] (k, n, 2)) read back from the file ``rows`` lines at a time."""
        import pandas as pd

        n = len(self.ids)
        if not self.closed:
            self.flush()
        step = max(rows // n, 1) * n
        for chunk in pd.read_csv(self.path, usecols=["time_s", "x_m", "y_m"], chunksize=step):
            k = len(chunk) // n
            if not k:  # no sample yet (a run stopped before its first): the header only,
                continue  # whose empty columns pandas gives as objects
            times = chunk.time_s.to_numpy(dtype=float)[::n][:k]
            yield np.round(times, 9), chunk[["x_m", "y_m"]].to_numpy(dtype=float)[
                :k * n].reshape(k, n, 2)

    def close(self) -> None:
        if not self.closed:
            self.flush()
        self._close_file()


class MemoryEvents:
    """Every trigger of the run, in memory: (step, vehicle, axis, value) chunks."""

    streamed = False

    def __init__(self, ids: tuple[str, ...], dt: float, metrics):
        self.ids, self.dt, self.metrics = ids, dt, metrics
        self._chunks: list = []
        self._folded = 0
        self.count = 0

    def add(self, k, i, j, values) -> None:
        self._chunks.append((np.asarray(k, dtype=np.int64), i, j, values))
        self.count += len(k)

    def flush(self) -> None:
        """Fold the events not yet folded into the metrics."""
        if self._folded < len(self._chunks):
            new = self._chunks[self._folded:]
            k, i, j = (np.concatenate(c) for c in list(zip(*new))[:3])
            self.metrics.fold_events(k, i, j)
            self._folded = len(self._chunks)

    def frame(self) -> pd.DataFrame:
        """Every trigger: time_s, vehicle, axis, value (the new held command [m/s^2])."""
        import pandas as pd

        if self._chunks:
            k, i, j, val = (np.concatenate(c) for c in zip(*self._chunks))
        else:
            k = i = j = np.zeros(0, dtype=np.int64)
            val = np.zeros(0)
        return pd.DataFrame({
            "time_s": np.round(k * self.dt, 9),
            "vehicle": np.asarray(self.ids, dtype=object)[i] if i.size else np.zeros(0, dtype=object),
            "axis": np.asarray(AXES, dtype=object)[j] if j.size else np.zeros(0, dtype=object),
            "value": val,
        })

    def close(self) -> None:
        self.flush()

    def write(self, out: Path) -> None:
        """events.csv: the bytes ``fileio.to_csv(frame(), f)`` writes, formatted as
        the streamed record formats them (:func:`event_text`)."""
        ids = [_field(v) for v in self.ids]

        def write(f) -> None:
            f.write(",".join(EVENT_COLUMNS) + "\n")
            batch: list = []
            held = 0
            for n, chunk in enumerate(self._chunks):
                if len(chunk[0]):
                    batch.append(chunk)
                    held += len(chunk[0])
                if batch and (held >= WRITE_EVENTS or n == len(self._chunks) - 1):
                    # the chunks' rows at once (a step's chunk: a few triggers), the
                    # same lines as chunk by chunk
                    k, i, j, val = (np.concatenate([np.asarray(c) for c in part])
                                    for part in zip(*batch))
                    f.write(event_text(k, i, j, val, self.dt, ids))
                    batch, held = [], 0

        atomic_write(out / "events.csv", write)


class StreamedEvents(_StreamedFile):
    """Triggers written to ``events.csv`` as they come (``.events.csv.part`` until
    :meth:`write`), folded into the metrics at once."""

    streamed = True
    name = "events.csv"

    def __init__(self, ids: tuple[str, ...], dt: float, metrics, out_dir: Path):
        self.ids, self.dt, self.metrics = ids, dt, metrics
        self._id_fields = [_field(v) for v in ids]
        self._open(out_dir, EVENT_COLUMNS)
        self.count = 0
        self._synced = time.monotonic()

    def add(self, k, i, j, values) -> None:
        if not len(k):
            return
        k = np.asarray(k, dtype=np.int64)
        text = event_text(k, i, j, values, self.dt, self._id_fields)
        self._file.write(text)
        self.count += len(k)
        self.metrics.fold_events(k, i, j)
        if time.monotonic() - self._synced > SYNC_S:
            self._file.flush()
            self._synced = time.monotonic()

    def flush(self) -> None:
        if not self.closed:
            self._file.flush()

    def frame(self) -> pd.DataFrame:
        """events.csv read back."""
        import pandas as pd

        self.flush()
        return pd.read_csv(self.path)

