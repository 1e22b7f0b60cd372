"""Start, step and close one SUMO simulation (libsumo by default, traci + sumo-gui on request).

SUMO comes from PyPI: the ``eclipse-sumo`` wheel (Python package ``sumo``) ships the
binaries (``bin/sumo``, ``bin/sumo-gui``, ``bin/netconvert``) and the data directory
(XML schemas, type maps); ``libsumo`` ships the in-process library. No system SUMO and
no ``SUMO_HOME`` environment variable are needed: :func:`ensure_sumo_home` sets
``SUMO_HOME`` (only if it is unset) to the ``sumo`` package directory before libsumo is
imported or a SUMO binary is run. ``libsumo/__init__.py`` (1.28) does the same on import
(from ``sumo_data`` or ``sumo``); without ``SUMO_HOME`` the binaries warn "disabling XML
validation" and fall back to built-in type maps, so it is set here explicitly as well.

libsumo and traci are imported lazily, inside :class:`SumoSession` only.

Start failures raise :class:`~sumo_formation.sumo.SumoStartError` with a one-line
message. libsumo itself raises ``libsumo.TraCIException`` with a text that is often just
``"Process Error"``; SUMO's real error text goes to the C-level stderr (file descriptor
2), and ``--error-log`` stays empty for load errors, so the session redirects fd 2 into
``out_dir/sumo_start.log`` while libsumo loads and quotes the first ``Error:`` line.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Sequence

import numpy as np

from .. import safepoint
from . import SumoStartError, SumoStepError
from .settings import OUTPUT_FILES, SumoOptions

if TYPE_CHECKING:  # pragma: no cover
    from .gui import GuiOptions


# --------------------------------------------------------------------------- binaries
def sumo_home() -> Path:
    """Directory of the ``sumo`` Python package (eclipse-sumo wheel): ``bin/``, ``data/``.

    Returns
    -------
    pathlib.Path
        ``sumo.SUMO_HOME``.

    Raises
    ------
    SumoStartError
        If the ``eclipse-sumo`` package is not installed.
    """
    try:
        import sumo  # the eclipse-sumo wheel, not this package
    except ImportError as exc:  # pragma: no cover - dependency of the project
        raise SumoStartError("SUMO failed to start: the 'eclipse-sumo' Python package is "
                             "not installed (pip install eclipse-sumo)") from exc
    home = getattr(sumo, "SUMO_HOME", None)
    if home is None:  # pragma: no cover - some other module called 'sumo'
        raise SumoStartError(f"SUMO failed to start: the 'sumo' module at "
                             f"{getattr(sumo, '__file__', '?')} is not the eclipse-sumo wheel")
    return Path(home)


def ensure_sumo_home() -> Path:
    """Set ``os.environ['SUMO_HOME']`` to :func:`sumo_home` if it is unset or empty.

    Returns
    -------
    pathlib.Path
        The value of ``SUMO_HOME`` in effect afterwards.
    """
    if not os.environ.get("SUMO_HOME"):
        os.environ["SUMO_HOME"] = str(sumo_home())
    return Path(os.environ["SUMO_HOME"])


def sumo_binary(name: str = "sumo") -> Path:
    """Path of a SUMO executable shipped by the eclipse-sumo wheel.

    Parameters
    ----------
    name : str
        ``"sumo"``, ``"sumo-gui"``, ``"netconvert"``, ...

    Returns
    -------
    pathlib.Path
        ``<sumo package>/bin/<name>`` (``.exe`` on Windows).

    Raises
    ------
    SumoStartError
        If the executable does not exist.
    """
    exe = name + (".exe" if os.name == "nt" else "")
    path = sumo_home() / "bin" / exe
    if not path.is_file():
        raise SumoStartError(f"SUMO failed to start: executable {path} not found "
                             "(is the eclipse-sumo wheel installed completely?)")
    return path


def sumo_env() -> dict[str, str]:
    """Environment for SUMO subprocesses: the current one with ``SUMO_HOME`` set."""
    ensure_sumo_home()
    return dict(os.environ)


# --------------------------------------------------------------------------- states
@dataclass(frozen=True)
class VehicleStates:
    """State of SUMO vehicles after the last step (from subscriptions), one row each.

    Attributes
    ----------
    ids : tuple of str
        Vehicle ids, in the order of the arrays.
    x_m, y_m : numpy.ndarray
        Network position of the front-bumper centre [m], shape (n,).
    speed_mps : numpy.ndarray
        Speed [m/s], shape (n,).
    accel_mps2 : numpy.ndarray
        Acceleration over the last step [m/s^2], shape (n,).
    angle_deg : numpy.ndarray
        Navigational heading [deg] (0 = north/+y, 90 = east/+x, clockwise), shape (n,).
    lane_index : numpy.ndarray
        SUMO lane index (0 = rightmost), int, shape (n,); -1 off the network.
    lateral_m : numpy.ndarray
        Lateral offset from the lane centre [m], positive to the left, shape (n,).
    length_m, width_m : numpy.ndarray
        Vehicle length and width [m], shape (n,).
    type_id : tuple of str
        vType ids.
    """

    ids: tuple[str, ...]
    x_m: np.ndarray
    y_m: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    angle_deg: np.ndarray
    lane_index: np.ndarray
    lateral_m: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    type_id: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, ids: Sequence[str]) -> "VehicleStates":
        """Rows of ``ids`` in that order (``KeyError`` naming a missing id)."""
        pos = {v: i for i, v in enumerate(self.ids)}
        missing = [v for v in ids if v not in pos]
        if missing:
            raise KeyError(f"vehicles not in SUMO: {missing}")
        idx = np.array([pos[v] for v in ids], dtype=int)
        return VehicleStates(
            ids=tuple(ids), x_m=self.x_m[idx], y_m=self.y_m[idx],
            speed_mps=self.speed_mps[idx], accel_mps2=self.accel_mps2[idx],
            angle_deg=self.angle_deg[idx], lane_index=self.lane_index[idx],
            lateral_m=self.lateral_m[idx], length_m=self.length_m[idx],
            width_m=self.width_m[idx], type_id=tuple(self.type_id[i] for i in idx))


# --------------------------------------------------------------------------- session
@contextlib.contextmanager
def stderr_to_file(path: Path, stdout: bool = False) -> Iterator[None]:
    """Redirect the process' file descriptor 2 (C-level stderr) into ``path``; with
    ``stdout`` also descriptor 1, so that what SUMO prints (its loading messages, a
    user configuration's ``verbose`` log) lands in the file, not on the terminal."""
    fds = (1, 2) if stdout else (2,)
    streams = (sys.stdout, sys.stderr) if stdout else (sys.stderr,)
    for s in streams:
        s.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(path, "wb") as sink:
            for fd in fds:
                os.dup2(sink.fileno(), fd)
            try:
                yield
            finally:
                for s in streams:
                    try:
                        s.flush()
                    except Exception:  # pragma: no cover
                        pass
                for fd, keep in zip(fds, saved):
                    os.dup2(keep, fd)
    finally:
        for keep in saved:
            os.close(keep)


_ERROR_RE = re.compile(r"^(?:Error|Fatal error):\s*(.*)$")


def sumo_error_line(text: str) -> str | None:
    """First ``Error: ...`` message of SUMO console text, as one line.

    SUMO writes ``Error: <message>`` and continues long messages on following lines
    indented by a space; these are joined.

    Parameters
    ----------
    text : str
        Captured SUMO stderr.

    Returns
    -------
    str or None
        The message without the ``Error:`` prefix, or ``None`` if there is none.
    """
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = _ERROR_RE.match(line.rstrip())
        if m is None:
            continue
        parts = [m.group(1).strip()]
        for nxt in lines[i + 1:]:
            if nxt.startswith((" ", "\t")) and nxt.strip():
                parts.append(nxt.strip())
            else:
                break
        msg = " ".join(p for p in parts if p)
        if msg:
            return msg
    return None


def _xml_root_tag(path: Path, kind: str) -> str:
    """Root element name of an XML file, checking the whole file is well-formed XML.

    Raises
    ------
    SumoStartError
        If the file is not well-formed (one line, with expat's line / column).
    """
    import xml.parsers.expat

    from .netread import GZIP_ERRORS, open_net  # plain or gzipped (by its magic bytes)

    root: list[str] = []
    parser = xml.parsers.expat.ParserCreate()
    parser.StartElementHandler = lambda name, attrs: root.append(name) if not root else None
    try:
        with open_net(path) as fh:
            while chunk := fh.read(1 << 20):
                parser.Parse(chunk, False)
            parser.Parse(b"", True)
    except (xml.parsers.expat.ExpatError, *GZIP_ERRORS) as exc:
        raise SumoStartError(f"SUMO failed to start: {kind} file '{path}' is not well-formed "
                             f"XML ({exc})") from exc
    return root[0] if root else ""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


@contextlib.contextmanager
def _signals_close(proc: subprocess.Popen) -> Iterator[None]:
    """Inside: SIGINT and SIGTERM end ``proc`` (sumo-gui) with SIGINT instead of
    interrupting this process (only in the main thread; elsewhere they act as before)."""
    def close(signum, frame):
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGINT)

    previous = {}
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            previous[s] = signal.signal(s, close)
    except ValueError:  # not the main thread
        pass
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class SumoSession:
    """One running SUMO simulation; a context manager.

    ``with SumoSession(net, routes, additionals, options, out_dir) as sess:`` starts
    SUMO (libsumo in this process by default; traci + ``sumo-gui`` when ``gui=True``),
    ``sess.step()`` advances one step, ``sess.conn`` is the libsumo module or the traci
    :class:`traci.connection.Connection` (same API: ``sess.conn.vehicle.getSpeed(...)``)
    and SUMO is closed on exit, also when the body raised (which flushes and closes the
    raw outputs in ``out_dir``).

    Parameters
    ----------
    net_file : path-like
        SUMO network (``-n``).
    route_files : sequence of path-like
        Route files (``-r``), e.g. from :func:`sumo_formation.sumo.traffic.write_routes`.
    additional_files : sequence of path-like
        Additional files (``-a``), e.g. detectors from
        :func:`sumo_formation.sumo.detectors.write_detectors`.
    options : SumoOptions
        Run settings.
    out_dir : path-like
        Directory of the raw outputs (created): ``fcd.xml``, ``tripinfo.xml``,
        ``collisions.xml``, ``ssm.xml``, ``sumo.log`` (SUMO warnings and errors),
        ``sumo_start.log`` (SUMO console output while loading); detector outputs go
        wherever the additional file says (``write_detectors`` puts them here too).
    gui : bool or GuiOptions
        Run ``sumo-gui`` through traci (starts immediately); ``True`` is
        ``GuiOptions()``: the window stays open at the end until it is closed
        (:meth:`close` waits for it), ``GuiOptions(quit_on_end=True)`` closes it. The
        view (:attr:`view`, :class:`~sumo_formation.sumo.gui.GuiView`) follows the
        vehicles given to :meth:`follow`.
    backend : {"libsumo", "traci"} or None
        ``None``: libsumo, or traci when ``gui``. ``"traci"`` with ``gui=False`` runs the
        ``sumo`` binary as a TraCI server (the GUI code path without a display).
    track_vehicles : bool
        Subscribe every vehicle on departure so :meth:`vehicle_states` returns the state
        of all vehicles with one SUMO call per step.
    config_file : path-like, optional
        A user's SUMO configuration, given first (``-c``): every option it sets holds
        unless given here too. SUMO's command line *replaces* a list option of the
        config (``--route-files``, ``--additional-files``): the caller passes the merged
        lists (the config's first).

    Raises
    ------
    SumoStartError
        On ``__enter__`` / :meth:`start`, with a one-line message.

    Notes
    -----
    libsumo runs one simulation per process: a second libsumo session while one is
    open raises :class:`~sumo_formation.sumo.SumoStartError` (use ``backend="traci"``
    for parallel runs, or separate processes).
    """

    def __init__(self, net_file: str | os.PathLike, route_files: Sequence[str | os.PathLike] = (),
                 additional_files: Sequence[str | os.PathLike] = (),
                 options: SumoOptions | None = None, out_dir: str | os.PathLike = ".",
                 gui: "bool | GuiOptions" = False, backend: str | None = None,
                 track_vehicles: bool = False, config_file: str | os.PathLike | None = None):
        if isinstance(route_files, (str, os.PathLike)):
            route_files = [route_files]
        if isinstance(additional_files, (str, os.PathLike)):
            additional_files = [additional_files]
        self.net_file = Path(net_file)
        self.route_files = [Path(p) for p in route_files]
        self.additional_files = [Path(p) for p in additional_files]
        self.options = options if options is not None else SumoOptions()
        self.out_dir = Path(out_dir)
        self.gui = bool(gui)
        if self.gui:
            from .gui import GuiOptions

            self.gui_options = gui if isinstance(gui, GuiOptions) else GuiOptions()
        else:
            self.gui_options = None
        #: The sumo-gui view while it runs (None headless).
        self.view: Any = None
        #: With ``gui``: wait at :meth:`close` until the window is closed (unless
        #: ``quit_on_end``); a caller sets it False when the run was interrupted.
        self.keep_open = self.gui
        self.backend = backend or ("traci" if gui else "libsumo")
        if self.backend not in ("libsumo", "traci"):
            raise ValueError(f"backend must be 'libsumo' or 'traci', got {backend!r}")
        if self.gui and self.backend != "traci":
            raise ValueError("gui=True needs backend='traci' (sumo-gui is a separate process)")
        self.track_vehicles = bool(track_vehicles)
        self.config_file = Path(config_file) if config_file else None
        self.conn: Any = None
        self.command: list[str] = []
        self._proc: subprocess.Popen | None = None
        self._constants: Any = None
        self._steps = 0

    # ------------------------------------------------------------------ properties
    @property
    def outputs(self) -> dict[str, Path]:
        """Paths of the raw outputs by name (``fcd``, ``tripinfo``, ``collisions``,
        ``ssm``, ``log``, ``start_log``); a file exists only if SUMO wrote it."""
        out = self.out_dir.resolve()
        return {k: out / v for k, v in OUTPUT_FILES.items()}

    @property
    def is_open(self) -> bool:
        """Whether the simulation is running (started and not closed)."""
        return self.conn is not None

    @property
    def time_s(self) -> float:
        """Current simulation time [s] (one SUMO call)."""
        self._require_open()
        return float(self.conn.simulation.getTime())

    @property
    def step_length_s(self) -> float:
        """Step length [s]."""
        return self.options.step_length_s

    @property
    def steps(self) -> int:
        """Number of :meth:`step` calls so far."""
        return self._steps

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "SumoSession":
        self.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def _check_inputs(self) -> None:
        if self.config_file is not None and not self.config_file.is_file():
            raise SumoStartError(f"SUMO failed to start: config file '{self.config_file}' "
                                 "does not exist")
        if not self.net_file.is_file():
            raise SumoStartError(f"SUMO failed to start: net file '{self.net_file}' does not exist")
        for kind, files in (("route", self.route_files), ("additional", self.additional_files)):
            for p in files:
                if not p.is_file():
                    raise SumoStartError(f"SUMO failed to start: {kind} file '{p}' does not exist")
        # SUMO 1.28 (binary and libsumo) segfaults on some malformed nets, e.g. truncated
        # XML, instead of reporting an error: check well-formedness here first.
        root = _xml_root_tag(self.net_file, "net")
        if root != "net":
            raise SumoStartError(f"SUMO failed to start: net file '{self.net_file}' is not a "
                                 f"SUMO network (root element <{root}>, expected <net>)")
        for kind, files in (("route", self.route_files), ("additional", self.additional_files)):
            for p in files:
                _xml_root_tag(p, kind)
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            for p in self.options.extra_outputs(self.out_dir):  # sumo.extra_args' outputs
                p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SumoStartError(f"SUMO failed to start: cannot create output directory "
                                 f"'{self.out_dir}': {exc.strerror or exc}") from exc

    def _args(self) -> list[str]:
        a = ["-c", str(self.config_file.resolve())] if self.config_file else []
        a += ["--net-file", str(self.net_file.resolve())]
        if self.route_files:
            a += ["--route-files", ",".join(str(p.resolve()) for p in self.route_files)]
        if self.additional_files:
            a += ["--additional-files", ",".join(str(p.resolve()) for p in self.additional_files)]
        a += self.options.to_args(self.out_dir)
        if self.gui:
            from .gui import SETTINGS_FILE

            a += self.gui_options.args(self.out_dir / SETTINGS_FILE, self.options.extra_args)
        return a

    def start(self) -> "SumoSession":
        """Start SUMO (called by ``__enter__``).

        Returns
        -------
        SumoSession
            ``self``.

        Raises
        ------
        SumoStartError
            Missing input file, bad option, SUMO load error, libsumo already running.
        """
        if self.conn is not None:
            raise SumoStartError("SUMO failed to start: this session is already running")
        self._check_inputs()
        ensure_sumo_home()
        binary = sumo_binary("sumo-gui" if self.gui else "sumo")
        self.command = [str(binary)] + self._args()
        if self.gui and self.gui_options.settings_file is None:
            from .gui import SETTINGS_FILE, settings_xml

            (self.out_dir / SETTINGS_FILE).write_text(settings_xml())
        if self.backend == "libsumo":
            self._start_libsumo()
        else:
            self._start_traci()
        self._steps = 0
        if self.gui:
            from .gui import GuiView

            self.view = GuiView(self.conn, self.gui_options, self.out_dir)
            self.view.setup()
        if self.track_vehicles:
            self._subscribe_departures()
        return self

    def _start_libsumo(self) -> None:
        ensure_sumo_home()  # before the import: libsumo reads SUMO_HOME on load
        import libsumo

        if libsumo.isLoaded():
            raise SumoStartError("SUMO failed to start: a libsumo simulation is already "
                                 "running in this process (libsumo allows one at a time; "
                                 "close it or use backend='traci')")
        log = self.outputs["start_log"]
        error: Exception | None = None
        with stderr_to_file(log):
            try:
                libsumo.start(self.command)
            except Exception as exc:  # libsumo.TraCIException, sometimes RuntimeError
                error = exc
        text = log.read_text(errors="replace") if log.exists() else ""
        if error is not None:
            if libsumo.isLoaded():  # e.g. a missing route file leaves the net loaded
                with contextlib.suppress(Exception):
                    libsumo.close()
            msg = sumo_error_line(text) or _one_line(error) or type(error).__name__
            raise SumoStartError(f"SUMO failed to start: {msg}") from error
        if text.strip():  # warnings while loading: show them as SUMO would have
            sys.stderr.write(text if text.endswith("\n") else text + "\n")
        self.conn = libsumo
        self._constants = libsumo.constants

    def _start_traci(self) -> None:
        import traci
        from sumolib.miscutils import getFreeSocketPort

        log = self.outputs["start_log"]
        port = getFreeSocketPort()
        sink = open(log, "wb")
        try:
            self._proc = subprocess.Popen(self.command + ["--remote-port", str(port)],
                                          stdout=sink, stderr=subprocess.STDOUT, env=sumo_env())
        except OSError as exc:
            sink.close()
            raise SumoStartError(f"SUMO failed to start: cannot run {self.command[0]}: "
                                 f"{exc.strerror or exc}") from exc
        sink.close()  # the child holds its own copy of the descriptor
        conn = None
        said = io.StringIO()  # traci prints its retries ("Retrying in 1 seconds")
        try:
            with contextlib.redirect_stdout(said):  # 60 s, polled every 0.1 s
                conn = traci.connect(port, numRetries=600, proc=self._proc,
                                     waitBetweenRetries=0.1,
                                     label=f"sumo_formation_{os.getpid()}_{id(self)}")
            # SUMO accepts the connection before it has loaded everything (additional
            # files): the first command is answered only after a successful load
            conn.simulation.getTime()
        except Exception as exc:  # TraCIException("TraCI server already finished"), ...
            if conn is not None:
                with contextlib.suppress(Exception):
                    conn.close(wait=False)
            with contextlib.suppress(Exception):
                self._proc.wait(timeout=10)
            if self._proc.poll() is None:
                self._proc.kill()
                self._proc.wait()
            text = log.read_text(errors="replace") if log.exists() else ""
            self._proc = None
            last = said.getvalue().strip().splitlines()[-1:]
            msg = sumo_error_line(text)
            if not msg and self.gui and "unable to open display" in text:
                shown = os.environ.get("DISPLAY") or "unset"
                msg = (f"sumo-gui cannot open a display (DISPLAY {shown}); run it on a "
                       "desktop or under Xvfb (Xvfb :95 & then DISPLAY=:95 sumo-formation "
                       "run --gui ...)")
            msg = msg or _one_line(exc) or _one_line(" ".join(last)) or type(exc).__name__
            raise SumoStartError(f"SUMO failed to start: {msg}") from exc
        self.conn = conn
        self._constants = traci.constants

    def close(self) -> None:
        """Close SUMO (idempotent); SUMO finishes and closes its output files."""
        conn, self.conn = self.conn, None
        if conn is None:
            return
        try:
            if self.backend == "traci":
                conn.close(wait=False)  # traci would wait for sumo-gui without end
            else:
                conn.close()
        except Exception:  # a dead traci server, or libsumo already closed
            pass
        finally:
            if self._proc is not None:
                try:
                    self._wait_for_sumo()
                finally:
                    self._proc = None
            missing = self.view.missing() if self.view is not None else []
            if missing:
                sys.stderr.write(f"sumo-formation: warning: sumo-gui did not write "
                                 f"{len(missing)} of {len(self.view.requested)} "
                                 f"screenshot(s), e.g. {missing[0]}\n")

    def _wait_for_sumo(self) -> None:
        """After traci closed: SUMO ends and writes its outputs. sumo-gui kept open
        (``quit_on_end`` False) ends when its window is closed: wait for that when
        :attr:`keep_open`, else (and on Ctrl-C) end it with SIGINT, on which it closes
        its output files as at a normal end."""
        proc = self._proc
        held = self.gui and not self.gui_options.quit_on_end
        if held and self.keep_open and proc.poll() is None:
            tty = sys.stderr.isatty()  # a progress bar's line ends first
            sys.stderr.write(("\n" if tty else "") +
                             "sumo-formation: the run has ended; sumo-gui stays open until "
                             "its window is closed (or Ctrl-C; --gui-quit-on-end closes "
                             "it at the end)\n")
            sys.stderr.flush()
            with _signals_close(proc):  # Ctrl-C closes the window; the run stands
                proc.wait()
        if held and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:  # pragma: no cover
            proc.kill()
            proc.wait()

    def _require_open(self) -> None:
        if self.conn is None:
            raise SumoStepError("SUMO is not running (session not started or already closed)")

    # ------------------------------------------------------------------ stepping
    def step(self) -> float:
        """Advance the simulation by one step.

        Returns
        -------
        float
            Simulation time after the step [s] (``simulation.getTime()``). SUMO labels
            the state computed in this step, in every output, with the time *before*
            the step.

        Raises
        ------
        SumoStepError
            If SUMO reports an error (one line).
        KeyboardInterrupt
            Before the step, if a signal was noted for the next safe point
            (:mod:`sumo_formation.safepoint`).
        """
        safepoint.check()
        self._require_open()
        view = self.view
        if view is not None:
            view.before_step(self.options.begin_s + self._steps * self.options.step_length_s)
        try:
            self.conn.simulationStep()
            if view is not None:
                view.after_step()
        except Exception as exc:
            raise SumoStepError(f"SUMO step {self._steps + 1} failed: {_one_line(exc)}") from exc
        self._steps += 1
        if self.track_vehicles:
            self._subscribe_departures()
        return self.options.begin_s + self._steps * self.options.step_length_s

    def follow(self, ids: Sequence[str]) -> None:
        """In sumo-gui: follow these vehicles (the formation) with the view, each in its
        colour; nothing headless."""
        if self.view is not None:
            self.view.follow(ids)

    def run_until(self, t_end_s: float) -> float:
        """Step until the simulation time reaches ``t_end_s`` [s]; returns the time."""
        t = self.time_s
        n = int(round((t_end_s - t) / self.options.step_length_s))
        for _ in range(max(n, 0)):
            t = self.step()
        return t

    # ------------------------------------------------------------------ reading
    _VARS = ("VAR_POSITION", "VAR_SPEED", "VAR_ACCELERATION", "VAR_ANGLE", "VAR_LANE_INDEX",
             "VAR_LANEPOSITION_LAT", "VAR_LENGTH", "VAR_WIDTH", "VAR_TYPE")

    def _subscribe_departures(self) -> None:
        tc = self._constants
        sim = self.conn.simulation
        if self._steps == 0:
            sim.subscribe([tc.VAR_DEPARTED_VEHICLES_IDS])
            departed = self.conn.vehicle.getIDList()
        else:
            departed = sim.getSubscriptionResults().get(tc.VAR_DEPARTED_VEHICLES_IDS, ())
        vars_ = [getattr(tc, v) for v in self._VARS]
        for vid in departed:
            self.conn.vehicle.subscribe(vid, vars_)

    def subscribe(self, ids: Sequence[str]) -> None:
        """Subscribe vehicles to the state variables of :meth:`vehicle_states`.

        Needed only without ``track_vehicles`` (which subscribes every vehicle on
        departure); vehicles must already be in SUMO (e.g. after the insertion step).
        """
        self._require_open()
        vars_ = [getattr(self._constants, v) for v in self._VARS]
        for vid in ids:
            self.conn.vehicle.subscribe(vid, vars_)

    def vehicle_states(self, ids: Sequence[str] | None = None) -> VehicleStates:
        """State of the subscribed vehicles after the last step (one SUMO call).

        Parameters
        ----------
        ids : sequence of str, optional
            Return these vehicles in this order (``KeyError`` if one is not
            subscribed / not in SUMO); default: all subscribed vehicles.

        Returns
        -------
        VehicleStates
        """
        self._require_open()
        tc = self._constants
        res = self.conn.vehicle.getAllSubscriptionResults()
        keys = tuple(res.keys()) if ids is None else tuple(ids)
        missing = [v for v in keys if v not in res]
        if missing:
            raise KeyError(f"vehicles not subscribed or not in SUMO: {missing}")
        n = len(keys)
        xy = np.empty((n, 2))
        cols = {name: np.empty(n) for name in ("v", "a", "ang", "lat", "len", "wid")}
        lane = np.empty(n, dtype=int)
        types = []
        for i, vid in enumerate(keys):
            r = res[vid]
            xy[i] = r[tc.VAR_POSITION]
            cols["v"][i] = r[tc.VAR_SPEED]
            cols["a"][i] = r[tc.VAR_ACCELERATION]
            cols["ang"][i] = r[tc.VAR_ANGLE]
            cols["lat"][i] = r[tc.VAR_LANEPOSITION_LAT]
            cols["len"][i] = r[tc.VAR_LENGTH]
            cols["wid"][i] = r[tc.VAR_WIDTH]
            lane[i] = r[tc.VAR_LANE_INDEX]
            types.append(r[tc.VAR_TYPE])
        return VehicleStates(ids=keys, x_m=xy[:, 0].copy(), y_m=xy[:, 1].copy(),
                             speed_mps=cols["v"], accel_mps2=cols["a"], angle_deg=cols["ang"],
                             lane_index=lane, lateral_m=cols["lat"], length_m=cols["len"],
                             width_m=cols["wid"], type_id=tuple(types))
