"""A supervisor on the references: it leaves the paper's control law untouched and governs
what the law tracks, so that the formation manoeuvres in live traffic without collisions.

- **Lateral (gap acceptance).** When a vehicle's formation slot lies in another lane than
  the one it is in, its new slot is taken only when the corridor between the two lanes
  has acceptable lead and lag gaps (:func:`gap_check`); until then the vehicle keeps its
  previous slot (at the start: its own lane, with the slot's longitudinal offset), and
  the wait is recorded.
- **Longitudinal (speed governor).** The formation's reference (the leader) is slowed
  where needed so that no formation vehicle closes on a vehicle ahead faster than a
  constant-time-headway rule allows (:func:`allowed_speed`). The virtual leader stays the
  nominal one; the governed leader lags it by ``lag`` and is recorded beside it.
- **Intent.** Vehicles that want or make a lane change show it with their blinkers; one
  that has waited ``courtesy_after_s`` asks the nearest vehicle behind it in the target
  lane that can still fall in behind it to let it in (a cooperative driver's courtesy:
  SUMO holds that vehicle at 1 m/s below the formation's speed, within its own
  deceleration limits, until the lane change has started).

The supervisor sees the surrounding traffic as arrays in road coordinates (front-bumper
route position ``s``, lateral ``d``) taken from SUMO's state; it imports nothing of SUMO.
With no other vehicle around it never intervenes, and the references are bit for bit
the nominal ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._jit import njit
from .leader import ReferenceSource
from .scenario import SupervisorConfig


@dataclass
class Traffic:
    """Other road users around the formation, in road coordinates, shape (m,) each.

    ``s`` is the front bumper's route position [m], ``d`` the lateral offset [m], ``v``
    the speed [m/s] (along the road), ``length`` and ``width`` [m].
    """

    ids: list
    s: np.ndarray
    d: np.ndarray
    v: np.ndarray
    length: np.ndarray
    width: np.ndarray

    @classmethod
    def empty(cls) -> "Traffic":
        z = np.zeros(0)
        return cls([], z, z, z, z, z)


def required_gap(closing_mps: np.ndarray, cfg: SupervisorConfig) -> np.ndarray:
    """Bumper gap needed against a vehicle closing at ``closing_mps`` (<= 0: opening) [m]:
    ``min_gap + gap_time * dv + dv^2 / (2 accept_decel)`` with ``dv = max(closing, 0)``."""
    dv = np.maximum(closing_mps, 0.0)
    return cfg.min_gap_m + cfg.gap_time_s * dv + dv * dv / (2.0 * cfg.accept_decel_mps2)


def gap_check(s: float, v: float, length: float, width: float, d_from: float, d_to: float,
              traffic: Traffic, cfg: SupervisorConfig) -> tuple[bool, str]:
    """Whether a lane change may start now, and why not; see :func:`refusing_vehicle`."""
    j, reason = refusing_vehicle(s, v, length, width, d_from, d_to, traffic, cfg)
    return j < 0, reason


def refusing_vehicle(s: float, v: float, length: float, width: float, d_from: float,
                     d_to: float, traffic: Traffic, cfg: SupervisorConfig) -> tuple[int, str]:
    """Whether a vehicle at route position ``s`` [m] and speed ``v`` [m/s] may move
    laterally from ``d_from`` to ``d_to`` [m].

    Every vehicle whose footprint overlaps the corridor between the two lateral
    positions (the vehicle's width plus ``corridor_margin_m``) must leave an acceptable
    gap: ahead (lead), the gap from our front to its rear; behind (lag), from its front to
    our rear; each at least :func:`required_gap` of the closing speed.

    Returns
    -------
    (j, reason) : index in ``traffic`` of the closest vehicle that refuses the gap (-1:
    the gap is acceptable) and a reason naming it.
    """
    if traffic.s.size == 0:
        return -1, ""
    # the band the vehicle will sweep beyond its present lateral extent: vehicles within
    # that extent (ahead or behind in its own lane) are the car-following's business
    if d_to < d_from:
        lo, hi = d_to - width / 2 - cfg.corridor_margin_m, d_from - width / 2
    else:
        lo, hi = d_from + width / 2, d_to + width / 2 + cfg.corridor_margin_m
    inside = (traffic.d + traffic.width / 2 > lo) & (traffic.d - traffic.width / 2 < hi)
    ahead = traffic.s >= s
    gap = np.where(ahead, traffic.s - traffic.length - s, s - length - traffic.s)
    closing = np.where(ahead, v - traffic.v, traffic.v - v)
    bad = inside & (gap < required_gap(closing, cfg))
    if not bad.any():
        return -1, ""
    j = int(np.flatnonzero(bad)[np.argmin(gap[bad])])
    kind = "lead" if ahead[j] else "lag"
    return j, (f"{kind} {traffic.ids[j]} gap {gap[j]:.1f} m < "
               f"{float(required_gap(closing[j], cfg)):.1f} m needed")


def allowed_speed(s: np.ndarray, d: np.ndarray, width: np.ndarray, traffic: Traffic,
                  cfg: SupervisorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed each formation vehicle may drive behind its nearest vehicle ahead.

    The following rule is ``gap >= standstill + headway * v``, so the allowed speed is
    ``(gap - standstill) / headway`` (>= 0), inf without a vehicle ahead in the lateral
    extent ``[d - w/2, d + w/2]`` (plus ``corridor_margin_m``).

    Parameters
    ----------
    s, d, width : ndarray, shape (n,)
        Formation vehicles' route position [m], lateral offset (or the far end of their
        corridor) [m], width [m].

    Returns
    -------
    v_allow [m/s], index of the vehicle ahead in ``traffic`` (-1: none), gap [m]; (n,).
    """
    n = s.shape[0]
    v_allow, lead, gap = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
    _allowed_speed(np.asarray(s, dtype=float), np.asarray(d, dtype=float),
                   np.asarray(width, dtype=float), np.asarray(traffic.s, dtype=float),
                   np.asarray(traffic.d, dtype=float), np.asarray(traffic.length, dtype=float),
                   np.asarray(traffic.width, dtype=float), float(cfg.corridor_margin_m),
                   float(cfg.standstill_m), float(cfg.headway_s), v_allow, lead, gap)
    return v_allow, lead, gap


@njit(cache=True, nogil=True)
def _plan(x, held, held_rel, origin, nominal_rel, lead_d, want_dir, width_m, ts, td, tl, tw,
          margin, standstill, headway, v_allow, lead, gap):
    """The per-step array part of :meth:`Supervisor.update`, compiled (the same operations
    as NumPy on the (n,) arrays): each vehicle's reference lateral position ``ref_d``
    (held slot or nominal slot, plus the governed leader's), its blinker when it moves
    laterally by more than 0.5 m to it and has no lane-change intent yet (``want_dir``
    in place), and :func:`allowed_speed` over its corridor: centred between where it is
    and ``ref_d``, as wide as the distance plus its width (a vehicle changing lanes
    follows the nearer of the two lanes' leaders)."""
    n = x.shape[0]
    centre = np.empty(n)
    width = np.empty(n)
    for i in range(n):
        if held[i]:
            ref_d = (held_rel[i, 1] + origin[i, 1]) + lead_d
        else:
            ref_d = (nominal_rel[i, 1] + origin[i, 1]) + lead_d
        delta = ref_d - x[i, 1]
        if want_dir[i] == 0 and abs(delta) > 0.5:
            want_dir[i] = 1 if delta > 0 else (-1 if delta < 0 else 0)
        centre[i] = (x[i, 1] + ref_d) / 2
        width[i] = abs(delta) + width_m
    _allowed_speed(x[:, 0].copy(), centre, width, ts, td, tl, tw, margin, standstill, headway,
                   v_allow, lead, gap)


@njit(cache=True, nogil=True)
def _allowed_speed(s, d, width, ts, td, tl, tw, margin, standstill, headway, v_allow, lead,
                   gap):
    """allowed_speed's loop, compiled (called every SUMO step): per formation vehicle i
    the traffic vehicle j ahead (``ts > s``) whose lateral extent meets the corridor
    ``|td - d| < width / 2 + margin + tw / 2``, with the smallest bumper gap
    ``ts - tl - s`` (the first of equals)."""
    for i in range(s.shape[0]):
        half = width[i] / 2 + margin
        best, jb = np.inf, -1
        for j in range(ts.shape[0]):
            if abs(td[j] - d[i]) < half + tw[j] / 2 and ts[j] > s[i]:
                g = ts[j] - tl[j] - s[i]
                if g < best or (g != g and best == best):
                    best, jb = g, j
        gap[i] = best
        if jb >= 0 and abs(best) < np.inf:
            v_allow[i] = max(best - standstill, 0.0) / headway
            lead[i] = jb
        else:  # nothing ahead (or a non-finite gap, as np.isfinite had it)
            v_allow[i] = np.inf
            lead[i] = -1


@dataclass
class Episode:
    vehicle: str
    kind: str  # 'lane_wait' | 'govern'
    reason: str
    start_s: float
    end_s: float | None = None


@dataclass
class Supervisor(ReferenceSource):
    """Governs the references of a formation; see the module docstring.

    Parameters
    ----------
    cfg : SupervisorConfig
    ids : tuple of str
    origin : ndarray, shape (n, 2)
        The simulation's per-vehicle origin (offsets are handed over relative to it) [m].
    lane_of : callable
        Lane index of lateral positions (RoadFrame.lane_index_at).
    lane_centre : callable
        Lateral position of lane indices (RoadFrame.lane_centre_d).
    width_m : float
        Formation vehicles' width [m].
    length_m : float
        Formation vehicles' length [m].
    """

    cfg: SupervisorConfig
    ids: tuple
    origin: np.ndarray
    lane_of: object
    lane_centre: object
    width_m: float = 1.8
    length_m: float = 5.0
    lag: float = 0.0  # governed leader behind the nominal one [m]
    rate: float = 0.0  # governed leader slower than the nominal one [m/s]
    accel: float = 0.0  # d rate / dt over the current SUMO step [m/s^2]
    t_update: float = 0.0
    held: np.ndarray | None = None  # (n,) bool: vehicle keeps a held slot
    held_rel: np.ndarray | None = None  # (n, 2) held slot, relative to origin [m]
    slot_rel: np.ndarray | None = None  # (n, 2) nominal slot last taken (relative) [m]
    want_dir: np.ndarray | None = None  # (n,) -1 right, 0, +1 left: lane-change intent
    # the simulation's formation schedule (leader.Schedule, relative to origin; set by
    # Simulation when the supervisor is attached): with smooth transitions a lane change
    # is decided once per phase, on the phase's end slot (see update)
    schedule: object = None
    taken_rel: np.ndarray | None = None  # (n, 2) end slot of the phase last taken [m]
    episodes: list = field(default_factory=list)
    leader_rows: list = field(default_factory=list)
    courtesy: list = field(default_factory=list)  # ('yield'|'release', id, speed) to send
    yielding: dict = field(default_factory=dict)  # background id -> formation index
    _open: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.ids)
        self.held = np.zeros(n, dtype=bool)
        self.held_rel = np.zeros((n, 2))
        self.want_dir = np.zeros(n, dtype=int)

    # -- called once per SUMO step, before the control steps of that step -----------------
    def update(self, t: float, dt: float, x: np.ndarray, v: np.ndarray, nominal_rel: np.ndarray,
               leader_pos: np.ndarray, leader_vel: np.ndarray, traffic: Traffic) -> None:
        """Decide the slots and the governed leader for the coming SUMO step.

        Parameters
        ----------
        t : float
            Formation time [s] at the start of the coming step.
        dt : float
            Length of the coming step [s].
        x, v : ndarray, shape (n, 2)
            Formation vehicles' position (paper frame = road frame) [m] and velocity [m/s].
        nominal_rel : ndarray, shape (n, 2)
            Nominal slots in force at t, relative to ``origin`` [m].
        leader_pos, leader_vel : ndarray, shape (2,)
            Nominal leader [m], [m/s].
        traffic : Traffic
            Everyone else (not the formation) [road coordinates].
        """
        cfg = self.cfg
        self._advance_lag(t)
        lead_d = float(leader_pos[1]) - 0.0  # the governed leader's lateral position
        first = self.slot_rel is None
        if first:
            self.slot_rel = nominal_rel.copy()
        self.want_dir[:] = 0
        # Smooth transitions (formation transition_s): the nominal slot moves every step
        # of a transition, through the lanes between the phases' slots. The lane change
        # is then decided on the phase's end slot, when the phase starts (and while the
        # vehicle waits): taken, the vehicle follows the blend; refused, it keeps the slot
        # it had (the previous phase's), not one half-way between two lanes. A step
        # schedule (every transition 0) decides on the nominal slots, as it always did.
        sched = self.schedule
        smooth = sched is not None and getattr(sched, "smooth", False)
        target_rel = nominal_rel
        if smooth:
            row = max(int(np.searchsorted(sched.times, t, side="right")) - 1, 0)
            target_rel = sched.offsets[row]
            if first or self.taken_rel is None:
                self.taken_rel = target_rel.copy()
                self.slot_rel = target_rel.copy()
        # every vehicle whose nominal slot is not in force is pending; those whose slot
        # lies in their own lane take it at once; those that must change lanes go from the
        # rear to the front of their target lane, each when its gaps are acceptable: the
        # rear one entering first keeps the target lane's traffic from queueing up where
        # the others must go (it is slower than that traffic)
        pending = []
        # only vehicles held or whose nominal slot changed (none on most steps)
        taken = self.taken_rel if smooth else self.slot_rel
        if first:
            todo = np.arange(len(self.ids))
        elif not self.held.any() and (taken == target_rel).all():
            todo = np.arange(0)
        else:
            todo = np.flatnonzero(self.held | (taken != target_rel).any(axis=1))
        lane_now = np.asarray(self.lane_of(x[:, 1])) if todo.size else None
        nominal_abs = target_rel + self.origin if todo.size else None
        for i in todo.tolist():
            target_lane = int(self.lane_of(lead_d + nominal_abs[i, 1]))
            if target_lane == int(lane_now[i]):
                self._take(i, target_rel, t)
            else:
                pending.append((target_lane, nominal_abs[i, 0], i))
        waiting_behind: dict[int, str] = {}
        for target_lane, _, i in sorted(pending):
            vid = self.ids[i]
            self.want_dir[i] = 1 if target_lane > int(lane_now[i]) else -1
            j = -1
            if target_lane in waiting_behind:
                ok, reason = False, f"waits for {waiting_behind[target_lane]} behind it"
            else:
                j, reason = refusing_vehicle(x[i, 0], v[i, 0], self.length_m, self.width_m,
                                             x[i, 1], float(self.lane_centre(target_lane)),
                                             traffic, cfg)
                ok = j < 0
            if not ok and target_lane not in waiting_behind:
                self._courtesy(i, t, x, v, float(self.lane_centre(target_lane)), traffic)
            if ok:
                self._take(i, target_rel, t)
                continue
            waiting_behind.setdefault(target_lane, vid)
            if not self.held[i]:
                if first:  # keep the own lane, take the slot's longitudinal offset
                    own = float(self.lane_centre(int(lane_now[i]))) - lead_d
                    self.held_rel[i] = np.array([nominal_abs[i, 0], own]) - self.origin[i]
                else:
                    self.held_rel[i] = self.slot_rel[i]
                self.held[i] = True
            self._open_episode(vid, "lane_wait", reason, t)
        # vehicles moving laterally towards their slot also show it; the speed each may
        # drive behind its nearest vehicle ahead in the corridor from where it is to its
        # slot (_govern): one compiled call (_plan)
        n = len(self.ids)
        v_allow, lead, gap = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731 - one compiled type
        _plan(f64(x), self.held, self.held_rel, f64(self.origin), f64(nominal_rel), lead_d,
              self.want_dir, float(self.width_m), np.asarray(traffic.s, dtype=float),
              np.asarray(traffic.d, dtype=float), np.asarray(traffic.length, dtype=float),
              np.asarray(traffic.width, dtype=float), float(cfg.corridor_margin_m),
              float(cfg.standstill_m), float(cfg.headway_s), v_allow, lead, gap)
        self._govern(t, dt, v_allow, lead, gap, leader_vel, traffic)
        self.leader_rows.append((t, float(leader_pos[0]), float(leader_pos[0] - self.lag),
                                 float(leader_vel[0]), float(leader_vel[0] - self.rate),
                                 self.lag))

    def _courtesy(self, i: int, t: float, x: np.ndarray, v: np.ndarray, d_to: float,
                  traffic: Traffic) -> None:
        """Once vehicle i has waited ``courtesy_after_s``, ask the nearest vehicle behind
        it in the target corridor that can still stop behind it to let it in: that
        vehicle holds a speed 1 m/s below ours until we have taken our slot."""
        cfg = self.cfg
        ep = self._open.get((self.ids[i], "lane_wait"))
        if ep is None or t - ep.start_s < cfg.courtesy_after_s or traffic.s.size == 0:
            return
        if any(k == i for k in self.yielding.values()):
            return
        d_from = x[i, 1]
        if d_to < d_from:
            lo, hi = d_to - self.width_m / 2 - cfg.corridor_margin_m, d_from - self.width_m / 2
        else:
            lo, hi = d_from + self.width_m / 2, d_to + self.width_m / 2 + cfg.corridor_margin_m
        inside = (traffic.d + traffic.width / 2 > lo) & (traffic.d - traffic.width / 2 < hi)
        gap = x[i, 0] - self.length_m - traffic.s
        target = max(float(v[i, 0]) - 1.0, 0.0)
        dv = np.maximum(traffic.v - target, 0.0)
        can_stop = gap >= cfg.min_gap_m + dv * dv / (2.0 * cfg.courtesy_decel_mps2)
        cand = np.flatnonzero(inside & (gap > 0) & can_stop)
        if cand.size == 0:
            return
        j = int(cand[np.argmin(gap[cand])])
        bid = traffic.ids[j]
        if bid in self.yielding:
            return
        self.yielding[bid] = i
        self.courtesy.append(("yield", bid, target))
        self._open_episode(bid, "courtesy", f"lets {self.ids[i]} in: holds {target:.1f} m/s "
                           f"(was {float(traffic.v[j]):.1f} m/s, {gap[j]:.1f} m behind)", t)

    def _release_courtesy(self, i: int, t: float) -> None:
        for bid, k in list(self.yielding.items()):
            if k == i:
                del self.yielding[bid]
                self.courtesy.append(("release", bid, 0.0))
                self._close(bid, "courtesy", t)

    def _take(self, i: int, nominal_rel: np.ndarray, t: float) -> None:
        self._release_courtesy(i, t)
        self.held[i] = False
        self.slot_rel[i] = nominal_rel[i]
        if self.taken_rel is not None:
            self.taken_rel[i] = nominal_rel[i]
        self._close(self.ids[i], "lane_wait", t)

    def _govern(self, t, dt, v_allow, lead, gap, leader_vel, traffic) -> None:
        """The governed leader's deceleration from each vehicle's allowed speed
        (:func:`allowed_speed` over its corridor, see ``_plan``)."""
        cfg = self.cfg
        v_nom = float(leader_vel[0])
        # every vehicle tracks the common leader: slowing it by r slows them all by r, so
        # the governed speed is the lowest allowed one (never below 0)
        i = int(np.argmin(v_allow))
        want = min(max(v_nom - float(v_allow[i]), 0.0), max(v_nom, 0.0)) if np.isfinite(v_allow[i]) else 0.0
        if want > self.rate:
            acc = min((want - self.rate) / dt, cfg.slow_rate_mps2)
        else:
            acc = max((want - self.rate) / dt, -cfg.release_rate_mps2)
        self.accel = acc if (self.rate > 0 or acc > 0) else 0.0
        self.t_update = t
        name = self.ids[i]
        if want > 0:
            self._open_episode("formation", "govern", f"{name} behind {traffic.ids[lead[i]]} "
                               f"gap {gap[i]:.1f} m allows {v_allow[i]:.1f} m/s", t)
        else:
            self._close("formation", "govern", t)

    def _advance_lag(self, t: float) -> None:
        h = t - self.t_update
        if h > 0 and (self.rate or self.accel):
            self.lag += self.rate * h + 0.5 * self.accel * h * h
            self.rate += self.accel * h
            if self.rate < 1e-12:
                self.rate, self.accel = 0.0, 0.0
        self.t_update = t

    def bind(self, schedule) -> None:
        """The simulation's schedule, unless one was given."""
        if self.schedule is None:
            self.schedule = schedule

    @property
    def intervening(self) -> bool:
        """True while the references differ from the nominal ones (a held slot or a
        governed leader); otherwise :meth:`adjust` returns its inputs unchanged."""
        return bool(self.rate or self.accel or self.lag or self.held.any())

    # -- called every control step -----------------------------------------------------------
    def adjust(self, t: float, pos: np.ndarray, vel: np.ndarray, offsets_rel: np.ndarray):
        """The governed leader and the slots in force, for the simulation's reference.

        Unchanged inputs (the same arrays) while the supervisor does not intervene.
        """
        if self.rate or self.accel or self.lag:
            h = t - self.t_update
            lag = self.lag + self.rate * h + 0.5 * self.accel * h * h
            rate = self.rate + self.accel * h
            pos = pos - np.array([lag, 0.0])
            vel = vel - np.array([rate, 0.0])
        if self.held.any():
            offsets_rel = np.where(self.held[:, None], self.held_rel, offsets_rel)
        return pos, vel, offsets_rel

    def block_params(self):
        """What :meth:`adjust` uses, for its compiled twin over a whole block
        (``governed._governed_block``, the same arithmetic element by element, so the same
        bits): lag, rate, accel, t_update, held, held_rel."""
        return self.lag, self.rate, self.accel, self.t_update, self.held, self.held_rel

    # -- records ------------------------------------------------------------------------------
    def _open_episode(self, vehicle: str, kind: str, reason: str, t: float) -> None:
        if (vehicle, kind) not in self._open:
            ep = Episode(vehicle, kind, reason, t)
            self._open[(vehicle, kind)] = ep
            self.episodes.append(ep)

    def _close(self, vehicle: str, kind: str, t: float) -> None:
        ep = self._open.pop((vehicle, kind), None)
        if ep is not None:
            ep.end_s = t

    def interventions(self, t_end: float, t0_sumo: float):
        """supervisor.csv rows: time_s, sumo_time_s, vehicle, kind, reason, duration_s."""
        import pandas as pd

        rows = [(round(e.start_s, 9), round(e.start_s + t0_sumo, 9), e.vehicle, e.kind,
                 e.reason, round((e.end_s if e.end_s is not None else t_end) - e.start_s, 9),
                 e.end_s is not None)
                for e in self.episodes]
        return pd.DataFrame(rows, columns=["time_s", "sumo_time_s", "vehicle", "kind", "reason",
                                           "duration_s", "ended"])

    def leader_frame(self, t0_sumo: float):
        """leader.csv rows: the nominal and the governed leader per SUMO step."""
        import pandas as pd

        fr = pd.DataFrame(self.leader_rows, columns=["time_s", "nominal_x_m", "governed_x_m",
                                                     "nominal_vx_mps", "governed_vx_mps",
                                                     "lag_m"])
        fr.insert(1, "sumo_time_s", (fr.time_s + t0_sumo).round(9))
        return fr
