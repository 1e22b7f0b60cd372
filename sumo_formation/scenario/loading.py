"""Loading a scenario: its file read (``extends`` merged), the ``--set`` overrides applied,
every section read and checked, then the whole scenario checked (sizes, ids, memory,
footprints) and the checks of the layers above that the caller passes."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from ..errors import ScenarioError
from .bounds import MAX_SEED
from .checks import _check_ids, _check_sizes, check_footprints
from .config import FormationStep, LeaderSegment
from .channel_section import _channel
from .core_sections import (_controller, _fleet, _formation, _leader, _metrics, _plant,
                            _trigger, _vehicles)
from .files import PATH_KEYS, table_at, _forget_network, _forget_traffic, _names, _read_toml, _resolve_paths
from .memory import _check_memory
from .model import Scenario
from .overrides import apply_override
from .reader import _count, _multiple, _positive, _Reader, _show
from .sumo_sections import (_detectors, _formations, _insertion, _road, _sumo, _supervisor,
                            _traffic)
from .userconfig import _config_int, _user_config


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = (), *,
         checks: Sequence[Callable[[Scenario], None]] = ()) -> Scenario:
    """Load, override and validate a scenario file.

    What needs more than the file (its ``[road]`` against the SUMO network) is checked by
    the layer that owns it: :func:`sumo_formation.sumo.checks.load` passes its checks
    here, ``checks``, each called with the scenario and raising ScenarioError.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    overrides : list of str
        ``key=value`` strings (dotted keys, TOML values; array entries by index, e.g.
        ``vehicles.0.mass_kg=2000``), applied before validation.

    Raises
    ------
    ScenarioError
        Naming the file, the key and the problem.
    """
    path = Path(path)
    file = str(path)
    raw = _read_toml(path, ())
    keys = set()
    for item in overrides:
        keys.add(apply_override(raw, item, file))
    _resolve_set_paths(raw, keys)
    if "sumo.config" in keys and _names(raw, "sumo", "config"):
        if not keys & {"road.network", "road"}:
            _forget_network(raw)  # the file's: a config set by --set brings its network
        if not keys & {"traffic.enabled", "traffic"}:
            _forget_traffic(raw)
    try:
        sc = from_dict(raw, file)
        for check in checks:
            check(sc)
        return sc
    except ScenarioError as exc:
        # the key set, or the section or array entry it lies in (``--set controler.x=1``)
        if exc.key in keys or (exc.problem.startswith("unknown ") and
                               any(k.startswith(f"{exc.key}.") for k in keys)):
            raise ScenarioError(exc.file, exc.key, f"{exc.problem} (from --set)") from None
        raise


def _resolve_set_paths(raw: dict, keys: set[str]) -> None:
    """The file names ``--set`` gave (PATH_KEYS), relative ones against the working
    folder, as a shell resolves them (those of a file: against that file, when read)."""
    for section, key in PATH_KEYS:
        dotted = f"{section}.{key}"
        if not any(k in (section, dotted) or k.startswith(f"{dotted}.") for k in keys):
            continue
        table = table_at(raw, section)
        if table is not None and key in table:
            one = {key: table[key]}
            for part in reversed(section.split(".")):
                one = {part: one}
            _resolve_paths(one, Path.cwd(), "--set")
            table[key] = table_at(one, section)[key]


def from_dict(raw: dict, file: str = "<dict>") -> Scenario:
    """Validate raw scenario data (as parsed from TOML) into a :class:`Scenario`."""
    top = _Reader(file, "", raw)
    name = top.text("name", Path(file).stem)
    description = top.text("description", "")

    sim = _Reader(file, "simulation", top.raw("simulation", {}))
    dt = sim.number("dt_s", 1e-3, check=_positive)
    duration = sim.number("duration_s", check=_positive)
    rec = sim.number("record_interval_s", 0.01, check=_positive)
    seed = sim.integer("seed", 0, minimum=0, maximum=MAX_SEED)
    on_nonfinite = sim.text("on_nonfinite", "stop", choices=("stop", "continue"))
    on_barrier = sim.text("on_barrier", "record", choices=("record", "stop"))
    stream = sim.raw("stream", "auto")
    if not (isinstance(stream, bool) or stream == "auto"):
        raise sim.fail("stream", f'must be true, false or "auto", got {_show(stream)}')
    sim.done()
    _count(sim, "duration_s", duration, dt, "simulation.dt_s", "control steps")
    _count(sim, "record_interval_s", rec, dt, "simulation.dt_s", "control steps")
    if not _multiple(duration, dt):
        raise sim.fail("duration_s", f"must be a multiple of simulation.dt_s = {dt}, got {duration}")
    if not _multiple(rec, dt) or rec < dt:
        raise sim.fail("record_interval_s", f"must be a multiple of simulation.dt_s = {dt}, got {rec}")

    many = isinstance(raw.get("formations"), dict)  # formations in the demand
    vehicles = _vehicles(file, top.table_list("vehicles"), placed=not many)
    if many:  # every formation's leader cruises and its offsets follow its layout
        for sec in ("leader", "formation", "fleet"):
            if sec in raw:
                top.used.add(sec)
                raise top.fail(sec, "does not apply with [formations] (each formation's "
                               "leader cruises, its layout is formations.layout)")
        leader = (LeaderSegment(0.0, (0.0,), (0.0,)),)
        formation = (FormationStep(0.0, tuple((0.0, 0.0) for _ in vehicles), 0.0),)
    else:
        leader = _leader(file, top.raw("leader"))
        formation = _formation(file, top.table_list("formation"), len(vehicles), duration)
    controller = _controller(file, top.raw("controller", {}))
    trigger = _trigger(file, top.raw("trigger", {}), controller.preset)
    plant = _plant(file, top.raw("plant", {}), dt)
    metrics = _metrics(file, top.raw("metrics", {}), duration)
    fleet = _fleet(file, top.raw("fleet", {}))
    _check_sizes(file, vehicles, fleet, controller)
    sumo_sections = ("road", "sumo", "traffic", "detectors", "insertion", "supervisor",
                     "formations")
    road = sumo = traffic = detectors = insertion = supervisor = formations = None
    if "road" in raw:
        sumo_table = top.raw("sumo", {})
        user = _user_config(file, sumo_table)
        road = _road(file, top.raw("road"), user)
        sumo = _sumo(file, sumo_table, dt, user, duration)
        traffic = _traffic(file, top.raw("traffic", {}), user is not None)
        sim_table = raw.get("simulation")
        if user is not None and "seed" in user[1] and not (
                isinstance(sim_table, dict) and "seed" in sim_table):
            seed = _config_int(file, user, "seed")
            if not 0 <= seed <= MAX_SEED:
                raise ScenarioError(file, "sumo.config", f"{user[0]}: seed = {seed}: SUMO "
                                    f"takes seeds 0..{MAX_SEED}")
        detectors = _detectors(file, top.raw("detectors", {}))
        insertion = _insertion(file, top.raw("insertion", {}))
        supervisor = _supervisor(file, top.raw("supervisor", {}))
        if "formations" in raw:
            formations = _formations(file, top.raw("formations"), traffic, len(vehicles),
                                     duration)
    else:
        for sec in sumo_sections[1:]:
            if sec in raw:
                top.used.add(sec)
                raise top.fail(sec, "needs a [road] section (a SUMO network to run on)")
    channel = None
    if "channel" in raw:
        channel = _channel(file, top.raw("channel"), seed, dt)
    top.done()
    sc = Scenario(name, description, file, dt, duration, rec, seed, vehicles, leader,
                  formation, controller, trigger, plant, metrics, fleet, road, sumo,
                  traffic, detectors, insertion, supervisor, on_nonfinite, on_barrier, stream,
                  formations, channel)
    _check_ids(sc)
    _check_memory(sc)
    if formations is None:
        check_footprints(sc)
    return sc
