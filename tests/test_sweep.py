"""Sweeps: file validation, run naming, and tiny real sweeps on the local pool and on Ray.

The tiny sweeps run the real trainer and evaluator in their own processes (2 agents
x 2 seeds x a few epochs of 2 updates on ``predator-prey-small``), so they check the
whole chain: processes, run folders, resume after a real signal, failures (planted
by the jobs of ``tests/sweep_jobs.py``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import torch

from imanet_sumo import runs
from imanet_sumo import sweep as sw
from imanet_sumo import sweep_file as sf
from tests import sweep_jobs

EPOCHS = 4
TINY = textwrap.dedent(
    f"""
    name = "tiny"
    out = "OUT"
    agents = ["nc", "imanet"]
    envs = ["predator-prey-small"]
    seeds = [0, 1]

    [train]
    epochs = {EPOCHS}
    updates_per_epoch = 2
    batch_size = 40
    hidden_size = 16
    threads = 1

    [evaluate]
    episodes = 6
    """
)
NAMES = [f"predator-prey-small/{a}/seed-{s}" for a in ("nc", "imanet") for s in (0, 1)]
REPO = Path(__file__).resolve().parent.parent


#: The tiny sweep with one agent and three seeds: one cell, for the failure tests.
NC_THREE_SEEDS = TINY.replace('agents = ["nc", "imanet"]', 'agents = ["nc"]').replace("seeds = [0, 1]", "seeds = [0, 1, 2]")


def write_sweep(tmp_path: Path, text: str = TINY, name: str = "tiny.toml") -> Path:
    path = tmp_path / name
    path.write_text(text.replace('"OUT"', json.dumps(str(tmp_path / "out"))))
    return path


def results(out: Path, name: str) -> dict[str, list[dict]]:
    """progress.csv without wall_time, and episodes.csv, of one run."""
    run = out / name
    with open(run / "progress.csv", newline="") as fh:
        progress = [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]
    with open(run / "eval" / "predator-prey-small" / "episodes.csv", newline="") as fh:
        episodes = list(csv.DictReader(fh))
    return {"progress": progress, "episodes": episodes}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny sweep, uninterrupted, on the local pool with 2 workers."""
    tmp = tmp_path_factory.mktemp("reference")
    spec = sf.load_sweep(write_sweep(tmp))
    result = sw.run_sweep(spec, workers=2, progress=False)
    return spec, result


# ------------------------------------------------------------------ real sweeps


def test_local_sweep_finishes_every_run_and_aggregates(reference):
    spec, result = reference
    assert [o.name for o in result.outcomes] == NAMES
    assert result.counts == {"done": 4}, [o.error for o in result.outcomes]
    assert "4 done" in result.summary()
    for name in NAMES:
        got = results(spec.out, name)
        assert [int(r["epoch"]) for r in got["progress"]] == list(range(1, EPOCHS + 1))
        assert len(got["episodes"]) == 6
        assert json.loads((spec.out / name / "config.json").read_text())["train"]["threads"] == 1

    final = sw.final_frame(result.run_dirs)
    assert len(final) == 4
    assert sorted(zip(final["agent"], final["seed"])) == [("imanet", 0), ("imanet", 1), ("nc", 0), ("nc", 1)]
    assert set(final["epochs"]) == {EPOCHS} and set(final["basis"]) == {"eval"}

    with open(spec.out / "runs.csv", newline="") as fh:
        index = list(csv.DictReader(fh))
    assert [r["run"] for r in index] == NAMES and {r["status"] for r in index} == {"done"}
    assert {r["train_success"] for r in index} != {""}  # the last training epoch's, named as such
    tables = sw.aggregate(spec, result.run_dirs)
    assert "Table 3" in tables and "Table 4" in tables and "Table 1" not in tables
    assert (spec.out / "report" / "index.md").is_file()
    assert (spec.out / "report" / "tables" / "table3.md").is_file()

    again = sw.run_sweep(spec, workers=2, progress=False)
    assert again.counts == {"skipped": 4}


def test_stacked_seeds_give_the_solo_runs_and_a_failing_seed_fails_alone(reference, tmp_path):
    ref_spec, _ = reference  # stacked: each cell's two seeds trained in one process
    for cell in ("predator-prey-small/nc", "predator-prey-small/imanet"):
        log = (ref_spec.out / "logs" / cell / "seeds-0-1.train.stdout").read_text()
        assert "train_runs(" in log.splitlines()[0] and "seeds=[0, 1]" in log.splitlines()[0]
    solo = sf.load_sweep(write_sweep(tmp_path, TINY.replace("seeds = [0, 1]", "seeds = [0, 1]\nstack_seeds = false")))
    assert sw.run_sweep(solo, workers=2, progress=False).counts == {"done": 4}
    assert not (solo.out / "logs" / "predator-prey-small" / "nc" / "seeds-0-1.train.stdout").exists()
    for name in NAMES:
        assert results(solo.out, name) == results(ref_spec.out, name), name
        ours, theirs = (runs.load_checkpoint(out / name, "last")["model"] for out in (solo.out, ref_spec.out))
        assert all(torch.equal(ours[k], theirs[k]) for k in ours)

    # A stopped group with one seed's checkpoint damaged: that seed fails, the other finishes.
    text = TINY.replace('agents = ["nc", "imanet"]', 'agents = ["nc"]').split("[evaluate]")[0]
    short = sf.load_sweep(write_sweep(tmp_path, text.replace(f"epochs = {EPOCHS}", "epochs = 1"), "short.toml"),
                          out=tmp_path / "group")
    assert sw.run_sweep(short, workers=1, progress=False).counts == {"done": 2}
    runs.checkpoint_path(tmp_path / "group" / "predator-prey-small/nc/seed-0", "last").write_bytes(b"damaged")
    longer = sf.load_sweep(write_sweep(tmp_path, text, "longer.toml"), out=tmp_path / "group")
    result = sw.run_sweep(longer, workers=1, progress=False)
    assert result.counts == {"done": 1, "failed": 1}, result.summary()
    record = json.loads((tmp_path / "group" / "predator-prey-small/nc/seed-0" / "failed.json").read_text())
    assert record["call"].startswith("resume_seeds(") and "cannot be loaded" in record["stderr_tail"]
    assert sw.progress_epochs(tmp_path / "group" / "predator-prey-small/nc/seed-1") == EPOCHS


def test_a_crashed_group_is_retried_one_run_at_a_time(tmp_path, monkeypatch):
    text = NC_THREE_SEEDS
    spec = sf.load_sweep(write_sweep(tmp_path, text.split("[evaluate]")[0]))
    monkeypatch.setenv("SWEEP_TEST_FAIL", "1")
    result = sw.run_sweep(spec, workers=1, job=sweep_jobs.crash_training_of_seed, progress=False)
    assert result.counts == {"done": 2, "failed": 1}, result.summary()
    record = json.loads((spec.out / "predator-prey-small/nc/seed-1" / "failed.json").read_text())
    assert record["call"].startswith("train_runs('predator-prey-small', 'nc', seeds=[1], run_dirs=[") and "planted crash" in record["stderr_tail"]
    for seed in (0, 2):
        assert sw.progress_epochs(spec.out / f"predator-prey-small/nc/seed-{seed}") == EPOCHS
    log = (spec.out / "logs" / "predator-prey-small" / "nc" / "seeds-0-1-2.train.stdout").read_text()
    assert "seeds=[0, 1, 2]" in log


def test_a_crashed_group_hands_its_runs_back_to_the_pool_to_retry_side_by_side(tmp_path, monkeypatch):
    spec = sf.load_sweep(write_sweep(tmp_path, NC_THREE_SEEDS.split("[evaluate]")[0]))
    monkeypatch.setenv("SWEEP_TEST_FAIL", "1")
    plans = sw.plan_runs(spec, threads=1, job=sweep_jobs.crash_training_of_seed)
    control = sw.GroupControl()
    outcomes = sw.execute_group(plans, None, control)
    assert [(o.status, o.action) for o in outcomes] == [("split", "new")] * 3  # none retried here
    assert [[p.run.seed for p in part] for part in control.parts] == [[0], [1], [2]]
    assert not list(spec.out.rglob("failed.json"))
    # through the pool, with a slot free: each run a group of its own after the crash
    groups = []
    execute_group = sw.execute_group

    def recording(group, stop=None, control=None):
        groups.append(tuple(p.run.seed for p in group))
        return execute_group(group, stop, control)

    monkeypatch.setattr(sw, "execute_group", recording)
    other = sf.load_sweep(write_sweep(tmp_path, NC_THREE_SEEDS.split("[evaluate]")[0], "pool.toml"), out=tmp_path / "pool")
    result = sw.run_sweep(other, workers=2, job=sweep_jobs.crash_training_of_seed, progress=False)
    assert result.counts == {"done": 2, "failed": 1}, result.summary()
    assert sorted(groups) == [(0,), (0, 1), (1,), (2,)], groups
    record = json.loads((tmp_path / "pool" / "predator-prey-small/nc/seed-1" / "failed.json").read_text())
    assert record["call"].startswith("train_runs('predator-prey-small', 'nc', seeds=[1], run_dirs=[")
    assert [o.action for o in result.outcomes] == ["new"] * 3


def test_a_crashed_group_with_groups_queued_behind_it_retries_in_its_own_slot(tmp_path, monkeypatch):
    # handed back, the retries would go to the back of the queue and wait for every group not started
    spec = sf.load_sweep(write_sweep(tmp_path, NC_THREE_SEEDS.split("[evaluate]")[0]))
    monkeypatch.setenv("SWEEP_TEST_FAIL", "1")
    plans = sw.plan_runs(spec, threads=1, job=sweep_jobs.crash_training_of_seed)
    control = sw.GroupControl(nothing_queued=lambda: False)
    outcomes = sw.execute_group(plans, None, control)
    assert [o.status for o in outcomes] == ["done", "failed", "done"]
    assert control.parts == []
    record = json.loads((spec.out / "predator-prey-small/nc/seed-1" / "failed.json").read_text())
    assert record["call"].startswith("train_runs('predator-prey-small', 'nc', seeds=[1], run_dirs=[")


def test_a_foreign_file_fails_only_its_own_seed(tmp_path):
    text = TINY.replace('agents = ["nc", "imanet"]', 'agents = ["nc"]').split("[evaluate]")[0]
    spec = sf.load_sweep(write_sweep(tmp_path, text))
    (spec.out / "predator-prey-small/nc/seed-1").mkdir(parents=True)
    (spec.out / "predator-prey-small/nc/seed-1/notes.txt").write_text("mine")
    result = sw.run_sweep(spec, workers=1, progress=False)
    assert result.counts == {"done": 1, "failed": 1}, result.summary()
    assert (spec.out / "predator-prey-small/nc/seed-1/notes.txt").read_text() == "mine"
    assert "not empty" in json.loads((spec.out / "predator-prey-small/nc/seed-1/failed.json").read_text())["error"]
    assert sw.progress_epochs(spec.out / "predator-prey-small/nc/seed-0") == EPOCHS


def test_groups_are_cells_split_to_fill_the_workers(tmp_path):
    text = TINY.replace("seeds = [0, 1]", "seeds = [0, 1, 2, 3, 4]")
    spec = sf.load_sweep(write_sweep(tmp_path, text))
    plans = sw.plan_runs(spec, threads=1)

    def shape(groups):
        return [[(p.run.agent, p.run.seed) for p in g] for g in groups]

    assert shape(sw.group_plans(plans, True, 2)) == [[("nc", s) for s in range(5)], [("imanet", s) for s in range(5)]]
    assert shape(sw.group_plans(plans, True, 4)) == [
        [("nc", 0), ("nc", 1), ("nc", 2)], [("nc", 3), ("nc", 4)], [("imanet", 0), ("imanet", 1), ("imanet", 2)],
        [("imanet", 3), ("imanet", 4)]]
    assert len(sw.group_plans(plans, True, 64)) == 10 and len(sw.group_plans(plans, False, 1)) == 10
    with pytest.raises(ValueError, match="seeds"):
        sf.load_sweep(write_sweep(tmp_path, TINY.replace("batch_size = 40", 'batch_size = 40\nseeds = "5-6"'), "b.toml"))


def test_a_rerun_splits_only_the_unfinished_seeds_of_a_cell(tmp_path, monkeypatch, capsys):
    from imanet_sumo.cli import main

    done = sf.load_sweep(write_sweep(tmp_path, TINY.replace('["nc", "imanet"]', '["nc"]').replace("[0, 1]", "[3, 4]")))
    assert sw.run_sweep(done, workers=1, progress=False).counts == {"done": 2}
    spec = sf.load_sweep(write_sweep(tmp_path, TINY.replace('["nc", "imanet"]', '["nc"]').replace(
        "[0, 1]", "[0, 1, 2, 3, 4]"), "all.toml"))
    plans = sw.plan_runs(spec, threads=1)
    seeds = [[p.run.seed for p in g] for g in sw.work_groups(plans, True, 2)]
    assert seeds == [[3, 4], [0, 1], [2]]  # not [0, 1, 2] on one worker beside the finished [3, 4]
    assert [[p.run.seed for p in g] for g in sw.group_plans(plans, True, 2)] == [[0, 1, 2], [3, 4]]
    given = []  # what run_sweep hands its backend (nothing is run here)
    monkeypatch.setattr(sw, "run_local", lambda groups, *args, **kwargs: given.extend(groups))
    sw.run_sweep(spec, workers=2, progress=False)
    assert [[p.run.seed for p in g] for g in given] == [[3, 4], [0, 1], [2]]
    monkeypatch.undo()
    capsys.readouterr()
    assert main(["sweep", str(spec.source), "--dry-run", "--workers", "2"]) == 0  # and the dry run shows it
    assert capsys.readouterr().out.endswith(
        "  processes, 2 at a time (a stacked one splits when a worker goes idle):\n    predator-prey-small/nc: seeds 0, 1\n    predator-prey-small/nc: seed 2\n")
    (spec.out / "predator-prey-small/nc/seed-4/failed.json").write_text("{}")
    assert [[p.run.seed for p in g] for g in sw.work_groups(plans, True, 2)] == [[3, 4], [0, 1], [2]]
    retry = sw.plan_runs(spec, threads=1, retry_failed=True)
    assert [[p.run.seed for p in g] for g in sw.work_groups(retry, True, 2)] == [[3], [0, 1], [2, 4]]


def test_an_idle_worker_takes_seeds_from_a_stacked_group(tmp_path, monkeypatch):
    spec = sf.load_sweep(write_sweep(tmp_path, TINY.replace("seeds = [0, 1]", "seeds = [0, 1, 2]")))
    nc, imanet = ([p for p in sw.plan_runs(spec, threads=1) if p.run.agent == agent] for agent in ("nc", "imanet"))
    calls = []

    def execute(group, stop, control):  # nc's stacked groups train until asked for their seeds
        calls.append(tuple(p.run.seed for p in group) if group[0].run.agent == "nc" else "imanet")
        if len(group) > 1 and group[0].run.agent == "nc":
            split = control.start_training(group)
            asked = split.wait(30)
            control.end_training()
            if asked:
                return [sw.RunOutcome(p.run.name, "split") for p in group]
        return [sw.RunOutcome(p.run.name, "done") for p in group]

    monkeypatch.setattr(sw, "execute_group", execute)
    outcomes = []
    sw.run_local([nc, imanet[:1]], 2, outcomes.append, threading.Event())
    # 3 seeds and 1: once the 1 is done the 3 go on as 2 + 1, and once that 1 is done the 2 as 1 + 1
    assert sorted(calls, key=str) == sorted([(0, 1, 2), "imanet", (0, 1), (2,), (0,), (1,)], key=str)
    assert calls[:2] in ([(0, 1, 2), "imanet"], ["imanet", (0, 1, 2)])
    assert sorted((o.name, o.status) for o in outcomes) == sorted(
        [(p.run.name, "done") for p in nc] + [(imanet[0].run.name, "done")])


def test_a_split_takes_only_the_runs_in_training_and_what_fits_the_cores(tmp_path):
    spec = sf.load_sweep(write_sweep(tmp_path, NC_THREE_SEEDS))
    plans = sw.plan_runs(spec, threads=1)
    control = sw.GroupControl()
    assert not sw.ask_for_a_split([(plans, control)], 2, 1, 2)  # nothing trains stacked yet
    control.start_training(plans[1:])  # seed 0 waits for its evaluation
    assert not sw.ask_for_a_split([(plans, control)], 1, 1, 2)  # no slot idle
    assert not sw.ask_for_a_split([(plans, control)], 2, 0, 2)  # 1 + 1 cores do not fit in the 1 it frees
    assert sw.ask_for_a_split([(plans, control)], 4, 3, 4)
    assert control.split.is_set() and [[p.run.seed for p in part] for part in control.parts] == [[1], [2]]
    assert not sw.ask_for_a_split([(plans, control)], 4, 3, 4)  # one request at a time
    control.end_training()  # the process ended on its own: the request is void
    assert not control.split.is_set() and control.training == ()
    control.start_training(plans[1:])
    plans[1].run_dir.mkdir(parents=True)  # rows of which only the count is read
    (plans[1].run_dir / "progress.csv").write_text("epoch\n" + "".join(f"{e}\n" for e in range(1, EPOCHS)))
    assert not sw.ask_for_a_split([(plans, control)], 4, 3, 4)  # its last epoch: not worth a restart


def test_a_sweep_splits_a_stacked_group_when_a_worker_goes_idle(reference, tmp_path):
    ref_spec, _ = reference
    spec = sf.load_sweep(write_sweep(tmp_path, NC_THREE_SEEDS))
    result = sw.run_sweep(spec, workers=2, job=sweep_jobs.slow_stacked_training, progress=False)
    assert result.counts == {"done": 3}, result.summary()
    logs = spec.out / "logs" / "predator-prey-small" / "nc"
    stacked = (logs / "seeds-0-1.train.stdout").read_text()
    assert stacked.count("=== ") == 1 and "train_runs(" in stacked  # 0 and 1 started stacked, once
    assert "Traceback" not in (logs / "seeds-0-1.train.stderr").read_text()  # stopped, not crashed
    for seed in (0, 1):  # and went on alone once seed 2 was done
        alone = (logs / f"seed-{seed}.train.stdout").read_text()
        assert alone.count("=== ") == 1 and "resume_seeds(" in alone
        name = f"predator-prey-small/nc/seed-{seed}"
        assert results(spec.out, name) == results(ref_spec.out, name), name
    assert not list(spec.out.rglob("failed.json"))
    # each run's outcome covers both of its parts: what it first needed, and the time of both
    by_seed = {int(o.name.rsplit("-", 1)[1]): o for o in result.outcomes}
    assert {o.action for o in by_seed.values()} == {"new"}
    assert min(by_seed[0].seconds, by_seed[1].seconds) > by_seed[2].seconds  # stacked beside all of seed 2


def test_stack_seeds_must_be_a_bool(tmp_path):
    with pytest.raises(ValueError, match="stack_seeds = 'yes'"):
        sf.load_sweep(write_sweep(tmp_path, TINY.replace("seeds = [0, 1]", 'seeds = [0, 1]\nstack_seeds = "yes"')))


def _status(pid: int) -> dict[str, str]:
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return {}
    return dict(line.split(":\t", 1) for line in lines if ":\t" in line)


def descendants(pid: int) -> set[int]:
    """Pids of the live processes below ``pid`` (children, their children, ...)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            status = _status(int(entry.name))
            if "PPid" in status:
                parents[int(entry.name)] = int(status["PPid"])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def still_alive(pids: set[int]) -> list[int]:
    """Those of ``pids`` that still run (not zombies)."""
    return sorted(p for p in pids if _status(p) and "zombie" not in _status(p).get("State", "zombie"))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to look for orphans")
def test_killed_sweep_resumes_to_the_uninterrupted_results(reference, tmp_path):
    ref_spec, _ = reference
    path = write_sweep(tmp_path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "imanet_sumo.cli", "sweep", str(path), "--workers", "2"]
    # its own session, so that a Ctrl-C (SIGINT to the whole process group) reaches the sweep and nothing else
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if any(sw.progress_epochs(out / n) >= 1 for n in NAMES):
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    children = descendants(proc.pid)
    assert children, "the runs have processes of their own"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    time.sleep(0.5)
    assert still_alive(children) == [], "a run's process outlived the sweep"
    assert min(sw.progress_epochs(out / n) for n in NAMES) < EPOCHS  # stopped half-way
    assert not list(out.rglob("failed.json")), "a run stopped by Ctrl-C was taken for a failure"

    rerun = sw.run_sweep(sf.load_sweep(path), workers=2, progress=False)
    assert rerun.counts.get("done", 0) + rerun.counts.get("skipped", 0) == 4, rerun.summary()
    assert rerun.counts.get("done", 0) >= 1
    for name in NAMES:
        assert results(out, name) == results(ref_spec.out, name), name


def test_failed_run_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    text = NC_THREE_SEEDS
    # One process per run: a crash of a stacked group's process would take all its seeds.
    text = text.replace(f"epochs = {EPOCHS}", "epochs = 2").split("[evaluate]")[0].replace(
        "seeds = [0, 1, 2]", "seeds = [0, 1, 2]\nstack_seeds = false")
    spec = sf.load_sweep(write_sweep(tmp_path, text))
    job = sweep_jobs.crash_training_of_seed
    monkeypatch.setenv("SWEEP_TEST_FAIL", "1")

    result = sw.run_sweep(spec, workers=1, job=job, progress=False)
    assert result.counts == {"done": 2, "failed": 1}
    failed_dir = spec.out / "predator-prey-small/nc/seed-1"
    record = json.loads((failed_dir / "failed.json").read_text())
    assert record["exit_code"] == 1
    assert record["call"].startswith("train_runs('predator-prey-small', 'nc', seeds=[1], run_dirs=[")
    assert "planted crash" in record["stderr_tail"]
    assert record["time"].endswith("Z")
    assert sw.progress_epochs(spec.out / "predator-prey-small/nc/seed-2") == 2  # ran after the failure

    skipped = sw.run_sweep(spec, workers=1, job=job, progress=False)
    assert skipped.counts == {"skipped": 2, "skipped-failed": 1}
    assert "not retried" in skipped.summary()
    assert json.loads((failed_dir / "failed.json").read_text()) == record

    monkeypatch.delenv("SWEEP_TEST_FAIL")
    retried = sw.run_sweep(spec, workers=1, job=job, retry_failed=True, progress=False)
    assert retried.counts == {"skipped": 2, "done": 1}
    assert not (failed_dir / "failed.json").exists()
    assert sw.progress_epochs(failed_dir) == 2

    # A process that dies of a signal (as a crashed simulator does) is named so.
    monkeypatch.setenv("SWEEP_TEST_FAIL", "0")
    died = sf.load_sweep(write_sweep(tmp_path, text, "died.toml"), out=tmp_path / "died")
    assert sw.run_sweep(died, workers=1, job=sweep_jobs.die_training_of_seed, progress=False).counts == {
        "done": 2, "failed": 1}
    record = json.loads((tmp_path / "died" / "predator-prey-small/nc/seed-0" / "failed.json").read_text())
    assert record["exit_code"] == -9 and record["error"] == "train process died of signal 9 (SIGKILL)"


def test_ray_backend_gives_the_local_results(reference, tmp_path):
    ref_spec, _ = reference
    spec = sf.load_sweep(write_sweep(tmp_path))
    result = sw.run_sweep(spec, backend="ray", workers=2, progress=False)
    assert result.counts == {"done": 4}, [o.error for o in result.outcomes]
    for name in NAMES:
        assert results(spec.out, name) == results(ref_spec.out, name), name


# ------------------------------------------------------- files, names, states


def test_expansion_names_and_quick(tmp_path):
    text = TINY + textwrap.dedent(
        """
        [overrides]
        vision = [1, 2]
        max_steps = 10

        [quick]
        seeds = [3]
        train = { epochs = 1 }
        evaluate = { episodes = 2 }
        """
    )
    spec = sf.load_sweep(write_sweep(tmp_path, text))
    runs = spec.runs()
    assert len(runs) == 2 * 2 * 2
    names = [r.name for r in runs]
    assert len(set(names)) == len(names)
    assert "predator-prey-small+max_steps=10+vision=2/imanet/seed-1" in names
    assert all(r.overrides["max_steps"] == 10 for r in runs)

    quick = sf.load_sweep(write_sweep(tmp_path, text), quick=True)
    assert quick.seeds == (3,) and quick.epochs == 1 and quick.evaluate == {"episodes": 2}
    assert quick.train["batch_size"] == 40  # the rest of [train] is kept
    assert quick.out == Path(str(spec.out) + "-quick")
    assert sf.load_sweep(write_sweep(tmp_path, text), out=tmp_path / "x").out == tmp_path / "x"


def test_order_seeds_starts_every_agent_of_a_seed_before_the_next_seed(tmp_path):
    envs_first = sf.load_sweep(write_sweep(tmp_path, TINY)).runs()
    seeds_first = sf.load_sweep(write_sweep(tmp_path, TINY.replace("seeds = [0, 1]", 'seeds = [0, 1]\norder = "seeds"'))).runs()
    assert [r.name for r in envs_first] == NAMES  # nc 0, nc 1, imanet 0, imanet 1
    assert [(r.agent, r.seed) for r in seeds_first] == [("nc", 0), ("imanet", 0), ("nc", 1), ("imanet", 1)]
    assert sorted(seeds_first, key=lambda r: r.name) == sorted(envs_first, key=lambda r: r.name)  # same runs


def test_override_tag_is_safe_and_unique():
    assert runs.override_tag({}) == ""
    assert sf.run_name("grid-junction-easy", "nc", 0, {"p_arrive": 0.3}) == "grid-junction-easy+p_arrive=0.3/nc/seed-0"
    a, b = runs.override_tag({"name": "a/b"}), runs.override_tag({"name": "a b"})
    assert "/" not in a and " " not in b and a != b


def test_train_options_split_into_config_model_and_logger():
    config, model, logger = sf.train_options({"batch_size": 64, "normalize_advantages": False,
                                              "scale_scores": True, "reward_mode": "team", "logger": "tensorboard"},
                                             "imanet")
    assert config.batch_size == 64 and config.normalize_advantages is False and config.reward_mode == "team"
    assert model == {"scale_scores": True} and logger == "tensorboard"


def test_a_run_declares_the_cores_it_uses(tmp_path):
    """A SUMO run with worker processes declares them (one core each, besides its threads)."""
    text = TINY.replace('agents = ["nc", "imanet"]', 'agents = ["nc"]').replace(
        '"predator-prey-small"]', '"predator-prey-small", "sumo-junction-easy"]')
    plans = sw.plan_runs(sf.load_sweep(write_sweep(tmp_path, text)), threads=2)
    assert [(p.train_workers, p.eval_workers) for p in plans] == [(0, 0)] * 4  # grid, and SUMO's copies
    assert sw.group_cpus(plans[2:]) == 2
    workers = text.replace('"predator-prey-small", ', "") + '\n[overrides]\nbatching = "workers"\n'
    plans = sw.plan_runs(sf.load_sweep(write_sweep(tmp_path, workers, "w.toml")), threads=2)
    # batch_size 40 over T_max 20 of the easy junction: B = 2 envs per seed; evaluation: 6 episodes at once
    assert [(p.train_workers, p.eval_workers) for p in plans] == [(2, 6), (2, 6)]
    assert sw.group_cpus(plans) == 2 + 6 and sw.group_cpus(plans[:1]) == 2 + 6
    no_eval = sw.plan_runs(sf.load_sweep(write_sweep(tmp_path, workers.replace("[evaluate]\nepisodes = 6", ""),
                                                     "t.toml")), threads=2)
    assert sw.group_cpus(no_eval) == 2 + 2 * 2  # the two seeds' envs in one training process


@pytest.mark.sumo
def test_groups_that_declare_more_cores_share_the_pool(tmp_path):
    """Two one-seed groups of 3 cores each (1 thread, 2 SUMO workers) on 6 workers run side by
    side: each waits for the other to start, so run one after the other, they fail."""
    text = TINY.replace('agents = ["nc", "imanet"]', 'agents = ["nc"]').split("[evaluate]")[0].replace(
        f"epochs = {EPOCHS}", "epochs = 1").replace('"predator-prey-small"]', '"sumo-junction-easy"]')
    spec = sf.load_sweep(write_sweep(tmp_path, text + '\n[overrides]\nbatching = "workers"\n'))
    result = sw.run_sweep(spec, workers=6, job=sweep_jobs.meet_the_other_seed, progress=False)
    assert result.counts == {"done": 2}, [o.error for o in result.outcomes]


def test_a_lone_run_trains_into_a_folder_of_any_name(tmp_path):
    spec = sf.load_sweep(write_sweep(tmp_path, TINY.split("[evaluate]")[0].replace(f"epochs = {EPOCHS}", "epochs = 1")))
    plan = dataclasses.replace(sw.plan_runs(spec, threads=1)[0], run_dir=tmp_path / "my run")
    assert sw.execute_run(plan).status == "done"
    assert sw.progress_epochs(tmp_path / "my run") == 1


def test_a_job_must_be_importable_by_name(tmp_path):
    spec = sf.load_sweep(write_sweep(tmp_path))
    with pytest.raises(ValueError, match="module-level function"):
        sw.plan_runs(spec, threads=1, job=lambda call: 0)


BAD = [  # (text replaced in TINY, replacement, what the error must say)
    ("name = ", "colour = 1\nname = ", "unknown key 'colour' in the sweep file; allowed: name, out, agents"),
    ('"imanet"]', '"bigbrain"]', "agents: unknown agent 'bigbrain'; allowed: nc, commnet, imanet"),
    ('"predator-prey-small"]', '"predator-prey-tiny"]', "envs: unknown env 'predator-prey-tiny'; allowed: predator-prey-small"),
    ("seeds = [0, 1]", "seeds = [0, -1]", "seeds = [0, -1]: must be a non-empty list of integers >= 0"),
    ("seeds = [0, 1]", "seeds = [1, 1]", "seeds = [1, 1]: has duplicates"),
    (f"epochs = {EPOCHS}\n", "", "train.epochs = None: required, an integer >= 1"),
    ("hidden_size = 16", "hiden_size = 16", "[train] unknown option 'hiden_size'; training takes: epochs, "),
    ("threads = 1", "threads = 1\nseed = 3", "[train] seed: set by the sweep for each run"),
    ("batch_size = 40", "batch_size = 40\nscale_scores = 1", "[train] scale_scores = 1: must be true or false"),
    ("batch_size = 40", "batch_size = 40\nattention = 'qk'", "[train] attention: agent 'nc' has no such option"),
    ("batch_size = 40", "batch_size = 40\nlogger = 'wandb'", "[train] logger = 'wandb': must be one of csv, "),
    ("episodes = 6", "episodes = 6\ncheckpoint = 'first'", "[evaluate] checkpoint='first': must be one of best, "),
    ("episodes = 6", "episodes = 6\nno_attention = true", "[evaluate] no_attention: write save_attention = false"),
    ("episodes = 6", "episodes = 6\ngreedy = true", "[evaluate] greedy = true: a sweep's evaluation is the standard"),
    ("batch_size = 40", "batch_size = 40\nno_normalize_advantages = true",
     "[train] no_normalize_advantages: write normalize_advantages = false"),
    ("batch_size = 40", "batch_size = 40\nscale_scores = true", "[train] scale_scores: agent 'nc' has no such"),
    ("batch_size = 40", "batch_size = 40\ncurriculum_p_arrive = 0.02\ncurriculum_end = 3",
     "[train] curriculum_p_arrive=0.02: predator-prey-small has no arrival probability (p_arrive) to ramp"),
    ("episodes = 6", "episodes = 6\n[train.tarmac]\ncomm_rounds = 2",
     "[train.tarmac]: 'tarmac' is not an agent of this sweep (agents: nc, imanet)"),
    ("episodes = 6", "episodes = 6\n[train.imanet]\nlr = 0.1", "[train.imanet] lr: not a model option of imanet"),
    ("episodes = 6", "episodes = 6\n[train.imanet]\nattention = 'cosine'", "[train.imanet] attention='cosine'"),
    ("episodes = 6", "episodes = 6\n[train.nc]\nhidden_size = 'big'", "[train.nc] hidden_size = 'big': must be an integer"),
    ("episodes = 6", "episods = 6", "[evaluate] unknown option 'episods'"),
    ("episodes = 6", "episodes = 6\ncheckpoints = ['best', 'worst']",
     "evaluate.checkpoints: unknown evaluate.checkpoint 'worst'; allowed: best, last"),
    ("episodes = 6", "episodes = 6\ncheckpoints = ['last']\ncheckpoint = 'last'",
     "[evaluate] has checkpoint and checkpoints: give one"),
    ('out = "OUT"', "", "missing key 'out' (the output folder; or give --out)"),
    ("episodes = 6", "episodes = 6\nenvs = ['grid-junction-easy']",
     "evaluate.envs: 'grid-junction-easy' cannot play a policy trained on 'predator-prey-small': 2 actions"),
    ("episodes = 6", "episodes = 6\nenvs = ['predator-prey-normal']",
     "'predator-prey-normal' cannot play a policy trained on 'predator-prey-small': 5 actions and observation size 37"),
    ("seeds = [0, 1]", "seeds = [0, 1]\n[overrides]\nvision = [1, 1]", "overrides.vision = [1, 1]: has duplicates"),
    ("episodes = 6", "episodes = 6\n[quick]\ntrain = { epoch = 1 }",
     "[train] unknown option 'epoch'; training takes: epochs"),
    ("seeds = [0, 1]", 'seeds = [0, 1]\norder = "agents"', "order = 'agents': must be one of 'envs', 'seeds'"),
]


def test_a_missing_network_is_named_when_the_file_loads(tmp_path):
    text = TINY.replace('"predator-prey-small"]', '"sumo-intersection"]') + '[overrides]\nnet_file = "nets/nosuch.net.xml"\n'
    with pytest.raises(ValueError, match=r"net_file='nets/nosuch.net.xml': no such file \(/"):
        sf.load_sweep(write_sweep(tmp_path, text))


def test_a_net_dir_without_the_level_is_named_when_the_file_loads(tmp_path):
    (tmp_path / "built").mkdir()  # a folder, but no easy/ inside
    text = TINY.replace('"predator-prey-small"]', '"sumo-junction-easy"]') + f'[overrides]\nnet_dir = "{tmp_path / "built"}"\n'
    with pytest.raises(ValueError, match=r"net_dir='.*built': net file of level easy not found"):
        sf.load_sweep(write_sweep(tmp_path, text))


@pytest.mark.parametrize("old,new,message", BAD, ids=[m[:28] for _, _, m in BAD])
def test_bad_sweep_files_name_the_problem(tmp_path, old, new, message):
    text = TINY.replace(old, new, 1)
    assert text != TINY
    with pytest.raises(ValueError) as err:
        sf.load_sweep(write_sweep(tmp_path, text))
    assert message in str(err.value)
    assert "tiny.toml" in str(err.value)


def test_a_model_option_at_its_default_is_left_out_for_agents_without_it(tmp_path):
    spec = sf.load_sweep(write_sweep(tmp_path, TINY.replace("batch_size = 40", "batch_size = 40\nscale_scores = false")))
    assert sf.train_options(spec.train, "nc")[1] == {"hidden_size": 16}
    assert sf.train_options(spec.train, "imanet")[1] == {"hidden_size": 16, "scale_scores": False}


def test_an_agent_table_sets_model_options_for_that_agents_runs_only(tmp_path):
    # scale_scores = true in [train] would be refused for NC; in IMANet's own table it is IMANet's alone
    text = TINY.replace("episodes = 6", "episodes = 6\n[train.imanet]\nscale-scores = true\nhidden_size = 24\n"
                        "[quick]\ntrain = { epochs = 1, imanet = { attention = 'qk' } }")
    spec = sf.load_sweep(write_sweep(tmp_path, text))
    assert spec.agent_train == {"imanet": {"scale_scores": True, "hidden_size": 24}}
    assert sf.train_options(spec.train_of("nc"), "nc")[1] == {"hidden_size": 16}
    assert sf.train_options(spec.train_of("imanet"), "imanet")[1] == {"hidden_size": 24, "scale_scores": True}
    plans = {p.run.name: p for p in sw.plan_runs(spec, threads=1)}
    assert plans["predator-prey-small/imanet/seed-0"].train["scale_scores"] is True
    assert "scale_scores" not in plans["predator-prey-small/nc/seed-0"].train
    quick = sf.load_sweep(write_sweep(tmp_path, text), quick=True)  # [quick]'s table adds to the file's
    assert quick.agent_train == {"imanet": {"scale_scores": True, "hidden_size": 24, "attention": "qk"}}


VARIANTS = TINY.replace('agents = ["nc", "imanet"]', 'agents = ["tarmac", "tarmac-2"]').replace(
    f"epochs = {EPOCHS}", "epochs = 1").replace("episodes = 6", "episodes = 6\n[train.tarmac-2]\nagent = 'tarmac'\ncomm-rounds = 2\n")


def test_a_variant_table_trains_a_second_setting_of_one_agent_beside_it(tmp_path, capsys):
    from analysis.runs import load_runs
    from imanet_sumo.cli import main

    spec = sf.load_sweep(write_sweep(tmp_path, VARIANTS))
    assert spec.agents == ("tarmac", "tarmac-2") and spec.variants == {"tarmac-2": "tarmac"}
    assert spec.agent_train == {"tarmac-2": {"comm_rounds": 2}}  # `agent` is the variant's, not a model option
    runs_ = {r.name: r for r in spec.runs()}
    variant = runs_["predator-prey-small/tarmac-2/seed-0"]
    assert (variant.agent, variant.variant, variant.entry) == ("tarmac", "tarmac-2", "tarmac-2")
    assert runs_["predator-prey-small/tarmac/seed-0"].entry == "tarmac"
    assert sf.train_options(spec.train_of("tarmac-2"), "tarmac")[1]["comm_rounds"] == 2
    assert "comm_rounds" not in spec.train_of("tarmac")
    assert main(["sweep", str(spec.source), "--dry-run"]) == 0
    assert "  train.tarmac-2 (a variant of tarmac): comm_rounds=2\n" in capsys.readouterr().out

    result = sw.run_sweep(spec, workers=2, progress=False)
    assert result.counts == {"done": 4}, result.summary()
    for name, rounds in (("tarmac", 1), ("tarmac-2", 2)):
        config = json.loads((spec.out / f"predator-prey-small/{name}/seed-1/config.json").read_text())
        assert (config["agent"], config["model"]["comm_rounds"]) == ("tarmac", rounds)
    labels = load_runs(spec.out).groupby("run_name")["setting"].unique().map(sorted).to_dict()
    assert labels == {"seed-0": ["comm_rounds=1", "comm_rounds=2"], "seed-1": ["comm_rounds=1", "comm_rounds=2"]}
    with open(spec.out / "runs.csv", newline="") as fh:
        assert {(r["agent"], r["variant"]) for r in csv.DictReader(fh)} == {("tarmac", ""), ("tarmac", "tarmac-2")}
    assert sw.run_sweep(spec, workers=1, progress=False).counts == {"skipped": 4}
    # the variant's folder is refused to the agent's own options and the other way round,
    # and to a changed variant table
    own = runs_["predator-prey-small/tarmac/seed-0"]
    with pytest.raises(ValueError, match="trained with comm_rounds=2, the sweep file now says 1"):
        sw.check_run_folder(spec.out / variant.name, variant, spec.train_of("tarmac"))
    with pytest.raises(ValueError, match="trained with comm_rounds=1, the sweep file now says 2"):
        sw.check_run_folder(spec.out / own.name, own, spec.train_of("tarmac-2"))
    swapped = sf.load_sweep(write_sweep(tmp_path, VARIANTS.replace("comm-rounds = 2", "comm-rounds = 3"), "swapped.toml"),
                            out=spec.out)
    with pytest.raises(ValueError, match="trained with comm_rounds=2, the sweep file now says 3"):
        sw.check_run_folder(spec.out / variant.name, variant, swapped.train_of("tarmac-2"))


@pytest.mark.parametrize("table, message", [
    ("[train.tarmac]\nagent = 'tarmac'", "a table named after an agent holds that agent's options"),
    ("[train.tarmac-2]\nagent = 'bigbrain'", "[train.tarmac-2] agent = 'bigbrain': must name an agent (nc,"),
    ('[train."a/b"]\nagent = \'tarmac\'', "a variant's name names its runs' folder"),
    ("[train.tarmac-2]\nagent = 'tarmac'\ncomm_rounds = 0", "[train.tarmac-2] comm_rounds=0"),
    ("[train.tarmac-2]\nagent = 'tarmac'\nattention = 'qk'", "[train.tarmac-2] attention: not a model option of tarmac"),
    ("[train.tarmac-3]\nagent = 'tarmac'", "'tarmac-3' is not an agent of this sweep"),
    ("[train.TarMAC]\nagent = 'tarmac'", "a table named after an agent holds that agent's options"),
    ("[train.tarmac-2]\nagent = 'tarmac'\n[train.TARMAC-2]\nagent = 'tarmac'", "differs from it only in case"),
    ("[train.tarmac-2]\nagent = 'tarmac'\ncomm_rounds = 2\n[quick]\ntrain = { tarmac-2 = { agent = 'imanet' } }",
     "[quick] train.tarmac-2.agent = 'imanet': a smoke run trains the agent the file's [train.tarmac-2] names"),
    # a variant whose runs would be its agent's again: no options, or its default
    ("[train.tarmac-2]\nagent = 'tarmac'", "[train.tarmac-2] trains tarmac with the same model options as 'tarmac'"),
    ("[train.tarmac-2]\nagent = 'tarmac'\ncomm_rounds = 1", "[train.tarmac-2] trains tarmac with the same model options"),
    ("[train.tarmac]\ncomm_rounds = 2\n[train.tarmac-2]\nagent = 'tarmac'\ncomm_rounds = 2",
     "[train.tarmac-2] trains tarmac with the same model options as 'tarmac': its runs would repeat those in "
     "another folder; set one of tarmac's options (hidden_size, comm_rounds"),
])
def test_a_bad_variant_table_is_refused_when_the_file_loads(tmp_path, table, message):
    agents = '["tarmac", "tarmac-2"]' if "[train.tarmac-2]" in table else '["tarmac"]'
    text = TINY.replace('agents = ["nc", "imanet"]', f"agents = {agents}")
    with pytest.raises(ValueError, match=re.escape(message)):
        sf.load_sweep(write_sweep(tmp_path, text.replace("episodes = 6", f"episodes = 6\n{table}\n")))


def test_out_may_come_from_the_command_line_and_quick_is_checked_with_it(tmp_path):
    only_quick = TINY.replace('out = "OUT"', "", 1) + "\n[quick]\nout = 'Q'\n"  # out for the smoke run only
    assert sf.load_sweep(write_sweep(tmp_path, only_quick, "only_quick.toml"), quick=True).out == Path("Q")
    text = TINY.replace('out = "OUT"', "", 1) + "\n[quick]\ntrain = { epochs = 1 }\n"
    spec = sf.load_sweep(write_sweep(tmp_path, text), out=tmp_path / "given")
    assert spec.out == tmp_path / "given"
    assert sf.load_sweep(write_sweep(tmp_path, text), quick=True, out=tmp_path / "q").train["epochs"] == 1
    with pytest.raises(ValueError, match=r"\(in the \[quick\] table, which --quick applies\)"):
        sf.load_sweep(write_sweep(tmp_path, TINY + "\n[quick]\nagents = ['bigbrain']\n"))
    # under --quick, an error says which table the bad value is in: [train] as the file has it, or [quick]
    bad_train = TINY.replace("epochs = ", "lr = -1.0\nepochs = ", 1) + "\n[quick]\ntrain = { epochs = 1 }\n"
    with pytest.raises(ValueError, match="lr") as err:
        sf.load_sweep(write_sweep(tmp_path, bad_train, "bad_train.toml"), quick=True)
    assert "[quick]" not in str(err.value)
    with pytest.raises(ValueError, match=r"lr.*\(in the \[quick\] table, which --quick applies\)"):
        sf.load_sweep(write_sweep(tmp_path, TINY + "\n[quick]\ntrain = { lr = -1.0 }\n", "bad_quick.toml"), quick=True)
    with pytest.raises(FileNotFoundError, match="sweep file .*nope.toml does not exist"):
        sf.load_sweep(tmp_path / "nope.toml")


def test_bad_overrides_quick_and_toml(tmp_path):
    with pytest.raises(ValueError, match="overrides .*p_arrive.* on predator-prey-small"):
        sf.load_sweep(write_sweep(tmp_path, TINY + "\n[overrides]\np_arrive = 0.3\n"))
    with pytest.raises(ValueError, match=r"--quick needs a \[quick\] table"):
        sf.load_sweep(write_sweep(tmp_path), quick=True)
    with pytest.raises(ValueError, match="not valid TOML"):
        sf.load_sweep(write_sweep(tmp_path, TINY + "\n[train\n"))
    with pytest.raises(ValueError, match="backend 'slurm': must be one of local, ray"):
        sw.run_sweep(sf.load_sweep(write_sweep(tmp_path)), backend="slurm")
    with pytest.raises(ValueError, match="workers=0"):
        sw.run_sweep(sf.load_sweep(write_sweep(tmp_path)), workers=0)


def test_run_state_follows_the_checkpoint(tmp_path):
    from imanet_sumo import runs

    run_dir = tmp_path / "run"
    assert sw.run_state(run_dir, 3, ()) == "new"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / ".config.json.k3x9.tmp").write_text("{")  # a kill during the config's atomic write
    assert sw.run_state(run_dir, 3, ()) == "restart"
    sw._remove_empty_dirs(run_dir)
    assert not any(run_dir.iterdir())
    (run_dir / "config.json").write_text("{}")
    assert sw.run_state(run_dir, 3, ()) == "resume"
    for epoch in (1, 2, 3):
        runs.append_progress(run_dir, {"epoch": epoch, "success": 0.0, "steps": 1.0, "reward": 0.0})
    runs.save_checkpoint(run_dir, "last", {"epoch": 2})
    assert sw.run_state(run_dir, 3, ()) == "resume"  # killed between the last row and last.pt
    runs.save_checkpoint(run_dir, "last", {"epoch": 3})
    assert sw.run_state(run_dir, 3, ()) == "done"
    assert sw.run_state(run_dir, 3, ("grid-junction-easy",)) == "evaluate"
    (run_dir / "eval" / "grid-junction-easy").mkdir(parents=True)
    (run_dir / "eval" / "grid-junction-easy" / "episodes.csv").write_text("episode,success\n0,1\n")
    assert sw.run_state(run_dir, 3, ("grid-junction-easy",)) == "evaluate"  # a partial evaluation
    (run_dir / "eval" / "grid-junction-easy" / "summary.json").write_text("{}")
    assert sw.run_state(run_dir, 3, ("grid-junction-easy",)) == "done"  # it does not say what it evaluated
    summary = run_dir / "eval" / "grid-junction-easy" / "summary.json"
    last_summary = run_dir / "eval-last" / "grid-junction-easy" / "summary.json"  # the last's own folder
    env, last = ("grid-junction-easy",), {"checkpoint": "last"}
    assert sw.run_state(run_dir, 3, env, last) == "evaluate"  # eval/ holds no evaluation of the last
    last_summary.parent.mkdir(parents=True)
    last_summary.write_text(json.dumps({"checkpoint": "last", "checkpoint_epoch": 3, "episodes": 100}))
    assert sw.run_state(run_dir, 3, env, last) == "done"
    summary.write_text(json.dumps({"checkpoint": "last", "checkpoint_epoch": 3, "episodes": 100}))
    assert sw.run_state(run_dir, 3, env) == "evaluate"  # the sweep evaluates the best checkpoint, not the last
    assert sw.run_state(run_dir, 3, env, {**last, "episodes": 50}) == "evaluate"  # other settings
    runs.append_progress(run_dir, {"epoch": 4, "success": 0.0, "steps": 1.0, "reward": 0.0})
    runs.save_checkpoint(run_dir, "last", {"epoch": 4})  # trained on to 4 epochs, not evaluated again
    assert sw.run_state(run_dir, 4, env, last) == "evaluate"
    summary.write_text(json.dumps({"checkpoint": "best", "checkpoint_epoch": 2}))
    assert sw.run_state(run_dir, 4, env) == "evaluate"  # no best.pt
    runs.save_checkpoint(run_dir, "best", {"epoch": 2})
    assert sw.run_state(run_dir, 4, env) == "done"  # the best is still epoch 2's
    both = ("best", "last")  # [evaluate] checkpoints: done only when each has its evaluation now
    assert sw.run_state(run_dir, 4, env, None, both) == "evaluate"  # the last's is of epoch 3
    last_summary.write_text(json.dumps({"checkpoint": "last", "checkpoint_epoch": 4}))
    assert sw.run_state(run_dir, 4, env, None, both) == "done"
    assert sw.run_state(run_dir, 4, env, None, ("last",)) == "done"
    for text in (json.dumps({"checkpoint": "nonsense", "checkpoint_epoch": 2}), "{trunc", "null", "[]"):
        summary.write_text(text)
        assert sw.run_state(run_dir, 4, env) == "evaluate", text
    summary.write_text("{}")
    runs.save_checkpoint(run_dir, "last", {"epoch": 3})
    (run_dir / "failed.json").write_text("{}")
    assert sw.run_state(run_dir, 3, ()) == "failed"
    (run_dir / "failed.json").unlink()
    runs.checkpoint_path(run_dir, "last").write_bytes(b"\x00garbage")  # a corrupt last.pt: plan a resume,
    assert sw.run_state(run_dir, 3, ()) == "resume"  # whose own error then fails the run (a dry run no traceback)
    for payload in ({"epoch": None}, {"model": {}}):  # a checkpoint without an epoch: the same
        runs.save_checkpoint(run_dir, "last", payload)
        assert sw.run_state(run_dir, 3, ()) == "resume"


def test_a_run_trained_on_before_its_evaluation_is_evaluated_again(tmp_path):
    """A sweep whose epochs were raised, stopped between training and evaluation, must not keep
    the old evaluation: it evaluated a checkpoint the run no longer has."""
    from imanet_sumo.train import resume

    text = NC_THREE_SEEDS.replace("seeds = [0, 1, 2]", "seeds = [0]").replace(
        "episodes = 6", 'episodes = 3\ncheckpoint = "last"')
    one = sf.load_sweep(write_sweep(tmp_path, text.replace(f"epochs = {EPOCHS}", "epochs = 1"), "one.toml"))
    two = sf.load_sweep(write_sweep(tmp_path, text.replace(f"epochs = {EPOCHS}", "epochs = 2"), "two.toml"))
    run_dir = one.out / "predator-prey-small/nc/seed-0"
    summary = run_dir / "eval-last" / "predator-prey-small" / "summary.json"
    assert [r.status for r in sw.run_sweep(one, workers=1, progress=False).outcomes] == ["done"]
    assert json.loads(summary.read_text())["checkpoint_epoch"] == 1
    resume(run_dir, epochs=2, progress=False)  # the training half of the raised sweep
    assert sw.run_state(run_dir, 2, ("predator-prey-small",), two.evaluate) == "evaluate"
    sw.run_sweep(two, workers=1, progress=False)
    assert json.loads(summary.read_text())["checkpoint_epoch"] == 2
    assert sw.progress_epochs(run_dir) == 2
    assert sw.run_state(run_dir, 2, ("predator-prey-small",), two.evaluate) == "done"
    more = sf.load_sweep(write_sweep(tmp_path, text.replace(f"epochs = {EPOCHS}", "epochs = 2").replace(
        "episodes = 3", "episodes = 4"), "more.toml"))  # the file's evaluation changed: evaluated again
    sw.run_sweep(more, workers=1, progress=False)
    assert json.loads(summary.read_text())["episodes"] == 4


def test_a_sweep_evaluates_the_best_and_the_last_checkpoint_each_in_its_folder(tmp_path, capsys):
    from imanet_sumo.train import resume

    text = NC_THREE_SEEDS.replace("seeds = [0, 1, 2]", "seeds = [0]").replace(
        "episodes = 6", 'episodes = 3\ncheckpoints = ["best", "last"]')
    spec = sf.load_sweep(write_sweep(tmp_path, text.replace(f"epochs = {EPOCHS}", "epochs = 2")))
    assert spec.eval_checkpoints == ("best", "last") and "checkpoint" not in spec.evaluate
    run_dir = spec.out / "predator-prey-small/nc/seed-0"
    assert [r.status for r in sw.run_sweep(spec, workers=1, progress=False).outcomes] == ["done"]
    summaries = {c: run_dir / d / "predator-prey-small" / "summary.json" for c, d in (("best", "eval"), ("last", "eval-last"))}
    for which, path in summaries.items():
        summary = json.loads(path.read_text())
        assert summary["checkpoint"] == which and summary["episodes"] == 3
        assert summary["checkpoint_epoch"] == runs.checkpoint_epoch(run_dir, which)
    assert json.loads(summaries["last"].read_text())["checkpoint_epoch"] == 2
    assert (spec.out / "logs" / "predator-prey-small/nc/seed-0.evaluate-predator-prey-small-last.stdout").is_file()
    before = summaries["best"].read_bytes()
    resume(run_dir, epochs=3, progress=False)  # trained on: the last checkpoint moved, the best may not have
    raised = sf.load_sweep(write_sweep(tmp_path, text.replace(f"epochs = {EPOCHS}", "epochs = 3"), "raised.toml"))
    sw.run_sweep(raised, workers=1, progress=False)
    assert json.loads(summaries["last"].read_text())["checkpoint_epoch"] == 3
    if runs.checkpoint_epoch(run_dir, "best") == json.loads(before)["checkpoint_epoch"]:
        assert summaries["best"].read_bytes() == before  # still current: not evaluated again
    assert sw.run_state(run_dir, 3, ("predator-prey-small",), raised.evaluate, raised.eval_checkpoints) == "done"
    from imanet_sumo.cli import main

    shutil.rmtree(run_dir / "eval-last")  # the dry run sees the missing evaluation of the last checkpoint
    assert main(["sweep", str(tmp_path / "raised.toml"), "--dry-run"]) == 0
    assert "evaluate predator-prey-small/nc/seed-0" in " ".join(capsys.readouterr().out.split())
    quick = sf.load_sweep(write_sweep(tmp_path, text + '[quick]\nevaluate = { checkpoint = "last" }\n', "quick.toml"),
                          quick=True)  # [quick]'s checkpoint replaces the file's checkpoints
    assert quick.eval_checkpoints == () and quick.evaluate["checkpoint"] == "last"


def test_a_folder_of_another_run_is_never_touched(tmp_path):
    spec = sf.load_sweep(write_sweep(tmp_path))
    run = spec.runs()[0]
    run_dir = spec.out / run.name
    run_dir.mkdir(parents=True)
    foreign = {"env_id": run.env_id, "agent": run.agent, "seed": 99, "overrides": {}}
    (run_dir / "config.json").write_text(json.dumps(foreign))
    plan = sw.plan_runs(spec, threads=1)[0]
    outcome = sw.execute_run(plan)
    assert outcome.status == "failed" and "holds another run" in outcome.error
    assert json.loads((run_dir / "config.json").read_text()) == foreign
    assert sorted(p.name for p in run_dir.iterdir()) == ["config.json"]

    other_settings = {**foreign, "seed": run.seed, "train": {"batch_size": 500, "epochs": 1}, "model": {}}
    (run_dir / "config.json").write_text(json.dumps(other_settings))
    outcome = sw.execute_run(plan)
    assert outcome.status == "failed" and "trained with batch_size=500, the sweep file now says 40" in outcome.error
    assert sorted(p.name for p in run_dir.iterdir()) == ["config.json"]
    # a config.json without the curriculum's keys was trained without one
    (run_dir / "config.json").write_text(json.dumps({**other_settings, "train": {"batch_size": 40}}))
    sw.check_run_folder(run_dir, run, {"batch_size": 40, "curriculum_p_arrive": 0.0})
    with pytest.raises(ValueError, match="trained with curriculum_p_arrive=0.0, the sweep file now says 0.02"):
        sw.check_run_folder(run_dir, run, {"batch_size": 40, "curriculum_p_arrive": 0.02})


def test_an_agent_tables_options_are_checked_against_the_saved_model_defaults_included(tmp_path, capsys):
    from imanet_sumo.cli import main

    text = TINY.replace("episodes = 6", "episodes = 6\n[train.imanet]\nattention = 'qk'\n[quick]\nagents = ['nc']")
    path = write_sweep(tmp_path, text)
    assert sf.load_sweep(path, quick=True).agent_train == {}  # a table of an agent [quick] leaves out
    for bad, message in (("lr = 1", "[train.imanet] lr: not a model option of imanet"),
                         ("hidden_size = 0", "[train.imanet] hidden_size=0: must be")):
        # ... is still checked, with or without --quick
        dropped = write_sweep(tmp_path, text + f"\ntrain = {{ imanet = {{ {bad} }} }}\n", "dropped.toml")
        for quick in (False, True):
            with pytest.raises(ValueError, match=re.escape(message)):
                sf.load_sweep(dropped, quick=quick)
    spec = sf.load_sweep(path)
    run = next(r for r in spec.runs() if r.agent == "imanet")
    run_dir = spec.out / run.name
    run_dir.mkdir(parents=True)
    saved = {"env_id": run.env_id, "agent": "imanet", "seed": run.seed, "overrides": {},
             "train": {"batch_size": 40}, "model": {"hidden_size": 16}}  # dot attention: left out, the default
    (run_dir / "config.json").write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="trained with attention='dot', the sweep file now says 'qk'"):
        sw.check_run_folder(run_dir, run, spec.train_of("imanet"))
    assert main(["sweep", str(path), "--dry-run"]) == 0  # the dry run says so too, rather than "resume"
    printed = capsys.readouterr().out
    assert "  train.imanet: attention='qk'\n" in printed
    assert f"  refused  {run.name}: {run_dir} was trained with attention='dot'" in printed
    # the other way round: a table taken away leaves the model's default, which the saved run is not at
    (run_dir / "config.json").write_text(json.dumps({**saved, "model": {"hidden_size": 16, "attention": "qk"}}))
    sw.check_run_folder(run_dir, run, spec.train_of("imanet"))
    with pytest.raises(ValueError, match="trained with attention='qk', the sweep file now says 'dot' \\(the default\\)"):
        sw.check_run_folder(run_dir, run, spec.train)


@pytest.mark.parametrize("name", ["paper-predator-prey", "paper-density", "paper-traffic-junction"])
def test_shipped_paper_sweeps(name):
    path = REPO / "sweeps" / f"{name}.toml"
    full = sf.load_sweep(path)
    assert full.epochs == 1000 and full.seeds == (0, 1, 2, 3, 4)
    agents = ("nc", "imanet") if name == "paper-density" else ("nc", "commnet", "imanet")
    assert full.agents == agents
    envs = {
        "paper-predator-prey": ("predator-prey-small", "predator-prey-medium", "predator-prey-large"),
        "paper-density": ("predator-prey-sparse", "predator-prey-normal", "predator-prey-crowded"),
        "paper-traffic-junction": ("grid-junction-easy", "grid-junction-hard", "sumo-junction-easy",
                                   "sumo-junction-hard"),
    }[name]
    assert full.envs == envs
    assert len(full.runs()) == len(envs) * len(agents) * 5
    assert full.order == "seeds"  # a part-way sweep holds whole seeds, comparable across agents
    quick = sf.load_sweep(path, quick=True)
    assert quick.epochs <= 2 and len(quick.seeds) <= 2 and quick.out != full.out
    assert sw.plan_runs(quick, threads=1)  # every option spelled as the trainer takes it


def test_cli_dry_run_and_errors(tmp_path, capsys):
    from imanet_sumo.cli import main

    path = write_sweep(tmp_path)
    assert main(["sweep", str(path), "--dry-run", "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "tiny: 4 runs into" in printed and "2 workers, 1 thread each, 4 epochs" in printed
    assert all(f"new      {n}" in printed for n in NAMES)
    assert "  train: epochs=4, updates_per_epoch=2, batch_size=40, hidden_size=16, threads=1\n" in printed
    assert "  evaluate on each run's own env (best): episodes=6\n" in printed
    assert printed.endswith("  processes, 2 at a time (a stacked one splits when a worker goes idle):\n    predator-prey-small/nc: seeds 0, 1\n"
                            "    predator-prey-small/imanet: seeds 0, 1\n")
    assert not (tmp_path / "out").exists()  # a dry run writes nothing

    bad = write_sweep(tmp_path, TINY.replace('"imanet"]', '"imanat"]'), name="bad.toml")
    assert main(["sweep", str(bad)]) == 2
    assert "unknown agent 'imanat'" in capsys.readouterr().err
    assert main(["sweep", str(path), "--address", "auto"]) == 2
    assert "use it with --backend ray" in capsys.readouterr().err


def test_ray_missing_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ValueError, match=r"pip install 'imanet-sumo\[ray\]'"):
        sw.run_sweep(sf.load_sweep(write_sweep(tmp_path)), backend="ray")


@pytest.mark.parametrize("line, table, message", [
    ('lr = "abc"', "train", r"\[train\] lr = 'abc': must be a number"),
    ("batch_size = 1.5", "train", r"\[train\] batch_size = 1.5: must be an integer"),
    ("lr = -1.0", "train", r"\[train\] lr=-1.0: must be in"),
    ("hidden_size = 0", "train", r"\[train\] nc: hidden_size=0: must be"),
    ('episodes = "many"', "evaluate", r"\[evaluate\] episodes = 'many': must be an integer"),
    ("episodes = 0", "evaluate", r"\[evaluate\] episodes=0: must be an integer >= 1"),
])
def test_option_values_of_the_wrong_type_fail_when_the_file_loads(tmp_path, line, table, message):
    """They passed the sweep's check and failed only when each run started (an [evaluate]
    one after the whole training)."""
    key = line.split(" = ")[0]
    lines = [ln for ln in TINY.splitlines() if not ln.startswith(key + " = ")]  # the file's own value out
    text = "\n".join(lines).replace(f"[{table}]", f"[{table}]\n{line}") + "\n"
    with pytest.raises(ValueError, match=message):
        sf.load_sweep(write_sweep(tmp_path, text))
