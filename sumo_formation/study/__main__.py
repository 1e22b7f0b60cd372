"""``python -m sumo_formation.study run-case CASE_DIR``: one prepared case in this
process; ``run-case --worker CASES_DIR``: a case worker, running the case folders it
reads on stdin one after another, each in a process forked from it, and writing each
one's exit code on stdout (internal: the processes the study runner starts; the command
line is ``sumo-formation sweep``).

SIGTERM stops the case as Ctrl-C does (the sweep terminates the cases still running when
it is interrupted): the simulation ends, no marker is written and a rerun redoes the case.
The process also exits when the process that started it dies.
"""

from __future__ import annotations

import argparse
import signal
import sys

from .runner import run_case, serve_cases, stop_case, watch_parent


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sumo_formation.study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    rc = sub.add_parser("run-case", help="run one prepared case (internal)")
    rc.add_argument("case_dir", help="the case folder (with --worker: the cases' folder)")
    rc.add_argument("--worker", action="store_true",
                    help="run the case folders read on stdin, one after another")
    args = p.parse_args(argv)
    if args.worker:
        watch_parent()

        def answer(code: int) -> None:
            sys.stdout.write(f"{code}\n")
            sys.stdout.flush()

        serve_cases(sys.stdin, answer)
        return 0
    for sig in (signal.SIGINT, signal.SIGTERM):  # unless the caller chose otherwise
        if signal.getsignal(sig) in (signal.SIG_DFL, signal.default_int_handler):
            signal.signal(sig, stop_case)
    watch_parent()
    rec = run_case(args.case_dir)
    # 0: a marker (finished or failed) is written; the runner reads the marker, the code
    # only explains a process that wrote none
    return 0 if rec["status"] in ("finished", "failed") else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
