"""``imanet-sumo rollout``: play fixed-policy episodes and print their metrics."""

from __future__ import annotations

import argparse

from imanet_sumo.commands.common import add_override_argument, parse_overrides, summary_table


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "rollout",
        help="run episodes with a random or always-forward policy and print the metrics",
        description="Run N episodes of ENV_ID with a fixed policy and print the mean and "
        "std of each episode metric.",
    )
    p.add_argument("env_id", metavar="ENV_ID", help="an env id from 'imanet-sumo envs'")
    p.add_argument("--episodes", type=int, default=100, help="number of episodes (default: 100)")
    p.add_argument(
        "--policy", choices=("random", "forward"), default="random",
        help="random: uniform actions; forward: always forward (Traffic Junction only) (default: random)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the envs and the policy (default: 0)")
    p.add_argument("--num-envs", type=int, default=16, help="envs stepped together (default: 16)")
    add_override_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gridworld.core import check_int
    from imanet_sumo.registry import make_batch_env
    from imanet_sumo.rollout import make_policy, run_episodes

    episodes = check_int("--episodes", args.episodes, 1)
    num_envs = min(check_int("--num-envs", args.num_envs, 1), episodes)
    check_int("--seed", args.seed, 0)
    core = make_batch_env(args.env_id, num_envs=num_envs, **parse_overrides(args.overrides))
    try:
        metrics = run_episodes(core, make_policy(args.policy, core, args.seed), episodes, args.seed)
    finally:
        core.close()
    print(f"{args.env_id}: {episodes} episodes, {args.policy} policy, seed {args.seed}")
    print(summary_table(metrics))
    return 0
