"""What a command shows its user on the terminal: the exit codes, one-line errors and
the progress bar."""

from __future__ import annotations

import os
import sys
import time

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def one_line(text: str) -> str:
    """``text`` with every character that is not printable (line breaks, control and
    format characters such as NUL, CR or a right-to-left override, which a scenario's
    keys and values may hold) written as its Python escape: what is printed stays one
    line and reads as it is stored."""
    return "".join(c if c.isprintable() or c == " "
                   else c.encode("unicode_escape").decode("ascii") for c in text)


def error(message: str) -> None:
    """``sumo-formation: error: <message>`` on stderr (one line, no traceback)."""
    print(f"sumo-formation: error: {one_line(message)}", file=sys.stderr)


#: What one step of each part of a run costs, relative to a SUMO warm-up step (background
#: traffic only). Measured once on the default run (scenarios/paper.toml: a co-simulated
#: formation step, 100 controller steps of 1 ms inside one 0.1 s SUMO step, cost 9.2
#: warm-up steps) and on scenarios/motorway.toml (formations in the demand: 4.0); the bar
#: weights its steps by these, so that its share and its ETA follow the time and not the
#: step count (unweighted, the warm-up's 70 % of the steps took 2 s of a 12 s run).
#: tqdm's moving rate corrects the ETA once a part runs slower or faster than this.
STEP_COST = {"warm-up": 1.0, "formation": 9.0, "traffic": 4.0, "standalone": 1.0}


def run_phases(n_warm: int, n_run: int, kind: str) -> tuple[tuple[str, int, float], ...]:
    """The parts of a run for :class:`Progress`: ``(name, steps, cost per step)``, the
    warm-up's SUMO steps (none for a standalone run) then ``n_run`` steps of ``kind``
    (:data:`STEP_COST`)."""
    parts = (("warm-up", n_warm, STEP_COST["warm-up"]),) if n_warm else ()
    return parts + ((kind, n_run, STEP_COST[kind]),)


class Progress:
    """A one-line progress bar on stderr (tqdm): the label, the share done, the elapsed
    time and the ETA; silent unless ``enabled`` (the commands pass ``not --quiet and
    stderr is a terminal``). Never on stdout, which holds a command's headline and tables.

    Called with the fraction done (``bar(0.42)``). ``phases``: the parts of the work as
    ``(name, units, cost per unit)`` (:func:`run_phases`); the fraction a caller passes
    is then read as the share of all units (e.g. SUMO steps, warm-up first), and the bar
    shows the share of the cost: a unit of an expensive part moves it further. Without
    ``phases`` the fraction is shown as it is. ``file``: where to write (default: a
    stream of its own on the terminal's fd 2, since SUMO's console may redirect fd 2);
    tests pass a StringIO. ``smoothing``: tqdm's, the weight of the latest rate in the
    ETA's moving average (0: the mean rate since the start). ``mininterval``: at most
    one redraw in that many seconds."""

    #: the bar's resolution: its counter runs to this many cost units
    SCALE = 1000

    def __init__(self, label: str, enabled: bool, *,
                 phases: "tuple[tuple[str, int, float], ...] | None" = None,
                 file=None, smoothing: float = 0.3, mininterval: float = 0.2):
        self.enabled = enabled
        self._label = label
        self.start = time.perf_counter()
        self.phases = tuple(phases or ())
        units = [max(int(n), 0) for _, n, _ in self.phases]
        costs = [n * float(w) for n, (_, _, w) in zip(units, self.phases)]
        self._units, self._costs = units, costs
        self._total_units, self._total_cost = sum(units), sum(costs)
        self.bar = None
        self.stream = None
        self._counted = False
        if enabled:
            from tqdm import tqdm

            if file is None:
                self.stream = file = os.fdopen(os.dup(sys.stderr.fileno()), "w")
            self.bar = tqdm(total=self.SCALE, desc=label, file=file, leave=True,
                            smoothing=smoothing, dynamic_ncols=self.stream is not None,
                            mininterval=mininterval, miniters=1, bar_format="{desc} {percentage:3.0f}%|{bar}| "
                            "{elapsed} elapsed, ETA {remaining}")

    @property
    def label(self) -> str:
        return self._label

    @label.setter
    def label(self, text: str) -> None:
        self._label = text
        if self.bar is not None:
            self.bar.set_description_str(text, refresh=False)

    def weighted(self, frac: float) -> float:
        """The share of the cost done when ``frac`` of the units is (no ``phases``:
        ``frac`` itself), in [0, 1]."""
        frac = min(max(float(frac), 0.0), 1.0)
        if not self._total_units or self._total_cost <= 0:
            return frac
        done, cost = frac * self._total_units, 0.0
        for n, c in zip(self._units, self._costs):
            if n:
                cost += c * min(max(done, 0.0), n) / n
            done -= n
        return cost / self._total_cost

    def __call__(self, frac: float) -> None:
        if self.bar is None:
            return
        n = int(round(self.weighted(frac) * self.SCALE))
        if n != self.bar.n:
            self.bar.update(n - self.bar.n)

    def count(self, done: int, total: int) -> None:
        """``done`` of ``total`` items of about one cost each (a sweep's cases, an
        explore's candidates). What is done at the first call (a resumed sweep's
        finished cases) does not count into the rate."""
        if self.bar is None:
            return
        if not self._counted:
            self._counted = True
            self.bar.reset(total=max(total, 1))
            self.bar.initial = self.bar.n = self.bar.last_print_n = done
            self.bar.refresh()
            return
        self.bar.total = max(total, 1)
        if done != self.bar.n:
            self.bar.update(done - self.bar.n)

    def newline(self) -> None:
        """Make room for a message printed now on stderr (the bar is drawn again below
        it on its next update)."""
        if self.bar is not None:
            self.bar.clear()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
            if self.stream is not None:
                self.stream.close()
        self.enabled = False


def add_overrides_and_quiet(parser, set_help: str) -> None:
    """The ``--set KEY=VALUE`` (repeatable) and ``--quiet`` arguments every command that
    runs something takes."""
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help=set_help)
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def add_pool_arguments(parser, out_help: str, workers_help: str, scheduler_help: str,
                       set_help: str) -> None:
    """``--out``, ``--workers``, ``--scheduler``, ``--set``, ``--quiet`` and ``--no-plots``
    of a command that runs many scenarios (``sweep``, ``explore``)."""
    parser.add_argument("--out", required=True, metavar="DIR", help=out_help)
    parser.add_argument("--workers", type=int, default=None, metavar="N", help=workers_help)
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS", help=scheduler_help)
    add_overrides_and_quiet(parser, set_help)
    parser.add_argument("--no-plots", action="store_true", help="write the tables only")


def pool_settings(args) -> tuple | None:
    """``(out, workers)`` of a ``sweep`` / ``explore`` command line, or None after one
    error line (an --out that is a file, --workers below 1)."""
    from pathlib import Path

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        error(f"--out {out}: exists and is not a folder")
        return None
    if args.workers is not None and args.workers < 1:
        error(f"--workers must be >= 1, got {args.workers}")
        return None
    return out, args.workers or os.cpu_count() or 1


def where_ran(scheduler, workers: int) -> str:
    """Where a sweep or explore ran, for its headline."""
    return (f"Dask at {scheduler}" if scheduler
            else f"{workers} local process{'es' if workers != 1 else ''}")
