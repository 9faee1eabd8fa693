"""``imanet-sumo envs``: list every registered env id with its parameters."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "envs",
        help="list the registered env ids and their parameters",
        description="List every registered env id with its parameters and their defaults. "
        "Any parameter can be overridden with --set KEY=VALUE in rollout/train.",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from imanet_sumo.registry import SPECS

    for spec in SPECS.values():
        params = ", ".join(f"{k}={v}" for k, v in spec.parameters().items())
        print(f"{spec.env_id:24s} {spec.description}")
        print(f"{'':24s}   {params}")
    return 0
