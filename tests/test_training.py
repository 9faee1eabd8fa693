"""Training, run folders, resume, evaluation and the train/evaluate CLI."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import torch

from imanet_sumo import ENV_IDS, runs
from imanet_sumo.agents import AGENTS
from imanet_sumo.cli import main
from imanet_sumo.evaluate import collect_attention, evaluate, write_episode_tables
from imanet_sumo.rollout import make_policy, run_episodes
from imanet_sumo.train import TrainConfig, derive_seed, field_docs, resume, train
from imanet_sumo.registry import make_batch_env

GRID_ENVS = [e for e in ENV_IDS if not e.startswith("sumo-")]
TINY = TrainConfig(epochs=1, updates_per_epoch=1, batch_size=1, num_envs=2)


def _progress(run_dir):
    rows = runs.read_progress(run_dir)
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


def _weights(run_dir, which="last"):
    return runs.load_checkpoint(run_dir, which)["model"]


def _same_weights(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("env_id", GRID_ENVS)
@pytest.mark.parametrize("agent", list(AGENTS))
def test_smoke_every_agent_on_every_grid_env(tmp_path, env_id, agent):
    run_dir = train(env_id, agent, out=tmp_path / "run", config=TINY, progress=False)
    config = runs.load_config(run_dir)
    assert config["env_id"] == env_id and config["agent"] == agent
    assert config["train"]["reward_mode"] == ("team" if agent == "commnet" else "individual")
    rows = runs.read_progress(run_dir)
    assert len(rows) == 1 and list(rows[0]) == list(runs.PROGRESS_COLUMNS)
    assert rows[0]["epoch"] == "1" and int(rows[0]["episodes"]) == 2
    assert (rows[0]["collisions"] != "") == env_id.startswith("grid-junction")
    assert 0.0 <= float(rows[0]["success"]) <= 1.0 and np.isfinite(float(rows[0]["policy_loss"]))
    assert runs.checkpoint_path(run_dir, "last").is_file() and runs.checkpoint_path(run_dir, "best").is_file()


SMALL = TrainConfig(epochs=4, updates_per_epoch=2, batch_size=40)


@pytest.mark.parametrize("agent", ["imanet", "commnet"])
def test_same_seed_same_run_other_seed_other_run(tmp_path, agent):
    a = train("grid-junction-easy", agent, seed=3, out=tmp_path / "a", config=SMALL, progress=False)
    b = train("grid-junction-easy", agent, seed=3, out=tmp_path / "b", config=SMALL, progress=False)
    c = train("grid-junction-easy", agent, seed=4, out=tmp_path / "c", config=SMALL, progress=False)
    assert _progress(a) == _progress(b)
    assert _same_weights(_weights(a), _weights(b))
    assert _progress(a) != _progress(c)


class _Stop(KeyboardInterrupt):
    pass


def _stop_after(last: int):
    """An epoch hook that stops training (as Ctrl-C would) once epoch ``last`` is saved."""
    def hook(epoch, row):
        if epoch == last:
            raise _Stop
    return hook


def test_resume_equals_uninterrupted(tmp_path):
    full = train("predator-prey-small", "imanet", seed=1, out=tmp_path / "full", config=SMALL, progress=False)

    with pytest.raises(_Stop):
        train("predator-prey-small", "imanet", seed=1, out=tmp_path / "cut", config=SMALL, progress=False,
              on_epoch=_stop_after(2))
    cut = tmp_path / "cut"
    assert len(runs.read_progress(cut)) == 2
    # A row appended after the last checkpoint (killed between the two writes) is redone.
    with open(cut / runs.PROGRESS_FILE, "a") as fh:
        fh.write("3,0,0,0.5,1,1,,0,0,0,0.0\n")
    resume(cut, progress=False)
    assert _progress(cut) == _progress(full)
    assert _same_weights(_weights(cut), _weights(full))
    assert _same_weights(_weights(cut, "best"), _weights(full, "best"))
    full_opt = runs.load_checkpoint(full)["optimizer"]["state"]
    cut_opt = runs.load_checkpoint(cut)["optimizer"]["state"]
    assert all(torch.equal(full_opt[k]["square_avg"], cut_opt[k]["square_avg"]) for k in full_opt)


def test_resume_can_extend_a_finished_run(tmp_path, capsys):
    cfg = TrainConfig(epochs=2, updates_per_epoch=1, batch_size=20)
    run = train("predator-prey-small", "nc", out=tmp_path / "r", config=cfg, progress=False)
    resume(run, epochs=3, progress=False)
    assert [r["epoch"] for r in runs.read_progress(run)] == ["1", "2", "3"]
    assert runs.load_config(run)["train"]["epochs"] == 3
    with pytest.raises(ValueError, match="epochs=2: the run has already done 3"):
        resume(run, epochs=2, progress=False)
    assert runs.load_config(run)["train"]["epochs"] == 3
    # the command says it with the flag the user typed
    from imanet_sumo.cli import main

    assert main(["train", "--resume", str(run), "--epochs", "2", "--no-progress"]) == 2
    assert "--epochs=2: the run has already done 3" in capsys.readouterr().err
    assert runs.load_config(run)["train"]["epochs"] == 3


def test_existing_run_folder_is_never_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="--resume"):
        train("predator-prey-small", "nc", out=out, config=TINY, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_bad_input_raises_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="'sac'.*known agents"):
        train("predator-prey-small", "sac", out=tmp_path / "a", config=TINY, progress=False)
    with pytest.raises(ValueError, match="'grid-junction-mega'.*known ids"):
        train("grid-junction-mega", "nc", out=tmp_path / "b", config=TINY, progress=False)
    with pytest.raises(ValueError, match="batch_size=0"):
        TrainConfig(batch_size=0)
    with pytest.raises(ValueError, match="reward_mode='shared'"):
        TrainConfig(reward_mode="shared")
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        resume(tmp_path, progress=False)
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        evaluate(tmp_path)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_team_reward_mode_is_used_when_asked(tmp_path):
    cfg = TrainConfig(epochs=1, updates_per_epoch=1, batch_size=20, reward_mode="team")
    run = train("grid-junction-easy", "imanet", out=tmp_path / "r", config=cfg, progress=False)
    assert runs.load_config(run)["train"]["reward_mode"] == "team"
    ind = train("grid-junction-easy", "imanet", out=tmp_path / "i", config=TrainConfig(
        epochs=1, updates_per_epoch=1, batch_size=20, reward_mode="individual"), progress=False)
    # Same episodes (same seed), different returns: the value loss differs.
    assert _progress(run)[0]["value_loss"] != _progress(ind)[0]["value_loss"]


def test_derive_seed_is_stable_and_spread():
    assert derive_seed(0, 1, 2) == derive_seed(0, 1, 2)
    seeds = {derive_seed(0, e, u) for e in range(50) for u in range(10)}
    assert len(seeds) == 500 and all(0 <= s < 2**62 for s in seeds)


def test_every_train_config_field_has_help():
    from dataclasses import fields

    docs = field_docs(TrainConfig)
    assert set(docs) == {f.name for f in fields(TrainConfig)} and all(docs.values())


# ------------------------------------------------------------------- evaluation


@pytest.fixture(scope="module")
def trained_imanet(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "run"
    return train("predator-prey-normal", "imanet", out=out, config=TrainConfig(
        epochs=1, updates_per_epoch=1, batch_size=40), progress=False)


def test_evaluate_writes_episodes_and_summary(trained_imanet):
    summary = evaluate(trained_imanet, episodes=7, seed=5, num_envs=3)
    out = trained_imanet / "eval" / "predator-prey-normal"
    with open(out / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["episode"]) for r in rows] == list(range(7))
    assert [int(r["seed"]) for r in rows] == list(range(5, 12))
    mean_steps = np.mean([float(r["steps"]) for r in rows])
    assert summary["metrics"]["steps"]["mean"] == pytest.approx(mean_steps)
    assert json.loads((out / "summary.json").read_text())["metrics"] == summary["metrics"]
    first = (out / "episodes.csv").read_text()
    evaluate(trained_imanet, episodes=7, seed=5, num_envs=3)
    assert (out / "episodes.csv").read_text() == first
    with np.load(out / "attention.npz") as data:
        assert data["attention"].shape == (7, 40, 8, 8)


def test_the_last_checkpoint_is_evaluated_in_its_own_folder(trained_imanet, capsys):
    from imanet_sumo.cli import main

    best = evaluate(trained_imanet, episodes=3, seed=5, num_envs=3, save_attention=False)
    last = evaluate(trained_imanet, episodes=4, seed=5, num_envs=2, checkpoint="last", save_attention=False)
    folders = {c: trained_imanet / d / "predator-prey-normal" for c, d in (("best", "eval"), ("last", "eval-last"))}
    for which, summary, n in (("best", best, 3), ("last", last, 4)):  # the last did not replace the best
        written = json.loads((folders[which] / "summary.json").read_text())
        assert written["checkpoint"] == which and written["episodes"] == n and written["metrics"] == summary["metrics"]
    assert main(["evaluate", str(trained_imanet), "--checkpoint", "last", "--episodes", "2", "--no-attention"]) == 2
    assert "its 4 episodes from seed 5 (this one: 2 from seed 0); --replace replaces it" in capsys.readouterr().err
    assert json.loads((folders["last"] / "summary.json").read_text())["episodes"] == 4  # kept
    assert main(["evaluate", str(trained_imanet), "--checkpoint", "last", "--episodes", "4", "--seed", "5",
                 "--no-attention"]) == 0  # the same measurement again: nothing to lose
    assert main(["evaluate", str(trained_imanet), "--checkpoint", "last", "--episodes", "4", "--seed", "5",
                 "--no-greedy-replay"]) == 2  # would drop the greedy replay
    assert "this one would replace its greedy replay (episodes_greedy.csv); --replace" in capsys.readouterr().err
    assert main(["evaluate", str(trained_imanet), "--checkpoint", "last", "--episodes", "2", "--no-attention",
                 "--replace"]) == 0
    assert f"written to {folders['last']}/" in capsys.readouterr().out
    assert json.loads((folders["best"] / "summary.json").read_text())["episodes"] == 3


def test_greedy_episodes_do_not_depend_on_batch_size(trained_imanet):
    a = evaluate(trained_imanet, episodes=6, seed=2, greedy=True, num_envs=2)
    b = evaluate(trained_imanet, episodes=6, seed=2, greedy=True, num_envs=6)
    assert a["metrics"] == b["metrics"]


def test_evaluate_on_other_env_with_same_observation_size(trained_imanet):
    summary = evaluate(trained_imanet, env_id="predator-prey-large", episodes=2, num_envs=2)
    assert summary["env_id"] == "predator-prey-large" and summary["trained_on"] == "predator-prey-normal"
    assert (trained_imanet / "eval" / "predator-prey-large" / "episodes.csv").is_file()


def test_an_evaluation_of_another_task_gets_its_own_folder(trained_imanet):
    from analysis.runs import load_episodes, load_runs
    from analysis.tables import final_metrics

    standard = evaluate(trained_imanet, episodes=3, seed=5, num_envs=3, save_attention=False)
    other = evaluate(trained_imanet, episodes=3, seed=5, num_envs=3, save_attention=False,
                     overrides={"grid_size": 10, "max_steps": 10})  # the first is normal's own
    assert other["folder"] == "predator-prey-normal+max_steps=10"
    assert other["overrides"] == {"grid_size": 10, "max_steps": 10}
    folder = trained_imanet / "eval"
    assert json.loads((folder / "predator-prey-normal" / "summary.json").read_text())["metrics"] == standard["metrics"]
    assert json.loads((folder / other["folder"] / "summary.json").read_text())["folder"] == other["folder"]
    # The env's own default is the standard task: no tag, the standard folder.
    again = evaluate(trained_imanet, episodes=3, seed=5, num_envs=3, save_attention=False, overrides={"vision": 1})
    assert "folder" not in again and again["metrics"] == standard["metrics"]
    # Tables read the tagged folder as another env, never as the run's own evaluation.
    episodes = load_episodes(trained_imanet)
    assert set(episodes["eval_env"]) >= {"predator-prey-normal", other["folder"]}
    assert set(episodes.loc[episodes["eval_env"] == other["folder"], "eval_scenario"]) == {"normal"}
    final = final_metrics(load_runs(trained_imanet), episodes)
    own = episodes[episodes["eval_env"] == "predator-prey-normal"]
    assert final["success"].iloc[0] == pytest.approx(own["success"].mean())
    shutil.rmtree(folder / other["folder"])


def test_an_evaluation_on_another_env_plays_the_runs_task_there(tmp_path):
    from imanet_sumo.sweep import evaluation_is_current

    run = train("predator-prey-normal", "nc", out=tmp_path / "r", config=TrainConfig(
        epochs=1, updates_per_epoch=1, batch_size=40), overrides={"max_steps": 6}, progress=False)
    there = evaluate(run, env_id="predator-prey-large", episodes=4, num_envs=2)
    assert there["overrides"] == {"max_steps": 6} and "folder" not in there
    assert there["metrics"]["steps"]["mean"] <= 6
    assert evaluation_is_current(run, "predator-prey-large", {"episodes": 4})
    # A greedy-only evaluation goes to a folder of its own and leaves the standard one current.
    evaluate(run, env_id="predator-prey-large", episodes=4, num_envs=2, greedy=True)
    assert evaluation_is_current(run, "predator-prey-large", {"episodes": 4})
    # One evaluated at large's own episode length (as before the run's task went along) is not current.
    evaluate(run, env_id="predator-prey-large", episodes=4, num_envs=2, overrides={"max_steps": 75})
    summary = run / "eval" / "predator-prey-large+max_steps=75" / "summary.json"
    (run / "eval" / "predator-prey-large" / "summary.json").write_text(summary.read_text())
    assert not evaluation_is_current(run, "predator-prey-large", {"episodes": 4})


def test_eval_folder_names():
    from imanet_sumo.evaluate import eval_folder_name, standard_overrides

    grid = {"env_id": "grid-junction-easy", "overrides": {"p_arrive": 0.3}}
    assert eval_folder_name(grid, "grid-junction-easy", {"p_arrive": 0.3}) == "grid-junction-easy"
    assert eval_folder_name(grid, "grid-junction-easy", {"p_arrive": 1}) == "grid-junction-easy+p_arrive=1"
    assert eval_folder_name(grid, "grid-junction-easy", {"p_arrive": 1.0}) == "grid-junction-easy+p_arrive=1"
    # SUMO evaluations count near misses: switching that off is another evaluation, not the standard one.
    assert eval_folder_name(grid, "sumo-junction-easy", {"p_arrive": 0.3, "ssm": True}) == "sumo-junction-easy"
    assert eval_folder_name(grid, "sumo-junction-easy", {"p_arrive": 0.3, "ssm": False}) == \
        "sumo-junction-easy+ssm=false"
    assert eval_folder_name(grid, "sumo-junction-easy", {"p_arrive": 0.3, "ssm": True, "backend": "traci"}) == \
        "sumo-junction-easy"
    net = {"env_id": "sumo-intersection",
           "overrides": {"net_file": "/a/x.net.xml", "route_file": "/a/x.rou.xml", "p_arrive": 0.1}}
    assert standard_overrides(net, "sumo-intersection", {"net_file": "/b/y+z.net.xml"}) == \
        {"net_file": "/a/x.net.xml", "p_arrive": 0.1}  # routes belong to their network
    assert standard_overrides(net, "sumo-intersection", {"net_file": "/a/x.net.xml"}) == net["overrides"]
    assert eval_folder_name(net, "sumo-intersection", {"net_file": "/b/y+z.net.xml", "p_arrive": 0.1}) == \
        "sumo-intersection@y-z"  # the run's own task carried to the other network
    assert eval_folder_name(net, "sumo-intersection", {"net_file": "/b/y+z.net.xml", "p_arrive": 0.2}) == \
        "sumo-intersection@y-z+p_arrive=0.2"
    assert eval_folder_name(net, "sumo-intersection", {**net["overrides"], "n_max": 5}) == \
        "sumo-intersection+n_max=5"
    assert runs.override_tag({"a": "x+b=y"}, canonical=True) != runs.override_tag({"a": "x", "b": "y"}, canonical=True)
    assert runs.override_tag({"p_arrive": 1.0}) == "+p_arrive=1.0"  # a sweep's run folders keep their names


def test_evaluate_refuses_other_observation_size(trained_imanet):
    with pytest.raises(ValueError, match=r"observation size 34.*observation size 37"):
        evaluate(trained_imanet, env_id="predator-prey-medium", episodes=2)
    assert not (trained_imanet / "eval" / "predator-prey-medium").exists()


def test_collect_attention_weights_are_masked_distributions(trained_imanet):
    data = collect_attention(trained_imanet, episodes=3, seed=0)
    att, alive = data["attention"], data["alive"]
    assert att.shape == (3, 40, 8, 8) and alive.shape == (3, 40, 8)
    sums = att.sum(-1)
    live_pairs = alive.sum(-1, keepdims=True) >= 2
    listening = alive & live_pairs
    assert np.allclose(sums[listening], 1.0, atol=1e-5)
    assert np.all(sums[~listening] == 0)
    assert np.all(np.diagonal(att, axis1=2, axis2=3) == 0)
    assert list(data["seed"]) == [0, 1, 2]


def test_extra_episode_tables_are_written(tmp_path):
    rows = [{"episode": 0, "seed": 0, "success": 1.0}, {"episode": 1, "seed": 1, "success": 0.0}]
    extras = [{"collision_events": []},
              {"collision_events": [{"episode": 7, "step": 3, "car_a": "car_1", "car_b": "car_2"},
                                    {"episode": 7, "step": 9, "car_a": "car_0", "car_b": "car_3"}]}]
    written = write_episode_tables(tmp_path, rows, extras)
    assert sorted(p.name for p in written) == ["collisions.csv", "episodes.csv"]
    with open(tmp_path / "collisions.csv") as fh:
        events = list(csv.DictReader(fh))
    assert [(e["episode"], e["env_episode"], e["step"], e["car_b"]) for e in events] == [
        ("1", "7", "3", "car_2"), ("1", "7", "9", "car_3")]
    assert write_episode_tables(tmp_path / "none", rows, [{"collision_events": []}] * 2)[1:] == []


# -------------------------------------------------------------------------- CLI


def test_cli_train_evaluate_and_refusals(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--env", "predator-prey-small", "--agent", "nc", "--epochs", "1", "--updates-per-epoch", "1",
            "--batch-size", "20", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    before = (out / "progress.csv").read_text()
    assert main(args) == 2
    assert "already exists" in capsys.readouterr().err
    assert (out / "progress.csv").read_text() == before
    assert main(["train", "--resume", str(out), "--agent", "imanet", "--lr", "0.01"]) == 2
    assert "so --agent, --lr cannot be given" in capsys.readouterr().err
    assert main(["train", "--resume", str(out), "--hidden-size", "7", "--key-size", "3"]) == 2  # the model too
    assert "so --hidden-size, --key-size cannot be given" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "nosuch"), "--episodes", "4"]) == 2
    assert "nosuch' does not exist" in capsys.readouterr().err
    (tmp_path / "afile").write_text("mine")
    assert main([*args[:-3], "--out", str(tmp_path / "afile"), "--no-progress"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err and (tmp_path / "afile").read_text() == "mine"
    assert main([*args[:-3], "--out", str(tmp_path / "s{seed}"), "--seed", "3", "--no-progress"]) == 0
    assert (tmp_path / "s3" / "config.json").is_file()
    assert main(["watch", str(out), "--policy", "random", "--quiet", "--episodes", "1"]) == 0  # the run's env
    assert "episode 1/1" in capsys.readouterr().out
    assert main(["evaluate", str(out), "--episodes", "4", "--greedy"]) == 0
    printed = capsys.readouterr().out
    assert "success" in printed and "steps_per_agent" in printed
    assert main(["evaluate", str(tmp_path), "--episodes", "4"]) == 2
    assert "not a run folder" in capsys.readouterr().err
    # A finished run resumed without --epochs says so (and trains nothing).
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert "already trained its 1 epochs, nothing to do; --epochs N" in capsys.readouterr().out
    assert main(["train", "--resume", str(out), "--epochs", "1", "--no-progress"]) == 0  # the epochs it has
    printed = capsys.readouterr().out
    assert "already trained its 1 epochs, nothing to do; --epochs N" in printed
    success = float(runs.read_progress(out)[0]["success"])
    assert f"run folder: {out} (1 epochs; training success {success:.1%} in the last epoch, best {success:.1%} " \
           "at epoch 1)" in printed
    # a progress row beyond the last checkpoint (a stop between the two writes) is not a finished epoch:
    # the resume redoes it instead of calling the run done
    ahead = tmp_path / "ahead"
    shutil.copytree(out, ahead)
    config = json.loads((ahead / "config.json").read_text())
    (ahead / "config.json").write_text(json.dumps({**config, "train": {**config["train"], "epochs": 2}}))
    with open(ahead / "progress.csv", "a", encoding="utf-8") as fh:
        fh.write(before.splitlines()[-1].replace("1,", "2,", 1) + "\n")
    assert main(["train", "--resume", str(ahead), "--no-progress"]) == 0
    assert "nothing to do" not in capsys.readouterr().out
    assert runs.checkpoint_epoch(ahead, "last") == 2 and len(runs.read_progress(ahead)) == 2
    assert (out / "progress.csv").read_text() == before
    assert main(["evaluate", str(out), "--episodes", "2", "--collisions", str(tmp_path / "c.csv")]) == 0
    assert "records no collision events (only the SUMO envs do)" in capsys.readouterr().out
    assert not (tmp_path / "c.csv").exists()
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--last-k", "0"]) == 2
    assert "--last-k=0: must be an integer >= 1" in capsys.readouterr().err
    # Training on says which evaluations are now of an older checkpoint.
    assert main(["evaluate", str(out), "--episodes", "2", "--checkpoint", "last"]) == 0
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--epochs", "2", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert f"note: {out / 'eval-last' / 'predator-prey-small'} evaluated the last checkpoint of epoch 1; " \
           "that checkpoint is of epoch 2 now" in printed


# ------------------------------------------------------------------ learnability


def _random_success(env_id, episodes=300):
    core = make_batch_env(env_id, num_envs=50)
    metrics = run_episodes(core, make_policy("random", core, 0), episodes, seed=10_000)
    return float(np.mean([m["success"] for m in metrics]))


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["imanet", "ic3net", "tarmac"])
def test_learns_predator_prey_small(tmp_path, agent):
    # Random play: about 10% success in 19.4 steps (500 episodes).
    run = train("predator-prey-small", agent, out=tmp_path / "r", config=TrainConfig(epochs=8), progress=False)
    summary = evaluate(run, episodes=200, seed=10_000, checkpoint="last")
    random_success = _random_success("predator-prey-small")
    assert summary["metrics"]["success"]["mean"] >= random_success + 0.5
    assert summary["metrics"]["steps"]["mean"] <= 12.0


@pytest.mark.slow
def test_learns_grid_junction_easy(tmp_path):
    # Random play: about 5% success (500 episodes).
    run = train("grid-junction-easy", "imanet", out=tmp_path / "r", config=TrainConfig(epochs=20), progress=False)
    summary = evaluate(run, episodes=200, seed=10_000, checkpoint="last")
    random_success = _random_success("grid-junction-easy")
    assert summary["metrics"]["success"]["mean"] >= random_success + 0.3


@pytest.mark.sumo
def test_grid_policy_on_sumo_junction_gathers_collision_events(tmp_path):
    run = train("grid-junction-easy", "nc", out=tmp_path / "r", config=TrainConfig(
        epochs=1, updates_per_epoch=1, batch_size=20), progress=False)
    summary = evaluate(run, env_id="sumo-junction-easy", episodes=6, num_envs=3)
    out = run / "eval" / "sumo-junction-easy"
    with open(out / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and "grid_collisions" in rows[0]
    n_events = sum(len(e.get("collision_events", [])) for e in summary["extras"])
    sumo_collisions = sum(float(r["collisions"]) for r in rows)
    assert n_events == sumo_collisions  # one event per colliding pair and step, all gathered
    if n_events:
        with open(out / "collisions.csv") as fh:
            events = list(csv.DictReader(fh))
        assert len(events) == n_events and {e["episode"] for e in events} <= {str(i) for i in range(6)}


def test_checkpoint_that_does_not_fit_its_config_is_refused(tmp_path):
    cfg = TrainConfig(epochs=1, updates_per_epoch=1, batch_size=20)
    small = train("predator-prey-small", "nc", out=tmp_path / "small", config=cfg, progress=False)
    medium = train("predator-prey-medium", "nc", out=tmp_path / "medium", config=cfg, progress=False)
    (small / "checkpoints" / "best.pt").write_bytes((medium / "checkpoints" / "best.pt").read_bytes())
    with pytest.raises(ValueError, match="does not fit the nc model.*obs_dim 32"):
        evaluate(small, episodes=2)
    assert not (small / "eval").exists()


class _RunsCode:
    """A pickled object that would create a file when unpickled: what a hostile best.pt may hold."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_checkpoints_load_weights_only_and_bad_ones_are_clear_errors(tmp_path, capsys):
    run = train("predator-prey-small", "nc", out=tmp_path / "run", config=TINY, progress=False)
    best = run / "checkpoints" / "best.pt"
    good = best.read_bytes()
    marker = tmp_path / "code-ran"
    torch.save({"epoch": 1, "model": _RunsCode(marker)}, best)
    with pytest.raises(ValueError, match="can run code"):
        evaluate(run, episodes=2)
    assert not marker.exists()  # the object was never built
    for bad, word in [(b"", "cannot be loaded"), (good[: len(good) // 2], "cannot be loaded"),
                      (bytes(range(256)) * 8, "cannot be loaded")]:
        best.write_bytes(bad)
        assert main(["evaluate", str(run), "--episodes", "2"]) == 2
        assert word in capsys.readouterr().err
    assert not (run / "eval").exists()
    last = run / "checkpoints" / "last.pt"
    last.write_bytes(last.read_bytes()[:100])
    assert main(["train", "--resume", str(run), "--epochs", "2", "--no-progress"]) == 2
    assert "cannot be loaded" in capsys.readouterr().err
    assert len(runs.read_progress(run)) == 1  # nothing lost


def test_summary_is_strict_json_when_a_metric_is_undefined_in_every_episode(tmp_path):
    """No car completes in 2-step episodes of the hard junction: travel_steps is NaN in
    every episode, and summary.json says null (not NaN, which JSON readers reject)."""
    run = train("grid-junction-hard", "nc", out=tmp_path / "run", config=TINY, progress=False)
    evaluate(run, episodes=3, overrides={"max_steps": 2})
    text = (run / "eval" / "grid-junction-hard+max_steps=2" / "summary.json").read_text()  # another task
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"summary.json holds {c}"))
    assert summary["metrics"]["travel_steps"] == {"mean": None, "std": None}
    assert summary["metrics"]["success"]["mean"] is not None


def test_an_interrupted_evaluation_leaves_the_previous_one_whole(tmp_path, monkeypatch):
    run = train("grid-junction-easy", "imanet", out=tmp_path / "run", config=TINY, progress=False)
    folder = run / "eval" / "grid-junction-easy"
    evaluate(run, episodes=4, seed=0)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert {"episodes.csv", "summary.json", "attention.npz"} <= set(before)
    real = runs.atomic_write_json

    def interrupted(path, obj):  # Ctrl-C after episodes.csv and attention.npz are written
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "atomic_write_json", interrupted)
    with pytest.raises(KeyboardInterrupt):
        evaluate(run, episodes=6, seed=50)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # the old evaluation, untouched
    assert [p.name for p in (run / "eval").iterdir()] == ["grid-junction-easy"]  # no leftover folder
    monkeypatch.setattr(runs, "atomic_write_json", real)
    evaluate(run, episodes=6, seed=50)
    assert len((folder / "episodes.csv").read_text().splitlines()) == 7


def test_resume_without_checkpoints_is_refused_and_keeps_the_rows(tmp_path):
    cfg = TrainConfig(epochs=2, updates_per_epoch=1, batch_size=20)
    run = train("predator-prey-small", "nc", out=tmp_path / "run", config=cfg, progress=False)
    rows = (run / "progress.csv").read_text()
    import shutil

    shutil.rmtree(run / "checkpoints")
    with pytest.raises(ValueError, match="holds 2 epochs but .*last.pt is missing"):
        resume(run, epochs=3)
    assert (run / "progress.csv").read_text() == rows


def test_resume_from_a_checkpoint_of_another_model_is_a_clear_error(tmp_path, capsys):
    cfg = TrainConfig(epochs=1, updates_per_epoch=1, batch_size=20)
    small = train("predator-prey-small", "nc", out=tmp_path / "small", config=cfg, progress=False)
    medium = train("predator-prey-medium", "nc", out=tmp_path / "medium", config=cfg, progress=False)
    (small / "checkpoints" / "last.pt").write_bytes((medium / "checkpoints" / "last.pt").read_bytes())
    assert main(["train", "--resume", str(small), "--epochs", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "does not fit the nc model" in err and "Traceback" not in err
    assert len(runs.read_progress(small)) == 1  # nothing lost


def test_sizes_that_would_not_fit_are_refused_up_front(capsys):
    for setting, word in [("max_steps=100000000", "max_steps=100000000: must be an integer in [1, 10000]"),
                          ("n_max=100000", "n_max=100000: must be an integer in [1, 256]"),
                          ("grid_size=5000", "grid_size=5000")]:
        assert main(["rollout", "grid-junction-easy", "--episodes", "1", "--set", setting]) == 2
        assert word in capsys.readouterr().err
    assert main(["rollout", "predator-prey-small", "--episodes", "1", "--set", "n_agents=100000"]) == 2
    assert "n_agents=100000" in capsys.readouterr().err


def test_evaluation_without_attention_keeps_no_attention_records():
    """Memory of an evaluation that records no attention must not grow with recorded
    steps (they were allocated and kept for every batch: +85 MB per 1,000 hard episodes)."""
    import tracemalloc

    from imanet_sumo.agents import build_agent
    from imanet_sumo.evaluate import play_episodes

    env = make_batch_env("grid-junction-hard", num_envs=20)
    model = build_agent("imanet", env.obs_dim, env.n_actions, hidden_size=8)
    tracemalloc.start()
    play_episodes(model, env, episodes=100, seed=0, greedy=True, record_attention=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # one batch's records alone: 20 x 80 x 14 x 14 float32 + cells int64 = 1.6 MB; five were kept before
    assert peak < 4_000_000, f"peak {peak / 1e6:.1f} MB"


def test_resume_removes_cut_writes_and_every_run_file_has_one_mode(tmp_path):
    import stat

    cfg = TrainConfig(epochs=1, updates_per_epoch=1, batch_size=20)
    run = train("predator-prey-small", "nc", out=tmp_path / "run", config=cfg, progress=False)
    orphan = run / "checkpoints" / ".last.pt.k3x9q.tmp"  # what a kill -9 during torch.save leaves
    orphan.write_bytes(b"half a checkpoint")
    resume(run, epochs=2, progress=False)
    assert not orphan.exists()
    evaluate(run, episodes=2)
    modes = {p.relative_to(run).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in run.rglob("*") if p.is_file()}
    assert "progress.csv" in modes and "checkpoints/last.pt" in modes and "eval/predator-prey-small/summary.json" in modes
    assert len(set(modes.values())) == 1, modes  # atomic writes were 0600, the appended progress.csv 0644


def test_recorded_attention_goes_to_disk_batch_by_batch(tmp_path):
    """With ``record_to`` the attention records live in .npy files, filled per batch
    (an evaluation held them all in memory: +175 MB per 1,000 hard episodes)."""
    import tracemalloc

    from imanet_sumo.agents import build_agent
    from imanet_sumo.evaluate import play_episodes

    env = make_batch_env("grid-junction-hard", num_envs=20)
    model = build_agent("imanet", env.obs_dim, env.n_actions, hidden_size=8)
    in_memory = play_episodes(model, env, episodes=50, seed=3, greedy=False, record_attention=True)
    tracemalloc.start()
    on_disk = play_episodes(model, env, episodes=100, seed=3, greedy=False, record_attention=True, record_to=tmp_path)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 4_000_000, f"peak {peak / 1e6:.1f} MB"  # in memory: 100 x 80 x 14 x 14 x 4 B = 6.3 MB alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["alive.npy", "attention.npy", "cells.npy"]
    for key in ("attention", "alive", "cells"):
        np.testing.assert_array_equal(np.load(tmp_path / f"{key}.npy")[:50], in_memory[key])
    assert on_disk["metrics"][:50] == in_memory["metrics"]


def test_device_option_is_checked_and_recorded(tmp_path):
    for bad, match in (("gpu", "must be cpu, cuda or cuda:N"), (3, "must be cpu"), ("cuda:x", "must be cpu")):
        with pytest.raises(ValueError, match=match):
            TrainConfig(device=bad)
    if not torch.cuda.is_available():  # a sweep file may name a GPU; training without one is refused up front
        config = TrainConfig(**{**TINY.__dict__, "device": "cuda"})
        with pytest.raises(ValueError, match="sees no CUDA GPU"):
            train("grid-junction-easy", "nc", out=tmp_path / "gpu", config=config, progress=False)
        assert not (tmp_path / "gpu").exists()
    a = train("grid-junction-easy", "nc", seed=1, out=tmp_path / "a", config=TINY, progress=False)
    b = train("grid-junction-easy", "nc", seed=1, out=tmp_path / "b", progress=False,
              config=TrainConfig(**{**TINY.__dict__, "device": "cpu"}))
    assert runs.load_config(a)["train"]["device"] == "cpu" and _progress(a) == _progress(b)
    assert _same_weights(_weights(a), _weights(b))


def test_evaluation_replays_the_same_episodes_greedily(tmp_path):
    from analysis.report import evaluation_over_seeds
    from analysis.runs import BrokenRunWarning, load_episodes

    run = train("predator-prey-small", "tarmac", out=tmp_path / "r", config=SMALL, progress=False)
    both = evaluate(run, episodes=6, seed=40, num_envs=4)
    with open(run / "eval" / "predator-prey-small" / runs.GREEDY_EPISODES_FILE) as fh:
        replay = list(csv.DictReader(fh))
    assert [r["seed"] for r in replay] == [str(40 + i) for i in range(6)]
    assert both["greedy"] is False and set(both["greedy_metrics"]) == set(both["metrics"])
    greedy = evaluate(run, episodes=6, seed=40, num_envs=4, greedy=True)  # the greedy replay, as the main run
    assert greedy["metrics"] == both["greedy_metrics"] and "greedy_metrics" not in greedy
    # ... in a folder of its own: the standard (sampled) evaluation stays, and tables
    # do not read greedy episodes as sampled ones
    assert greedy["folder"] == "predator-prey-small+greedy"
    assert (run / "eval" / "predator-prey-small" / runs.GREEDY_EPISODES_FILE).exists()
    sampled = load_episodes(run)
    assert set(sampled["eval_env"]) == {"predator-prey-small", "predator-prey-small+greedy"}
    standard = sampled[sampled["eval_env"] == "predator-prey-small"]
    assert standard["success"].mean() == pytest.approx(both["metrics"]["success"]["mean"])
    evaluate(run, episodes=6, seed=40, num_envs=4, greedy_replay=False)
    assert not (run / "eval" / "predator-prey-small" / runs.GREEDY_EPISODES_FILE).exists()
    # an old --greedy evaluation in the standard folder (before +greedy folders) is not read as sampled
    standard_dir = run / "eval" / "predator-prey-small"
    (standard_dir / "summary.json").write_text((run / "eval" / "predator-prey-small+greedy" / "summary.json").read_text())
    with pytest.warns(BrokenRunWarning, match="greedy actions only"):
        assert set(load_episodes(run)["eval_env"]) == {"predator-prey-small+greedy"}
    evaluate(run, episodes=6, seed=40, num_envs=4)
    over = evaluation_over_seeds(load_episodes(run), load_episodes(run, actions="greedy"))
    assert over["success_greedy"].iloc[0] == pytest.approx(both["greedy_metrics"]["success"]["mean"])
    with pytest.raises(ValueError, match="actions='best'"):
        load_episodes(run, actions="best")


def test_tensorboard_logger_mirrors_progress(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    base = ["train", "--env", "grid-junction-easy", "--agent", "nc", "--epochs", "2", "--updates-per-epoch", "1",
            "--batch-size", "20", "--no-progress", "--logger", "tensorboard"]
    assert main([*base, "--out", str(tmp_path / "solo")]) == 0
    assert main([*base, "--seeds", "0-1", "--out", str(tmp_path / "group")]) == 0
    assert main(["train", "--resume", str(tmp_path / "solo"), "--epochs", "3", "--logger", "tensorboard",
                 "--no-progress"]) == 0
    for run_dir in (tmp_path / "solo", tmp_path / "group" / "nc" / "seed-1"):
        events = EventAccumulator(str(run_dir / "tensorboard"))
        events.Reload()
        rows = runs.read_progress(run_dir)
        got = {e.step: e.value for e in events.Scalars("train/success")}
        assert got == {int(r["epoch"]): pytest.approx(float(r["success"])) for r in rows}
        assert "train/policy_loss" in events.Tags()["scalars"]


def test_tensorboard_without_its_package_fails_before_anything_is_written(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails as if not installed
    with pytest.raises(ValueError, match=r"pip install 'imanet-sumo\[tensorboard\]'"):
        train("grid-junction-easy", "nc", out=tmp_path / "r", config=SMALL, progress=False, logger="tensorboard")
    assert not (tmp_path / "r").exists()
    train("grid-junction-easy", "nc", out=tmp_path / "r", config=SMALL, progress=False)
    before = {p: p.read_bytes() for p in (tmp_path / "r").rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match="needs the tensorboard package"):
        resume(tmp_path / "r", epochs=6, progress=False, logger="tensorboard")
    assert {p: p.read_bytes() for p in (tmp_path / "r").rglob("*") if p.is_file()} == before


def test_a_stopping_epoch_hook_loses_no_tensorboard_epoch(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def stop_at_two(epoch, row):
        if epoch == 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        train("grid-junction-easy", "nc", out=tmp_path / "r", config=SMALL, progress=False, logger="tensorboard",
              on_epoch=stop_at_two)
    resume(tmp_path / "r", progress=False, logger="tensorboard")
    events = EventAccumulator(str(tmp_path / "r" / "tensorboard"))
    events.Reload()
    assert sorted({e.step for e in events.Scalars("train/success")}) == [1, 2, 3, 4]


def test_train_runs_takes_folders_of_any_name_and_refuses_bad_input_before_writing(tmp_path):
    from imanet_sumo.train import train_runs, train_seeds

    with pytest.raises(ValueError, match="logger='wandb': must be one of csv, tensorboard"):
        train_runs("grid-junction-easy", "nc", [0], [tmp_path / "a"], config=SMALL, progress=False, logger="wandb")
    with pytest.raises(ValueError, match="2 seeds but 1 run folders"):
        train_runs("grid-junction-easy", "nc", [0, 1], [tmp_path / "a"], config=SMALL, progress=False)
    with pytest.raises(ValueError, match="must be a list of folders"):
        train_runs("grid-junction-easy", "nc", [0], str(tmp_path / "a"), config=SMALL, progress=False)
    assert not (tmp_path / "a").exists()
    # the folders train_seeds names, and any others, hold the same runs
    named = train_runs("grid-junction-easy", "nc", [1, 0], [tmp_path / "x", tmp_path / "y"], config=SMALL,
                       progress=False)
    assert named.run_dirs == [tmp_path / "x", tmp_path / "y"] and not named.failed
    group = train_seeds("grid-junction-easy", "nc", [0, 1], out=tmp_path / "g", config=SMALL, progress=False)
    for ours, theirs in ((tmp_path / "x", group.run_dirs[1]), (tmp_path / "y", group.run_dirs[0])):
        strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
        assert strip(runs.read_progress(ours)) == strip(runs.read_progress(theirs))



def test_training_leaves_torchs_global_random_state_alone(tmp_path):
    # Action sampling has generators of its own; resume and stacked seeds rely on
    # nothing drawing from the global stream once the weights exist.
    from imanet_sumo.agents import build_agent

    train("predator-prey-small", "ic3net", seed=2, out=tmp_path / "r", config=SMALL, progress=False)
    after_training = torch.get_rng_state()
    torch.manual_seed(2)  # what the run's setup does: seed, then build the model, then only train
    build_agent("ic3net", runs.load_config(tmp_path / "r")["obs_dim"], 5)
    assert torch.equal(after_training, torch.get_rng_state())
    assert torch.equal(runs.load_checkpoint(tmp_path / "r", "last")["torch_rng"], after_training)


def test_arrival_curriculum_ramps_the_arrivals_and_keeps_no_easier_best(tmp_path):
    ramp = TrainConfig(epochs=4, updates_per_epoch=1, batch_size=40, curriculum_p_arrive=0.05,
                       curriculum_start=1, curriculum_end=3)
    # epoch 1 at 0.05, epoch 2 halfway to the env's 0.25, epochs 3-4 at 0.25
    assert [ramp.arrival_probability(e, 0.25) for e in (1, 2, 3, 4)] == pytest.approx([0.05, 0.15, 0.25, 0.25])
    assert TrainConfig().arrival_probability(1, 0.25) == 0.25
    ramped = train("grid-junction-easy", "imanet", seed=2, out=tmp_path / "ramp", config=ramp, progress=False)
    plain = train("grid-junction-easy", "imanet", seed=2, out=tmp_path / "plain",
                  config=TrainConfig(epochs=4, updates_per_epoch=1, batch_size=40), progress=False)
    saved = runs.load_config(ramped)["train"]
    assert (saved["curriculum_p_arrive"], saved["curriculum_start"], saved["curriculum_end"]) == (0.05, 1, 3)
    # without a curriculum, config.json is that of a run trained before the option existed
    assert not {"curriculum_p_arrive", "curriculum_start", "curriculum_end"} & set(runs.load_config(plain)["train"])
    # fewer cars on the road in epoch 1: fewer collisions, and a smaller waiting penalty
    first_ramped, first_plain = runs.read_progress(ramped)[0], runs.read_progress(plain)[0]
    assert float(first_ramped["collisions"]) < float(first_plain["collisions"])
    assert float(first_ramped["reward"]) > float(first_plain["reward"])
    # the best checkpoint is of an epoch at the env's own arrival probability
    assert runs.load_checkpoint(ramped, "best")["epoch"] >= 3


def test_a_curriculum_run_resumes_exactly(tmp_path):
    plain = train("grid-junction-easy", "nc", seed=1, out=tmp_path / "plain", config=SMALL, progress=False)
    ramp = TrainConfig(epochs=4, updates_per_epoch=2, batch_size=40, curriculum_p_arrive=0.1,
                       curriculum_start=1, curriculum_end=4)
    full = train("grid-junction-easy", "nc", seed=1, out=tmp_path / "full", config=ramp, progress=False)

    with pytest.raises(_Stop):
        train("grid-junction-easy", "nc", seed=1, out=tmp_path / "cut", config=ramp, progress=False,
              on_epoch=_stop_after(2))
    resume(tmp_path / "cut", progress=False)
    assert _progress(tmp_path / "cut") == _progress(full) != _progress(plain)
    assert _same_weights(_weights(tmp_path / "cut"), _weights(full))


def test_bad_arrival_curriculum_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match="curriculum_start=5, curriculum_end=0: give curriculum_p_arrive"):
        TrainConfig(curriculum_start=5)
    with pytest.raises(ValueError, match="curriculum_end=20: need curriculum_start < curriculum_end <= epochs"):
        TrainConfig(epochs=10, curriculum_p_arrive=0.02, curriculum_start=0, curriculum_end=20)
    with pytest.raises(ValueError, match="curriculum_start=4, curriculum_end=4"):
        TrainConfig(epochs=10, curriculum_p_arrive=0.02, curriculum_start=4, curriculum_end=4)
    with pytest.raises(ValueError, match="curriculum_p_arrive=2"):
        TrainConfig(epochs=10, curriculum_p_arrive=2, curriculum_end=4)
    with pytest.raises(ValueError, match="curriculum_p_arrive=0.02: give curriculum_end too"):
        TrainConfig(curriculum_p_arrive=0.02)
    ramp = TrainConfig(epochs=2, updates_per_epoch=1, batch_size=20, curriculum_p_arrive=0.1, curriculum_end=2)
    with pytest.raises(ValueError, match="predator-prey-small has no arrival probability"):
        train("predator-prey-small", "nc", out=tmp_path / "pp", config=ramp, progress=False)
    down = TrainConfig(epochs=2, updates_per_epoch=1, batch_size=20, curriculum_p_arrive=0.25, curriculum_end=2)
    with pytest.raises(ValueError, match=r"curriculum_p_arrive=0.25: must be below grid-junction-easy's own "
                                         r"p_arrive \(0.25\)"):
        train("grid-junction-easy", "nc", out=tmp_path / "tj", config=down, progress=False)
    assert not (tmp_path / "pp").exists() and not (tmp_path / "tj").exists()
    # the off values a config.json leaves out are the trainer's defaults
    assert runs.TRAIN_OPTIONAL == {k: getattr(TrainConfig(), k) for k in runs.TRAIN_OPTIONAL}


def test_a_curriculum_run_before_its_end_says_why_it_has_no_best_checkpoint(tmp_path):
    ramp = TrainConfig(epochs=4, updates_per_epoch=1, batch_size=20, curriculum_p_arrive=0.1, curriculum_end=4)

    with pytest.raises(_Stop):
        train("grid-junction-easy", "nc", out=tmp_path / "r", config=ramp, progress=False, on_epoch=_stop_after(2))
    with pytest.raises(FileNotFoundError, match="best checkpoint is kept only from epoch 4 on.*--checkpoint last"):
        evaluate(tmp_path / "r", episodes=2)
    assert evaluate(tmp_path / "r", episodes=2, checkpoint="last")
