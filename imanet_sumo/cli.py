"""The ``imanet-sumo`` command line: one console script, one module per subcommand.

Each subcommand module in :data:`SUBCOMMANDS` provides ``add_parser(subparsers)``
(which registers its parser and sets ``func`` on it) and the function it calls.
Adding a subcommand is one line here.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# module path, in the order ``--help`` lists them
SUBCOMMANDS = [
    "imanet_sumo.commands.envs",
    "imanet_sumo.commands.rollout",
    "imanet_sumo.commands.train",
    "imanet_sumo.commands.evaluate",
    "imanet_sumo.commands.compare",
    "imanet_sumo.commands.export_collisions",
    "imanet_sumo.commands.report",
    "imanet_sumo.commands.sweep",
    "imanet_sumo.commands.networks",
    "imanet_sumo.commands.watch",
    "imanet_sumo.commands.demo",
]


class UsageError(Exception):
    """A bad argument found after parsing; printed without a traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="imanet-sumo",
        description=(
            "Train and evaluate communicating agents (NC, CommNet, IMANet, IC3Net, TarMAC) on grid "
            "Predator-Prey / Traffic Junction tasks and on real SUMO junctions."
        ),
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(name).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from imanet_sumo.sumo_sim import SumoError  # no SUMO import: the module loads libsumo only when used

    command = " ".join(filter(None, (args.command, getattr(args, "action", None))))  # e.g. networks build
    try:
        result = args.func(args)
    except (ValueError, UsageError, FileNotFoundError, FileExistsError, SumoError) as err:
        print(f"imanet-sumo {command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"imanet-sumo {command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``| head``): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
