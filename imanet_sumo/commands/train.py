"""``imanet-sumo train``: train an agent on an env into a run folder (or resume one)."""

from __future__ import annotations

import argparse
import typing
from dataclasses import fields

from imanet_sumo.commands.common import add_override_argument, parse_overrides


def add_parser(subparsers) -> None:
    from imanet_sumo.agents import AGENTS
    from imanet_sumo.train import TrainConfig, field_docs

    p = subparsers.add_parser(
        "train",
        help="train NC, CommNet or IMANet on an env (policy gradient with a value baseline)",
        description="Train AGENT on ENV_ID with REINFORCE and a learned value baseline (paper eqs. "
        "13-15). Writes a run folder: config.json, progress.csv (one row per epoch), "
        "checkpoints/last.pt and best.pt. An existing, non-empty folder is never overwritten; "
        "--resume RUN_DIR continues a stopped run.",
    )
    p.add_argument("--env", dest="env_id", metavar="ENV_ID", help="an env id from 'imanet-sumo envs' (required unless --resume)")
    p.add_argument("--agent", choices=tuple(AGENTS), help="agent model (required unless --resume)")
    p.add_argument("--seed", type=int, default=0, help="run seed: weights, env seeds and action sampling (default: 0)")
    p.add_argument("--out", metavar="DIR", help="run folder (default: runs/ENV_ID/AGENT-seedSEED)")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue this stopped run with its saved config "
                   "(only --epochs may change it)")
    p.add_argument("--hidden-size", type=int, default=128, help="encoder and LSTM width H (default: 128)")
    p.add_argument("--scale-scores", action="store_true", help="IMANet only: divide attention scores by sqrt(H)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    # One flag per TrainConfig field, typed by the field's (resolved) annotation, with its help.
    docs, hints = field_docs(TrainConfig), typing.get_type_hints(TrainConfig)
    group = p.add_argument_group("training hyper-parameters")
    for f in fields(TrainConfig):
        flag, kind = "--" + f.name.replace("_", "-"), hints[f.name]
        text = f"{docs[f.name]} (default: {f.default})"
        if kind is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=text)
        else:
            group.add_argument(flag, type=kind, choices=f.metadata.get("choices"), default=None, help=text)
    add_override_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from imanet_sumo.cli import UsageError
    from imanet_sumo.train import TrainConfig, resume, train

    given = {f.name: getattr(args, f.name) for f in fields(TrainConfig) if getattr(args, f.name) is not None}
    if args.resume:
        extra = sorted(k for k in given if k != "epochs")
        if args.env_id or args.agent or args.out or args.overrides or extra:
            raise UsageError("--resume continues a run with its saved config; only --epochs may be given with it")
        run_dir = resume(args.resume, epochs=given.get("epochs"), progress=not args.no_progress)
    else:
        if not args.env_id or not args.agent:
            raise UsageError("--env and --agent are required (or --resume RUN_DIR)")
        model = {"hidden_size": args.hidden_size}
        if args.scale_scores:
            model["scale_scores"] = True
        run_dir = train(
            args.env_id, args.agent, seed=args.seed, out=args.out, config=TrainConfig(**given),
            model_options=model, overrides=parse_overrides(args.overrides), progress=not args.no_progress,
        )
    print(f"run folder: {run_dir}")
    return 0
