"""The batched environment interface shared by every task, grid and SUMO alike.

A *batch core* steps B independent copies of one task at once with numpy arrays:

    core.reset(seed)     -> (obs [B, N, D] float32, alive [B, N] bool)
    core.step(actions)   -> StepResult(obs, alive, rewards, done, infos)

N is the number of agent slots (predators, or the N_max car slots). A slot whose
``alive`` is False holds no agent: its observation is zero, it gets no reward and
it must be masked out of communication and of the loss. ``rewards[b, i]`` is the
reward for the action that slot i took on the observation it was given before the
step. There is no auto-reset: once ``done[b]`` is True, env b stays frozen (zero
observations, nobody alive) until the next ``reset``. On the one step on which
env b finishes, ``infos[b]["metrics"]`` holds the episode metrics (a flat dict of
numbers: at least success, steps, steps_per_agent, avg_reward) and
``infos[b]["terminated"]`` says whether the task was solved early (True) or the
episode hit T_max (False).

Randomness comes only from :class:`CounterRNG`, seeded through ``reset(seed=...)``:
env b of a batch seeded with ``seed`` draws exactly what a single env seeded with
``seed + b`` draws, so batched and single envs give identical episodes.
"""

from __future__ import annotations

import abc
import math
from dataclasses import fields
from typing import Any, NamedTuple, Sequence

import numpy as np


class StepResult(NamedTuple):
    """What one batched step returns (shapes for B envs and N slots)."""

    obs: np.ndarray  # [B, N, D] float32, zero for dead slots and finished envs
    alive: np.ndarray  # [B, N] bool, slots that act on the next step
    rewards: np.ndarray  # [B, N] float32, reward for the action just taken
    done: np.ndarray  # [B] bool, episode over (on this step or before)
    infos: list[dict[str, Any]]  # per env; "metrics" on the step the episode ended


# --------------------------------------------------------------------------- RNG

_MASK64 = np.uint64(0xFFFFFFFFFFFFFFFF)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser: a bijective, well-mixed hash of uint64 values."""
    with np.errstate(over="ignore"):
        x = x + _GOLDEN
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return x ^ (x >> np.uint64(31))


class CounterRNG:
    """Counter-based random numbers for B envs at once, one independent stream each.

    Why not one ``np.random.Generator`` per env: drawing from B generators needs a
    Python loop over envs on every step, which dominates a batched step. Here a
    draw is a vectorised hash of (env key, counter, index), so one call serves all
    envs, and env b's numbers depend only on its own key. Every draw advances the
    counter by the same amount for all envs, so a batch and B single envs stay in
    step as long as they make the same calls with the same shapes.
    """

    def __init__(self, num_envs: int):
        self.num_envs = num_envs
        self._keys = np.zeros(num_envs, dtype=np.uint64)
        self._counter = 0
        self.seed(None)

    def seed(self, seed: int | Sequence[int] | None) -> None:
        """Key env b with ``seed + b``, or with ``seed[b]`` for a list of B seeds (envs of
        several runs in one batch); ``None`` takes fresh entropy from the OS."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**62))
        base = np.asarray(env_seeds(seed, self.num_envs), dtype=np.uint64)
        # Two rounds so that neighbouring seeds give unrelated keys.
        self._keys = _splitmix64(_splitmix64(base))
        self._counter = 0

    def _bits(self, shape: tuple[int, ...]) -> np.ndarray:
        size = math.prod(shape)
        idx = np.arange(size, dtype=np.uint64) + np.uint64(self._counter)
        self._counter += size
        with np.errstate(over="ignore"):
            x = self._keys[:, None] ^ (idx[None, :] * np.uint64(0xD1B54A32D192ED03))
        return _splitmix64(x).reshape((self.num_envs, *shape))

    def random(self, *shape: int) -> np.ndarray:
        """Uniform floats in [0, 1), shape [B, *shape]."""
        return (self._bits(shape) >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53)

    def integers(self, high: int | np.ndarray, *shape: int) -> np.ndarray:
        """Uniform integers in [0, high), shape [B, *shape]; ``high`` may broadcast."""
        u = self.random(*shape)
        return np.minimum((u * high).astype(np.int64), np.asarray(high) - 1)


# ----------------------------------------------------------------- validation


def env_seeds(seed: int | Sequence[int], num_envs: int) -> list[int]:
    """The seed of each of B envs: ``seed + b``, or ``seed[b]`` for a list of B seeds.

    A batch keyed either way gives env b the episodes of a single env seeded
    with its own seed; lists let one batch hold the envs of several runs.
    """
    def bad(value: Any) -> bool:
        return isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0

    if isinstance(seed, (list, tuple, np.ndarray)):
        if len(seed) != num_envs or any(bad(s) for s in seed):
            raise ValueError(f"seed={list(seed)!r}: a list of seeds must hold {num_envs} non-negative integers, "
                             "one per env")
        return [int(s) % 2**64 for s in seed]
    if bad(seed):
        raise ValueError(f"seed={seed!r}: must be a non-negative integer (or a list of one per env)")
    return [(int(seed) + b) % 2**64 for b in range(num_envs)]

#: The longest episode any task accepts (T_max). The paper's are 20 to 80 steps;
#: training keeps a whole episode of every env in memory, and without a bound a
#: typo such as max_steps=100000000 was accepted and then filled the memory.
MAX_STEPS_LIMIT = 10_000
#: Up to this many actions, :meth:`BatchCore.check_actions` checks them in plain Python
#: (tests force both paths: ``tests/test_fast_paths.py``).
FEW_ACTIONS = 64
#: The most agents (slots) and the widest grid any task accepts: an observation
#: holds one-hot slots and cells, so memory grows with their square.
MAX_AGENTS_LIMIT = 256
MAX_GRID_LIMIT = 200


def check_int(name: str, value: Any, low: int, high: int | None = None) -> int:
    """Return ``value`` as int, or raise a ValueError that names it and the range."""
    allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r}: must be an integer {allowed}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name}={value!r}: must be an integer {allowed}")
    return int(value)


def check_float(name: str, value: Any, low: float, high: float) -> float:
    """Return ``value`` as float, or raise a ValueError that names it and the range."""
    allowed = f"[{low:g}, {high:g}]"  # 1e+12, not 1000000000000.0
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r}: must be a number in {allowed}")
    if not (low <= float(value) <= high) or math.isnan(float(value)):
        raise ValueError(f"{name}={value!r}: must be in {allowed}")
    return float(value)


def config_from_overrides(cls: type, defaults: dict[str, Any], overrides: dict[str, Any], env_id: str):
    """Build the dataclass ``cls`` from defaults plus overrides, rejecting unknown keys."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(
            f"{env_id}: unknown parameter(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}"
        )
    return cls(**{**defaults, **overrides})


# ------------------------------------------------------------------ base class


class BatchCore(abc.ABC):
    """Base of every batched task. Subclasses set the attributes in ``__init__``.

    Attributes:
        num_envs: B, the number of envs stepped together.
        n_agents: N, the number of agent slots per env.
        obs_dim: D, the length of one agent's observation vector.
        n_actions: the size of each agent's discrete action space.
        max_steps: T_max, the longest an episode can last.
        agent_prefix: the PettingZoo agent name stem ("predator", "car").
        action_names: one label per action, for rendering and docs.
    """

    num_envs: int
    n_agents: int
    obs_dim: int
    n_actions: int
    max_steps: int
    agent_prefix: str
    action_names: tuple[str, ...]

    @abc.abstractmethod
    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in every env; return (obs, alive).

        ``seed`` re-keys the random streams (env b gets ``seed + b``, or
        ``seed[b]`` from a list of B seeds, see :func:`env_seeds`); ``None``
        continues them.
        """

    @abc.abstractmethod
    def step(self, actions: np.ndarray) -> StepResult:
        """Apply ``actions`` [B, N] (ignored for dead slots and finished envs)."""

    def render_text(self, env_index: int = 0) -> str:
        """An ANSI/text frame of env ``env_index``."""
        raise NotImplementedError

    def render_rgb(self, env_index: int = 0) -> np.ndarray:
        """An RGB frame [H, W, 3] uint8 of env ``env_index``."""
        raise NotImplementedError

    def agent_cells(self) -> np.ndarray | None:
        """Grid cell (row, col) of every slot now, [B, N, 2] int (anything for dead
        slots), for analyses of who listens to whom; None where a task has no grid."""
        return None

    def agent_positions(self) -> np.ndarray | None:
        """(x, y) metres of every slot now, [B, N, 2] float, where a task has no grid
        (a SUMO network); None elsewhere."""
        return None

    def close(self) -> None:
        """Release resources (SUMO processes); grid cores hold none."""

    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate an action array of shape [B, N] with values in range."""
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, self.n_agents):
            raise ValueError(
                f"actions of shape {actions.shape}: must be ({self.num_envs}, {self.n_agents})"
            )
        if actions.dtype.kind not in "iu":  # np.issubdtype(dtype, np.integer), several times cheaper
            raise ValueError(f"actions of dtype {actions.dtype}: must be integers")
        if actions.size <= FEW_ACTIONS:  # small batches: Python's min/max beat numpy's per-call overhead
            values = actions.reshape(-1).tolist()
            in_range = not values or (min(values) >= 0 and max(values) < self.n_actions)
        else:
            in_range = not ((actions < 0) | (actions >= self.n_actions)).any()
        if not in_range:
            bad = (actions < 0) | (actions >= self.n_actions)
            raise ValueError(
                f"action {int(actions[bad][0])}: must be in [0, {self.n_actions - 1}] "
                f"({', '.join(self.action_names)})"
            )
        return actions.astype(np.int64, copy=False)
