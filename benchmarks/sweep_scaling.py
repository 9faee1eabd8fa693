"""Sweep scaling: a fixed small sweep on 1 and 2 workers, and the paper sweeps' wall time.

Part 1 runs the same small sweep (4 runs of ``predator-prey-small``, one thread
each) with 1 worker and with 2, and prints both wall times and the speed-up.

Part 2 trains every (env, agent) of the shipped paper sweeps for a short run
(2 epochs of ``--updates`` updates at the files' batch size, one at a time), takes
its env steps per second from the second epoch's rows of ``progress.csv`` (so
neither process start nor SUMO start counts), and estimates each sweep's wall time on this machine as

    sum over runs (epochs * updates_per_epoch * env steps per update / steps per s)
    / (workers * efficiency)

with ``workers = os.cpu_count()`` and ``efficiency`` the measured speed-up of
part 1 divided by its 2 workers. The early epochs of a policy are the ones that
fail most (long episodes), so this is rather an upper bound for Predator-Prey.
Process start and evaluation are left out.

    .venv/bin/python benchmarks/sweep_scaling.py [--updates 2] [--skip-estimate]
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from pathlib import Path

from imanet_sumo import sweep as sw
from imanet_sumo import sweep_file as sf

REPO = Path(__file__).resolve().parent.parent
SMALL_SWEEP = """
name = "scaling"
out = "{out}"
agents = ["nc", "imanet"]
envs = ["predator-prey-small"]
seeds = [0, 1]

[train]
epochs = 3
updates_per_epoch = 2
batch_size = 200
threads = 1
"""
PAPER_SWEEPS = ("paper-predator-prey", "paper-density", "paper-traffic-junction")


def time_small_sweep(workers: int, tmp: Path) -> float:
    """Wall time of the small sweep with ``workers`` workers (fresh output folder)."""
    path = tmp / f"scaling-{workers}.toml"
    path.write_text(SMALL_SWEEP.format(out=tmp / f"scaling-{workers}"))
    spec = sf.load_sweep(path)
    start = time.perf_counter()
    result = sw.run_sweep(spec, workers=workers, progress=False)
    wall = time.perf_counter() - start
    if result.counts != {"done": len(spec.runs())}:
        raise SystemExit(f"the small sweep did not finish: {result.summary()}")
    return wall


def short_run(env_id: str, entry: str, sweep: sf.Sweep, updates: int, tmp: Path) -> tuple[float, float]:
    """(env steps per second, env steps per update) of a short run as ``sweep`` trains it.

    Two epochs are trained and only the second one is timed, so one-off costs
    (SUMO start, building the network copies) do not count as training speed.
    """
    out = tmp / "throughput" / env_id / entry
    train = {**sweep.train_of(entry), "epochs": 2, "updates_per_epoch": updates, "threads": 1}
    # one run of a sweep, in a process of its own as there
    run = sf.RunSpec(env_id, sweep.agent_of(entry), 0, {}, "seed-0")
    outcome = sw.execute_run(sw.RunPlan(run, out / "seed-0", tmp / "logs" / env_id / entry, 2, train, None, (),
                                        threads=1))
    if outcome.status != "done":
        raise SystemExit(f"the short run of {env_id}/{entry} failed: {outcome.error}")
    out = out / "seed-0"
    with open(out / "progress.csv", newline="") as fh:
        first, second = list(csv.DictReader(fh))[-2:]
    steps = float(second["env_steps"]) - float(first["env_steps"])
    wall = float(second["wall_time"]) - float(first["wall_time"])
    return steps / wall, steps / updates


def fmt_hours(seconds: float) -> str:
    return f"{seconds / 3600:8.1f} h" if seconds >= 3600 else f"{seconds / 60:8.1f} min"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--updates", type=int, default=2, help="updates of the short throughput runs (default: 2)")
    parser.add_argument("--skip-estimate", action="store_true", help="only part 1")
    args = parser.parse_args()
    cpus = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="sweep-scaling-") as tmp_name:
        tmp = Path(tmp_name)
        load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
        print(f"machine: {cpus} CPUs (os.cpu_count), load average before: {load} (other jobs slow both parts)")
        print("part 1: small sweep, 4 runs of predator-prey-small (3 epochs x 2 updates x 200 steps, 1 thread each)")
        walls = {w: time_small_sweep(w, tmp) for w in (1, 2)}
        speedup = walls[1] / walls[2]
        for w, wall in walls.items():
            print(f"  {w} worker{'s' if w > 1 else ' '}: {wall:7.1f} s")
        print(f"  speed-up 1 -> 2 workers: {speedup:.2f}x (efficiency {speedup / 2:.0%}); "
              f"load average now: {os.getloadavg()[0]:.1f}")
        if args.skip_estimate:
            return
        efficiency = min(1.0, speedup / 2)
        print(f"\npart 2: per-run throughput (second of 2 epochs x {args.updates} updates, one run at a time) "
              f"and estimated paper sweep wall time on {cpus} workers")
        print(f"  {'env':24s} {'agent':8s} {'steps/s':>9s} {'steps/upd':>9s} {'one run':>11s}")
        measured: dict[tuple[str, str], float] = {}
        for name in PAPER_SWEEPS:
            spec = sf.load_sweep(REPO / "sweeps" / f"{name}.toml")
            per_run = spec.epochs * int(spec.train.get("updates_per_epoch", 10))
            total = 0.0
            for env_id in spec.envs:
                for agent in spec.agents:
                    if (env_id, agent) not in measured:
                        rate, per_update = short_run(env_id, agent, spec, args.updates, tmp)
                        measured[env_id, agent] = per_run * per_update / rate
                        print(f"  {env_id:24s} {agent:8s} {rate:9.0f} {per_update:9.0f} "
                              f"{fmt_hours(measured[env_id, agent]):>11s}", flush=True)
                    total += measured[env_id, agent] * len(spec.seeds) * len(spec.overrides)
            wall = total / (cpus * efficiency)
            print(f"  => {name}: {len(spec.runs())} runs, {fmt_hours(total).strip()} of run time, "
                  f"about {fmt_hours(wall).strip()} wall on {cpus} workers\n", flush=True)


if __name__ == "__main__":
    main()
