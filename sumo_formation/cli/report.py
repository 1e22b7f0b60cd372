"""``sumo-formation report``: the Markdown tables of a finished sweep (levels and paired
effects of the headline metrics), printed, written to a file or into a marked block of a
document (docs/studies.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .console import EXIT_OK, EXIT_USAGE, error


def arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation report``."""
    p.add_argument("study_dir", metavar="STUDY_DIR", help="a sweep's output folder (its --out)")
    p.add_argument("--study", default=None, metavar="FILE",
                   help="the study file (default: the one STUDY_DIR/study.json names)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a scenario key in every case, on top "
                   "of the sweep's own --set (repeatable)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="write the Markdown into FILE instead of printing it")
    p.add_argument("--write", type=Path, default=None, metavar="FILE",
                   help="replace the generated block of FILE (between the comments "
                   "<!-- study:begin --> and <!-- study:end -->), e.g. docs/studies.md")
    return p


def cmd_report(args: argparse.Namespace) -> int:
    """Exit 0, or 2 when STUDY_DIR is not a sweep's folder or FILE has no block."""
    from ..study import load_swept, replace_block, report_markdown

    study = load_swept(args.study_dir, args.overrides, study_file=args.study)
    text = report_markdown(study, args.study_dir)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n", encoding="utf-8")
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(text)
    if args.write is not None:
        try:
            replace_block(args.write, text)
        except ValueError as exc:
            error(str(exc))
            return EXIT_USAGE
        print(f"wrote {args.write}", file=sys.stderr)
    return EXIT_OK
