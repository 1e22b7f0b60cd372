"""Scenarios: frozen dataclasses loaded from TOML and validated once, at load time.

A scenario file has these sections (units in the key names or in the comments)::

    name, description         free text
    [simulation]              dt_s, duration_s, record_interval_s, seed, stream
    [[vehicles]]              id, mass_kg, position_m = [x, y], velocity_mps = [vx, vy]
    [[leader.segments]]       t_start_s, x_m, y_m: polynomial coefficients in absolute
                              time t, ascending powers (x = c0 + c1 t + c2 t^2 ...)
    [[formation]]             t_s, offsets_m = [[dx, dy] per vehicle]: offsets from the
                              leader, in force from t_s on; transition_s: reached from
                              the previous phase's along a quintic path over that time
    [controller]              preset ('consistent' | 'literal' | 'comfort') and any
                              constant of it
    [trigger]                 rule ('dynamic' | 'static' | 'continuous') and its constants
    [plant]                   tau_s, saturation_mps2, drag constants, [[plant.disturbance]]
    [metrics]                 error_times_s, settle_band_m, footprint_m
    [fleet]                   copies, shift_m: the formation repeated on other offsets

and, to run in SUMO, [road], [sumo], [traffic], [detectors], [insertion], [supervisor]
and [formations]. Every key not given takes its default (controller and trigger
constants: the preset's, PRESET_DEFAULTS and PRESET_TRIGGER_DEFAULTS). Unknown keys,
wrong types, non-finite numbers and out-of-range values raise
:class:`~sumo_formation.errors.ScenarioError` naming the file and the key. Scenario files
are data: nothing in them is executed.

Bounds (bounds.py, README "Bounds of a scenario") are checked before anything is
allocated: the file (a regular file of at most 1 MiB, nesting at most 16 deep), the
counts (vehicles after fleet expansion, RBF nodes, steps of every kind, SUMO's times and
demand), the memory the run's arrays need (:func:`memory_needs`) against the machine's
(:func:`machine_memory`), vehicle ids (unique after fleet expansion) and footprints that
overlap at the start or in a formation phase.

The modules, in the order a load uses them:

    files.py          the file's text and TOML, ``extends``, file names resolved
    overrides.py      ``--set key=value``
    reader.py         one table read, its keys accounted for; the shared value checks
    core_sections.py  the readers of the sections every scenario has
    sumo_sections.py  the readers of the SUMO sections; userconfig.py: ``sumo.config``
    config.py         the sections' dataclasses and the vocabularies of their keys
    presets.py        the controller presets' constants
    model.py          :class:`Scenario`, the whole
    checks.py         sizes, ids and footprints of the whole scenario
    memory.py         the memory a run needs against the machine's
    bounds.py         the bounds
    loading.py        :func:`load` and :func:`from_dict`, which run all of the above
"""

from __future__ import annotations

from ..sumo.sumocfg import read_sumocfg, sumocfg_files
from .bounds import MAX_FILE_BYTES, MAX_LANE_DEMAND_VPH, MAX_NESTING, OVERLAP_TOLERANCE_M
from .checks import check_footprints
from .config import FormationStep, LeaderSegment, SupervisorConfig, Vehicle
from .files import read_text
from .loading import from_dict, load
from .memory import machine_memory, memory_needs
from .model import STREAM_AUTO_SAMPLES, Scenario
from .overrides import parse_override
from .presets import PRESET_DEFAULTS, PRESET_TRIGGER_DEFAULTS, PRESETS
from .userconfig import DEFERRABLE

__all__ = ["DEFERRABLE", "FormationStep", "LeaderSegment", "MAX_FILE_BYTES",
           "MAX_LANE_DEMAND_VPH", "MAX_NESTING", "OVERLAP_TOLERANCE_M", "PRESETS",
           "PRESET_DEFAULTS", "PRESET_TRIGGER_DEFAULTS", "STREAM_AUTO_SAMPLES", "Scenario",
           "SupervisorConfig", "Vehicle", "check_footprints", "from_dict", "load",
           "machine_memory", "memory_needs", "parse_override", "read_sumocfg", "read_text",
           "sumocfg_files"]
