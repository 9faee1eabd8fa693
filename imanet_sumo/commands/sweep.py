"""``imanet-sumo sweep``: run every run of a sweep file, locally or on Ray."""

from __future__ import annotations

import argparse
import threading


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a sweep file (agents x envs x seeds x overrides) on a local pool or on Ray",
        description="Run every run of SWEEP.toml, each in its own process and folder under the "
        "sweep's output folder. A rerun skips finished runs, resumes interrupted ones from their "
        "last checkpoint and skips failed ones (failed.json) unless --retry-failed. "
        "Ctrl-C / SIGTERM stops the running runs, losing at most their unfinished epoch. "
        "On the local backend a worker left with nothing to do takes seeds from a stacked group "
        "still training (which goes on from its checkpoints in smaller groups). "
        "At the end it writes OUT/runs.csv (every run's status and its last training epoch's success, steps and "
        "reward) and OUT/report/ (imanet-sumo report of its runs). "
        "The file format is described in imanet_sumo/sweep_file.py; sweeps/ has the paper's.",
    )
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine; ray: one Ray task per group of runs (default: local)")
    p.add_argument("--workers", type=int, default=None,
                   help="runs side by side (default: one per CPU core; on a Ray cluster, as many as it takes); "
                   "each run gets cores/workers threads unless the file sets train.threads")
    p.add_argument("--address", default=None,
                   help="join this Ray cluster (e.g. 'auto' or 'ray://head:10001'); default: a local Ray instance")
    p.add_argument("--out", default=None, help="output folder (default: the file's 'out')")
    p.add_argument("--quick", action="store_true", help="the file's [quick] scale, for a smoke run")
    p.add_argument("--retry-failed", action="store_true", help="run the runs that failed before again")
    p.add_argument("--dry-run", action="store_true", help="list the settings and the runs and what each would do, run nothing")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from imanet_sumo import sweep as sw
    from imanet_sumo.sweep_file import load_sweep

    if args.workers is not None:
        from gridworld.core import check_int

        check_int("--workers", args.workers, 1)
    spec = load_sweep(args.sweep_file, quick=args.quick, out=args.out)
    if args.dry_run:
        return _dry_run(spec, args)
    stop = threading.Event()
    undo = sw.install_stop_handlers(stop)
    try:
        result = sw.run_sweep(spec, backend=args.backend, workers=args.workers, address=args.address,
                              retry_failed=args.retry_failed, stop=stop)
    finally:
        undo()
    for outcome in result.outcomes:
        if outcome.status in ("failed", "skipped-failed"):
            record = spec.out / outcome.name / "failed.json"  # none for a folder refused before it ran
            print(f"failed: {outcome.name}: {outcome.error}" + (f" (see {record})" if record.exists() else ""))
    print(f"{spec.name}: {result.summary()}; index: {spec.out / 'runs.csv'}")
    print(sw.aggregate(spec, result.run_dirs))
    if result.run_dirs:
        print(f"report: {spec.out / 'report'}")
    return 1 if result.counts.get("failed") or result.counts.get("skipped-failed") else 0


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' * (n != 1)}"


def _settings(table: dict) -> str:
    return ", ".join(f"{key}={value!r}" for key, value in table.items())


def _dry_run(spec, args) -> int:
    from imanet_sumo import sweep as sw

    workers = args.workers or sw.default_workers()
    runs = spec.runs()
    threads = sw.run_threads(spec, workers)
    print(f"{spec.name}: {_count(len(runs), 'run')} into {spec.out} ({args.backend}, {_count(workers, 'worker')}, "
          f"{_count(threads, 'thread')} each, {_count(spec.epochs, 'epoch')})")
    if spec.stack_seeds:
        print("  the seeds of each env x overrides x agent cell train in one process, stacked")
    print(f"  train: {_settings(spec.train)}")
    for entry, table in spec.agent_train.items():
        variant = f" (a variant of {spec.variants[entry]})" if entry in spec.variants else ""
        print(f"  train.{entry}{variant}: {_settings(table)}")
    if spec.evaluate is not None:
        where = ", ".join(spec.eval_envs) or "each run's own env"
        which = ", ".join(spec.eval_checkpoints) or spec.evaluate.get("checkpoint", "best")
        print(f"  evaluate on {where} ({which}): {_settings(spec.evaluate) or 'the defaults'}")
    for run in runs:
        run_dir = spec.out / run.name
        try:  # what the sweep would refuse before it resumes or skips the folder
            sw.check_run_folder(run_dir, run, spec.train_of(run.entry))
        except ValueError as err:
            print(f"  {'refused':8s} {run.name}: {err}")
            continue
        state = sw.run_state(run_dir, spec.epochs, spec.eval_envs_of(run), spec.evaluate, spec.eval_checkpoints)
        if state == "failed" and args.retry_failed:
            state = "retry"
        print(f"  {state:8s} {run.name}")
    if spec.stack_seeds:  # how the runs with work left share the workers (a cell split to fill them)
        groups = [g for g in sw.work_groups(sw.plan_runs(spec, threads, args.retry_failed), True, workers)
                  if sw.has_work(g[0])]
        if groups:
            splits = args.backend == "local" and workers > 1 and any(len(g) > 1 for g in groups)
            later = " (a stacked one splits when a worker goes idle)" if splits else ""
            print(f"  processes, {min(workers, len(groups))} at a time{later}:")
        for group in groups:
            cell = group[0].run.name.rsplit("/", 1)[0]
            seeds = [str(plan.run.seed) for plan in group]
            print(f"    {cell}: {'seeds' if len(seeds) > 1 else 'seed'} {', '.join(seeds)}")
    return 0
