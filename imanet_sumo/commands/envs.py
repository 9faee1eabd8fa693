"""``imanet-sumo envs``: list the registered env ids with their parameters."""

from __future__ import annotations

import argparse
import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "envs",
        help="list the registered env ids and their parameters",
        description="List every registered env id (or the ones given) with its parameters and their "
        "defaults, written as --set takes them. Any parameter can be overridden with --set KEY=VALUE "
        "in train, evaluate, rollout and watch (and in a sweep file's [overrides]).",
    )
    p.add_argument("env_ids", nargs="*", metavar="ENV_ID", help="only these env ids (default: all)")
    p.set_defaults(func=run)


def _as_given(value) -> str:
    """A default as --set reads it: JSON for numbers, booleans and null, strings bare."""
    return value if isinstance(value, str) else json.dumps(value)


def run(args: argparse.Namespace) -> int:
    from imanet_sumo.registry import SPECS, env_spec

    specs = [env_spec(env_id) for env_id in args.env_ids] or list(SPECS.values())  # an unknown id lists the known
    for spec in specs:
        params = ", ".join(f"{k}={_as_given(v)}" for k, v in spec.parameters().items())
        print(f"{spec.env_id:24s} {spec.description}")
        print(f"{'':24s}   {params}")
    return 0
