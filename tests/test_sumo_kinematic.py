"""SUMO's vehicle dynamics (``dynamics="kinematic"``) and the SSM conflicts, on real SUMO.

Scripted situations use ``p_arrive=1`` on easy: the two arrival points then put
a car into slot 0 (route E3-straight, west -> east) and slot 1 (S3-straight,
north -> south) at reset, both three cells before the junction cell, at the
cruising speed (10 m/s: one 10 m cell per 1 s decision step).
"""

from __future__ import annotations

import math

import numpy as np
import pytest


from gridworld.junction_layout import ObsLayout, build_layout, speed_features  # noqa: E402
from imanet_sumo import make_batch_env  # noqa: E402
from imanet_sumo.ssm import read_conflicts  # noqa: E402

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(300)]

FORWARD, BRAKE = 0, 1
KIN = "sumo-kinematic-easy"
DT, SUBSTEPS, ACCEL, DECEL, CRUISE = 0.25, 4, 2.6, 4.5, 10.0


@pytest.fixture
def envs(cores):
    """Cores made through ``envs(...)`` (KIN by default) are closed after the test."""
    return lambda env_id=KIN, num_envs=1, **overrides: cores(env_id, num_envs, **overrides)


def _acts(core, *per_slot):
    return np.array([per_slot], dtype=np.int64).reshape(1, core.n_agents)


def _odometer(core, slot=0):
    phys = core._physics.envs[0]
    return phys.sim.distances([phys.veh[slot]])[0], phys.sim.speeds([phys.veh[slot]])[0]


def _euler(v: float, target: float, steps: int = SUBSTEPS) -> tuple[float, float]:
    """SUMO's default (Euler) update with the type's limits: (distance, final speed)."""
    dist = 0.0
    for _ in range(steps):
        v = min(target, v + ACCEL * DT) if target > v else max(target, v - DECEL * DT)
        dist += v * DT
    return dist, v


def test_braking_from_cruising_speed_obeys_decel_and_physics(envs):
    core = envs(p_arrive=1.0, n_max=1, max_steps=10)
    core.reset(seed=0)
    d0, v0 = _odometer(core)
    assert v0 == pytest.approx(CRUISE)  # it arrived at the lane speed
    core.step(_acts(core, FORWARD))  # at cruising speed: exactly one cell, as the cell dynamics
    d1, v1 = _odometer(core)
    assert d1 - d0 == pytest.approx(10.0) and v1 == pytest.approx(CRUISE) and core.progress[0, 0] == 1
    speeds, dist = [v1], d1
    for _ in range(3):
        res = core.step(_acts(core, BRAKE))
        d, v = _odometer(core)
        want_d, want_v = _euler(speeds[-1], 0.0)
        assert speeds[-1] - v <= DECEL * DT * SUBSTEPS + 1e-9  # at most decel x decision seconds
        assert v == pytest.approx(want_v, abs=1e-9) and d - dist == pytest.approx(want_d, abs=1e-6)
        assert core.speed[0, 0] == pytest.approx(v)
        speeds.append(v)
        dist = d
    assert speeds == pytest.approx([10.0, 5.5, 1.0, 0.0])  # no stop within one SUMO step from cruising
    for _ in range(6):
        res = core.step(_acts(core, BRAKE))
    m = res.infos[0]["metrics"]
    assert m["hard_brakes"] == 2  # 10 -> 5.5 and 5.5 -> 1.0 m/s lose 4.5 m/s in 1 s; 1.0 -> 0 does not
    assert m["mean_speed"] == pytest.approx(np.mean([10.0, 5.5, 1.0] + [0.0] * 7))


def test_accelerating_from_standstill_obeys_accel_and_physics(envs):
    core = envs(p_arrive=1.0, n_max=1, max_steps=8, depart_speed=0.0)
    core.reset(seed=0)
    d, v = _odometer(core)
    assert v == 0.0
    for _ in range(5):
        core.step(_acts(core, FORWARD))
        d2, v2 = _odometer(core)
        want_d, want_v = _euler(v, CRUISE)
        assert v2 - v <= ACCEL * DT * SUBSTEPS + 1e-9
        assert v2 == pytest.approx(want_v, abs=1e-9) and d2 - d == pytest.approx(want_d, abs=1e-6)
        d, v = d2, v2
    assert v == pytest.approx(CRUISE)  # 2.6, 5.2, 7.8, then capped at the lane speed


@pytest.mark.parametrize("level", ["easy", "hard"])
def test_forward_only_cars_at_cruising_speed_take_the_cells_of_the_cell_dynamics(envs, level):
    over = {"max_steps": 30} if level == "easy" else {"max_steps": 40, "p_arrive": 0.3}
    kin = envs(f"sumo-kinematic-{level}", **over)
    cell = make_batch_env(f"sumo-junction-{level}", 1, backend="traci", **over)  # libsumo allows one per process
    try:
        obs_k, _ = kin.reset(seed=5)
        obs_c, _ = cell.reset(seed=5)
        np.testing.assert_array_equal(obs_k, obs_c)
        forward = np.zeros((1, kin.n_agents), dtype=np.int64)
        for _ in range(over["max_steps"]):
            rk, rc = kin.step(forward), cell.step(forward)
            np.testing.assert_array_equal(rk.alive, rc.alive)
            np.testing.assert_array_equal(kin.progress[rk.alive], cell.progress[rc.alive])
            np.testing.assert_array_equal(rk.obs, rc.obs)
            assert rk.infos[0]["grid_collisions"] == rc.infos[0]["grid_collisions"]
        mk, mc = rk.infos[0]["metrics"], rc.infos[0]["metrics"]
        assert mk["cars_entered"] == mc["cars_entered"] > 0 and mk["hard_brakes"] == 0
        assert mk["mean_speed"] == pytest.approx(CRUISE)
    finally:
        cell.close()


def test_two_cars_driven_into_each_other_are_one_collision_and_one_ttc_zero_conflict(envs):
    core = envs(p_arrive=1.0, n_max=2, max_steps=8, ssm=True)
    core.reset(seed=0)
    pairs, events = set(), []
    for _ in range(8):
        res = core.step(_acts(core, FORWARD, FORWARD))
        events += res.infos[0]["collision_events"]
        pairs |= {frozenset((e["car_a"], e["car_b"])) for e in res.infos[0]["collision_events"]}
    assert pairs == {frozenset((0, 1))}  # one colliding pair, SUMO-detected on the junction
    assert events[0]["junction"] == "J3_3" and events[0]["step"] == 3
    conflicts = res.infos[0]["conflicts"]
    assert len(conflicts) == 1 and res.infos[0]["metrics"]["conflicts"] == 1
    c = conflicts[0]
    assert (c["car_a"], c["car_b"]) == (0, 1) and {c["route_a"], c["route_b"]} == {"E3-straight", "S3-straight"}
    assert c["min_ttc"] < 0.1 and c["junction"] == "J3_3" and c["step"] <= 3 <= c["end_step"]
    # Conflict times run on the collision events' clock: SUMO seconds since the start, at the end of a SUMO step.
    assert c["begin"] <= events[0]["sumo_time"] <= c["end"] and c["begin"] > 0
    assert math.ceil(c["begin"] - 1e-9) == c["step"] and math.ceil(c["end"] - 1e-9) == c["end_step"]
    assert abs(c["x"] - 35.0) < 5 and abs(c["y"] - 35.0) < 5


def _episodes(core, seeds, actions):
    out = []
    for seed in seeds:
        obs, _ = core.reset(seed=seed)
        rows = [obs]
        for a in actions:
            res = core.step(a)
            rows.append((res.obs, res.rewards, res.infos[0]["collision_events"]))
        rows.append((res.infos[0]["metrics"], res.infos[0].get("conflicts")))
        out.append(rows)
    return out


def _no_episode(records):
    """Records without the env's own episode counter (which counts on across resets)."""
    return [{k: v for k, v in r.items() if k != "episode"} for r in records]


def _assert_same(a, b):
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        np.testing.assert_array_equal(ea[0], eb[0])
        for sa, sb in zip(ea[1:-1], eb[1:-1]):
            np.testing.assert_array_equal(sa[0], sb[0])
            np.testing.assert_array_equal(sa[1], sb[1])
            assert _no_episode(sa[2]) == _no_episode(sb[2])
        (ma, ca), (mb, cb) = ea[-1], eb[-1]
        np.testing.assert_array_equal(list(ma.values()), list(mb.values()))  # NaN == NaN
        assert ma.keys() == mb.keys()
        assert (ca is None) == (cb is None)
        if ca is not None:
            assert len(ca) == len(cb)
            for x, y in zip(_no_episode(ca), _no_episode(cb)):
                assert x.keys() == y.keys()
                np.testing.assert_array_equal(list(x.values()), list(y.values()))


def test_conflicts_of_a_seeded_run_are_identical_on_a_rerun(envs):
    actions = np.random.default_rng(4).integers(0, 2, (20, 1, 4))
    first = envs(ssm=True)
    a = _episodes(first, [3, 4, 3], actions)
    first.close()
    b = _episodes(envs(ssm=True), [3, 4, 3], actions)
    _assert_same(a, b)
    assert sum(len(ep[-1][1]) for ep in a) > 0  # there were conflicts to compare
    # Episode 3 replays episode 1 (same seed): the same conflicts, numbered by its own episode.
    c1, c3 = a[0][-1][1], a[2][-1][1]
    assert [{**c, "episode": 0} for c in c1] == [{**c, "episode": 0} for c in c3]


@pytest.mark.parametrize("env_id,ssm", [("sumo-junction-easy", False), (KIN, False), (KIN, True)])
def test_seeded_reset_without_a_reload_gives_the_episode_of_a_fresh_simulation(envs, env_id, ssm):
    """A seeded reset keeps SUMO running where it can (no SSM file to close): the
    episodes equal those of a simulation started afresh for each seed."""
    actions = np.random.default_rng(6).integers(0, 2, (20, 1, 4))
    seeds = [1, 2, 3]
    fresh = []
    for seed in seeds:
        core = envs(env_id, ssm=ssm)
        fresh += _episodes(core, [seed], actions)
        core.close()
    kept = envs(env_id, ssm=ssm)
    sim = kept._physics.envs[0].sim
    reused = _episodes(kept, seeds, actions)
    _assert_same(fresh, reused)
    assert (sim._loads == 1) == (not ssm)  # without SSM: started once, never reloaded


@pytest.mark.parametrize("batching", ["copies", "workers"])
def test_batched_kinematic_envs_with_ssm_equal_single_envs(envs, batching):
    actions = np.random.default_rng(7).integers(0, 2, (20, 2, 4))
    batch = envs(num_envs=2, batching=batching, ssm=True)
    batch.reset(seed=10)
    for a in actions:
        res = batch.step(a)
    got = [(info["metrics"], info["conflicts"]) for info in res.infos]
    batch.close()
    for b in range(2):
        single = envs(ssm=True)
        ep = _episodes(single, [10 + b], actions[:, b:b + 1])
        single.close()
        metrics, conflicts = ep[0][-1]
        assert metrics.keys() == got[b][0].keys()
        np.testing.assert_array_equal(list(metrics.values()), list(got[b][0].values()))
        assert len(conflicts) == len(got[b][1])
        for x, y in zip(conflicts, got[b][1]):
            assert x.keys() == y.keys()
            for k in x:
                if isinstance(x[k], float):
                    assert x[k] == pytest.approx(y[k], abs=1e-6, nan_ok=True), k  # positions less a copy's offset
                elif k != "episode":
                    assert x[k] == y[k], k


def test_obs_speed_appends_own_and_window_speeds(envs):
    core = envs(p_arrive=1.0, n_max=3, max_steps=6, obs_speed=True)
    base = make_batch_env("grid-junction-easy", 1, n_max=3).obs_dim
    obs, alive = core.reset(seed=0)
    assert core.obs_dim == base + 1 + 9 and obs.shape[-1] == core.obs_dim
    np.testing.assert_allclose(obs[0, alive[0], base], 1.0)  # own speed / lane speed at arrival
    res = core.step(_acts(core, BRAKE, FORWARD, FORWARD))
    v0 = core.speed[0, 0] / CRUISE
    assert res.obs[0, 0, base] == pytest.approx(v0) and v0 == pytest.approx(0.55)
    # Slot 2 arrived behind slot 0 on E3 (cell 0, slot 0 now in cell 1): it sees slot 0's
    # speed in the window square east of itself.
    east = base + 1 + 5  # row-major 3x3 window, centre 4
    assert res.obs[0, 2, east] == pytest.approx(v0)


def test_speed_features_by_hand():
    layout = build_layout("easy")
    ol = ObsLayout(4, layout.n_routes, layout.n_cells, 1)
    alive = np.array([[True, True, True, False]])
    route = np.zeros((1, 4), dtype=np.int64)  # E3-straight, west -> east
    progress = np.array([[0, 1, 0, 5]])
    speed = np.array([[0.5, 0.8, 0.3, 0.9]])
    f = speed_features(layout, ol, alive, route, progress, speed)
    assert f.shape == (1, 4, 10)
    np.testing.assert_allclose(f[0, :, 0], [0.5, 0.8, 0.3, 0.0])
    np.testing.assert_allclose(f[0, 0, 1:], [0, 0, 0, 0, 0.3, 0.8, 0, 0, 0])  # other car in its cell, one ahead
    np.testing.assert_allclose(f[0, 1, 1:], [0, 0, 0, 0.5, 0, 0, 0, 0, 0])  # the higher of the two behind
    np.testing.assert_allclose(f[0, 3], 0.0)  # dead slot


def test_bad_kinematic_values_are_rejected():
    for bad, word in [({"dynamics": "fast"}, "dynamics='fast'"), ({"accel": -1.0}, "accel=-1.0"),
                      ({"obs_speed": "yes"}, "obs_speed='yes'"), ({"depart_speed": "lane"}, "depart_speed='lane'"),
                      ({"ssm": 1}, "ssm=1"), ({"ssm_ttc": -3.0}, "ssm_ttc=-3.0")]:
        with pytest.raises(ValueError, match=word.replace("(", r"\(")):
            make_batch_env(KIN, 1, **bad)


def test_ssm_records_of_both_sides_are_merged(tmp_path):
    path = tmp_path / "ssm.xml"
    path.write_text("""<SSMLog>
  <conflict begin="1.00" end="4.00" ego="a" foe="b">
    <minTTC time="2.00" position="10.00,5.00" type="9" value="1.20" speed="8.0"/>
    <maxDRAC time="2.50" position="11.00,5.00" type="9" value="2.00" speed="8.0"/>
    <PET time="NA" position="NA" type="NA" value="NA" speed="NA"/>
  </conflict>
  <conflict begin="1.25" end="4.50" ego="b" foe="a">
    <minTTC time="2.25" position="10.50,5.00" type="9" value="0.90" speed="7.0"/>
    <maxDRAC time="2.50" position="11.00,5.00" type="9" value="3.50" speed="7.0"/>
    <PET time="3.00" position="12.00,5.00" type="17" value="0.40" speed="7.0"/>
  </conflict>
  <conflict begin="9.00" end="10.00" ego="a" foe="b">
    <minTTC time="NA" position="NA" type="NA" value="NA" speed="NA"/>
    <maxDRAC time="NA" position="NA" type="NA" value="NA" speed="NA"/>
    <PET time="9.50" position="1.00,2.00" type="1" value="1.50" speed="3.0"/>
  </conflict>
</SSMLog>""")
    first, second = read_conflicts(path)
    assert (first.begin, first.end, first.min_ttc, first.max_drac, first.pet) == (1.0, 4.5, 0.9, 3.5, 0.4)
    assert (first.x, first.y, first.kind) == (10.5, 5.0, "crossing")  # where its lowest TTC was
    assert math.isnan(second.min_ttc) and second.pet == 1.5 and (second.x, second.kind) == (1.0, "following")
    path.write_text("<SSMLog><conflict begin=")
    with pytest.raises(ValueError, match="cannot be read"):
        read_conflicts(path)

