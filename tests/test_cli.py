"""The command line end to end: envs, rollout, and the analysis commands on a tiny SUMO run."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pandas as pd
import pytest

from imanet_sumo import runs
from imanet_sumo.cli import main


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def test_envs_lists_every_id_with_parameters(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "grid-junction-hard" in out and "sumo-junction-easy" in out
    assert "p_arrive=0.05" in out and "n_agents=10" in out
    assert main(["envs", "sumo-junction-easy"]) == 0
    one = capsys.readouterr().out
    assert one.startswith("sumo-junction-easy") and "grid-junction-hard" not in one
    assert "gui=false" in one and "depart_speed=null" in one  # as --set takes them


def test_rollout_prints_mean_and_std(capsys):
    assert main(["rollout", "grid-junction-easy", "--episodes", "6", "--policy", "forward"]) == 0
    out = capsys.readouterr().out
    assert "mean" in out and "std" in out and "collisions" in out


def test_export_of_a_folder_that_is_not_a_run_says_so(tmp_path, capsys):
    assert main(["export-collisions", str(tmp_path), "--out", str(tmp_path / "x.csv")]) == 2
    assert "is not a run folder: it has no config.json" in capsys.readouterr().err


def test_set_takes_the_spellings_envs_prints():
    from imanet_sumo.commands.common import parse_overrides

    # the way Python writes them (gui=False, depart_speed=None), as users copy them from error messages
    assert parse_overrides(["ssm=True", "gui=FALSE", "depart_speed=None", "obs_speed=false", "x=null"]) == {
        "ssm": True, "gui": False, "depart_speed": None, "obs_speed": False, "x": None}
    assert parse_overrides(["backend=traci", "p_arrive=0.3", "name=Nonesuch"]) == {
        "backend": "traci", "p_arrive": 0.3, "name": "Nonesuch"}


@pytest.mark.parametrize("argv, message", [
    (["rollout", "grid-junction-huge"], "'grid-junction-huge' is not registered"),
    (["rollout", "predator-prey-small", "--policy", "forward"], "policy='forward' needs a Traffic Junction env"),
    (["rollout", "grid-junction-easy", "--set", "p_arrive=1.5"], r"p_arrive=1.5: must be in [0, 1]"),
    (["rollout", "grid-junction-easy", "--set", "speed"], "--set 'speed': must be KEY=VALUE"),
    (["rollout", "grid-junction-easy", "--episodes", "0"], "--episodes=0: must be an integer >= 1"),
    # train, evaluate and sweep name a bad number by the flag the user typed, not the library's keyword
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--epochs", "0"], "--epochs=0: must be an integer >= 1"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--hidden-size", "0"], "--hidden-size=0: must be"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--seed", "-1"], "--seed=-1: must be an integer >= 0"),
    (["train", "--resume", "/nonexistent/run", "--epochs", "0"], "--epochs=0: must be an integer >= 1"),
    (["evaluate", "/nonexistent/run", "--episodes", "0"], "--episodes=0: must be an integer >= 1"),
    (["evaluate", "/nonexistent/run", "--num-envs", "0"], "--num-envs=0: must be an integer >= 1"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--threads", "0"], "--threads=0: must be"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--curriculum-p-arrive", "0.02"],
     "--curriculum-p-arrive=0.02: give --curriculum-end too"),
    # an env without an arrival probability is named first, before the ramp's own flags
    (["train", "--env", "predator-prey-small", "--agent", "nc", "--curriculum-p-arrive", "0.02"],
     "--curriculum-p-arrive=0.02: predator-prey-small has no arrival probability (p_arrive) to ramp"),
    (["train", "--env", "grid-junction-hard", "--agent", "nc", "--curriculum-p-arrive", "0.05"],
     "--curriculum-p-arrive=0.05: must be below grid-junction-hard's own p_arrive (0.05)"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--comm-rounds", "0"],
     "--comm-rounds is an option of commnet, imanet, ic3net, tarmac, not of nc"),
    (["train", "--env", "grid-junction-easy", "--agent", "tarmac", "--value-size", "0"], "--value-size=0: must be"),
    (["train", "--env", "grid-junction-easy", "--agent", "imanet", "--key-size", "8"],
     "--key-size is an option of tarmac, not of imanet"),
    (["train", "--env", "sumo-junction-easy", "--agent", "tarmac", "--comm-rounds", "0"],
     "--comm-rounds=0: must be an integer >= 1"),
    (["train", "--env", "sumo-junction-easy", "--agent", "imanet", "--hidden-size", "-3"], "--hidden-size=-3: must be"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--grad-clip", "-1"],
     "--grad-clip=-1.0: must be in [0, 1e+12]"),
    (["export-collisions", "/nonexistent/run", "--out", "x.csv"],
     "'/nonexistent/run' does not exist (a run folder written by imanet-sumo train)"),
    (["sweep", "/nonexistent/x.toml", "--workers", "0"], "--workers=0: must be an integer >= 1"),
    (["train", "--env", "grid-junction-easy", "--agent", "nc", "--comm-rounds", "2"],
     "--comm-rounds is an option of commnet, imanet, ic3net, tarmac, not of nc"),
    (["envs", "grid-junction-huge"], "env id 'grid-junction-huge' is not registered; known ids: predator-prey-small"),
    (["networks", "inspect", "/nonexistent/x.net.xml"], "imanet-sumo networks inspect: error: network file"),
])
def test_bad_input_is_a_clear_error(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.fixture(scope="module")
def tiny_sumo_run(tmp_path_factory) -> Path:
    """IMANet trained on the SUMO easy junction for one small update."""
    run = tmp_path_factory.mktemp("cli") / "run"
    assert main(["train", "--env", "sumo-junction-easy", "--agent", "imanet", "--epochs", "1",
                 "--updates-per-epoch", "1", "--batch-size", "60", "--hidden-size", "16",
                 "--no-progress", "--out", str(run)]) == 0
    return run


@pytest.mark.sumo
def test_compare_export_and_report_on_a_tiny_run(tiny_sumo_run, tmp_path, capsys):
    run = tiny_sumo_run
    assert main(["compare", str(run), "--level", "easy", "--episodes", "8", "--out", str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    assert "grid-junction-easy" in out and "sumo-junction-easy" in out and "sumo_only" in out
    assert "sumo-kinematic-easy" in out
    side = pd.read_csv(tmp_path / "cmp" / "side_by_side.csv")
    assert len(side) == 1 and "sumo-junction-easy success" in side.columns
    assert side["sumo-kinematic-easy conflicts/ep"].notna().all() and side["grid-junction-easy conflicts/ep"].isna().all()
    agreements = pd.read_csv(tmp_path / "cmp" / "agreement.csv")
    assert agreements["env"].tolist() == ["sumo-junction-easy", "sumo-kinematic-easy"]
    agreement = agreements.iloc[0]
    assert agreement["both"] + agreement["sumo_only"] == agreement["sumo"]
    assert agreement["both"] + agreement["grid_only"] == agreement["grid"]
    episodes = pd.read_csv(run / "eval" / "sumo-junction-easy" / "episodes.csv")
    assert len(episodes) == 8 and agreement["sumo"] == episodes["collisions"].sum()
    assert agreement["grid"] == episodes["grid_collisions"].sum()

    assert agreement["sumo"] > 0  # a barely trained policy collides on easy, so there is something to export
    for suffix in (".csv", ".parquet"):
        target = tmp_path / f"events{suffix}"
        assert main(["export-collisions", str(run), "--out", str(target), "--env", "sumo-junction-easy"]) == 0
        events = pd.read_csv(target) if suffix == ".csv" else pd.read_parquet(target)
        assert len(events) == agreement["sumo"]
        conflicts_file = target.with_name(f"events_conflicts{suffix}")
        conflicts = pd.read_csv(conflicts_file) if suffix == ".csv" else pd.read_parquet(conflicts_file)
        assert len(conflicts) == episodes["conflicts"].sum() > 0
        assert {"episode", "step", "sumo_time", "junction", "x", "y", "collider", "victim",
                "collider_route", "victim_route", "collider_speed", "sumo_type"} <= set(events.columns)
    assert main(["export-collisions", str(run), "--out", str(tmp_path / "events.txt")]) == 2

    direct = tmp_path / "direct.parquet"
    assert main(["evaluate", str(run), "--env", "sumo-junction-easy", "--episodes", "8",
                 "--collisions", str(direct)]) == 0
    assert len(pd.read_parquet(direct)) == agreement["sumo"]  # same seeds, same policy, same events
    assert main(["evaluate", str(run), "--episodes", "2", "--collisions", str(tmp_path / "e.json")]) == 2

    # An evaluation of this checkpoint with other episodes is kept unless --replace:
    # compare checks every run before it evaluates any, so a refusal writes nothing.
    folders = [run / "eval" / env for env in ("grid-junction-easy", "sumo-junction-easy", "sumo-kinematic-easy")]
    before = [(f / "summary.json").read_bytes() for f in folders]
    capsys.readouterr()
    assert main(["compare", str(run), "--episodes", "3", "--out", str(tmp_path / "cmp3")]) == 2
    err = capsys.readouterr().err
    assert "holds an evaluation of this checkpoint (epoch 1); this one would replace its 8 episodes from seed 0 " \
           "(this one: 3 from seed 0)" in err and "nothing was evaluated (--replace replaces them)" in err
    assert main(["evaluate", str(run), "--env", "sumo-junction-easy", "--episodes", "3"]) == 2
    assert "--replace replaces it" in capsys.readouterr().err
    assert [(f / "summary.json").read_bytes() for f in folders] == before and not (tmp_path / "cmp3").exists()
    import shutil

    other = tmp_path / "other"  # a second run without evaluations, given first: compare writes nothing of it
    shutil.copytree(run, other, ignore=shutil.ignore_patterns("eval"))
    assert main(["compare", str(other), str(run), "--episodes", "3", "--out", str(tmp_path / "cmp3")]) == 2
    assert f"{run / 'eval' / 'grid-junction-easy'} holds" in capsys.readouterr().err and not (other / "eval").exists()
    # without --level compare plays the level the runs were trained on, and says so when there is none
    config = json.loads((other / "config.json").read_text())
    for env_id, message in (("grid-junction-medium", "the runs were trained on different levels (medium: "),
                            ("predator-prey-small", "trained on predator-prey-small, which is not a junction level")):
        (other / "config.json").write_text(json.dumps({**config, "env_id": env_id}))
        assert main(["compare", str(other), str(run), "--episodes", "3", "--out", str(tmp_path / "cmp3")]) == 2
        assert message in capsys.readouterr().err and not (other / "eval").exists()
    from imanet_sumo.compare import trained_level

    # the env id's level, not a level override (evaluation plays the overrides on every env); no network of its own
    (other / "config.json").write_text(json.dumps({**config, "overrides": {**config["overrides"], "level": "medium"}}))
    assert trained_level([other, run]) == "easy"
    (other / "config.json").write_text(json.dumps({**config, "env_id": "sumo-intersection"}))
    with pytest.raises(ValueError, match="was trained on sumo-intersection"):
        trained_level([other])
    # the same episodes again keep what the evaluation had beside them: greedy replay, attention
    assert main(["compare", str(run), "--episodes", "8", "--out", str(tmp_path / "cmp8")]) == 0
    assert (folders[1] / "episodes_greedy.csv").is_file() and (folders[1] / "attention.npz").is_file()
    # an evaluation of a checkpoint that has moved on is stale: replaced without --replace
    summary = json.loads((folders[1] / "summary.json").read_text())
    (folders[1] / "summary.json").write_text(json.dumps({**summary, "checkpoint_epoch": 0}))
    assert main(["evaluate", str(run), "--env", "sumo-junction-easy", "--episodes", "8", "--seed", "1"]) == 0
    assert main(["evaluate", str(run), "--set", "obs_speed=true", "--episodes", "2"]) == 2
    assert "(obs_speed=true here, false in training)" in capsys.readouterr().err

    report = tmp_path / "report"
    assert main(["report", str(run), "--out", str(report)]) == 0
    index = (report / "index.md").read_text()
    for png in report.glob("figures/*.png"):
        assert png.name in index
        w, h = png_size(png)
        assert w >= 300 and h >= 200
    assert (report / "figures" / "curves_sumo-junction-easy.png").is_file()


@pytest.mark.sumo
def test_compare_trace_finds_exactly_the_disagreements_of_the_evaluation(tiny_sumo_run, tmp_path, capsys):
    """The traced episodes are evaluate's with one env at a time: the pairs it lists
    must be exactly the disagreements counted from that evaluation's event files."""
    from imanet_sumo.compare import CASES, _pairs, _read_events
    from imanet_sumo.evaluate import evaluate

    run = tiny_sumo_run
    assert main(["compare", str(run), "--level", "easy", "--episodes", "4", "--trace", "12",
                 "--seed", "7", "--out", str(tmp_path / "cmp"), "--replace"]) == 0
    assert "Disagreeing pairs per case" in capsys.readouterr().out
    found = pd.read_csv(tmp_path / "cmp" / "disagreements.csv", keep_default_na=False)
    assert set(found["case"]) <= set(CASES) and set(found["kind"]) <= {"grid_only", "sumo_only"}

    evaluate(run, env_id="sumo-junction-easy", episodes=12, seed=7, num_envs=1, save_attention=False)
    folder = run / "eval" / "sumo-junction-easy"
    sumo, grid = _pairs(_read_events(folder / "collisions.csv")), _pairs(_read_events(folder / "grid_collision_pairs.csv"))
    grid_only = grid - sumo
    sumo_only = {(e, t, a, b) for e, t, a, b in sumo - grid if (e, t - 1, a, b) not in grid}
    traced = {kind: set(zip(rows["episode"], rows["step"], rows["car_a"], rows["car_b"]))
              for kind, rows in found.groupby("kind")}
    assert traced.get("grid_only", set()) == grid_only
    assert traced.get("sumo_only", set()) == sumo_only
    assert len(found) > 0  # a barely trained policy disagrees somewhere, or the check above is empty
    # Every car of a pair is somewhere on SUMO's road, or has just left it (a SUMO-only pair).
    on_road = found[found["kind"] == "grid_only"]
    assert (on_road["a_lane"] != "").all() and (on_road["b_lane"] != "").all()
    assert main(["compare", str(run), "--trace", "-1"]) == 2
    assert "--trace=-1: must be an integer >= 0" in capsys.readouterr().err


def test_a_trace_without_disagreements_says_so():
    from imanet_sumo.compare import _cases_text, disagreement_cases

    none = disagreement_cases(pd.DataFrame(columns=["run", "episode", "step", "kind", "case"]))
    assert "none in the traced episodes" in _cases_text(none) and "Empty DataFrame" not in _cases_text(none)


def test_report_of_nothing_is_a_clear_error(tmp_path, capsys):
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_report_replaces_a_previous_report_whole_and_refuses_other_folders(tmp_path, capsys):
    runs = tmp_path / "runs"
    for agent in ("nc", "imanet"):
        assert main(["train", "--env", "predator-prey-small", "--agent", agent, "--epochs", "2",
                     "--updates-per-epoch", "1", "--batch-size", "40", "--hidden-size", "8",
                     "--no-progress", "--out", str(runs / agent)]) == 0
    out = tmp_path / "report"
    assert main(["report", str(runs), "--out", str(out)]) == 0
    first = {p.relative_to(out) for p in out.rglob("*")}
    (out / "figures" / "stale.png").write_bytes(b"old")
    assert main(["report", str(runs / "nc"), "--out", str(out)]) == 0
    assert not (out / "figures" / "stale.png").exists()
    assert "imanet" not in (out / "index.md").read_text()
    assert {p.relative_to(out) for p in out.rglob("*")} <= first
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    assert main(["report", str(runs), "--out", str(other)]) == 2
    assert "is not a report folder" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "keep me"
    (other / "index.md").write_text("# my docs")  # a docs folder with an index.md is not a report either
    assert main(["report", str(runs), "--out", str(other)]) == 2
    assert "is not a report folder" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "keep me" and (other / "index.md").read_text() == "# my docs"
    assert (out / ".imanet-sumo-report").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folder left


@pytest.mark.sumo
def test_compare_plays_the_runs_own_task_on_every_version(tmp_path, capsys):
    from imanet_sumo.compare import _runs_on

    run = tmp_path / "run"
    assert main(["train", "--env", "grid-junction-easy", "--agent", "nc", "--epochs", "1", "--updates-per-epoch", "1",
                 "--batch-size", "10", "--set", "p_arrive=0.05", "--no-progress", "--out", str(run)]) == 0
    assert main(["compare", str(run), "--level", "easy", "--episodes", "2", "--out", str(tmp_path / "cmp")]) == 0
    # each version played the run's arrival rate, into its standard folder (not eval/ENV+p_arrive=...)
    for env_id in ("grid-junction-easy", "sumo-junction-easy", "sumo-kinematic-easy"):
        summary = json.loads((run / "eval" / env_id / "summary.json").read_text())
        assert summary["overrides"]["p_arrive"] == 0.05 and "folder" not in summary
    assert sorted(p.name for p in (run / "eval").iterdir()) == \
        ["grid-junction-easy", "sumo-junction-easy", "sumo-kinematic-easy"]
    # a policy that observes speeds has no grid version to play
    speeds = {"agent": "nc", "env_id": "sumo-kinematic-easy", "overrides": {"obs_speed": True}}
    assert not _runs_on(speeds, "grid-junction-easy") and _runs_on(speeds, "sumo-junction-easy")


def test_compare_over_seeds_keeps_agents_settings_and_obs_speed_apart():
    from imanet_sumo.compare import over_seeds

    rows = [("nc", "", "", 1.0), ("nc", "", "", 0.5), ("nc", "", "+obs_speed=true", 0.2), ("imanet", "", "", 0.8),
            ("tarmac", "comm_rounds=1", "", 0.4), ("tarmac", "comm_rounds=2", "", 0.6),
            ("nc", "", "+p_arrive=0.1", 0.9)]
    side = pd.DataFrame([{"run": f"r{i}", "agent": a, "setting": s, "train_env": "sumo-kinematic-easy",
                          "overrides": o, "obs_speed": "obs_speed" in o, "seed": i,
                          ("grid-junction-easy", "success"): v, ("sumo-kinematic-easy", "success"): v / 2}
                         for i, (a, s, o, v) in enumerate(rows)]).set_index("run")
    table = over_seeds(side)
    nc = table.loc[("nc", "", "sumo-kinematic-easy", "")]
    assert nc[("grid-junction-easy", "success", "mean")] == pytest.approx(0.75)
    assert nc[("sumo-kinematic-easy", "success", "std")] == pytest.approx(0.1767767, abs=1e-6)  # ddof 1
    assert nc[("seeds", "", "")] == 2
    assert table.loc[("nc", "", "sumo-kinematic-easy", "+obs_speed=true"), ("seeds", "", "")] == 1
    assert table.loc[("nc", "", "sumo-kinematic-easy", "+p_arrive=0.1"), ("seeds", "", "")] == 1
    two = table.loc[("tarmac", "comm_rounds=2", "sumo-kinematic-easy", "")]
    assert two[("grid-junction-easy", "success", "mean")] == pytest.approx(0.6) and two[("seeds", "", "")] == 1
    # a frame from before settings and overrides were columns: one group per agent and env
    old = over_seeds(side.drop(columns=["setting", "overrides"]).iloc[:2])
    assert old.loc[("nc", "", "sumo-kinematic-easy", ""), ("seeds", "", "")] == 2


def test_compare_names_runs_by_their_setting(tmp_path):
    from imanet_sumo.compare import _label, _settings

    folders = []
    for name, rounds in (("tarmac", 1), ("tarmac-2", 2)):
        run = tmp_path / name / "seed-0"
        run.mkdir(parents=True)
        config = {"env_id": "grid-junction-easy", "agent": "tarmac", "seed": 0, "overrides": {"p_arrive": 0.1},
                  "train": {"epochs": 1}, "model": {"comm_rounds": rounds}}
        (run / "config.json").write_text(json.dumps(config))
        folders.append((run, config))
    settings = _settings([run for run, _ in folders])
    labels = [_label(config, settings[run]) for run, config in folders]
    assert labels == ["tarmac (comm_rounds=1)@grid-junction-easy+p_arrive=0.1/seed-0",
                      "tarmac (comm_rounds=2)@grid-junction-easy+p_arrive=0.1/seed-0"]
    alone = folders[0][0]
    assert _label(folders[0][1], _settings([alone])[alone]) == "tarmac@grid-junction-easy+p_arrive=0.1/seed-0"
    (alone / "config.json").write_text(json.dumps({**folders[0][1], "seed": "zero"}))
    with pytest.raises(ValueError, match=r"tarmac/seed-0'.*integer 'seed'"):
        _settings([alone])


@pytest.mark.sumo
def test_demo_runs_end_to_end_at_a_small_size(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--epochs", "1", "--episodes", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "[4/4] report" in printed and "sumo-kinematic-easy" in printed
    assert (out / "report" / "index.md").is_file() and (out / "collisions.csv").is_file()
    # a rerun reuses the finished training
    assert main(["demo", "--epochs", "1", "--episodes", "4", "--out", str(out)]) == 0


def test_train_takes_tarmacs_model_flags(tmp_path):
    out = tmp_path / "run"
    assert main(["train", "--env", "grid-junction-easy", "--agent", "tarmac", "--epochs", "1", "--updates-per-epoch",
                 "1", "--batch-size", "20", "--hidden-size", "8", "--comm-rounds", "2", "--key-size", "4",
                 "--value-size", "6", "--no-progress", "--out", str(out)]) == 0
    model = json.loads((out / "config.json").read_text())["model"]
    assert model == {"hidden_size": 8, "comm_rounds": 2, "key_size": 4, "value_size": 6}
    weights = runs.load_checkpoint(out, "last")["model"]
    assert weights["key.weight"].shape == (4, 8) and weights["value.weight"].shape == (6, 8)
