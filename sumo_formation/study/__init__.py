"""Traffic-impact studies: paired sweeps over scenario keys and variants, their effect
tables and plots, run on local processes or a Dask cluster (``sumo-formation sweep``;
docs/studies.md).

One module per concern, each importing only those before it:

* :mod:`.metrics`: what a case is measured by (:func:`measure`, :data:`UNITS`, ...);
* :mod:`.variants`: what each variant kind runs in SUMO (:func:`run_variant`);
* :mod:`.spec`: the study file, its validation and its cases (:func:`load_study`);
* :mod:`.layout`: the output folder's files (markers, ``study.json``);
* :mod:`.report`: ``cases.csv``, ``effects.csv``, the figures and the Markdown tables;
* :mod:`.runner`: running the cases (local processes or Dask), resuming (:func:`sweep`).

No module of this package imports :mod:`sumo_formation.cli`; progress is reported
through :func:`sweep`'s callback.
"""

from .layout import (CASES_DIR, ERROR_FILE, LOG, MARKER, SPEC, case_spec, is_sweep_folder,
                     jsonable, read_marker)
from .metrics import (DEFAULT_TTC_THRESHOLDS_S, UNITS, MetricsConfig, fcd_window, measure,
                      merged_conflicts)
from .report import (INFO_COLUMNS, REPORT_BEGIN, REPORT_END, Tables, case_table,
                     effect_table, plot_study, replace_block, report_markdown,
                     write_tables)
from .runner import (CHILD_ENV, SweepResult, child_env, load_swept, plot_swept, run_case,
                     run_case_process, sweep)
from .spec import (Case, Selection, Study, Variant, case_id, cell_value, fmt_value, load_study,
                   parse_selection, toml_value)
from .variants import (KINDS, NATIVE_TYPE, STUDY_SUMO_ARGS, NativeConfig, VariantRun,
                       run_variant, with_study_options)

__all__ = ["CASES_DIR", "CHILD_ENV", "Case", "DEFAULT_TTC_THRESHOLDS_S", "ERROR_FILE",
           "INFO_COLUMNS", "KINDS", "LOG", "MARKER", "MetricsConfig", "NATIVE_TYPE",
           "NativeConfig", "REPORT_BEGIN", "REPORT_END", "SPEC", "STUDY_SUMO_ARGS",
           "Selection", "Study", "SweepResult", "Tables", "UNITS", "Variant", "VariantRun",
           "case_id", "case_spec", "case_table", "cell_value", "child_env", "effect_table",
           "fcd_window", "fmt_value", "is_sweep_folder", "jsonable", "load_study",
           "load_swept", "measure", "merged_conflicts", "parse_selection", "plot_study",
           "plot_swept", "read_marker", "replace_block", "report_markdown", "run_case",
           "run_case_process", "run_variant", "sweep", "toml_value", "with_study_options",
           "write_tables"]
