"""Design sweeps of the standalone controller: many candidates of controller, trigger and
plant constants, each run on the compiled kernel and measured, their Pareto front on
savings, error and jerk (``sumo-formation explore``; docs/design-space.md).

* :mod:`.spec`: the explore file, its validation and its sampling (grid, random, LHS);
* :mod:`.measure`: one candidate's run and its measures (a flat row);
* :mod:`.pareto`: the non-dominated set;
* :mod:`.report`: ``candidates.csv``, ``pareto.csv``, the figures, ``report.md``;
* :mod:`.runner`: batches on local processes or a Dask cluster, resuming (:func:`explore`).

A study-level package: it runs standalone simulations (no SUMO) and reuses the sweep's
process settings and folder lock (:mod:`sumo_formation.study.runner`). No module of it
imports :mod:`sumo_formation.cli`.
"""

from .measure import COLUMNS_DOC, OBJECTIVES, measure, run_batch, run_candidate
from .pareto import pareto_mask
from .runner import RESULTS_DIR, ExploreResult, explore, read_results
from .spec import (METHODS, Candidate, ExploreSpec, KeyRange, load_explore, sample, scaled)

__all__ = ["COLUMNS_DOC", "Candidate", "ExploreResult", "ExploreSpec", "KeyRange", "METHODS",
           "OBJECTIVES", "RESULTS_DIR", "explore", "load_explore", "measure", "pareto_mask",
           "read_results", "run_batch", "run_candidate", "sample", "scaled"]
