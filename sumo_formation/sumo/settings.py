"""The SUMO command line of one run: :class:`SumoOptions` (every setting but the input
files, checked when built) and the names of the raw outputs it writes into the run's
folder (:data:`OUTPUT_FILES`). A run's further SUMO arguments (``extra_args``) are held to
the policy of :mod:`sumo_formation.sumo.options`; :class:`~.session.SumoSession` starts
SUMO with these arguments."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from . import options as _policy

#: Values accepted by SUMO's ``--collision.action``.
COLLISION_ACTIONS = ("none", "warn", "teleport", "remove")
#: SSM measures whose conflict threshold :class:`SumoOptions` carries.
SSM_MEASURES = ("TTC", "DRAC", "PET", "MDRAC")
#: File names of the raw outputs written into ``out_dir``.
OUTPUT_FILES = {
    "fcd": "fcd.xml",
    "tripinfo": "tripinfo.xml",
    "collisions": "collisions.xml",
    "ssm": "ssm.xml",
    "log": "sumo.log",
    "start_log": "sumo_start.log",
}


def _fmt(value: float) -> str:
    """Number as SUMO option text (no trailing ``.0`` noise, full precision)."""
    return repr(float(value)) if not float(value).is_integer() else str(int(value))


@dataclass(frozen=True)
class SumoOptions:
    """SUMO command-line settings of one run (everything but the input files).

    Parameters
    ----------
    step_length_s : float
        Simulation step [s] (``--step-length``).
    seed : int
        Seed of SUMO's random number generators (``--seed``): draws of vehicle types from
        a distribution, speed factors, random depart lanes, Poisson arrivals.
    begin_s : float
        Simulation begin time [s] (``--begin``).
    end_s : float or None
        Simulation end time [s] (``--end``); ``None``: open end, the caller steps.
    lateral_resolution_m : float or None
        Sublane resolution [m] (``--lateral-resolution``); ``None`` (default) disables the
        sublane model: SUMO's own vehicles drive at lane centres and change lanes in one
        step, formation vehicles still get their exact lateral position. With the sublane
        model (e.g. 0.8) SUMO's default lane-change model becomes SL2015, background
        vehicles see a formation vehicle that straddles a lane boundary on both lanes, but
        on 5 m lanes they also squeeze past 1.8 m wide vehicles inside the lanes
        (SL2015 "lane splitting" through the 3.2 m left free, observed with SUMO 1.28).
        Without it, a formation vehicle straddling a boundary is on one lane only; on
        5 m lanes that is physically consistent, since it reaches at most 0.9 m into the
        neighbour lane and a centred car (truck) keeps 1.6 m (1.2 m) from the boundary.
    collision_action : str
        ``--collision.action``: ``"warn"`` (log and keep going), ``"teleport"``,
        ``"remove"`` or ``"none"`` (not even detected).
    collision_check_junctions : bool
        ``--collision.check-junctions``.
    collision_mingap_factor : float
        ``--collision.mingap-factor``: fraction of ``minGap`` that must be kept to count
        as no collision. 0 (default here): only a physical overlap counts; SUMO's own
        default (-1: the car-following model's value, normally 1) counts every gap
        below ``minGap`` (2.5 m for cars) as a collision.
    time_to_teleport_s : float
        ``--time-to-teleport`` [s]; non-positive disables teleporting of jammed vehicles.
    ssm_measures : tuple of str
        Measures of the SSM device (``--device.ssm.measures``), from ``TTC``, ``DRAC``,
        ``PET``, ``MDRAC``.
    ssm_ttc_s, ssm_drac_mps2, ssm_pet_s, ssm_mdrac_mps2 : float
        Conflict thresholds [s], [m/s^2], [s], [m/s^2] (``--device.ssm.thresholds``): an
        encounter is written as a conflict when TTC < ``ssm_ttc_s``, DRAC >
        ``ssm_drac_mps2``, PET < ``ssm_pet_s`` or MDRAC > ``ssm_mdrac_mps2``.
    ssm_range_m : float
        Detection range of the SSM device [m] (``--device.ssm.range``).
    ssm_extratime_s : float
        Time an encounter is still tracked after it stopped being a potential conflict
        [s] (``--device.ssm.extratime``).
    ssm_probability : float
        Share of *all* vehicles equipped with an SSM device (``--device.ssm.probability``).
        The formation vehicles are equipped through their vType parameter
        ``has.ssm.device`` (see :func:`sumo_formation.sumo.traffic.formation_vtype`),
        which records their conflicts with any background vehicle; 0 (default) keeps the
        background unequipped.
    output_precision : int
        Digits after the decimal point in all outputs (``--precision``); 4 gives 0.1 mm
        positions in fcd.xml (SUMO's default, 2, gives 1 cm).
    fcd_output : bool
        Write ``fcd.xml`` (``--fcd-output``).
    fcd_all_vehicles : bool
        ``True``: FCD of every vehicle. ``False``: only vehicles whose vType carries
        ``has.fcd.device`` (the formation type does), via ``--device.fcd.probability 0``.
    fcd_period_s : float or None
        FCD sampling period [s] (``--device.fcd.period``); ``None``: every step.
    fcd_acceleration : bool
        Add the ``acceleration`` attribute to fcd.xml (``--fcd-output.acceleration``).
    tripinfo_output : bool
        Write ``tripinfo.xml`` (``--tripinfo-output``), including vehicles still running
        at the end (``--tripinfo-output.write-unfinished``).
    tripinfo_write_undeparted : bool
        Also the vehicles still waiting to enter at the end
        (``--tripinfo-output.write-undeparted``; the studies set it).
    emissions : bool
        Equip every vehicle with SUMO's emission device (``--device.emissions.probability
        1``): tripinfo.xml gains each vehicle's ``<emissions>`` (CO2, NOx, fuel, ... of
        its vType's emission class, HBEFA by default).
    no_warnings : bool
        Suppress SUMO warnings (``--no-warnings``).
    extra_args : tuple of str
        Further SUMO arguments, appended last, under the policy of
        :mod:`sumo_formation.sumo.options` (docs/sumo-options.md): no port, no other
        configuration, nothing the fields above set, outputs inside ``out_dir`` (a
        relative output file is written there); ``ValueError`` naming the argument
        otherwise.
    deferred : tuple of str
        Long option names (without ``--``) left out of :meth:`to_args`: with a user's
        ``.sumocfg`` (``SumoSession(config_file=...)``) these keep the config's value.
    """

    step_length_s: float = 0.1
    seed: int = 42
    begin_s: float = 0.0
    end_s: float | None = None
    lateral_resolution_m: float | None = None
    collision_action: str = "warn"
    collision_check_junctions: bool = True
    collision_mingap_factor: float = 0.0
    time_to_teleport_s: float = -1.0
    ssm_measures: tuple[str, ...] = ("TTC", "DRAC", "PET")
    ssm_ttc_s: float = 3.0
    ssm_drac_mps2: float = 3.0
    ssm_pet_s: float = 2.0
    ssm_mdrac_mps2: float = 3.4
    ssm_range_m: float = 50.0
    ssm_extratime_s: float = 5.0
    ssm_probability: float = 0.0
    output_precision: int = 4
    fcd_output: bool = True
    fcd_all_vehicles: bool = True
    fcd_period_s: float | None = None
    fcd_acceleration: bool = True
    tripinfo_output: bool = True
    tripinfo_write_undeparted: bool = False
    emissions: bool = False
    no_warnings: bool = False
    extra_args: tuple[str, ...] = field(default_factory=tuple)
    deferred: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        problems = []
        if not (self.step_length_s > 0 and math.isfinite(self.step_length_s)):
            problems.append(f"step_length_s must be > 0, got {self.step_length_s}")
        elif abs(self.step_length_s * 1000 - round(self.step_length_s * 1000)) > 1e-6:
            problems.append(f"step_length_s must be a whole number of milliseconds, "
                            f"got {self.step_length_s}")
        if self.end_s is not None and self.end_s <= self.begin_s:
            problems.append(f"end_s must be > begin_s, got {self.end_s} <= {self.begin_s}")
        if self.lateral_resolution_m is not None and not self.lateral_resolution_m > 0:
            problems.append(f"lateral_resolution_m must be > 0 or None, "
                            f"got {self.lateral_resolution_m}")
        if self.collision_action not in COLLISION_ACTIONS:
            problems.append(f"collision_action must be one of {COLLISION_ACTIONS}, "
                            f"got {self.collision_action!r}")
        bad = [m for m in self.ssm_measures if m not in SSM_MEASURES]
        if bad or not self.ssm_measures:
            problems.append(f"ssm_measures must be a non-empty subset of {SSM_MEASURES}, "
                            f"got {self.ssm_measures!r}")
        if not 0.0 <= self.ssm_probability <= 1.0:
            problems.append(f"ssm_probability must be in [0, 1], got {self.ssm_probability}")
        if not self.ssm_range_m > 0:
            problems.append(f"ssm_range_m must be > 0, got {self.ssm_range_m}")
        if not 0 <= int(self.output_precision) <= 10:
            problems.append(f"output_precision must be in 0..10, got {self.output_precision}")
        if self.fcd_period_s is not None and not self.fcd_period_s > 0:
            problems.append(f"fcd_period_s must be > 0 or None, got {self.fcd_period_s}")
        if isinstance(self.extra_args, str):
            problems.append("extra_args must be a sequence of strings, not one string")
        elif self.extra_args and not problems:
            try:  # the policy (sumo/options.py); relative input files: the working folder
                _policy.check(self.extra_args)
                own = {t[2:] for t in self._own_args(".") if t.startswith("--")}
                both = sorted(_policy.names(self.extra_args) & own)
                if both:
                    problems.append(f"extra_args: --{both[0]} is set by the fields above")
            except _policy.OptionError as exc:
                problems.append(f"extra_args: {exc}")
        if problems:
            raise ValueError("SumoOptions: " + "; ".join(problems))
        object.__setattr__(self, "extra_args", tuple(str(a) for a in self.extra_args))
        object.__setattr__(self, "ssm_measures", tuple(self.ssm_measures))
        object.__setattr__(self, "deferred", tuple(self.deferred))

    def ssm_thresholds(self) -> tuple[float, ...]:
        """Thresholds matching :attr:`ssm_measures`, in the same order."""
        table = {"TTC": self.ssm_ttc_s, "DRAC": self.ssm_drac_mps2,
                 "PET": self.ssm_pet_s, "MDRAC": self.ssm_mdrac_mps2}
        return tuple(table[m] for m in self.ssm_measures)

    def to_args(self, out_dir: str | os.PathLike) -> list[str]:
        """SUMO arguments of these options, outputs written into ``out_dir``.

        Parameters
        ----------
        out_dir : path-like
            Directory of the raw outputs (file names: :data:`OUTPUT_FILES`; the relative
            output files of ``extra_args`` go there too).

        Returns
        -------
        list of str
            Arguments without the binary and without the input files.
        """
        return (self._own_args(out_dir)
                + _policy.command_line(self.extra_args, Path(out_dir).resolve()))

    def extra_outputs(self, out_dir: str | os.PathLike) -> list[Path]:
        """The output files ``extra_args`` names, inside ``out_dir``."""
        if not self.extra_args:
            return []
        return _policy.output_files(self.extra_args, Path(out_dir).resolve())

    def _own_args(self, out_dir: str | os.PathLike) -> list[str]:
        """The arguments of the fields (``--name value`` pairs), without ``deferred``."""
        out = Path(out_dir).resolve()
        a = ["--step-length", _fmt(self.step_length_s), "--seed", str(int(self.seed)),
             "--begin", _fmt(self.begin_s)]
        if self.end_s is not None:
            a += ["--end", _fmt(self.end_s)]
        if self.lateral_resolution_m is not None:
            a += ["--lateral-resolution", _fmt(self.lateral_resolution_m)]
        a += ["--collision.action", self.collision_action,
              "--collision.check-junctions", str(bool(self.collision_check_junctions)).lower(),
              "--collision.mingap-factor", _fmt(self.collision_mingap_factor),
              "--collision-output", str(out / OUTPUT_FILES["collisions"]),
              "--time-to-teleport", _fmt(self.time_to_teleport_s),
              "--device.ssm.measures", " ".join(self.ssm_measures),
              "--device.ssm.thresholds", " ".join(_fmt(t) for t in self.ssm_thresholds()),
              "--device.ssm.range", _fmt(self.ssm_range_m),
              "--device.ssm.extratime", _fmt(self.ssm_extratime_s),
              "--device.ssm.probability", _fmt(self.ssm_probability),
              "--device.ssm.file", str(out / OUTPUT_FILES["ssm"]),
              "--precision", str(int(self.output_precision))]
        if self.fcd_output:
            a += ["--fcd-output", str(out / OUTPUT_FILES["fcd"])]
            if not self.fcd_all_vehicles:
                a += ["--device.fcd.probability", "0"]
            if self.fcd_period_s is not None:
                a += ["--device.fcd.period", _fmt(self.fcd_period_s)]
            if self.fcd_acceleration:
                a += ["--fcd-output.acceleration", "true"]
        if self.tripinfo_output:
            a += ["--tripinfo-output", str(out / OUTPUT_FILES["tripinfo"]),
                  "--tripinfo-output.write-unfinished", "true"]
            if self.tripinfo_write_undeparted:
                a += ["--tripinfo-output.write-undeparted", "true"]
        if self.emissions:  # every vehicle's emissions in tripinfo (HBEFA classes)
            a += ["--device.emissions.probability", "1"]
        a += ["--error-log", str(out / OUTPUT_FILES["log"]), "--no-step-log", "true",
              "--duration-log.disable", "true"]
        if self.no_warnings:
            a += ["--no-warnings", "true"]
        # the options a user's config keeps (SUMO rejects an option given twice)
        left = {"--" + name for name in self.deferred}
        pairs = [(a[i], a[i + 1]) for i in range(0, len(a), 2)]
        return [t for k, v in pairs if k not in left for t in (k, v)]
