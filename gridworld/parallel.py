"""PettingZoo ``ParallelEnv`` as a thin view over a batch core with B = 1.

The rules live in the batch core only; this class translates between dicts keyed
by agent name and the core's arrays. Every slot is an agent for the whole episode
(``"car_0"`` ... ``"car_{N-1}"``, ``"predator_0"`` ...): a slot with no car gets a
zero observation and ``infos[agent]["alive"] == False``, which keeps the agent
set fixed as PettingZoo's API test expects. All agents end together, truncated at
T_max or terminated when the task is solved early (Predator-Prey).
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from gridworld.core import BatchCore


class BatchParallelEnv(ParallelEnv):
    """A PettingZoo parallel env driving one env of a :class:`BatchCore`.

    Args:
        make_core: builds the core for a given ``num_envs`` (called with 1).
        name: the env id, shown in ``metadata``.
        render_mode: None, ``"ansi"`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "name": "batch_parallel_env", "is_parallelizable": True}

    def __init__(self, make_core: Callable[[int], BatchCore], name: str, render_mode: str | None = None):
        if render_mode not in (None, "ansi", "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: must be None, 'ansi' or 'rgb_array'")
        self.core = make_core(1)
        self.metadata = {**self.metadata, "name": name}
        self.render_mode = render_mode
        self.possible_agents = [f"{self.core.agent_prefix}_{i}" for i in range(self.core.n_agents)]
        self.agents: list[str] = []
        self._obs_space = gymnasium.spaces.Box(0.0, 1.0, (self.core.obs_dim,), np.float32)
        self._act_space = gymnasium.spaces.Discrete(self.core.n_actions)

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._act_space

    def _as_dicts(self, obs: np.ndarray, alive: np.ndarray) -> tuple[dict, dict]:
        observations = {a: obs[0, i] for i, a in enumerate(self.possible_agents)}
        infos = {a: {"alive": bool(alive[0, i])} for i, a in enumerate(self.possible_agents)}
        return observations, infos

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, alive = self.core.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return self._as_dicts(obs, alive)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for unknown agent(s) {sorted(unknown)}: agents are {self.agents}")
        # A missing action (e.g. for a dead slot) is the task's default action 0.
        acts = np.array([[int(actions.get(a, 0)) for a in self.possible_agents]], dtype=np.int64)
        res = self.core.step(acts)
        observations, infos = self._as_dicts(res.obs, res.alive)
        rewards = {a: float(res.rewards[0, i]) for i, a in enumerate(self.possible_agents)}
        done = bool(res.done[0])
        solved = done and bool(res.infos[0].get("terminated", False))
        terminations = {a: done and solved for a in self.possible_agents}
        truncations = {a: done and not solved for a in self.possible_agents}
        for a in self.possible_agents:
            infos[a].update(res.infos[0])
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> str | np.ndarray | None:
        if self.render_mode == "ansi":
            return self.core.render_text(0)
        if self.render_mode == "rgb_array":
            return self.core.render_rgb(0)
        return None

    def close(self) -> None:
        self.core.close()
