"""Agent-steps per second of every grid env with a random policy, at B = 1 and B = 256.

An agent-step is one slot of one running env for one step (dead Traffic Junction
slots count: the trainer processes them too); steps of envs that already finished
and wait for the batch's reset do not count. Single process, one thread. Actions
come from a pre-drawn pool so the policy costs nothing. Each figure is the best of
5 windows of ``--seconds / 5`` (see :func:`measure`).

    .venv/bin/python benchmarks/env_throughput.py --seconds 2 --envs grid-junction-hard
    .venv/bin/python benchmarks/env_throughput.py --profile grid-junction-hard
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
# Run from any folder: the repo root first on the path, ahead of an installed copy.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from imanet_sumo import ENV_IDS, make_batch_env  # noqa: E402

GRID_FAMILIES = ("predator-prey-", "grid-junction-")
BATCH_SIZES = (1, 256)


def measure(env_id: str, num_envs: int, seconds: float, seed: int = 0, windows: int = 5) -> float:
    """Agent-steps per second of ``env_id`` with ``num_envs`` envs, over about ``seconds``.

    The time is cut into ``windows`` equal windows and the best window's rate is
    returned: on a shared machine the other processes only ever slow a window
    down, so the best one is the closest to the env's own speed.
    """
    core = make_batch_env(env_id, num_envs)
    pool = np.random.default_rng(seed).integers(0, core.n_actions, (64, num_envs, core.n_agents))
    core.reset(seed=seed)
    done = np.zeros(num_envs, dtype=bool)
    k, best = 0, 0.0
    for _ in range(windows):
        agent_steps = 0
        start = time.perf_counter()
        while True:
            for _ in range(16):  # check the clock rarely
                if done.all():
                    core.reset()
                    done = np.zeros(num_envs, dtype=bool)
                agent_steps += int((~done).sum()) * core.n_agents
                done = core.step(pool[k % len(pool)]).done
                k += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds / windows:
                break
        best = max(best, agent_steps / elapsed)
    core.close()
    return best


def profile(env_id: str, num_envs: int, seconds: float) -> None:
    """Print the top functions by own time for one env at one batch size."""
    prof = cProfile.Profile()
    prof.runcall(measure, env_id, num_envs, seconds)
    pstats.Stats(prof).sort_stats("tottime").print_stats(15)


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark table (or a profile); see ``--help``."""
    grid_ids = [e for e in ENV_IDS if e.startswith(GRID_FAMILIES)]
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=2.0, help="measuring time per env and batch size")
    parser.add_argument("--envs", nargs="+", default=grid_ids, metavar="ID",
                        help=f"env ids to measure (default: every grid env: {', '.join(grid_ids)})")
    parser.add_argument("--profile", metavar="ID", help="profile this env at B = 256 instead of the table")
    args = parser.parse_args(argv)
    if args.seconds <= 0:
        parser.error(f"--seconds={args.seconds}: must be > 0")
    bad = [e for e in args.envs + ([args.profile] if args.profile else []) if e not in grid_ids]
    if bad:
        parser.error(f"unknown or non-grid env id(s) {', '.join(bad)}; allowed: {', '.join(grid_ids)}")
    if args.profile:
        profile(args.profile, BATCH_SIZES[-1], args.seconds)
        return

    print(f"{'env':<24}{'B=1 agent-steps/s':>20}{'B=256 agent-steps/s':>22}{'ratio':>8}")
    for env_id in args.envs:
        rates = [measure(env_id, b, args.seconds) for b in BATCH_SIZES]
        print(f"{env_id:<24}{rates[0]:>20,.0f}{rates[1]:>22,.0f}{rates[1] / rates[0]:>8.1f}")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
