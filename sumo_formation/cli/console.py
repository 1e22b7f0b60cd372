"""What a command shows its user on the terminal: the exit codes, one-line errors and
the progress bar."""

from __future__ import annotations

import os
import re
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
#: traffic only): the ETA's guess for a part not yet begun (a begun part is timed,
#: :class:`Progress`). Measured once, in-process with the kernel compiled (the first run
#: of a new checkout compiles it: its formation steps then cost more): the default run
#: (scenarios/paper.toml) 1.05-1.12 ms a warm-up step, 3.7-4.1 ms a co-simulated formation
#: step (100 controller steps of 1 ms in each 0.1 s SUMO step), ratio 3.3-3.9;
#: scenarios/motorway.toml (formations in the demand) 1.27 and 5.23 ms, 4.1. Unweighted,
#: the default run's warm-up (70 % of the steps) passed in 2 s of 12.
STEP_COST = {"warm-up": 1.0, "formation": 3.6, "traffic": 4.1}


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

    Called with the fraction done (``bar(0.42)``), or :meth:`count` with items done.
    ``phases``: the parts of the work as ``(name, units, cost per unit)``
    (:func:`run_phases`); the fraction a caller passes is then read as the share of all
    units (e.g. SUMO steps, warm-up first). The ETA is the rest of the current part at
    the rate measured in it (once it has run ``settle_s``) plus the parts to come at
    their cost relative to it: so the prior costs only matter for parts not yet begun.
    The bar shows the time share, elapsed / (elapsed + ETA), never going back; before
    any rate is known, the share of the cost (:meth:`weighted`). Without ``phases`` the
    work is one part. ``remaining_s``: the ETA last shown [s].

    ``file``: where to write (default: a stream of its own on the terminal's fd 2, since
    SUMO's console may redirect fd 2); tests pass a StringIO. ``mininterval``: at most
    one redraw in that many seconds. ``clock``: seconds (tests pass a fake one)."""

    #: the bar's resolution: its counter runs to this many
    SCALE = 1000

    def __init__(self, label: str, enabled: bool, *,
                 phases: "tuple[tuple[str, int, float], ...] | None" = None,
                 file=None, mininterval: float = 0.2, settle_s: float = 1.0,
                 clock=time.perf_counter):
        self.enabled = enabled
        self._label = label
        self.start = time.perf_counter()
        self.settle_s, self.clock = settle_s, clock
        self._set_phases(phases or (("work", 1, 1.0),))
        self._t0 = self._c0 = None  # time and cost done at the first call
        self._first: dict[int, tuple[float, float]] = {}  # part -> the same at its first
        self._share = 0.0
        self._counted = False
        self.remaining_s: float | None = None
        self.bar = None
        self.stream = None
        if enabled:
            from tqdm import tqdm

            width = 0
            if file is None:
                self.stream = file = os.fdopen(os.dup(sys.stderr.fileno()), "w")
                try:
                    width = os.get_terminal_size(self.stream.fileno()).columns
                except OSError:
                    width = 0
            # the terminal's width as it changes; 100 columns where it tells none (a
            # pseudo terminal without a size, a test's StringIO)
            self.bar = tqdm(total=self.SCALE, desc=label, file=file, leave=True,
                            dynamic_ncols=width > 0, ncols=None if width > 0 else 100,
                            mininterval=mininterval, miniters=1,
                            bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed} elapsed"
                            "{postfix}", postfix="ETA ?")

    def _set_phases(self, phases) -> None:
        self.phases = tuple(phases)
        self._units = [max(int(n), 0) for _, n, _ in self.phases]
        self._w = [float(w) for _, _, w in self.phases]
        self._ends = [sum(self._units[:i + 1]) for i in range(len(self._units))]
        self._total_units = sum(self._units)
        self._total_cost = sum(n * w for n, w in zip(self._units, self._w))

    @property
    def label(self) -> str:
        return self._label

    @label.setter
    def label(self, text: str) -> None:
        self._label = text
        if self.bar is not None:
            self.bar.set_description_str(text, refresh=False)

    def _cost(self, units: float) -> float:
        """The cost of the first ``units`` units."""
        cost, lo = 0.0, 0
        for n, w, end in zip(self._units, self._w, self._ends):
            cost += w * min(max(units - lo, 0.0), n)
            lo = end
        return cost

    def weighted(self, frac: float) -> float:
        """The share of the cost done when ``frac`` of the units is (no ``phases``:
        ``frac`` itself), in [0, 1]."""
        frac = min(max(float(frac), 0.0), 1.0)
        if not self._total_units or self._total_cost <= 0:
            return frac
        return self._cost(frac * self._total_units) / self._total_cost

    def estimate(self, units: float, now: float) -> tuple[float, float | None]:
        """(share to show, seconds left or None) with ``units`` done at ``now``."""
        if self._t0 is None:
            self._t0, self._c0 = now, self._cost(units)
        i = next((k for k, end in enumerate(self._ends) if units < end), len(self._ends) - 1)
        t_i, c_i = self._first.setdefault(i, (now, self._cost(units)))
        cost = self._cost(units)
        per_cost = None  # seconds per unit of cost
        if now - t_i >= self.settle_s and cost > c_i:  # the current part's own rate
            per_cost = (now - t_i) / (cost - c_i)
        elif c_i > self._c0 and t_i > self._t0:  # just begun: the parts before it
            per_cost = (t_i - self._t0) / (c_i - self._c0)
        elif cost > self._c0 and now - self._t0 >= self.settle_s:  # the first part
            per_cost = (now - self._t0) / (cost - self._c0)
        left = None if per_cost is None else per_cost * (self._total_cost - cost)
        if self._counted:  # items: the share of them done, those done before included
            return units / max(self._total_units, 1), left
        if left is None:  # no rate yet: the share of the cost
            return max(self._share, cost / self._total_cost if self._total_cost > 0
                       else 1.0), None
        elapsed = now - self._t0
        share = elapsed / (elapsed + left) if elapsed + left > 0 else 1.0
        return max(self._share, share), left

    def _show(self, units: float) -> None:
        share, left = self.estimate(units, self.clock())
        if units >= self._total_units:
            share, left = 1.0, 0.0
        self._share, self.remaining_s = share, left
        if self.bar is None:
            return
        from tqdm import tqdm

        self.bar.set_postfix_str("ETA ?" if left is None else
                                 f"ETA {tqdm.format_interval(left)}", refresh=False)
        n = int(round(share * self.SCALE))
        self.bar.update(n - self.bar.n)  # a redraw (at most one per mininterval)

    def __call__(self, frac: float) -> None:
        if self.bar is None:
            return
        self._show(min(max(float(frac), 0.0), 1.0) * self._total_units)

    def count(self, done: int, total: int) -> None:
        """``done`` of ``total`` items of about one cost each (a sweep's cases, an
        explore's candidates). What is done at the first call (a resumed sweep's
        finished cases) is not part of the rate."""
        if self.bar is None:
            return
        if not self._counted or total != self._total_units:
            skip = done if not self._counted else self._skip
            self._counted, self._skip = True, skip
            # the items left are the one part whose rate is measured; those done before are
            # a part of no cost
            self._set_phases((("done before", skip, 0.0),
                              ("items", max(total - skip, 0), 1.0)))
            self._first.clear()
            self._t0 = None
        self._show(done)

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
    scheduler = getattr(args, "scheduler", None)
    if scheduler is not None and not SCHEDULER_RE.fullmatch(scheduler):
        error(f"--scheduler {scheduler}: not a Dask scheduler address (e.g. "
              "tcp://127.0.0.1:8786)")
        return None
    return out, args.workers or os.cpu_count() or 1


#: A Dask scheduler address: ``[protocol://]host:port`` (distributed's own form).
SCHEDULER_RE = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx|inproc)://)?\[?[\w.:-]+\]?:\d{1,5}")


def where_ran(scheduler, workers: int) -> str:
    """Where a sweep or explore ran, for its headline."""
    return (f"Dask at {scheduler}" if scheduler
            else f"{workers} local process{'es' if workers != 1 else ''}")
