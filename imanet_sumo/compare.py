"""Grid vs SUMO: one trained policy evaluated on both versions of a junction level.

:func:`compare` evaluates every run on ``grid-junction-<level>`` and
``sumo-junction-<level>`` with the same env seeds (through
:func:`imanet_sumo.evaluate.evaluate`, so the episodes land in each run's
``eval/`` folder like any evaluation), then reads those files back and builds:

- ``side_by_side``: per run, success rate, collisions per episode, cars completed
  and mean travel steps on each env;
- ``agreement``: per run, on the SUMO episodes, how SUMO's collision pairs and the
  grid-rule (same cell) pairs computed from SUMO positions match, step by step:
  pairs both report, pairs only SUMO reports, pairs only the grid rule reports;
- ``matrix``: train env x eval env success rate, one row per agent and train env
  (it shows the full matrix when runs trained on grid and on SUMO are given).
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import pandas as pd

from gridworld.traffic_junction import TrafficJunctionConfig
from gridworld.junction_layout import LEVELS
from imanet_sumo import runs
from imanet_sumo.evaluate import evaluate

#: Columns of the side-by-side table, from episodes.csv.
METRICS = {"success": "success", "collisions": "collisions/ep", "cars_completed": "cars completed",
           "travel_steps": "travel steps"}
_TASK_FIELDS = {f.name for f in fields(TrafficJunctionConfig)}


def eval_envs(level: str) -> tuple[str, str]:
    """The grid and SUMO env ids of ``level``."""
    if level not in LEVELS:
        raise ValueError(f"level={level!r}: must be one of {', '.join(LEVELS)}")
    return f"grid-junction-{level}", f"sumo-junction-{level}"


def _label(config: dict[str, Any]) -> str:
    return f"{config['agent']}@{config['env_id']}/seed-{config['seed']}"


def _pairs(frame: pd.DataFrame) -> set[tuple[int, int, int, int]]:
    """(episode, step, lower slot, higher slot) of every pair in an event table."""
    if frame.empty:
        return set()
    lo = frame[["car_a", "car_b"]].min(axis=1).astype(int)
    hi = frame[["car_a", "car_b"]].max(axis=1).astype(int)
    return set(zip(frame["episode"].astype(int), frame["step"].astype(int), lo, hi))


def _read_events(path: Path) -> pd.DataFrame:
    return pd.read_csv(path) if path.exists() else pd.DataFrame(columns=["episode", "step", "car_a", "car_b"])


def agreement(sumo_eval_dir: str | Path) -> dict[str, int]:
    """Match SUMO's collision pairs against the grid-rule pairs of one SUMO evaluation.

    Args:
        sumo_eval_dir: ``RUN_DIR/eval/sumo-junction-<level>`` holding
            ``collisions.csv`` (SUMO's pairs) and ``grid_collision_pairs.csv``
            (same-cell pairs from SUMO positions); a missing file means no pair.

    Returns:
        ``sumo``, ``grid``, ``both``, ``sumo_only``, ``grid_only`` pair counts,
        a pair being two cars in one decision step of one episode.
    """
    folder = Path(sumo_eval_dir)
    sumo = _pairs(_read_events(folder / "collisions.csv"))
    grid = _pairs(_read_events(folder / "grid_collision_pairs.csv"))
    return {"sumo": len(sumo), "grid": len(grid), "both": len(sumo & grid),
            "sumo_only": len(sumo - grid), "grid_only": len(grid - sumo)}


def compare(
    run_dirs: list[str | Path], level: str, episodes: int = 100, seed: int = 0, greedy: bool = False,
    checkpoint: str = "best", num_envs: int = 25, save_attention: bool = False,
) -> dict[str, pd.DataFrame]:
    """Evaluate each run on the grid and SUMO version of ``level``; see the module docstring.

    The run's own task overrides (``p_arrive``, ``n_max``, ...) are applied on both
    envs, so both play the task the policy was trained on. ``save_attention``
    keeps IMANet's attention of both evaluations (``attention.npz``).

    Raises:
        ValueError: unknown level, a run whose observation size does not fit the level.
        FileNotFoundError: a folder that is not a run.
    """
    grid_id, sumo_id = eval_envs(level)
    if not run_dirs:
        raise ValueError("no run folder given")
    side, agree = [], []
    for run_dir in map(Path, run_dirs):
        config = runs.load_config(run_dir)
        task = {k: v for k, v in config.get("overrides", {}).items() if k in _TASK_FIELDS}
        row: dict[str, Any] = {"run": _label(config), "agent": config["agent"], "train_env": config["env_id"],
                               "seed": config["seed"]}
        for env_id in (grid_id, sumo_id):
            evaluate(run_dir, env_id=env_id, episodes=episodes, seed=seed, greedy=greedy, checkpoint=checkpoint,
                     overrides=task, num_envs=min(num_envs, episodes), save_attention=save_attention)
            frame = pd.read_csv(run_dir / "eval" / env_id / "episodes.csv")
            for column, name in METRICS.items():
                row[(env_id, name)] = float(frame[column].mean()) if column in frame else float("nan")
        side.append(row)
        agree.append({"run": row["run"], **agreement(run_dir / "eval" / sumo_id)})
    side_by_side = pd.DataFrame(side).set_index("run")
    from analysis import load_episodes
    from analysis.report import evaluation_matrix

    episodes_frame = load_episodes([str(p) for p in run_dirs])
    episodes_frame = episodes_frame[episodes_frame["eval_env"].isin([grid_id, sumo_id])]
    return {
        "side_by_side": side_by_side,
        "agreement": pd.DataFrame(agree).set_index("run"),
        "matrix": evaluation_matrix(episodes_frame, "success"),
    }


def format_tables(tables: dict[str, pd.DataFrame]) -> str:
    """The three tables as aligned text, for the terminal."""
    side = tables["side_by_side"].copy()
    keys = [c for c in side.columns if not isinstance(c, tuple)]
    side = side.drop(columns=keys)
    side.columns = pd.MultiIndex.from_tuples(side.columns)
    fmt = lambda v: f"{v:.3f}"  # noqa: E731
    return (
        "Grid vs SUMO, same policy, same env seeds\n" + side.to_string(float_format=fmt)
        + "\n\nSUMO collisions vs grid-rule collisions on SUMO positions (pairs per decision step)\n"
        + tables["agreement"].to_string()
        + "\n\nSuccess rate, train env x eval env\n" + tables["matrix"].to_string(float_format=fmt) + "\n"
    )


def write_tables(tables: dict[str, pd.DataFrame], out_dir: str | Path) -> list[Path]:
    """Write each table as CSV and all of them as ``compare.md`` (atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, frame in tables.items():
        flat = frame.copy()
        flat.columns = [" ".join(c) if isinstance(c, tuple) else str(c) for c in flat.columns]
        path = out / f"{name}.csv"
        runs.atomic_write_text(path, flat.to_csv())
        written.append(path)
    md = out / "compare.md"
    runs.atomic_write_text(md, "```\n" + format_tables(tables) + "```\n")
    return [*written, md]
