"""Drive the formation vehicles in SUMO: the only module that writes SUMO vehicle state.

Each formation vehicle's motion comes from the controller's own plant model; SUMO only
shows it to the background traffic. Per vehicle and step, :meth:`FormationActuator.place`
sends

* ``vehicle.moveToXY(id, "", -1, x, y, angle, keepRoute=2)``: "The vehicle (the center
  of its front bumper) is moved to the network position that best matches the given x,y
  network coordinates" and, with keepRoute bit1 set, "is mapped to the exact position in
  the network (including the exact lateral position)" (SUMO docs, TraCI/Change Vehicle
  State, move to XY). The move is applied "after normal vehicle movements have taken
  place", i.e. the position after the next ``simulationStep`` is the commanded one;
* ``vehicle.setSpeed(id, v)``: without it SUMO sets the speed after a moveToXY to the
  *implied* speed, distance moved along the route / step length
  (``MSVehicle::Influencer::implicitSpeedRemote``), which is the mean speed over the
  step, not the plant's speed at its end (0.05 m/s off at 1 m/s^2 and 0.1 s). In
  ``MSVehicle::processTraCISpeedControl`` the implied speed is passed through
  ``Influencer::influenceSpeed``, which replaces it by an active ``setSpeed`` value; with
  speed mode 32 ("all checks off": no safe-speed, acceleration or deceleration bounds)
  that value is used unchanged. So after the step ``getSpeed`` and fcd.xml report the
  plant speed, the reported acceleration is (v_k - v_{k-1}) / dt, and followers react
  in the next step to the plant speed. (``setPreviousSpeed`` after the step would also
  fix ``getSpeed`` but fcd.xml, written during the step, would keep the implied speed.)

Timing: the state commanded while ``sess.time_s == t`` (before ``sess.step()``) is
SUMO's state of step t. After the step ``getPosition`` / ``getSpeed`` return it and
fcd.xml (like every SUMO output) labels it with time t, while ``simulation.getTime()``
already returns t + dt. Background vehicles react to it in the following step, as they
react to any leader. So a co-simulation loop is: plant state at t -> ``place`` ->
``step`` -> read SUMO (background) -> controller -> plant state at t + dt.

Vehicles get speed mode 32 and lane-change mode 0 on insertion: SUMO's lane-change model
must not start manoeuvres of its own (moveToXY would overwrite their position anyway,
but they set blinkers and shadow lanes), and ``setSpeed`` must not be clamped. The speed
mode "only applies to setSpeed and slowDown" and is ignored by moveToXY (SUMO maintainer,
eclipse-sumo/sumo#14548). A formation vehicle stays a normal vehicle on its lane:
background vehicles follow it, brake for it and (sublane model) see it on both lanes
when it straddles a boundary; collisions with it are detected.

Blinkers are "computed signals": "The value set via TraCI is only retained for the
current time step" (SUMO docs, TraCI/Vehicle Signalling), so :meth:`place` re-sends the
signal word of every vehicle whose blinker is on.

libsumo / traci are not imported here at all: the actuator works on the connection of a
:class:`~sumo_formation.sumo.session.SumoSession` (``sess.conn``).
"""

from __future__ import annotations

import sys
from collections import deque
from itertools import repeat
from typing import Any, Sequence

import numpy as np

from . import SumoStepError

#: ``keepRoute`` of moveToXY: bit1 = exact position (incl. lateral), bit0 = 0: map to
#: the closest edge of the network (a route of that edge only if it is not on the route).
#: 3 (bit0 set: matched against the vehicle's own route only) costs 20 % less wall time
#: at 1000 vehicles and gives the paper scenarios' outputs byte for byte, but at a merge
#: SUMO then keeps a formation vehicle on its route's lane rather than the one it
#: overlaps: the motorway hour had a ramp vehicle run into a member (docs/cosimulation.md).
KEEP_ROUTE_EXACT = 2
#: ``keepRoute`` 1: mapped onto the vehicle's own route (its lanes), the position matched
#: to the nearest lane; a SUMO-driven vehicle placed once (the demand's native formations).
KEEP_ROUTE_ON_ROUTE = 1
#: Speed mode "all checks off" (bit5 set: also disregard right of way in intersections).
SPEED_MODE_ALL_CHECKS_OFF = 32
#: Lane-change mode: no autonomous lane changes at all, no safety checks for TraCI ones.
LANE_CHANGE_MODE_OFF = 0
#: SUMO's defaults, restored by :meth:`FormationActuator.release`.
SPEED_MODE_DEFAULT = 31
LANE_CHANGE_MODE_DEFAULT = 1621
#: Signal bits (TraCI/Vehicle Signalling).
SIGNAL_BLINKER_RIGHT = 1
SIGNAL_BLINKER_LEFT = 2
SIGNAL_BRAKELIGHT = 8


def _raw_calls(conn: Any):
    """libsumo's own moveToXY and setSpeed, or None (traci): ``libsumo.vehicle.moveToXY``
    is a Python function that only forwards to ``_libsumo.vehicle_moveToXY``; calling
    the extension's functions over a ``map`` keeps the per-vehicle loop in C (2000 calls
    a step with 1000 vehicles)."""
    veh = getattr(conn, "vehicle", None)
    mod = sys.modules.get(getattr(veh, "__module__", None) or "")
    ext = getattr(mod, "_libsumo", None)
    move = getattr(ext, "vehicle_moveToXY", None)
    speed = getattr(ext, "vehicle_setSpeed", None)
    if move is None or speed is None:
        return None
    if (getattr(veh.moveToXY, "__qualname__", "") != "vehicle.moveToXY"
            or getattr(veh.setSpeed, "__qualname__", "") != "vehicle.setSpeed"):
        return None  # pragma: no cover - another libsumo: its own methods
    return move, speed


class FormationActuator:
    """Insert and move the formation vehicles in SUMO, vectorised over vehicles.

    Parameters
    ----------
    conn : module or traci.connection.Connection
        ``SumoSession.conn`` (libsumo module or traci connection).
    ids : sequence of str
        Formation vehicle ids, in the order of all array arguments.
    type_id : str
        vType of the formation vehicles (must exist, e.g. from
        :func:`sumo_formation.sumo.traffic.write_routes`). Its ``maxSpeed`` must exceed
        every plant speed, else SUMO warns about the implied speed each step.
    route_id : str
        Route of the formation vehicles (must exist; should cover every edge they drive
        on: moveToXY with keepRoute=2 replaces the route by the single mapped edge when
        that edge is not on it).
    front_offset_m : float
        Distance [m] from the plant's reference point forward to the front bumper along
        the heading. SUMO positions (moveToXY, fcd.xml, getPosition) are front-bumper
        centres; 0 when the plant already gives the front bumper.

    Attributes
    ----------
    calls : int
        SUMO calls made so far (moveToXY, setSpeed, setSignals, add, ...), for bounding
        the per-step cost.
    """

    def __init__(self, conn: Any, ids: Sequence[str], type_id: str = "formation",
                 route_id: str = "formation", *, front_offset_m: float = 0.0):
        self.conn = conn
        self.ids = tuple(str(i) for i in ids)
        if len(set(self.ids)) != len(self.ids) or not self.ids:
            raise ValueError(f"ids must be non-empty and unique, got {self.ids}")
        self.type_id = str(type_id)
        self.route_id = str(route_id)
        self.front_offset_m = float(front_offset_m)
        self.calls = 0
        self.inserted = False
        self._signal_mask = np.zeros(self.n, dtype=int)
        self._last_speed: np.ndarray | None = None
        self._signals_active = np.zeros(self.n, dtype=bool)  # TraCI override sent last step
        self._raw = _raw_calls(conn)


    @property
    def n(self) -> int:
        """Number of formation vehicles."""
        return len(self.ids)

    # ------------------------------------------------------------------ helpers
    def _arrays(self, x, y, angle_deg, speed_mps) -> np.ndarray:
        """The commanded state as one checked (4, n) array: x, y [m] (the front bumper
        moved by ``front_offset_m``), angle in [0, 360) [deg], speed [m/s] (this runs
        every SUMO step for every formation vehicle)."""
        try:
            arrs = np.array((x, y, angle_deg, speed_mps), dtype=float)
        except ValueError:  # a mix of scalars and arrays
            arrs = None
        if arrs is None or arrs.shape != (4, self.n):  # scalars: one value for all
            arrs = np.empty((4, self.n))
            for row, a in zip(arrs, (x, y, angle_deg, speed_mps)):
                row[:] = a
        if not np.isfinite(arrs).all():
            for name, a in zip(("x", "y", "angle_deg", "speed_mps"), arrs):
                if not np.isfinite(a).all():
                    raise ValueError(f"{name} must be finite, got {a}")
        if (arrs[3] < 0).any():
            raise ValueError(f"speed_mps must be >= 0 (SUMO vehicles do not reverse), "
                             f"got {arrs[3]}")
        if self.front_offset_m:
            h = np.radians(90.0 - arrs[2])
            arrs[0] += self.front_offset_m * np.cos(h)
            arrs[1] += self.front_offset_m * np.sin(h)
        np.mod(arrs[2], 360.0, out=arrs[2])
        return arrs

    def _call(self, fn, *args, **kwargs):
        self.calls += 1
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            name = getattr(fn, "__name__", "call")
            raise SumoStepError(f"SUMO {name}{args[:1]} failed: {' '.join(str(exc).split())}") from exc

    def _send(self, arrs: np.ndarray) -> None:
        veh = self.conn.vehicle
        v = arrs[3]
        if self._raw is not None:
            self._send_raw(arrs)
        else:
            move, speed = veh.moveToXY, veh.setSpeed
            # one loop over plain floats (the per-call wrapper _call costs as much as
            # setSpeed itself with 1000 vehicles); a failure is reported as _call reports it
            rows = zip(self.ids, *arrs.tolist())
            fn, vid, done = move, "", 0
            try:
                for vid, xi, yi, ai, vi in rows:
                    fn = move
                    move(vid, "", -1, xi, yi, ai, keepRoute=KEEP_ROUTE_EXACT)
                    fn = speed
                    speed(vid, vi)
                    done += 2
            except Exception as exc:
                self.calls += done + 1
                name = getattr(fn, "__name__", "call")
                raise SumoStepError(f"SUMO {name}{(vid,)} failed: "
                                    f"{' '.join(str(exc).split())}") from exc
            self.calls += done
        self._send_signals(v)
        self._last_speed = v.copy()

    def _send_raw(self, arrs: np.ndarray) -> None:
        """_send on libsumo: every moveToXY, then every setSpeed, each a ``map`` over
        the extension's function (the order of the vehicles' commands within a step
        does not matter: SUMO applies them in its next step)."""
        move, speed = self._raw
        n = self.n
        x, y, angle, v = arrs.tolist()
        for name, fn, args in (
                ("moveToXY", move, (repeat("", n), repeat(-1, n), x, y, angle,
                                    repeat(KEEP_ROUTE_EXACT, n))),
                ("setSpeed", speed, (v,))):
            ids = iter(self.ids)
            try:
                deque(map(fn, ids, *args), 0)
            except Exception as exc:
                i = n - sum(1 for _ in ids) - 1  # the vehicle whose call failed
                self.calls += i + 1
                raise SumoStepError(f"SUMO {name}{(self.ids[i],)} failed: "
                                    f"{' '.join(str(exc).split())}") from exc
            self.calls += n

    def _send_signals(self, v: np.ndarray) -> None:
        if not self._signal_mask.any() and not self._signals_active.any():
            return  # no blinker on and none to hand back: nothing to send
        veh = self.conn.vehicle
        braking = (np.zeros(self.n, dtype=bool) if self._last_speed is None
                   else v < self._last_speed - 1e-6)
        for i, vid in enumerate(self.ids):
            mask = int(self._signal_mask[i])
            if mask:
                word = mask | (SIGNAL_BRAKELIGHT if braking[i] else 0)
                self._call(veh.setSignals, vid, word)
                self._signals_active[i] = True
            elif self._signals_active[i]:  # hand the signals back to SUMO
                self._call(veh.setSignals, vid, -1)
                self._signals_active[i] = False

    # ------------------------------------------------------------------ public
    def insert(self, x, y, angle_deg, speed_mps, lane=None) -> None:
        """Add the formation vehicles; after the next step they are at (x, y).

        Give the plant state at the current ``sess.time_s`` (see the module notes on
        timing); 3 calls per vehicle plus one, then as :meth:`place`.

        ``vehicle.add`` (depart now) followed at once by moveToXY + setSpeed: the
        moveToXY forces the insertion even where SUMO's own insertion check would refuse
        (occupied lane), so the formation starts exactly where the plant is.

        Parameters
        ----------
        x, y : array_like, shape (n,)
            Network position [m] of each vehicle (front bumper unless ``front_offset_m``).
        angle_deg : array_like, shape (n,)
            Navigational heading [deg] (90 = +x), see :func:`sumo_formation.sumo.road.heading_to_sumo_angle_deg`.
        speed_mps : array_like, shape (n,)
            Speed [m/s], >= 0.
        lane : array_like of int, shape (n,), optional
            SUMO lane index hint used as ``departLane`` (the final lane follows from y).
        """
        if self.inserted:
            raise RuntimeError("formation vehicles already inserted")
        arrs = self._arrays(x, y, angle_deg, speed_mps)
        v = arrs[3]
        lanes = None if lane is None else np.broadcast_to(np.asarray(lane, dtype=int), (self.n,))
        veh = self.conn.vehicle
        vmax = float(self._call(self.conn.vehicletype.getMaxSpeed, self.type_id))
        for i, vid in enumerate(self.ids):
            self._call(veh.add, vid, self.route_id, typeID=self.type_id, depart="now",
                       departLane="best" if lanes is None else str(int(lanes[i])),
                       departPos="base", departSpeed=repr(float(min(v[i], vmax))))
            self._call(veh.setSpeedMode, vid, SPEED_MODE_ALL_CHECKS_OFF)
            self._call(veh.setLaneChangeMode, vid, LANE_CHANGE_MODE_OFF)
        self.inserted = True
        self._send(arrs)

    def place(self, x, y, angle_deg, speed_mps) -> None:
        """Command the vehicles' state of the coming step (plant state at ``sess.time_s``).

        After ``sess.step()`` SUMO holds exactly this position (front bumper, exact
        lateral offset), heading and speed; fcd.xml writes it with the pre-step time.

        2 calls per vehicle (moveToXY, setSpeed), plus one setSignals per vehicle
        with a blinker on (and one when it goes off).

        Parameters
        ----------
        x, y : array_like, shape (n,)
            Network position [m] (front bumper unless ``front_offset_m``).
        angle_deg : array_like, shape (n,)
            Navigational heading [deg] (90 = +x).
        speed_mps : array_like, shape (n,)
            Plant speed [m/s], >= 0 (the magnitude of the velocity: SUMO's speed).
        """
        if not self.inserted:
            raise RuntimeError("insert() the formation vehicles before place()")
        self._send(self._arrays(x, y, angle_deg, speed_mps))

    def signals(self, mask_left, mask_right) -> None:
        """Set the blinkers (lane-change intent) sent with every following place().

        Parameters
        ----------
        mask_left, mask_right : array_like of bool, shape (n,)
            Left / right blinker on. Both on gives both bits (not hazard lights).
        """
        left, right = np.asarray(mask_left, dtype=bool), np.asarray(mask_right, dtype=bool)
        if left.shape != (self.n,) or right.shape != (self.n,):  # scalars, (1,): broadcast
            left = np.broadcast_to(left, (self.n,))
            right = np.broadcast_to(right, (self.n,))
        if not (left.any() or right.any()):  # the usual case, every SUMO step
            self._signal_mask = np.zeros(self.n, dtype=int)
            return
        self._signal_mask = (np.where(left, SIGNAL_BLINKER_LEFT, 0)
                             | np.where(right, SIGNAL_BLINKER_RIGHT, 0)).astype(int)

    def release(self) -> None:
        """Hand the vehicles back to SUMO's own models (speed -1, default modes)."""
        veh = self.conn.vehicle
        for vid in self.ids:
            self._call(veh.setSpeed, vid, -1.0)
            self._call(veh.setSpeedMode, vid, SPEED_MODE_DEFAULT)
            self._call(veh.setLaneChangeMode, vid, LANE_CHANGE_MODE_DEFAULT)
            self._call(veh.setSignals, vid, -1)
        self._signals_active[:] = False
        self._signal_mask[:] = 0

    def remove(self) -> None:
        """Remove the formation vehicles from the simulation."""
        for vid in self.ids:
            self._call(self.conn.vehicle.remove, vid)
        self.inserted = False

    def courtesy(self, vehicle: str, speed_mps: float | None) -> None:
        """Ask a background vehicle to let a formation vehicle in: it approaches and holds
        ``speed_mps`` within its own acceleration limits (``vehicle.setSpeed`` under its
        default speed mode); ``None`` hands it back to SUMO's models. Ignored when the
        vehicle has left the simulation."""
        try:
            self._call(self.conn.vehicle.setSpeed, vehicle,
                       -1.0 if speed_mps is None else float(speed_mps))
        except SumoStepError:
            pass

    def clear(self, ids: Sequence[str]) -> None:
        """Remove other (background) vehicles, e.g. where the formation enters live
        traffic (the insertion policy 'clear'); one call per vehicle."""
        for vid in ids:
            self._call(self.conn.vehicle.remove, vid)

    def define(self, length_m: float, width_m: float, max_speed_mps: float,
               route_edges: Sequence[str], color: tuple[int, int, int, int] = (255, 0, 0, 255)) -> None:
        """Create the formation vType and route in a running simulation when they are
        missing (a simulation the user started on their own network); existing ones are
        left as they are."""
        conn = self.conn
        if self.type_id not in conn.vehicletype.getIDList():
            self._call(conn.vehicletype.copy, "DEFAULT_VEHTYPE", self.type_id)
            self._call(conn.vehicletype.setLength, self.type_id, float(length_m))
            self._call(conn.vehicletype.setWidth, self.type_id, float(width_m))
            self._call(conn.vehicletype.setMaxSpeed, self.type_id, float(max_speed_mps))
            self._call(conn.vehicletype.setMinGap, self.type_id, 0.5)
            self._call(conn.vehicletype.setColor, self.type_id, color)
        if self.route_id not in conn.route.getIDList():
            self._call(conn.route.add, self.route_id, list(route_edges))


def place_many(actuators: Sequence["FormationActuator"], x, y, angle_deg,
               speed_mps) -> None:
    """:meth:`FormationActuator.place` of several actuators at once: the arguments hold
    their vehicles one actuator after the other (in their ``ids`` order); the commands
    are checked and the angles wrapped over all of them in one go (several formations,
    every SUMO step), then each actuator sends its own. Any value the checks refuse, or
    an actuator with a ``front_offset_m`` or not inserted: each :meth:`place` in turn,
    which raises as it does."""
    arrs = np.array((x, y, angle_deg, speed_mps), dtype=float)
    total = sum(a.n for a in actuators)
    if (arrs.shape != (4, total) or not np.isfinite(arrs).all() or (arrs[3] < 0).any()
            or any(a.front_offset_m or not a.inserted for a in actuators)):
        start = 0
        for a in actuators:
            cut = slice(start, start + a.n)
            a.place(*(np.asarray(c)[cut] for c in (x, y, angle_deg, speed_mps)))
            start += a.n
        return
    np.mod(arrs[2], 360.0, out=arrs[2])
    start = 0
    for a in actuators:
        a._send(arrs[:, start:start + a.n])
        start += a.n


class NativeActuator:
    """Insert and command SUMO's own vehicles (a study's ``native`` variant): SUMO drives
    them with its car-following and lane-change models; this only adds them, places them
    once, caps their speed and asks for lanes.

    The calls go to SUMO unwrapped (an error is SUMO's own exception), one per method.

    Parameters
    ----------
    conn : module or traci.connection.Connection
        ``SumoSession.conn`` (libsumo module or traci connection).
    """

    def __init__(self, conn: Any):
        self.conn = conn

    def add_route(self, route_id: str, edges: Sequence[str]) -> None:
        """Add a route of these edges unless one of that id exists."""
        if route_id not in self.conn.route.getIDList():
            self.conn.route.add(route_id, list(edges))

    def add(self, vid: str, route_id: str, type_id: str, lane: int, pos_m: "float | str",
            speed_mps: float) -> None:
        """Add a vehicle departing now on lane ``lane`` at ``pos_m`` along its first edge
        (a number [m], or SUMO's word: ``"base"``) with ``speed_mps`` (SUMO's insertion
        checks apply)."""
        pos = pos_m if isinstance(pos_m, str) else repr(float(pos_m))
        self.conn.vehicle.add(vid, route_id, typeID=type_id, depart="now",
                              departLane=str(int(lane)), departPos=pos,
                              departSpeed=repr(float(speed_mps)))

    def place(self, vid: str, x: float, y: float, angle_deg: float,
              keep_route: int = KEEP_ROUTE_EXACT) -> None:
        """One ``moveToXY`` to this position (front bumper, incl. the lateral offset with
        :data:`KEEP_ROUTE_EXACT`) and SUMO angle [deg]; from the next step on SUMO drives
        the vehicle."""
        self.conn.vehicle.moveToXY(vid, "", -1, float(x), float(y), float(angle_deg),
                                   keepRoute=keep_route)

    def set_max_speed(self, vid: str, speed_mps: float) -> None:
        """The vehicle's maxSpeed [m/s] (obeyed at once, within its models)."""
        self.conn.vehicle.setMaxSpeed(vid, speed_mps)

    def change_lane(self, vid: str, lane: int, duration_s: float) -> None:
        """Ask for lane index ``lane`` for ``duration_s``; SUMO's lane-change model
        decides when a gap is good enough."""
        self.conn.vehicle.changeLane(vid, lane, duration_s)
