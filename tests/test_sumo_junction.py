"""The SUMO Traffic Junction on real SUMO (libsumo and TraCI from the wheels).

Scripted situations use ``p_arrive=1``: on easy the two arrival points then put a
car into slot 0 (route E3-straight, west -> east) and slot 1 (S3-straight,
north -> south) at reset, both three cells before the junction cell.

libsumo runs one simulation per process (pytest-xdist workers are separate
processes), so every env here is closed in a ``finally``/fixture.
"""

from __future__ import annotations

import os
import shutil
import signal

import numpy as np
import pytest


from imanet_sumo import make_batch_env  # noqa: E402
from imanet_sumo.sumo_junction import SumoJunctionConfig, SumoJunctionCore  # noqa: E402
from imanet_sumo.sumo_sim import SumoCrashError, SumoInstanceError, SumoStartError  # noqa: E402

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(300)]

FORWARD, BRAKE = 0, 1
EASY = "sumo-junction-easy"


@pytest.fixture
def envs(cores):
    """Cores made through ``envs(...)`` (EASY by default) are closed after the test."""
    return lambda env_id=EASY, num_envs=1, **overrides: cores(env_id, num_envs, **overrides)


def _acts(core, *per_slot):
    return np.array([per_slot], dtype=np.int64).reshape(1, core.n_agents)


def _physics(core):
    return core._physics.envs[0]


def _copy_net_dir(tmp_path, level="easy"):
    """A writable copy of the shipped network files of ``level`` (for breaking them)."""
    import networks

    files = networks.network_files(level)
    out = tmp_path / "nets"
    (out / level).mkdir(parents=True)
    for path in files.values():
        shutil.copy(path, out / level / path.name)
    return out


# ------------------------------------------------------------------ situations


def test_junction_collision_penalised_and_both_cars_go_on(envs):
    core = envs(p_arrive=1.0, n_max=2, max_steps=12)
    _, alive = core.reset(seed=0)
    assert alive.tolist() == [[True, True]]
    sim = _physics(core).sim
    cars = set(sim.vehicle_ids())
    assert len(cars) == 2
    events, rewards = [], []
    for step in range(1, 8):
        res = core.step(_acts(core, FORWARD, FORWARD))
        events.append(res.infos[0]["collision_events"])
        rewards.append(res.rewards[0])
        if step < 7:  # both still driving in SUMO after the collision: nobody removed or teleported
            assert set(sim.vehicle_ids()) == cars
    # Step 3: both enter the junction cell; SUMO reports the pair on the junction.
    assert [(e["type"], {e["car_a"], e["car_b"]}, e["junction"]) for e in events[2]] == [("junction", {0, 1}, "J3_3")]
    assert events[0] == events[1] == []
    np.testing.assert_allclose(rewards[2], [-10.03, -10.03], atol=1e-5)
    assert all(r <= -10 for r in rewards[2])
    ev = events[2][0]
    assert ev["episode"] == 1 and ev["step"] == 3 and {ev["route_a"], ev["route_b"]} == {"E3-straight", "S3-straight"}
    assert abs(ev["x"] - 35.0) < 4 and abs(ev["y"] - 35.0) < 4  # at the junction (cell centre 35, 35)
    # Both then drive on to their route's end and leave on step 7 (route length 7).
    assert not res.alive.any() and core.cars_completed[0] == 2
    assert sim.vehicle_ids() == () and _physics(core).removed_stale == 0
    for r in rewards[4:]:
        assert (r > -1).all()  # no more collisions once they are apart


def test_braking_car_stands_still(envs):
    core = envs(p_arrive=1.0, n_max=1, max_steps=10)
    core.reset(seed=0)
    phys = _physics(core)
    vid = phys.veh[0]
    start = phys.sim.distances([vid])[0]
    for _ in range(3):
        res = core.step(_acts(core, BRAKE))
        assert core.progress[0, 0] == 0
        assert phys.sim.distances([vid])[0] == pytest.approx(start, abs=1e-9)
    res = core.step(_acts(core, FORWARD))
    assert core.progress[0, 0] == 1
    assert phys.sim.distances([vid])[0] == pytest.approx(start + 10.0, abs=1e-6)  # one 10 m cell
    assert res.rewards[0, 0] == pytest.approx(-0.04)


def test_car_leaves_at_route_end_and_slot_is_reused(envs):
    core = envs(p_arrive=1.0, n_max=1, max_steps=12)
    core.reset(seed=0)
    phys = _physics(core)
    first = phys.veh[0]
    for step in range(1, 7):
        res = core.step(_acts(core, FORWARD))
        assert res.alive[0, 0] and core.progress[0, 0] == step
    res = core.step(_acts(core, FORWARD))  # past the 7th cell: leaves
    assert not res.alive[0, 0] and not res.obs[0, 0].any()
    assert first not in phys.sim.vehicle_ids() and phys.removed_stale == 0  # SUMO arrived it
    assert core.cars_completed[0] == 1
    res = core.step(_acts(core, FORWARD))  # the freed slot takes the next arrival
    assert res.alive[0, 0] and core.progress[0, 0] == 0
    assert phys.veh[0] != first and phys.veh[0] in phys.sim.vehicle_ids()


def test_rear_end_collision_and_passing_keep_sumo_lane_order(envs):
    """A follower drives into a braking leader's cell, then past it: SUMO reports
    the collision while they overlap and none after they are apart."""
    core = envs(p_arrive=1.0, n_max=3, max_steps=12)
    core.reset(seed=0)  # slots 0 (E3) and 1 (S3) at cell 0
    core.step(_acts(core, FORWARD, BRAKE, BRAKE))  # slot 2 arrives on E3 behind slot 0
    assert core.route[0].tolist()[0] == core.route[0].tolist()[2] == 0
    res = core.step(_acts(core, BRAKE, BRAKE, FORWARD))  # slot 2 joins slot 0 in cell 1
    assert core.progress[0, 0] == core.progress[0, 2] == 1
    assert {(e["car_a"], e["car_b"]) for e in res.infos[0]["collision_events"]} in ({(2, 0)}, {(0, 2)})
    assert res.infos[0]["grid_collisions"] == 1
    res = core.step(_acts(core, BRAKE, BRAKE, FORWARD))  # slot 2 drives on through slot 0
    res = core.step(_acts(core, BRAKE, BRAKE, FORWARD))
    assert core.progress[0, 2] == 3 and core.progress[0, 0] == 1
    assert res.infos[0]["collision_events"] == []  # 10 m apart: no phantom collision
    assert _physics(core).reseats >= 2


# ------------------------------------------------------------ grid == SUMO


@pytest.mark.parametrize("level,steps", [("easy", 20), ("medium", 30), ("hard", 30)])
def test_grid_and_sumo_agree_on_cells_and_grid_collisions(envs, level, steps):
    overrides = {"max_steps": steps, "p_arrive": 0.5} if level != "easy" else {"max_steps": steps}
    sumo = envs(f"sumo-junction-{level}", **overrides)
    grid = make_batch_env(f"grid-junction-{level}", 1, **overrides)
    rng = np.random.default_rng(1)
    obs_s, alive_s = sumo.reset(seed=4)
    obs_g, alive_g = grid.reset(seed=4)
    np.testing.assert_array_equal(obs_s, obs_g)
    sumo_total = 0
    for _ in range(steps):
        a = rng.choice(2, size=(1, sumo.n_agents), p=[0.7, 0.3])
        rs, rg = sumo.step(a), grid.step(a)
        np.testing.assert_array_equal(rs.alive, rg.alive)
        np.testing.assert_array_equal(sumo.progress[rs.alive], grid.progress[rg.alive])
        np.testing.assert_array_equal(rs.obs, rg.obs)
        assert sumo.grid_collisions[0] == grid.collisions[0]
        sumo_total += rs.infos[0]["sumo_collisions"]
    m = rs.infos[0]["metrics"]
    assert m["grid_collisions"] == grid.collisions[0] and m["collisions"] == sumo_total
    assert m["insert_failures"] == 0
    # Cars at cell centres: every same-cell pair overlaps in SUMO too.
    assert m["collisions"] >= m["grid_collisions"]


# ------------------------------------------------------------ batches, backends


@pytest.mark.parametrize("batching", ["copies", "workers"])
def test_batched_equals_single_envs(envs, batching):
    rng = np.random.default_rng(2)
    batch = envs(num_envs=2, max_steps=15, batching=batching)
    actions = rng.integers(0, 2, (15, 2, batch.n_agents))
    obs, _ = batch.reset(seed=7)
    frames = [obs.copy()]
    rewards, events = [], []
    for a in actions:
        res = batch.step(a)
        frames.append(res.obs.copy())
        rewards.append(res.rewards.copy())
        events.append([info["collision_events"] for info in res.infos])
    metrics = [info["metrics"] for info in res.infos]
    batch.close()
    for b in range(2):
        single = envs(max_steps=15)
        try:
            obs, _ = single.reset(seed=7 + b)
            np.testing.assert_array_equal(obs[0], frames[0][b])
            for t, a in enumerate(actions):
                res = single.step(a[b : b + 1])
                np.testing.assert_array_equal(res.obs[0], frames[t + 1][b])
                np.testing.assert_array_equal(res.rewards[0], rewards[t][b])
                assert res.infos[0]["collision_events"] == events[t][b]
            got = res.infos[0]["metrics"]
            assert got.keys() == metrics[b].keys()
            np.testing.assert_array_equal(list(got.values()), list(metrics[b].values()))  # NaN == NaN
        finally:
            single.close()


def test_traci_backend_runs_the_same_episode_as_libsumo(envs):
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 2, (12, 1, 4))
    runs = []
    for backend in ("libsumo", "traci"):
        core = envs(backend=backend, max_steps=12)
        try:
            for seed in (11, 12):  # the second seeded reset reloads the running SUMO
                obs, _ = core.reset(seed=seed)
                out = [obs]
                for a in actions:
                    res = core.step(a)
                    out.append((res.obs, res.rewards, [e["type"] for e in res.infos[0]["collision_events"]]))
                out.append(res.infos[0]["metrics"])
            runs.append(out)
        finally:
            core.close()
    lib, tra = runs
    np.testing.assert_array_equal(lib[0], tra[0])
    for a, b in zip(lib[1:-1], tra[1:-1]):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert a[2] == b[2]
    assert lib[-1] == tra[-1]


def test_seeded_reset_replays_and_unseeded_reset_continues(envs):
    core = envs(max_steps=10)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 2, (10, 1, 4))

    def episode(seed):
        obs, _ = core.reset(seed=seed)
        out = [obs]
        for a in actions:
            out.append(core.step(a).obs)
        return np.stack(out)

    first = episode(9)
    unseeded = episode(None)  # SUMO keeps running, cars cleared; arrivals continue the stream
    again = episode(9)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, unseeded)
    assert core.episode[0] == 3


# ------------------------------------------------------------------ errors


def test_second_live_libsumo_env_in_a_process_is_refused(envs):
    first = envs()
    first.reset(seed=0)
    second = envs()
    with pytest.raises(SumoInstanceError, match="one simulation per process") as refused:
        second.reset(seed=0)
    assert "batching='workers'" in str(refused.value)
    workers = envs(num_envs=2, batching="workers")  # what the message offers does run beside the first
    workers.reset(seed=0)
    workers.step(np.zeros((2, 4), dtype=np.int64))
    first.step(np.zeros((1, 4), dtype=np.int64))  # the first one is untouched and still runs
    first.close()
    second.reset(seed=0)  # once it is closed, another may start
    second.step(np.zeros((1, 4), dtype=np.int64))


def test_missing_network_file_names_it(envs, tmp_path):
    net_dir = _copy_net_dir(tmp_path)
    (net_dir / "easy" / "easy.net.xml").unlink()
    with pytest.raises(FileNotFoundError, match="easy.net.xml"):
        envs(net_dir=str(net_dir))


def test_corrupt_network_file_names_it(envs, tmp_path):
    net_dir = _copy_net_dir(tmp_path)
    net = net_dir / "easy" / "easy.net.xml"
    net.write_text(net.read_text()[:2000])  # truncated mid-element
    core = envs(net_dir=str(net_dir))
    with pytest.raises(SumoStartError, match=r"easy\.net\.xml is corrupt"):
        core.reset(seed=0)


def test_corrupt_cells_file_names_it(envs, tmp_path):
    net_dir = _copy_net_dir(tmp_path)
    cells = net_dir / "easy" / "easy.cells.xml"
    cells.write_text(cells.read_text()[:300])  # truncated: it was a bare XML ParseError
    with pytest.raises(ValueError, match=r"cells file .*easy\.cells\.xml is corrupt: not well-formed XML"):
        envs(net_dir=str(net_dir))


def test_sumo_that_cannot_start_is_a_clear_cli_error(capsys):
    from imanet_sumo.cli import main

    assert main(["rollout", "sumo-junction-easy", "--episodes", "1", "--set", "sumo_options=--no-such-option 3"]) == 2
    err = capsys.readouterr().err
    assert "no-such-option" in err and "Traceback" not in err


def test_file_that_is_not_a_network_gives_sumos_reason(envs, tmp_path):
    net_dir = _copy_net_dir(tmp_path)
    (net_dir / "easy" / "easy.net.xml").write_text("<routes/>\n")
    core = envs(net_dir=str(net_dir))
    with pytest.raises(SumoStartError, match="SUMO failed to start: .*network"):
        core.reset(seed=0)


def test_bad_sumo_option_names_it(envs):
    core = envs(sumo_options="--no-such-option 3")
    with pytest.raises(SumoStartError, match="no-such-option"):
        core.reset(seed=0)


def test_bad_config_values_are_rejected():
    spec_defaults = dict(level="easy", grid_size=7, n_max=4, p_arrive=0.25, max_steps=20)
    for bad, match in (
        ({"backend": "sumo"}, "backend='sumo'"),
        ({"substeps": 0}, "substeps=0"),
        ({"step_length": 0.0}, "step_length=0.0"),
        ({"cell_length": 2.0}, "cell_length=2.0"),
        ({"gui": True}, "gui=True"),
        ({"grid_size": 9}, "grid_size=9"),
        ({"sumo_options": "'unclosed"}, "sumo_options"),
        ({"batching": "threads"}, "batching='threads'"),
    ):
        with pytest.raises(ValueError, match=match):
            SumoJunctionConfig(**{**spec_defaults, **bad})
    with pytest.raises(ValueError, match="SumoJunctionConfig"):
        SumoJunctionCore(object())


def test_insertion_refused_by_sumo_is_reported_not_dropped(envs, tmp_path):
    net_dir = _copy_net_dir(tmp_path)
    routes = net_dir / "easy" / "easy.rou.xml"
    routes.write_text("\n".join(ln for ln in routes.read_text().splitlines() if "S3-straight" not in ln))
    core = envs(net_dir=str(net_dir), p_arrive=1.0, n_max=2, max_steps=3)
    _, alive = core.reset(seed=0)
    assert alive.tolist() == [[True, False]]  # the S3 car could not be inserted: its slot stays empty
    res = core.step(_acts(core, FORWARD, FORWARD))
    failures = res.infos[0]["insert_failures"]
    assert [f["route"] for f in failures] == ["S3-straight"] and failures[0]["step"] == 0
    assert "S3-straight" in failures[0]["reason"]
    assert res.alive.tolist() == [[True, True]]  # the next E3 car took the empty slot
    for _ in range(2):
        res = core.step(_acts(core, FORWARD, FORWARD))
    m = res.infos[0]["metrics"]
    assert m["insert_failures"] == 1 and m["cars_entered"] == 2


@pytest.mark.parametrize("num_envs,ssm", [(1, False), (2, False), (1, True)])  # 2: two network copies
def test_crashed_libsumo_simulation_is_restarted_on_reset(envs, num_envs, ssm):
    import libsumo

    core = envs(num_envs=num_envs, max_steps=10, ssm=ssm)
    zeros = np.zeros((num_envs, 4), dtype=np.int64)
    core.reset(seed=0)
    core.step(zeros)
    libsumo.close()  # the simulation goes away under the env
    with pytest.raises(SumoCrashError, match="restarted on the next reset"):
        core.step(zeros)
    core.reset(seed=0)
    for _ in range(10):
        res = core.step(zeros)
    assert res.done.all()
    if ssm:  # the restarted simulation writes its SSM file where the env reads it
        assert res.infos[0]["metrics"]["conflicts"] == len(res.infos[0]["conflicts"])


def test_killed_traci_server_is_restarted_on_reset(envs):
    core = envs(backend="traci", max_steps=10)
    core.reset(seed=0)
    core.step(np.zeros((1, 4), dtype=np.int64))
    pid = _physics(core).sim.pid
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(SumoCrashError):
        for _ in range(3):
            core.step(np.zeros((1, 4), dtype=np.int64))
    core.reset(seed=0)
    assert _physics(core).sim.pid != pid
    for _ in range(10):
        res = core.step(np.zeros((1, 4), dtype=np.int64))
    assert res.done[0]


def test_killed_worker_is_restarted_on_reset(envs):
    core = envs(num_envs=2, max_steps=8, batching="workers")
    core.reset(seed=0)
    victim = core._physics.workers[1].process
    victim.kill()
    victim.wait()
    with pytest.raises(SumoCrashError, match="worker 1"):
        core.step(np.zeros((2, 4), dtype=np.int64))
    core.reset(seed=0)
    for _ in range(8):
        res = core.step(np.zeros((2, 4), dtype=np.int64))
    assert res.done.all()


# ------------------------------------------------------------ train and watch


def test_train_then_watch_on_sumo(tmp_path, capsys):
    from imanet_sumo import cli

    run = tmp_path / "run"
    assert cli.main(["train", "--env", EASY, "--agent", "imanet", "--epochs", "1", "--updates-per-epoch", "1",
                     "--batch-size", "40", "--num-envs", "2", "--hidden-size", "16", "--out", str(run),
                     "--no-progress"]) == 0
    assert (run / "checkpoints" / "last.pt").is_file()
    capsys.readouterr()
    assert cli.main(["watch", str(run), "--env", EASY, "--checkpoint", "last", "--episodes", "2"]) == 0
    import torch

    assert torch.is_grad_enabled()  # watching must not switch autograd off for whatever runs next
    out = capsys.readouterr().out
    assert out.count("\nt=") + out.startswith("t=") == 40  # one frame per step of 2 x 20 steps
    assert "episode 2/2 (seed 1)" in out and "grid_collisions" in out
    assert cli.main(["watch", "--policy", "forward", "--env", EASY, "--quiet", "--set", "backend=traci"]) == 0
    assert "episode 1/1" in capsys.readouterr().out
    # No screen here: --gui fails with its cause, not a traceback or a hang.
    env = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY") if k in os.environ}
    try:
        assert cli.main(["watch", "--policy", "random", "--env", EASY, "--gui"]) == 2
    finally:
        os.environ.update(env)
    assert "sumo-gui needs a screen" in capsys.readouterr().err


def test_other_cell_length_generates_its_network(envs):
    core = envs(cell_length=12.0, p_arrive=1.0, n_max=1, max_steps=8)
    core.reset(seed=0)
    phys = _physics(core)
    assert phys.spec.net_file != str(__import__("networks").network_files("easy")["net"])
    start = phys.sim.distances([phys.veh[0]])[0]
    core.step(_acts(core, FORWARD))
    assert phys.sim.distances([phys.veh[0]])[0] == pytest.approx(start + 12.0, abs=1e-6)
    for _ in range(6):
        res = core.step(_acts(core, FORWARD))
    assert not res.alive[0, 0] and core.cars_completed[0] == 1  # 7 cells of 12 m, then gone
