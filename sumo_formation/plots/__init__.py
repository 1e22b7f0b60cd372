"""Figures of one run, after the paper's Section V, read back from its output folder.

    sumo-formation plot RUN_DIR [--out DIR] [--comparison DIR] [--animate [--format F]]

:func:`plot_run` reads ``vehicles.csv``, ``triggers.csv``, ``events.csv`` and
``summary.json`` and writes into ``RUN_DIR/figures/`` (or ``--out``):

=====================  ==================================================================
``tracking.png``       x, y against the reference and the errors (the paper's Fig. 4)
``velocities.png``     vx, vy and the leader's velocity (Fig. 5)
``inputs.png``         law w before the trigger, applied input a, +-q* (Fig. 6)
``trigger_table.md``   trigger counts and savings as the paper's Table II (also ``.csv``)
``trigger_intervals.png``  inter-event intervals per vehicle and axis (Fig. 7)
``distances.png``      pairwise centre distance and footprint gap (Fig. 8)
``snapshots.png``      the formation from above at six times (cf. Fig. 3)
``formation.mp4``      top-down animation, 1280 px, only with ``animation`` (cf. Fig. 3)
``formation.gif``      the same as a GIF (``animation`` "both" or "gif")
=====================  ==================================================================

A SUMO run (its folder has ``flow.csv``) adds, from ``flow.csv``, ``spacing.csv``,
``conflicts.csv``, ``collisions.csv``, ``supervisor.csv``, ``leader.csv`` and
``sumo/fcd.xml`` (parsed once, :func:`fcd_road`):

=====================  ==================================================================
``flow.png``           flow and speed at the detector stations over time
``spacetime.png``      space-time diagram of the traffic with the formation over it
``ttc.png``            distribution of the time to collision (SSM and footprint)
``supervisor.png``     nominal and governed leader, the supervisor's interventions
=====================  ==================================================================

and its snapshots and animation draw SUMO's traffic in grey, every vehicle with its
position at the front bumper (SUMO's reference point).

Figure numbers are those of the paper's LaTeX source, counted in caption order.

Every file is read and checked before anything is written: a damaged run folder raises
:class:`RunFolderError` (one line naming the file and what is wrong; the CLI's exit code
2), and a run that ended early is plotted from its complete rows, what was dropped said in
:attr:`RunData.notes` (see :mod:`.readers`).

Reading the plotted data back
-----------------------------
Every figure function takes DataFrames as read from the CSV files and returns a
:class:`matplotlib.figure.Figure` (object-oriented API with the Agg canvas: no display, no
``pyplot`` state, never ``show()``). Each plotted series is one ``Line2D`` holding the
exact arrays it was given, ``fig.axes[i].lines[j].get_xdata() / get_ydata()``, with the
label ``"<who> <quantity>"``:

- ``"AV1 x_m"``, ``"AV1 ref_x_m"``, ``"AV1 a_y_mps2"``...: the ``vehicles.csv`` column of
  that name against ``time_s``, for that vehicle;
- ``"AV1 interval_x_s"``: intervals between consecutive ``events.csv`` triggers of AV1 on
  axis x, against the time of the later trigger;
- ``"AV1-AV2 centre_distance_m"``, ``"AV1-AV2 footprint_gap_m"``: against ``time_s``;
- ``"leader vx_mps"``, ``"leader vy_mps"``: the leader's velocity from
  ``summary.json`` ``scenario.leader``;
- guides: ``"+q*"``, ``"-q*"`` (at +-``scenario.plant.saturation_mps2``),
  ``"safe_distance_m"``, ``"ssm_ttc_s"``;
- SUMO runs: ``"station 1 flow_vph"`` (:func:`station_aggregates` against the interval
  middle), ``"AV1 x_m"`` in the space-time diagram (from ``fcd.xml``, equal to
  ``vehicles.csv`` within 0.1 mm), ``"footprint vs background ttc_s"`` (an ECDF,
  :func:`ttc_samples`), ``"leader lag_m"``.

:func:`plotted_lines` lists them. Legends are drawn from proxy artists, so ``ax.lines``
holds only the data and the guides.

Only the first :data:`MAX_VEHICLES` vehicles are drawn by default (a fleet of copies can
hold hundreds); pass ``vehicles=`` to choose.

Modules
-------
``readers``
    the run folder read back: :class:`RunData`, :class:`SumoData`, :func:`fcd_road`,
    :func:`road_frame`, :func:`road_lines` (the run's lanes, top-down; no matplotlib);
``style``
    what the figures share: the Agg canvas, colours, legends, :func:`plotted_lines`;
``run``
    the figures of a controller run (:data:`FIGURES`, :func:`figures`);
``table``
    the trigger table (:func:`trigger_table`);
``topdown``
    the top-down road view and :func:`snapshots_figure`;
``animation``
    ``formation.mp4`` and ``formation.gif`` (:func:`animate`);
``sumo``
    the figures from SUMO's measurements (:data:`SUMO_FIGURES`, :func:`sumo_figures`);
``write``
    :func:`save_figure` and :func:`plot_run`.

They import one way (``readers`` and ``style`` first, ``write`` last), never
:mod:`sumo_formation.cli` or :mod:`sumo_formation.study`, and matplotlib only inside the
functions that draw.
"""

from __future__ import annotations

from .animation import FORMATS, animate, animation_paths, frame_times
from .readers import (MAX_VEHICLES, NotARunFolder, RoadLines, RunData, RunFolderError,
                      SumoData, fcd_road, is_sumo_run, paper_road, read_run, road_frame,
                      road_lines, select_vehicles, vtype_sizes)
from .run import (FIGURES, distances_figure, figures, inputs_figure, leader_velocity,
                  tracking_figure, trigger_intervals, trigger_intervals_figure,
                  velocities_figure)
from .style import AXIS_NAMES, DPI, LANE_CENTRES_M, LANE_LINES_M, plotted_lines
from .sumo import (SUMO_FIGURES, collision_points, ecdf, flow_figure, spacetime_figure,
                   station_aggregates, sumo_figures, supervisor_figure, ttc_figure,
                   ttc_samples)
from .table import TABLE_COLUMNS, trigger_table, trigger_table_markdown, write_trigger_table
from .topdown import snapshots_figure
from .write import plot_run, save_figure

__all__ = [
    "AXIS_NAMES", "DPI", "FIGURES", "LANE_CENTRES_M", "LANE_LINES_M", "MAX_VEHICLES",
    "NotARunFolder", "RoadLines", "RunData", "RunFolderError", "SUMO_FIGURES", "SumoData",
    "FORMATS", "TABLE_COLUMNS", "animate", "animation_paths",
    "collision_points", "distances_figure", "ecdf", "fcd_road", "figures",
    "flow_figure", "frame_times", "inputs_figure", "is_sumo_run", "leader_velocity",
    "paper_road", "plot_run", "plotted_lines", "read_run", "road_frame", "road_lines",
    "save_figure", "select_vehicles", "snapshots_figure", "spacetime_figure",
    "station_aggregates", "sumo_figures", "supervisor_figure", "tracking_figure",
    "trigger_intervals", "trigger_intervals_figure", "trigger_table",
    "trigger_table_markdown", "ttc_figure", "ttc_samples", "velocities_figure",
    "vtype_sizes", "write_trigger_table",
]
