"""Several seeds in one process as one stacked model: each seed's run is its solo run, bit for bit."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from imanet_sumo import runs
from imanet_sumo.agents import AGENTS, build_agent
from imanet_sumo.agents.stacked import (load_member_optimizer_states, load_member_states, member_optimizer_state,
                                        member_state, stack_agents)
from imanet_sumo.cli import main
from imanet_sumo.train import TrainConfig, resume_seeds, train, train_seeds

SMALL = TrainConfig(epochs=3, updates_per_epoch=2, batch_size=60)


def _progress(run_dir):
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in runs.read_progress(run_dir)]


def _assert_same_run(a, b):
    """Same progress (but wall time) and the same weights, optimizer state and best score in both checkpoints."""
    assert _progress(a) == _progress(b)
    for which in ("last", "best"):
        ca, cb = runs.load_checkpoint(a, which), runs.load_checkpoint(b, which)
        assert ca["epoch"] == cb["epoch"]
        assert ca["model"].keys() == cb["model"].keys()
        assert all(torch.equal(ca["model"][k], cb["model"][k]) for k in ca["model"]), which
    la, lb = runs.load_checkpoint(a, "last"), runs.load_checkpoint(b, "last")
    assert la["best"] == lb["best"] and torch.equal(la["torch_rng"], lb["torch_rng"])
    sa, sb = la["optimizer"], lb["optimizer"]
    assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()
    for index in sa["state"]:
        for key in sa["state"][index]:
            assert torch.equal(sa["state"][index][key], sb["state"][index][key])


@pytest.mark.parametrize("agent", list(AGENTS))
@pytest.mark.parametrize("hidden, batch", [(32, 6), (16, 1), (8, 2), (64, 1)])
def test_a_stacked_model_computes_each_seeds_numbers(agent, hidden, batch):
    # Small layers and few rows are where batched kernels stop matching solo ones.
    n_agents, obs_dim = 5, 11
    models = []
    for seed in range(3):
        torch.manual_seed(seed)
        models.append(build_agent(agent, obs_dim, 3, hidden_size=hidden))
    stacked = stack_agents(models)
    for k, model in enumerate(models):  # the solo weights come back
        state = member_state(stacked, k)
        assert all(torch.equal(state[name], value) for name, value in model.state_dict().items())
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(6, 3 * batch, n_agents, obs_dim, generator=g)
    alive = torch.rand(6, 3 * batch, n_agents, generator=g) > 0.3

    def play(model, rows):
        state, total, outs = model.initial_state(obs.shape[1] if rows is None else batch, n_agents), 0.0, []
        for t in range(obs.shape[0]):
            o, a = (obs[t], alive[t]) if rows is None else (obs[t, rows], alive[t, rows])
            logits, value, state, info = model(o, state, a)
            total = total + logits.square().sum() + value.sum()
            outs.append((logits.detach(), value.detach(), info["attention"]))
        total.backward()
        return outs

    together = play(stacked, None)
    for k, model in enumerate(models):
        rows = slice(k * batch, (k + 1) * batch)
        alone = play(model, rows)
        for (lt, vt, at), (la, va, aa) in zip(together, alone):
            assert torch.equal(lt[rows], la) and torch.equal(vt[rows], va)
            assert (at is None) == (aa is None) and (at is None or torch.equal(at[rows], aa))
        for (name, p), (_, q) in zip(model.named_parameters(), stacked.named_parameters()):
            assert torch.equal(p.grad, q.grad[k]), name


def test_stacking_refuses_what_it_cannot_stack():
    with pytest.raises(ValueError, match="one agent and one configuration"):
        stack_agents([build_agent("nc", 4, 2), build_agent("nc", 4, 2, hidden_size=16)])

    class Odd(type(build_agent("nc", 4, 2))):
        def __init__(self, obs_dim, n_actions):
            super().__init__(obs_dim, n_actions, hidden_size=8)
            self.gain = nn.Parameter(torch.ones(8))

    with pytest.raises(TypeError, match="cannot be stacked"):
        stack_agents([Odd(4, 2), Odd(4, 2)])
    lone = build_agent("nc", 4, 2)
    assert stack_agents([lone]) is lone


def test_optimizer_states_round_trip_through_the_solo_format():
    models = [build_agent("commnet", 5, 2, hidden_size=8) for _ in range(2)]
    stacked = stack_agents(models)
    optimizer = torch.optim.RMSprop(stacked.parameters(), lr=0.01)
    sum(p.square().sum() for p in stacked.parameters()).backward()
    optimizer.step()
    states = [member_optimizer_state(optimizer, stacked, k) for k in range(2)]
    for k, model in enumerate(models):  # each fits its solo optimizer
        torch.optim.RMSprop(model.parameters(), lr=0.01).load_state_dict(states[k])
    again = stack_agents([build_agent("commnet", 5, 2, hidden_size=8) for _ in range(2)])
    load_member_states(again, [member_state(stacked, k) for k in range(2)])
    fresh = torch.optim.RMSprop(again.parameters(), lr=0.01)
    load_member_optimizer_states(fresh, again, states)
    for a, b in zip(fresh.state_dict()["state"].values(), optimizer.state_dict()["state"].values()):
        assert torch.equal(a["square_avg"], b["square_avg"]) and torch.equal(a["step"], b["step"])


@pytest.mark.parametrize("agent, env_id, config", [
    ("imanet", "grid-junction-easy", SMALL),
    ("commnet", "predator-prey-small", TrainConfig(epochs=2, updates_per_epoch=2, batch_size=80, grad_clip=0.5)),
    ("nc", "sumo-junction-easy", TrainConfig(epochs=2, updates_per_epoch=1, batch_size=40)),
    ("ic3net", "grid-junction-easy", TrainConfig(epochs=2, updates_per_epoch=1, batch_size=20, num_envs=1)),
    ("nc", "grid-junction-easy", TrainConfig(epochs=3, updates_per_epoch=1, batch_size=40, curriculum_p_arrive=0.1,
                                             curriculum_start=1, curriculum_end=3)),  # the rate set on the group
])
def test_each_seed_of_a_group_is_its_solo_run(tmp_path, agent, env_id, config):
    # ic3net: a small model with one env per seed, whose products take other kernels batched than solo
    options = {"hidden_size": 16} if agent == "ic3net" else {}
    result = train_seeds(env_id, agent, [3, 1, 4], out=tmp_path / "group", config=config, progress=False,
                         model_options=options)
    assert result.failed == {} and [p.relative_to(tmp_path / "group").as_posix() for p in result.run_dirs] == \
        [f"{agent}/seed-{s}" for s in (3, 1, 4)]
    for seed in (1, 4):
        solo = train(env_id, agent, seed=seed, out=tmp_path / f"solo{seed}", config=config, progress=False,
                     model_options=options)
        _assert_same_run(tmp_path / "group" / agent / f"seed-{seed}", solo)
        assert runs.load_config(solo) == {**runs.load_config(tmp_path / "group" / agent / f"seed-{seed}")}


def test_a_resumed_group_ends_as_the_solo_runs(tmp_path):
    first = TrainConfig(**{**SMALL.__dict__, "epochs": 1})
    group = train_seeds("grid-junction-easy", "imanet", [0, 1], out=tmp_path / "g", config=first, progress=False)
    # A third run, trained on its own to the same epoch, joins their group.
    late = train_seeds("grid-junction-easy", "imanet", [2], out=tmp_path / "g", config=first, progress=False)
    beyond = {**runs.read_progress(group.run_dirs[0])[0], "epoch": 2}
    runs.append_progress(group.run_dirs[0], beyond)  # a row that last.pt does not cover
    result = resume_seeds([*group.run_dirs, *late.run_dirs], epochs=3, progress=False)
    assert result.failed == {}
    for seed in (0, 2):
        solo = train("grid-junction-easy", "imanet", seed=seed, out=tmp_path / f"s{seed}", config=SMALL, progress=False)
        _assert_same_run(tmp_path / "g" / "imanet" / f"seed-{seed}", solo)


def test_runs_stopped_at_different_epochs_catch_up_and_then_stack(tmp_path, monkeypatch):
    from imanet_sumo import train as trainer

    ahead = train_seeds("grid-junction-easy", "imanet", [1], out=tmp_path / "g", progress=False,
                        config=TrainConfig(**{**SMALL.__dict__, "epochs": 2}))
    behind = train_seeds("grid-junction-easy", "imanet", [0, 2], out=tmp_path / "g", progress=False,
                         config=TrainConfig(**{**SMALL.__dict__, "epochs": 1}))
    calls = []
    run_group = trainer._run_group

    def recorded(members, config, **kwargs):
        calls.append(([m.seed for m in members], [m.start for m in members], kwargs.get("until")))
        return run_group(members, config, **kwargs)

    monkeypatch.setattr(trainer, "_run_group", recorded)
    result = resume_seeds([*ahead.run_dirs, *behind.run_dirs], epochs=4, progress=False)
    assert result.failed == {}
    # seeds 0 and 2 alone to seed 1's epoch, then all three as one group: not one group after another
    assert calls == [([0, 2], [1, 1], 2), ([1, 0, 2], [2, 2, 2], 4)]
    monkeypatch.setattr(trainer, "_run_group", run_group)
    for seed in (0, 1):
        solo = train("grid-junction-easy", "imanet", seed=seed, out=tmp_path / f"s{seed}", progress=False,
                     config=TrainConfig(**{**SMALL.__dict__, "epochs": 4}))
        _assert_same_run(tmp_path / "g" / "imanet" / f"seed-{seed}", solo)


def test_a_lone_run_that_fails_while_catching_up_fails_alone(tmp_path):
    behind = train_seeds("grid-junction-easy", "nc", [0], out=tmp_path / "g", progress=False,
                         config=TrainConfig(**{**SMALL.__dict__, "epochs": 1}))
    ahead = train_seeds("grid-junction-easy", "nc", [1], out=tmp_path / "g", progress=False,
                        config=TrainConfig(**{**SMALL.__dict__, "epochs": 2}))
    ckpt = runs.load_checkpoint(behind.run_dirs[0], "last")
    ckpt["model"]["policy_head.weight"].fill_(float("nan"))
    runs.save_checkpoint(behind.run_dirs[0], "last", ckpt)
    result = resume_seeds([*behind.run_dirs, *ahead.run_dirs], epochs=3, progress=False)
    assert list(result.failed) == behind.run_dirs and "probability" in result.failed[behind.run_dirs[0]]
    assert result.run_dirs == ahead.run_dirs and len(runs.read_progress(ahead.run_dirs[0])) == 3


def test_a_failing_seed_is_reported_and_the_others_go_on(tmp_path):
    first = TrainConfig(**{**SMALL.__dict__, "epochs": 1})
    group = train_seeds("grid-junction-easy", "nc", [0, 1, 2, 3], out=tmp_path / "g", config=first, progress=False)
    bad_numbers, bad_file = group.run_dirs[1], group.run_dirs[3]
    ckpt = runs.load_checkpoint(bad_numbers, "last")
    ckpt["model"]["policy_head.weight"].fill_(float("nan"))
    runs.save_checkpoint(bad_numbers, "last", ckpt)
    runs.checkpoint_path(bad_file, "last").write_bytes(b"not a checkpoint")
    result = resume_seeds(group.run_dirs, epochs=3, progress=False)
    assert set(result.failed) == {bad_numbers, bad_file} and result.run_dirs == [group.run_dirs[0], group.run_dirs[2]]
    assert "epoch 2" in result.failed[bad_numbers] and "probability" in result.failed[bad_numbers]
    assert len(runs.read_progress(bad_numbers)) == 1 and runs.load_checkpoint(bad_numbers, "last")["epoch"] == 1
    for seed in (0, 2):
        solo = train("grid-junction-easy", "nc", seed=seed, out=tmp_path / f"s{seed}", config=SMALL, progress=False)
        _assert_same_run(tmp_path / "g" / "nc" / f"seed-{seed}", solo)
    with pytest.raises(RuntimeError, match="probability"):  # alone, the error is raised as before
        resume_seeds([bad_numbers], epochs=3, progress=False)


def test_bad_seed_lists_are_refused_before_anything_is_written(tmp_path):
    for seeds, match in (([], "at least one"), ([1, 1], "more than once"), ([-1], "seed=-1"), ("0-4", "list")):
        with pytest.raises(ValueError, match=match):
            train_seeds("grid-junction-easy", "nc", seeds, out=tmp_path / "x", config=SMALL, progress=False)
    (tmp_path / "x" / "nc" / "seed-1").mkdir(parents=True)
    (tmp_path / "x" / "nc" / "seed-1" / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        train_seeds("grid-junction-easy", "nc", [0, 1], out=tmp_path / "x", config=SMALL, progress=False)
    assert sorted(p.name for p in (tmp_path / "x" / "nc").iterdir()) == ["seed-1"]


def test_cli_seeds_and_a_grouped_resume(tmp_path, capsys):
    base = ["train", "--env", "grid-junction-easy", "--agent", "nc", "--epochs", "1", "--updates-per-epoch", "1",
            "--batch-size", "40", "--no-progress", "--out", str(tmp_path / "g")]
    assert main([*base, "--seeds", "0-1,5"]) == 0
    printed = capsys.readouterr().out
    assert all(str(tmp_path / "g" / "nc" / f"seed-{s}") in printed for s in (0, 1, 5))
    for bad in ("1-0", "a", "0,0"):
        with pytest.raises(SystemExit):
            main([*base, "--seeds", bad])
        assert "--seeds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--seed", "1", "--seeds", "2-3"])
    assert "not allowed with" in capsys.readouterr().err
    folders = [str(tmp_path / "g" / "nc" / f"seed-{s}") for s in (0, 1, 5)]
    runs.checkpoint_path(folders[1], "last").write_bytes(b"broken")
    assert main(["train", "--resume", *folders, "--epochs", "2", "--no-progress"]) == 1
    printed = capsys.readouterr().out
    assert f"failed: {folders[1]}" in printed and f"run folder: {folders[2]}" in printed
    assert len(runs.read_progress(folders[2])) == 2 and len(runs.read_progress(folders[1])) == 1
