"""Running a sweep: many training runs (agents x envs x seeds x overrides) from one
TOML file, whose format and checks are :mod:`imanet_sumo.sweep_file`.

Each run has its own folder ``OUT/<env>[+<overrides>]/<agent>/seed-<s>`` (a variant's
name in place of the agent's for a variant's runs). The seeds
of one cell (env, override set, agent or variant) train in one process, stacked into one model
(:func:`imanet_sumo.train.train_runs`, ``stack_seeds = true``, the default): each
run is exactly the run its seed gives alone, in less CPU time
(benchmarks/train_throughput.py); a seed whose numbers or checkpoint fail fails
alone. With ``stack_seeds = false`` each run trains in a process of its own.
Evaluations run one process per run and env. A process is a Python call
(:class:`Call`: train, resume or evaluate) in a fresh interpreter (multiprocessing's
spawn), so runs share no state and a crash takes only its own. The run folder
layout of ``docs/CONTRACTS.md`` is what makes a sweep resumable: a rerun looks at
each folder, skips finished runs, resumes interrupted ones and skips runs that left
a ``failed.json`` unless asked to retry them. Raising ``epochs`` in the file and
running it again trains its runs on from their checkpoints; an evaluation counts as
done only while it is of the checkpoint the run has now (``summary.json`` names it
and its epoch) with the file's evaluation settings and the run's own task (its
overrides, on another env those that env has), so a run whose evaluated checkpoint
has moved on is evaluated again.

Two backends run the same :func:`execute_group`: a local pool (``concurrent.futures``
threads, each waiting on its group's processes) and Ray (one task per group), so
both give the same results for the same sweep. A cell's seeds are
split into several groups when there are fewer cells than workers, so that every
worker has a share (stacking gives the same runs whatever the grouping); on a rerun
only the cells and runs with work left count, so the unfinished seeds of a cell are
split again, not left in one group beside finished ones. With
stacking, ``order`` orders the cells; all seeds of a cell finish together.

The output folder holds the run folders (a failed one also ``failed.json``:
the call, exit code, stderr tail, time), ``logs/<run>.train.stdout|stderr``
(``logs/<cell>/seeds-<s>-<s>.train.*`` for a stacked group) and
``.evaluate-<env>[-last].*`` (appended to, one header line per attempt), ``runs.csv``
(every run's status and last epoch) and ``report/`` (:func:`analysis.build_report`).

A run's process gets its own session: a stop signals the whole session (SUMO's
worker processes too), and on Linux the kernel ends a run whose sweep died even
by SIGKILL. ``threads`` bounds torch/OpenMP. A group declares the cores it uses
(:func:`group_cpus`): ``threads``, since a SUMO run keeps its B envs in one libsumo
simulation in its own process (``batching=copies``, the default), plus one per SUMO
worker process where it runs them as workers (``batching = "workers"`` in
``[overrides]``). Ray schedules by it; the local pool starts a group only when
that many of its ``workers * threads`` cores are free.
"""

from __future__ import annotations

import csv
import hashlib
import inspect
import io
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from imanet_sumo import runs
from imanet_sumo.sweep_file import RunSpec, Sweep, agent_model_options, train_options

BACKENDS = ("local", "ray")
RAY_INSTALL_HINT = "pip install 'imanet-sumo[ray]'"
_STDERR_TAIL_LINES = 40
_KILL_GRACE_S = 10.0


# ----------------------------------------------------------- state of a run folder


def progress_epochs(run_dir: Path) -> int:
    """Epoch rows in ``run_dir/progress.csv`` (0 if there is none)."""
    return len(runs.read_progress(run_dir))


#: What summary.json records of the evaluation settings; another value means another evaluation.
_SUMMARY_SETTINGS = ("checkpoint", "episodes", "seed", "greedy")


def evaluation_options(evaluate: dict[str, Any] | None, checkpoints: Sequence[str] = ()) -> list[dict[str, Any]]:
    """The options of each evaluation a run gets on one env: one per checkpoint of
    ``checkpoints`` (``[evaluate] checkpoints``), else ``evaluate`` as it is."""
    base = dict(evaluate or {})
    return [{**base, "checkpoint": c} for c in checkpoints] or [base]


def evaluation_is_current(run_dir: Path, env_id: str, evaluate: dict[str, Any] | None = None) -> bool:
    """Whether ``eval/ENV_ID/`` (``eval-last/ENV_ID/`` when ``evaluate`` says
    ``checkpoint = "last"``) is a whole evaluation, with the sweep's ``evaluate`` options,
    of the checkpoint the run has now.

    summary.json is an evaluation's last file: without it the folder is not a whole
    evaluation. It names the checkpoint it evaluated and that checkpoint's epoch. A run
    trained on since (a sweep whose ``epochs`` was raised, stopped between training and
    evaluation, or a ``train --resume --epochs``) may have a new best or last checkpoint,
    and its old summary must not pass for the new one's; nor may a summary of other
    settings (``checkpoint``, ``episodes``, ``seed``, ``greedy``) than the file's now, nor
    one of another task than the run's standard evaluation (:func:`_plays_the_standard_task`).
    """
    wanted = _evaluation_settings(evaluate)
    path = runs.evaluation_dir(run_dir, env_id, wanted["checkpoint"]) / runs.SUMMARY_FILE
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(summary, dict):
        return False
    if "checkpoint" not in summary or "checkpoint_epoch" not in summary:
        return True  # a summary that does not say what it evaluated is taken as it is
    # the wanted checkpoint is a valid name (the file's options are checked when it loads),
    # so a summary that passes this names one of the run's checkpoints
    if any(summary.get(key, value) != value for key, value in wanted.items()):
        return False
    if isinstance(summary.get("overrides"), dict) and not _plays_the_standard_task(run_dir, env_id, summary["overrides"]):
        return False  # e.g. evaluated on another env before the run's own task went with it there
    return runs.checkpoint_epoch(run_dir, summary["checkpoint"]) == summary["checkpoint_epoch"]


def _plays_the_standard_task(run_dir: Path, env_id: str, played: dict[str, Any]) -> bool:
    """Whether an evaluation's recorded env overrides are those of the run's standard
    evaluation on ``env_id``, the keys that never name an evaluation folder aside, and
    ``ssm``: an evaluation from before the SSM device is not played again for it."""
    from imanet_sumo import evaluate as ev
    from imanet_sumo.registry import env_spec

    try:
        standard = env_spec(env_id).resolved(ev.evaluation_overrides(runs.load_config(run_dir), env_id))
    except (OSError, ValueError, TypeError, KeyError):
        return True  # a task that cannot be worked out here (a network moved away) is taken as it is
    defaults = env_spec(env_id).parameters()
    keys = (set(standard) | set(played)) - set(ev.UNTAGGED) - {"ssm"}
    return all(ev.same_value(k, played.get(k, defaults.get(k)), standard.get(k, defaults.get(k))) for k in keys)


def _evaluation_settings(evaluate: dict[str, Any] | None) -> dict[str, Any]:
    """The summary-recorded settings an evaluation with these options has (the evaluator's defaults filled in)."""
    from imanet_sumo import evaluate as ev

    defaults = inspect.signature(ev.evaluate).parameters
    return {key: (evaluate or {}).get(key, defaults[key].default) for key in _SUMMARY_SETTINGS}


def run_state(run_dir: Path, epochs: int, eval_envs: Sequence[str], evaluate: dict[str, Any] | None = None,
              checkpoints: Sequence[str] = ()) -> str:
    """What a rerun does with a run folder (``checkpoints``: as :func:`evaluation_options`).

    Returns:
        ``failed`` (a ``failed.json`` is there), ``done`` (all epochs and every
        evaluation, of the checkpoints there now), ``evaluate`` (trained, an
        evaluation missing, of an older checkpoint or of other settings), ``resume`` (a
        started run: ``config.json`` is there), ``restart`` (a folder without a
        config) or ``new``.
    """
    if (run_dir / "failed.json").exists():
        return "failed"
    # the trainer appends the epoch's row before it writes last.pt: a run stopped
    # in between has every row but must still redo its last epoch
    if progress_epochs(run_dir) >= epochs and runs.checkpoint_epoch(run_dir) >= epochs:
        if all(evaluation_is_current(run_dir, e, options) for e in eval_envs
               for options in evaluation_options(evaluate, checkpoints)):
            return "done"
        return "evaluate"
    if (run_dir / "config.json").exists():
        return "resume"
    return "restart" if run_dir.exists() else "new"


def _remove_empty_dirs(run_dir: Path) -> None:
    """Remove what a run stopped before its config left: empty folders, and the temp
    files of atomic writes a kill cut short (``.<name>.<random>.tmp``); other files stay."""
    for sub in sorted(run_dir.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        if sub.is_file() and sub.name.startswith(".") and sub.name.endswith(".tmp"):
            sub.unlink()
        elif sub.is_dir() and not any(sub.iterdir()):
            sub.rmdir()


def _resolved(run: RunSpec) -> dict[str, Any]:
    """The run's overrides as the trainer saves them (file parameters as absolute paths)."""
    from imanet_sumo.registry import env_spec

    try:
        return env_spec(run.env_id).resolved(run.overrides)
    except (ValueError, ImportError):
        return dict(run.overrides)


def check_run_folder(run_dir: Path, run: RunSpec, train: dict[str, Any] | None = None) -> None:
    """Refuse a folder whose ``config.json`` belongs to another run (never overwrite it).

    Besides env, agent, seed and overrides, every ``train`` option the sweep file
    sets (but ``epochs``, which a resume may raise) must match the saved training
    settings, and the agent's whole model (what the file leaves out at the
    model's defaults) the saved model, so that a rerun never mixes runs of two settings.
    """
    try:
        config = json.loads((run_dir / "config.json").read_text())
    except FileNotFoundError:
        return
    except (json.JSONDecodeError, OSError) as err:
        raise ValueError(f"{run_dir}: unreadable config.json ({err}); move the folder away to rerun it") from None
    expected = {"env_id": run.env_id, "agent": run.agent, "seed": run.seed, "overrides": _resolved(run)}
    found = {k: config.get(k) for k in expected}
    if found["overrides"] is None:
        found["overrides"] = {}
    if found != expected:
        raise ValueError(
            f"{run_dir} holds another run ({found}), not {expected}; "
            "move it away or give the sweep another output folder"
        )
    if train is None:
        return
    from imanet_sumo.agents import model_options

    defaults = model_options(run.agent)  # a saved model leaves some options out at their defaults
    saved = {**runs.TRAIN_OPTIONAL, **config.get("train", {})}  # absent: off
    saved_model = {**defaults, **config.get("model", {})}
    wanted_model = {**defaults, **agent_model_options(train, run.agent)}
    # (option, saved value, the file's value, how the file gives it): training settings, then the model
    checks = [(key, saved[key], value, "") for key, value in train.items()
              if key not in defaults and key != "epochs" and key in saved
              and (key, value) not in (("reward_mode", "auto"), ("num_envs", 0))]
    checks += [(key, saved_model[key], value, "" if key in train else " (the default)")
               for key, value in wanted_model.items()]
    for key, had, value, given in checks:
        if had != value:
            raise ValueError(
                f"{run_dir} was trained with {key}={had!r}, the sweep file now says {value!r}{given}; "
                "give the sweep another output folder (or move the run away)"
            )


# ------------------------------------------------------------------ running a run


@dataclass(frozen=True)
class RunPlan:
    """Everything a worker needs to run one run (picklable, for Ray).

    Attributes:
        run: the run.
        run_dir: its absolute folder.
        log_dir: where its processes' stdout/stderr go.
        epochs: epochs it must reach.
        train: the run's ``[train]`` options, its agent's (or variant's) table included
            (:meth:`Sweep.train_of`; also checked against a folder's saved config
            before it is resumed or skipped).
        evaluate: :func:`imanet_sumo.evaluate.evaluate` keywords, None for no evaluation.
        eval_envs: env ids to evaluate on.
        eval_checkpoints: the checkpoints evaluated on each (:func:`evaluation_options`).
        threads: CPU threads the run may use (OMP/MKL/torch).
        train_workers, eval_workers: the SUMO worker processes its training and its
            evaluation start beside their own process (B, where a SUMO env runs its B
            envs that way; else 0): each uses a core (:func:`group_cpus`).
        retry_failed: run it again if it has a ``failed.json``.
        job: the function a run's process calls with each :class:`Call`
            (:func:`run_call` if None; tests give one that fails on purpose).
    """

    run: RunSpec
    run_dir: Path
    log_dir: Path
    epochs: int
    train: dict[str, Any]
    evaluate: dict[str, Any] | None
    eval_envs: tuple[str, ...]
    threads: int
    eval_checkpoints: tuple[str, ...] = ()
    train_workers: int = 0
    eval_workers: int = 0
    retry_failed: bool = False
    job: Callable[["Call"], int] | None = None


@dataclass(frozen=True)
class Call:
    """One call of the trainer or the evaluator that a run's process makes (picklable).

    ``kind`` is ``train`` (new runs of one cell, stacked when there are several:
    :func:`imanet_sumo.train.train_runs`), ``resume`` (stopped runs:
    :func:`imanet_sumo.train.resume_seeds`) or ``evaluate`` (one run on ``env_id``).
    """

    kind: str
    run_dirs: tuple[Path, ...]
    seeds: tuple[int, ...]
    env_id: str
    agent: str = ""
    overrides: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        """The call as Python, for logs and ``failed.json``."""
        if self.kind == "evaluate":
            name, args = "evaluate", [repr(str(self.run_dirs[0])), f"env_id={self.env_id!r}"]
        elif self.kind == "resume":
            name, args = "resume_seeds", [repr([str(d) for d in self.run_dirs])]
        else:
            name, args = "train_runs", [repr(self.env_id), repr(self.agent), f"seeds={list(self.seeds)}",
                                        f"run_dirs={[str(d) for d in self.run_dirs]!r}", f"overrides={self.overrides!r}"]
        return f"{name}({', '.join(args + [f'{k}={v!r}' for k, v in self.options.items()])})"


def run_call(call: Call) -> int:
    """Make ``call`` in this process; 0 if every run of it finished, else 1 (each failure on stderr)."""
    if call.kind == "evaluate":
        from imanet_sumo.evaluate import evaluate

        evaluate(call.run_dirs[0], env_id=call.env_id, **call.options)
        return 0
    from imanet_sumo import train as trainer

    options = dict(call.options)
    if call.kind == "resume":
        failed = trainer.resume_seeds(list(call.run_dirs), progress=False, **options).failed
    else:
        config, model, logger = train_options(options, call.agent)
        failed = trainer.train_runs(call.env_id, call.agent, call.seeds, call.run_dirs, config=config,
                                    model_options=model, overrides=call.overrides, progress=False,
                                    logger=logger).failed
    for run_dir, message in failed.items():
        print(f"failed: {run_dir}: {message}", file=sys.stderr)
    return 1 if failed else 0


@dataclass
class RunOutcome:
    """What became of one run: ``done``, ``skipped``, ``failed``, ``skipped-failed``
    (an earlier failure, not retried) or ``interrupted``; ``split`` (handed back to the
    pool to train in a smaller group, :class:`GroupControl`) never leaves the pool.
    ``seconds`` is the wall time of the groups it ran in, and ``action`` what the sweep
    found it to need first (:func:`run_state`), both over every part of a split."""

    name: str
    status: str
    seconds: float = 0.0
    error: str = ""
    action: str = ""


class _Stopped(Exception):
    """The sweep was told to stop while this run's process was running."""


class _Split(Exception):
    """The pool asked for a stacked group's runs back while they trained (:class:`GroupControl`)."""


class GroupControl:
    """What a running group and the local pool tell each other.

    ``training`` holds the runs the group trains stacked in one process now (empty
    while it waits, evaluates or trains one run). When a worker has nothing left to
    do, the pool asks for them (:meth:`request_split`): the group stops that process
    (which loses at most the epoch in progress; a resume gives the run that never
    stopped) and hands its runs without an outcome back, as outcomes ``split``; the
    pool trains ``parts`` on in groups of their own and the rest in one more. A group
    whose stacked process crashed hands its runs back the same way (:meth:`hand_back`),
    each short run a part, so that they are retried alone side by side, but only while
    ``nothing_queued()``: a part goes to the back of the pool's queue, and a crashed
    cell's retries must not wait behind groups that have not started.
    """

    def __init__(self, nothing_queued: Callable[[], bool] = lambda: True) -> None:
        self.training: tuple[RunPlan, ...] = ()
        self.split = threading.Event()
        self.parts: list[list[RunPlan]] = []
        self.nothing_queued = nothing_queued
        self._lock = threading.Lock()

    def start_training(self, group: Sequence[RunPlan]) -> threading.Event:
        with self._lock:
            self.training = tuple(group)
            return self.split

    def end_training(self) -> None:
        """The process is over: a request that came as it ended normally is void (one that
        stopped it has raised :class:`_Split` by now)."""
        with self._lock:
            self.training = ()
            self.split.clear()

    def request_split(self, parts: list[list[RunPlan]], training: tuple[RunPlan, ...]) -> bool:
        """Ask for ``training``'s runs back, to go on as ``parts``; False if that training has ended."""
        with self._lock:
            if self.training != training or self.split.is_set():
                return False
            self.parts = parts
            self.split.set()
            return True

    def hand_back(self, parts: list[list[RunPlan]]) -> bool:
        """Give the group's runs back to go on as ``parts`` (the group then raises
        :class:`_Split`); False, and nothing given, while other groups wait in the queue."""
        if not self.nothing_queued():
            return False
        with self._lock:
            self.parts = parts
        return True


_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
# A run's process: a fresh interpreter that reads (call, job, sweep pid) from stdin. Not
# multiprocessing's spawn: that re-imports the caller's __main__ (a script without a main
# guard, or stdin) and starts the child in the terminal's process group until it can
# setsid, so a Ctrl-C could kill a run the sweep meant to stop.
_CHILD = "from imanet_sumo.sweep import child_main; child_main()"


def child_env(threads: int) -> dict[str, str]:
    """The environment of a run's process: its thread budget (read by numpy's and torch's
    BLAS when they load, so it is set before the interpreter starts), no progress bar."""
    env = dict(os.environ)
    for var in _THREAD_VARS:
        env[var] = str(threads)
    env["TQDM_DISABLE"] = "1"  # tqdm >= 4.66 reads its defaults from TQDM_* variables
    env["PYTHONUNBUFFERED"] = "1"
    return env


def child_main() -> None:
    """The body of a run's process: make the call it is sent and exit with its status.

    A SIGTERM (the sweep stopping) unwinds the call, so the envs close their SUMO
    processes, and the process then dies of that signal.
    """
    # the sweep's import path first, as spawn does: a job may live in the caller's package
    sys.path[:0] = [entry for entry in pickle.load(sys.stdin.buffer) if entry not in sys.path]
    call, job, parent = pickle.load(sys.stdin.buffer)
    if sys.platform.startswith("linux"):
        import ctypes

        # the kernel sends SIGTERM if the sweep's thread that started us dies, even by SIGKILL
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the sweep died before the line above
            os._exit(128 + signal.SIGTERM)

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, interrupt)
    try:
        code = (job or run_call)(call)
    except KeyboardInterrupt:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        raise
    sys.exit(code)


def _run_process(call: Call, log_base: Path, threads: int, job, stop: threading.Event | None,
                 split: threading.Event | None = None) -> tuple[int, str]:
    """Make ``call`` in a process of its own; return (exit code, this attempt's stderr tail).

    Polls ``stop``; when it is set, the process's session gets SIGTERM (SIGKILL
    after a grace period) and :class:`_Stopped` is raised. ``split`` likewise, with
    :class:`_Split`.
    """
    log_base.parent.mkdir(parents=True, exist_ok=True)
    err_path = log_base.with_name(log_base.name + ".stderr")
    header = f"=== {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {call.describe()}\n"
    message = pickle.dumps(sys.path) + pickle.dumps((call, job, os.getpid()))
    with open(log_base.with_name(log_base.name + ".stdout"), "a") as out, open(err_path, "a") as err:
        out.write(header)
        err.write(header)
        out.flush()
        err.flush()
        offset = err.tell()
        # its own session: a stop reaches SUMO's worker processes too, a terminal's Ctrl-C does not
        proc = subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE, stdout=out, stderr=err,
                                env=child_env(threads), start_new_session=True)
        try:
            proc.stdin.write(message)
            proc.stdin.close()
            while True:
                try:
                    rc = proc.wait(timeout=0.2)
                    break
                except subprocess.TimeoutExpired:
                    if stop is not None and stop.is_set():
                        raise _Stopped() from None
                    if split is not None and split.is_set():
                        raise _Split() from None
            if rc != 0 and stop is not None and stop.is_set():
                raise _Stopped()  # it died of the stop, not of itself
        except BaseException:
            _kill(proc)
            raise
    with open(err_path, errors="replace") as fh:
        fh.seek(offset)
        tail = "".join(fh.readlines()[-_STDERR_TAIL_LINES:])
    return rc, tail


def _kill(proc: subprocess.Popen) -> None:
    """SIGTERM the run's session, SIGKILL what is still there after a grace."""
    for sig, grace in ((signal.SIGTERM, _KILL_GRACE_S), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            continue
        try:  # the leader is gone; make sure nothing else of its session survives it
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        return


def _record_failure(run_dir: Path, call: Call | None, code: int | None, tail: str, message: str) -> None:
    record = {
        "call": call.describe() if call is not None else "",
        "exit_code": code,
        "error": message,
        "stderr_tail": tail,
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    runs.atomic_write_text(run_dir / "failed.json", json.dumps(record, indent=2) + "\n")


def execute_run(plan: RunPlan, stop: threading.Event | None = None) -> RunOutcome:
    """Bring one run to its finished state: train (fresh or resumed), then evaluate.

    A process that fails (non-zero exit, or a trainer that ends short of its epochs)
    leaves ``failed.json`` in the run folder; nothing is raised, so a sweep goes on.
    A stop request (``stop`` set, or KeyboardInterrupt) kills the run's processes
    and gives ``interrupted``; the run keeps its last checkpoint for a rerun.
    """
    return execute_group([plan], stop)[0]


def execute_group(plans: Sequence[RunPlan], stop: threading.Event | None = None,
                  control: GroupControl | None = None) -> list[RunOutcome]:
    """:func:`execute_run` for the runs of one cell (one env, override set and agent; several seeds).

    The runs that need training train in one process, stacked (a ``train`` call
    for new runs, a ``resume`` call for stopped ones), which is each run's solo
    result in less time; then each is evaluated in a process of its own. If the
    group's process fails (a crashed env takes the whole group), the runs it
    left short are trained again one process each, from their checkpoints, so
    that only the run that really fails gets a ``failed.json``. Outcomes come in
    the order of ``plans``. With ``control``, the pool may ask for the runs of a
    stacked training back (:class:`GroupControl`), and the retries of a crashed
    group go back to the pool, to run side by side, when no other group is queued.
    """
    start = time.monotonic()
    outcomes: dict[str, RunOutcome] = {}
    actions: dict[str, str] = {}
    fresh: list[RunPlan] = []
    stopped: list[RunPlan] = []
    ready: list[RunPlan] = []
    try:
        for plan in plans:
            name, run_dir = plan.run.name, plan.run_dir
            try:
                check_run_folder(run_dir, plan.run, plan.train)
                state = run_state(run_dir, plan.epochs, plan.eval_envs, plan.evaluate, plan.eval_checkpoints)
                if state == "failed":
                    if not plan.retry_failed:
                        outcomes[name] = RunOutcome(name, "skipped-failed", error=_failure_message(run_dir),
                                                    action="failed")
                        continue
                    (run_dir / "failed.json").unlink()
                    state = run_state(run_dir, plan.epochs, plan.eval_envs, plan.evaluate, plan.eval_checkpoints)
            except (ValueError, OSError, RuntimeError) as err:
                # a folder we must not touch, a disk error: the sweep reports it and goes on
                outcomes[name] = RunOutcome(name, "failed", time.monotonic() - start, str(err))
                continue
            actions[name] = state
            if state == "done":
                outcomes[name] = RunOutcome(name, "skipped", action="done")
            elif state == "resume":
                stopped.append(plan)
            elif state in ("new", "restart"):
                if state == "restart":
                    # stopped before its config was written; the trainer takes an empty
                    # folder and refuses one with files (reported as a failure)
                    _remove_empty_dirs(run_dir)
                try:
                    runs.check_new_run_dir(run_dir)  # one foreign file must not fail its cell's other seeds
                except FileExistsError as err:
                    _record_failure(run_dir, None, None, "", str(err))
                    outcomes[name] = RunOutcome(name, "failed", time.monotonic() - start, str(err), state)
                    continue
                run_dir.parent.mkdir(parents=True, exist_ok=True)
                fresh.append(plan)
            else:
                ready.append(plan)
        for group in (fresh, stopped):
            if not group:
                continue
            call = _training_call(group)
            split = control.start_training(group) if control is not None and len(group) > 1 else None
            try:
                rc, tail = _run_process(call, _log_base(group, "train"), group[0].threads, group[0].job, stop, split)
            finally:
                if split is not None:
                    control.end_training()
            short = [plan for plan in group if _trained_epochs(plan) < plan.epochs]
            if rc != 0 and len(short) > 1 and control is not None and control.hand_back([[p] for p in short]):
                raise _Split
            if rc != 0 and len(group) > 1:
                for plan in short:  # alone now: a failure names its own run
                    solo = _training_call([plan])
                    rc_solo, tail_solo = _run_process(solo, _log_base([plan], "train"), plan.threads, plan.job, stop)
                    if _trained_epochs(plan) < plan.epochs:
                        _fail_short(plan, solo, rc_solo, tail_solo, outcomes, start, actions)
                short = []
            for plan in group:
                if _trained_epochs(plan) >= plan.epochs:
                    ready.append(plan)
                elif plan in short:
                    _fail_short(plan, call, rc, tail, outcomes, start, actions)
        for plan in sorted(ready, key=plans.index):
            outcomes[plan.run.name] = _evaluate(plan, stop, start, actions[plan.run.name])
    except _Split:
        for plan in plans:  # back to the pool, each to go on where it stands
            outcomes.setdefault(plan.run.name, RunOutcome(plan.run.name, "split", time.monotonic() - start,
                                                          action=actions.get(plan.run.name, "")))
    except (_Stopped, KeyboardInterrupt):
        for plan in plans:
            outcomes.setdefault(plan.run.name, RunOutcome(plan.run.name, "interrupted", time.monotonic() - start))
    except (ValueError, OSError, RuntimeError) as err:
        for plan in plans:
            outcomes.setdefault(plan.run.name, RunOutcome(plan.run.name, "failed", time.monotonic() - start,
                                                          str(err)))
    return [outcomes[plan.run.name] for plan in plans]


def _training_call(plans: Sequence[RunPlan]) -> Call:
    """Train the runs of one cell: new ones from scratch, stopped ones (with a config) resumed."""
    first = plans[0]
    seeds, run_dirs = tuple(p.run.seed for p in plans), tuple(p.run_dir for p in plans)
    if (first.run_dir / "config.json").exists():
        # a resume keeps the run's saved settings; only these may be given again
        again = {k: v for k, v in first.train.items() if k == "logger"}
        return Call("resume", run_dirs, seeds, first.run.env_id, first.run.agent,
                    options={"epochs": first.epochs, **again})
    return Call("train", run_dirs, seeds, first.run.env_id, first.run.agent, dict(first.run.overrides),
                {**first.train, "threads": first.threads})


def _trained_epochs(plan: RunPlan) -> int:
    """The epochs a run has whole: both in progress.csv and in its last checkpoint."""
    return min(progress_epochs(plan.run_dir), runs.checkpoint_epoch(plan.run_dir))


def _exit_message(what: str, rc: int) -> str:
    if rc < 0:
        return f"{what} process died of signal {-rc} ({signal.Signals(-rc).name})"
    return f"{what} exited with code {rc}"


def _fail_short(plan: RunPlan, call: Call, rc: int, tail: str, outcomes: dict, start: float, actions: dict) -> None:
    """Record that ``plan``'s training ended short of its epochs (``failed.json`` and its outcome)."""
    msg = _exit_message("train", rc) if rc else \
        f"train exited 0 but the run has {_trained_epochs(plan)} of {plan.epochs} epochs"
    _record_failure(plan.run_dir, call, rc, tail, msg)
    outcomes[plan.run.name] = RunOutcome(plan.run.name, "failed", time.monotonic() - start, msg,
                                         actions[plan.run.name])


def _log_base(plans: Sequence[RunPlan], what: str) -> Path:
    """``logs/<run>.<what>`` for one run; ``logs/<cell>/seeds-0-1-2.<what>`` for a stacked group."""
    if len(plans) == 1:
        return plans[0].log_dir / f"{plans[0].run.name}.{what}"
    cell = plans[0].run.name.rsplit("/", 1)[0]
    seeds = "-".join(str(p.run.seed) for p in plans)
    if len(seeds) > 60:  # a file name has at most 255 bytes
        seeds = f"{plans[0].run.seed}-to-{plans[-1].run.seed}-{len(plans)}-{hashlib.sha1(seeds.encode()).hexdigest()[:8]}"
    return plans[0].log_dir / cell / f"seeds-{seeds}.{what}"


def _evaluate(plan: RunPlan, stop, start: float, action: str) -> RunOutcome:
    """Evaluate a trained run on each of its eval envs, of each of its checkpoints (those
    without an evaluation of that checkpoint now)."""
    run_dir, name = plan.run_dir, plan.run.name
    for eval_env, options in ((e, o) for e in plan.eval_envs
                              for o in evaluation_options(plan.evaluate, plan.eval_checkpoints)):
        if evaluation_is_current(run_dir, eval_env, options):
            continue
        call = Call("evaluate", (run_dir,), (plan.run.seed,), eval_env, options=options)
        log_name = f"evaluate-{eval_env}" + ("-last" if options.get("checkpoint") == "last" else "")
        rc, tail = _run_process(call, _log_base([plan], log_name), plan.threads, plan.job, stop)
        if rc != 0 or not evaluation_is_current(run_dir, eval_env, options):
            what = f"evaluate on {eval_env}" + (f" ({options['checkpoint']} checkpoint)" if plan.eval_checkpoints else "")
            msg = f"{_exit_message(what, rc)}" + ("" if rc else " without summary.json")
            _record_failure(run_dir, call, rc, tail, msg)
            return RunOutcome(name, "failed", time.monotonic() - start, msg, action)
    return RunOutcome(name, "done", time.monotonic() - start, action=action)


def group_plans(plans: Sequence[RunPlan], stack: bool, workers: int = 1) -> list[list[RunPlan]]:
    """The plans of each cell (env, override set, agent or variant) together, in order of first appearance;
    one plan per group when ``stack`` is off.

    With fewer cells than ``workers``, the largest groups are halved (seeds in
    order) until every worker has one, or every group is one run: a worker
    left idle costs more than the stacking saves.
    """
    if not stack:
        return [[plan] for plan in plans]
    cells: dict[str, list[RunPlan]] = {}
    for plan in plans:
        cells.setdefault(plan.run.name.rsplit("/", 1)[0], []).append(plan)
    groups = list(cells.values())
    while len(groups) < workers and any(len(g) > 1 for g in groups):
        largest = max(range(len(groups)), key=lambda i: len(groups[i]))
        group = groups[largest]
        half = (len(group) + 1) // 2
        groups[largest:largest + 1] = [group[:half], group[half:]]
    return groups


def work_groups(plans: Sequence[RunPlan], stack: bool, workers: int = 1) -> list[list[RunPlan]]:
    """:func:`group_plans` for a sweep run: the finished runs in groups of their own, first
    (each is skipped in a moment, so it holds a worker for no longer), and only the runs
    with work left split to fill the ``workers``, so that a rerun whose cell has some
    seeds done shares the others out."""
    work = [has_work(plan) for plan in plans]
    finished = [plan for plan, has in zip(plans, work) if not has]
    pending = [plan for plan, has in zip(plans, work) if has]
    return group_plans(finished, stack) + group_plans(pending, stack, workers)


def has_work(plan: RunPlan) -> bool:
    """Whether running ``plan`` trains or evaluates (not a finished run, nor a failed one it skips)."""
    try:
        state = run_state(plan.run_dir, plan.epochs, plan.eval_envs, plan.evaluate, plan.eval_checkpoints)
    except (ValueError, OSError, RuntimeError):
        return True  # execute_group reports it
    return not (state == "done" or state == "failed" and not plan.retry_failed)


def group_cpus(group: Sequence[RunPlan]) -> int:
    """The cores a group uses at most: its threads, plus the SUMO worker processes of its
    training (one process and batch core for all its seeds, so they add up) or of one
    evaluation (one run at a time), whichever is more."""
    return group[0].threads + max(sum(p.train_workers for p in group), max(p.eval_workers for p in group))


def _failure_message(run_dir: Path) -> str:
    try:
        return json.loads((run_dir / "failed.json").read_text()).get("error", "failed")
    except (OSError, json.JSONDecodeError):
        return "failed (unreadable failed.json)"


# ---------------------------------------------------------------------- backends


def default_workers() -> int:
    """Runs side by side on the local backend: one per core."""
    return max(1, os.cpu_count() or 1)


def threads_per_run(workers: int, cpus: int | None = None) -> int:
    """CPU threads each run may use so that ``workers`` runs fill, not oversubscribe, the cores."""
    cpus = cpus or os.cpu_count() or 1
    return max(1, cpus // max(1, workers))


Callback = Callable[[RunOutcome], None]


def run_local(groups: Sequence[Sequence[RunPlan]], workers: int, on_done: Callback, stop: threading.Event,
              cores: int | None = None) -> None:
    """Run the groups of :func:`work_groups` on a local pool of ``workers`` slots.

    Each slot is a thread that starts its group's processes (spawned Python calls)
    and waits on them, so a stop (``stop`` set, e.g. by a signal) reaches every
    running process at once. The slots share ``cores`` (default ``workers *
    threads``): a group that declares more than its share (SUMO worker processes)
    waits until they are free.

    When a slot has no group left to take while another trains several seeds
    stacked with two epochs or more to go, that group hands them back and they go
    on split into smaller groups, up to one more than the idle slots, as many as
    fit the free cores (:func:`ask_for_a_split`): five seeds on two workers train
    as 3 + 2, then the three as 2 + 1 once the two are done, and so on. Each run's
    numbers are the same in any group.
    ``on_done`` gets each run's outcome, also those of runs a stop interrupted.
    """
    capacity = cores or workers * max((g[0].threads for g in groups), default=1)
    free = [capacity]
    cores = threading.Condition()

    def job(group: Sequence[RunPlan], control: GroupControl) -> list[RunOutcome]:
        need = min(group_cpus(group), capacity)
        with cores:
            cores.wait_for(lambda: free[0] >= need or stop.is_set())
            if stop.is_set():
                return [RunOutcome(plan.run.name, "interrupted") for plan in group]
            free[0] -= need
        try:
            return execute_group(group, stop, control)
        finally:
            with cores:
                free[0] += need
                cores.notify_all()

    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="sweep-run")
    pending: dict = {}  # future: (group, control)
    before_split: dict[str, RunOutcome] = {}  # a split run's earlier parts, summed

    def whole(outcome: RunOutcome) -> RunOutcome:
        """``outcome`` with the seconds and the first action of the run's earlier parts."""
        earlier = before_split.pop(outcome.name, None)
        if earlier is None:
            return outcome
        return replace(outcome, seconds=earlier.seconds + outcome.seconds, action=earlier.action or outcome.action)

    def submit(group: Sequence[RunPlan]) -> None:
        control = GroupControl(lambda: len(pending) <= workers)  # each slot busy or free, none waiting
        pending[pool.submit(job, group, control)] = (group, control)

    def deliver(fut) -> None:
        group, control = pending[fut]
        back = []
        for plan, outcome in zip(group, fut.result()):
            if outcome.status == "split":
                before_split[outcome.name] = whole(outcome)
                back.append(plan)
            else:
                on_done(whole(outcome))
        if back:
            parts = [[p for p in part if p in back] for part in control.parts]
            rest = [p for p in back if not any(p in part for part in parts)]  # to evaluate, or not started
            for part in [*parts, rest]:
                if part:
                    submit(part)
        del pending[fut]  # only now: a stop in between finds the runs in a group still

    for group in groups:
        submit(group)
    try:
        while pending:
            finished, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                deliver(fut)
            with cores:
                free_cores = free[0]
            ask_for_a_split(list(pending.values()), workers, free_cores, capacity)
    finally:
        # on the way out by an exception (a signal): running runs kill their processes
        stop.set()
        with cores:
            cores.notify_all()
        pool.shutdown(wait=True, cancel_futures=True)
        for fut, (group, _control) in pending.items():
            if fut.done() and not fut.cancelled():
                for outcome in fut.result():
                    # a group handed back as the stop came is left to do, as the stopped ones are
                    on_done(whole(outcome if outcome.status != "split" else
                                  replace(outcome, status="interrupted")))
            else:  # a group still queued (or a part of a split)
                for plan in group:
                    on_done(whole(RunOutcome(plan.run.name, "interrupted")))


def ask_for_a_split(running: Sequence[tuple[Sequence[RunPlan], GroupControl]], workers: int,
                    free_cores: int, capacity: int) -> bool:
    """With fewer groups than ``workers`` (a slot idle) and none already handing its runs back,
    ask the group that trains the most seeds stacked for them; True if one was asked.

    It is asked only with 2 epochs or more to go (a stop loses the epoch in progress and
    a restart costs its setup), and split into as many parts (at most one more than the
    idle slots) as fit the cores it frees and the free ones together (groups with SUMO
    worker processes declare more than a thread each); fewer than 2 is no split.
    """
    idle = workers - len(running)
    if idle < 1 or any(control.split.is_set() for _group, control in running):
        return False
    stacked = [(control, control.training) for _group, control in running]  # read once: the slot may clear it
    stacked = [(control, training) for control, training in stacked if len(training) > 1
               and min(p.epochs - progress_epochs(p.run_dir) for p in training) >= 2]
    if not stacked:
        return False
    control, training = max(stacked, key=lambda item: len(item[1]))
    cores = free_cores + min(group_cpus(training), capacity)
    for count in range(min(len(training), idle + 1), 1, -1):
        parts = group_plans(training, True, count)
        if sum(min(group_cpus(part), capacity) for part in parts) <= cores:
            return control.request_split(parts, training)
    return False


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError(f"the ray backend needs Ray: {RAY_INSTALL_HINT}") from None
    return ray


def _ray_execute(group: Sequence[RunPlan]) -> list[RunOutcome]:
    return execute_group(group, None)


def run_ray(
    groups: Sequence[Sequence[RunPlan]],
    workers: int | None,
    threads: int,
    on_done: Callback,
    stop: threading.Event,
    address: str | None = None,
) -> None:
    """Run the groups of :func:`work_groups` as Ray tasks, each declaring the cores it uses
    (:func:`group_cpus`, at most the largest node's).

    Without ``address`` a local Ray instance with ``workers * threads`` CPUs is
    started (and shut down at the end); with it, the sweep joins that cluster,
    whose scheduler places the runs by their ``num_cpus`` (at most ``workers``
    in flight if given). On a cluster the run folders must be on a filesystem
    every node sees, under the same path, and every node needs imanet-sumo.
    """
    ray = _import_ray()
    own = address is None
    if own:
        ray.init(num_cpus=(workers or default_workers()) * threads, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    else:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    # a task cannot use more cores than one node has (a larger request would wait forever)
    total = max([int(node["Resources"].get("CPU", 0)) for node in ray.nodes() if node.get("Alive")] or [threads])
    remote = ray.remote(max_retries=0)(_ray_execute)
    queue = [list(group) for group in groups]
    limit = workers if workers and not own else len(queue)
    in_flight: dict = {}
    try:
        while queue or in_flight:
            while queue and len(in_flight) < limit:
                group = queue.pop(0)
                in_flight[remote.options(num_cpus=min(group_cpus(group), total)).remote(group)] = group
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.5)
            for ref in ready:
                for outcome in _ray_outcomes(ray, ref, in_flight.pop(ref)):
                    on_done(outcome)
            if stop.is_set():
                raise KeyboardInterrupt
    except BaseException:
        stop.set()
        # a cancelled task gets KeyboardInterrupt, which kills its run's processes
        for ref in in_flight:
            ray.cancel(ref, force=False)
        deadline = time.monotonic() + _KILL_GRACE_S + 5
        while in_flight and time.monotonic() < deadline:
            ready, _ = ray.wait(list(in_flight), num_returns=len(in_flight), timeout=0.5)
            for ref in ready:
                for outcome in _ray_outcomes(ray, ref, in_flight.pop(ref)):
                    on_done(outcome)
        raise
    finally:
        ray.shutdown()


def _ray_outcomes(ray, ref, group: Sequence[RunPlan]) -> list[RunOutcome]:
    try:
        return ray.get(ref)
    except ray.exceptions.TaskCancelledError:
        return [RunOutcome(plan.run.name, "interrupted") for plan in group]
    except ray.exceptions.RayError as err:
        return [RunOutcome(plan.run.name, "failed", error=f"ray task failed: {err}") for plan in group]


# ------------------------------------------------------------------- the whole sweep


@dataclass
class SweepResult:
    """What a sweep did, run by run.

    Attributes:
        outcomes: one per run, in the sweep's run order.
        counts: number of runs per status.
        run_dirs: the folders of the runs that are finished.
    """

    outcomes: list[RunOutcome]
    counts: dict[str, int] = field(default_factory=dict)
    run_dirs: list[Path] = field(default_factory=list)

    def summary(self) -> str:
        """One line: done / skipped / failed (and interrupted, if any)."""
        c = self.counts
        parts = [f"{c.get('done', 0)} done", f"{c.get('skipped', 0)} skipped (finished before)",
                 f"{c.get('failed', 0) + c.get('skipped-failed', 0)} failed"]
        if c.get("skipped-failed"):
            parts[-1] += f" ({c['skipped-failed']} from earlier attempts, not retried; --retry-failed reruns them)"
        if c.get("interrupted"):
            parts.append(f"{c['interrupted']} interrupted")
        return f"{len(self.outcomes)} runs: " + ", ".join(parts)


def run_threads(sweep: Sweep, workers: int) -> int:
    """Threads of each run: the file's ``train.threads``, else cores // workers.

    A run records its thread count in its config; results repeat bit for bit at
    the same count, so a file that pins it gives the same numbers on any pool size.
    """
    return int(sweep.train["threads"]) if "threads" in sweep.train else threads_per_run(workers)


def sumo_workers(sweep: Sweep, run: RunSpec) -> tuple[int, int]:
    """The SUMO worker processes of a run's training and of its largest evaluation: B where
    a SUMO env runs its B envs as workers (``batching = "workers"``), else 0 (a grid env, or
    SUMO's copies in the run's own process)."""
    from imanet_sumo.evaluate import evaluate, standard_overrides
    from imanet_sumo.registry import env_spec
    from imanet_sumo.train import num_envs_for

    def workers(env_id: str, overrides: dict, num_envs) -> int:
        try:
            config = env_spec(env_id).config(**overrides)
        except (ValueError, ImportError):  # the run itself reports it
            return 0
        count = getattr(config, "worker_processes", None)
        return 0 if count is None else count(num_envs(config))

    config = train_options(sweep.train_of(run.entry), run.agent)[0]
    training = workers(run.env_id, run.overrides, lambda c: num_envs_for(config, c.max_steps))
    defaults = {k: v.default for k, v in inspect.signature(evaluate).parameters.items()}
    options = {**defaults, **(sweep.evaluate or {})}
    batch = min(options["num_envs"], options["episodes"])  # what evaluate() steps together
    run_config = {"env_id": run.env_id, "overrides": run.overrides}
    evaluation = max([workers(e, standard_overrides(run_config, e), lambda c: batch)  # the task evaluate plays
                      for e in sweep.eval_envs_of(run)] or [0])
    return training, evaluation


def plan_runs(
    sweep: Sweep,
    threads: int,
    retry_failed: bool = False,
    job: Callable[[Call], int] | None = None,
) -> list[RunPlan]:
    """One :class:`RunPlan` per run of ``sweep``; ``threads`` from :func:`run_threads`.

    ``job`` replaces :func:`run_call` in the runs' processes (a module-level function,
    so that spawn can import it; tests use one that fails on purpose).
    """
    if job is not None:
        try:
            pickle.dumps(job)
        except (pickle.PicklingError, AttributeError, TypeError) as err:
            raise ValueError(f"job={job!r}: a run's process gets it by name, so it must be a module-level "
                             f"function ({err})") from None
    out = sweep.out.resolve()
    return [
        RunPlan(
            run=run, run_dir=out / run.name, log_dir=out / "logs", epochs=sweep.epochs,
            train=sweep.train_of(run.entry), evaluate=None if sweep.evaluate is None else dict(sweep.evaluate),
            eval_envs=sweep.eval_envs_of(run), eval_checkpoints=sweep.eval_checkpoints, threads=threads,
            train_workers=workers[0], eval_workers=workers[1], retry_failed=retry_failed, job=job,
        )
        for run in sweep.runs()
        for workers in [sumo_workers(sweep, run)]
    ]


def write_index(sweep: Sweep, outcomes: Sequence[RunOutcome]) -> Path:
    """Write ``OUT/runs.csv``: every run, its settings, its status and its last training epoch
    (``train_success``, ``train_steps``, ``train_reward``: progress.csv's last row, not an evaluation)."""
    by_name = {o.name: o for o in outcomes}
    rows = []
    for run in sweep.runs():
        run_dir = sweep.out / run.name
        row = {"run": run.name, "env_id": run.env_id, "agent": run.agent, "variant": run.variant, "seed": run.seed,
               "overrides": json.dumps(run.overrides, sort_keys=True),
               "status": by_name[run.name].status if run.name in by_name else "not-run",
               "epochs": progress_epochs(run_dir), "train_success": "", "train_steps": "", "train_reward": "",
               "error": by_name[run.name].error if run.name in by_name else ""}
        progress = runs.read_progress(run_dir)
        if progress:
            row.update({f"train_{k}": progress[-1].get(k, "") for k in ("success", "steps", "reward")})
        rows.append(row)
    path = sweep.out / "runs.csv"
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["run"])
    writer.writeheader()
    writer.writerows(rows)
    runs.atomic_write_text(path, buf.getvalue())
    return path


def run_sweep(
    sweep: Sweep,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retry_failed: bool = False,
    job: Callable[[Call], int] | None = None,
    progress: bool = True,
    stop: threading.Event | None = None,
) -> SweepResult:
    """Run every unfinished run of ``sweep`` and write ``OUT/runs.csv``.

    Args:
        sweep: from :func:`load_sweep`.
        backend: ``local`` (a process pool on this machine) or ``ray``.
        workers: runs side by side (default: one per core; on a Ray cluster, as
            many as its CPUs take).
        address: a Ray cluster to join (``ray`` only).
        retry_failed: rerun runs that left a ``failed.json``.
        job: the function each run's process calls (:func:`plan_runs`); None is
            :func:`run_call`.
        progress: show a progress bar over runs.
        stop: set it to stop the sweep (signal handlers do).

    Raises:
        KeyboardInterrupt: if stopped; the running runs' processes are killed first.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r}: must be one of {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError("--address joins a Ray cluster: use it with --backend ray")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ValueError(f"workers={workers!r}: must be an integer >= 1")
    if backend == "ray":
        _import_ray()
    pool = workers or default_workers()
    threads = run_threads(sweep, pool)
    plans = plan_runs(sweep, threads, retry_failed, job)
    sweep.out.mkdir(parents=True, exist_ok=True)
    stop = stop or threading.Event()

    from tqdm import tqdm

    bar = tqdm(total=len(plans), desc=sweep.name, unit="run", disable=not progress, dynamic_ncols=True)
    counts: dict[str, int] = {}
    outcomes: list[RunOutcome] = []

    def on_done(outcome: RunOutcome) -> None:
        outcomes.append(outcome)
        counts[outcome.status] = counts.get(outcome.status, 0) + 1
        if outcome.status == "failed":
            bar.write(f"failed: {outcome.name}: {outcome.error}")
        if outcome.status != "interrupted":  # it stays to do on the next run
            bar.update(1)
        bar.set_postfix(done=counts.get("done", 0), skipped=counts.get("skipped", 0),
                        failed=counts.get("failed", 0) + counts.get("skipped-failed", 0))

    groups = work_groups(plans, sweep.stack_seeds, pool)
    try:
        if backend == "local":
            run_local(groups, min(pool, max(1, len(groups))), on_done, stop, cores=pool * threads)
        else:
            run_ray(groups, pool if address is None else workers, threads, on_done, stop, address)
    finally:
        bar.close()
        write_index(sweep, outcomes)
    order = {p.run.name: i for i, p in enumerate(plans)}
    outcomes.sort(key=lambda o: order[o.name])
    result = SweepResult(outcomes, counts)
    result.run_dirs = [sweep.out / o.name for o in outcomes if o.status in ("done", "skipped")]
    return result


def install_stop_handlers(stop: threading.Event) -> Callable[[], None]:
    """Make SIGINT and SIGTERM stop the sweep (main thread only); returns the undo.

    The handler sets ``stop`` and raises KeyboardInterrupt in the main thread, so
    the backend kills its runs' processes on the way out; later signals only wait.
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        if stop.is_set():  # a second signal must not break off the cleanup of the first
            return
        stop.set()
        raise KeyboardInterrupt(f"signal {signum}")

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    def undo() -> None:
        for sig, h in old.items():
            signal.signal(sig, h)

    return undo


def final_frame(run_dirs: Sequence[Path]):
    """One row per finished run (final success, steps, reward), from :mod:`analysis`."""
    from analysis.runs import load_episodes, load_runs, read_runs
    from analysis.tables import final_metrics

    infos = read_runs([str(p) for p in run_dirs])  # once for both loaders
    return final_metrics(load_runs(infos), load_episodes(infos))


def aggregate(sweep: Sweep, run_dirs: Sequence[Path]) -> str:
    """The paper tables over the sweep's finished runs; the full report into ``OUT/report/``.

    Returns the markdown of every paper table that has at least one of this
    sweep's runs in it (what ``imanet-sumo sweep`` prints at the end).
    """
    from analysis import build_report
    from analysis.tables import paper_tables

    if not run_dirs:
        return "(no finished runs: no tables)"
    build_report([str(p) for p in run_dirs], sweep.out / "report")
    texts = []
    for table in paper_tables(final_frame(run_dirs)).values():
        ours = table.cells[(table.cells["source"] == "ours") & (table.cells["n_seeds"] > 0)]
        if not ours.empty:
            texts.append(table.to_markdown())
    return "\n".join(texts) if texts else "(none of the paper tables covers this sweep's envs)"
