"""``imanet-sumo demo``: the main job that ``make demo`` runs.

Train IMANet on the SUMO easy junction, evaluate it there, on the grid version
of the same level and with SUMO's vehicle dynamics, export the collision and
near-miss statistics, print the comparison and write a report. Rerunning continues where the last call stopped:
a finished training is reused, an interrupted one resumed.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job of 'make demo': train IMANet on sumo-junction-easy, compare with the grid "
        "and with SUMO's vehicle dynamics",
        description="Train IMANet on sumo-junction-easy (real SUMO through libsumo), evaluate the "
        "policy on grid-junction-easy, sumo-junction-easy and sumo-kinematic-easy (SUMO's vehicle "
        "dynamics) with the same seeds, export SUMO's collision events, SSM near misses and their "
        "statistics (Parquet and CSV), print the comparison and write a report with figures. "
        "About 2 minutes on 2 cores with the defaults; rerunning reuses or resumes the training in OUT.",
    )
    p.add_argument("--out", default="demo-out", help="output folder (default: demo-out)")
    from imanet_sumo.agent_info import AGENT_INFO  # the agent table without loading torch

    p.add_argument("--agent", default="imanet", choices=tuple(AGENT_INFO), help="agent (default: imanet)")
    p.add_argument("--epochs", type=int, default=100, help="training epochs of 10 updates of 500 env steps (default: 100)")
    p.add_argument("--episodes", type=int, default=200, help="evaluation episodes per env (default: 200)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default: 0)")
    p.set_defaults(func=run)


def _random_baseline(episodes: int, seed: int) -> float:
    """Success rate of uniformly random actions on the SUMO junction (the bar to clear)."""
    from imanet_sumo.registry import make_batch_env
    from imanet_sumo.rollout import make_policy, run_episodes

    core = make_batch_env("sumo-junction-easy", num_envs=25)
    try:
        rows = run_episodes(core, make_policy("random", core, seed), episodes, seed)
    finally:
        core.close()
    return sum(r["success"] for r in rows) / len(rows)


def run(args: argparse.Namespace) -> int:
    import warnings

    import pandas as pd

    from analysis import build_report
    from analysis.collisions import conflicts_path, export_collisions
    from gridworld.core import check_int
    from imanet_sumo import runs
    from imanet_sumo.compare import compare, format_tables, write_tables
    from imanet_sumo.train import TrainConfig, resume, train

    epochs = check_int("--epochs", args.epochs, 1)
    episodes = check_int("--episodes", args.episodes, 1)
    seed = check_int("--seed", args.seed, 0)
    out = Path(args.out)
    run_dir = out / "runs" / "sumo-junction-easy" / runs.agent_seed_folder(args.agent, seed)
    eval_seed = 100_000  # evaluation seeds apart from every training seed

    print(f"[1/4] training {args.agent} on sumo-junction-easy for {epochs} epochs -> {run_dir}")
    if (run_dir / runs.CONFIG_FILE).is_file():
        resume(run_dir, epochs=max(epochs, len(runs.read_progress(run_dir))))
    else:
        train("sumo-junction-easy", args.agent, seed=seed, out=run_dir, config=TrainConfig(epochs=epochs))
    progress = runs.read_progress(run_dir)
    first, last = progress[0], progress[-1]
    random_success = _random_baseline(episodes, eval_seed)
    print(f"      success rate during training: epoch 1 {float(first['success']):.3f} -> epoch "
          f"{last['epoch']} {float(last['success']):.3f} (random policy: {random_success:.3f}); "
          f"collisions/episode {float(first['collisions']):.2f} -> {float(last['collisions']):.2f}")

    print(f"[2/4] evaluating on grid-junction-easy, sumo-junction-easy and sumo-kinematic-easy, {episodes} "
          "episodes each, same seeds")
    tables = compare([run_dir], "easy", episodes=episodes, seed=eval_seed, save_attention=True)
    print(format_tables(tables))
    write_tables(tables, out / "compare")

    print("[3/4] collision and near-miss statistics of the SUMO evaluations")
    for suffix in (".parquet", ".csv"):
        written = export_collisions(run_dir, out / f"collisions{suffix}", stats_dir=out / "collision-stats")
    events = pd.read_csv(out / "collisions.csv")
    conflicts = pd.read_csv(conflicts_path(out / "collisions.csv")) if len(written) > 1 else events.iloc[:0]
    for env in ("sumo-junction-easy", "sumo-kinematic-easy"):
        print(f"      {env}: {int((events['eval_env'] == env).sum())} collision events, "
              f"{int((conflicts['eval_env'] == env).sum()) if len(conflicts) else 0} SSM conflicts")
    print(f"      -> {out}/collisions.{{parquet,csv}}, {out}/collisions_conflicts.{{parquet,csv}}, "
          f"aggregates in {out}/collision-stats/<env>/")

    print("[4/4] report")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        index = build_report([run_dir], out / "report")
    print(f"      {index} (tables, learning curves, collision and conflict maps, attention figures)")
    return 0

