"""Rollouts of a policy ``(obs, alive) -> actions`` over a batch core, and the fixed policies.

:func:`run_episodes` is the one episode loop for any policy that is not being
trained: the fixed ones (random, always-forward: ``imanet-sumo rollout`` and
``make demo``'s baselines, and tests' independent driver of the envs) and a
trained model shown by ``imanet-sumo watch``. Training and evaluation play
through :func:`imanet_sumo.train.run_rounds`, which also records what the
policy gradient needs.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from gridworld.core import BatchCore, StepResult

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]

POLICIES = ("random", "forward")


def make_policy(name: str, core: BatchCore, seed: int) -> Policy:
    """A policy ``(obs, alive) -> actions [B, N]`` by name.

    ``random`` draws uniform actions from its own generator (seeded, so rollouts
    repeat); ``forward`` always plays action 0, which is *forward* on the
    Traffic Junction tasks and has no meaning elsewhere.
    """
    if name not in POLICIES:
        raise ValueError(f"policy={name!r}: must be one of {', '.join(POLICIES)}")
    if name == "forward":
        if "forward" not in core.action_names:
            raise ValueError(
                f"policy='forward' needs a Traffic Junction env, whose actions are brake and forward; "
                f"this env's are {', '.join(core.action_names)}"
            )
        return lambda obs, alive: np.zeros(alive.shape, dtype=np.int64)
    rng = np.random.default_rng(seed)
    return lambda obs, alive: rng.integers(0, core.n_actions, size=alive.shape)


def run_episodes(
    core: BatchCore, policy: Policy, episodes: int, seed: int,
    before_step: Callable[[], None] | None = None, after_step: Callable[[StepResult], None] | None = None,
) -> list[dict]:
    """Play ``episodes`` episodes, ``core.num_envs`` at a time; return their metrics.

    Each batch of episodes is reset with its own seed (``seed + k * num_envs``),
    so episode i always sees env seed ``seed + i`` whatever the batch size. A
    policy with a ``reset()`` method (one that keeps state, such as a model's
    LSTM) is reset with each batch. ``before_step()`` runs before every step
    (e.g. to show a frame) and ``after_step(result)`` after it.
    """
    results: list[dict] = []
    k = 0
    while len(results) < episodes:
        if hasattr(policy, "reset"):
            policy.reset()
        obs, alive = core.reset(seed=seed + k * core.num_envs)
        finished: dict[int, dict] = {}
        while len(finished) < core.num_envs:
            if before_step is not None:
                before_step()
            res = core.step(policy(obs, alive))
            if after_step is not None:
                after_step(res)
            obs, alive = res.obs, res.alive
            for b, info in enumerate(res.infos):
                if "metrics" in info:
                    finished[b] = info["metrics"]
        results.extend(finished[b] for b in range(core.num_envs))
        k += 1
    return results[:episodes]
