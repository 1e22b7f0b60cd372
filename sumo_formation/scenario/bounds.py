"""The bounds of a scenario (README, "Bounds of a scenario"): what no scenario sensibly
needs, checked at load time, before anything is allocated or written."""

from __future__ import annotations

import re

#: Largest scenario file (and file named by ``extends``) [bytes]: the bundled ones are
#: under 10 KiB; a thousand vehicles written out are about 150 KiB.
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of arrays and tables in a scenario (the bundled ones: 4).
MAX_NESTING = 16
#: Most vehicles after fleet expansion (len(vehicles) x fleet.copies).
MAX_VEHICLES = 100_000
#: Most RBF nodes per axis (controller.rbf_nodes; the paper: 11).
MAX_RBF_NODES = 10_000
#: Most steps of any kind: control steps (duration_s / dt_s), SUMO steps ((warmup_s +
#: duration_s) / step_length_s), the delay line's (tau_s / dt_s), the recording interval
#: (record_interval_s / dt_s): 1e9 control steps are 11.6 days at 1 ms.
MAX_STEPS = 10**9
#: Largest time given to SUMO (its step, warm-up, end, teleport time, detector period)
#: [s]: SUMO counts time in integer milliseconds.
MAX_SUMO_TIME_S = 1e9
#: Most detector stations (detectors.stations_m; each an E1 loop on every lane).
MAX_STATIONS = 1000
#: Smallest detector period: SUMO's time resolution [s].
MIN_SUMO_PERIOD_S = 0.001
#: Largest background demand per lane [veh/h]: above what any lane carries (about 2 400
#: veh/h), so that SUMO's flows stay valid (its refusal of a repetition rate names no key).
MAX_LANE_DEMAND_VPH = 10_000.0
#: A vehicle id: what SUMO and its XML outputs (written unescaped), the CSVs and the
#: fleet copies' ids (``<id>.<k>``) carry safely.
ID_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
ID_RULE = ("1 to 64 ASCII letters, digits, '_', '.' or '-', not starting with '.' or '-' "
           "(SUMO writes ids unescaped into its XML outputs)")
#: Largest random seed (simulation.seed, a study's seeds): SUMO's --seed is a C int.
MAX_SEED = 2**31 - 1
#: Most formations due in one run ([formations]: rate_vph x duration, at_s): each one a
#: schedule entry drawn before the run and a row of formations.csv.
MAX_FORMATIONS_DUE = 100_000
#: Two footprints overlap when the gap between them is below this [m] (rounding).
OVERLAP_TOLERANCE_M = 1e-6
