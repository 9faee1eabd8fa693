"""``imanet-sumo report``: tables and figures of many runs into one folder."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="write the paper tables, learning curves, collision and attention figures of runs",
        description="Read every run folder under RUNS (run folders or folders holding them) and "
        "write into --out: the paper's Tables 1, 3, 4, 5 (markdown, CSV, LaTeX) beside the paper's "
        "numbers, learning curves per env, evaluation summaries, collision statistics and maps, "
        "IMANet attention figures, and an index.md that shows them. Broken or half-written run "
        "folders are reported and skipped.",
    )
    p.add_argument("runs", nargs="+", metavar="RUNS", help="run folders or folders holding run folders")
    p.add_argument("--out", required=True, help="report folder (created; its files are replaced)")
    p.add_argument("--last-k", type=int, default=10,
                   help="last epochs averaged for a run's final value when it has no evaluation (default: 10)")
    p.add_argument("--smooth", type=int, default=1, help="rolling window of the learning curves in epochs (default: 1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import warnings

    from analysis import build_report

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # build_report lists skipped runs in index.md and prints them below
        index = build_report(args.runs, args.out, k=args.last_k, smooth=args.smooth)
    print(f"report written: {index}")
    return 0
