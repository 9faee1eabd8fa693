"""``imanet-sumo compare``: the same trained policies on the grid and on SUMO."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "compare",
        help="evaluate trained runs on the grid, SUMO cell and SUMO kinematic versions of a level side by side",
        description="Evaluate each RUN_DIR on grid-junction-LEVEL, sumo-junction-LEVEL (SUMO, one cell "
        "per step) and sumo-kinematic-LEVEL (SUMO's vehicle dynamics) with the same env seeds, then "
        "print and write: success rate, collisions, SSM conflicts and hard brakes per episode, cars "
        "completed and mean travel steps side by side; how SUMO's collisions and the grid-rule "
        "(same cell) collisions on SUMO positions agree; and the train env x eval env success "
        "matrix. A run trained with obs_speed is not played on the grid (no speeds there). The "
        "evaluations are also kept in each run's eval/ folder (eval-last/ with --checkpoint last; "
        "eval/ENV_ID+greedy/ with --greedy), as 'imanet-sumo evaluate' writes them; one of the same "
        "checkpoint with other episodes or seed is not replaced without --replace.",
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run folders trained on a junction env")
    from gridworld.junction_layout import LEVELS

    p.add_argument("--level", default=None, choices=tuple(LEVELS),
                   help="junction level (default: the level the runs were trained on)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per env (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="env seed of episode 0 on every env (default: 0)")
    p.add_argument("--greedy", action="store_true", help="take the most likely action instead of sampling "
                   "(each evaluation goes to eval/ENV_ID+greedy/, beside the standard one)")
    p.add_argument("--checkpoint", choices=("best", "last"), default="best", help="which weights (default: best)")
    p.add_argument("--trace", type=int, default=0, metavar="EPISODES",
                   help="also replay EPISODES SUMO episodes per run, one at a time, and write "
                   "disagreements.csv: every pair on which SUMO and the grid rule disagree, with "
                   "where SUMO had both cars and its case (imanet_sumo.compare.CASES); 0: off (default: 0)")
    p.add_argument("--replace", action="store_true", help="replace a run's evaluation of the same checkpoint "
                   "with other --episodes or --seed; without it compare refuses, before evaluating anything")
    p.add_argument("--out", default=None, help="folder for the tables (default: compare-LEVEL)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gridworld.core import check_int
    import pandas as pd

    from imanet_sumo.compare import (compare, disagreement_cases, disagreements, format_tables, trained_level,
                                     write_tables)
    from imanet_sumo.evaluate import EvaluationKept

    trace = check_int("--trace", args.trace, 0)
    level = args.level or trained_level(args.runs)
    try:
        tables = compare(args.runs, level, episodes=check_int("--episodes", args.episodes, 1),
                         seed=check_int("--seed", args.seed, 0), greedy=args.greedy, checkpoint=args.checkpoint,
                         replace=args.replace)
    except EvaluationKept as err:
        raise EvaluationKept(f"{err}; nothing was evaluated (--replace replaces them)") from None
    if trace:
        frames = [disagreements(run_dir, level, episodes=trace, seed=args.seed, greedy=args.greedy,
                                checkpoint=args.checkpoint).assign(run=label)
                  for run_dir, label in zip(args.runs, tables["side_by_side"].index)]
        found = pd.concat(frames, ignore_index=True)
        tables["disagreements"] = found[["run", *[c for c in found.columns if c != "run"]]]
        tables["cases"] = disagreement_cases(tables["disagreements"])
    print(format_tables(tables))
    written = write_tables(tables, args.out or f"compare-{level}")
    print(f"tables written to {written[-1].parent}/")
    return 0
