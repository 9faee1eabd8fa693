"""The analysis package on small synthetic run folders with answers computed by hand."""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import attention as att
from analysis import collisions as col
from analysis.curves import curve_table, learning_curve_table, line_label, plot_learning_curves
from analysis.paired import PAIR_ORDER, paired_differences
from imanet_sumo.agent_info import AGENT_INFO
from analysis.report import build_report, evaluation_matrix, evaluation_summary
from analysis.runs import BrokenRunWarning, discover_runs, load_episodes, load_runs, read_runs, runs_at, split_env_id
from analysis.tables import TABLES, final_metrics, paper_table, paper_tables

PROGRESS_HEADER = "epoch,env_steps,episodes,success,steps,reward,collisions,entropy,policy_loss,value_loss,wall_time"
EPISODE_HEADER = "episode,seed,success,steps,steps_per_agent,avg_reward,collisions"
EVENT_HEADER = ",".join(col.EVENT_COLUMNS)


def make_run(root: Path, name: str, env_id: str, agent: str, seed: int, rows, overrides=None,
             train=None, model=None) -> Path:
    """A run folder with config.json and progress.csv; ``rows`` are (success, steps, reward) per epoch.

    ``train`` and ``model`` are added to the config's ``train`` (``{"epochs": len(rows)}``) and ``model`` blocks.
    """
    run = root / name
    run.mkdir(parents=True)
    config = {"env_id": env_id, "agent": agent, "seed": seed, "overrides": overrides or {},
              "train": {"epochs": len(rows), **(train or {})}, "model": dict(model or {}),
              "obs_dim": 3, "n_agents": 2, "n_actions": 2}
    (run / "config.json").write_text(json.dumps(config))
    lines = [PROGRESS_HEADER] + [
        f"{e},{100 * e},{10 * e},{s},{st},{r},,0.5,0.1,0.2,{0.5 * e}" for e, (s, st, r) in enumerate(rows, 1)
    ]
    (run / "progress.csv").write_text("\n".join(lines) + "\n")
    return run


def write_eval(run: Path, env_id: str, episodes, events=None, eval_dir: str = "eval") -> Path:
    """eval/<env_id>/episodes.csv from (success, steps, avg_reward, collisions) rows, plus collisions.csv
    (``eval_dir="eval-last"``: an evaluation of the last checkpoint)."""
    folder = run / eval_dir / env_id
    folder.mkdir(parents=True)
    lines = [EPISODE_HEADER] + [f"{i},{100 + i},{s},{st},{st / 2},{r},{c}" for i, (s, st, r, c) in enumerate(episodes)]
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
    if events is not None:
        (folder / "collisions.csv").write_text("\n".join([EVENT_HEADER, *events]) + "\n")
    return folder


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk; fails unless the file is a PNG."""
    head = Path(path).read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def assert_sensible_png(path: Path, min_w: int = 300, min_h: int = 200) -> None:
    w, h = png_size(path)
    assert min_w <= w <= 5000 and min_h <= h <= 5000, (w, h)


# ---------------------------------------------------------------------- runs


@pytest.fixture
def pp_runs(tmp_path):
    """Three IMANet seeds on predator-prey-small with final successes 0.5 / 0.7 / 0.9 (last 2 epochs)."""
    root = tmp_path / "runs"
    make_run(root, "s0", "predator-prey-small", "imanet", 0, [(0.1, 20, -1.0), (0.5, 10, 1.0), (0.5, 8, 2.0)])
    make_run(root, "s1", "predator-prey-small", "imanet", 1, [(0.2, 20, -1.0), (0.6, 10, 1.0), (0.8, 6, 3.0)])
    make_run(root / "nested", "s2", "predator-prey-small", "imanet", 2, [(0.3, 20, -1.0), (0.9, 4, 4.0), (0.9, 4, 4.0)])
    make_run(root, "nc0", "predator-prey-small", "nc", 0, [(0.4, 12, 0.0)])
    make_run(root, "tj", "grid-junction-easy", "nc", 0, [(0.25, 20, -2.0)], overrides={"n_max": 5, "level": "easy"})
    return root


def test_load_runs_one_row_per_run_and_epoch(pp_runs):
    frame = load_runs(pp_runs)
    assert len(frame) == 3 + 3 + 3 + 1 + 1
    assert frame["run_name"].nunique() == 5
    assert {"env_id", "family", "level", "scenario", "agent", "seed", "epoch", "success", "n_max"} <= set(frame.columns)
    tj = frame[frame["run_name"] == "tj"].iloc[0]
    assert (tj["family"], tj["level"], tj["scenario"], tj["n_max"]) == ("grid-junction", "easy", "easy", 5)
    assert tj["override_level"] == "easy"  # an override named like a run column is prefixed
    assert json.loads(tj["overrides"]) == {"n_max": 5, "level": "easy"}
    assert frame[frame["run_name"] == "s0"]["epoch"].tolist() == [1, 2, 3]
    assert pd.isna(frame.loc[frame["run_name"] == "s0", "n_max"]).all()
    # A parent folder finds the nested run; explicit run folders give the same frame.
    folders = discover_runs(pp_runs)
    assert [p.name for p in folders] == ["nc0", "s2", "s0", "s1", "tj"]
    pd.testing.assert_frame_equal(load_runs([str(p) for p in folders]), frame)


@pytest.mark.parametrize("env_id, expected", [
    ("predator-prey-crowded", ("predator-prey", None, "crowded")),
    ("grid-junction-medium", ("grid-junction", "medium", "medium")),
    ("sumo-junction-hard", ("sumo-junction", "hard", "hard")),
    ("cartpole", (None, None, None)),
])
def test_split_env_id(env_id, expected):
    assert split_env_id(env_id) == expected


def _missing_config(run):
    (run / "config.json").unlink()


def _bad_json(run):
    (run / "config.json").write_text('{"env_id": "predator-prey-small", ')


def _no_seed(run):
    (run / "config.json").write_text(json.dumps({"env_id": "predator-prey-small", "agent": "nc"}))


def _empty_progress(run):
    (run / "progress.csv").write_text("")


def _header_only(run):
    (run / "progress.csv").write_text(PROGRESS_HEADER + "\n")


def _cut_mid_row(run):
    text = (run / "progress.csv").read_text()
    (run / "progress.csv").write_text(text[: len(text) - 9])


def _short_row(run):
    with open(run / "progress.csv", "a") as f:
        f.write("3,300,30,0.5\n")


def _no_progress(run):
    (run / "progress.csv").unlink()


@pytest.mark.parametrize("damage, reason", [
    (_missing_config, "config.json is missing"),
    (_bad_json, "not valid JSON"),
    (_no_seed, "no integer 'seed'"),
    (_empty_progress, "progress.csv is empty"),
    (_header_only, "header but no rows"),
    (_cut_mid_row, "truncated"),
    (_short_row, "wrong number of fields"),
    (_no_progress, "progress.csv is missing"),
])
def test_half_written_run_is_skipped_with_a_warning(tmp_path, damage, reason):
    make_run(tmp_path, "good", "predator-prey-small", "nc", 0, [(0.5, 10, 1.0)])
    bad = make_run(tmp_path, "bad", "predator-prey-small", "nc", 1, [(0.5, 10, 1.0), (0.6, 9, 1.5)])
    damage(bad)
    with pytest.warns(BrokenRunWarning, match=rf"'.*bad'.*{re.escape(reason)}"):
        frame = load_runs(tmp_path)
    assert frame["run_name"].unique().tolist() == ["good"]


def test_failed_run_is_skipped(tmp_path):
    make_run(tmp_path, "good", "predator-prey-small", "nc", 0, [(0.5, 10, 1.0)])
    failed = make_run(tmp_path, "failed", "predator-prey-small", "nc", 1, [(0.5, 10, 1.0)])
    (failed / "failed.json").write_text('{"error": "boom"}')
    with pytest.warns(BrokenRunWarning, match="'.*failed'.*the run failed"):
        assert load_runs(tmp_path)["run_name"].unique().tolist() == ["good"]


def test_missing_path_raises(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_runs(tmp_path / "nope")


def test_load_episodes_names_train_and_eval_env(pp_runs):
    write_eval(pp_runs / "s0", "predator-prey-small", [(1, 4, 0.5, 0)])
    write_eval(pp_runs / "s0", "sumo-junction-easy", [(0, 20, -3.0, 2), (1, 20, -1.0, 0)])
    (pp_runs / "s1" / "eval" / "grid-junction-easy").mkdir(parents=True)
    (pp_runs / "s1" / "eval" / "grid-junction-easy" / "episodes.csv").write_text("episode,success,steps\n0,1")
    with pytest.warns(BrokenRunWarning, match="grid-junction-easy/episodes.csv is truncated"):
        eps = load_episodes(pp_runs)
    assert len(eps) == 3
    sumo = eps[eps["eval_env"] == "sumo-junction-easy"]
    assert set(sumo["train_env"]) == {"predator-prey-small"}
    assert set(sumo["eval_family"]) == {"sumo-junction"} and set(sumo["eval_level"]) == {"easy"}
    assert sumo["collisions"].tolist() == [2, 0]


def test_loaders_take_the_runs_read_once(pp_runs, tmp_path, monkeypatch):
    """A caller with several loaders reads the folders once: given read_runs' list, the loaders
    read no config again (so a broken run is warned of once) and answer as from the folders."""
    import analysis.runs as runs_module

    write_eval(pp_runs / "s0", "predator-prey-small", [(1, 4, 0.5, 0)])
    (pp_runs / "broken").mkdir()
    (pp_runs / "broken" / "config.json").write_text("{")
    with pytest.warns(BrokenRunWarning, match="'.*broken'"):
        infos = read_runs(pp_runs)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BrokenRunWarning)  # the broken config is not read again
        runs, eps = load_runs(infos), load_episodes(infos)
        events = col.load_collisions(infos)
    with pytest.warns(BrokenRunWarning):
        pd.testing.assert_frame_equal(runs, load_runs(pp_runs))
    with pytest.warns(BrokenRunWarning):
        pd.testing.assert_frame_equal(eps, load_episodes(pp_runs))
    assert len(eps) == 1 and events.empty
    # A subset is labelled over itself, as if read alone: one run's setting is always "".
    varied = make_run(tmp_path / "v", "a", "predator-prey-small", "imanet", 0, [(0.1, 20, 0.0)], train={"lr": 0.1})
    make_run(tmp_path / "v", "b", "predator-prey-small", "imanet", 1, [(0.1, 20, 0.0)], train={"lr": 0.2})
    both = read_runs(tmp_path / "v")
    assert [i.setting for i in both] == ["lr=0.1", "lr=0.2"]
    assert [i.setting for i in runs_at(both[:1])] == [""] == [i.setting for i in read_runs(varied)]
    with pytest.raises(ValueError, match="mixed"):
        load_runs([both[0], str(tmp_path / "v" / "b")])

    calls = []  # build_report reads each config once, whatever its loaders
    real = runs_module.read_config
    monkeypatch.setattr(runs_module, "read_config", lambda folder: calls.append(folder) or real(folder))
    with pytest.warns(BrokenRunWarning):
        build_report(pp_runs, tmp_path / "report")
    assert len(calls) == len(discover_runs(pp_runs)) == len(set(calls))


def test_evaluation_matrix_train_by_eval_env(pp_runs):
    write_eval(pp_runs / "s0", "sumo-junction-easy", [(0, 20, -3.0, 2), (1, 20, -1.0, 0)])  # run mean 0.5
    write_eval(pp_runs / "s1", "sumo-junction-easy", [(1, 20, -1.0, 0)])  # run mean 1.0
    write_eval(pp_runs / "s1", "predator-prey-small", [(1, 4, 1.0, 0), (0, 20, -1.0, 0)])
    write_eval(pp_runs / "tj", "grid-junction-easy", [(1, 20, -1.0, 0)])
    m = evaluation_matrix(load_episodes(pp_runs))
    assert list(m.columns) == ["grid-junction-easy", "predator-prey-small", "sumo-junction-easy", "runs"]
    assert m.loc[("imanet", "", "predator-prey-small", "{}"), "sumo-junction-easy"] == pytest.approx(0.75)  # (0.5 + 1) / 2
    assert m.loc[("imanet", "", "predator-prey-small", "{}"), "predator-prey-small"] == pytest.approx(0.5)
    assert m.loc[("imanet", "", "predator-prey-small", "{}"), "runs"] == 2
    assert np.isnan(m.loc[("nc", "", "grid-junction-easy", '{"level": "easy", "n_max": 5}'), "sumo-junction-easy"])
    with pytest.raises(ValueError, match="metric 'speed'"):
        evaluation_matrix(load_episodes(pp_runs), "speed")


# ---------------------------------------------------------------------- settings


@pytest.fixture
def setting_runs(tmp_path):
    """CommNet on predator-prey-small with two reward modes, two seeds each; two NC runs differing only in threads.

    Final success (k=1, the last epoch): team 0.6 / 0.8 (mean 70 %, sample std 14.1), individual 0.1 / 0.4
    (mean 25 %, std 21.2); averaged together they would give 47.5 %.
    """
    root = tmp_path / "runs"
    base = {"threads": 1, "entropy_coef": 0.01, "reward_mode": "individual"}
    for name, seed, mode, rows in [
        ("team0", 0, "team", [(0.2, 20, -1.0), (0.6, 10, 1.0)]),
        ("team1", 1, "team", [(0.4, 20, -1.0), (0.8, 6, 2.0)]),
        ("ind0", 0, "individual", [(0.3, 20, -1.0), (0.1, 18, -0.5)]),
        ("ind1", 1, "individual", [(0.1, 20, -1.0), (0.4, 14, 0.5)]),
    ]:
        make_run(root, name, "predator-prey-small", "commnet", seed, rows,
                 train={**base, "reward_mode": mode}, model={"hidden_size": 128})
    for name, seed, threads in [("nc0", 0, 1), ("nc1", 1, 4)]:  # threads change speed, not the setting
        make_run(root, name, "predator-prey-small", "nc", seed, [(0.5, 10, 1.0)],
                 train={**base, "threads": threads}, model={"hidden_size": 128})
    return root


def test_setting_labels_the_trainer_settings_that_vary_per_agent(setting_runs):
    runs = load_runs(setting_runs)
    labels = runs.groupby("run_name")["setting"].first().to_dict()
    # NC has reward_mode individual like half of CommNet, but it does not vary among NC's runs: no label.
    assert labels == {"team0": "reward_mode=team", "team1": "reward_mode=team",
                      "ind0": "reward_mode=individual", "ind1": "reward_mode=individual", "nc0": "", "nc1": ""}
    assert list(runs.columns[:10]) == ["run", "run_name", "env_id", "family", "level", "scenario", "agent",
                                       "setting", "seed", "overrides"]
    write_eval(setting_runs / "team0", "predator-prey-small", [(1, 4, 1.0, 0)])
    eps = load_episodes(setting_runs)
    assert eps["setting"].tolist() == ["reward_mode=team"]  # same label from the episode loader
    # The label depends on the runs loaded together: a run alone has nothing that varies.
    assert load_runs(setting_runs / "team0")["setting"].unique().tolist() == [""]


def test_paper_table_keeps_settings_in_separate_rows(setting_runs, tmp_path):
    final = final_metrics(load_runs(setting_runs), k=1)
    assert "setting" in final.columns
    table = paper_table(final, "table3", k=1)
    wide = table.wide()
    assert wide.index.tolist() == ["CommNet (reward_mode=individual)", "CommNet (reward_mode=team)", "NC", "IMANet"]
    small = ("Predator-Prey", "small", "ours")
    assert wide.loc["CommNet (reward_mode=team)", small] == "70.0 ± 14.1"
    assert wide.loc["CommNet (reward_mode=individual)", small] == "25.0 ± 21.2"
    assert wide.loc["NC", small] == "50.0 ± 0.0"  # both threads runs in one row
    for row in ("CommNet (reward_mode=team)", "CommNet (reward_mode=individual)"):  # the paper beside each row
        assert wide.loc[row, ("Predator-Prey", "small", "paper")] == "99.0 ± 0.9"
    cell = table.cells.query("agent == 'commnet' and setting == 'reward_mode=team' and scenario == 'small' "
                             "and source == 'ours'")
    assert len(cell) == 1 and cell["mean"].item() == pytest.approx(70.0) and cell["n_seeds"].item() == 2
    assert "different trainer settings are separate rows" in table.caption
    files = table.write(tmp_path / "out")
    assert "| CommNet (reward_mode=team) | 70.0 ± 14.1 | 99.0 ± 0.9 |" in files["md"].read_text()
    assert r"CommNet (reward\_mode=individual) & $25.0 \pm 21.2$ & $99.0 \pm 0.9$" in files["tex"].read_text()
    cells = pd.read_csv(files["csv"], keep_default_na=False)
    assert sorted(set(cells["setting"])) == ["", "reward_mode=individual", "reward_mode=team"]
    assert len(cells) == 4 * 3 * 2  # (agent, setting) rows x sizes x (ours, paper)


def test_curves_and_evaluation_keep_settings_apart(setting_runs):
    runs = load_runs(setting_runs)
    t = curve_table(runs[runs["agent"] == "commnet"], "success").set_index(["setting", "epoch"])
    assert t.loc[("reward_mode=team", 2), "mean"] == pytest.approx(0.7)  # (0.6 + 0.8) / 2
    assert t.loc[("reward_mode=individual", 2), "mean"] == pytest.approx(0.25)  # (0.1 + 0.4) / 2
    assert t.loc[("reward_mode=team", 2), "n_runs"] == 2 and len(t) == 4
    assert line_label("imanet", "entropy_coef=0.02", 5) == "IMANet [entropy_coef=0.02] (5 seeds)"
    assert line_label("nc", "", 1) == "NC (1 seed)"
    assert line_label("tarmac", "", None, '{"net_file": "nets/star5.net.xml"}') == "TarMAC [net_file=star5]"
    write_eval(setting_runs / "team0", "predator-prey-small", [(1, 4, 1.0, 0)])
    write_eval(setting_runs / "ind0", "predator-prey-small", [(0, 20, -1.0, 0)])
    eps = load_episodes(setting_runs)
    m = evaluation_matrix(eps)
    assert m.loc[("commnet", "reward_mode=team", "predator-prey-small", "{}"), "predator-prey-small"] == 1.0
    assert m.loc[("commnet", "reward_mode=individual", "predator-prey-small", "{}"), "predator-prey-small"] == 0.0
    summary = evaluation_summary(eps).set_index("run")
    assert summary["setting"].tolist() == ["reward_mode=individual", "reward_mode=team"]


def test_curve_legend_of_long_settings_fits_inside_the_figure(tmp_path, monkeypatch):
    import analysis.curves as curves

    for i, (ent, gamma, mode) in enumerate([(0.01, 0.9, "team"), (0.03, 0.9, "individual"),
                                            (0.1, 1.0, "team"), (0.3, 1.0, "individual")]):
        make_run(tmp_path, f"r{i}", "predator-prey-small", "commnet", i, [(0.1, 10, -1.0), (0.3, 8, -0.5)],
                 train={"entropy_coef": ent, "gamma": gamma, "reward_mode": mode})
    drawn = {}
    monkeypatch.setattr(curves, "save_figure", lambda fig, path: drawn.setdefault("fig", fig))
    plot_learning_curves(load_runs(tmp_path), "predator-prey-small", tmp_path / "c.png")
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = drawn["fig"]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    legend = fig.legends[0].get_window_extent(canvas.get_renderer())
    assert len(fig.legends[0].get_texts()) == 4
    assert fig.bbox.x0 <= legend.x0 and legend.x1 <= fig.bbox.x1, "legend cut at the figure's edges"


def test_setting_with_a_key_missing_from_an_old_config(tmp_path):
    make_run(tmp_path, "new", "grid-junction-hard", "imanet", 0, [(0.5, 40, -1.0)],
             train={"entropy_coef": 0.02}, model={"scale_scores": True})
    make_run(tmp_path, "old", "grid-junction-hard", "imanet", 1, [(0.1, 40, -3.0)], model={"scale_scores": False})
    config = json.loads((tmp_path / "old" / "config.json").read_text())
    del config["model"]  # an old config without a model block
    (tmp_path / "old" / "config.json").write_text(json.dumps(config))
    make_run(tmp_path, "older", "grid-junction-hard", "imanet", 2, [(0.2, 40, -2.0)], train={"entropy_coef": 0.1},
             model={"scale_scores": True})
    labels = load_runs(tmp_path).groupby("run_name")["setting"].first().to_dict()
    assert labels == {"new": "entropy_coef=0.02, scale_scores=True",
                      "old": "entropy_coef=None, scale_scores=None",
                      "older": "entropy_coef=0.1, scale_scores=True"}
    final = final_metrics(load_runs(tmp_path))
    table = paper_table(final, "table5").wide()
    assert len(table.loc[table.index.str.startswith("IMANet")]) == 3  # three settings, three rows
    # final.csv's model column: each run's model options, the agent's defaults filled in
    models = dict(zip(final["run"].map(lambda r: Path(r).name), final["model"]))
    assert models == {"new": '{"attention": "dot", "comm_rounds": 1, "scale_scores": true}',
                      "old": '{"attention": "dot", "comm_rounds": 1}',
                      "older": '{"attention": "dot", "comm_rounds": 1, "scale_scores": true}'}


def test_a_curriculum_left_out_of_a_config_reads_as_off(tmp_path):
    ramp = {"curriculum_p_arrive": 0.02, "curriculum_start": 50, "curriculum_end": 200}
    make_run(tmp_path, "ramp", "grid-junction-hard", "imanet", 0, [(0.5, 80, -1.0)], train=ramp)
    make_run(tmp_path, "plain", "grid-junction-hard", "imanet", 0, [(0.4, 80, -1.0)])
    labels = load_runs(tmp_path).groupby("run_name")["setting"].first().to_dict()
    assert labels == {"ramp": "curriculum_end=200, curriculum_p_arrive=0.02, curriculum_start=50", "plain": ""}
    # on the progress basis, only the epochs at the env's own rate count
    short = make_run(tmp_path, "short", "grid-junction-hard", "nc", 0, [(0.9, 80, -1.0)] * 4 + [(0.3, 80, -1.0)] * 2,
                     train={"curriculum_p_arrive": 0.02, "curriculum_end": 5})
    final = final_metrics(load_runs(short), k=10).iloc[0]
    assert (final["success"], final["n"]) == (pytest.approx(0.3), 2)
    early = make_run(tmp_path, "early", "grid-junction-hard", "nc", 1, [(0.9, 80, -1.0)] * 3,
                     train={"curriculum_p_arrive": 0.02, "curriculum_end": 5})
    final = final_metrics(load_runs(early)).iloc[0]  # not yet at the full rate: no final value
    assert final["n"] == 0 and np.isnan(final["success"])


def test_a_curriculum_from_epoch_0_is_named_in_its_label(tmp_path):
    for name, start in (("from0", 0), ("from50", 50)):
        make_run(tmp_path, name, "grid-junction-hard", "imanet", 0, [(0.5, 80, -1.0)],
                 train={"curriculum_p_arrive": 0.02, "curriculum_start": start, "curriculum_end": 200})
    make_run(tmp_path, "plain", "grid-junction-hard", "imanet", 0, [(0.4, 80, -1.0)])
    labels = load_runs(tmp_path).groupby("run_name")["setting"].first().to_dict()
    assert labels == {"from0": "curriculum_end=200, curriculum_p_arrive=0.02, curriculum_start=0",
                      "from50": "curriculum_end=200, curriculum_p_arrive=0.02, curriculum_start=50", "plain": ""}


def test_evaluation_matrix_keeps_runs_with_other_env_overrides_apart(tmp_path):
    """Runs of one agent and env with other env overrides (obs_speed) are other experiments."""
    for seed, obs_speed in ((0, False), (1, True), (2, False)):
        run = make_run(tmp_path, f"r{seed}", "sumo-kinematic-easy", "imanet", seed, [(0.5, 20, -1.0)],
                       overrides={"obs_speed": obs_speed})
        write_eval(run, "sumo-kinematic-easy", [(float(obs_speed), 20, -1.0, 0)])
    matrix = evaluation_matrix(load_episodes(tmp_path), "success")
    assert matrix["sumo-kinematic-easy"].tolist() == [0.0, 1.0] and matrix["runs"].tolist() == [2, 1]
    assert matrix.index.get_level_values("overrides").tolist() == ['{"obs_speed": false}', '{"obs_speed": true}']


# ---------------------------------------------------------------------- tables


def by_name(final: pd.DataFrame) -> pd.DataFrame:
    return final.assign(name=final["run"].map(lambda r: Path(r).name)).set_index("name")


def test_final_metrics_mean_of_last_k_epochs_or_eval(pp_runs):
    runs = load_runs(pp_runs)
    final = by_name(final_metrics(runs, k=2))
    assert len(final) == 5
    assert final.loc["s1", "success"] == pytest.approx(0.7)  # (0.6 + 0.8) / 2
    assert final.loc["s1", "steps"] == pytest.approx(8.0)
    assert final.loc["s1", "basis"] == "progress" and final.loc["s1", "n"] == 2
    assert final.loc["s1", "epochs"] == 3
    assert final.loc["nc0", "n"] == 1  # fewer epochs than k: all of them
    assert by_name(final_metrics(runs, k=10)).loc["s1", "success"] == pytest.approx((0.2 + 0.6 + 0.8) / 3)
    # With evaluation episodes on the run's own env, they give the final value.
    write_eval(pp_runs / "s1", "predator-prey-small", [(1, 4, 1.0, 0), (0, 20, -1.0, 0), (1, 6, 2.0, 0), (1, 2, 3.0, 0)])
    write_eval(pp_runs / "s0", "sumo-junction-easy", [(0, 20, -3.0, 2)])  # another env: not used
    eps = load_episodes(pp_runs)
    f = by_name(final_metrics(runs, eps, k=2))
    assert f.loc["s1", "success"] == pytest.approx(0.75) and f.loc["s1", "steps"] == pytest.approx(8.0)
    assert f.loc["s1", "reward"] == pytest.approx(1.25) and f.loc["s1", "basis"] == "eval"
    assert f.loc["s1", "n"] == 4 and f.loc["s0", "basis"] == "progress"
    assert by_name(final_metrics(runs, eps, basis="eval")).index.tolist() == ["s1"]
    assert by_name(final_metrics(runs, eps, k=2, basis="progress")).loc["s1", "success"] == pytest.approx(0.7)
    with pytest.raises(ValueError, match="k=0"):
        final_metrics(runs, k=0)
    with pytest.raises(ValueError, match="basis='best'"):
        final_metrics(runs, basis="best")


def test_table3_cells_layout_and_paper_column(pp_runs):
    final = final_metrics(load_runs(pp_runs), k=2)
    table = paper_table(final, "table3", k=2)
    wide = table.wide()
    assert wide.index.tolist() == ["CommNet", "NC", "IMANet"]
    assert [c[1:] for c in wide.columns] == [
        (s, src) for s in ("small", "medium", "large") for src in ("ours", "paper")
    ]
    # IMANet seeds: 50, 70, 90 % -> mean 70, sample std 20.
    assert wide.loc["IMANet", ("Predator-Prey", "small", "ours")] == "70.0 ± 20.0"
    assert wide.loc["NC", ("Predator-Prey", "small", "ours")] == "40.0"  # one seed: no std
    assert wide.loc["IMANet", ("Predator-Prey", "small", "paper")] == "99.9 ± 0.1"
    assert wide.loc["CommNet", ("Predator-Prey", "large", "paper")] == "49.0 ± 0.4"
    assert wide.loc["CommNet", ("Predator-Prey", "small", "ours")] == "—"
    cell = table.cells.query("agent == 'imanet' and scenario == 'small' and source == 'ours'").iloc[0]
    assert (cell["mean"], cell["std"], cell["n_seeds"]) == (pytest.approx(70.0), pytest.approx(20.0), 3)
    assert "last 2 training epochs" in table.caption
    assert "1–3 seeds per cell" in table.caption and "1–3 epochs per run" in table.caption
    md = table.to_markdown()
    assert md.count("\n| ") == 4  # header + 3 agents
    assert "| IMANet | 70.0 ± 20.0 | 99.9 ± 0.1 | — | 99.0 ± 0.9 | — | 67.3 ± 6.0 |" in md


def test_table4_steps_and_table1_rows(pp_runs):
    final = final_metrics(load_runs(pp_runs), k=2)
    t4 = paper_table(final, "table4", k=2).wide()
    # IMANet steps: 9, 8, 4 -> mean 7, sample std sqrt(7) = 2.65
    assert t4.loc["IMANet", ("Predator-Prey", "small", "ours")] == "7.0 ± 2.65"
    assert t4.loc["IMANet", ("Predator-Prey", "large", "paper")] == "58.3 ± 0.09"
    t1 = paper_table(final, "table1").wide()
    assert t1.index.tolist() == ["NC", "IMANet"]
    assert t1.loc["NC", ("Predator-Prey", "sparse", "paper")] == "83.3 ± 0.9"
    assert (t1.xs("ours", axis=1, level="source") == "—").all().all()


def test_table5_grid_and_sumo_groups(tmp_path):
    make_run(tmp_path, "g0", "grid-junction-easy", "imanet", 0, [(0.9, 20, -1.0)])
    make_run(tmp_path, "g1", "grid-junction-easy", "imanet", 1, [(0.7, 20, -1.0)])
    make_run(tmp_path, "s0", "sumo-junction-hard", "commnet", 0, [(0.4, 80, -5.0)])
    make_run(tmp_path, "o0", "sumo-junction-hard", "commnet", 1, [(0.0, 80, -5.0)], overrides={"n_max": 3})
    table = paper_table(final_metrics(load_runs(tmp_path)), "table5")
    wide = table.wide()
    groups = [c[0] for c in wide.columns]
    assert groups == ["grid"] * 6 + ["SUMO"] * 3  # the paper's numbers sit beside the grid ones only
    assert ("SUMO", "easy", "paper") not in wide.columns
    assert wide.loc["IMANet", ("grid", "easy", "ours")] == "80.0 ± 14.1"
    assert wide.loc["IMANet", ("grid", "hard", "paper")] == "68.3 ± 7.8"
    assert wide.loc["IMANet", ("grid", "medium", "paper")] == "—"
    assert wide.loc["CommNet", ("SUMO", "hard", "ours")] == "40.0"  # the overridden run is left out
    assert "1 run(s) with env overrides left out" in table.caption
    files = table.write(tmp_path / "out")
    tex = files["tex"].read_text()
    assert r"\multicolumn{6}{c}{grid}" in tex and r"\multicolumn{3}{c}{SUMO}" in tex
    assert r"$80.0 \pm 14.1$" in tex and "\\label{tab:table5}" in tex
    cells = pd.read_csv(files["csv"])
    assert len(cells) == 3 * 3 * 3  # agents x levels x (grid ours, grid paper, SUMO ours)
    assert "grid difficult (hard) (paper)" in files["md"].read_text()


def test_a_later_baseline_gets_a_row_only_where_it_has_runs(tmp_path):
    make_run(tmp_path, "i0", "grid-junction-hard", "imanet", 0, [(0.6, 40, -3.0)])
    make_run(tmp_path, "t0", "grid-junction-hard", "tarmac", 0, [(0.8, 40, -2.0)])
    make_run(tmp_path, "t1", "grid-junction-hard", "tarmac", 1, [(0.6, 40, -2.0)])
    make_run(tmp_path, "c0", "grid-junction-hard", "ic3net", 0, [(0.5, 40, -2.0)], overrides={"n_max": 3})
    final = final_metrics(load_runs(tmp_path))
    table = paper_table(final, "table5")
    wide = table.wide()
    assert wide.index.tolist() == ["CommNet", "NC", "IMANet", "TarMAC"]  # IC3Net has overridden runs only
    assert wide.loc["TarMAC", ("grid", "hard", "ours")] == "70.0 ± 14.1"
    assert wide.loc["TarMAC", ("grid", "hard", "paper")] == "—"
    assert "TarMAC: not in the paper's table" in table.caption
    assert "1 run(s) with env overrides left out" in table.caption
    t3 = paper_table(final, "table3").wide()  # no Predator-Prey runs: the paper's rows only
    assert t3.index.tolist() == ["CommNet", "NC", "IMANet"]


def test_paper_tables_hold_the_papers_numbers():
    assert set(TABLES) == {"table1", "table3", "table4", "table5"}
    assert TABLES["table1"].paper[("imanet", "sparse")] == (90.3, 0.8)
    assert TABLES["table3"].paper[("nc", "large")] == (43.9, 6.9)
    assert TABLES["table4"].paper[("commnet", "medium")] == (18.1, 0.13)
    assert TABLES["table5"].paper[("nc", "hard")] == (50.3, 0.7)
    empty = paper_tables(final_metrics(pd.DataFrame()))
    assert all((t.wide().xs("ours", axis=1, level="source") == "—").all().all() for t in empty.values())
    with pytest.raises(ValueError, match="table2"):
        paper_table(final_metrics(pd.DataFrame()), "table2")


# ---------------------------------------------------------------------- curves


def test_curve_table_mean_std_and_smoothing(pp_runs):
    runs = load_runs(pp_runs)
    imanet = runs[runs["agent"] == "imanet"]
    t = curve_table(imanet, "success").set_index("epoch")
    assert t.loc[1, "mean"] == pytest.approx(0.2) and t.loc[1, "std"] == pytest.approx(0.1)
    assert t.loc[3, "mean"] == pytest.approx((0.5 + 0.8 + 0.9) / 3) and t.loc[3, "n_runs"] == 3
    s = curve_table(imanet, "success", smooth=2).set_index("epoch")
    # seed 0 smoothed: 0.1, 0.3, 0.5; seed 1: 0.2, 0.4, 0.7; seed 2: 0.3, 0.6, 0.9
    assert s.loc[2, "mean"] == pytest.approx((0.3 + 0.4 + 0.6) / 3)
    one = curve_table(runs[runs["agent"] == "nc"], "reward")
    assert np.isnan(one["std"]).all()
    with pytest.raises(ValueError, match="metric 'loss'"):
        curve_table(runs, "loss")
    with pytest.raises(ValueError, match="smooth=0"):
        curve_table(runs, "success", smooth=0)


def test_learning_curve_table_holds_the_figures_numbers(pp_runs):
    runs = load_runs(pp_runs)
    t = learning_curve_table(runs, "predator-prey-small", smooth=2)
    assert set(t["metric"]) == {"reward", "steps", "success"}  # collisions are not recorded
    imanet = t[(t["agent"] == "imanet") & (t["metric"] == "success")].set_index("epoch")
    assert imanet.loc[2, "mean"] == pytest.approx((0.3 + 0.4 + 0.6) / 3) and imanet.loc[2, "n_runs"] == 3
    with pytest.raises(ValueError, match="sumo-junction-easy"):
        learning_curve_table(runs, "sumo-junction-easy")


def test_curves_keep_runs_with_other_env_overrides_apart(tmp_path):
    make_run(tmp_path, "a", "predator-prey-small", "nc", 0, [(0.2, 20, 0.0)])
    make_run(tmp_path, "b", "predator-prey-small", "nc", 1, [(0.6, 20, 0.0)], overrides={"vision": 1})
    t = learning_curve_table(load_runs(tmp_path), "predator-prey-small")
    success = t[t["metric"] == "success"].set_index("overrides")["mean"]
    assert success.to_dict() == {"{}": pytest.approx(0.2), '{"vision": 1}': pytest.approx(0.6)}


def test_learning_curve_figure_is_a_png(pp_runs, tmp_path):
    runs = load_runs(pp_runs)
    out = plot_learning_curves(runs, "predator-prey-small", tmp_path / "fig" / "c.png", smooth=2)
    assert_sensible_png(out, min_w=600)
    with pytest.raises(ValueError, match="sumo-junction-easy"):
        plot_learning_curves(runs, "sumo-junction-easy", tmp_path / "x.png")


def test_learning_curves_leave_out_a_metric_that_never_changes(tmp_path):
    # Traffic Junction episodes always last T_max: a steps panel would be a flat line.
    make_run(tmp_path / "runs", "tj", "grid-junction-easy", "imanet", 0, [(0.2, 20, -5.0), (0.6, 20, -2.0)])
    make_run(tmp_path / "runs", "pp", "predator-prey-small", "imanet", 0, [(0.2, 18, -1.0), (0.6, 9, 0.5)])
    runs = load_runs(tmp_path / "runs")
    tj = plot_learning_curves(runs, "grid-junction-easy", tmp_path / "tj.png")
    pp = plot_learning_curves(runs, "predator-prey-small", tmp_path / "pp.png")
    assert png_size(tj)[0] * 3 == png_size(pp)[0] * 2  # reward + success panels against three


# ---------------------------------------------------------------------- collisions

EVENTS = [  # episode, step, sumo_time, junction, lane, x, y, collider, victim, routes, speeds, type
    "0,5,5.25,,:J3_3_0_0,35.0,35.5,c1,c2,E3-straight,S3-straight,10.0,9.0,junction",
    "0,6,6.00,,:J3_3_1_0,35.5,35.0,c1,c3,S3-straight,E3-straight,10.0,0.0,junction",
    "2,9,9.50,,E3_1_0,50.0,35.0,c4,c5,E3-straight,E3-straight,10.0,0.0,collision",
    "3,5,5.50,J3_3,,34.0,34.0,c6,c7,E3-straight,S3-straight,8.0,8.0,junction",
]


def test_collision_aggregates_known_answers(tmp_path):
    events = col.normalise_events(pd.read_csv(pd.io.common.StringIO("\n".join([EVENT_HEADER, *EVENTS]) + "\n")))
    assert events["junction"].tolist()[:2] == ["J3_3", "J3_3"]  # from the internal lane ids
    assert events["location"].tolist() == ["J3_3", "J3_3", "lane E3_1_0", "J3_3"]
    assert events["route_pair"].nunique() == 2  # (E, S) and (S, E) are one pair
    episodes = pd.DataFrame({"episode": [0, 1, 2, 3, 4]})
    stats = col.collision_stats(events, episodes)
    assert stats["per_episode"]["collisions"].tolist() == [2, 0, 1, 1, 0]
    assert "metric_collisions" not in stats["per_episode"]
    metric = col.collisions_per_episode(events, episodes.assign(collisions=[2, 0, 1, 3, 0]))
    assert metric["metric_collisions"].tolist() == [2, 0, 1, 3, 0]
    loc = stats["per_location"].set_index("location")
    assert loc.loc["J3_3", "collisions"] == 3 and loc.loc["J3_3", "episodes"] == 2
    assert loc.loc["J3_3", "share"] == pytest.approx(0.75) and loc.loc["lane E3_1_0", "location_kind"] == "lane"
    pairs = stats["per_route_pair"].set_index("route_pair")["collisions"]
    assert pairs.to_dict() == {"E3-straight + S3-straight": 3, "E3-straight + E3-straight": 1}
    steps = stats["per_step"].set_index("step")
    assert steps["collisions"].to_dict() == {5: 2, 6: 1, 7: 0, 8: 0, 9: 1}
    assert steps.loc[5, "per_episode"] == pytest.approx(2 / 5)
    with pytest.raises(ValueError, match="n_episodes=0"):
        col.collisions_per_step(events, 0)
    with pytest.raises(ValueError, match="lack column"):
        col.normalise_events(pd.DataFrame({"episode": [0]}))


def test_sumo_sim_column_names_are_accepted():
    raw = pd.DataFrame({"episode": [0], "step": [4], "kind": ["frontal"], "time": [2.5], "lane": ["E3_0_0"]})
    ev = col.normalise_events(raw)
    assert (ev["sumo_type"].item(), ev["sumo_time"].item()) == ("frontal", 2.5)
    assert (ev["location"].item(), ev["location_kind"].item()) == ("lane E3_0_0", "lane")
    # the keys of imanet_sumo.sumo_junction's collision_events
    raw = pd.DataFrame({"episode": [1], "step": [7], "sumo_time": [1.75], "junction": ["J3_3"], "lane": [":J3_3_0_0"],
                        "x": [35.0], "y": [36.0], "car_a": [2], "car_b": [0], "route_a": ["S3-straight"],
                        "route_b": ["E3-straight"], "speed_a": [10.0], "speed_b": [0.0], "type": ["junction"]})
    ev = col.normalise_events(raw).iloc[0]
    assert (ev["collider"], ev["victim"], ev["collider_speed"], ev["sumo_type"]) == (2, 0, 10.0, "junction")
    assert ev["route_pair"] == "E3-straight + S3-straight" and ev["location"] == "J3_3"


def test_collision_export_csv_and_parquet(tmp_path):
    run = make_run(tmp_path / "runs", "r", "sumo-junction-easy", "imanet", 0, [(0.5, 20, -1.0)])
    write_eval(run, "sumo-junction-easy", [(0, 20, -3.0, 2), (1, 20, -1.0, 0)], EVENTS[:2])
    csv_path, = col.export_collisions(run, tmp_path / "c.csv")
    pq_path, = col.export_collisions(run, tmp_path / "c.parquet")
    from_csv, from_pq = pd.read_csv(csv_path), pd.read_parquet(pq_path)
    assert len(from_csv) == len(from_pq) == 2
    assert from_pq["collider"].tolist() == ["c1", "c1"] and from_pq["sumo_time"].tolist() == [5.25, 6.0]
    assert from_csv["eval_env"].tolist() == ["sumo-junction-easy"] * 2
    with pytest.raises(ValueError, match="'.xlsx'"):
        col.export_collisions(run, tmp_path / "c.xlsx")
    with pytest.raises(ValueError, match="grid-junction-easy"):
        col.export_collisions(run, tmp_path / "c.csv", eval_env="grid-junction-easy")
    written = col.export_collision_stats(col.collision_stats(col.load_collisions(run)), tmp_path / "stats")
    assert sorted(p.name for paths in written.values() for p in paths)[:2] == [
        "collisions_events.csv", "collisions_events.parquet"]


CONFLICTS = [  # episode, step, end_step, begin, end, car_a, car_b, route_a, route_b, junction, kind, ttc, pet, drac, x, y
    (0, 3, 5, 2.0, 4.5, 0, 1, "E3-straight", "S3-straight", "J3_3", "crossing", 0.4, 0.2, 6.0, 35.0, 35.5),
    (0, 6, 8, 5.0, 7.5, 0, 2, "E3-straight", "E3-straight", "", "following", 1.2, float("nan"), 2.0, 50.0, 35.0),
    (1, 2, 3, 1.0, 2.5, 1, 2, "S3-straight", "E3-straight", "J3_3", "crossing", 2.5, 1.0, 0.5, 34.0, 35.0),
]


def test_conflicts_are_exported_beside_the_collisions_with_their_aggregates(tmp_path):
    run = make_run(tmp_path / "runs", "r", "sumo-kinematic-easy", "imanet", 0, [(0.5, 20, -1.0)])
    write_eval(run, "sumo-kinematic-easy", [(0, 20, -3.0, 2), (1, 20, -1.0, 0)], EVENTS[:2])
    cols = ["episode", "step", "end_step", "begin", "end", "car_a", "car_b", "route_a", "route_b", "junction",
            "kind", "min_ttc", "pet", "max_drac", "x", "y"]
    pd.DataFrame(CONFLICTS, columns=cols).to_csv(run / "eval" / "sumo-kinematic-easy" / "conflicts.csv", index=False)
    written = col.export_collisions(run, tmp_path / "c.parquet", stats_dir=tmp_path / "stats")
    assert written[:2] == [tmp_path / "c.parquet", tmp_path / "c_conflicts.parquet"]
    conflicts = pd.read_parquet(written[1])
    assert conflicts["location"].tolist() == ["J3_3", "road", "J3_3"]
    assert conflicts["route_pair"].tolist() == ["E3-straight + S3-straight", "E3-straight + E3-straight",
                                                "E3-straight + S3-straight"]
    per_location = pd.read_csv(tmp_path / "stats" / "sumo-kinematic-easy" / "conflicts_per_location.csv")
    assert per_location[["location", "conflicts", "episodes"]].values.tolist() == [["J3_3", 2, 2], ["road", 1, 1]]
    per_step = pd.read_csv(tmp_path / "stats" / "sumo-kinematic-easy" / "conflicts_per_step.csv")
    assert per_step["conflicts"].tolist() == [1, 1, 0, 0, 1] and per_step["per_episode"].tolist()[0] == 0.5
    assert (tmp_path / "stats" / "sumo-kinematic-easy" / "collisions_per_route_pair.parquet").is_file()


def test_export_of_a_run_without_sumo_evaluations_is_an_error_not_an_empty_file(tmp_path):
    run = make_run(tmp_path / "runs", "r", "grid-junction-easy", "nc", 0, [(0.5, 20, -1.0)])
    write_eval(run, "grid-junction-easy", [(0, 20, -3.0, 2)], [])
    with pytest.raises(ValueError, match="no SUMO evaluation"):
        col.export_collisions(run, tmp_path / "c.csv")
    assert not (tmp_path / "c.csv").exists()


def test_an_evaluation_filed_under_the_other_checkpoint_is_skipped_not_counted(tmp_path):
    """Before eval-last/ existed, --checkpoint last wrote to eval/: summary.json tells."""
    run = make_run(tmp_path / "runs", "r", "predator-prey-small", "nc", 0, [(0.5, 20, -1.0)])
    folder = write_eval(run, "predator-prey-small", [(1, 9, 1.0, 0)])
    (folder / "summary.json").write_text(json.dumps({"checkpoint": "last", "checkpoint_epoch": 1}))
    with pytest.warns(BrokenRunWarning, match="holds an evaluation of the last checkpoint.*under eval-last/"):
        assert load_episodes(run).empty
    (folder / "summary.json").write_text(json.dumps({"checkpoint": "best", "checkpoint_epoch": 1}))
    assert len(load_episodes(run)) == 1


def test_collisions_of_the_last_checkpoint_are_read_and_exported_apart(tmp_path):
    run = make_run(tmp_path / "runs", "r", "sumo-junction-easy", "nc", 0, [(1.0, 20, -1.0)])
    write_eval(run, "sumo-junction-easy", [(1, 20, -1.0, 1)], events=EVENTS[:1])
    with pytest.raises(ValueError, match="no SUMO evaluation of its last checkpoint.*--checkpoint last"):
        col.export_collisions(run, tmp_path / "c.csv", checkpoint="last")
    write_eval(run, "sumo-junction-easy", [(0, 20, -1.0, len(EVENTS))], events=EVENTS, eval_dir="eval-last")
    assert len(col.load_collisions(run)) == 1 and len(col.load_collisions(run, checkpoint="last")) == len(EVENTS) > 1
    col.export_collisions(run, tmp_path / "best.csv")
    col.export_collisions(run, tmp_path / "last.csv", checkpoint="last")
    assert len(pd.read_csv(tmp_path / "best.csv")) == 1 and len(pd.read_csv(tmp_path / "last.csv")) == len(EVENTS)
    with pytest.raises(ValueError, match="checkpoint='first'"):
        col.load_conflicts(run, checkpoint="first")
    from imanet_sumo.cli import main

    assert main(["export-collisions", str(run), "--out", str(tmp_path / "cli.csv"), "--checkpoint", "last"]) == 0
    assert len(pd.read_csv(tmp_path / "cli.csv")) == len(EVENTS)


def test_load_collisions_empty_and_truncated_files(tmp_path):
    a = make_run(tmp_path, "a", "sumo-junction-easy", "nc", 0, [(1.0, 20, -1.0)])
    b = make_run(tmp_path, "b", "sumo-junction-easy", "nc", 1, [(1.0, 20, -1.0)])
    write_eval(a, "sumo-junction-easy", [(1, 20, -1.0, 0)], events=[])  # no collisions: header only
    write_eval(b, "sumo-junction-easy", [(1, 20, -1.0, 0)], events=EVENTS[:1])
    path = b / "eval" / "sumo-junction-easy" / "collisions.csv"
    path.write_text(path.read_text()[:-5])
    with pytest.warns(BrokenRunWarning, match="truncated"):
        events = col.load_collisions(tmp_path)
    assert len(events) == 0


def test_collision_map_on_the_shipped_network(tmp_path):
    import networks
    net = networks.network_files("easy")["net"]
    events = col.normalise_events(pd.read_csv(pd.io.common.StringIO("\n".join([EVENT_HEADER, *EVENTS]) + "\n")))
    assert_sensible_png(col.plot_collision_map(net, events, tmp_path / "map.png"))
    assert_sensible_png(col.plot_collision_map(net, events.iloc[:0], tmp_path / "empty.png"))
    with pytest.raises(ValueError, match="does not exist"):
        col.plot_collision_map(tmp_path / "none.net.xml", events, tmp_path / "x.png")


# ---------------------------------------------------------------------- attention


def _attention_case():
    t, n = 3, 3
    w = np.zeros((t, n, n))
    w[:, 0, 1], w[:, 0, 2] = 0.75, 0.25
    w[:, 1, 0], w[:, 1, 2] = 0.5, 0.5
    w[:, 2, 0], w[:, 2, 1] = 0.1, 0.9
    alive = np.ones((t, n), dtype=bool)
    alive[2, 2] = False  # at t=2 each car hears one other: left out (min_others=2)
    pos = np.zeros((t, n, 2))
    pos[:, 1, 0], pos[:, 2, 0] = 1.0, 3.0  # distances 0-1: 1, 0-2: 3, 1-2: 2
    junction = np.array([[-1, -1, -1], [0, 0, 1], [0, 0, -1]])
    return w, alive, pos, junction


def test_attention_pairs_and_tables_known_answers():
    w, alive, pos, junction = _attention_case()
    pairs = att.attention_pairs(w, alive, pos, junction)
    assert len(pairs) == 12 and set(pairs["t"]) == {0, 1}
    p01 = pairs[(pairs.i == 0) & (pairs.j == 1)]
    assert p01["distance"].tolist() == [1.0, 1.0] and p01["same_junction_next"].tolist() == [True, True]
    assert not pairs[(pairs.i == 0) & (pairs.j == 2)]["same_junction_next"].any()
    by_d = att.attention_by_distance(pairs, bins=[0, 2, 4])
    assert by_d["pairs"].tolist() == [4, 8]
    assert by_d["mean_weight"].tolist() == pytest.approx([0.625, 0.4375])  # (.75+.5)/2; (.25+.5+.1+.9)/4
    assert by_d["ratio"].tolist() == pytest.approx([1.25, 0.875])
    by_j = att.attention_by_junction(pairs).set_index("same_junction_next")
    assert by_j.loc[True, "mean_weight"] == pytest.approx(0.625) and by_j.loc[False, "pairs"] == 8
    # A new episode starting at t=1 cuts "next step" across the boundary.
    cut = att.attention_pairs(w, alive, pos, junction, episode=np.array([0, 1, 1]))
    assert not cut[cut.t == 0]["same_junction_next"].any()
    assert len(att.attention_pairs(w, alive, pos, junction, min_others=1)) == 14


def test_flatten_the_evaluators_per_episode_layout():
    w, alive, pos, junction = _attention_case()  # T = 3 steps of one episode
    per_ep = {
        "attention": np.stack([w, w]), "alive": np.stack([alive, alive]),
        "positions": np.stack([pos, pos]), "junction": np.stack([junction, junction]),
        "length": np.array([3, 2]),  # episode 1 ended after 2 steps
    }
    flat = att.flatten_attention(per_ep)
    assert flat["weights"].shape == (5, 3, 3) and flat["episode"].tolist() == [0, 0, 0, 1, 1]
    assert flat["cells"] is None
    pairs = att.attention_pairs(flat["weights"], flat["alive"], flat["positions"], flat["junction"], flat["episode"])
    assert len(pairs) == 24  # 6 pairs at each of t = 0, 1 in both episodes
    # episode 0: cars 0 and 1 share junction 0 at its steps 1 and 2 (2 ordered pairs each); episode 1
    # ends after step 1, so only its step 0 has a next step, and episode 0's last step is not "next" to it
    assert pairs.groupby("episode")["same_junction_next"].sum().tolist() == [4, 2]
    with pytest.raises(ValueError, match="length"):
        att.flatten_attention({**per_ep, "length": np.array([4, 2])})
    with pytest.raises(ValueError, match="no 'weights' or 'attention'"):
        att.flatten_attention({"alive": alive})


def test_attention_from_grid_cells_and_bad_shapes(tmp_path):
    # easy: the junction is cell (3, 3); cars 0 and 1 both reach it at t=1 (a collision, but fine here)
    cells = np.array([[[3, 2], [2, 3], [6, 3]], [[3, 3], [3, 3], [6, 3]]])
    assert att.junctions_from_cells(cells, "easy").tolist() == [[-1, -1, -1], [0, 0, -1]]
    w = np.full((2, 3, 3), 0.5)
    pairs = att.attention_pairs(w, np.ones((2, 3), bool), cells=cells, level="easy")
    assert pairs[(pairs.t == 0) & (pairs.i == 0) & (pairs.j == 1)]["same_junction_next"].item()
    assert pairs[(pairs.t == 0) & (pairs.i == 0) & (pairs.j == 1)]["distance"].item() == pytest.approx(np.sqrt(2))
    with pytest.raises(ValueError, match=r"alive shape \(2, 2\)"):
        att.attention_pairs(w, np.ones((2, 2), bool), cells=cells)
    with pytest.raises(ValueError, match="positions"):
        att.attention_pairs(w, np.ones((2, 3), bool))
    np.savez(tmp_path / "attention.npz", weights=w, alive=np.ones((2, 3), bool), cells=cells)
    data = att.load_attention(tmp_path)
    assert set(data) == {"weights", "alive", "cells"}
    assert_sensible_png(att.plot_attention(pairs, tmp_path / "a.png"))
    with pytest.raises(ValueError, match="does not exist"):
        att.load_attention(tmp_path / "missing.npz")


# ---------------------------------------------------------------------- report


def test_run_labels_are_short_unique_and_name_a_seed_folders_cell():
    from analysis.report import _run_labels

    assert _run_labels(["s2/runs/my", "demo/e/imanet/seed-1"]) == {"s2/runs/my": "my",
                                                                  "demo/e/imanet/seed-1": "e-imanet-seed-1"}
    labels = _run_labels(["out/a/nc/seed-0", "out/b/nc/seed-0", "x/tj", "y/tj"])
    assert labels == {"out/a/nc/seed-0": "out-a-nc-seed-0", "out/b/nc/seed-0": "out-b-nc-seed-0", "x/tj": "x-tj",
                      "y/tj": "y-tj"}  # one more part of every path until none clash
    assert len(set(_run_labels(["p/a b", "p/a_b"]).values())) == 2  # unique after sanitising


def test_build_report_index_links_existing_files(pp_runs, tmp_path):
    write_eval(pp_runs / "s0", "sumo-junction-easy", [(0, 20, -3.0, 2), (1, 20, -1.0, 0), (0, 20, -2.0, 1)],
               EVENTS[:3])
    w, alive, pos, junction = _attention_case()
    np.savez(pp_runs / "s0" / "eval" / "sumo-junction-easy" / "attention.npz",
             weights=w, alive=alive, positions=pos, junction=junction)
    write_eval(pp_runs / "s1", "sumo-junction-easy", [(1, 20, -1.0, 0)])  # no collisions.csv: no events
    write_eval(pp_runs / "nc0", "predator-prey-small", [(1, 4, 1.0, 0), (0, 20, -1.0, 0)])
    broken = make_run(pp_runs, "zz_broken", "predator-prey-small", "nc", 3, [(0.5, 10, 1.0)])
    _cut_mid_row(broken)
    out = tmp_path / "report"
    with pytest.warns(BrokenRunWarning, match="zz_broken"):
        index = build_report([pp_runs], out, k=2)
    text = index.read_text()
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert links and all(not Path(link).is_absolute() for link in links)
    for link in links:
        assert (out / link).is_file(), link
    pngs = [link for link in links if link.endswith(".png")]
    assert {Path(p).name for p in pngs} == {
        "curves_predator-prey-small.png", "curves_grid-junction-easy.png",
        "collisions_s0_sumo-junction-easy.png", "attention_s0_sumo-junction-easy.png",
    }
    for png in pngs:
        assert_sensible_png(out / png)
    assert "| IMANet | 70.0 ± 20.0 |" in text  # Table 3 shown with our cell
    assert "## Skipped" in text and "zz_broken" in text
    assert "3 collisions in 3 episodes" in text and "0 collisions in 1 episodes" in text
    assert "counts 3 collisions, but 3 events" not in text  # s0: the events agree with episodes.csv
    assert "training env (rows) x evaluation env" in text
    assert "| NC | 50.0 | 98.0 ± 0.6 |" in text  # nc0's final value now comes from its evaluation
    for ext in ("csv", "parquet"):
        assert (out / "collisions" / "s0" / "sumo-junction-easy" / f"collisions_per_location.{ext}").is_file()
    assert (out / "tables" / "table5.tex").is_file()
    assert "setting" in pd.read_csv(out / "final.csv").columns and "setting" in pd.read_csv(out / "evaluation.csv")
    # Same files, same report, byte for byte (figures and Parquet included).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        build_report([pp_runs], tmp_path / "again", k=2)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "again") for p in (tmp_path / "again").rglob("*") if p.is_file())
    for rel in files:
        assert (out / rel).read_bytes() == (tmp_path / "again" / rel).read_bytes(), rel
    with pytest.raises(ValueError, match="smooth=0"):
        build_report([pp_runs], tmp_path / "r3", smooth=0)
    with pytest.raises(ValueError, match="no readable run"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            build_report([tmp_path / "report"], tmp_path / "r2")


def test_analysis_imports_neither_torch_nor_sumo():
    code = ("import sys, analysis, analysis.report, analysis.attention; "
            "bad = [m for m in ('torch', 'libsumo', 'traci') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])


def test_evaluation_over_seeds_is_the_spread_of_the_runs_means():
    import pandas as pd

    from analysis.report import evaluation_over_seeds, short_overrides

    rows = []
    for seed, successes in enumerate([(1, 0), (1, 1), (0, 0)]):
        for ep, s in enumerate(successes):
            rows.append({"agent": "imanet", "setting": "", "train_env": "sumo-intersection",
                         "overrides": '{"net_file": "/x/star5.net.xml"}', "eval_env": "sumo-intersection",
                         "run": f"r{seed}", "success": float(s), "collisions": float(1 - s)})
    table = evaluation_over_seeds(pd.DataFrame(rows))
    (row,) = table.to_dict("records")
    assert row["runs"] == 3 and row["success"] == pytest.approx(0.5)
    assert row["success_std"] == pytest.approx(0.5)  # run means 0.5, 1, 0: sample std 0.5
    assert short_overrides(row["overrides"]) == "net_file=star5"


# ---------------------------------------------------------------------- paired differences


def _final(rows):
    """A final_metrics-like frame from (agent, setting, seed, epochs, success) rows."""
    return pd.DataFrame([{"env_id": "e", "overrides": "{}", "train": '{"epochs": 9}', "basis": "eval",
                          "agent": a, "setting": st,
                          "seed": seed, "epochs": ep, "success": v} for a, st, seed, ep, v in rows])


def test_a_run_with_an_arrival_curriculum_pairs_with_one_without():
    plain = _final([("imanet", "", 0, 300, 0.7), ("imanet", "", 1, 300, 0.6)])
    ramp = _final([("imanet", "curriculum_end=200", 0, 300, 0.8), ("imanet", "curriculum_end=200", 1, 300, 0.5)])
    ramp = ramp.assign(train='{"curriculum_end": 200, "curriculum_p_arrive": 0.02, "curriculum_start": 50, '
                             '"epochs": 9}')
    pairs = paired_differences(pd.concat([plain, ramp], ignore_index=True))
    assert len(pairs) == 1 and pairs.loc[0, "per_seed"] == "-0.100, +0.100"
    # two agents pair only where both trained with the same curriculum (or both without)
    nc = _final([("nc", "", 0, 300, 0.5), ("nc", "", 1, 300, 0.4)])
    pairs = paired_differences(pd.concat([plain, ramp, nc], ignore_index=True))
    assert sorted((r.a_agent, r.a_setting, r.b_agent) for r in pairs.itertuples()) == [
        ("imanet", "", "imanet"), ("imanet", "", "nc")]
    assert pairs.loc[pairs["b_agent"] == "nc", "per_seed"].item() == "+0.200, +0.200"  # the run without
    assert paired_differences(pd.concat([ramp, nc], ignore_index=True)).empty  # only IMANet had one
    other = ramp.assign(train='{"curriculum_end": 200, "epochs": 9, "lr": 0.01}')  # another lr: no pair
    assert paired_differences(pd.concat([plain, other], ignore_index=True)).empty


def test_paired_differences_known_answers(tmp_path):
    final = _final([
        ("commnet", "", 0, 100, 0.8), ("commnet", "", 1, 100, 0.85), ("commnet", "", 2, 100, 0.6),
        ("commnet", "", 3, 100, 0.5),
        ("imanet", "", 0, 100, 0.8), ("imanet", "", 0, 100, 1.0),  # two copies of seed 0: their mean, 0.9
        ("imanet", "", 1, 100, 0.8), ("imanet", "", 2, 100, 0.7),
        ("nc", "", 3, 100, 0.4),  # shares only seed 3 with CommNet: no pair
        ("tarmac", "", 0, 200, 0.9), ("tarmac", "", 1, 200, 0.9),  # another length: paired with nobody
        ("imanet", "attention=uniform", 1, 100, 0.6), ("imanet", "attention=uniform", 2, 100, 0.7),
    ])
    other = _final([("commnet", "", 0, 100, 0.2), ("commnet", "", 1, 100, 0.2)]).assign(train='{"epochs": 8}')
    final = pd.concat([final, other], ignore_index=True)  # other trainer settings: paired with nobody
    pairs = paired_differences(final)
    got = {(r.a_agent, r.a_setting, r.b_agent, r.b_setting): r for r in pairs.itertuples()}
    assert set(got) == {("imanet", "", "commnet", ""), ("imanet", "", "imanet", "attention=uniform"),
                        ("imanet", "attention=uniform", "commnet", "")}
    ic = got[("imanet", "", "commnet", "")]  # IMANet is A although CommNet comes first
    assert ic.seeds == "0,1,2" and ic.n_seeds == 3 and (ic.ahead, ic.behind) == (2, 1)
    assert (ic.a_runs, ic.b_runs) == (4, 3) and ic.metric == "success"
    assert ic.mean == pytest.approx(0.05) and ic.std == pytest.approx(np.std([0.1, -0.05, 0.1], ddof=1))
    assert ic.per_seed == "+0.100, -0.050, +0.100" and ic.epochs == 100
    iu = got[("imanet", "", "imanet", "attention=uniform")]
    assert iu.seeds == "1,2" and iu.mean == pytest.approx(0.1) and (iu.ahead, iu.behind) == (1, 0)
    assert len(paired_differences(final, min_seeds=1)) == 4  # CommNet - NC on seed 3 now counts
    assert paired_differences(final.iloc[:0]).empty
    assert set(PAIR_ORDER) == set(AGENT_INFO)  # a new agent gets its place in the order
    # Equal values are a tie, not a lead, even through rounding (0.1 + 0.2 against 0.3).
    tie = paired_differences(_final([("nc", "", 0, 1, 0.1 + 0.2), ("nc", "", 1, 1, 0.5),
                                     ("commnet", "", 0, 1, 0.3), ("commnet", "", 1, 1, 0.25)]))
    assert tie.loc[0, ["ahead", "behind"]].tolist() == [0, 1] and tie.loc[0, "per_seed"] == "+0.000, -0.250"
    # final.csv read back: empty settings come back as NaN and still pair
    path = tmp_path / "final.csv"
    final.to_csv(path, index=False)
    again = paired_differences(pd.read_csv(path))
    pd.testing.assert_frame_equal(again, pairs)
    with pytest.raises(ValueError, match="column.s. loss"):
        paired_differences(final, "loss")
    with pytest.raises(ValueError, match="min_seeds=0"):
        paired_differences(final, min_seeds=0)


def test_the_reward_counts_with_the_agent_when_pairing(tmp_path):
    # CommNet's default reward is the team mean, the others' individual: both CommNets pair with IMANet.
    for name, agent, reward, finals in (("team", "commnet", "team", (0.2, 0.4)),
                                        ("ind", "commnet", "individual", (0.6, 0.9)),
                                        ("ima", "imanet", "individual", (0.5, 0.8)),
                                        ("nc", "nc", "individual", (0.1, 0.1))):
        for seed, value in enumerate(finals):
            train = {"reward_mode": reward, "entropy_coef": 0.1 if name != "nc" else 0.03}
            make_run(tmp_path, f"{name}{seed}", "predator-prey-small", agent, seed, [(value, 9, 1.0)], train=train)
    final = final_metrics(load_runs(tmp_path), k=1)
    pairs = {(r.a_agent, r.a_setting, r.b_agent, r.b_setting): r.mean for r in paired_differences(final).itertuples()}
    assert pairs == {("imanet", "", "commnet", "reward_mode=individual"): pytest.approx(-0.1),
                     ("imanet", "", "commnet", "reward_mode=team"): pytest.approx(0.35),
                     ("commnet", "reward_mode=individual", "commnet", "reward_mode=team"): pytest.approx(0.45)}
    # NC trained with another entropy weight pairs with nobody


def test_report_shows_paired_differences_and_the_curves_numbers(tmp_path):
    root = tmp_path / "runs"
    for agent, finals in (("commnet", (0.5, 0.9)), ("imanet", (0.6, 0.7))):
        for seed, value in enumerate(finals):
            run = make_run(root, f"{agent}{seed}", "predator-prey-small", agent, seed, [(0.1, 20, 0.0), (value, 9, 1.0)])
            write_eval(run, "predator-prey-small", [(value > 0.55, 9, 1.0, 0)] * 4)
    out = tmp_path / "report"
    text = build_report([root], out).read_text()
    assert "## Paired differences by seed" in text
    pairs = pd.read_csv(out / "paired.csv")
    assert len(pairs) == 1 and pairs.loc[0, "a_agent"] == "imanet" and pairs.loc[0, "b_agent"] == "commnet"
    assert pairs.loc[0, "metric"] == "success_pct"
    # success per seed: IMANet 100, 100; CommNet 0, 100 (percent) -> +100, 0
    assert pairs.loc[0, "per_seed"] == "+100.0, +0.0" and pairs.loc[0, "ahead"] == 1
    assert "| IMANet - CommNet |" in text and "| +50.0 ± 70.7 |" in text and "| 1, 0 of 2 |" in text
    curves = pd.read_csv(out / "figures" / "curves_predator-prey-small.csv")
    last = curves[(curves["metric"] == "success") & (curves["epoch"] == 2)].set_index("agent")
    assert last.loc["imanet", "mean"] == pytest.approx(0.65) and last.loc["commnet", "std"] == pytest.approx(np.std([0.5, 0.9], ddof=1))
    assert "(figures/curves_predator-prey-small.csv)" in text
    build_report([root], tmp_path / "again")  # the same files, byte for byte
    for name in ("paired.csv", "figures/curves_predator-prey-small.csv", "index.md"):
        assert (out / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name


def test_report_sets_the_last_checkpoint_beside_the_best(tmp_path):
    """eval-last/ holds each run's last checkpoint's evaluation: the report compares it with the
    best's run by run, pairs the agents on it too, and no table mixes the two."""
    root = tmp_path / "runs"
    # success of (best, last) per seed, 4 episodes each: CommNet collapses on seed 0
    cells = {"commnet": ((1.0, 0.0), (1.0, 1.0)), "imanet": ((1.0, 1.0), (0.0, 0.5))}
    for agent, seeds in cells.items():
        for seed, (best, last) in enumerate(seeds):
            run = make_run(root, f"{agent}{seed}", "predator-prey-small", agent, seed, [(0.1, 20, 0.0), (0.5, 9, 1.0)])
            write_eval(run, "predator-prey-small", [(1, 9, 1.0, 0) if i < 4 * best else (0, 20, 0.0, 0) for i in range(4)])
            write_eval(run, "predator-prey-small", [(1, 9, 1.0, 0) if i < 4 * last else (0, 20, 0.0, 0) for i in range(4)],
                       eval_dir="eval-last")
    assert len(load_episodes(root)) == 16 and load_episodes(root)["success"].mean() == pytest.approx(0.75)
    assert load_episodes(root, checkpoint="last")["success"].mean() == pytest.approx(0.625)
    with pytest.raises(ValueError, match="checkpoint='latest': must be one of best, last"):
        load_episodes(root, checkpoint="latest")
    out = tmp_path / "report"
    text = build_report([root], out).read_text()
    table = pd.read_csv(out / "checkpoints.csv").set_index("agent")
    assert table.loc["commnet", ["best", "last", "last_minus_best", "last_below", "runs"]].tolist() == \
        pytest.approx([100.0, 50.0, -50.0, 1, 2])
    assert table.loc["commnet", "last_std"] == pytest.approx(np.std([0, 100], ddof=1))
    assert table.loc["imanet", ["best", "last", "last_minus_best", "last_below"]].tolist() == pytest.approx([50, 75, 25, 0])
    assert "## Best and last checkpoint" in text and "| -50.0 ± 70.7 | 1 of 2 |" in text
    pairs = pd.read_csv(out / "paired.csv").set_index("basis")
    assert pairs.loc["eval", "per_seed"] == "+0.0, -100.0"  # IMANet - CommNet, best checkpoints
    assert pairs.loc["eval-last", "per_seed"] == "+100.0, -50.0"  # the same seeds, last checkpoints
    final = pd.read_csv(out / "final.csv")  # the per-run table and the paper tables stay the best's
    assert set(final["basis"]) == {"eval"} and final["success"].mean() == pytest.approx(0.75)
    for run in root.iterdir():  # evaluations of the best only: no section, and the old file goes
        shutil.rmtree(run / "eval-last")
    text = build_report([root], out).read_text()
    assert not (out / "checkpoints.csv").exists() and "Best and last" not in text
    assert set(pd.read_csv(out / "paired.csv")["basis"]) == {"eval"}
