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


class Progress:
    """A one-line progress bar on stderr; silent unless stderr is a terminal."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled
        self.start = time.perf_counter()
        # a stream of its own on the terminal: SUMO's console (fd 2) may be redirected
        self.stream = os.fdopen(os.dup(sys.stderr.fileno()), "w") if enabled else None

    def __call__(self, frac: float) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(round(frac * width))
        elapsed = time.perf_counter() - self.start
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{100 * frac:5.1f}% {elapsed:6.1f}s")
        self.stream.flush()

    def newline(self) -> None:
        """End the bar's line, so that a message printed now stands on its own."""
        if self.enabled:
            self.stream.write("\n")

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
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
