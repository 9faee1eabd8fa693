"""kill -9 at random points of training, checkpointing and evaluation, then resume or rerun.

Each trial runs the real CLI in a subprocess, kills it with SIGKILL after a
random delay (seeded, so a failure can be replayed), then resumes or reruns it
and asserts that the result equals an uninterrupted run exactly and that no
partial file is left where the tool reads. (The sweep's own kill test is in
``test_sweep.py``.)
"""

from __future__ import annotations

import csv
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from imanet_sumo import runs

pytestmark = pytest.mark.timeout(600)

REPO = Path(__file__).resolve().parent.parent
ENV, AGENT, EPOCHS = "grid-junction-easy", "imanet", 4
TRAIN = ["--epochs", str(EPOCHS), "--updates-per-epoch", "2", "--batch-size", "40", "--hidden-size", "16",
         "--threads", "1", "--no-progress"]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "imanet_sumo.cli", *args]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}


def _progress(run: Path) -> list[dict]:
    with open(run / "progress.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]


def _weights(run: Path, which: str = "last") -> dict:
    return runs.load_checkpoint(run, which)["model"]


def _same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _kill_after(cmd: list[str], delay: float, ready, children: set | None = None) -> bool:
    """Start ``cmd``, wait until ``ready()`` (or it ends), then ``delay`` seconds, then SIGKILL.
    Returns whether it was killed before it finished; ``children`` gets the pids of its
    processes' processes seen just before the kill."""
    proc = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while proc.poll() is None and not ready() and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(delay)
    killed = proc.poll() is None
    if killed:
        if children is not None:
            from tests.test_sweep import descendants

            children |= descendants(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    return killed


def _no_partial_files(folder: Path) -> None:
    leftovers = [p for p in folder.rglob("*") if p.name.endswith(".tmp") or ".new-" in p.name or ".old-" in p.name]
    # A kill may leave a temp file of an atomic write; the next resume removes it (runs.remove_partial_writes),
    # and no reader ever takes it for a result.
    for p in leftovers:
        assert p.name.startswith("."), p


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("ref") / "run"
    subprocess.run(_cli("train", "--env", ENV, "--agent", AGENT, "--out", str(run), *TRAIN), cwd=REPO, env=_env(),
                   check=True, capture_output=True)
    subprocess.run(_cli("evaluate", str(run), "--episodes", "40", "--num-envs", "4"), cwd=REPO, env=_env(),
                   check=True, capture_output=True)
    return run


@pytest.mark.parametrize("trial", range(4))
def test_training_killed_anywhere_resumes_to_the_uninterrupted_run(reference, tmp_path, trial):
    rng = random.Random(1000 + trial)
    run = tmp_path / "run"
    cmd = _cli("train", "--env", ENV, "--agent", AGENT, "--out", str(run), *TRAIN)
    # from the moment the folder exists: during the first epoch, a checkpoint write, a later epoch
    killed = _kill_after(cmd, rng.uniform(0.0, 1.5), lambda: (run / "config.json").exists())
    if killed:
        _no_partial_files(run)
        rows = _progress(run) if (run / "progress.csv").exists() else []
        assert rows == _progress(reference)[:len(rows)]  # what survived is what the uninterrupted run wrote
    args = ["train", "--resume", str(run), "--no-progress"] if (run / "config.json").exists() else \
        ["train", "--env", ENV, "--agent", AGENT, "--out", str(run), *TRAIN]
    done = subprocess.run(_cli(*args), cwd=REPO, env=_env(), capture_output=True, text=True)
    if done.returncode != 0 and "is not empty" in done.stderr:  # killed before config.json: start again
        for p in sorted(run.rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
        done = subprocess.run(_cli("train", "--env", ENV, "--agent", AGENT, "--out", str(run), *TRAIN), cwd=REPO,
                              env=_env(), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert _progress(run) == _progress(reference)
    assert _same_weights(_weights(run), _weights(reference))
    assert _same_weights(_weights(run, "best"), _weights(reference, "best"))
    assert not list((run / "checkpoints").glob(".*.tmp"))  # the resume removed what a kill cut short


@pytest.mark.parametrize("trial", range(3))
def test_evaluation_killed_anywhere_leaves_the_old_one_or_none(reference, tmp_path, trial):
    import shutil

    rng = random.Random(2000 + trial)
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    folder = run / "eval" / ENV
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    cmd = _cli("evaluate", str(run), "--episodes", "400", "--num-envs", "4", "--seed", "7", "--replace")
    _kill_after(cmd, rng.uniform(0.3, 3.0), lambda: False)
    after = {p.name: p.read_bytes() for p in folder.iterdir()}
    fresh = subprocess.run(_cli("evaluate", str(run), "--episodes", "400", "--num-envs", "4", "--seed", "7", "--replace"),
                           cwd=REPO, env=_env(), capture_output=True)
    assert fresh.returncode == 0
    rerun = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert after in (before, rerun)  # the old evaluation whole, or the new one whole: never a mix
    assert [p.name for p in (run / "eval").iterdir()] == [ENV]  # the rerun removed the killed one's folder


def test_a_replacement_killed_between_its_two_renames_is_put_back(tmp_path):
    """kill -9 after the old evaluation was renamed away and before the new one took its
    place: the next write through ``replaced_folder`` restores the old one first."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    target = tmp_path / "eval" / ENV
    old = tmp_path / "eval" / f".{ENV}.old-{dead.pid}-x1"
    (old / ENV).mkdir(parents=True)
    (old / ENV / "summary.json").write_text("{}")
    fresh = tmp_path / "eval" / f".{ENV}.new-{dead.pid}-x2"
    fresh.mkdir()
    live = tmp_path / "eval" / f".{ENV}.new-{os.getpid()}-x3"  # another live writer's: left alone
    live.mkdir()
    with runs.replaced_folder(target) as folder:
        assert (target / "summary.json").read_text() == "{}"  # restored before anything else
        (folder / "summary.json").write_text('{"new": 1}')
    assert (target / "summary.json").read_text() == '{"new": 1}'
    assert sorted(p.name for p in target.parent.iterdir()) == sorted([ENV, live.name])


SWEEP = """
out = "{out}"
agents = ["nc"]
envs = ["predator-prey-small"]
seeds = [0, 1]
[train]
epochs = 3
updates_per_epoch = 2
batch_size = 40
hidden_size = 16
threads = 1
[evaluate]
episodes = 6
"""


def test_sweep_killed_by_sigkill_reruns_to_the_uninterrupted_results(tmp_path):
    from imanet_sumo import sweep as sw
    from imanet_sumo import sweep_file as sf

    def write(name: str) -> Path:
        path = tmp_path / f"{name}.toml"
        path.write_text(SWEEP.format(out=tmp_path / name))
        return path

    names = [f"predator-prey-small/nc/seed-{s}" for s in (0, 1)]
    sw.run_sweep(sf.load_sweep(write("ref")), workers=1, progress=False)
    path = write("killed")
    out = tmp_path / "killed"
    rng = random.Random(3000)
    children: set[int] = set()
    killed = _kill_after(_cli("sweep", str(path), "--workers", "1"), rng.uniform(0.0, 2.0),
                         lambda: any(sw.progress_epochs(out / n) >= 1 for n in names), children)
    assert killed
    time.sleep(1.0)  # the runs' processes die with the sweep (parent-death signal)
    from tests.test_sweep import still_alive

    assert still_alive(children) == [], "a run's process outlived the killed sweep"
    rerun = sw.run_sweep(sf.load_sweep(path), workers=1, progress=False)
    assert sum(rerun.counts.get(k, 0) for k in ("done", "skipped")) == 2, rerun.summary()
    for name in names:
        assert _progress(out / name) == _progress(tmp_path / "ref" / name)
        assert _same_weights(_weights(out / name), _weights(tmp_path / "ref" / name))
        ev = "eval/predator-prey-small/episodes.csv"
        assert (out / name / ev).read_text() == (tmp_path / "ref" / name / ev).read_text()
