"""The V2X channel behind the triggers (``[channel]``, docs/channel.md).

:class:`Channel` sits in a :class:`~sumo_formation.simulation.Simulation` whose scenario
has a non-ideal ``[channel]``: its :class:`~.links.Broadcast` turns the slots' true
references into what each follower knows of them (``references``), its
:class:`~.links.InputLink` carries each released input to the actuator (in the kernel's
channel build, or ``InputLink.step`` on the NumPy path), and :meth:`Channel.summary`,
:meth:`Channel.write` give its record: channel.csv (per vehicle and link) and
channel_events.csv (the fallback's transitions). An ideal channel (every key at its
default) makes no Channel at all: the run is the one without ``[channel]``, bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..fileio import atomic_write, csv_decimals, csv_round
from .links import (COARSE, COARSE_WIDTH, EVENT_ENTER, EVENT_EXIT, FINE, Broadcast,
                    InputLink)
from .models import LINKS, LinkDraws, delivery_probability

#: The radar's sampling period of the fallback's local law [s]: the gap and the speed of
#: the vehicle ahead are measured this often (and a block of the kernel is this long).
RADAR_PERIOD_S = 0.1
#: The time over which the fallback's law closes a gap error (its speed is the vehicle
#: ahead's plus gap error / this) [s]: a gap 10 m short slows 2.5 m/s below it.
FALLBACK_CLOSE_S = 4.0
#: The fallback's law opens a gap at most this much slower than the vehicle ahead [m/s]
#: (above the standstill gap).
FALLBACK_OPEN_MPS = 1.0
#: Half the width of the lane in which the standalone radar looks for the vehicle ahead
#: (the paper's 5 m lanes) [m].
RADAR_HALF_LANE_M = 2.5

CHANNEL_COLUMNS = ("vehicle", "link", "sent", "delivered", "lost", "delivered_pct",
                   "sent_per_s", "delivered_per_s", "bytes_per_s", "age_mean_s",
                   "age_p95_s", "age_max_s", "fallback_s", "fallback_entries")
EVENT_COLUMNS = ("time_s", "vehicle", "event", "age_s")


class Channel:
    """The channel of one simulation (see the module docstring)."""

    def __init__(self, sim, x0: np.ndarray, v0: np.ndarray):
        cfg = sim.scenario.channel
        self.cfg, self.ids, self.n, self.dt = cfg, sim.ids, sim.n, sim.dt
        self.broadcast = Broadcast(cfg, cfg.broadcast, cfg.seed, sim.n, sim.dt,
                                   np.ascontiguousarray(x0), np.ascontiguousarray(v0))
        self.input = InputLink(cfg.input, cfg.seed, sim.n, sim.dt, sim.plant.delay_steps,
                               sim.ctrl.u)
        #: the fallback's sensing: callable(sim) -> (gap [m], speed [m/s]) of the vehicle
        #: ahead per follower, NaN where none is seen; default the standalone radar over
        #: the formation's own vehicles (the SUMO runtimes set SUMO's leader)
        self.sensing: Callable | None = None
        self.fallback_on = bool(np.isfinite(cfg.fallback_age_s))
        self.block_steps = max(int(round(RADAR_PERIOD_S / sim.dt)), 1)
        self.length_m = float(sim.scenario.metrics.footprint_m[0])
        self._sample = None  # the radar's last sample (see _local_law)
        #: who uses each vehicle, callable() -> (n,) int: the formation in the slot, -1
        #: for none (the formations of the demand); None: every vehicle, one owner. A
        #: vehicle whose owner changes starts afresh (the new owner's reference held,
        #: nothing in flight)
        self.owner: Callable | None = None
        self._owners = np.full(sim.n, -1, dtype=np.int64)

    # -- the broadcast -------------------------------------------------------------------

    def references(self, sim, k0: int, true_x: np.ndarray, true_v: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """What the followers know of their references over the block from ``k0``
        ((n_steps, n, 2) each), from the slots' true ones."""
        true_x = np.ascontiguousarray(true_x, dtype=float)
        true_v = np.ascontiguousarray(np.broadcast_to(true_v, true_x.shape), dtype=float)
        if self.owner is not None:  # the slots in use: counted; a slot taken restarts
            owner = np.asarray(self.owner(), dtype=np.int64)
            now = owner >= 0
            taken = now & (owner != self._owners)  # a new formation in the slot
            if taken.any():
                self.broadcast.restart(k0, taken, true_x[0], true_v[0])
                # the actuator starts from what the ideal one holds: the controller's
                # held input and delay line as the runtime set them for the new owner
                self.input.restart(taken, sim.ctrl.u, sim.delay.buffer)
            self._owners = owner
            self.broadcast.active[:] = now
            self.input.active[:] = now
        dist = None
        if self.cfg.broadcast.loss == "distance":
            dist = self.distances(sim, k0 * sim.dt)
        return self.broadcast.references(k0, true_x, true_v, dist,
                                         lambda n_steps: self._local_law(sim, k0, n_steps))

    def distances(self, sim, t: float) -> np.ndarray:
        """Each follower's distance from the leader's point (its slot's offset) [m], (n,)."""
        src = sim.reference_source
        slot = getattr(src, "leader_offsets", None) if src is not None else None
        if slot is not None:
            off = slot()
        else:
            off = sim.schedule.at(t) + sim.origin
        return np.hypot(off[:, 0], off[:, 1])

    def sense(self, sim) -> tuple[np.ndarray, np.ndarray]:
        """The gap to the vehicle ahead and its speed, per follower (NaN where none)."""
        if self.sensing is not None:
            return self.sensing(sim)
        pos = sim.ps.x + sim.origin
        dx = pos[None, :, 0] - pos[:, None, 0]  # [i, j]: j ahead of i by dx
        dy = np.abs(pos[None, :, 1] - pos[:, None, 1])
        there = (self.broadcast.active > 0)[None, :]
        gap = np.where((dx > 0) & (dy < RADAR_HALF_LANE_M) & there, dx - self.length_m,
                       np.inf)
        j = np.argmin(gap, axis=1)
        g = gap[np.arange(self.n), j]
        seen = np.isfinite(g)
        return np.where(seen, g, np.nan), np.where(seen, sim.ps.v[j, 0], np.nan)

    def _local_law(self, sim, k0: int, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The fallback's references over a block (see channel/links.py): from the
        follower's own position at the radar's last sample (every ``block_steps``
        steps; no block crosses one) at the speed of a constant-time-gap law, the
        vehicle ahead's plus the gap error over FALLBACK_CLOSE_S (opening a short gap at
        most FALLBACK_OPEN_MPS slower than the vehicle ahead), at most the last message's
        speed; its lateral reference held."""
        if k0 % self.block_steps == 0 or self._sample is None:
            cfg, b = self.cfg, self.broadcast
            gap, v_ahead = self.sense(sim)
            vx = sim.ps.v[:, 0]
            cruise = b.b_v[:, 0].copy()
            seen = np.isfinite(gap) & (gap <= cfg.radar_range_m)
            want = cfg.fallback_gap_m + cfg.fallback_time_gap_s * np.maximum(vx, 0.0)
            # a constant-time-gap law on speed: the speed of the vehicle ahead, corrected
            # by the gap's error over FALLBACK_CLOSE_S, never above the last message's
            ahead = np.nan_to_num(v_ahead)
            closing = ahead + (np.nan_to_num(gap) - want) / FALLBACK_CLOSE_S
            # a gap short of the time gap opens at most FALLBACK_OPEN_MPS slower than the
            # vehicle ahead (a vehicle behind, still on the formation's reference, is not
            # braked into), one short of the standstill gap as fast as the law can
            low = np.where(np.nan_to_num(gap) >= cfg.fallback_gap_m, ahead - FALLBACK_OPEN_MPS,
                           -np.inf)
            closing = np.maximum(closing, low)
            v_ref = np.clip(np.where(seen, closing, cruise), 0.0, np.maximum(cruise, 0.0))
            self._sample = (k0, sim.ps.x[:, 0].copy(), v_ref, b.b_x[:, 1].copy())
        k_s, base, v_ref, lateral = self._sample
        tau = (k0 - k_s + np.arange(n_steps)) * sim.dt
        fb_x = np.empty((n_steps, self.n, 2))
        fb_v = np.zeros((n_steps, self.n, 2))
        fb_x[:, :, 0] = base[None, :] + v_ref[None, :] * tau[:, None]
        fb_x[:, :, 1] = lateral
        fb_v[:, :, 0] = v_ref
        return fb_x, fb_v

    # -- the input link ------------------------------------------------------------------

    def kernel_args(self, n_steps: int) -> tuple:
        """The input link's arguments of the kernel's channel build for a block."""
        inp = self.input
        lost, lat = inp.block_draws(n_steps)
        return (inp.period, lost, lat, inp.q_send, inp.q_u, inp.act_send, inp.act_u,
                inp.buf, inp.sent, inp.delivered, inp.active)

    # -- the record ----------------------------------------------------------------------

    def rows(self, steps: int) -> list[dict[str, Any]]:
        """channel.csv's rows: per vehicle, the broadcast's and the input link's."""
        b, inp = self.broadcast, self.input
        out = []
        for link_name, link, sent, deliv in (("broadcast", self.cfg.broadcast, b.sent,
                                              b.delivered),
                                             ("input", self.cfg.input, inp.sent,
                                              inp.delivered)):
            for i, vid in enumerate(self.ids):
                if not b.active_steps[i]:
                    continue  # a slot never used
                t = int(b.active_steps[i]) * self.dt
                s, d = int(sent[i]), int(deliv[i])
                row = {"vehicle": vid, "link": link_name, "sent": s, "delivered": d,
                       "lost": s - d, "delivered_pct": 100.0 * d / s if s else np.nan,
                       "sent_per_s": s / t, "delivered_per_s": d / t,
                       "bytes_per_s": s * link.message_bytes / t if link.message_bytes
                       else np.nan}
                if link_name == "broadcast":
                    m = int(b.active_steps[i])
                    row.update(age_mean_s=b.age_sum[i] / m * self.dt if m else np.nan,
                               age_p95_s=_quantile(b.hist[i], 0.95) * self.dt,
                               age_max_s=int(b.age_max[i]) * self.dt,
                               fallback_s=int(b.fb_steps[i]) * self.dt,
                               fallback_entries=sum(1 for e in b.events
                                                    if e[1] == i and e[2] == EVENT_ENTER))
                else:
                    row.update(age_mean_s=np.nan, age_p95_s=np.nan, age_max_s=np.nan,
                               fallback_s=np.nan, fallback_entries=None)
                out.append(row)
        return out

    def event_rows(self) -> list[dict[str, Any]]:
        return [{"time_s": k * self.dt, "vehicle": self.ids[i],
                 "event": "fallback_enter" if kind == EVENT_ENTER else "fallback_exit",
                 "age_s": age * self.dt if age >= 0 else np.nan}
                for k, i, kind, age in self.broadcast.events]

    def summary(self, steps: int) -> dict[str, Any]:
        """summary.json's ``channel``: per link the totals and rates, the broadcast's
        age of information, the fallback."""
        b, inp = self.broadcast, self.input
        t = int(b.active_steps.sum()) * self.dt  # vehicle-seconds
        out: dict[str, Any] = {"seed": self.cfg.seed,
                               "vehicle_seconds": round(t, 9)}
        for name, link, sent, deliv in (("broadcast", self.cfg.broadcast, b.sent,
                                         b.delivered),
                                        ("input", self.cfg.input, inp.sent, inp.delivered)):
            s, d = int(sent.sum()), int(deliv.sum())
            entry: dict[str, Any] = {
                "generation": link.generation, "latency": link.latency, "loss": link.loss,
                "sent": s, "delivered": d,
                "delivered_pct": round(100.0 * d / s, 6) if s else None,
                "sent_per_s_per_vehicle": round(s / t, 6) if t else None,
                "delivered_per_s_per_vehicle": round(d / t, 6) if t else None,
                "bytes_per_s_per_vehicle": (round(s * link.message_bytes / t, 3)
                                            if link.message_bytes and t else None)}
            if name == "broadcast":
                hist = b.hist.sum(axis=0)
                m = int(b.active_steps.sum())
                entry["age_s"] = {
                    "mean": round(float(b.age_sum.sum()) / m * self.dt, 9) if m else None,
                    "p95": round(_quantile(hist, 0.95) * self.dt, 9) if m else None,
                    "max": round(int(b.age_max.max(initial=0)) * self.dt, 9)}
            out[name] = entry
        enters = [e for e in b.events if e[2] == EVENT_ENTER]
        out["fallback"] = {
            "age_s": self.cfg.fallback_age_s if self.fallback_on else None,
            "time_s": round(int(b.fb_steps.sum()) * self.dt, 9),
            "entries": len(enters),
            "exits": sum(1 for e in b.events if e[2] == EVENT_EXIT),
            "in_fallback_at_end": int(b.fb_on.sum()),
            "time_s_by_vehicle": {self.ids[i]: round(int(c) * self.dt, 9)
                                  for i, c in enumerate(b.fb_steps) if c}}
        return out

    def write(self, out_dir: str | Path, steps: int) -> None:
        """channel.csv and channel_events.csv into ``out_dir``, each atomically."""
        out = Path(out_dir)
        atomic_write(out / "channel.csv",
                     lambda f: f.write(_csv_text(CHANNEL_COLUMNS, self.rows(steps))))
        atomic_write(out / "channel_events.csv",
                     lambda f: f.write(_csv_text(EVENT_COLUMNS, self.event_rows())))


def sumo_radar(conn, ids_of: Callable[[], list], range_m: float) -> Callable:
    """The fallback's sensing in SUMO: per follower, SUMO's leader within ``range_m``
    (``vehicle.getLeader``: any vehicle, the formation's own or the background) as a
    radar sees it, the bumper-to-bumper gap (SUMO's gap plus the follower's minGap) and
    its speed; NaN where none is seen or the follower is not in SUMO. ``ids_of()``
    gives each follower's SUMO id (None where it has none)."""
    veh = conn.vehicle

    def sense(sim) -> tuple[np.ndarray, np.ndarray]:
        ids = ids_of()
        gap = np.full(len(ids), np.nan)
        speed = np.full(len(ids), np.nan)
        for i, vid in enumerate(ids):
            if vid is None:
                continue
            try:
                lead = veh.getLeader(vid, range_m)
            except Exception:  # the vehicle left SUMO: no sensing
                continue
            if lead and lead[0]:
                gap[i] = float(lead[1]) + float(veh.getMinGap(vid))
                speed[i] = float(veh.getSpeed(lead[0]))
        return gap, speed

    return sense


def _quantile(hist: np.ndarray, q: float) -> float:
    """The ``q`` quantile (in steps) of an age histogram (fine bins one step wide, then
    coarse ones: a coarse bin's value is its lower edge)."""
    total = int(hist.sum())
    if not total:
        return float("nan")
    b = int(np.searchsorted(np.cumsum(hist), q * total, side="left"))
    return float(b if b < FINE else FINE + (b - FINE) * COARSE_WIDTH)


def _csv_text(columns, rows) -> str:
    """A table as the package's CSV files write it (fileio.CSV_DECIMALS by the column's
    unit suffix, the shortest repr of the rounded value, NaN an empty field), without
    pandas (a standalone run never imports it)."""
    cols = {}
    for c in columns:
        vals = [r[c] for r in rows]
        if vals and all(isinstance(v, (float, np.floating)) for v in vals):
            cols[c] = ["" if v != v else repr(v)
                       for v in csv_round(vals, csv_decimals(c)).tolist()]
        else:
            cols[c] = ["" if v is None else str(int(v))
                       if isinstance(v, (bool, np.bool_, int, np.integer)) else str(v)
                       for v in vals]
    lines = [",".join(columns)]
    lines += [",".join(cols[c][k] for c in columns) for k in range(len(rows))]
    return "\n".join(lines) + "\n"


__all__ = ["sumo_radar", "CHANNEL_COLUMNS", "COARSE", "Channel", "EVENT_COLUMNS", "EVENT_EXIT", "LINKS",
           "LinkDraws", "delivery_probability"]
