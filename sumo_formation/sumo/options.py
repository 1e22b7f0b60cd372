"""SUMO's own options, and the policy for the further options a scenario appends to the
SUMO command line (``sumo.extra_args``).

The table of options is SUMO's: ``sumo --save-template stdout`` lists every option with
its synonyms, its type (a ``BOOL`` option may stand alone or take a truth value, every
other one needs a value) and its section (``input``, ``output``, ``report``,
``traci_server``, ...). It is read once a process (:func:`table`, about 0.2 s) and only
when a scenario has extra arguments or a ``.sumocfg`` of its own.

The policy (docs/sumo-options.md states it as a table): an option is refused, with one
line naming it and the scenario key to use where there is one, when it

* opens a TraCI port or waits for clients, loads another configuration, saves one,
  makes SUMO print and exit, or renames every output (``--output-prefix``):
  :data:`ESCAPES`;
* sets what the scenario sets (step length, seed, clock, network, route and additional
  files, collision handling, precision, SSM thresholds): :data:`SCENARIO_KEYS`;
* changes an output the package measures from (fcd, tripinfo, SSM, collisions, the error
  log): :data:`MEASURED`;
* is no SUMO option (with a did-you-mean), misses its value, is given twice, or is not
  an option where one is expected.

Allowed output files (``--summary-output``, ``--emission-output``, ``--log``, ...) must be
relative paths inside the run's folder; :func:`command_line` writes them into SUMO's
output directory (the run's ``sumo/``). Allowed input files (``--weight-files``, ...) are
resolved against a base folder (the scenario file's) and must exist.
"""

from __future__ import annotations

import difflib
import functools
import os
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Iterable, Sequence

from . import SumoStartError

#: Files the package itself writes in SUMO's output directory (the run's ``sumo/``): an
#: extra output may not take one of these names (nor begin with ``replay.``, the
#: replay's prefix). tests/sumo/test_options.py holds this list to the modules' names.
RUN_FILES = frozenset({
    "fcd.xml", "tripinfo.xml", "collisions.xml", "ssm.xml", "sumo.log", "sumo_start.log",
    "console.log", "routes.rou.xml", "detectors.add.xml", "run.sumocfg", "e1.xml",
    "edgedata.xml", "native.rou.xml", "gui-settings.xml",
})
RUN_PREFIXES = ("replay.",)

_NO_CLIENT = "the package drives SUMO itself and allows no outside client"
_SAVES = ("saves a SUMO configuration instead of running; the run writes its own "
          "(sumo/run.sumocfg)")
_RENAMES = ("renames every output, the package's own too, and can move them out of the "
            "run folder; name each output file instead")
#: Options refused outright: {long name: why}. Besides these, every option of SUMO's
#: ``traci_server`` section is refused as a port.
ESCAPES = {
    "remote-port": f"opens a TraCI server port; {_NO_CLIENT}",
    "num-clients": f"waits for TraCI clients; {_NO_CLIENT}",
    "configuration-file": "loads another SUMO configuration; name yours in sumo.config",
    "save-configuration": _SAVES,
    "save-configuration.relative": _SAVES,
    "save-template": _SAVES,
    "save-schema": _SAVES,
    "save-commented": _SAVES,
    "help": "makes SUMO print its help and exit",
    "version": "makes SUMO print its version and exit",
    "print-options": "makes SUMO print every option onto the console",
    "output-prefix": _RENAMES,
    "output-suffix": _RENAMES,
    "demo": "restarts the simulation at its end, without end",
    "start": "is set by the package (with --gui)",
    "quit-on-end": "is set by the package (with --gui; run --gui-quit-on-end)",
    "delay": ("does not slow sumo-gui while the package drives it through TraCI; use "
              "run --gui-delay MS"),
}
_FETCH = ("may make SUMO fetch an input file's schema over the network; allowed: never, "
          "local (SUMO's own schemas)")
_READS = "changes the format of the outputs the package reads (XML); allowed: xml"
#: Options allowed with some values only: {long name: (the values allowed, why others
#: are refused)}, in ``sumo.extra_args`` and in a user's ``.sumocfg`` alike.
VALUES = {
    "xml-validation": (("never", "local"), _FETCH),
    "xml-validation.net": (("never", "local"), _FETCH),
    "xml-validation.routes": (("never", "local"), _FETCH),
    "output.format": (("xml",), _READS),
    "output.compression": (("",), "compresses the outputs the package reads; none allowed"),
}


def value_refusal(name: str, value: str | None) -> str | None:
    """Why the policy refuses option ``name`` with ``value`` (:data:`VALUES`), or None."""
    allowed = VALUES.get(name)
    if allowed is None or value is None or value.strip() in allowed[0]:
        return None
    return allowed[1]


#: Of :data:`ESCAPES`, those also refused in a user's ``.sumocfg`` (``sumo.config``),
#: when set there away from their default.
CONFIG_ESCAPES = tuple(k for k in ESCAPES
                       if k not in ("configuration-file", "demo", "start", "quit-on-end",
                                    "delay"))
_CLOCK = "the run's clock is the package's"
#: Options the scenario sets: {long name: (the key(s) to use, why or None)}.
SCENARIO_KEYS = {
    "step-length": ("sumo.step_length_s", None),
    "seed": ("simulation.seed", None),
    "random": ("simulation.seed", "seeds SUMO from the clock; the run's seed is "
               "simulation.seed"),
    "begin": ("sumo.config", f"moves SUMO's begin; {_CLOCK}: SUMO begins at 0 s, or at the "
              "begin of your sumo.config; set it there"),
    "end": ("sumo.warmup_s, simulation.duration_s", f"ends SUMO; {_CLOCK}: it runs "
            "sumo.warmup_s and then simulation.duration_s; use those keys"),
    "load-state": ("sumo.warmup_s", f"loads a saved state with its own clock; {_CLOCK} "
                   "(sumo.warmup_s of background traffic before the formation)"),
    "net-file": ("road.network", None),
    "route-files": ("sumo.route_files", None),
    "additional-files": ("sumo.additional_files", None),
    "lateral-resolution": ("sumo.lateral_resolution_m", None),
    "collision.action": ("sumo.collision_action", None),
    "ignore-accidents": ("sumo.collision_action", "turns collision detection off; use "
                         "sumo.collision_action = \"none\""),
    "collision.check-junctions": ("sumo.collision_check_junctions", None),
    "time-to-teleport": ("sumo.time_to_teleport_s", None),
    "precision": ("sumo.output_precision", None),
    "device.ssm.thresholds": ("sumo.ssm_ttc_s, sumo.ssm_drac_mps2, sumo.ssm_pet_s", None),
}
#: Options that change what the package measures from: exact names, and name prefixes
#: (``fcd-output`` covers ``fcd-output.*``), each with the output it changes.
MEASURED = {
    "collision-output": "sumo/collisions.xml",
    "collision.mingap-factor": "sumo/collisions.xml",
    "error-log": "sumo/sumo.log",
    "no-step-log": "SUMO's console, kept quiet",
    "duration-log.disable": "SUMO's console, kept quiet",
    "human-readable-time": "the times in every output",
}
MEASURED_PREFIXES = {
    "fcd-output": "sumo/fcd.xml",
    "device.fcd.": "sumo/fcd.xml",
    "tripinfo-output": "sumo/tripinfo.xml",
    "device.tripinfo.": "sumo/tripinfo.xml",
    "device.ssm.": "sumo/ssm.xml",
}
#: SUMO's truth values (``StringUtils::toBool``, lower case).
TRUE, FALSE = ("1", "yes", "true", "on", "x", "t"), ("0", "no", "false", "off", "-", "f")
_NUMERIC = ("INT", "FLOAT", "TIME")


class OptionError(ValueError):
    """An extra SUMO argument refused by the policy; ``str()`` is one line naming it."""


@dataclass(frozen=True)
class Option:
    """One of SUMO's options (from its template)."""

    name: str  # the long name
    type: str  # BOOL, INT, FLOAT, TIME, STR, STR[], FILE
    section: str  # the template's section (input, output, report, traci_server, ...)
    synonyms: tuple[str, ...] = ()
    default: str = ""

    @property
    def is_output(self) -> bool:
        """Whether the option names a file SUMO writes."""
        n = self.name
        if self.type == "FILE":
            if n.endswith("input-file"):
                return False
            return self.section in ("output", "report") or n.endswith(("-output", ".output"))
        return self.type == "STR" and n.startswith("device.") and n.endswith(".file")

    @property
    def is_input(self) -> bool:
        """Whether the option names files (or a folder) SUMO reads."""
        return self.type == "FILE" and not self.is_output


@dataclass(frozen=True)
class Item:
    """One option of a command line as given: ``given`` as written (``-c``,
    ``--summary``), ``value`` its value (``None``: a BOOL standing alone)."""

    option: Option
    given: str
    value: str | None

    @property
    def name(self) -> str:
        return self.option.name

    @property
    def shown(self) -> str:
        """The option as written, with its long name if that differs."""
        long = "--" + self.name
        return long if self.given == long else f"{self.given} ({long})"


# --------------------------------------------------------------------------- SUMO's table
def parse_template(text: str) -> dict[str, Option]:
    """``sumo --save-template`` output as ``{every name and synonym: Option}``."""
    root = ET.fromstring(text)
    out: dict[str, Option] = {}
    for section in root:
        for el in section:
            syn = tuple((el.get("synonymes") or "").split())
            opt = Option(el.tag, el.get("type", "STR"), section.tag, syn, el.get("value", ""))
            for n in (el.tag, *syn):
                out.setdefault(n, opt)
    return out


def _sumo_binary() -> tuple[str, dict[str, str]]:
    """The eclipse-sumo wheel's ``sumo`` and an environment with ``SUMO_HOME`` (as
    :func:`sumo_formation.sumo.session.sumo_binary` finds it; that module imports this
    one, so this one does not import it)."""
    try:
        import sumo  # the eclipse-sumo wheel, not this package
        home = Path(sumo.SUMO_HOME)
    except (ImportError, AttributeError):  # pragma: no cover - dependency of the project
        raise SumoStartError("SUMO failed to start: the 'eclipse-sumo' Python package is "
                             "not installed (pip install eclipse-sumo)") from None
    env = dict(os.environ)
    env["SUMO_HOME"] = env.get("SUMO_HOME") or str(home)
    return str(home / "bin" / ("sumo.exe" if os.name == "nt" else "sumo")), env


@functools.lru_cache(maxsize=None)
def table(binary: str | None = None) -> dict[str, Option]:
    """SUMO's options, ``{every long name and synonym: Option}``, read from the SUMO
    binary (default: the eclipse-sumo wheel's ``sumo``) once a process.

    Raises
    ------
    SumoStartError
        SUMO cannot be run or gives no template.
    """
    exe, env = _sumo_binary()
    exe = binary or exe
    try:
        proc = subprocess.run([exe, "--save-template", "stdout"], capture_output=True,
                              text=True, timeout=120, env=env)
        return parse_template(proc.stdout[proc.stdout.index("<"):])
    except (OSError, subprocess.SubprocessError, ValueError, ET.ParseError) as exc:
        raise SumoStartError(f"SUMO failed to start: cannot read its options from {exe} "
                             f"--save-template: {' '.join(str(exc).split())}") from None


# --------------------------------------------------------------------------- parsing
def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _lookup(name: str, given: str, options: dict[str, Option]) -> Option:
    opt = options.get(name)
    if opt is not None:
        return opt
    longs = sorted({o.name for o in options.values()})
    close = difflib.get_close_matches(name, longs, n=1, cutoff=0.75)
    hint = f" (did you mean --{close[0]}?)" if close else ""
    raise OptionError(f"{given} is not a SUMO option{hint}")


def parse(tokens: Sequence[str], options: dict[str, Option] | None = None, *,
          policy: bool = False) -> list[Item]:
    """The options of a SUMO argument list, as SUMO reads them (``--name value``,
    ``--name=value``, ``-x value``; a BOOL option alone or with a truth value).

    Raises
    ------
    OptionError
        A token that is no option where one is expected, an unknown option (with a
        did-you-mean), an option missing its value, a BOOL option with a value that is
        no truth value, several one-letter options in one token (``-vW``); with
        ``policy``, an option the policy refuses (:func:`refusal`), as soon as it is
        read (so that a refused option missing its value is named as refused).
    """
    tokens = [str(t) for t in tokens]
    if not tokens:
        return []
    options = table() if options is None else options
    items: list[Item] = []
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        i += 1
        if not tok.startswith("-") or tok == "-" or tok == "--" or _is_number(tok):
            raise OptionError(f"{tok!r} is not an option where one is expected (SUMO "
                              "options begin with - or --, each value follows its option)")
        given, inline = (tok.split("=", 1) + [None])[:2] if "=" in tok else (tok, None)
        name = given[2:] if given.startswith("--") else given[1:]
        if not given.startswith("--") and len(name) > 1:
            raise OptionError(f"{given}: one letter after a single -, one option to a "
                              f"token (write -{name[0]} ... separately, long names as --name)")
        opt = _lookup(name, given, options)
        why = refusal(opt) if policy else None
        if why is not None:
            raise OptionError(f"{_show(given, opt)} {why}")
        if inline is not None:
            value = inline
        elif opt.type == "BOOL":
            nxt = tokens[i] if i < len(tokens) else None
            if nxt is not None and not (nxt.startswith("-") and nxt != "-"):
                value, i = nxt, i + 1
            else:
                value = None
        else:
            nxt = tokens[i] if i < len(tokens) else None
            if nxt is None or (nxt.startswith("-") and nxt != "-"
                               and not (opt.type in _NUMERIC and _is_number(nxt))):
                after = "is the last argument" if nxt is None else f"is followed by {nxt}"
                raise OptionError(f"{_show(given, opt)} needs a value ({opt.type}) and "
                                  f"{after}")
            value, i = nxt, i + 1
        if opt.type == "BOOL" and value is not None and value.lower() not in TRUE + FALSE:
            raise OptionError(f"{_show(given, opt)} takes true or false (or stands alone), "
                              f"got {value!r}")
        items.append(Item(opt, given, value))
    return items


def _show(given: str, opt: Option) -> str:
    return Item(opt, given, None).shown


# --------------------------------------------------------------------------- the policy
def refusal(opt: Option) -> str | None:
    """Why the policy refuses an option in ``sumo.extra_args`` (``None``: allowed)."""
    n = opt.name
    if n in ESCAPES:
        return ESCAPES[n]
    if opt.section == "traci_server":
        return f"opens a TraCI server; {_NO_CLIENT}"
    if n in SCENARIO_KEYS:
        key, why = SCENARIO_KEYS[n]
        if why is not None:
            return why
        return f"sets what {key} sets; use {'those keys' if ',' in key else 'that key'}"
    what = MEASURED.get(n) or next((w for p, w in MEASURED_PREFIXES.items()
                                    if n.startswith(p)), None)
    if what is not None:
        return (f"changes what the package measures from ({what}); the package sets it "
                "itself")
    return None


def path_fragment(opt: Option) -> bool:
    """Whether an option's value becomes part of an output's file name without being a
    file itself (``--save-state.suffix``: prefix + time + suffix)."""
    return (opt.section == "output" and opt.type == "STR"
            and opt.name.endswith(("prefix", "suffix")))


def fragment_refusal(value: str) -> str | None:
    """Why a path fragment's value is refused (it could leave the run folder), or None."""
    v = value.strip()
    if "/" in v or "\\" in v or ".." in v or v.startswith("~") or ":" in v:
        return ("is part of an output's file name and may hold no folder (no '/', '\\', "
                "'..', '~' or drive); give a plain name fragment")
    return None


def _outside(value: str) -> bool:
    return (os.path.isabs(value) or PureWindowsPath(value).is_absolute()
            or PureWindowsPath(value).drive != "" or value.startswith("~")
            or ".." in PurePosixPath(value.replace("\\", "/")).parts)


def _files(value: str) -> list[str]:
    return [v for v in value.split(",") if v.strip()]


def check(tokens: Sequence[str], base: str | os.PathLike | None = None,
          options: dict[str, Option] | None = None) -> list[Item]:
    """Check extra SUMO arguments against the policy (the module's docstring).

    Parameters
    ----------
    tokens : sequence of str
        The arguments, as ``sumo.extra_args`` gives them.
    base : path, optional
        Folder that relative input files are resolved against (default: the current
        one), e.g. the scenario file's.

    Returns
    -------
    list of Item
        The options, as parsed.

    Raises
    ------
    OptionError
        The first refused argument, one line naming it (and the key to use).
    """
    if isinstance(tokens, str):
        raise OptionError("must be a list of arguments, not one string")
    items = parse(tokens, options, policy=True)
    seen: dict[str, Item] = {}
    for it in items:
        if it.name in seen:
            raise OptionError(f"{it.shown} is given twice (SUMO takes an option once)")
        seen[it.name] = it
        if it.value is None:
            continue
        why = value_refusal(it.name, it.value)
        if why is not None:
            raise OptionError(f"{it.shown} {it.value}: {why}")
        if path_fragment(it.option) and (why := fragment_refusal(it.value)):
            raise OptionError(f"{it.shown} {it.value}: {why}")
        if it.option.is_output:
            for v in _files(it.value) or [it.value]:
                if _outside(v):
                    raise OptionError(f"{it.shown} {v}: outside the run folder; give a "
                                      "relative file name, written into the run's sumo/")
                rel = PurePosixPath(v.replace("\\", "/")).as_posix()
                if rel in RUN_FILES or rel.startswith(RUN_PREFIXES):
                    raise OptionError(f"{it.shown} {v}: the run's own sumo/{rel}; choose "
                                      "another name")
        elif it.option.is_input:
            for v in _files(it.value):
                p = _resolve(v, base)
                if not p.exists():
                    raise OptionError(f"{it.shown} {v}: no such file: {p}")
                if it.name == "gui-settings-file":
                    check_gui_settings(p)
    return items


def check_gui_settings(path: str | os.PathLike) -> None:
    """Refuse (OptionError, one line) a sumo-gui settings file that would write outside
    the run: a ``<snapshot file=...>`` makes sumo-gui save a picture where the file says
    (the run's own pictures are ``run --screenshot-every``, into OUT/screenshots/); a
    file that is no XML is refused too."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise OptionError(f"{p}: not a sumo-gui settings file (XML: {exc})") from None
    except OSError as exc:
        raise OptionError(f"{p}: {exc.strerror or exc}") from None
    for el in root.iter():
        if el.tag == "snapshot":
            raise OptionError(f"{p}: <snapshot file={el.get('file', '')!r}> makes sumo-gui "
                              "write a picture where the file says, outside the run's "
                              "policy; use run --screenshot-every (OUT/screenshots/)")


def folder_of(source: str | os.PathLike) -> Path:
    """The folder of a scenario file (the working folder if there is no such file):
    where ``sumo.extra_args``' relative input files are, as ``sumo.route_files``'."""
    src = Path(source)
    return src.resolve().parent if src.is_file() else Path.cwd()


def _resolve(value: str, base: str | os.PathLike | None) -> Path:
    p = Path(value).expanduser()
    if not p.is_absolute() and base is not None:
        p = Path(base) / p
    return p.resolve()


def resolve_inputs(tokens: Sequence[str], base: str | os.PathLike,
                   options: dict[str, Option] | None = None) -> tuple[str, ...]:
    """The arguments with every input file made absolute against ``base`` (each option
    written ``--name value``); outputs and other values as they are."""
    out: list[str] = []
    for it in parse(tokens, options):
        value = it.value
        if it.option.is_input and value is not None:
            value = ",".join(str(_resolve(v, base)) for v in _files(value))
        out += [it.given] + ([] if value is None else [value])
    return tuple(out)


def resolved(tokens: Sequence[str], out_dir: str | os.PathLike,
             options: dict[str, Option] | None = None) -> list[tuple[str, str, str]]:
    """The options as ``(long name, value, kind)``, kind ``"output"``, ``"input"`` or
    ``""``: a BOOL alone as ``"true"``, relative outputs inside ``out_dir`` (absolute),
    relative inputs as they are (SUMO's working folder)."""
    out = Path(out_dir).resolve()
    rows = []
    for it in parse(tokens, options):
        value = "true" if it.value is None else it.value
        kind = "output" if it.option.is_output else "input" if it.option.is_input else ""
        if kind == "output":
            value = ",".join(v if _outside(v) else str(out / v) for v in _files(value))
        rows.append((it.name, value, kind))
    return rows


def command_line(tokens: Sequence[str], out_dir: str | os.PathLike,
                 options: dict[str, Option] | None = None) -> list[str]:
    """Extra arguments as given to SUMO: ``--long-name value`` each, relative output
    files written into ``out_dir`` (SUMO's output directory, the run's ``sumo/``)."""
    return [t for name, value, _ in resolved(tokens, out_dir, options)
            for t in ("--" + name, value)]


def output_files(tokens: Sequence[str], out_dir: str | os.PathLike,
                 options: dict[str, Option] | None = None) -> list[Path]:
    """The output files extra arguments name, inside ``out_dir``."""
    return [Path(v) for _, value, kind in resolved(tokens, out_dir, options)
            if kind == "output" for v in _files(value)]


def check_config(opts: dict[str, str], options: dict[str, Option] | None = None) -> None:
    """Refuse a user's ``.sumocfg`` options (``{name: value}``, as
    :func:`sumo_formation.sumo.sumocfg.read_sumocfg` reads them) that open a port, save a
    configuration, print and exit or rename every output (:data:`CONFIG_ESCAPES`), when
    set away from their default.

    Raises
    ------
    OptionError
        Naming the option.
    """
    options = table() if options is None else options
    for key, value in opts.items():
        opt = options.get(key)
        if opt is None:
            continue
        why = value_refusal(opt.name, value)
        if why is not None:
            raise OptionError(f"{key} = {value!r} {why}")
        if path_fragment(opt) and (why := fragment_refusal(value)):
            raise OptionError(f"{key} = {value!r} {why}")
        if opt.is_output and refusal(opt) is None:
            # written into the run's sumo/ under its file name (config_outputs): a name
            # the run could not write there is refused here, not by SUMO's command line
            for v in _files(value):
                name = PurePosixPath(v.strip().replace("\\", "/")).name
                if name.startswith("~") or name in (".", ".."):
                    raise OptionError(f"{key} = {value!r}: the run writes this output into "
                                      f"its sumo/ folder as {name!r}, which reads as a "
                                      "home folder or no file; name the file otherwise")
        if opt.name not in CONFIG_ESCAPES and opt.section != "traci_server":
            continue
        v = value.strip()
        if v == opt.default.strip() or v == "" or (opt.type == "BOOL" and v.lower() in FALSE):
            continue
        raise OptionError(f"{key} = {value!r} {refusal(opt)}")


def config_outputs(opts: dict[str, str], given: Iterable[str] = (),
                   options: dict[str, Option] | None = None) -> list[str]:
    """The output files a user's ``.sumocfg`` names (``{name: value}``), as arguments that
    write them into the run's ``sumo/`` under their file names instead (SUMO resolves a
    config's outputs against the config's folder: a run would write beside the user's
    files). Options the package sets itself (the policy refuses them in ``extra_args``) and
    options in ``given`` (``extra_args``' long names) are left out; a file name of the run's
    own (:data:`RUN_FILES`) gets the prefix ``config.``."""
    options = table() if options is None else options
    given = set(given)
    out: list[str] = []
    for key, value in opts.items():
        opt = options.get(key)
        if opt is None or not opt.is_output or not value.strip():
            continue
        if opt.name in given or refusal(opt) is not None:
            continue
        files = [PurePosixPath(v.strip().replace("\\", "/")).name for v in _files(value)]
        files = [f"config.{f}" if f in RUN_FILES or f.startswith(RUN_PREFIXES) else f
                 for f in files if f]
        if files:
            out += ["--" + opt.name, ",".join(files)]
    return out


def names(tokens: Iterable[str], options: dict[str, Option] | None = None) -> set[str]:
    """The long names of the options in an argument list."""
    return {it.name for it in parse(list(tokens), options)}
