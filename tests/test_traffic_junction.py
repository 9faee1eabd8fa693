"""Grid Traffic Junction: hand-built situations, eq. 27 rewards, properties, batching."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridworld.junction_layout import LEVELS, car_cells
from gridworld.traffic_junction import BRAKE, FORWARD, TrafficJunctionConfig, TrafficJunctionCore
from imanet_sumo import make_batch_env, make_env

F, S = FORWARD, BRAKE  # forward, stay (brake)


def make_core(num_envs: int = 1, **kw) -> TrafficJunctionCore:
    """An easy-level core (route 0 = E3 along row 3, route 1 = S3 down column 3)."""
    cfg = {"level": "easy", "grid_size": 7, "n_max": 4, "p_arrive": 0.0, "max_steps": 20, **kw}
    return TrafficJunctionCore(TrafficJunctionConfig(**cfg), num_envs=num_envs)


def place(core: TrafficJunctionCore, env: int, slot: int, route: int, progress: int = 0) -> None:
    """Put a fresh car (tau 0, no action yet) into a slot, as an arrival would."""
    core.alive[env, slot] = True
    core.route[env, slot] = route
    core.progress[env, slot] = progress
    core.tau[env, slot] = 0
    core.last_action[env, slot] = -1
    core.cars_entered[env] += 1


def cell_of(core: TrafficJunctionCore, env: int, slot: int) -> tuple[int, int]:
    r, c = car_cells(core.layout, core.route[env, slot], core.progress[env, slot])
    return int(r), int(c)


def act(core: TrafficJunctionCore, *per_slot: int) -> np.ndarray:
    a = np.zeros((core.num_envs, core.n_agents), dtype=np.int64)
    a[0, : len(per_slot)] = per_slot
    return a


# ------------------------------------------------------------------ situations


def test_easy_routes_are_the_two_crossing_roads():
    core = make_core()
    assert core.layout.routes[0].cells[3] == (3, 3) == core.layout.routes[1].cells[3]
    assert core.obs_dim == 4 + 2 + 13 + 9 + 2


def test_two_cars_entering_the_junction_collide_and_keep_going():
    core = make_core(max_steps=10)
    core.reset(seed=0)
    place(core, 0, 0, route=0, progress=2)  # (3, 2), west of the junction
    place(core, 0, 1, route=1, progress=2)  # (2, 3), north of it
    res = core.step(act(core, F, F))
    assert cell_of(core, 0, 0) == cell_of(core, 0, 1) == (3, 3)
    np.testing.assert_allclose(res.rewards[0, :2], [-10.01, -10.01], rtol=0, atol=1e-6)
    assert core.collisions[0] == 1
    assert res.alive[0, :2].all()  # nobody is removed by a collision

    res = core.step(act(core, F, F))
    assert cell_of(core, 0, 0) == (3, 4) and cell_of(core, 0, 1) == (4, 3)
    np.testing.assert_allclose(res.rewards[0, :2], [-0.02, -0.02], rtol=0, atol=1e-6)
    assert core.collisions[0] == 1
    for _ in range(8):
        res = core.step(act(core, S, S))
    assert res.done[0]
    m = res.infos[0]["metrics"]
    assert m["success"] == 0.0 and m["collisions"] == 1.0 and m["cars_entered"] == 2.0


def test_a_braking_car_stays_and_a_forward_car_advances():
    core = make_core()
    core.reset(seed=0)
    place(core, 0, 0, route=0, progress=1)
    place(core, 0, 2, route=1, progress=4)
    core.step(act(core, S, 0, F))
    assert core.progress[0, 0] == 1 and core.progress[0, 2] == 5
    assert core.last_action[0, 0] == BRAKE and core.last_action[0, 2] == FORWARD
    assert core.tau[0, 0] == 1 == core.tau[0, 2]  # braking still counts time


def test_car_leaves_after_its_last_cell_and_slot_is_reused_only_next_step():
    core = make_core(n_max=1, p_arrive=1.0, max_steps=20)
    obs, alive = core.reset(seed=3)
    # One slot, both points want a car: the first point (E3, route 0) wins.
    assert alive[0, 0] and core.route[0, 0] == 0 and core.progress[0, 0] == 0
    assert core.cars_entered[0] == 1
    for k in range(6):  # progress 0 -> 6, the last of the route's 7 cells
        res = core.step(act(core, F))
        assert res.alive[0, 0] and core.progress[0, 0] == k + 1
    res = core.step(act(core, F))  # steps past the last cell
    assert not res.alive[0, 0] and not res.obs[0, 0].any()
    assert res.rewards[0, 0] == pytest.approx(-0.07, abs=1e-6)  # still pays its time
    assert core.cars_completed[0] == 1 and core.cars_entered[0] == 1  # no same-step refill
    res = core.step(act(core, F))  # the dead slot's action is ignored
    assert res.rewards[0, 0] == 0.0
    assert res.alive[0, 0] and core.cars_entered[0] == 2 and core.progress[0, 0] == 0
    assert core.tau[0, 0] == 0 and core.last_action[0, 0] == -1
    for _ in range(20 - 8):
        res = core.step(act(core, S))
    m = res.infos[0]["metrics"]
    assert m["cars_completed"] == 1.0 and m["travel_steps"] == 7.0


def test_eq27_rewards_on_a_scripted_episode():
    core = make_core(n_max=3, max_steps=6)
    core.reset(seed=0)
    place(core, 0, 0, route=0, progress=0)  # reaches (3, 3) after 3 forwards
    place(core, 0, 2, route=1, progress=1)  # reaches (3, 3) after 2 forwards
    script = [(F, 0, F), (F, 0, S), (F, 0, F), (F, 0, S), (S, 0, F), (F, 0, F)]
    # slot 0 cells: (3,1) (3,2) (3,3) (3,4) (3,4) (3,5); slot 2: (2,3) (2,3) (3,3) (3,3)
    # (4,3) (5,3): they share (3,3) on step 3 only.
    expected = [
        [-0.01, 0.0, -0.01],
        [-0.02, 0.0, -0.02],
        [-10.03, 0.0, -10.03],
        [-0.04, 0.0, -0.04],
        [-0.05, 0.0, -0.05],
        [-0.06, 0.0, -0.06],
    ]
    total = 0.0
    for actions, want in zip(script, expected):
        res = core.step(act(core, *actions))
        np.testing.assert_allclose(res.rewards[0], want, rtol=0, atol=1e-6)
        total += float(np.sum(want))
    assert res.done[0] and res.infos[0]["terminated"] is False
    m = res.infos[0]["metrics"]
    assert m["avg_reward"] == pytest.approx(total / 2, abs=1e-9)
    assert m == pytest.approx({
        "success": 0.0, "steps": 6.0, "steps_per_agent": 2.0, "avg_reward": -10.21,
        "collisions": 1.0, "cars_entered": 2.0, "cars_completed": 0.0, "travel_steps": math.nan,
    }, nan_ok=True)


def test_three_cars_in_one_cell_count_three_pairs():
    core = make_core(n_max=4, max_steps=5)
    core.reset(seed=0)
    place(core, 0, 0, route=0, progress=3)
    place(core, 0, 1, route=1, progress=3)
    place(core, 0, 3, route=0, progress=2)
    res = core.step(act(core, S, S, 0, F))  # all three on (3, 3)
    np.testing.assert_allclose(res.rewards[0], [-20.01, -20.01, 0.0, -20.01], rtol=0, atol=1e-6)
    assert core.collisions[0] == 3


def test_episode_end_freezes_the_env_and_reports_metrics():
    core = make_core(p_arrive=0.5, max_steps=3)
    obs, alive = core.reset(seed=1)
    for t in range(3):
        res = core.step(act(core, F, F, F, F))
        assert res.done[0] == (t == 2)
        assert ("metrics" in res.infos[0]) == (t == 2)
    assert not res.alive.any() and not res.obs.any()
    assert set(res.infos[0]["metrics"]) == {
        "success", "steps", "steps_per_agent", "avg_reward", "collisions",
        "cars_entered", "cars_completed", "travel_steps"}
    res = core.step(act(core, F, F, F, F))  # frozen until reset
    assert res.done[0] and not res.rewards.any() and not res.obs.any() and res.infos[0] == {}


def test_no_car_no_reward_and_nan_travel_time():
    core = make_core(max_steps=2)
    core.reset(seed=0)
    core.step(act(core))
    m = core.step(act(core)).infos[0]["metrics"]
    assert m["success"] == 1.0 and m["avg_reward"] == 0.0 and m["cars_entered"] == 0.0
    assert math.isnan(m["travel_steps"])


def test_render_marks_cars_and_collisions():
    core = make_core()
    core.reset(seed=0)
    place(core, 0, 0, route=0, progress=1)
    place(core, 0, 1, route=1, progress=3)
    place(core, 0, 2, route=0, progress=3)
    text = core.render_text(0)
    header, *rows = text.rstrip("\n").split("\n")
    assert header.startswith("t=0/20 cars=3")
    assert rows[3] == ".0.X..." and rows[0] == "###.###"
    img = core.render_rgb(0)
    assert img.shape == (7 * 16, 7 * 16, 3) and img.dtype == np.uint8
    assert img[3 * 16 + 8, 3 * 16 + 8].tolist() == [230, 20, 20]  # the collision cell
    with pytest.raises(ValueError, match="env_index=1"):
        core.render_text(1)


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize("override, message", [
    ({"p_arrive": 1.5}, r"p_arrive=1.5: must be in \[0, 1\]"),
    ({"p_arrive": "x"}, r"p_arrive='x'"),
    ({"n_max": 0}, r"n_max=0: must be an integer in \[1, 256\]"),
    ({"max_steps": 2.5}, r"max_steps=2.5"),
    ({"vision": -1}, r"vision=-1: must be an integer in \[0, 15\]"),
    ({"level": "insane"}, r"level='insane': must be one of easy, medium, hard"),
    ({"grid_size": 9}, r"grid_size=9: must be an integer >= 10"),
    ({"speed": 3}, r"unknown parameter\(s\) speed"),
])
def test_bad_overrides_raise_value_error_naming_the_value(override, message):
    with pytest.raises(ValueError, match=message):
        make_batch_env("grid-junction-hard", 2, **override)
    with pytest.raises(ValueError, match=message):
        make_env("grid-junction-hard", **override)


def test_bad_actions_raise():
    core = make_core(num_envs=2)
    core.reset(seed=0)
    with pytest.raises(ValueError, match="action 2: must be in"):
        core.step(np.full((2, 4), 2))
    with pytest.raises(ValueError, match=r"actions of shape \(1, 4\)"):
        core.step(np.zeros((1, 4), dtype=np.int64))
    with pytest.raises(ValueError, match="config="):
        TrafficJunctionCore({"level": "easy"})


def test_registry_defaults_are_the_tasks_table():
    for level, (g, n, p, t) in {"easy": (7, 4, 0.25, 20), "medium": (14, 10, 0.2, 40),
                                "hard": (15, 14, 0.05, 80)}.items():
        core = make_batch_env(f"grid-junction-{level}")
        c = core.config
        assert (c.level, c.grid_size, c.n_max, c.p_arrive, c.max_steps, c.vision) == (level, g, n, p, t, 1)
        assert core.n_agents == n and core.max_steps == t


# ------------------------------------------------------------------ properties


def reference_observation(core: TrafficJunctionCore, b: int, i: int) -> np.ndarray:
    """One car's observation, built cell by cell from the definition."""
    ol, lay = core.obs_layout, core.layout
    out = np.zeros(ol.dim, dtype=np.float32)
    if not core.alive[b, i]:
        return out
    s = ol.slices
    r, c = cell_of(core, b, i)
    out[s["slot"].start + i] = 1
    out[s["route"].start + core.route[b, i]] = 1
    out[s["cell"].start + lay.cell_id[r, c]] = 1
    others = {cell_of(core, b, j) for j in range(core.n_agents) if j != i and core.alive[b, j]}
    v = ol.vision
    k = s["window"].start
    for dr in range(-v, v + 1):
        for dc in range(-v, v + 1):
            out[k] = (r + dr, c + dc) in others
            k += 1
    if core.last_action[b, i] >= 0:
        out[s["last_action"].start + core.last_action[b, i]] = 1
    return out


configs = st.fixed_dictionaries({
    "level": st.sampled_from(LEVELS),
    "n_max": st.integers(1, 8),
    "p_arrive": st.sampled_from([0.0, 0.1, 0.3, 0.7, 1.0]),
    "max_steps": st.integers(1, 30),
    "vision": st.integers(0, 2),
})


@settings(max_examples=25, deadline=None)
@given(cfg=configs, seed=st.integers(0, 2**31), p_forward=st.sampled_from([0.3, 0.8, 1.0]))
def test_invariants_along_random_episodes(cfg, seed, p_forward):
    core = TrafficJunctionCore(TrafficJunctionConfig(**cfg, grid_size=_grid(cfg["level"])), num_envs=3)
    rng = np.random.default_rng(seed)
    recorded = {}
    move = core._move_and_collide

    def spy(forward):
        d, extra = move(forward)
        recorded["d"] = d.copy()
        return d, extra

    core._move_and_collide = spy
    obs, alive = core.reset(seed=seed)
    lengths = core.layout.route_length
    for t in range(cfg["max_steps"]):
        prev = (core.alive.copy(), core.route.copy(), core.progress.copy())
        actions = (rng.random((3, core.n_agents)) > p_forward).astype(np.int64)
        res = core.step(actions)
        d = recorded["d"]
        for b in range(3):
            on_grid = [i for i in range(core.n_agents)
                       if prev[0][b, i] and core.progress[b, i] < lengths[core.route[b, i]]]
            for i in on_grid:  # d_i = the other cars in its cell (symmetric by construction)
                mates = [j for j in on_grid if j != i and cell_of(core, b, j) == cell_of(core, b, i)]
                assert d[b, i] == len(mates)
                assert all(d[b, j] == d[b, i] for j in mates)
            assert d[b].sum() % 2 == 0
            assert set(np.flatnonzero(d[b])) <= set(on_grid)
        # Bookkeeping: live cars = entered - completed, while the episode runs.
        if not res.done.all():
            np.testing.assert_array_equal(core.alive.sum(1), core.cars_entered - core.cars_completed)
        for b in range(3):
            for i in range(core.n_agents):
                if res.alive[b, i]:
                    assert core.progress[b, i] < lengths[core.route[b, i]]  # on its own route
                    if prev[0][b, i]:  # same car as before: it moved by its action only
                        assert core.route[b, i] == prev[1][b, i]
                        assert core.progress[b, i] == prev[2][b, i] + (actions[b, i] == FORWARD)
                np.testing.assert_array_equal(res.obs[b, i], reference_observation(core, b, i))
                if not prev[0][b, i]:
                    assert res.rewards[b, i] == 0.0
    assert res.done.all()
    for info in res.infos:
        m = info["metrics"]
        assert m["steps"] == cfg["max_steps"] and m["success"] == float(m["collisions"] == 0)


def _grid(level: str) -> int:
    return {"easy": 7, "medium": 14, "hard": 15}[level]


def _rollout(core: TrafficJunctionCore, seed: int, actions: np.ndarray) -> list:
    obs, alive = core.reset(seed=seed)
    frames = [(obs, alive)]
    for a in actions:
        res = core.step(a)
        metrics = [i.get("metrics") for i in res.infos]
        frames.append((res.obs, res.alive, res.rewards, res.done, metrics))
    return frames


@settings(max_examples=10, deadline=None)
@given(level=st.sampled_from(LEVELS), seed=st.integers(0, 2**31), n_envs=st.integers(2, 5),
       p=st.sampled_from([0.2, 0.6, 1.0]))
def test_batched_envs_equal_single_envs_seeded_s_plus_b(level, seed, n_envs, p):
    cfg = TrafficJunctionConfig(level=level, grid_size=_grid(level), n_max=5, p_arrive=p, max_steps=12)
    actions = np.random.default_rng(seed).integers(0, 2, (cfg.max_steps, n_envs, cfg.n_max))
    batched = _rollout(TrafficJunctionCore(cfg, n_envs), seed, actions)
    for b in range(n_envs):
        single = _rollout(TrafficJunctionCore(cfg, 1), seed + b, actions[:, b : b + 1])
        for fb, fs in zip(batched, single):
            for xb, xs in zip(fb[:4], fs[:4]):
                np.testing.assert_array_equal(xb[b], xs[0])
            if len(fb) == 5:
                assert (fb[4][b] is None) == (fs[4][0] is None)
                if fb[4][b] is not None:
                    assert fb[4][b] == pytest.approx(fs[4][0], nan_ok=True)


def test_same_seed_same_episode_and_none_continues_the_streams():
    cfg = TrafficJunctionConfig(level="medium", grid_size=14, n_max=10, p_arrive=0.3, max_steps=40)
    actions = np.random.default_rng(0).integers(0, 2, (40, 4, 10))
    a = _rollout(TrafficJunctionCore(cfg, 4), 7, actions)
    core = TrafficJunctionCore(cfg, 4)
    b = _rollout(core, 7, actions)
    for fa, fb in zip(a, b):
        for xa, xb in zip(fa[:4], fb[:4]):
            np.testing.assert_array_equal(xa, xb)
    c = _rollout(core, None, actions)  # a new episode, not a replay
    assert any(not np.array_equal(fb[1], fc[1]) for fb, fc in zip(b, c))


def test_arrivals_follow_p_arrive_and_cover_every_route():
    core = make_batch_env("grid-junction-hard", 64, p_arrive=0.3, n_max=40)
    core.reset(seed=11)
    brake = np.ones((64, 40), dtype=np.int64)  # nobody leaves: slots fill up slowly
    before = core.cars_entered.sum()
    core.step(brake)
    first = core.cars_entered.sum() - before
    seen = set()
    for _ in range(40):
        core.step(brake)
        seen |= set(core.route[core.alive].tolist())
    assert seen == set(range(core.layout.n_routes))
    # 64 envs x 8 points x 0.3 = 153.6 expected arrivals on the first step (sd ~ 11.6).
    assert 100 < first < 210


class _Recorder(TrafficJunctionCore):
    """Records the simulator hooks, as the SUMO core would receive them."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.calls: list[tuple] = []

    def _on_reset(self, seed):
        assert not self.alive.any()
        self.calls.append(("reset", seed))

    def _on_enter(self, env_idx, slot_idx, route_idx):
        assert len(env_idx) == len(slot_idx) == len(route_idx) > 0
        assert self.alive[env_idx, slot_idx].all() and not self.progress[env_idx, slot_idx].any()
        np.testing.assert_array_equal(self.route[env_idx, slot_idx], route_idx)
        self.calls.append(("enter", env_idx.tolist(), slot_idx.tolist()))

    def _on_leave(self, env_idx, slot_idx):
        assert len(env_idx) == len(slot_idx) > 0 and not self.alive[env_idx, slot_idx].any()
        lengths = self.layout.route_length[self.route[env_idx, slot_idx]]
        np.testing.assert_array_equal(self.progress[env_idx, slot_idx], lengths)
        self.calls.append(("leave", env_idx.tolist(), slot_idx.tolist()))


def test_simulator_hooks_see_every_car_enter_and_leave_once():
    cfg = TrafficJunctionConfig(level="medium", grid_size=14, n_max=6, p_arrive=0.4, max_steps=40)
    core = _Recorder(cfg, num_envs=3)
    core.reset(seed=2)
    assert core.calls[0] == ("reset", 2)
    forward = np.zeros((3, 6), dtype=np.int64)
    for _ in range(40):
        core.step(forward)
    entered = sum(len(c[1]) for c in core.calls if c[0] == "enter")
    left = sum(len(c[1]) for c in core.calls if c[0] == "leave")
    assert entered == core.cars_entered.sum() > 0 and left == core.cars_completed.sum() > 0
    core.reset()
    assert [c for c in core.calls if c[0] == "reset"] == [("reset", 2), ("reset", None)]


def test_a_lowered_arrival_probability_draws_the_same_numbers_and_admits_fewer_cars():
    """The arrival curriculum's premise: env b's random stream does not depend on p_arrive."""
    full, low = (make_batch_env("grid-junction-hard", num_envs=4) for _ in range(2))
    low.p_arrive = 0.02  # what imanet_sumo.train sets on an epoch of the ramp
    full.reset(seed=7)
    low.reset(seed=7)
    assert not (low.alive & ~full.alive).any()  # at reset the cars of the lower rate are a subset
    forward = np.zeros((4, full.n_agents), dtype=np.int64)
    for _ in range(40):
        full.step(forward)
        low.step(forward)
        assert (low.rng._counter, low._draw_next) == (full.rng._counter, full._draw_next)
    assert low.cars_entered.sum() < full.cars_entered.sum()
    assert low.config.p_arrive == full.config.p_arrive == 0.05  # the task itself is unchanged
