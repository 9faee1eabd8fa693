"""One conformance suite over every registered env id, grid and SUMO alike.

Each id gets PettingZoo's ``parallel_api_test``, a seed test, both render modes
and the batch-interface contract of docs/CONTRACTS.md. Every id's module must
import: a renamed or missing module is a failure, never a skip.

SUMO envs are run one at a time and always closed: libsumo allows a single live
simulation per process.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from imanet_sumo import ENV_IDS, env_spec, make_batch_env, make_env
from imanet_sumo.registry import SUMO_FAMILIES

REQUIRED_METRICS = {"success", "steps", "steps_per_agent", "avg_reward"}
JUNCTION_METRICS = {"collisions", "cars_entered", "cars_completed", "travel_steps"}


def _param(env_id: str):
    marks = [pytest.mark.sumo] if env_spec(env_id).family in SUMO_FAMILIES else []
    return pytest.param(env_id, marks=marks, id=env_id)


ALL_IDS = [_param(e) for e in ENV_IDS]


def _short(env_id: str) -> dict:
    """Overrides that keep SUMO episodes short; grid envs run as registered; the
    any-network env on the easy level's network (its routes derived from it)."""
    if env_spec(env_id).family == "sumo-intersection":
        import networks

        return {"max_steps": 12, "p_arrive": 0.5, "n_max": 4, "net_file": str(networks.network_files("easy")["net"])}
    return {"max_steps": 12} if env_spec(env_id).family in SUMO_FAMILIES else {}


def _rollout(env_id: str, seed: int, n_steps: int) -> list:
    """(observations, rewards, terminations, truncations, infos) of one seeded episode."""
    env = make_env(env_id, **_short(env_id))
    try:
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        frames = [({a: o.copy() for a, o in obs.items()},)]
        for _ in range(n_steps):
            if not env.agents:
                break
            actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(actions)
            frames.append(({a: o.copy() for a, o in obs.items()}, rew, term, trunc, copy.deepcopy(infos)))
        return frames
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_parallel_api(env_id):
    env = make_env(env_id, **_short(env_id))
    try:
        parallel_api_test(env, num_cycles=30 if env_spec(env_id).family in SUMO_FAMILIES else 200)
    finally:
        env.close()


def _assert_same(a, b, where: str = "") -> None:
    """``a == b`` all the way down (dicts, lists, arrays; NaN equals NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, (np.ndarray, np.generic, float, int)) and not isinstance(a, bool):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)
    else:
        assert a == b, where


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_same_seed_same_episode(env_id):
    first = _rollout(env_id, seed=5, n_steps=40)
    second = _rollout(env_id, seed=5, n_steps=40)
    assert len(first) == len(second) > 1
    for fa, fb in zip(first, second):
        assert len(fa) == len(fb)
        for part_a, part_b in zip(fa, fb):  # infos too: metrics, collisions, SSM conflicts
            _assert_same(part_a, part_b)
    other = _rollout(env_id, seed=6, n_steps=40)
    assert any(
        not np.array_equal(fa[0][a], fo[0][a]) for fa, fo in zip(first, other) for a in fa[0]
    ), "seeds 5 and 6 gave the same observations"


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_render_modes(env_id):
    for mode in ("ansi", "rgb_array"):
        env = make_env(env_id, render_mode=mode, **_short(env_id))
        try:
            env.reset(seed=0)
            env.step({a: 0 for a in env.agents})
            frame = env.render()
        finally:
            env.close()
        if mode == "ansi":
            assert isinstance(frame, str) and frame.count("\n") >= 3
        else:
            assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
            assert frame.std() > 0  # not a blank image


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_batch_contract(env_id):
    """Shapes, dead-slot masking, freezing and metrics of docs/CONTRACTS.md."""
    core = make_batch_env(env_id, 2, **_short(env_id))
    try:
        b, n, d = core.num_envs, core.n_agents, core.obs_dim
        obs, alive = core.reset(seed=3)
        assert obs.shape == (b, n, d) and obs.dtype == np.float32
        assert alive.shape == (b, n) and alive.dtype == bool
        rng = np.random.default_rng(0)
        done = np.zeros(b, dtype=bool)
        for _ in range(core.max_steps):
            res = core.step(rng.integers(0, core.n_actions, (b, n)))
            assert res.obs.shape == (b, n, d) and res.rewards.shape == (b, n)
            assert res.rewards.dtype == np.float32 and res.done.shape == (b,)
            assert not res.obs[~res.alive].any(), "dead slots must see zeros"
            assert not res.rewards[~alive].any(), "a slot with no agent got a reward"
            for e in range(b):
                if res.done[e] and not done[e]:
                    keys = set(res.infos[e]["metrics"])
                    assert REQUIRED_METRICS <= keys
                    if "junction" in env_id:
                        assert JUNCTION_METRICS <= keys
                    assert isinstance(res.infos[e]["terminated"], bool)
                else:
                    assert "metrics" not in res.infos[e]
            assert not res.alive[res.done].any() and not res.obs[res.done].any()
            done, alive = res.done, res.alive
        assert done.all(), f"not finished after max_steps={core.max_steps}"
    finally:
        core.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_a_list_of_seeds_gives_each_env_its_single_episode(env_id):
    """reset(seed=[s_0, .., s_B-1]) plays env b as a single env seeded s_b (how runs share one batch)."""
    seeds = [11, 2, 40]
    core = make_batch_env(env_id, len(seeds), **_short(env_id))
    rng = np.random.default_rng(0)
    try:
        obs, _ = core.reset(seed=seeds)
        frames, actions = [obs.copy()], []
        for _ in range(core.max_steps):
            actions.append(rng.integers(0, core.n_actions, (len(seeds), core.n_agents)))
            res = core.step(actions[-1])
            frames.append((res.obs.copy(), res.rewards.copy(), res.done.copy()))
            if res.done.all():
                break
        for bad in ([1, 2], [1, -2, 3], [1, 2.5, 3]):
            with pytest.raises(ValueError, match="one per env"):
                core.reset(seed=bad)
    finally:
        core.close()
    for b, seed in enumerate(seeds):
        single = make_batch_env(env_id, 1, **_short(env_id))
        try:
            obs, _ = single.reset(seed=seed)
            assert np.array_equal(obs[0], frames[0][b])
            for t, act in enumerate(actions):
                res = single.step(act[b:b + 1])
                batch_obs, batch_rew, batch_done = frames[t + 1]
                assert np.array_equal(res.obs[0], batch_obs[b]) and np.array_equal(res.rewards[0], batch_rew[b])
                if res.done[0]:
                    assert batch_done[b]
                    break
        finally:
            single.close()
