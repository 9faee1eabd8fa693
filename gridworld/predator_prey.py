"""Predator-Prey: N predators on a G x G grid cooperate to reach one static prey.

============================  ==========================================================
Version                       v0 (TASKS.md "Predator-Prey", paper eqs. 20-24)
Agents                        ``predator_0`` ... ``predator_{N-1}``; every predator is
                              an agent (``alive``) for the whole episode
Actions                       Discrete(5): 0 up (row - 1), 1 down (row + 1), 2 left
                              (col - 1), 3 right (col + 1), 4 stop. A move that would
                              leave the grid stays put. A predator on the prey stays
                              there for the rest of the episode; its actions are ignored.
Observation                   float32 vector of ``3 * W * W + 2 + N``, W = 2v + 1
                              (v = ``vision``, default 1, so 29 + N):
                              [0, 3W²): the W x W window centred on the predator, row
                              by row (top row first, left to right), 3 channels per
                              cell: prey there (0/1), another predator there (presence
                              0/1, not a count), the cell is outside the grid (0/1);
                              then 2 values: own row and column / (G - 1), in [0, 1];
                              then N values: one-hot predator id.
Start                         predators and prey on distinct cells, uniform at random
Reward (eq. 24, cooperative)  ``r_i = (1 - a_i) * (-0.05) + a_i * n_t * 0.05`` after the
                              moves of step t; a_i = 1 if predator i is on the prey,
                              n_t = number of predators on the prey
Episode end                   every predator on the prey: success, terminated (True);
                              else at T_max (``max_steps``): failure, truncated
Metrics (end of episode)      ``success`` (1.0/0.0, eq. 20), ``steps`` (episode length),
                              ``steps_per_agent`` (steps / N, eq. 22), ``avg_reward``
                              (mean over predators of their episode return, eq. 23)
============================  ==========================================================

Choices where TASKS.md is silent: predators may share a cell (there are no
collisions between predators); the prey never moves; the "other predators" channel
is presence, so the observation stays in [0, 1] as the PettingZoo Box says.
The scenarios (small ... crowded) are registered in :mod:`imanet_sumo.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gridworld.core import MAX_AGENTS_LIMIT, MAX_GRID_LIMIT, MAX_STEPS_LIMIT, BatchCore, CounterRNG, StepResult, check_int
from gridworld.render import rgb_frame, text_frame

R_PENALTY = -0.05  # eq. 24, per step off the prey
R_SUCCESS = 0.05  # eq. 24, per step on the prey, times the number on it

# (d_row, d_col) of actions 0 up, 1 down, 2 left, 3 right, 4 stop
_MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]], dtype=np.int64)

# Render codes: empty, in some predator's vision, predator, prey, predator(s) on prey.
_CHARS = ".:XP@"
_PALETTE = np.array(
    [[255, 255, 255], [255, 236, 140], [210, 40, 40], [40, 170, 60], [120, 60, 160]], dtype=np.uint8
)


@dataclass(frozen=True)
class PredatorPreyConfig:
    """Parameters of one Predator-Prey task.

    Attributes:
        grid_size: side G of the square grid.
        n_agents: number of predators N; N + 1 must fit on the G * G cells.
        max_steps: T_max, the longest an episode lasts.
        vision: radius v of the (2v+1) x (2v+1) observation window, at most G - 1.
    """

    grid_size: int
    n_agents: int
    max_steps: int
    vision: int = 1

    def __post_init__(self) -> None:
        g = check_int("grid_size", self.grid_size, 2, MAX_GRID_LIMIT)
        object.__setattr__(self, "grid_size", g)
        n = check_int("n_agents", self.n_agents, 1, MAX_AGENTS_LIMIT)
        if n + 1 > g * g:
            raise ValueError(
                f"n_agents={n}: the predators and the prey need distinct cells, so on a "
                f"{g}x{g} grid ({g * g} cells) n_agents must be at most {g * g - 1}"
            )
        object.__setattr__(self, "n_agents", n)
        object.__setattr__(self, "max_steps", check_int("max_steps", self.max_steps, 1, MAX_STEPS_LIMIT))
        object.__setattr__(self, "vision", check_int("vision", self.vision, 0, g - 1))


class PredatorPreyCore(BatchCore):
    """B Predator-Prey envs stepped together with numpy (see the module docstring).

    The state is public so that tests and tools can place pieces after ``reset``
    (then call :meth:`observe` for the matching observation):

    Attributes:
        pred_pos: [B, N, 2] int64 (row, col) of each predator.
        prey_pos: [B, 2] int64 (row, col) of the prey.
        on_prey: [B, N] bool, predator is on the prey (and stays there).
        t: [B] int64, steps taken in the current episode.
        done: [B] bool, episode over.
        returns: [B, N] float64, each predator's return so far.

    Args:
        config: the task parameters.
        num_envs: B.
    """

    agent_prefix = "predator"
    action_names = ("up", "down", "left", "right", "stop")
    n_actions = 5

    def __init__(self, config: PredatorPreyConfig, num_envs: int = 1):
        if not isinstance(config, PredatorPreyConfig):
            raise ValueError(f"config={config!r}: must be a PredatorPreyConfig")
        self.config = config
        self.num_envs = check_int("num_envs", num_envs, 1)
        self.n_agents = config.n_agents
        self.max_steps = config.max_steps
        self._g = config.grid_size
        self._v = config.vision
        self._w = 2 * self._v + 1
        self.obs_dim = 3 * self._w * self._w + 2 + self.n_agents
        self._rng = CounterRNG(self.num_envs)

        b, n = self.num_envs, self.n_agents
        self.pred_pos = np.zeros((b, n, 2), dtype=np.int64)
        self.prey_pos = np.zeros((b, 2), dtype=np.int64)
        self.on_prey = np.zeros((b, n), dtype=bool)
        self.t = np.zeros(b, dtype=np.int64)
        self.done = np.ones(b, dtype=bool)
        self.returns = np.zeros((b, n), dtype=np.float64)
        self._started = False

        # Constant parts of the observation, built once.
        p = self._g + 2 * self._v
        self._id_onehot = np.eye(n, dtype=np.float32)
        self._grid_base = np.arange(b, dtype=np.int64)[:, None] * (p * p)  # env b's grid offset
        ring = np.ones((p, p), dtype=np.int64)
        ring[self._v : self._v + self._g, self._v : self._v + self._g] = 0
        self._outside = np.tile(2 * ring.ravel(), b)
        offsets = np.arange(self._w, dtype=np.int64)
        self._window_offsets = offsets[:, None] * p + offsets[None, :]

    # ------------------------------------------------------------- episode

    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Place predators and prey on distinct random cells in every env.

        Args:
            seed: env b is keyed with ``seed + b`` (or ``seed[b]`` from a list of B
                seeds); None continues the streams.

        Returns:
            (obs [B, N, D] float32, alive [B, N] bool, all True).
        """
        if seed is not None:
            self._rng.seed(seed)
        g, n = self._g, self.n_agents
        # The cells ordered by a uniform key each form a random permutation; its
        # first N + 1 cells are distinct by construction. One draw of G*G keys per
        # env keeps batched and single envs in step. argpartition finds those N + 1
        # smallest keys without sorting all G*G of them.
        keys = self._rng.random(g * g)
        head = np.argpartition(keys, n, axis=1)[:, : n + 1]
        order = np.argsort(np.take_along_axis(keys, head, axis=1), axis=1, kind="stable")
        cells = np.take_along_axis(head, order, axis=1)
        rc = np.stack(np.divmod(cells, g), axis=-1)
        self.pred_pos = rc[:, :n].copy()
        self.prey_pos = rc[:, n].copy()
        self.on_prey = np.zeros((self.num_envs, n), dtype=bool)
        self.t = np.zeros(self.num_envs, dtype=np.int64)
        self.done = np.zeros(self.num_envs, dtype=bool)
        self.returns = np.zeros((self.num_envs, n), dtype=np.float64)
        self._started = True
        return self.observe(), np.ones((self.num_envs, n), dtype=bool)

    def step(self, actions: np.ndarray) -> StepResult:
        """Move every predator, score eq. 24 and end finished episodes.

        Args:
            actions: [B, N] ints in [0, 4]; ignored for predators on the prey and for
                finished envs.

        Returns:
            A :class:`~gridworld.core.StepResult`; finished envs get zero rewards,
            zero observations and ``alive == False``.
        """
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        acts = self.check_actions(actions)
        active = ~self.done
        moving = active[:, None] & ~self.on_prey
        target = self.pred_pos + _MOVES[acts]
        np.maximum(target, 0, out=target)  # np.clip costs more per call
        np.minimum(target, self._g - 1, out=target)
        self.pred_pos = np.where(moving[..., None], target, self.pred_pos)

        on = np.all(self.pred_pos == self.prey_pos[:, None, :], axis=-1)
        n_on = on.sum(axis=1)
        rewards = np.where(on, R_SUCCESS * n_on[:, None], R_PENALTY)
        rewards = np.where(active[:, None], rewards, 0.0)
        self.on_prey = on
        self.returns += rewards
        self.t += active

        success = on.all(axis=1)
        finished = active & (success | (self.t >= self.max_steps))
        self.done = self.done | finished

        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for b in np.flatnonzero(finished):  # only the envs ending on this step
            steps = int(self.t[b])
            infos[b] = {
                "terminated": bool(success[b]),
                "metrics": {
                    "success": float(success[b]),
                    "steps": steps,
                    "steps_per_agent": steps / self.n_agents,
                    "avg_reward": float(self.returns[b].mean()),
                },
            }
        alive = np.repeat(~self.done[:, None], self.n_agents, axis=1)
        return StepResult(self.observe(), alive, rewards.astype(np.float32), self.done.copy(), infos)

    # --------------------------------------------------------- observation

    def observe(self) -> np.ndarray:
        """The observations [B, N, D] float32 of the current state (zero if done)."""
        b, n, g, v, w = self.num_envs, self.n_agents, self._g, self._v, self._w
        p = g + 2 * v
        # One int grid per env, padded by v so that every window is in range, holding
        # bit 0 prey, bit 1 outside, bits 2+ the number of predators; one gather
        # then reads all three channels of every window.
        grid = np.bincount(
            (self._grid_base + (self.pred_pos[..., 0] + v) * p + self.pred_pos[..., 1] + v).ravel(),
            minlength=b * p * p,
        )
        grid <<= 2
        grid += self._outside
        grid[self._grid_base[:, 0] + (self.prey_pos[:, 0] + v) * p + self.prey_pos[:, 1] + v] += 1
        # Window cell (k, l) of a predator at (row, col) is padded cell (row+k, col+l).
        corner = self._grid_base + self.pred_pos[..., 0] * p + self.pred_pos[..., 1]
        cells = grid.take(corner[..., None, None] + self._window_offsets)
        cells[:, :, v, v] -= 4  # a predator is not among the others it sees

        obs = np.empty((b, n, self.obs_dim), dtype=np.float32)
        window = obs[..., : 3 * w * w].reshape(b, n, w, w, 3)
        window[..., 0] = cells & 1
        window[..., 1] = cells >= 4
        window[..., 2] = (cells >> 1) & 1
        obs[..., 3 * w * w : 3 * w * w + 2] = self.pred_pos
        obs[..., 3 * w * w : 3 * w * w + 2] /= g - 1
        obs[..., 3 * w * w + 2 :] = self._id_onehot
        obs[self.done] = 0.0
        return obs

    # ------------------------------------------------------------- render

    def _codes(self, env_index: int) -> np.ndarray:
        if not 0 <= env_index < self.num_envs:
            raise ValueError(f"env_index={env_index!r}: must be in [0, {self.num_envs - 1}]")
        g, v = self._g, self._v
        codes = np.zeros((g, g), dtype=np.int64)
        for r, c in self.pred_pos[env_index]:
            codes[max(r - v, 0) : r + v + 1, max(c - v, 0) : c + v + 1] = 1
        pr, pc = self.prey_pos[env_index]
        codes[self.pred_pos[env_index, :, 0], self.pred_pos[env_index, :, 1]] = 2
        codes[pr, pc] = 4 if self.on_prey[env_index].any() else 3
        return codes

    def agent_cells(self) -> np.ndarray:
        """[B, N, 2] grid cell (row, col) of every predator."""
        return self.pred_pos.copy()

    def render_text(self, env_index: int = 0) -> str:
        """A text frame of env ``env_index`` with a header line (step, predators on prey).

        ``X`` predator, ``P`` prey, ``@`` predator(s) on the prey, ``:`` a cell that
        some predator sees, ``.`` empty.
        """
        codes = self._codes(env_index)
        header = (
            f"t={int(self.t[env_index])}/{self.max_steps} "
            f"on prey {int(self.on_prey[env_index].sum())}/{self.n_agents}"
            + (" (done)" if self.done[env_index] else "")
        )
        return text_frame(codes, _CHARS, header)

    def render_rgb(self, env_index: int = 0) -> np.ndarray:
        """An RGB frame [16G, 16G, 3] uint8 of env ``env_index``.

        Red predators, green prey, purple predator(s) on the prey, yellow cells that
        some predator sees.
        """
        return rgb_frame(self._codes(env_index), _PALETTE)
