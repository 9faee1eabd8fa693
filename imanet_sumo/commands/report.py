"""``imanet-sumo report``: tables and figures of many runs into one folder."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="write the paper tables, learning curves, collision and attention figures of runs",
        description="Read every run folder under RUNS (run folders or folders holding them) and "
        "write into --out: the paper's Tables 1, 3, 4, 5 (markdown, CSV, LaTeX) beside the paper's "
        "numbers, paired differences by seed between agents, the best checkpoint against the last "
        "(where runs were evaluated with --checkpoint last too), learning curves per env (figures and "
        "their numbers as CSV), evaluation summaries, collision statistics and maps, "
        "IMANet attention figures, and an index.md that shows them. Broken or half-written run "
        "folders are reported and skipped.",
    )
    p.add_argument("runs", nargs="+", metavar="RUNS", help="run folders or folders holding run folders")
    p.add_argument("--out", required=True,
                   help="report folder: new, empty, or a previous report of this tool (replaced whole); "
                   "anything else is refused and left untouched")
    p.add_argument("--last-k", type=int, default=10,
                   help="last epochs averaged for a run's final value when it has no evaluation (default: 10)")
    p.add_argument("--smooth", type=int, default=1, help="rolling window of the learning curves in epochs (default: 1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import warnings
    from pathlib import Path

    from analysis import build_report
    from analysis.report import REPORT_MARKER, is_report_folder
    from imanet_sumo.cli import UsageError
    from imanet_sumo.runs import replaced_folder

    for flag, value in (("--last-k", args.last_k), ("--smooth", args.smooth)):
        if value < 1:
            raise UsageError(f"{flag}={value}: must be an integer >= 1")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {str(out)!r} is a file: a report is a folder; choose a new or empty one")
    if out.exists() and any(out.iterdir()) and not is_report_folder(out):
        raise FileExistsError(f"--out {str(out)!r} exists and is not a report folder of this tool (no "
                              f"{REPORT_MARKER}, and it holds files a report does not write): choose a new or "
                              "empty folder, or a previous report")
    # Built beside it, then swapped in: a previous report is replaced whole, so no figure
    # of a run that is gone stays behind, and a failed build leaves it untouched.
    with replaced_folder(out) as fresh:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # build_report lists skipped runs in index.md
            build_report(args.runs, fresh, k=args.last_k, smooth=args.smooth)
    print(f"report written: {out / 'index.md'}")
    return 0
