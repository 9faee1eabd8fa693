"""Policy-gradient training of NC, CommNet and IMANet on the batched envs.

The loop reads top to bottom: for each epoch, ``updates_per_epoch`` times,
collect at least ``batch_size`` env steps of whole episodes with B envs stepped
together (one model forward per time step for every env and agent), turn the
rewards into per-slot returns, and take one RMSProp step on REINFORCE with a
learned value baseline (paper eqs. 13-15, as in CommNet and IC3Net):

    loss = policy_loss + value_coef * value_loss - entropy_coef * entropy

Determinism and resume: the env seed and the action-sampling generator of every
rollout are derived from (run seed, epoch, update, round), and model, optimizer
and torch RNG state are checkpointed atomically after every epoch, so a run that
is stopped and resumed ends with the same progress.csv (apart from wall_time)
and weights as one that never stopped. Ctrl-C loses at most the unfinished epoch.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from gridworld.core import BatchCore, check_float, check_int
from imanet_sumo import returns as R
from imanet_sumo import runs
from imanet_sumo.agents import DEFAULT_REWARD_MODE, BaseAgent, agent_class, build_agent
from imanet_sumo.registry import env_spec, make_batch_env


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (each field is a ``--flag`` of ``imanet-sumo train``)."""

    epochs: int = field(default=1000, metadata={"help": "training epochs (paper: 1000)"})
    updates_per_epoch: int = field(default=10, metadata={"help": "weight updates per epoch (paper: 10)"})
    batch_size: int = field(default=500, metadata={"help": (
        "env steps collected per update, at least: rounds of whole episodes of B envs are played "
        "until this many env steps (steps of an unfinished env) are in")})
    num_envs: int = field(default=0, metadata={"help": (
        "envs B stepped together in a round; 0 picks ceil(batch_size / T_max)")})
    lr: float = field(default=0.001, metadata={"help": "RMSProp learning rate (paper: 0.001)"})
    rmsprop_alpha: float = field(default=0.97, metadata={"help": "RMSProp smoothing constant (IC3Net: 0.97)"})
    rmsprop_eps: float = field(default=1e-6, metadata={"help": "RMSProp epsilon (IC3Net: 1e-6)"})
    gamma: float = field(default=1.0, metadata={"help": "discount factor of the per-slot returns"})
    reward_mode: str = field(default="auto", metadata={"choices": ("auto", *R.REWARD_MODES), "help": (
        "individual (each slot's own reward), team (mean over live agents) or auto (team for "
        "commnet, individual otherwise)")})
    value_coef: float = field(default=0.01, metadata={"help": "weight of the value (baseline) loss"})
    entropy_coef: float = field(default=0.1, metadata={"help": (
        "weight of the entropy bonus (0.1 measured on grid-junction-easy: 0.03 and 0 collapse to "
        "always-forward)")})
    grad_clip: float = field(default=0.0, metadata={"help": (
        "clip the global gradient norm to this value; 0 turns clipping off")})
    normalize_advantages: bool = field(default=True, metadata={"help": (
        "normalise advantages over the live entries of each batch (mean 0, std 1), so the entropy "
        "weight means the same on every task")})
    threads: int = field(default=1, metadata={"help": "torch CPU threads (1 keeps runs bit-for-bit repeatable)"})

    def __post_init__(self) -> None:
        check_int("epochs", self.epochs, 1)
        check_int("updates_per_epoch", self.updates_per_epoch, 1)
        check_int("batch_size", self.batch_size, 1)
        check_int("num_envs", self.num_envs, 0)
        check_int("threads", self.threads, 1)
        check_float("lr", self.lr, 1e-12, 10.0)
        check_float("rmsprop_alpha", self.rmsprop_alpha, 0.0, 1.0)
        check_float("rmsprop_eps", self.rmsprop_eps, 0.0, 1.0)
        check_float("gamma", self.gamma, 0.0, 1.0)
        check_float("value_coef", self.value_coef, 0.0, 1e6)
        check_float("entropy_coef", self.entropy_coef, 0.0, 1e6)
        check_float("grad_clip", self.grad_clip, 0.0, 1e12)
        if self.reward_mode not in ("auto", *R.REWARD_MODES):
            raise ValueError(f"reward_mode={self.reward_mode!r}: must be auto, individual or team")
        if not isinstance(self.normalize_advantages, bool):
            raise ValueError(f"normalize_advantages={self.normalize_advantages!r}: must be true or false")


def field_docs(cls: type) -> dict[str, str]:
    """The help text of each field of dataclass ``cls`` (its ``metadata["help"]``), by name."""
    return {f.name: f.metadata["help"] for f in fields(cls) if "help" in f.metadata}


def derive_seed(*words: int) -> int:
    """A 62-bit seed from a tuple of non-negative ints (e.g. run seed, epoch, update, round).

    Seeds of distinct tuples are unrelated, so the ``seed + b`` streams of one
    rollout's envs practically never overlap another rollout's.
    """
    state = np.random.SeedSequence([int(w) for w in words]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 30 ^ int(state[1])) % (2**62)


def resolve_reward_mode(mode: str, agent: str) -> str:
    """``auto`` becomes the agent's default reward mode (team for CommNet)."""
    return DEFAULT_REWARD_MODE[agent] if mode == "auto" else mode


# ----------------------------------------------------------------- rollouts


@dataclass
class Rollout:
    """One round of whole episodes of B envs; tensors are [T, B, N]."""

    log_probs: torch.Tensor
    entropy: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    alive: torch.Tensor
    env_steps: int
    episodes: list[dict[str, Any]]


def select_actions(logits: torch.Tensor, greedy: bool, generator: torch.Generator | None) -> torch.Tensor:
    """Actions [B, N] from logits [B, N, A]: argmax if ``greedy``, else sampled with ``generator``."""
    if greedy:
        return logits.argmax(-1)
    probs = torch.softmax(logits.detach(), -1).reshape(-1, logits.shape[-1])
    return torch.multinomial(probs, 1, generator=generator).view(logits.shape[:-1])


def run_round(
    model: BaseAgent,
    env: BatchCore,
    env_seed: int,
    generator: torch.Generator | None,
    greedy: bool = False,
    timers: dict[str, float] | None = None,
    on_step: Callable[[int, dict[str, Any], np.ndarray], None] | None = None,
) -> Rollout:
    """Play one episode in each of the B envs (seeded ``env_seed``) with ``model``.

    Gradients flow through the recorded log-probabilities and values (wrap in
    ``torch.no_grad()`` for evaluation).

    Args:
        model: the agent.
        env: batch core, reset here with ``env_seed`` (env b gets ``env_seed + b``).
        env_seed: seed of the round.
        generator: torch generator for action sampling (unused when greedy).
        greedy: take the most likely action instead of sampling.
        timers: if given, seconds spent in ``env`` and ``forward`` are added to it.
        on_step: called after each forward with (t, info, alive) (e.g. to
            record attention).

    Returns:
        The rollout; ``episodes[b]`` is env b's metrics dict, with the other
        keys the env put in ``infos[b]`` under ``"extra"`` (list values, such as
        per-step event lists, concatenated over the episode; others as last seen).
    """
    tick = time.perf_counter()
    obs, alive = env.reset(seed=env_seed)
    if timers is not None:
        timers["env"] = timers.get("env", 0.0) + time.perf_counter() - tick
    batch, n_agents = alive.shape
    state = model.initial_state(batch, n_agents)
    done = np.zeros(batch, dtype=bool)
    logps, ents, vals, rews, alives = [], [], [], [], []
    episodes: list[dict[str, Any] | None] = [None] * batch
    extras: list[dict[str, Any]] = [{} for _ in range(batch)]
    env_steps = 0
    for t in range(env.max_steps):
        tick = time.perf_counter()
        alive_t = torch.from_numpy(np.asarray(alive, dtype=bool))
        logits, value, state, info = model(torch.from_numpy(np.asarray(obs, dtype=np.float32)), state, alive_t)
        actions = select_actions(logits, greedy, generator)
        log_all = torch.log_softmax(logits, -1)
        logps.append(log_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1))
        ents.append(-(log_all.exp() * log_all).sum(-1))
        vals.append(value)
        alives.append(alive_t)
        if on_step is not None:
            on_step(t, info, np.asarray(alive, dtype=bool))
        mid = time.perf_counter()
        env_steps += int((~done).sum())
        res = env.step(actions.numpy().astype(np.int64))
        if timers is not None:
            now = time.perf_counter()
            timers["forward"] = timers.get("forward", 0.0) + mid - tick
            timers["env"] = timers.get("env", 0.0) + now - mid
        rews.append(torch.from_numpy(np.asarray(res.rewards, dtype=np.float32)))
        for b, env_info in enumerate(res.infos):
            if episodes[b] is not None:
                continue
            for key, value in env_info.items():
                if key in ("metrics", "terminated"):
                    continue
                # Per-step event lists (SUMO collision events) add up over the
                # episode; any other value keeps its latest state.
                if isinstance(value, list):
                    extras[b].setdefault(key, []).extend(value)
                else:
                    extras[b][key] = value
            if "metrics" in env_info:
                episodes[b] = {**env_info["metrics"], "extra": extras[b]}
        obs, alive, done = res.obs, res.alive, np.asarray(res.done, dtype=bool)
        if done.all():
            break
    if any(e is None for e in episodes):
        raise RuntimeError(f"env did not finish within max_steps={env.max_steps}")
    return Rollout(
        torch.stack(logps), torch.stack(ents), torch.stack(vals), torch.stack(rews), torch.stack(alives),
        env_steps, episodes,  # type: ignore[arg-type]
    )


def update_losses(
    rollouts: list[Rollout], config: TrainConfig, reward_mode: str
) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss of one update over its rounds, and its parts as floats."""
    flat: dict[str, list[torch.Tensor]] = {k: [] for k in ("logp", "ent", "val", "ret", "alive")}
    for ro in rollouts:
        rewards = R.team_rewards(ro.rewards, ro.alive) if reward_mode == "team" else ro.rewards
        flat["ret"].append(R.discounted_returns(rewards, ro.alive, config.gamma).reshape(-1))
        flat["logp"].append(ro.log_probs.reshape(-1))
        flat["ent"].append(ro.entropy.reshape(-1))
        flat["val"].append(ro.values.reshape(-1))
        flat["alive"].append(ro.alive.reshape(-1))
    logp, ent, val, ret, alive = (torch.cat(flat[k]) for k in ("logp", "ent", "val", "ret", "alive"))
    adv = R.advantages(ret, val, alive, normalize=config.normalize_advantages)
    p_loss = R.policy_loss(logp, adv, alive)
    v_loss = R.value_loss(val, ret, alive)
    entropy = R.masked_mean(ent, alive)
    loss = p_loss + config.value_coef * v_loss - config.entropy_coef * entropy
    return loss, {"policy_loss": p_loss.item(), "value_loss": v_loss.item(), "entropy": entropy.item()}


def collect_batch(
    model: BaseAgent, env: BatchCore, config: TrainConfig, seed: int, epoch: int, update: int,
    timers: dict[str, float] | None = None,
) -> list[Rollout]:
    """Rounds of whole episodes until ``config.batch_size`` env steps are collected."""
    generator = torch.Generator().manual_seed(derive_seed(seed, epoch, update, 1_000_003))
    rollouts: list[Rollout] = []
    steps = 0
    while steps < config.batch_size:
        ro = run_round(model, env, derive_seed(seed, epoch, update, len(rollouts)), generator, timers=timers)
        rollouts.append(ro)
        steps += ro.env_steps
    return rollouts


def num_envs_for(config: TrainConfig, max_steps: int) -> int:
    """B: ``config.num_envs``, or ceil(batch_size / T_max) when that is 0."""
    return config.num_envs or max(1, math.ceil(config.batch_size / max_steps))


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def epoch_row(epoch: int, episodes: list[dict], update_stats: list[dict], totals: dict[str, int], wall: float) -> dict:
    """One progress.csv row from the episodes and update statistics of an epoch."""
    has_coll = bool(episodes) and all("collisions" in e for e in episodes)
    return {
        "epoch": epoch,
        "env_steps": totals["env_steps"],
        "episodes": totals["episodes"],
        "success": _mean([float(e["success"]) for e in episodes]),
        "steps": _mean([float(e["steps"]) for e in episodes]),
        "reward": _mean([float(e["avg_reward"]) for e in episodes]),
        "collisions": _mean([float(e["collisions"]) for e in episodes]) if has_coll else None,
        "entropy": _mean([s["entropy"] for s in update_stats]),
        "policy_loss": _mean([s["policy_loss"] for s in update_stats]),
        "value_loss": _mean([s["value_loss"] for s in update_stats]),
        "wall_time": round(wall, 3),
    }


# ------------------------------------------------------------------ the run


def default_run_dir(env_id: str, agent: str, seed: int) -> Path:
    """``runs/<env_id>/<agent>-seed<seed>`` (relative to the working directory)."""
    return Path("runs") / env_id / f"{agent}-seed{seed}"


def _setup_torch(seed: int, threads: int) -> None:
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(seed)


def train(
    env_id: str,
    agent: str,
    *,
    seed: int = 0,
    out: str | Path | None = None,
    config: TrainConfig | None = None,
    model_options: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
    on_epoch: Callable[[int, dict], None] | None = None,
) -> Path:
    """Train ``agent`` on ``env_id`` into a new run folder and return its path.

    Args:
        env_id: a registered env id.
        agent: a key of :data:`imanet_sumo.agents.AGENTS`.
        seed: run seed (weights, env seeds, action sampling).
        out: run folder; default :func:`default_run_dir`. Must not exist or be empty.
        config: hyper-parameters; default :class:`TrainConfig`.
        model_options: model keywords, e.g. ``{"hidden_size": 128, "scale_scores": True}``.
        overrides: env parameter overrides (see ``imanet-sumo envs``).
        progress: show a tqdm bar.
        on_epoch: called with (epoch, progress row) after each saved epoch.

    Raises:
        ValueError: unknown env or agent, bad option.
        FileExistsError: the run folder exists and is not empty.
    """
    config = config or TrainConfig()
    overrides = dict(overrides or {})
    model_options = dict(model_options or {})
    check_int("seed", seed, 0)
    agent_class(agent)
    spec = env_spec(env_id)
    overrides = spec.resolved(overrides)
    max_steps = spec.config(**overrides).max_steps
    run_dir = Path(out) if out is not None else default_run_dir(env_id, agent, seed)
    runs.check_new_run_dir(run_dir)  # before any work, so a clash fails fast
    _setup_torch(seed, config.threads)
    env = make_batch_env(env_id, num_envs=num_envs_for(config, max_steps), **overrides)
    try:
        model = build_agent(agent, env.obs_dim, env.n_actions, **model_options)
        run_config = {
            "env_id": env_id, "agent": agent, "seed": seed, "overrides": overrides,
            "train": {**asdict(config), "reward_mode": resolve_reward_mode(config.reward_mode, agent),
                      "num_envs": env.num_envs},
            "model": model.model_config(), "obs_dim": env.obs_dim, "n_agents": env.n_agents,
            "n_actions": env.n_actions, "package_version": _package_version(),
        }
        runs.create_run_dir(run_dir)
        runs.write_config(run_dir, run_config)
        optimizer = _optimizer(model, config)
        _loop(run_dir, run_config, model, optimizer, env, start_epoch=0, best=None, wall0=0.0,
              progress=progress, on_epoch=on_epoch)
    finally:
        env.close()
    return run_dir


def resume(
    run_dir: str | Path, *, epochs: int | None = None, progress: bool = True,
    on_epoch: Callable[[int, dict], None] | None = None,
) -> Path:
    """Continue a stopped run from its last checkpoint (optionally to a new ``epochs`` total).

    Progress rows written after the last checkpoint are dropped and redone, so
    the finished run equals one that never stopped.

    Raises:
        FileNotFoundError: ``run_dir`` is not a run folder.
    """
    run_dir = Path(run_dir)
    run_config = runs.load_config(run_dir)
    if epochs is not None:
        check_int("epochs", epochs, 1)
        run_config = {**run_config, "train": {**run_config["train"], "epochs": epochs}}
    train_cfg = dict(run_config["train"])
    config = TrainConfig(**{f.name: train_cfg[f.name] for f in fields(TrainConfig) if f.name in train_cfg})
    _setup_torch(run_config["seed"], config.threads)
    runs.remove_partial_writes(run_dir)  # a kill during a checkpoint's write left its temp file
    has_ckpt = runs.checkpoint_path(run_dir, "last").is_file()
    done_rows = len(runs.read_progress(run_dir))
    if not has_ckpt and done_rows > 1:
        # One row without a checkpoint is a run stopped between its first row and
        # last.pt; more means the checkpoints were lost: restarting would drop them.
        raise ValueError(f"{str(run_dir)!r}: progress.csv holds {done_rows} epochs but "
                         f"{runs.checkpoint_path(run_dir, 'last')} is missing, so the run cannot be resumed "
                         "exactly; nothing was changed (train into a new folder to start again)")
    ckpt = runs.load_checkpoint(run_dir, "last") if has_ckpt else None
    env = make_batch_env(run_config["env_id"], num_envs=train_cfg["num_envs"], **run_config["overrides"])
    try:
        model = build_agent(run_config["agent"], run_config["obs_dim"], run_config["n_actions"], **run_config["model"])
        optimizer = _optimizer(model, config)
        start, best, wall0 = 0, None, 0.0
        if ckpt is not None:
            _load_weights(model, ckpt, run_dir, "last", run_config, optimizer)
            torch.set_rng_state(ckpt["torch_rng"])
            start, best = int(ckpt["epoch"]), ckpt["best"]
        if config.epochs < start:
            raise ValueError(f"epochs={config.epochs}: the run has already done {start} epochs; give at least {start}")
        rows = runs.truncate_progress(run_dir, start)
        if rows:
            wall0 = float(rows[-1]["wall_time"])
        if epochs is not None:
            runs.write_config(run_dir, run_config)
        _loop(run_dir, run_config, model, optimizer, env, start_epoch=start, best=best, wall0=wall0,
              progress=progress, on_epoch=on_epoch)
    finally:
        env.close()
    return run_dir


def _optimizer(model: BaseAgent, config: TrainConfig) -> torch.optim.Optimizer:
    return torch.optim.RMSprop(model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha, eps=config.rmsprop_eps)


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("imanet-sumo")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def _loop(
    run_dir: Path, run_config: dict, model: BaseAgent, optimizer: torch.optim.Optimizer, env: BatchCore,
    *, start_epoch: int, best: tuple[float, float] | None, wall0: float, progress: bool,
    on_epoch: Callable[[int, dict], None] | None,
) -> None:
    from tqdm import tqdm

    train_cfg = run_config["train"]
    config = TrainConfig(**{f.name: train_cfg[f.name] for f in fields(TrainConfig)})
    seed, reward_mode = run_config["seed"], train_cfg["reward_mode"]
    prev = runs.read_progress(run_dir)
    totals = {"env_steps": int(prev[-1]["env_steps"]) if prev else 0,
              "episodes": int(prev[-1]["episodes"]) if prev else 0}
    started = time.perf_counter()
    bar = tqdm(total=config.epochs, initial=start_epoch, disable=not progress, unit="epoch",
               desc=f"{run_config['agent']} {run_config['env_id']}", dynamic_ncols=True)
    try:
        for epoch in range(start_epoch, config.epochs):
            episodes: list[dict] = []
            stats: list[dict] = []
            for update in range(config.updates_per_epoch):
                rollouts = collect_batch(model, env, config, seed, epoch, update)
                loss, parts = update_losses(rollouts, config, reward_mode)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if config.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
                optimizer.step()
                stats.append(parts)
                for ro in rollouts:
                    episodes.extend(ro.episodes)
                    totals["env_steps"] += ro.env_steps
            totals["episodes"] += len(episodes)
            row = epoch_row(epoch + 1, episodes, stats, totals, wall0 + time.perf_counter() - started)
            score = (row["success"], row["reward"])
            runs.append_progress(run_dir, row)
            if best is None or score > tuple(best):
                best = score
                runs.save_checkpoint(run_dir, "best", {"epoch": epoch + 1, "model": model.state_dict(), "score": best})
            # last.pt is written after progress.csv: a resume trusts the checkpoint
            # and drops any row beyond it.
            runs.save_checkpoint(run_dir, "last", {
                "epoch": epoch + 1, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                "torch_rng": torch.get_rng_state(), "best": best,
            })
            bar.set_postfix(success=f"{row['success']:.3f}", steps=f"{row['steps']:.1f}",
                            reward=f"{row['reward']:.3f}", refresh=False)
            bar.update(1)
            if on_epoch is not None:
                on_epoch(epoch + 1, row)
    finally:
        bar.close()


def load_model(run_dir: str | Path, checkpoint: str = "best") -> tuple[BaseAgent, dict[str, Any]]:
    """The trained model of a run (weights of ``checkpoint``) and the run's config.

    torch then runs with the run's thread count (``train.threads``, 1 by default),
    as in training: with torch's default of one thread per core, small models on a
    machine whose cores are busy spend most of their time waiting on each other
    (measured: an LSTM step 150 ms instead of well under 1 ms beside two training runs).
    """
    run_config = runs.load_config(run_dir)
    torch.set_num_threads(int(run_config.get("train", {}).get("threads", 1) or 1))
    ckpt = runs.load_checkpoint(run_dir, checkpoint)
    model = build_agent(run_config["agent"], run_config["obs_dim"], run_config["n_actions"], **run_config["model"])
    _load_weights(model, ckpt, run_dir, checkpoint, run_config)
    model.eval()
    return model, run_config


def _load_weights(model, ckpt: dict, run_dir, which: str, run_config: dict, optimizer=None) -> None:
    """Put a checkpoint's weights (and optimizer state) into ``model``; one that does not
    fit (another model's, or damaged) is a ValueError naming the file, never a raw traceback."""
    try:
        model.load_state_dict(ckpt["model"])
        if optimizer is not None:
            optimizer.load_state_dict(ckpt["optimizer"])
    except (RuntimeError, KeyError, TypeError, ValueError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(
            f"checkpoint {runs.checkpoint_path(run_dir, which)} does not fit the {run_config['agent']} model of "
            f"its config.json (obs_dim {run_config['obs_dim']}, n_actions {run_config['n_actions']}): {first}"
        ) from None
