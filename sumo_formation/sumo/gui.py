"""sumo-gui for a co-simulation run: a view that follows the formation, its vehicles in
the plots' colours, the background coloured by vehicle class, a delay, screenshots.

:class:`GuiOptions` is what ``sumo-formation run --gui`` (and ``run_cosim(gui=...)``)
asks for; :class:`GuiView` does it through traci's ``gui`` domain while
:class:`~sumo_formation.sumo.session.SumoSession` steps. None of it changes the
simulation: colours, the view and screenshots are drawing only, so a GUI run is the same
run as a headless one (tests/test_gui.py).

Timing. A SUMO step ``T -> T + dt`` shows the formation's state at ``T - t0`` (the
listener places the vehicles after each step for the next one; ``t0`` the SUMO time the
formation entered), and sumo-gui writes a screenshot asked for before a step at the end
of that step: the frame of formation time ``t`` is asked for before the step that starts
at ``t0 + t``.

Delay. traci (SUMO 1.28) cannot set sumo-gui's delay (eclipse-sumo/sumo#5430) and
sumo-gui does not apply ``--delay`` to steps a TraCI client drives: the view sleeps
before each step so that a step takes at least ``delay_ms`` of wall time, once the
formation is on the road (the warm-up runs at full speed). sumo-gui is started with
``--delay`` too, so its toolbar shows the value.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

#: sumo-gui's first (and only) view.
VIEW = "View #0"
#: The package's sumo-gui settings, written into SUMO's output folder (the run's sumo/).
SETTINGS_FILE = "gui-settings.xml"
#: The folder (in the run folder) of the ``--screenshot-every`` frames.
SCREENSHOT_DIR = "screenshots"

#: Background vehicles by SUMO vehicle class (RGBA): cars light, heavy vehicles dark,
#: the rest in between; none is one of the formation's colours.
CLASS_COLOURS = {
    "passenger": (200, 200, 200, 255),
    "truck": (130, 150, 185, 255),
    "trailer": (130, 150, 185, 255),
    "bus": (140, 110, 90, 255),
    "coach": (140, 110, 90, 255),
    "delivery": (165, 165, 150, 255),
}
OTHER_COLOUR = (170, 160, 140, 255)
#: |x| or |y| at least this: traci's INVALID_DOUBLE_VALUE (-2**30), a position SUMO does
#: not have yet (a vehicle added, not yet inserted).
INVALID = 2.0 ** 29


def frame_name(t_s: float) -> str:
    """File name of the frame of formation time ``t_s``: ``gui-0025.0s.png``."""
    return f"gui-{t_s:06.1f}s.png"


#: matplotlib's ``tab10`` and ``tab20``, the plots' vehicle colours
#: (:func:`sumo_formation.plots.style.vehicle_colours`; the sumo layer does not import
#: the plots, tests/test_gui.py holds the two equal).
TAB10 = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
         (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
TAB20 = ((31, 119, 180), (174, 199, 232), (255, 127, 14), (255, 187, 120), (44, 160, 44),
         (152, 223, 138), (214, 39, 40), (255, 152, 150), (148, 103, 189), (197, 176, 213),
         (140, 86, 75), (196, 156, 148), (227, 119, 194), (247, 182, 210), (127, 127, 127),
         (199, 199, 199), (188, 189, 34), (219, 219, 141), (23, 190, 207), (158, 218, 229))


def formation_colours(ids: Sequence[str]) -> dict[str, tuple[int, int, int, int]]:
    """The formation vehicles' colours as 0..255 RGBA, as the plots colour them:
    ``tab10`` in order for up to 10 vehicles, ``tab20`` (cycled) beyond."""
    table = TAB10 if len(ids) <= 10 else TAB20
    return {vid: (*table[k % len(table)], 255) for k, vid in enumerate(ids)}


@dataclass(frozen=True)
class GuiOptions:
    """How ``run --gui`` shows a run.

    Parameters
    ----------
    delay_ms : float
        Wall time a SUMO step takes at least once the formation is on the road [ms].
    quit_on_end : bool
        Close sumo-gui when the run ends; False: the window stays open until it is
        closed (SUMO finishes its output files then, and the run writes its own).
    screenshot_every_s : float or None
        Save a PNG of the view every this many seconds of formation time, from t = 0.
    screenshot_dir : path or None
        Where the frames go (``run`` passes ``OUT/screenshots``); None: ``screenshots/``
        in SUMO's output folder.
    screenshot_size : (int, int)
        Width and height of a frame [px].
    view_m : float
        Metres of road across the view that follows the formation.
    window_size : (int, int)
        sumo-gui's window [px].
    settings_file : path or None
        A sumo-gui settings file (``--gui-settings-file``) in place of the package's.
    """

    delay_ms: float = 0.0
    quit_on_end: bool = False
    screenshot_every_s: float | None = None
    screenshot_dir: str | os.PathLike | None = None
    screenshot_size: tuple[int, int] = (1280, 720)
    view_m: float = 120.0
    window_size: tuple[int, int] = (1280, 800)
    settings_file: str | os.PathLike | None = None

    def __post_init__(self) -> None:
        problems = []
        if not (math.isfinite(self.delay_ms) and self.delay_ms >= 0):
            problems.append(f"delay_ms must be >= 0, got {self.delay_ms}")
        every = self.screenshot_every_s
        if every is not None and not (math.isfinite(every) and every > 0):
            problems.append(f"screenshot_every_s must be > 0, got {every}")
        for name in ("screenshot_size", "window_size"):
            w, h = getattr(self, name)
            if int(w) < 1 or int(h) < 1:
                problems.append(f"{name} must be positive, got {w}x{h}")
        if not (math.isfinite(self.view_m) and self.view_m > 0):
            problems.append(f"view_m must be > 0, got {self.view_m}")
        if problems:
            raise ValueError("; ".join(problems))

    def args(self, settings: Path, given: Sequence[str] = ()) -> list[str]:
        """sumo-gui's arguments for these options (``settings``: the settings file the
        package wrote); an option already in ``given`` (``sumo.extra_args``) is left to it."""
        a = ["--start", "true", "--quit-on-end", "true" if self.quit_on_end else "false"]
        own = {"--window-size": f"{int(self.window_size[0])},{int(self.window_size[1])}",
               "--delay": f"{self.delay_ms:g}",
               "--gui-settings-file": str(Path(self.settings_file or settings).resolve())}
        for key, value in own.items():
            if not any(g == key or g.startswith(key + "=") for g in given):
                a += [key, value]
        return a


def settings_xml() -> str:
    """The package's sumo-gui settings: white ground, vehicles drawn in their given
    colour (the formation's own, the background's by class) at least 1 px, the names of
    the selected vehicles (the formation's) shown."""
    return """<?xml version="1.0" encoding="UTF-8"?>
<!-- sumo-gui settings of a sumo-formation run (sumo_formation/sumo/gui.py) -->
<viewsettings>
    <scheme name="sumo-formation">
        <background backgroundColor="white" showGrid="0"/>
        <vehicles vehicleMode="0" vehicleQuality="2" vehicle_minSize="1.00"
                  vehicle_exaggeration="1.00" vehicle_constantSize="0" showBlinker="1"
                  vehicleName_show="1" vehicleName_size="60.00" vehicleName_color="black"
                  vehicleName_bgColor="255,255,255,200" vehicleName_constantSize="1"
                  vehicleName_onlySelected="1"/>
    </scheme>
</viewsettings>
"""


class GuiView:
    """sumo-gui's view of one run, driven by :class:`SumoSession` around each step.

    ``setup()`` once SUMO runs (background colours), ``follow(ids)`` when the
    formation is in SUMO (its colours, the view on it, screenshots and the delay from
    now on), ``before_step(t)`` / ``after_step()`` around each SUMO step.
    """

    def __init__(self, conn: Any, options: GuiOptions, out_dir: str | os.PathLike):
        self.conn = conn
        self.options = options
        self.out_dir = Path(out_dir)
        self.ids: tuple[str, ...] = ()
        self.t0: float | None = None  # SUMO time the formation entered [s]
        self.requested: list[Path] = []  # frames asked for, in order
        self._next_shot = 0.0
        self._paced = None  # wall clock of the last paced step
        self._coloured: set[str] = set()
        self._zoomed = False
        self._look: tuple[float, float] | None = None
        self._steps = 0

    @property
    def screenshot_dir(self) -> Path:
        d = self.options.screenshot_dir
        return Path(d) if d is not None else self.out_dir / SCREENSHOT_DIR

    def setup(self) -> None:
        """Colour the background vehicle types by their vehicle class."""
        vt = self.conn.vehicletype
        for tid in vt.getIDList():
            if tid.startswith("DEFAULT_"):
                continue
            vt.setColor(tid, CLASS_COLOURS.get(vt.getVehicleClass(tid), OTHER_COLOUR))

    def look_at(self, x: float, y: float) -> None:
        """Centre the view on SUMO ``(x, y)`` at the following zoom (e.g. where the
        formation will enter, during the warm-up). Before SUMO's first step sumo-gui
        still fits its view to the network afterwards: the view is set again then."""
        self._look = (x, y)
        self._set_boundary(x, y)

    def _set_boundary(self, x: float, y: float) -> None:
        w = self.options.view_m
        sw, sh = self.options.screenshot_size
        h = w * sh / sw
        self.conn.gui.setBoundary(VIEW, x - w / 2, y - h / 2, x + w / 2, y + h / 2)

    def follow(self, ids: Sequence[str]) -> None:
        """Follow these vehicles (the formation) from now on: each in its colour, named,
        the view on the centre of their positions."""
        self.ids = tuple(ids)
        self.t0 = float(self.conn.simulation.getTime())
        self._colour()
        self._aim()
        if self.options.screenshot_every_s is not None:
            self.screenshot_dir.mkdir(parents=True, exist_ok=True)

    def _colour(self) -> None:
        """The formation's colours and selection (names), for the vehicles SUMO has."""
        todo = [v for v in self.ids if v not in self._coloured]
        if not todo:
            return
        colours = formation_colours(self.ids)
        present = set(self.conn.vehicle.getIDList())
        for vid in todo:
            if vid in present:
                self.conn.vehicle.setColor(vid, colours[vid])
                self.conn.gui.toggleSelection(vid, "vehicle")
                self._coloured.add(vid)

    def centre(self) -> tuple[float, float] | None:
        """SUMO x, y of the middle of the followed vehicles (their bounding box's
        centre), None when none is in SUMO."""
        xy = []
        present = set(self.conn.vehicle.getIDList()) if self.ids else set()
        for vid in self.ids:
            if vid in present:
                x, y = self.conn.vehicle.getPosition(vid)
                if abs(x) < INVALID and abs(y) < INVALID:  # added, not yet on the road
                    xy.append((x, y))
        if not xy:
            return None
        xs, ys = [p[0] for p in xy], [p[1] for p in xy]
        return (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2

    def before_step(self, sumo_time_s: float) -> None:
        """Before the step that starts at ``sumo_time_s``: ask for the frame this step
        draws when one is due, then wait out the delay."""
        if self.t0 is None:
            return
        every = self.options.screenshot_every_s
        t = sumo_time_s - self.t0
        if every is not None and t >= self._next_shot - 1e-6:
            t_shot = round(self._next_shot, 6)
            path = self.screenshot_dir / frame_name(t_shot)
            w, h = self.options.screenshot_size
            self.conn.gui.screenshot(VIEW, str(path.resolve()), int(w), int(h))
            self.requested.append(path)
            self._next_shot = round(self._next_shot + every, 9)
        if self.options.delay_ms > 0:
            now = time.perf_counter()
            if self._paced is not None:
                wait = self._paced + self.options.delay_ms / 1000.0 - now
                if wait > 0:
                    time.sleep(wait)
            self._paced = time.perf_counter()

    def after_step(self) -> None:
        """After a step: the view on the formation's centre."""
        self._steps += 1
        if self.t0 is None:
            if self._look is not None and self._steps == 1:
                self._set_boundary(*self._look)
            return
        self._colour()
        self._aim()

    def _aim(self) -> None:
        """The view on the formation's centre: zoomed the first time (the user may zoom
        afterwards), moved only after that."""
        centre = self.centre()
        if centre is None:
            return
        if self._zoomed:
            self.conn.gui.setOffset(VIEW, *centre)
        else:
            self._set_boundary(*centre)
            self._zoomed = True

    def missing(self) -> list[Path]:
        """Frames asked for that sumo-gui did not write (checked after it closed)."""
        return [p for p in self.requested if not p.is_file()]
