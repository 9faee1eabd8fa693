"""``imanet-sumo evaluate``: play episodes with a trained run and summarise the metrics."""

from __future__ import annotations

import argparse

from imanet_sumo.commands.common import add_override_argument, named_as_flags, parse_overrides


def add_parser(subparsers) -> None:
    from imanet_sumo.evaluate import CHECKPOINTS

    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained run: episodes.csv, summary.json and a printed summary",
        description="Play episodes with the policy of RUN_DIR and write RUN_DIR/eval/ENV_ID/ "
        "(RUN_DIR/eval-last/ENV_ID/ with --checkpoint last, so both can be kept): "
        "episodes.csv (one row per episode), episodes_greedy.csv (the same episodes replayed with the "
        "most likely action; not with --greedy, which writes eval/ENV_ID+greedy/, nor with "
        "--no-greedy-replay), summary.json (mean and std), collisions.csv "
        "and conflicts.csv (SSM near misses) on the SUMO envs, attention.npz for IMANet and TarMAC. "
        "Another env id with the "
        "same observation size is allowed (grid policy on a SUMO junction).",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by 'imanet-sumo train'")
    p.add_argument("--env", dest="env_id", metavar="ENV_ID", help="env to evaluate on (default: the run's env)")
    p.add_argument("--episodes", type=int, default=100, help="number of episodes (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="env seed of episode 0; episode i gets SEED+i (default: 0)")
    p.add_argument("--greedy", action="store_true", help="take the most likely action instead of sampling; "
                   "written to RUN_DIR/eval/ENV_ID+greedy/, beside the standard evaluation (which replays its "
                   "episodes greedily anyway, see --no-greedy-replay)")
    p.add_argument("--no-greedy-replay", action="store_true", help="with sampled actions, do not also replay the "
                   "same episodes greedily (episodes_greedy.csv, summary.json's greedy_metrics)")
    p.add_argument("--checkpoint", choices=CHECKPOINTS, default="best", help="which weights: best (the epoch with the highest training "
                   "success; with an arrival curriculum, from its curriculum_end on) or last (where training ended); default: best")
    p.add_argument("--num-envs", type=int, default=50, help="envs stepped together (default: 50)")
    p.add_argument("--no-attention", action="store_true", help="do not write attention.npz")
    p.add_argument("--replace", action="store_true", help="replace an evaluation of the same checkpoint "
                   "with other --episodes or --seed (or with a greedy replay that this one would not keep); "
                   "without it such an evaluation is kept and this one refused. One of an older checkpoint "
                   "is always replaced")
    p.add_argument("--collisions", metavar="FILE", help="also write this evaluation's collision events to FILE "
                   "(.parquet or .csv, by extension; SUMO junctions report them)")
    add_override_argument(p, note=". The evaluation plays the run's own task (its training overrides, on another "
                          "env those that env has) with these values changed; one that changes any goes to "
                          "RUN_DIR/eval/ENV_ID+KEY=VALUE/, never replacing the standard evaluation (one on "
                          "another network, net_file=..., to RUN_DIR/eval/sumo-intersection@NETWORK/, tagged +KEY=VALUE "
                          "where its task differs from the run's own task carried there)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from imanet_sumo.evaluate import EvaluationKept, check_options, evaluate
    from imanet_sumo.runs import evaluation_dir

    try:  # the library's checks, with a bad value named by its flag as typed
        check_options(episodes=args.episodes, seed=args.seed, num_envs=args.num_envs)
    except ValueError as err:
        raise named_as_flags(err, ("episodes", "seed", "num_envs")) from None
    if args.collisions and Path(args.collisions).suffix not in (".csv", ".parquet"):
        raise ValueError(f"--collisions {args.collisions!r}: the file must end in .csv or .parquet")

    try:
        summary = evaluate(
            args.run_dir, env_id=args.env_id, episodes=args.episodes, seed=args.seed, greedy=args.greedy,
            checkpoint=args.checkpoint, overrides=parse_overrides(args.overrides) if args.overrides else None,
            num_envs=args.num_envs, save_attention=not args.no_attention, greedy_replay=not args.no_greedy_replay,
            replace=args.replace,
        )
    except EvaluationKept as err:
        raise EvaluationKept(f"{err}; --replace replaces it") from None
    mode = "greedy" if args.greedy else "sampled"
    print(f"{summary['env_id']}: {summary['episodes']} episodes, {summary['agent']} ({mode}, "
          f"{summary['checkpoint']} checkpoint of epoch {summary['checkpoint_epoch']}), seed {summary['seed']}")
    import pandas as pd

    table = pd.DataFrame(summary["metrics"]).T[["mean", "std"]]
    if "greedy_metrics" in summary:  # the same episodes, most likely actions
        table.columns = ["sampled mean", "sampled std"]
        greedy = pd.DataFrame(summary["greedy_metrics"]).T[["mean", "std"]]
        table[["greedy mean", "greedy std"]] = greedy[["mean", "std"]]
    table = table.apply(pd.to_numeric, errors="coerce")  # a metric no episode had (None) prints as NaN
    print(table.to_string(float_format=lambda v: f"{v:.4f}"))
    folder = evaluation_dir(args.run_dir, summary.get("folder", summary["env_id"]), args.checkpoint)
    print(f"written to {folder}/")
    if args.collisions:
        from analysis.collisions import COLLISIONS_FILE, export_collisions
        from imanet_sumo.registry import SUMO_FAMILIES, env_spec

        if env_spec(summary["env_id"]).family not in SUMO_FAMILIES:
            print(f"{summary['env_id']} records no collision events (only the SUMO envs do): "
                  f"{args.collisions} not written")
        elif not (folder / COLLISIONS_FILE).is_file():
            print(f"no collision event in this evaluation: {args.collisions} not written")
        else:
            written = export_collisions(args.run_dir, args.collisions, folder.name, checkpoint=args.checkpoint)
            print("collision events (and SSM conflicts) written: " + ", ".join(map(str, written)))
    return 0
