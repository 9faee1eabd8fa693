"""Evaluation of a trained run: per-episode metrics, summary, attention, collision events.

``evaluate`` plays ``episodes`` episodes with the run's model and writes
``RUN_DIR/eval/<env_id>/`` for the best checkpoint, ``RUN_DIR/eval-last/<env_id>/``
for the last (:func:`imanet_sumo.runs.evaluation_dir`; the best checkpoint is the
maximum over many noisy epochs, so the last one beside it shows what training
holds at its end, a collapse after the best epoch included):

- ``episodes.csv``: one row per episode (``episode, seed`` then every metric the
  env reports), episode i played on env seed ``seed + i``;
- ``episodes_greedy.csv``: the same episodes (same env seeds) replayed with the
  most likely action of every agent, beside the sampled ones (unless asked not to);
- ``summary.json``: mean and std of every metric (``metrics``; ``greedy_metrics``
  for the replay), and what was evaluated (``greedy``: whether ``metrics`` are greedy);
- ``collisions.csv``: one row per collision event, where the env reports them in
  ``infos[b]["collision_events"]`` (the SUMO junctions); other list-valued extras
  go to ``<key>.csv``, among them ``conflicts.csv``: one row per SSM conflict
  (SUMO envs are evaluated with their SSM device on, ``ssm=True``, unless the
  overrides say otherwise);
- ``attention.npz``: IMANet's attention weights of every step (see
  :func:`collect_attention`).

A policy may be evaluated on another env id with the same observation size and
action count (grid policy on a SUMO junction); any other size is refused.

The standard evaluation plays the run's own task (:func:`standard_overrides`); env
overrides given to :func:`evaluate` change it, and an evaluation that differs from
the standard one in any env parameter gets a folder of its own,
``eval/<env_id>+<key>=<value>...`` (:func:`eval_folder_name`), so it never replaces
the standard evaluation and tables keep it apart. So does an evaluation with greedy
actions only (``greedy=True``, ``eval/<env_id>+greedy/``): its ``episodes.csv`` holds
greedy episodes, which tables must not read as the sampled ones of the standard folder
(the standard evaluation has its greedy replay beside it anyway). A transfer to
another network goes to ``eval/<env_id>@<network>``, tagged where its task differs from
the run's own task carried there (``@star5+p_arrive=0.12``); a second network file of
one name gets a hash of its bytes after the name (:func:`_apart_from_namesakes`).

An evaluation replaces the one in its folder. With ``replace=False`` (the command
line's default) it refuses (:class:`EvaluationKept`) to replace one of the same
checkpoint that it would lose something of: other episodes or another seed, or a
greedy replay or attention weights it would not write (:func:`lost_by_replacing`);
one of a checkpoint that has moved on since is stale and is replaced. Sweeps
replace (their file's settings are the ones they keep current).
"""

from __future__ import annotations

import filecmp
import hashlib
import io
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gridworld.core import check_int
from imanet_sumo import runs
from imanet_sumo.agents import BaseAgent
from imanet_sumo.registry import JUNCTION_FAMILIES, SUMO_FAMILIES, env_spec, make_batch_env
from imanet_sumo.train import derive_seed, load_model, load_model_and_epoch, run_round

#: The per-episode extra whose events go to ``collisions.csv``.
COLLISION_EVENTS = "collision_events"


class EvaluationKept(FileExistsError):
    """An evaluation that ``replace=False`` keeps: the message says what would have been lost."""


def _check_compatible(env, run_config: dict, env_id: str, played: dict) -> None:
    """The env (playing ``played``, its resolved overrides) fits the run's model, or a ValueError."""
    if env.obs_dim != run_config["obs_dim"]:
        hint = ""
        if env_spec(env_id).family == "sumo-intersection":
            trained = {k: run_config["overrides"].get(k, env_spec(run_config["env_id"]).parameters().get(k))
                       for k in ("n_max", "k")}
            hint = (f"; on sumo-intersection the size is n_max + 3 + 6 k + 2, so give the run's "
                    f"--set n_max={trained['n_max']} --set k={trained['k']}")
        else:
            now, then = (bool(o.get("obs_speed")) for o in (played, run_config.get("overrides") or {}))
            if now != then and "obs_speed" not in env_spec(env_id).parameters():
                hint = " (it was trained with obs_speed, and this env has no speeds to observe)"
            elif now != then:  # the speed features change the size
                hint = f" (obs_speed={str(now).lower()} here, {str(then).lower()} in training)"
        raise ValueError(
            f"{env_id} has observation size {env.obs_dim} but the run was trained on "
            f"{run_config['env_id']} with observation size {run_config['obs_dim']}{hint}"
        )
    if env.n_actions != run_config["n_actions"]:
        raise ValueError(
            f"{env_id} has {env.n_actions} actions but the run was trained on "
            f"{run_config['env_id']} with {run_config['n_actions']} actions"
        )


def play_episodes(
    model: BaseAgent, env, episodes: int, seed: int, greedy: bool, record_attention: bool = False,
    record_to: str | Path | None = None,
) -> dict[str, Any]:
    """Play ``episodes`` episodes, ``env.num_envs`` at a time, without gradients.

    Episode i is played on env seed ``seed + i`` whatever the batch size (env b of
    a batch seeded s is env seed s + b). Sampled actions come from a generator
    seeded from ``seed`` and the batch index.

    Args:
        record_to: with ``record_attention``, a folder in which the recorded
            arrays are kept as ``.npy`` files written batch by batch (memory
            flat in the number of episodes); None keeps them in memory.

    Returns:
        ``metrics``: list of per-episode metric dicts; ``extras``: list of the
        other keys of each episode's final info; and with ``record_attention``
        ``attention`` [E, T, N, N] float32 (0 after an episode ends or where the
        model has none), ``alive`` [E, T, N] bool, ``cells`` [E, T, N, 2] int
        (grid cell of each slot, :meth:`BatchCore.agent_cells`; on a network
        without a grid float (x, y) metres, :meth:`BatchCore.agent_positions`),
        ``length`` [E] int; with ``record_to`` the first three are the paths of
        ``attention.npy``, ``alive.npy`` and ``cells.npy`` there.
    """
    batch, n_agents, t_max = env.num_envs, env.n_agents, env.max_steps
    metrics: list[dict] = []
    extras: list[dict] = []
    # Where each car is: a grid cell (row, col), or (x, y) metres on a network without a grid.
    gridless = env.agent_cells() is None and env.agent_positions() is not None
    if record_attention:  # the whole evaluation's records, filled batch by batch
        shapes = {"attention": ((episodes, t_max, n_agents, n_agents), np.float32),
                  "alive": ((episodes, t_max, n_agents), np.bool_),
                  "cells": ((episodes, t_max, n_agents, 2), np.float64 if gridless else np.int64)}
        if record_to is None:
            rec = {k: np.zeros(shape, dtype=dt) for k, (shape, dt) in shapes.items()}
        else:
            rec = {k: _NpyAppender(Path(record_to) / f"{k}.npy", shape, dt) for k, (shape, dt) in shapes.items()}
    for k in range(math.ceil(episodes / batch)):
        first = k * batch
        take = min(batch, episodes - first)  # the last batch may play more episodes than are kept
        if record_attention:
            attention = np.zeros((batch, t_max, n_agents, n_agents), dtype=np.float32)
            alive_rec = np.zeros((batch, t_max, n_agents), dtype=bool)
            cells_rec = np.zeros((batch, t_max, n_agents, 2), dtype=shapes["cells"][1])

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
            for key, chunk in (("attention", attention), ("alive", alive_rec), ("cells", cells_rec)):
                if record_to is None:
                    rec[key][first:first + take] = chunk[:take]
                else:
                    rec[key].append(chunk[:take])
    out: dict[str, Any] = {"metrics": metrics[:episodes], "extras": extras[:episodes]}
    if record_attention:
        out.update({k: (r.close() if record_to is not None else r) for k, r in rec.items()})
        out["length"] = np.array([int(m["steps"]) for m in out["metrics"]], dtype=np.int64)
    return out


class _NpyAppender:
    """An ``.npy`` file of a known shape written front to back, a block of rows at a time
    (plain writes: nothing stays mapped or held in memory)."""

    def __init__(self, path: Path, shape: tuple[int, ...], dtype) -> None:
        self.path, self.shape, self.dtype = Path(path), shape, np.dtype(dtype)
        self._fh = open(self.path, "wb")
        np.lib.format.write_array_header_2_0(self._fh, {"descr": np.lib.format.dtype_to_descr(self.dtype),
                                                       "fortran_order": False, "shape": shape})
        self.rows = 0

    def append(self, block: np.ndarray) -> None:
        self._fh.write(np.ascontiguousarray(block, dtype=self.dtype).tobytes())
        self.rows += len(block)

    def close(self) -> Path:
        self._fh.close()
        if self.rows != self.shape[0]:
            raise RuntimeError(f"{self.path}: {self.rows} rows written, {self.shape[0]} expected")
        return self.path


def _write_npz(path: Path, files: dict[str, Path], arrays: dict[str, np.ndarray]) -> None:
    """An ``.npz`` (what ``np.savez_compressed`` writes) of ``.npy`` files on disk and small
    arrays, streamed file by file into the archive, atomically."""
    import zipfile

    def entry(name: str) -> zipfile.ZipInfo:  # a fixed date, as numpy's own: the same data, the same bytes
        info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        return info

    def write(tmp: str) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for key, npy in files.items():
                with open(npy, "rb") as src, zf.open(entry(f"{key}.npy"), "w", force_zip64=True) as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
            for key, arr in arrays.items():
                buf = io.BytesIO()
                np.save(buf, arr, allow_pickle=False)
                zf.writestr(entry(f"{key}.npy"), buf.getvalue())

    runs.atomic_write(path, write)


#: Env parameters that change how an evaluation runs, not what it plays: they never name its folder.
UNTAGGED = ("backend", "gui", "batching", "net_dir")


def same_value(key: str, a: Any, b: Any) -> bool:
    """Whether two values of an env parameter are the same (file parameters as paths)."""
    if key.endswith("_file") and isinstance(a, str) and isinstance(b, str) and a and b:
        return os.path.abspath(a) == os.path.abspath(b)
    return a == b


def standard_overrides(run_config: dict, env_id: str, given: dict | None = None) -> dict[str, Any]:
    """The env overrides of a run's standard evaluation on ``env_id``: the run's own on
    its env; on another env the ones that env has, so the run's task (its ``p_arrive``,
    ``vision``, ``obs_speed``...) is played there too. Where ``given`` (overrides about
    to be applied on top) names another network, the run's routes are left out: routes
    belong to the network they were written for."""
    own = dict(run_config.get("overrides") or {})
    if env_id != run_config.get("env_id"):
        params = env_spec(env_id).parameters()
        own = {k: v for k, v in own.items() if k in params}
    if given and "net_file" in given and not same_value("net_file", given["net_file"], own.get("net_file", "")):
        own.pop("route_file", None)
    return own


def evaluation_overrides(run_config: dict, env_id: str, given: dict | None = None) -> dict[str, Any]:
    """What an evaluation with ``given`` env overrides plays: the standard task with
    ``given`` applied on top, and on SUMO the SSM device on unless either says otherwise."""
    given = dict(given or {})
    overrides = {**standard_overrides(run_config, env_id, given), **given}
    if env_spec(env_id).family in SUMO_FAMILIES and "ssm" not in overrides:
        overrides["ssm"] = True  # near misses are part of every SUMO evaluation
    return overrides


def eval_folder_name(run_config: dict, env_id: str, overrides: dict, greedy: bool = False) -> str:
    """The folder under ``RUN/eval/`` of an evaluation with these (resolved) env overrides:
    the env id (on a user's network other than the run's own ``<env id>@<network file stem>``,
    a transfer), then ``+key=value`` for each env parameter whose value differs from the
    standard evaluation's (:func:`evaluation_overrides` with none given, or for a transfer
    with that network given, else the env's default), so an evaluation of another task
    never replaces the standard one. ``greedy`` (greedy actions only) adds
    :data:`imanet_sumo.runs.GREEDY_TAG`."""
    return _task_folder_name(run_config, env_id, overrides) + (runs.GREEDY_TAG if greedy else "")


def _task_folder_name(run_config: dict, env_id: str, overrides: dict) -> str:
    spec = env_spec(env_id)
    standard = evaluation_overrides(run_config, env_id)
    defaults = spec.parameters()
    prefix = env_id
    if spec.family == "sumo-intersection":
        net = overrides.get("net_file", "")
        if not same_value("net_file", net, standard.get("net_file", "")):
            # A transfer: the network names it, and the tags say how its task differs from
            # the run's own task carried there (routes stay home: they belong to the run's network).
            # ('+' starts a tag in a folder name: a network's own may not.)
            prefix = f"{env_id}@{runs.network_name(net).replace('+', '-')}"
            standard = evaluation_overrides(run_config, env_id, {"net_file": net})
    changed = {k: v for k, v in overrides.items()
               if k not in UNTAGGED and k != "net_file" and not same_value(k, v, standard.get(k, defaults.get(k)))}
    return prefix + runs.override_tag(changed, canonical=True)


def _apart_from_namesakes(eval_root: Path, run_config: dict, name: str, net_file: str) -> str:
    """``name`` (``<env id>@<network>[+tags]``, a transfer) with a hash of the network file's
    bytes after the network's name where another network of that name has a folder here
    already, or where the name is that of the run's own network: two files of one name
    never share a folder, nor pass for the run's own network. Other folders are unchanged."""
    if "@" not in name:
        return name
    env_id, _, rest = name.partition("@")
    stem, plus, tags = rest.partition("+")
    own = (run_config.get("overrides") or {}).get("net_file", "")
    folders = eval_root.iterdir() if eval_root.is_dir() else ()
    others = [runs.evaluated_net_file(folder) for folder in folders
              if folder.name == f"{env_id}@{stem}" or folder.name.startswith(f"{env_id}@{stem}+")]
    clash = any(not _same_network(o, net_file) for o in others)
    if not os.path.isfile(net_file):
        return name  # the env names the missing file when it opens
    if clash or (own and runs.network_name(own).replace("+", "-") == stem and not _same_network(own, net_file)):
        with open(net_file, "rb") as fh:
            stem = f"{stem}-{hashlib.sha1(fh.read()).hexdigest()[:6]}"
    return f"{env_id}@{stem}{plus}{tags}"


def _same_network(recorded: str | None, net: str) -> bool:
    """Whether a recorded network is ``net``: the same path, the same bytes, or a path
    gone from this machine (a results folder moved here: the name is all there is)."""
    if recorded is None or os.path.abspath(recorded) == os.path.abspath(net) or not os.path.isfile(recorded):
        return True
    return os.path.isfile(net) and filecmp.cmp(recorded, net, shallow=False)


def _task(run_config: dict, env_id: str | None, overrides: dict | None) -> tuple[str, dict[str, Any]]:
    """The env id and the resolved env overrides an evaluation plays."""
    env_id = env_id or run_config["env_id"]
    return env_id, env_spec(env_id).resolved(evaluation_overrides(run_config, env_id, overrides))


def _target(run_dir, run_config: dict, env_id: str, resolved: dict, checkpoint: str, greedy: bool) -> Path:
    """The folder an evaluation of this task writes."""
    name = _apart_from_namesakes(runs.evaluation_dir(run_dir, "", checkpoint), run_config,
                                 eval_folder_name(run_config, env_id, resolved, greedy), resolved.get("net_file", ""))
    return runs.evaluation_dir(run_dir, name, checkpoint)


def evaluation_target(run_dir: str | Path, env_id: str | None = None, checkpoint: str = "best", greedy: bool = False,
                      overrides: dict[str, Any] | None = None) -> Path:
    """The folder :func:`evaluate` with these arguments writes, found without playing."""
    run_config = runs.load_config(run_dir)
    env_id, resolved = _task(run_config, env_id, overrides)
    return _target(run_dir, run_config, env_id, resolved, checkpoint, greedy)


def lost_by_replacing(folder: Path, checkpoint_epoch: int, episodes: int, seed: int, greedy: bool,
                      greedy_replay: bool, save_attention: bool) -> str | None:
    """What an evaluation written to ``folder`` would lose of the one there, in words, or
    None: nothing there, one of another checkpoint epoch (stale), or one of the same
    episodes and seed that this one writes all of again (``save_attention``: whether it
    writes attention weights)."""
    old = runs.read_summary(folder)
    try:
        then, old_episodes, old_seed = int(old["checkpoint_epoch"]), int(old["episodes"]), int(old["seed"])
    except (KeyError, TypeError, ValueError):
        return None  # nothing there, or a summary that does not say what it evaluated
    if then != checkpoint_epoch:
        return None
    lost = []
    if (old_episodes, old_seed) != (episodes, seed):
        lost.append(f"its {old_episodes} episodes from seed {old_seed} (this one: {episodes} from seed {seed})")
    if "greedy_metrics" in old and not (greedy_replay and not greedy):
        lost.append("its greedy replay (episodes_greedy.csv)")
    if (folder / runs.ATTENTION_FILE).is_file() and not save_attention:
        lost.append(f"its attention weights ({runs.ATTENTION_FILE})")
    if not lost:
        return None
    return (f"{folder} holds an evaluation of this checkpoint (epoch {then}); this one would replace "
            + " and ".join(lost))


def has_greedy_replay(folder: Path) -> bool:
    """Whether the evaluation in ``folder`` kept a greedy replay of its episodes."""
    return "greedy_metrics" in runs.read_summary(folder)



def _open_env(run_config: dict, env_id: str | None, overrides: dict | None, num_envs: int):
    """The env of an evaluation's task, checked against the run's model: (env, env id, resolved overrides)."""
    return _make_env(run_config, *_task(run_config, env_id, overrides), num_envs)


def _make_env(run_config: dict, env_id: str, overrides: dict, num_envs: int):
    env = make_batch_env(env_id, num_envs=num_envs, **overrides)
    try:
        _check_compatible(env, run_config, env_id, overrides)
    except ValueError:
        env.close()
        raise
    return env, env_id, overrides


def collect_attention(
    run_dir: str | Path, env_id: str | None = None, episodes: int = 10, seed: int = 0, greedy: bool = True,
    checkpoint: str = "best", overrides: dict[str, Any] | None = None, num_envs: int = 16,
) -> dict[str, np.ndarray]:
    """Per-step attention weights of a run's model over ``episodes`` episodes, played
    as :func:`evaluate` plays them (``overrides`` change the run's own task).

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


#: The keyword options of :func:`evaluate` besides the run and the env (a sweep's ``[evaluate]`` table).
OPTIONS = ("episodes", "seed", "greedy", "checkpoint", "num_envs", "save_attention", "greedy_replay")
CHECKPOINTS = tuple(runs.EVAL_DIRS)  # best, last: the checkpoints an evaluation may be of


def check_options(**options: Any) -> None:
    """Check keyword options of :func:`evaluate` (any of :data:`OPTIONS`); a ValueError names a bad one."""
    for key in options:
        if key not in OPTIONS:
            raise ValueError(f"unknown option {key!r}; evaluate takes: {', '.join(OPTIONS)}")
    for key, low in (("episodes", 1), ("seed", 0), ("num_envs", 1)):
        if key in options:
            check_int(key, options[key], low)
    for key in ("greedy", "save_attention", "greedy_replay"):
        if key in options and not isinstance(options[key], bool):
            raise ValueError(f"{key}={options[key]!r}: must be true or false")
    if "checkpoint" in options and options["checkpoint"] not in CHECKPOINTS:
        raise ValueError(f"checkpoint={options['checkpoint']!r}: must be one of {', '.join(CHECKPOINTS)}")


def evaluate(
    run_dir: str | Path, env_id: str | None = None, episodes: int = 100, seed: int = 0, greedy: bool = False,
    checkpoint: str = "best", overrides: dict[str, Any] | None = None, num_envs: int = 50,
    save_attention: bool = True, greedy_replay: bool = True, replace: bool = True,
) -> dict[str, Any]:
    """Evaluate a run and write ``RUN_DIR/eval/<env_id>/`` (``eval-last/`` for the last
    checkpoint; see module docstring).

    Args:
        run_dir: a run folder written by :func:`imanet_sumo.train.train`.
        env_id: env to play (default: the run's); same observation size needed.
        episodes: number of episodes.
        seed: env seed of episode 0 (episode i gets ``seed + i``).
        greedy: take the most likely action instead of sampling; the evaluation
            goes to ``eval/<env_id>+greedy/``, beside the standard (sampled) one.
        checkpoint: ``best`` or ``last``; each has its own evaluation folder.
        overrides: env overrides that change the standard evaluation's
            (:func:`standard_overrides`); the evaluation then goes to a folder of its own.
        num_envs: envs stepped together.
        save_attention: also write ``attention.npz`` when the model has attention.
        greedy_replay: with sampled actions, also replay the same episodes
            greedily (``episodes_greedy.csv``, ``greedy_metrics``): a policy's
            sampled and most-likely behaviour can differ a lot.
        replace: replace whatever evaluation the folder holds; False refuses to
            replace one of this checkpoint that :func:`lost_by_replacing` names.

    Returns:
        The summary dict written to ``summary.json`` (with ``"extras"``, the per
        episode extra info, added but not written there).

    Raises:
        FileNotFoundError: not a run folder, or no such checkpoint.
        ValueError: unknown env, different observation size or action count.
        EvaluationKept: ``replace=False`` and the folder holds an evaluation it would lose.
    """
    check_options(episodes=episodes, seed=seed, greedy=greedy, checkpoint=checkpoint, num_envs=num_envs,
                  save_attention=save_attention, greedy_replay=greedy_replay)
    model, run_config, checkpoint_epoch = load_model_and_epoch(run_dir, checkpoint)
    save_attention = save_attention and model.has_attention  # only models that attend have weights to keep
    env_id, overrides = _task(run_config, env_id, overrides)
    out_dir = _target(run_dir, run_config, env_id, overrides, checkpoint, greedy)
    lost = None if replace else lost_by_replacing(out_dir, checkpoint_epoch, episodes, seed, greedy, greedy_replay,
                                                  save_attention)
    if lost:
        raise EvaluationKept(lost)
    env, env_id, overrides = _make_env(run_config, env_id, overrides, min(num_envs, episodes))
    with runs.replaced_folder(out_dir) as fresh:
        # Every file goes into a fresh folder that replaces the old one in one rename:
        # an interrupted evaluation leaves the previous one whole, never a mix of both.
        records = fresh / ".records"  # attention written batch by batch, not held in memory
        if save_attention:
            records.mkdir()
        try:
            played = play_episodes(model, env, episodes, seed, greedy, record_attention=save_attention,
                                   record_to=records if save_attention else None)
            replay = play_episodes(model, env, episodes, seed, True) if greedy_replay and not greedy else None
        finally:
            env.close()
        summary = _write_evaluation(fresh, out_dir.name, run_dir, run_config, env_id, overrides, episodes, seed,
                                    greedy, checkpoint, checkpoint_epoch, played, save_attention, replay)
        if save_attention:
            shutil.rmtree(records)
    return {**summary, "extras": played["extras"]}


def _write_evaluation(fresh: Path, folder: str, run_dir, run_config, env_id, overrides, episodes, seed, greedy,
                      checkpoint, checkpoint_epoch, played, save_attention, replay=None) -> dict[str, Any]:
    """Write an evaluation's files into ``fresh`` (the folder that becomes ``eval/<folder>``)."""
    rows = [{"episode": i, "seed": seed + i, **m} for i, m in enumerate(played["metrics"])]
    greedy_rows = None if replay is None else [
        {"episode": i, "seed": seed + i, **m} for i, m in enumerate(replay["metrics"])]
    summary = {
        "run_dir": str(run_dir), "env_id": env_id, "trained_on": run_config["env_id"], "agent": run_config["agent"],
        "overrides": overrides, "episodes": episodes, "seed": seed, "greedy": greedy, "checkpoint": checkpoint,
        "checkpoint_epoch": checkpoint_epoch, "metrics": _stats(rows),
    }
    if greedy_rows is not None:
        summary["greedy_metrics"] = _stats(greedy_rows)
        runs.atomic_write_csv(fresh / runs.GREEDY_EPISODES_FILE, greedy_rows, _columns(greedy_rows))
    if folder != env_id:
        summary["folder"] = folder  # a transfer to another network, or another task
    write_episode_tables(fresh, rows, played["extras"])
    if overrides.get("ssm") and not (fresh / "conflicts.csv").exists():
        # The device was on and saw no near miss: an empty table, not a missing one.
        from imanet_sumo.sumo_physics import CONFLICT_KEYS

        runs.atomic_write_csv(fresh / "conflicts.csv", [], ["episode", "env_episode", *CONFLICT_KEYS[1:]])
    if save_attention:
        # Junction cells let analysis find the junctions from the level's layout;
        # other tasks give positions (grid cells, or SUMO metres on a user's network).
        where = "cells" if env_spec(env_id).family in JUNCTION_FAMILIES else "positions"
        records = fresh / ".records"
        _write_npz(fresh / runs.ATTENTION_FILE,
                   {"attention": records / "attention.npy", "alive": records / "alive.npy",
                    where: records / "cells.npy"},
                   {"length": played["length"], "seed": np.arange(seed, seed + episodes, dtype=np.int64)})
    runs.atomic_write_json(fresh / "summary.json", summary)
    return summary
