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

Arrival curriculum (Traffic Junction envs, ``curriculum_p_arrive``): the arrival
probability of each epoch is a function of the epoch alone, set on the envs
before it; the arrival draws do not depend on it, so a run at a lowered rate
meets the same random numbers. Training success at a lower rate is that of an
easier task, so the best checkpoint is kept only from ``curriculum_end`` on.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from gridworld.core import BatchCore, check_float, check_int
from imanet_sumo import returns as R
from imanet_sumo import runs
from imanet_sumo.agents import DEFAULT_REWARD_MODE, BaseAgent, build_agent, check_model_options
from imanet_sumo.agents.stacked import (load_member_optimizer_states, member_optimizer_state, member_state,
                                      num_stacked, stack_agents)
from imanet_sumo.registry import env_spec, make_batch_env
from imanet_sumo.tensorboard_log import epoch_hook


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
    curriculum_p_arrive: float = field(default=0.0, metadata={"help": (
        "arrival curriculum (Traffic Junction envs, grid and SUMO, and sumo-intersection): train at this "
        "arrival probability (below the env's p_arrive) up to epoch curriculum_start, raise it linearly to "
        "the env's p_arrive by epoch curriculum_end, and keep the best checkpoint only from there on "
        "(IC3Net's published recipes ramp it, in steps of 0.01, over epochs 250-1250 of 2000, e.g. 0.02 to "
        "0.05 on its hard junction); 0 turns it off")})
    curriculum_start: int = field(default=0, metadata={"help": "last epoch at curriculum_p_arrive"})
    curriculum_end: int = field(default=0, metadata={"help": (
        "first epoch at the env's own p_arrive (at most epochs)")})
    threads: int = field(default=1, metadata={"help": "torch CPU threads (1 keeps runs bit-for-bit repeatable)"})
    device: str = field(default="cpu", metadata={"help": (
        "where the model runs: cpu, or cuda / cuda:N where torch sees a GPU (a run repeats bit for bit on the "
        "same kind of device; CPU and GPU runs of one seed differ in rounding)")})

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
        check_device(self.device, available=False)  # the format here; whether it exists when training starts
        check_float("curriculum_p_arrive", self.curriculum_p_arrive, 0.0, 1.0)
        check_int("curriculum_start", self.curriculum_start, 0)
        check_int("curriculum_end", self.curriculum_end, 0)
        if self.curriculum_p_arrive == 0:
            if self.curriculum_start or self.curriculum_end:
                raise ValueError(f"curriculum_start={self.curriculum_start}, curriculum_end={self.curriculum_end}: "
                                 "give curriculum_p_arrive (above 0) to use an arrival curriculum")
        elif not self.curriculum_end:
            raise ValueError(f"curriculum_p_arrive={self.curriculum_p_arrive}: give curriculum_end too, the first "
                             "epoch at the env's own p_arrive")
        elif not self.curriculum_start < self.curriculum_end <= self.epochs:
            raise ValueError(f"curriculum_start={self.curriculum_start}, curriculum_end={self.curriculum_end}: "
                             f"need curriculum_start < curriculum_end <= epochs ({self.epochs})")

    @property
    def curriculum(self) -> bool:
        """Whether the arrival probability ramps up over training (``curriculum_p_arrive`` above 0)."""
        return self.curriculum_p_arrive > 0

    def arrival_probability(self, epoch: int, target: float) -> float:
        """The arrival probability of (1-based) ``epoch`` under the curriculum, ``target`` being the
        env's own: ``curriculum_p_arrive`` up to ``curriculum_start``, then linear to ``target`` at
        ``curriculum_end`` and after. Without a curriculum, ``target``."""
        if not self.curriculum or epoch >= self.curriculum_end:
            return target
        share = max(0, epoch - self.curriculum_start) / (self.curriculum_end - self.curriculum_start)
        return self.curriculum_p_arrive + share * (target - self.curriculum_p_arrive)

    def saved(self) -> dict[str, Any]:
        """The fields as a run's config.json keeps them: the curriculum's only where it is on,
        so a run without one has the config of a run trained before the option existed."""
        out = asdict(self)
        if not self.curriculum:
            for name in runs.TRAIN_OPTIONAL:
                del out[name]
        return out


def check_device(device: Any, available: bool = True) -> torch.device:
    """``device`` as a torch device: cpu, or (with ``available``) a CUDA GPU that torch can
    see here; a ValueError says why not."""
    if not isinstance(device, str) or not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise ValueError(f"device={device!r}: must be cpu, cuda or cuda:N")
    if available and device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"device={device!r}: torch sees no CUDA GPU here (torch {torch.__version__}, "
                             f"torch.cuda.is_available() is False); use --device cpu")
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise ValueError(f"device={device!r}: torch sees {torch.cuda.device_count()} GPU(s), cuda:0 to "
                             f"cuda:{torch.cuda.device_count() - 1}")
    return torch.device(device)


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


class MemberError(Exception):
    """A failure of one seed of a stacked group (bad numbers at its action sampling), raised as ``error``.

    The envs of a group share one batch core, so an env that fails stops the
    whole group (a sweep then trains the group's short runs one by one)."""

    def __init__(self, index: int, error: BaseException):
        super().__init__(f"seed {index} of the group: {type(error).__name__}: {error}")
        self.index = index
        self.error = error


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
    try:
        return run_rounds(model, env, [env_seed], [generator], greedy, timers, on_step)[0]  # type: ignore[return-value]
    except MemberError as failure:
        raise failure.error


def run_rounds(
    model: BaseAgent,
    env: BatchCore,
    env_seeds: list[int | None],
    generators: list[torch.Generator | None],
    greedy: bool = False,
    timers: dict[str, float] | None = None,
    on_step: Callable[[int, dict[str, Any], np.ndarray], None] | None = None,
) -> list[Rollout | None]:
    """:func:`run_round` for the K seeds of a stacked model (:mod:`imanet_sumo.agents.stacked`).

    ``env`` holds K*B envs, seed k's B envs one after another: the rows of
    seed k in the model's input. Seed k's envs are reset with ``env_seeds[k] + b``,
    so each plays what its solo run's env would, and its actions are drawn
    with ``generators[k]``. ``env_seeds[k] = None`` sits this round out (its envs
    play a throwaway episode). Seed k's rollout holds its own steps only: the
    rollout its solo model would have played. A failure in seed k's action
    sampling is raised as :class:`MemberError` with index k.
    """
    stack = len(env_seeds)
    if env.num_envs % stack:
        raise ValueError(f"{env.num_envs} envs cannot be split among {stack} seeds")
    batch = env.num_envs // stack
    playing = [k for k, s in enumerate(env_seeds) if s is not None]

    def member(k: int, work: Callable[[], Any]) -> Any:
        try:
            return work()
        except Exception as err:  # one seed's bad numbers must not take the others down
            raise MemberError(k, err) from err

    device = next(model.parameters()).device
    tick = time.perf_counter()
    if stack == 1:
        obs, alive = member(0, lambda: env.reset(seed=env_seeds[0]))
    else:
        obs, alive = env.reset(seed=[(s if s is not None else 0) + b for s in env_seeds for b in range(batch)])
    if timers is not None:
        timers["env"] = timers.get("env", 0.0) + time.perf_counter() - tick
    n_agents = alive.shape[1]
    state = model.initial_state(env.num_envs, n_agents)
    done = np.zeros(env.num_envs, dtype=bool)
    running = list(playing)
    length = {k: 0 for k in playing}
    logps, ents, vals, rews, alives = [], [], [], [], []
    episodes: list[dict[str, Any] | None] = [None] * env.num_envs
    extras: list[dict[str, Any]] = [{} for _ in range(env.num_envs)]
    env_steps = {k: 0 for k in playing}
    for t in range(env.max_steps):
        tick = time.perf_counter()
        alive_t = torch.from_numpy(np.asarray(alive, dtype=bool)).to(device)
        obs_t = torch.from_numpy(np.asarray(obs, dtype=np.float32)).to(device)
        logits, value, state, info = model(obs_t, state, alive_t)
        if stack == 1:
            actions = member(0, lambda: select_actions(logits, greedy, generators[0]))
        else:
            actions = torch.zeros(env.num_envs, n_agents, dtype=torch.long, device=device)
            for k in running:
                rows = slice(k * batch, (k + 1) * batch)
                actions[rows] = member(k, lambda k=k, rows=rows: select_actions(logits[rows], greedy, generators[k]))
        log_all = torch.log_softmax(logits, -1)
        logps.append(log_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1))
        ents.append(-(log_all.exp() * log_all).sum(-1))
        vals.append(value)
        alives.append(alive_t)
        if on_step is not None:
            on_step(t, info, np.asarray(alive, dtype=bool))
        mid = time.perf_counter()
        for k in running:
            env_steps[k] += int((~done[k * batch:(k + 1) * batch]).sum())
        state = model.after_actions(state, actions)  # e.g. IC3Net's choice to speak next step
        actions_np = model.env_actions(actions).cpu().numpy().astype(np.int64)
        res = member(0, lambda: env.step(actions_np)) if stack == 1 else env.step(actions_np)
        if timers is not None:
            now = time.perf_counter()
            timers["forward"] = timers.get("forward", 0.0) + mid - tick
            timers["env"] = timers.get("env", 0.0) + now - mid
        rews.append(torch.from_numpy(np.asarray(res.rewards, dtype=np.float32)).to(device))
        _collect_infos(res.infos, episodes, extras)
        obs, alive, done = res.obs, res.alive, np.asarray(res.done, dtype=bool)
        for k in list(running):
            length[k] = t + 1
            if done[k * batch:(k + 1) * batch].all():
                running.remove(k)
        if not running:
            break
    out: list[Rollout | None] = [None] * stack
    for k in playing:
        rows = slice(k * batch, (k + 1) * batch)
        if any(e is None for e in episodes[rows]):
            raise MemberError(k, RuntimeError(f"env did not finish within max_steps={env.max_steps}"))
        steps = length[k]
        part = (lambda seq: torch.stack(seq)) if stack == 1 else (lambda seq: torch.stack(seq[:steps])[:, rows])
        out[k] = Rollout(part(logps), part(ents), part(vals), part(rews), part(alives), env_steps[k],
                         episodes[rows])  # type: ignore[arg-type]
    return out


def _collect_infos(infos: list[dict[str, Any]], episodes: list, extras: list[dict[str, Any]]) -> None:
    """Fold one step's ``infos`` into each unfinished env's episode record."""
    for b, env_info in enumerate(infos):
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
    try:
        return collect_batches(model, env, config, [seed], [epoch], update, timers)[0]
    except MemberError as failure:
        raise failure.error


def collect_batches(
    model: BaseAgent, env: BatchCore, config: TrainConfig, seeds: list[int], epochs: list[int],
    update: int, timers: dict[str, float] | None = None,
) -> list[list[Rollout]]:
    """:func:`collect_batch` for each seed k of a stacked model, at its own epoch (``env`` as in :func:`run_rounds`).

    Seed k's rounds are seeded from (seeds[k], epochs[k], update, round) as in a
    solo run; a seed that has its batch sits out the group's later rounds.
    """
    device = next(model.parameters()).device
    generators = [torch.Generator(device=device).manual_seed(derive_seed(s, e, update, 1_000_003))
                  for s, e in zip(seeds, epochs)]
    rollouts: list[list[Rollout]] = [[] for _ in seeds]
    steps = [0] * len(seeds)
    while any(n < config.batch_size for n in steps):
        round_seeds = [derive_seed(s, e, update, len(r)) if n < config.batch_size else None
                       for s, e, r, n in zip(seeds, epochs, rollouts, steps)]
        for k, ro in enumerate(run_rounds(model, env, round_seeds, generators, timers=timers)):
            if ro is not None:
                rollouts[k].append(ro)
                steps[k] += ro.env_steps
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
    """``runs/<env_id>/<agent>/seed-<seed>`` (relative to the working directory)."""
    return Path("runs") / env_id / runs.agent_seed_folder(agent, seed)


def _setup_torch(seed: int, threads: int, device: str = "cpu") -> None:
    if device.startswith("cuda"):
        # cuBLAS is deterministic only with a fixed workspace; it must be set before CUDA starts.
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(seed)


@dataclass
class GroupResult:
    """What a group of seeds trained: the finished run folders, and the ones that failed.

    A failed seed's folder keeps the checkpoint of its last whole epoch, so
    ``--resume`` on it alone shows the error again (or goes on, if it was passing).
    """

    run_dirs: list[Path]
    failed: dict[Path, str] = field(default_factory=dict)


@dataclass
class _Member:
    """One seed of a group: its run folder and where it starts from."""

    run_dir: Path
    run_config: dict[str, Any]
    model_state: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any] | None
    torch_rng: torch.Tensor
    start: int = 0
    best: tuple[float, float] | None = None
    wall0: float = 0.0

    @property
    def seed(self) -> int:
        return int(self.run_config["seed"])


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
    logger: str = "csv",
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
        logger: ``csv`` (progress.csv only) or ``tensorboard`` (each row also as
            TensorBoard scalars in ``RUN_DIR/tensorboard/``).

    Raises:
        ValueError: unknown env or agent, bad option.
        FileExistsError: the run folder exists and is not empty.
    """
    hook = None if on_epoch is None else (lambda _run_dir, epoch, row: on_epoch(epoch, row))
    check_int("seed", seed, 0)
    run_dir = Path(out) if out is not None else default_run_dir(env_id, agent, seed)
    return train_runs(env_id, agent, [seed], [run_dir], config=config, model_options=model_options,
                      overrides=overrides, progress=progress, on_epoch=hook, logger=logger).run_dirs[0]


def check_curriculum_env(env_id: str, task: Any, curriculum_p_arrive: float) -> None:
    """Refuse an arrival curriculum that ``env_id``'s ``task`` (its env config) cannot ramp: one
    without an arrival probability, or a start at or above the env's own."""
    if not hasattr(task, "p_arrive"):
        raise ValueError(f"curriculum_p_arrive={curriculum_p_arrive}: {env_id} has no arrival "
                         "probability (p_arrive) to ramp; the arrival curriculum is for the Traffic Junction envs")
    if curriculum_p_arrive >= task.p_arrive:
        raise ValueError(f"curriculum_p_arrive={curriculum_p_arrive}: must be below {env_id}'s own "
                         f"p_arrive ({task.p_arrive}), which the curriculum ramps up to")


def train_seeds(
    env_id: str,
    agent: str,
    seeds: list[int],
    *,
    out: str | Path | None = None,
    config: TrainConfig | None = None,
    model_options: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
    on_epoch: Callable[[Path, int, dict], None] | None = None,
    logger: str = "csv",
) -> GroupResult:
    """Train one run per seed, all in this process as one stacked model (see :mod:`imanet_sumo.agents.stacked`).

    Seed k's run folder, progress and checkpoints are those that
    ``train(env_id, agent, seed=seeds[k])`` writes alone, bit for bit (its own
    weights, optimizer state, env seeds and action sampling); only the time
    differs. A seed whose numbers go bad is reported in the result and the
    others go on; an env that fails (their envs share one batch core) stops all.
    One seed behaves as :func:`train`: its errors are raised.

    Args:
        seeds: distinct run seeds.
        out: the folder that holds ``AGENT/seed-S`` for each seed S, or a path
            with ``{seed}`` in it (e.g. ``runs/x/seed-{seed}``); default:
            :func:`default_run_dir` of each.
        on_epoch: called with (run folder, epoch, progress row) after each saved epoch.
        The other arguments are :func:`train`'s.

    Raises:
        ValueError: bad seeds, unknown env or agent, bad option.
        FileExistsError: a run folder exists and is not empty (nothing is written then).
    """
    seeds = check_seeds(seeds)
    if out is None:
        run_dirs = [default_run_dir(env_id, agent, s) for s in seeds]
    elif "{seed}" in str(out):
        run_dirs = [Path(str(out).replace("{seed}", str(s))) for s in seeds]
    else:
        run_dirs = [Path(out) / runs.agent_seed_folder(agent, s) for s in seeds]
    return train_runs(env_id, agent, seeds, run_dirs, config=config, model_options=model_options,
                      overrides=overrides, progress=progress, on_epoch=on_epoch, logger=logger)


def train_runs(
    env_id: str, agent: str, seeds: Sequence[int], run_dirs: Sequence[str | Path], *,
    config: TrainConfig | None = None, model_options: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None, progress: bool = True,
    on_epoch: Callable[[Path, int, dict], None] | None = None, logger: str = "csv",
) -> GroupResult:
    """New runs, seed ``seeds[k]`` into the folder ``run_dirs[k]`` (any names), trained as one
    group: what :func:`train` and :func:`train_seeds` do once they have named the folders.
    As in :func:`train_seeds`, a failing seed is reported in the result and the others go
    on, and a lone seed's error is raised. The other arguments are :func:`train`'s.

    Raises:
        ValueError: bad seeds, folders that do not match them, unknown env or agent, bad option.
        FileExistsError: a run folder exists and is not empty (nothing is written then).
    """
    if isinstance(run_dirs, (str, Path)):
        raise ValueError(f"run_dirs={str(run_dirs)!r}: must be a list of folders, one per seed")
    seeds, run_dirs = check_seeds(seeds), [Path(d) for d in run_dirs]
    if len(run_dirs) != len(seeds):
        raise ValueError(f"{len(seeds)} seeds but {len(run_dirs)} run folders: give one folder per seed")
    config = config or TrainConfig()
    overrides = dict(overrides or {})
    model_options = dict(model_options or {})
    check_model_options(agent, **model_options)  # before SUMO starts
    spec = env_spec(env_id)
    overrides = spec.resolved(overrides)
    task = spec.config(**overrides)
    max_steps = task.max_steps
    if config.curriculum:
        check_curriculum_env(env_id, task, config.curriculum_p_arrive)
    if len({d.resolve() for d in run_dirs}) != len(run_dirs):
        raise ValueError("two seeds would train into one run folder")
    check_device(config.device)  # before anything is written
    for run_dir in run_dirs:
        runs.check_new_run_dir(run_dir)  # before any work, so a clash fails fast
    with epoch_hook(logger, on_epoch) as hook:  # a missing tensorboard package fails here, before any work
        return _train_new_group(env_id, agent, seeds, run_dirs, config, model_options, overrides, max_steps,
                                progress, hook)


def _train_new_group(
    env_id: str, agent: str, seeds: list[int], run_dirs: list[Path], config: TrainConfig,
    model_options: dict[str, Any], overrides: dict[str, Any], max_steps: int, progress: bool,
    on_epoch: Callable[[Path, int, dict], None] | None,
) -> GroupResult:
    """:func:`train_runs` once its arguments are checked: build the members, write their folders, train."""
    _setup_torch(seeds[0], config.threads, config.device)
    batch = num_envs_for(config, max_steps)
    env: BatchCore | None = make_batch_env(env_id, num_envs=batch * len(seeds), **overrides)
    try:
        members = []
        for seed, run_dir in zip(seeds, run_dirs):
            torch.manual_seed(seed)  # a seed's weights are those of its solo run
            model = build_agent(agent, env.obs_dim, env.n_actions, **model_options)
            members.append(_Member(run_dir, {
                "env_id": env_id, "agent": agent, "seed": seed, "overrides": overrides,
                "train": {**config.saved(), "reward_mode": resolve_reward_mode(config.reward_mode, agent),
                          "num_envs": batch},
                "model": model.model_config(), "obs_dim": env.obs_dim, "n_agents": env.n_agents,
                "n_actions": env.n_actions, "package_version": _package_version(),
            }, model.state_dict(), None, torch.get_rng_state()))
        for member in members:
            runs.create_run_dir(member.run_dir)
            runs.write_config(member.run_dir, member.run_config)
        env, group_env = None, env
        failed = _run_group(members, config, progress=progress, on_epoch=on_epoch, env=group_env)
    finally:
        if env is not None:
            env.close()
    return GroupResult([d for d in run_dirs if d not in failed], failed)


def check_seeds(seeds: Any) -> list[int]:
    """``seeds`` as a list of distinct non-negative ints; a ValueError names a bad one."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"seeds={seeds!r}: must be a list of non-negative integers")
    out = [check_int("seed", s, 0) for s in seeds]
    if not out:
        raise ValueError("seeds: give at least one seed")
    repeated = sorted({s for s in out if out.count(s) > 1})
    if repeated:
        raise ValueError(f"seeds: {', '.join(map(str, repeated))} given more than once")
    return out


def resume(
    run_dir: str | Path, *, epochs: int | None = None, progress: bool = True,
    on_epoch: Callable[[int, dict], None] | None = None, logger: str = "csv",
) -> Path:
    """Continue a stopped run from its last checkpoint (optionally to a new ``epochs`` total).

    Progress rows written after the last checkpoint are dropped and redone, so
    the finished run equals one that never stopped.

    Args:
        on_epoch: called with (epoch, progress row) after each saved epoch.
        logger: ``csv`` or ``tensorboard``, as in :func:`train` (a run's events are appended).

    Raises:
        FileNotFoundError: ``run_dir`` is not a run folder.
        ValueError: an unknown logger, or tensorboard without its package.
    """
    hook = None if on_epoch is None else (lambda _run_dir, epoch, row: on_epoch(epoch, row))
    return resume_seeds([run_dir], epochs=epochs, progress=progress, on_epoch=hook, logger=logger).run_dirs[0]


def resume_seeds(
    run_dirs: Sequence[str | Path], *, epochs: int | None = None, progress: bool = True,
    on_epoch: Callable[[Path, int, dict], None] | None = None, logger: str = "csv",
) -> GroupResult:
    """Continue several stopped runs, stacking those that can share a model (:func:`train_seeds`).

    Runs with the same config apart from the seed form one group; groups run one
    after another. In a group, the runs furthest behind train alone up to the next
    run's epoch and then stacked with it (:func:`_catch_up`). A run that fails, or
    whose checkpoint cannot be read, is reported in the result (with one run, it is
    raised) and the others go on.

    ``on_epoch`` and ``logger`` are :func:`train_seeds`'.

    Raises:
        FileNotFoundError: a folder is not a run folder (nothing is changed then).
        ValueError: ``epochs`` is below what a run has done; a folder given twice; an
            unknown logger, or tensorboard without its package.
    """
    paths = [Path(d) for d in run_dirs]
    if not paths:
        raise ValueError("give at least one run folder to resume")
    if len({p.resolve() for p in paths}) != len(paths):
        raise ValueError("a run folder is given more than once")
    configs = [runs.load_config(p) for p in paths]  # every folder is a run folder, before any work
    if epochs is not None:
        check_int("epochs", epochs, 1)
    for path, run_config in zip(paths, configs):
        try:
            check_device(run_config.get("train", {}).get("device", "cpu"))
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
    with epoch_hook(logger, on_epoch) as hook:  # a missing tensorboard package fails before any work
        return _resume_groups(paths, configs, epochs, progress, hook)


def _resume_groups(
    paths: list[Path], configs: list[dict[str, Any]], epochs: int | None, progress: bool,
    on_epoch: Callable[[Path, int, dict], None] | None,
) -> GroupResult:
    """:func:`resume_seeds` once its folders are checked: group the runs that can stack, run each group."""
    failed: dict[Path, str] = {}
    groups: dict[str, list[_Member]] = {}
    for path, run_config in zip(paths, configs):
        try:
            member = _resume_member(path, run_config, epochs)
        except (ValueError, RuntimeError, OSError, EOFError) as err:
            if len(paths) == 1:
                raise
            failed[path] = str(err)
            _report(f"{path}: not resumed: {err}")
            continue
        shared = {k: v for k, v in member.run_config.items() if k not in ("seed", "package_version")}
        groups.setdefault(json.dumps(shared, sort_keys=True, default=str), []).append(member)
    for group in groups.values():
        failed.update(_catch_up(group, epochs, progress, on_epoch, alone=len(paths) == 1))
    return GroupResult([p for p in paths if p not in failed], failed)


def _catch_up(
    members: list[_Member], epochs: int | None, progress: bool,
    on_epoch: Callable[[Path, int, dict], None] | None, alone: bool,
) -> dict[Path, str]:
    """Train runs that can stack but stopped at different epochs: the ones furthest behind
    alone up to the next one's epoch, then together with it, and so on to the end; return
    the ones that failed (``alone``: the only run of the call, whose error is raised).

    Stacking only shares the work (each seed's numbers are its solo run's), and a run
    resumed at an epoch is the run that never stopped, so this gives every run its own
    result, in the time of the last one's epochs rather than of all of them one after another.
    """
    failed: dict[Path, str] = {}
    config = _config_of(members[0].run_config)
    while members:
        start = min(m.start for m in members)
        if start >= config.epochs:
            break  # every run is done: no env, no model to build
        behind = [m for m in members if m.start == start]
        ahead = [m for m in members if m.start > start]
        until = min((m.start for m in ahead), default=config.epochs)
        _setup_torch(behind[0].seed, config.threads, config.device)
        try:
            failed.update(_run_group(behind, config, until=until, progress=progress, on_epoch=on_epoch))
        except Exception as err:  # a lone run's error (or the group's env): in a call of several, theirs alone
            if alone:
                raise
            for member in behind:
                failed[member.run_dir] = f"{type(err).__name__}: {err}"
                _report(f"{member.run_dir}: failed: {failed[member.run_dir]}; the other runs go on")
        if not ahead:
            break
        members = ahead
        for member in behind:
            if member.run_dir in failed:
                continue
            try:  # on from the checkpoint just written, as a resume of the run would go on
                members.append(_resume_member(member.run_dir, member.run_config, None))  # its config has the epochs
            except (ValueError, RuntimeError, OSError, EOFError) as err:
                failed[member.run_dir] = str(err)
                _report(f"{member.run_dir}: not resumed: {err}")
    return failed


def _config_of(run_config: dict[str, Any]) -> TrainConfig:
    train_cfg = run_config["train"]
    return TrainConfig(**{f.name: train_cfg[f.name] for f in fields(TrainConfig) if f.name in train_cfg})


def _resume_member(run_dir: Path, run_config: dict[str, Any], epochs: int | None) -> _Member:
    """A stopped run, ready to go on: its config (with the new ``epochs``), weights and progress."""
    if epochs is not None:
        run_config = {**run_config, "train": {**run_config["train"], "epochs": epochs}}
    config = _config_of(run_config)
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
    torch.manual_seed(run_config["seed"])  # a run restarted from scratch gets its first weights again
    model = build_agent(run_config["agent"], run_config["obs_dim"], run_config["n_actions"], **run_config["model"])
    member = _Member(run_dir, run_config, model.state_dict(), None, torch.get_rng_state())
    if ckpt is not None:
        optimizer = _optimizer(model, config)
        _load_weights(model, ckpt, run_dir, "last", run_config, optimizer)
        member.model_state, member.optimizer_state = model.state_dict(), optimizer.state_dict()
        member.torch_rng, member.start, member.best = ckpt["torch_rng"], int(ckpt["epoch"]), ckpt["best"]
    if config.epochs < member.start:
        raise ValueError(f"epochs={config.epochs}: the run has already done {member.start} epochs; "
                         f"give at least {member.start} ({run_dir})")
    rows = runs.truncate_progress(run_dir, member.start)
    if rows:
        member.wall0 = float(rows[-1]["wall_time"])
    if epochs is not None:
        runs.write_config(run_dir, run_config)
    return member


def _optimizer(model: BaseAgent, config: TrainConfig) -> torch.optim.Optimizer:
    return torch.optim.RMSprop(model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha, eps=config.rmsprop_eps)


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("imanet-sumo")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def _report(message: str) -> None:
    from tqdm import tqdm

    tqdm.write(message, file=sys.stderr)


def _stacked(members: list[_Member], config: TrainConfig) -> tuple[BaseAgent, torch.optim.Optimizer]:
    """The group's model and optimizer, from each member's solo weights and optimizer state."""
    first = members[0].run_config
    models = []
    with torch.random.fork_rng(devices=[]):  # the weights are loaded: leave torch's random state alone
        for member in members:
            model = build_agent(first["agent"], first["obs_dim"], first["n_actions"], **first["model"])
            model.load_state_dict(member.model_state)
            models.append(model)
    model = stack_agents(models).to(check_device(config.device))
    optimizer = _optimizer(model, config)
    if members[0].optimizer_state is not None:
        load_member_optimizer_states(optimizer, model, [m.optimizer_state for m in members])  # type: ignore[misc]
    return model, optimizer


def _clip_gradients(model: BaseAgent, max_norm: float) -> None:
    """Clip each seed's global gradient norm to ``max_norm``, as ``clip_grad_norm_`` does for one."""
    if num_stacked(model) == 1:
        torch.nn.utils.clip_grad_norm_(model.parameters(), max_norm)
        return
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    for k in range(num_stacked(model)):
        norms = torch._foreach_norm([g[k] for g in grads], 2)
        total = torch.linalg.vector_norm(torch.stack(norms), 2)
        torch._foreach_mul_([g[k] for g in grads], torch.clamp(max_norm / (total + 1e-6), max=1.0))


def _group_env(members: list[_Member]) -> BatchCore:
    """The envs of all members in one batch core: B per member, member k's at rows k*B.. (k+1)*B."""
    first = members[0].run_config
    return make_batch_env(first["env_id"], num_envs=first["train"]["num_envs"] * len(members), **first["overrides"])


def _run_group(
    members: list[_Member], config: TrainConfig, *, progress: bool,
    on_epoch: Callable[[Path, int, dict], None] | None, env: BatchCore | None = None, until: int | None = None,
) -> dict[Path, str]:
    """Train the members (same config, same epoch) to ``config.epochs`` (or to epoch ``until``
    on the way there); return the ones that failed.

    After each epoch every member's progress row and checkpoints are written as
    a solo run writes them. A member that fails is dropped, and the epoch is
    played again for the others from their checkpointed states (the same
    numbers, so their runs do not change); a lone member's error is raised.
    ``env`` (made here if None, closed here either way) is :func:`_group_env`'s.
    """
    from tqdm import tqdm

    env = env if env is not None else _group_env(members)
    bar = None
    try:
        members = list(members)
        alone = len(members) == 1  # a solo run raises its error; a group reports it and goes on
        failed: dict[Path, str] = {}
        first = members[0].run_config
        reward_mode = first["train"]["reward_mode"]
        totals = {}
        for member in members:
            prev = runs.read_progress(member.run_dir)
            totals[member.run_dir] = {"env_steps": int(prev[-1]["env_steps"]) if prev else 0,
                                      "episodes": int(prev[-1]["episodes"]) if prev else 0}
        epoch = members[0].start
        model, optimizer = _stacked(members, config)
        started = time.perf_counter()
        label = f"{first['agent']} {first['env_id']}" + (f" seeds {','.join(str(m.seed) for m in members)}"
                                                        if len(members) > 1 else "")
        end = config.epochs if until is None else until
        bar = tqdm(total=config.epochs, initial=epoch, disable=not progress, unit="epoch", desc=label,
                   dynamic_ncols=True, leave=end >= config.epochs)
        while epoch < end and members:
            seeds = [m.seed for m in members]
            episodes: list[list[dict]] = [[] for _ in members]
            stats: list[list[dict]] = [[] for _ in members]
            steps = [0] * len(members)
            if config.curriculum:
                env.p_arrive = config.arrival_probability(epoch + 1, env.config.p_arrive)
            try:
                for update in range(config.updates_per_epoch):
                    batches = collect_batches(model, env, config, seeds, [epoch] * len(members), update)
                    losses = [update_losses(rollouts, config, reward_mode) for rollouts in batches]
                    loss = losses[0][0]
                    for other, _ in losses[1:]:
                        loss = loss + other  # seed k's gradient comes from its own loss only
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    if config.grad_clip > 0:
                        _clip_gradients(model, config.grad_clip)
                    optimizer.step()
                    for k, (rollouts, (_, parts)) in enumerate(zip(batches, losses)):
                        stats[k].append(parts)
                        for ro in rollouts:
                            episodes[k].extend(ro.episodes)
                            steps[k] += ro.env_steps
            except MemberError as failure:
                if alone:
                    raise failure.error
                bad = members.pop(failure.index)
                failed[bad.run_dir] = f"failed in epoch {epoch + 1}: {type(failure.error).__name__}: {failure.error}"
                kept = f"keeps epoch {epoch}'s checkpoint" if epoch else "has no checkpoint yet"
                _report(f"{bad.run_dir}: {failed[bad.run_dir]}; its folder {kept}; "
                        f"the other {len(members)} seed(s) go on")
                if members:
                    model, optimizer = _stacked(members, config)  # back to this epoch's start
                    env.close()
                    env = _group_env(members)
                bar.set_description(f"{first['agent']} {first['env_id']} seeds {','.join(str(m.seed) for m in members)}")
                continue
            rows: list[dict] = []
            at_full_rate = epoch + 1 >= config.curriculum_end  # an easier epoch's success is no best
            for k, member in enumerate(members):
                run_dir, total = member.run_dir, totals[member.run_dir]
                total["env_steps"] += steps[k]
                total["episodes"] += len(episodes[k])
                row = epoch_row(epoch + 1, episodes[k], stats[k], total, member.wall0 + time.perf_counter() - started)
                runs.append_progress(run_dir, row)
                member.model_state = member_state(model, k)
                member.optimizer_state = member_optimizer_state(optimizer, model, k)
                score = (row["success"], row["reward"])
                if at_full_rate and (member.best is None or score > tuple(member.best)):
                    member.best = score
                    runs.save_checkpoint(run_dir, "best", {"epoch": epoch + 1, "model": member.model_state,
                                                           "score": member.best})
                # last.pt is written after progress.csv: a resume trusts the checkpoint
                # and drops any row beyond it.
                runs.save_checkpoint(run_dir, "last", {
                    "epoch": epoch + 1, "model": member.model_state, "optimizer": member.optimizer_state,
                    "torch_rng": member.torch_rng, "best": member.best,
                })
                if on_epoch is not None:
                    on_epoch(run_dir, epoch + 1, row)
                rows.append(row)
            epoch += 1
            bar.set_postfix(success=f"{np.mean([r['success'] for r in rows]):.3f}",
                            steps=f"{np.mean([r['steps'] for r in rows]):.1f}",
                            reward=f"{np.mean([r['reward'] for r in rows]):.3f}", refresh=False)
            bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return failed


def load_model(run_dir: str | Path, checkpoint: str = "best") -> tuple[BaseAgent, dict[str, Any]]:
    """The trained model of a run (weights of ``checkpoint``) and the run's config.

    torch then runs with the run's thread count (``train.threads``, 1 by default),
    as in training: with torch's default of one thread per core, small models on a
    machine whose cores are busy spend most of their time waiting on each other
    (measured: an LSTM step 150 ms instead of well under 1 ms beside two training runs).
    """
    model, run_config, _epoch = load_model_and_epoch(run_dir, checkpoint)
    return model, run_config


def load_model_and_epoch(run_dir: str | Path, checkpoint: str = "best") -> tuple[BaseAgent, dict[str, Any], int]:
    """:func:`load_model`, and the epoch of the checkpoint its weights came from (read from the
    same file, so a run that trains on meanwhile cannot give another checkpoint's epoch)."""
    run_config = runs.load_config(run_dir)
    torch.set_num_threads(int(run_config.get("train", {}).get("threads", 1) or 1))
    ckpt = runs.load_checkpoint(run_dir, checkpoint)
    model = build_agent(run_config["agent"], run_config["obs_dim"], run_config["n_actions"], **run_config["model"])
    _load_weights(model, ckpt, run_dir, checkpoint, run_config)
    model.eval()
    return model, run_config, int(ckpt.get("epoch", 0))  # 0: a hand-made checkpoint without one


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
