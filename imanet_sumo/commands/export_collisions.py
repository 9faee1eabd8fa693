"""``imanet-sumo export-collisions``: one run's collision events as Parquet or CSV."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export-collisions",
        help="export the collision events of a run's SUMO evaluations (Parquet or CSV)",
        description="Gather the collision events of RUN_DIR's evaluations (eval/*/collisions.csv, "
        "written by 'imanet-sumo evaluate' on a sumo-junction env) into one table: episode, step, "
        "SUMO time, junction or lane, position, the two cars, their routes and speeds, SUMO's "
        "collision type. The format follows the extension of --out (.parquet or .csv).",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder with SUMO evaluations")
    p.add_argument("--out", required=True, help="output file, .parquet or .csv")
    p.add_argument("--env", dest="eval_env", metavar="ENV_ID", help="only this evaluation env (default: all)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.collisions import export_collisions

    path = export_collisions(args.run_dir, args.out, eval_env=args.eval_env)
    print(f"collision events written: {path}")
    return 0
