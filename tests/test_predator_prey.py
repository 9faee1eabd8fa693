"""Predator-Prey rules (TASKS.md, paper eq. 24) on scripted episodes and random ones."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridworld.predator_prey import PredatorPreyConfig, PredatorPreyCore
from imanet_sumo import make_batch_env, make_env

UP, DOWN, LEFT, RIGHT, STOP = range(5)


def placed_core(pred, prey, grid_size=4, max_steps=20, vision=1, num_envs=1):
    """A core after reset with its pieces moved to ``pred`` / ``prey`` in every env."""
    core = PredatorPreyCore(PredatorPreyConfig(grid_size, len(pred), max_steps, vision), num_envs)
    core.reset(seed=0)
    core.pred_pos[:] = np.array(pred, dtype=np.int64)
    core.prey_pos[:] = np.array(prey, dtype=np.int64)
    core.on_prey[:] = np.all(core.pred_pos == core.prey_pos[:, None, :], axis=-1)
    return core


def window(obs_row, channel, w=3):
    """One channel of the W x W window from one agent's observation vector."""
    return obs_row[: 3 * w * w].reshape(w, w, 3)[:, :, channel]


# A 3-predator episode on 4x4 with the prey at (1, 1): predator 0 arrives at step 1,
# predator 1 at step 2, predator 2 at step 3 (when it moves) or never (when it stops).
SCRIPT_START = [[1, 0], [3, 1], [0, 3]]
SCRIPT_PREY = [1, 1]
SCRIPT_ACTIONS = [[RIGHT, UP, LEFT], [LEFT, UP, DOWN], [DOWN, RIGHT, LEFT]]


def test_scripted_episode_rewards_follow_eq24_exactly():
    core = placed_core(SCRIPT_START, SCRIPT_PREY)
    expected = [[0.05, -0.05, -0.05], [0.10, 0.10, -0.05], [0.15, 0.15, 0.15]]
    for t, (acts, want) in enumerate(zip(SCRIPT_ACTIONS, expected)):
        res = core.step(np.array([acts]))
        assert res.rewards.dtype == np.float32
        np.testing.assert_array_equal(res.rewards[0], np.array(want, dtype=np.float32))
        assert bool(res.done[0]) == (t == 2)
    np.testing.assert_array_equal(core.pred_pos[0], [[1, 1], [1, 1], [1, 1]])


def test_scripted_success_ends_terminated_with_metrics():
    core = placed_core(SCRIPT_START, SCRIPT_PREY)
    for acts in SCRIPT_ACTIONS[:2]:
        res = core.step(np.array([acts]))
        assert res.infos[0] == {} and res.alive.all()
    res = core.step(np.array([SCRIPT_ACTIONS[2]]))
    assert res.done[0] and not res.alive.any()
    assert res.infos[0]["terminated"] is True
    m = res.infos[0]["metrics"]
    assert m["success"] == 1.0 and m["steps"] == 3 and m["steps_per_agent"] == 1.0
    # returns 0.05+0.10+0.15, -0.05+0.10+0.15, -0.05-0.05+0.15
    assert m["avg_reward"] == pytest.approx((0.30 + 0.20 + 0.05) / 3, abs=1e-12)


def test_episode_at_max_steps_is_a_failure_not_terminated():
    core = placed_core(SCRIPT_START, SCRIPT_PREY, max_steps=3)
    actions = SCRIPT_ACTIONS[:2] + [[DOWN, RIGHT, STOP]]  # predator 2 stays beside the prey
    for acts in actions[:2]:
        assert not core.step(np.array([acts])).done[0]
    res = core.step(np.array([actions[2]]))
    np.testing.assert_array_equal(res.rewards[0], np.array([0.10, 0.10, -0.05], dtype=np.float32))
    assert res.done[0] and res.infos[0]["terminated"] is False
    m = res.infos[0]["metrics"]
    assert m == pytest.approx(
        {"success": 0.0, "steps": 3, "steps_per_agent": 1.0,
         "avg_reward": ((0.05 + 0.10 + 0.10) + (-0.05 + 0.10 + 0.10) + (-0.15)) / 3},
        abs=1e-12,
    )


def test_random_policy_never_outlives_max_steps():
    core = make_batch_env("predator-prey-large", num_envs=8)
    core.reset(seed=5)
    rng = np.random.default_rng(0)
    ended_at = np.full(8, -1)
    for t in range(1, core.max_steps + 1):
        res = core.step(rng.integers(0, 5, (8, core.n_agents)))
        for b, info in enumerate(res.infos):
            if "metrics" in info:
                assert ended_at[b] == -1
                ended_at[b] = t
                assert info["metrics"]["steps"] == t
                assert info["terminated"] == (info["metrics"]["success"] == 1.0)
                assert info["terminated"] or t == core.max_steps
    assert res.done.all() and (ended_at >= 1).all()


@pytest.mark.parametrize("action", range(5))
def test_predator_on_prey_stays_whatever_it_does(action):
    core = placed_core([[2, 2], [0, 0]], [2, 2])
    for _ in range(3):
        res = core.step(np.array([[action, STOP]]))
        np.testing.assert_array_equal(core.pred_pos[0, 0], [2, 2])
        assert core.on_prey[0, 0]
        assert res.rewards[0, 0] == np.float32(0.05) and res.rewards[0, 1] == np.float32(-0.05)


def test_predator_reaching_prey_is_frozen_afterwards():
    core = placed_core([[2, 1], [0, 0]], [2, 2])
    core.step(np.array([[RIGHT, STOP]]))
    assert core.on_prey[0, 0]
    core.step(np.array([[LEFT, STOP]]))
    np.testing.assert_array_equal(core.pred_pos[0, 0], [2, 2])


@pytest.mark.parametrize(
    "start, action, end",
    [
        ([0, 0], UP, [0, 0]), ([0, 0], LEFT, [0, 0]), ([3, 3], DOWN, [3, 3]), ([3, 3], RIGHT, [3, 3]),
        ([0, 2], UP, [0, 2]), ([2, 0], LEFT, [2, 0]),
        ([1, 1], UP, [0, 1]), ([1, 1], DOWN, [2, 1]), ([1, 1], LEFT, [1, 0]), ([1, 1], RIGHT, [1, 2]),
        ([1, 1], STOP, [1, 1]),
    ],
)
def test_moves_and_moves_off_the_grid_stay_put(start, action, end):
    core = placed_core([start], [3, 0])
    core.step(np.array([[action]]))
    np.testing.assert_array_equal(core.pred_pos[0, 0], end)


def test_finished_env_is_frozen_while_others_run():
    core = placed_core([[1, 0]], [1, 1], num_envs=2)
    core.pred_pos[1] = [[3, 3]]
    res = core.step(np.array([[RIGHT], [UP]]))  # env 0 succeeds, env 1 goes on
    assert res.done.tolist() == [True, False] and "metrics" in res.infos[0] and res.infos[1] == {}
    before = core.pred_pos[0].copy()
    for _ in range(3):
        res = core.step(np.array([[LEFT], [UP]]))
        assert res.done[0] and not res.alive[0].any() and res.alive[1].all()
        assert not res.obs[0].any() and res.obs[1].any()
        assert res.rewards[0, 0] == 0.0 and res.infos[0] == {}
    np.testing.assert_array_equal(core.pred_pos[0], before)
    assert core.t.tolist() == [1, 4]


def test_observation_layout():
    # Predators 0 at the corner (0, 0), 1 and 2 together at (1, 1), prey at (0, 1).
    core = placed_core([[0, 0], [1, 1], [1, 1]], [0, 1])
    obs = core.observe()
    assert obs.shape == (1, 3, 3 * 9 + 2 + 3) == (1, 3, core.obs_dim) and obs.dtype == np.float32
    o0, o1 = obs[0, 0], obs[0, 1]
    np.testing.assert_array_equal(window(o0, 0), [[0, 0, 0], [0, 0, 1], [0, 0, 0]])  # prey right
    np.testing.assert_array_equal(window(o0, 1), [[0, 0, 0], [0, 0, 0], [0, 0, 1]])  # presence, not 2
    np.testing.assert_array_equal(window(o0, 2), [[1, 1, 1], [1, 0, 0], [1, 0, 0]])  # outside
    np.testing.assert_array_equal(window(o1, 0), [[0, 1, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(window(o1, 1), [[1, 0, 0], [0, 1, 0], [0, 0, 0]])  # own cell: the other
    assert not window(o1, 2).any()
    np.testing.assert_array_equal(o0[27:29], [0.0, 0.0])
    np.testing.assert_allclose(o1[27:29], [1 / 3, 1 / 3])
    np.testing.assert_array_equal(obs[0, :, 29:], np.eye(3))


def test_lone_predator_does_not_see_itself_and_vision_sets_window():
    core = placed_core([[2, 2]], [0, 0], grid_size=5, vision=2)
    obs = core.observe()
    assert core.obs_dim == 3 * 25 + 2 + 1 == obs.shape[-1]
    assert not window(obs[0, 0], 1, w=5).any()
    assert window(obs[0, 0], 0, w=5)[0, 0] == 1.0 and not window(obs[0, 0], 2, w=5).any()
    assert obs.min() >= 0.0 and obs.max() <= 1.0


def test_start_cells_distinct_and_prey_spread_over_cells():
    core = PredatorPreyCore(PredatorPreyConfig(2, 3, 5), num_envs=500)  # fills all 4 cells
    core.reset(seed=1)
    cells = np.concatenate([core.pred_pos, core.prey_pos[:, None]], axis=1) @ np.array([2, 1])
    assert (np.sort(cells, axis=1) == np.arange(4)).all()
    counts = np.bincount(cells[:, -1], minlength=4)
    assert counts.min() > 90  # about 125 each
    crowded = make_batch_env("predator-prey-crowded", num_envs=200)
    crowded.reset(seed=2)
    flat = np.concatenate([crowded.pred_pos, crowded.prey_pos[:, None]], axis=1) @ np.array([10, 1])
    assert all(len(set(row)) == 11 for row in flat.tolist())
    assert not crowded.on_prey.any()


def _rollout(core, seed, actions, episodes=2):
    """Concatenated obs/rewards/done/infos of ``episodes`` episodes (second reset unseeded)."""
    out = []
    for e in range(episodes):
        obs, alive = core.reset(seed=seed if e == 0 else None)
        out.append((obs.copy(), alive.copy(), core.pred_pos.copy(), core.prey_pos.copy()))
        for acts in actions:
            res = core.step(acts)
            out.append((res.obs, res.rewards, res.done, res.infos))
    return out


@settings(max_examples=25, deadline=None)
@given(
    num_envs=st.integers(1, 4),
    seed=st.integers(0, 2**40),
    scenario=st.sampled_from(["small", "medium", "sparse"]),
    data=st.data(),
)
def test_batch_equals_single_envs_seeded_s_plus_b(num_envs, seed, scenario, data):
    env_id = f"predator-prey-{scenario}"
    batch = make_batch_env(env_id, num_envs=num_envs)
    n_steps = data.draw(st.integers(1, batch.max_steps + 2))
    flat = data.draw(st.lists(st.integers(0, 4), min_size=n_steps * num_envs * batch.n_agents,
                              max_size=n_steps * num_envs * batch.n_agents))
    actions = np.array(flat, dtype=np.int64).reshape(n_steps, num_envs, batch.n_agents)
    got = _rollout(batch, seed, actions)
    for b in range(num_envs):
        single = _rollout(make_batch_env(env_id, num_envs=1), seed + b, actions[:, b : b + 1])
        for g, s in zip(got, single):
            for ga, sa in zip(g[:-1], s[:-1]):
                np.testing.assert_array_equal(ga[b], sa[0])
            if isinstance(g[-1], list):
                assert g[-1][b] == s[-1][0]
            else:
                np.testing.assert_array_equal(g[-1][b], s[-1][0])


def test_same_seed_same_episode_and_streams_move_on():
    a, b = make_batch_env("predator-prey-normal", 3), make_batch_env("predator-prey-normal", 3)
    a.reset(seed=7)
    b.reset(seed=7)
    np.testing.assert_array_equal(a.pred_pos, b.pred_pos)
    first = a.pred_pos.copy()
    a.reset()
    assert not np.array_equal(first, a.pred_pos)
    assert not np.array_equal(first[0], first[1])


def test_parallel_env_reports_termination_and_truncation():
    env = make_env("predator-prey-small")
    env.reset(seed=0)
    core = env.core
    core.pred_pos[:] = [[1, 0], [1, 2], [0, 1]]
    core.prey_pos[:] = [1, 1]
    _, rewards, term, trunc, infos = env.step({"predator_0": RIGHT, "predator_1": LEFT, "predator_2": DOWN})
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert rewards["predator_0"] == pytest.approx(0.15) and infos["predator_0"]["metrics"]["steps"] == 1
    env.reset(seed=0)
    for _ in range(env.core.max_steps):
        _, _, term, trunc, _ = env.step({a: STOP for a in env.agents})
    assert all(trunc.values()) and not any(term.values())


def test_render_shows_pieces():
    core = placed_core([[0, 0], [1, 1]], [1, 1])
    text = core.render_text(0)
    lines = text.splitlines()
    assert lines[0].startswith("t=0/20") and "on prey 1/2" in lines[0]
    assert lines[1][0] == "X" and lines[2][1] == "@" and lines[4][3] == "."
    assert lines[3][2] == ":"  # in predator 1's window
    core.on_prey[:] = False
    core.pred_pos[0, 1] = [3, 3]
    assert core.render_text(0).splitlines()[2][1] == "P"
    img = core.render_rgb(0)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert img[16 + 8, 16 + 8].tolist() == [40, 170, 60]  # prey cell is green
    assert img[48 + 8, 48 + 8].tolist() == [210, 40, 40]  # predator cell is red
    with pytest.raises(ValueError, match="env_index=1"):
        core.render_text(1)


@pytest.mark.parametrize(
    "overrides, needle",
    [
        ({"n_agents": 0}, "n_agents=0"),
        ({"n_agents": 16}, "n_agents=16"),
        ({"n_agents": 2.5}, "n_agents=2.5"),
        ({"grid_size": 1}, "grid_size=1"),
        ({"max_steps": 0}, "max_steps=0"),
        ({"vision": -1}, "vision=-1"),
        ({"vision": 4}, "vision=4"),
        ({"vision": True}, "vision=True"),
        ({"speed": 2}, "speed"),
    ],
)
def test_bad_overrides_raise_value_error_naming_the_value(overrides, needle):
    with pytest.raises(ValueError, match=needle):
        make_batch_env("predator-prey-small", num_envs=1, **overrides)
    with pytest.raises(ValueError, match=needle):
        make_env("predator-prey-small", **overrides)


def test_too_many_predators_message_names_the_limit():
    with pytest.raises(ValueError, match=r"4x4 grid \(16 cells\).*at most 15"):
        PredatorPreyConfig(4, 16, 20)


def test_bad_actions_and_step_before_reset():
    core = make_batch_env("predator-prey-small", num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.zeros((2, 3), dtype=np.int64))
    core.reset(seed=0)
    with pytest.raises(ValueError, match="action 5"):
        core.step(np.full((2, 3), 5))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        core.step(np.zeros((1, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="num_envs=0"):
        PredatorPreyCore(PredatorPreyConfig(4, 3, 20), num_envs=0)
