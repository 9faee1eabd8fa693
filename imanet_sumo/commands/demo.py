"""``imanet-sumo demo``: the main job that ``make demo`` runs."""

from __future__ import annotations

import argparse

from imanet_sumo.commands.common import summary_table


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job of 'make demo'",
        description="Random-policy rollouts of every grid env, printing their metrics.",
    )
    p.add_argument("--episodes", type=int, default=50, help="episodes per env (default: 50)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from imanet_sumo.registry import SPECS, make_batch_env
    from imanet_sumo.rollout import make_policy, run_episodes

    for env_id, spec in SPECS.items():
        if spec.family == "sumo-junction":
            continue
        core = make_batch_env(env_id, num_envs=min(args.episodes, 32))
        rows = run_episodes(core, make_policy("random", core, 0), args.episodes, seed=0)
        print(f"\n== {env_id} ({args.episodes} episodes, random policy)")
        print(summary_table(rows))
    return 0
