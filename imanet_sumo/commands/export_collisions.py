"""``imanet-sumo export-collisions``: one run's collision events as Parquet or CSV."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export-collisions",
        help="export the collision events and SSM conflicts of a run's SUMO evaluations (Parquet or CSV)",
        description="Gather the collision events of RUN_DIR's SUMO evaluations (eval/*/collisions.csv, "
        "written by 'imanet-sumo evaluate' on any SUMO env) into one table: "
        "episode, step, SUMO time, junction or lane, position, the two cars, their routes and speeds, "
        "SUMO's collision type; and their near misses (eval/*/conflicts.csv: SSM conflicts with "
        "minimum TTC, PET, maximum DRAC, junction, position) into a second table beside it, "
        "OUT_conflicts.EXT. The format follows the extension of --out (.parquet or .csv).",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder with SUMO evaluations")
    p.add_argument("--out", required=True, help="output file, .parquet or .csv")
    p.add_argument("--env", dest="eval_env", metavar="ENV_ID", help="only this evaluation env (default: all)")
    p.add_argument("--stats", metavar="DIR", default=None,
                   help="also write the aggregates (per episode, junction, route pair and step) of "
                   "collisions and conflicts to DIR/<env>/ (give each checkpoint its own DIR)")
    from imanet_sumo.runs import EVAL_DIRS

    p.add_argument("--checkpoint", choices=tuple(EVAL_DIRS), default="best",
                   help="the evaluations of the best checkpoint (eval/, the default) or of the last "
                   "(eval-last/, 'imanet-sumo evaluate --checkpoint last')")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.collisions import export_collisions

    written = export_collisions(args.run_dir, args.out, eval_env=args.eval_env, stats_dir=args.stats,
                                checkpoint=args.checkpoint)
    print(f"collision events written: {written[0]}")
    if len(written) > 1 and written[1].name.startswith(written[0].stem + "_conflicts"):
        print(f"SSM conflicts written: {written[1]}")
    if args.stats:
        print(f"aggregates written: {str(args.stats).rstrip('/')}/")
    return 0
