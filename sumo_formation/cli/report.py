"""``sumo-formation report``: the Markdown tables of a finished sweep (levels and paired
effects of the headline metrics), printed, written to a file or into a marked block of a
document (docs/studies.md).

Two forms: ``report STUDY --out DIR`` (the study file and the sweep's folder, as ``sweep
STUDY --out DIR`` wrote it) and ``report DIR`` (the sweep's folder alone: the study file
is the one ``DIR/study.json`` names); in the second, ``--out FILE`` (or ``--markdown
FILE``) is where the Markdown goes. Either way the study is read as the sweep ran it (its ``--set``,
``--seeds``, ``--grid`` and ``--variants``, recorded in ``DIR/study.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .console import EXIT_OK, EXIT_USAGE, error

DESCRIPTION = """\
Print the Markdown tables of a finished sweep: the headline metrics' levels (mean over
the seeds) and the paired effects with 95 % intervals. See docs/studies.md.

  sumo-formation report STUDY --out DIR    the study file and the sweep's folder
  sumo-formation report DIR                the sweep's folder (its study.json names the study)

The study is read as the sweep ran it: its --set, --seeds, --grid and --variants are
recorded in DIR/study.json. In the form 'report DIR', --out FILE writes the Markdown into
FILE (as --markdown FILE does in both forms)."""


def arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``sumo-formation report``."""
    p.description = DESCRIPTION
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("study_dir", metavar="STUDY|DIR", help="the study file (TOML, with --out "
                   "DIR) or a sweep's output folder")
    p.add_argument("--study", default=None, metavar="FILE",
                   help="with DIR: the study file (default: the one DIR/study.json names)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a scenario key in every case, on top "
                   "of the sweep's own --set (repeatable)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR|FILE",
                   help="with STUDY: the sweep's output folder (its --out); with DIR: write "
                   "the Markdown into FILE instead of printing it")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE",
                   help="write the Markdown into FILE instead of printing it")
    p.add_argument("--write", type=Path, default=None, metavar="FILE",
                   help="replace the generated block of FILE (between the comments "
                   "<!-- study:begin --> and <!-- study:end -->), e.g. docs/studies.md")
    return p


def _study_name(sweep_dir: Path) -> str | None:
    try:
        data = json.loads((sweep_dir / "study.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data.get("name") if isinstance(data, dict) else None


def _where(args: argparse.Namespace) -> tuple[Path, str | None, Path | None] | None:
    """(the sweep's folder, the study file or None, the Markdown file or None) of the
    command line, or None after one error line."""
    given = Path(args.study_dir)
    if given.is_dir():  # report DIR [--out FILE]: --out names the Markdown file
        if args.out is not None and args.markdown is not None:
            error("--out and --markdown both name the Markdown file; give one")
            return None
        md = args.markdown if args.markdown is not None else args.out
        if md is not None and md.is_dir():
            error(f"--out {md}: is a folder; with a sweep's folder 'report DIR --out FILE' "
                  "writes the Markdown into FILE (to name the sweep's folder: report STUDY "
                  "--out DIR)")
            return None
        return given, args.study, md
    if not given.exists():
        error(f"{given}: no such study file or sweep folder")
        return None
    if args.study is not None:
        error(f"--study {args.study}: give the study file once (report STUDY --out DIR)")
        return None
    if args.out is None:
        error(f"{given}: a study file needs --out DIR, the folder its sweep wrote "
              f"(sumo-formation report {given} --out DIR)")
        return None
    if not args.out.is_dir():
        what = "no such folder" if not args.out.exists() else "not a folder"
        error(f"--out {args.out}: {what}; it names the sweep's output folder (sumo-formation "
              f"sweep {given} --out {args.out} makes it)")
        return None
    return args.out, str(given), args.markdown


#: The last line of a report file this command writes: what it may write over again.
REPORT_MARK = "<!-- written by sumo-formation report; rerunning it replaces this file -->"


def _made_here(path: Path) -> bool:
    """Whether ``path`` is a report file this command wrote (its last line the mark)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(f.tell() - 4096, 0))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return False
    return tail.rstrip().endswith(REPORT_MARK)


def cmd_report(args: argparse.Namespace) -> int:
    """Exit 0, or 2 when the folder is not a sweep's folder, the study file is not the
    one it ran, or FILE has no block."""
    from ..study import load_study, load_swept, replace_block, report_markdown

    where = _where(args)
    if where is None:
        return EXIT_USAGE
    sweep_dir, study_file, md = where
    if not Path(args.study_dir).is_dir():  # the form STUDY --out DIR
        ran = _study_name(sweep_dir)
        name = load_study(study_file).name
        if ran is not None and ran != name:
            error(f"--out {sweep_dir}: a sweep of the study {ran!r}, not of {study_file} "
                  f"(study {name!r})")
            return EXIT_USAGE
    study = load_swept(sweep_dir, args.overrides, study_file=study_file)
    missing = [n for n in ("cases.csv", "effects.csv") if not (sweep_dir / n).is_file()]
    if missing:
        error(f"{sweep_dir}: no {' or '.join(missing)} (the sweep did not get to its tables; "
              "rerun it to resume)")
        return EXIT_USAGE
    text = report_markdown(study, sweep_dir)
    if md is not None:
        if md.exists() and not _made_here(md):
            error(f"--out {md}: exists and is not a report this command wrote; not "
                  "overwritten (name a new file)")
            return EXIT_USAGE
        from ..fileio import atomic_write

        md.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(md, lambda f: f.write(text + "\n" + REPORT_MARK + "\n"))
        print(f"wrote {md}", file=sys.stderr)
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
