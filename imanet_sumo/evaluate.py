"""Evaluation of a trained run: per-episode metrics, summary, attention, collision events.

``evaluate`` plays ``episodes`` episodes with the run's model and writes
``RUN_DIR/eval/<env_id>/``:

- ``episodes.csv``: one row per episode (``episode, seed`` then every metric the
  env reports), episode i played on env seed ``seed + i``;
- ``summary.json``: mean and std of every metric, and what was evaluated;
- ``collisions.csv``: one row per collision event, where the env reports them in
  ``infos[b]["collision_events"]`` (the SUMO junctions); other list-valued extras
  go to ``<key>.csv``, among them ``conflicts.csv``: one row per SSM conflict
  (SUMO envs are evaluated with their SSM device on, ``ssm=True``, unless the
  overrides say otherwise);
- ``attention.npz``: IMANet's attention weights of every step (see
  :func:`collect_attention`).

A policy may be evaluated on another env id with the same observation size and
action count (grid policy on a SUMO junction); any other size is refused.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gridworld.core import check_int
from imanet_sumo import runs
from imanet_sumo.agents import BaseAgent
from imanet_sumo.registry import JUNCTION_FAMILIES, SUMO_FAMILIES, env_spec, make_batch_env
from imanet_sumo.train import derive_seed, load_model, run_round

#: The per-episode extra whose events go to ``collisions.csv``.
COLLISION_EVENTS = "collision_events"


def _check_compatible(env, run_config: dict, env_id: str) -> None:
    if env.obs_dim != run_config["obs_dim"]:
        raise ValueError(
            f"{env_id} has observation size {env.obs_dim} but the run was trained on "
            f"{run_config['env_id']} with observation size {run_config['obs_dim']}"
        )
    if env.n_actions != run_config["n_actions"]:
        raise ValueError(
            f"{env_id} has {env.n_actions} actions but the run was trained on "
            f"{run_config['env_id']} with {run_config['n_actions']} actions"
        )


def play_episodes(
    model: BaseAgent, env, episodes: int, seed: int, greedy: bool, record_attention: bool = False
) -> dict[str, Any]:
    """Play ``episodes`` episodes, ``env.num_envs`` at a time, without gradients.

    Episode i is played on env seed ``seed + i`` whatever the batch size (env b of
    a batch seeded s is env seed s + b). Sampled actions come from a generator
    seeded from ``seed`` and the batch index.

    Returns:
        ``metrics``: list of per-episode metric dicts; ``extras``: list of the
        other keys of each episode's final info; and with ``record_attention``
        ``attention`` [E, T, N, N] float32 (0 after an episode ends or where the
        model has none), ``alive`` [E, T, N] bool, ``cells`` [E, T, N, 2] int
        (grid cell of each slot, :meth:`BatchCore.agent_cells`; on a network
        without a grid float (x, y) metres, :meth:`BatchCore.agent_positions`),
        ``length`` [E] int.
    """
    batch, n_agents, t_max = env.num_envs, env.n_agents, env.max_steps
    metrics: list[dict] = []
    extras: list[dict] = []
    att_chunks, alive_chunks, cell_chunks = [], [], []
    # Where each car is: a grid cell (row, col), or (x, y) metres on a network without a grid.
    gridless = env.agent_cells() is None and env.agent_positions() is not None
    for k in range(math.ceil(episodes / batch)):
        if record_attention:  # only then: these are the bulk of an evaluation's memory
            attention = np.zeros((batch, t_max, n_agents, n_agents), dtype=np.float32)
            alive_rec = np.zeros((batch, t_max, n_agents), dtype=bool)
            cells_rec = np.zeros((batch, t_max, n_agents, 2), dtype=np.float64 if gridless else np.int64)

        def record(t: int, info: dict, alive: np.ndarray) -> None:
            alive_rec[:, t] = alive
            # the env has not stepped yet: places at step t
            cells = env.agent_positions() if gridless else env.agent_cells()
            if cells is not None:
                cells_rec[:, t] = cells
            if info.get("attention") is not None:
                attention[:, t] = info["attention"].detach().numpy()

        generator = torch.Generator().manual_seed(derive_seed(seed, k))
        with torch.no_grad():
            ro = run_round(model, env, seed + k * batch, generator, greedy=greedy,
                           on_step=record if record_attention else None)
        for ep in ro.episodes:
            extras.append(ep.pop("extra"))
            metrics.append(ep)
        if record_attention:
            att_chunks.append(attention)
            alive_chunks.append(alive_rec)
            cell_chunks.append(cells_rec)
    out: dict[str, Any] = {"metrics": metrics[:episodes], "extras": extras[:episodes]}
    if record_attention:
        out["attention"] = np.concatenate(att_chunks)[:episodes]
        out["alive"] = np.concatenate(alive_chunks)[:episodes]
        out["cells"] = np.concatenate(cell_chunks)[:episodes]
        out["length"] = np.array([int(m["steps"]) for m in out["metrics"]], dtype=np.int64)
    return out


def eval_folder_name(run_config: dict, env_id: str, overrides: dict) -> str:
    """The folder under ``RUN/eval/`` of an evaluation: the env id, and on a user's
    network other than the run's own ``<env id>@<network file stem>`` (a transfer)."""
    if env_spec(env_id).family != "sumo-intersection":
        return env_id
    net = overrides.get("net_file", "")
    own = run_config["overrides"].get("net_file", "") if run_config["env_id"] == env_id else None
    if own is not None and os.path.abspath(net) == os.path.abspath(own):
        return env_id
    return f"{env_id}@{Path(net).name.split('.')[0]}"


def _open_env(run_config: dict, env_id: str | None, overrides: dict | None, num_envs: int):
    env_id = env_id or run_config["env_id"]
    if overrides is None:
        # The run's own env overrides apply only to the env it was trained on.
        overrides = run_config["overrides"] if env_id == run_config["env_id"] else {}
    if env_spec(env_id).family in SUMO_FAMILIES and "ssm" not in overrides:
        overrides = {**overrides, "ssm": True}  # near misses are part of every SUMO evaluation
    overrides = env_spec(env_id).resolved(overrides)
    env = make_batch_env(env_id, num_envs=num_envs, **overrides)
    try:
        _check_compatible(env, run_config, env_id)
    except ValueError:
        env.close()
        raise
    return env, env_id, overrides


def collect_attention(
    run_dir: str | Path, env_id: str | None = None, episodes: int = 10, seed: int = 0, greedy: bool = True,
    checkpoint: str = "best", overrides: dict[str, Any] | None = None, num_envs: int = 16,
) -> dict[str, np.ndarray]:
    """Per-step attention weights of a run's model over ``episodes`` episodes.

    Returns:
        ``attention`` [E, T, N(listener), N(speaker)] float32 (all 0 for models
        without attention and after an episode's end), ``alive`` [E, T, N] bool
        (slots alive at each step), ``cells`` [E, T, N, 2] grid cell of each
        slot, ``length`` [E] episode lengths and ``seed`` [E] env seed of each episode.
    """
    episodes = check_int("episodes", episodes, 1)
    model, run_config = load_model(run_dir, checkpoint)
    env, _, _ = _open_env(run_config, env_id, overrides, min(check_int("num_envs", num_envs, 1), episodes))
    try:
        played = play_episodes(model, env, episodes, check_int("seed", seed, 0), greedy, record_attention=True)
    finally:
        env.close()
    return {"attention": played["attention"], "alive": played["alive"], "length": played["length"],
            "cells": played["cells"],
            "seed": np.arange(seed, seed + episodes, dtype=np.int64)}


def _columns(rows: list[dict]) -> list[str]:
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    return columns


def write_episode_tables(out_dir: str | Path, rows: list[dict], extras: list[dict]) -> list[Path]:
    """Write ``episodes.csv`` and one CSV per list-valued extra (``collisions.csv`` for collision events).

    Args:
        out_dir: ``RUN_DIR/eval/<env_id>``.
        rows: one dict per episode (``episode``, ``seed``, metrics).
        extras: per episode, the other keys of its env infos (lists gathered
            over the episode's steps); a key whose value is a list of dicts
            becomes a table with one row per item and an ``episode`` column
            (an item's own ``episode`` is renamed ``env_episode``). Empty tables
            are not written, and an earlier evaluation's table of that key is
            removed, so the folder describes one evaluation only.

    Returns:
        The paths written.
    """
    out_dir = Path(out_dir)
    runs.atomic_write_csv(out_dir / "episodes.csv", rows, _columns(rows))
    written = [out_dir / "episodes.csv"]
    for key in sorted({k for e in extras for k, v in e.items() if isinstance(v, list)}):
        # "episode" is the evaluation episode (as in episodes.csv); an env's own
        # episode counter in an event is kept as "env_episode".
        events = [{"episode": rows[i]["episode"], **{("env_episode" if k == "episode" else k): v for k, v in ev.items()}}
                  for i, e in enumerate(extras) for ev in e.get(key, []) if isinstance(ev, dict)]
        path = out_dir / ("collisions.csv" if key == COLLISION_EVENTS else f"{key}.csv")
        if events:
            runs.atomic_write_csv(path, events, _columns(events))
            written.append(path)
        else:  # no event this time: a table left by an earlier evaluation must not stay
            path.unlink(missing_ok=True)
    return written


def _stats(rows: list[dict]) -> dict[str, dict[str, float | None]]:
    """Mean and std of each metric over the episodes that have a value for it (a
    metric undefined in an episode, such as ``travel_steps`` when no car completed,
    is NaN there); ``None`` where no episode has one (summary.json stays strict JSON)."""
    keys = [k for k in rows[0] if k not in ("episode", "seed")]
    out = {}
    for k in keys:
        values = np.array([float(r[k]) for r in rows if r.get(k) is not None], dtype=np.float64)
        values = values[np.isfinite(values)]
        out[k] = ({"mean": float(values.mean()), "std": float(values.std())} if values.size
                  else {"mean": None, "std": None})
    return out


def evaluate(
    run_dir: str | Path, env_id: str | None = None, episodes: int = 100, seed: int = 0, greedy: bool = False,
    checkpoint: str = "best", overrides: dict[str, Any] | None = None, num_envs: int = 50,
    save_attention: bool = True,
) -> dict[str, Any]:
    """Evaluate a run and write ``RUN_DIR/eval/<env_id>/`` (see module docstring).

    Args:
        run_dir: a run folder written by :func:`imanet_sumo.train.train`.
        env_id: env to play (default: the run's); same observation size needed.
        episodes: number of episodes.
        seed: env seed of episode 0 (episode i gets ``seed + i``).
        greedy: take the most likely action instead of sampling.
        checkpoint: ``best`` or ``last``.
        overrides: env overrides (default: the run's, when ``env_id`` is the run's env).
        num_envs: envs stepped together.
        save_attention: also write ``attention.npz`` when the model has attention.

    Returns:
        The summary dict written to ``summary.json`` (with ``"extras"``, the per
        episode extra info, added but not written there).

    Raises:
        FileNotFoundError: not a run folder, or no such checkpoint.
        ValueError: unknown env, different observation size or action count.
    """
    episodes = check_int("episodes", episodes, 1)
    seed = check_int("seed", seed, 0)
    model, run_config = load_model(run_dir, checkpoint)
    env, env_id, overrides = _open_env(run_config, env_id, overrides, min(check_int("num_envs", num_envs, 1), episodes))
    try:
        played = play_episodes(model, env, episodes, seed, greedy, record_attention=save_attention)
    finally:
        env.close()
    rows = [{"episode": i, "seed": seed + i, **m} for i, m in enumerate(played["metrics"])]
    summary = {
        "run_dir": str(run_dir), "env_id": env_id, "trained_on": run_config["env_id"], "agent": run_config["agent"],
        "overrides": overrides, "episodes": episodes, "seed": seed, "greedy": greedy, "checkpoint": checkpoint,
        "checkpoint_epoch": int(runs.load_checkpoint(run_dir, checkpoint)["epoch"]), "metrics": _stats(rows),
    }
    out_dir = Path(run_dir) / "eval" / eval_folder_name(run_config, env_id, overrides)
    if out_dir.name != env_id:
        summary["folder"] = out_dir.name  # a transfer to another network
    with runs.replaced_folder(out_dir) as fresh:
        # Every file goes into a fresh folder that replaces the old one in one rename:
        # an interrupted evaluation leaves the previous one whole, never a mix of both.
        write_episode_tables(fresh, rows, played["extras"])
        if overrides.get("ssm") and not (fresh / "conflicts.csv").exists():
            # The device was on and saw no near miss: an empty table, not a missing one.
            from imanet_sumo.sumo_physics import CONFLICT_KEYS

            runs.atomic_write_csv(fresh / "conflicts.csv", [], ["episode", "env_episode", *CONFLICT_KEYS[1:]])
        if save_attention and run_config["agent"] == "imanet":
            buf = io.BytesIO()
            # Junction cells let analysis find the junctions from the level's layout;
            # other tasks give positions (grid cells, or SUMO metres on a user's network).
            where = "cells" if env_spec(env_id).family in JUNCTION_FAMILIES else "positions"
            np.savez_compressed(buf, attention=played["attention"], alive=played["alive"], length=played["length"],
                                seed=np.arange(seed, seed + episodes, dtype=np.int64), **{where: played["cells"]})
            runs.atomic_write_bytes(fresh / "attention.npz", buf.getvalue())
        runs.atomic_write_json(fresh / "summary.json", summary)
    return {**summary, "extras": played["extras"]}
