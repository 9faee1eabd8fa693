"""Each plain-Python fast path (small batches, B = 1) against its numpy path.

The fast paths switch on a size threshold (a module constant). Each test plays
the same seeded episodes with random actions twice, once with every threshold
forced to 0 (numpy always) and once forced very high (plain Python always),
and asserts the two give the same observations, rewards, infos and metrics:
every state the random episodes reach is a test case of both paths.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import gridworld.core as core_mod
import gridworld.junction_layout as layout_mod
import gridworld.traffic_junction as tj_mod
from imanet_sumo import make_batch_env

THRESHOLDS = [(core_mod, "FEW_ACTIONS"), (tj_mod, "FEW_ARRIVAL_DRAWS"), (layout_mod, "_FEW_CARS")]


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def _play(env_id: str, num_envs: int, seed: int, **overrides) -> list:
    env = make_batch_env(env_id, num_envs, **overrides)
    try:
        rng = np.random.default_rng(seed)
        obs, alive = env.reset(seed=seed)
        out = [(obs, alive)]
        while True:
            res = env.step(rng.integers(0, env.n_actions, (env.num_envs, env.n_agents)))
            out.append((res.obs, res.alive, res.rewards, res.done, res.infos))
            if res.done.all():
                return out
    finally:
        env.close()


def _both_ways(monkeypatch, thresholds, play):
    with monkeypatch.context() as m:
        for mod, name in thresholds:
            m.setattr(mod, name, 0)
        numpy_path = play()
    with monkeypatch.context() as m:
        for mod, name in thresholds:
            m.setattr(mod, name, 10**9)
        python_path = play()
    return numpy_path, python_path


@pytest.mark.parametrize("env_id", ["grid-junction-easy", "grid-junction-medium", "grid-junction-hard"])
@pytest.mark.parametrize("num_envs", [1, 3])
def test_grid_junction_fast_paths_equal_numpy(monkeypatch, env_id, num_envs):
    for seed in range(4):  # dense arrivals too, so that slots fill and cars share cells
        for p in (None, 0.6):
            kw = {} if p is None else {"p_arrive": p}
            a, b = _both_ways(monkeypatch, THRESHOLDS, lambda: _play(env_id, num_envs, seed, **kw))
            assert _same(a, b), (env_id, num_envs, seed, p)


@pytest.mark.parametrize("env_id", ["predator-prey-small", "predator-prey-medium"])
def test_predator_prey_action_check_fast_path_equals_numpy(monkeypatch, env_id):
    a, b = _both_ways(monkeypatch, [(core_mod, "FEW_ACTIONS")], lambda: _play(env_id, 2, 0))
    assert _same(a, b)


@pytest.mark.sumo
@pytest.mark.parametrize("env_id", ["sumo-junction-easy", "sumo-kinematic-hard"])
def test_sumo_same_cell_pairs_fast_path_equals_numpy(monkeypatch, env_id):
    import imanet_sumo.sumo_junction as sumo_mod

    thresholds = [*THRESHOLDS, (sumo_mod, "FEW_SLOTS")]
    a, b = _both_ways(monkeypatch, thresholds, lambda: _play(env_id, 1, 2, p_arrive=0.5, max_steps=30))
    assert _same(a, b)
    pairs = sum(len(step[4][0]["grid_collision_pairs"]) for step in a[1:])
    assert pairs > 0  # the pair search had pairs to find


def test_bad_actions_are_refused_on_both_paths(monkeypatch):
    env = make_batch_env("grid-junction-easy", 2)
    env.reset(seed=0)
    for value in (0, 10**9):
        monkeypatch.setattr(core_mod, "FEW_ACTIONS", value)
        with pytest.raises(ValueError, match="action 2: must be in"):
            env.check_actions(np.full((2, env.n_agents), 2))
        with pytest.raises(ValueError, match="action -1"):
            env.check_actions(np.full((2, env.n_agents), -1))
