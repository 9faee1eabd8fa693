"""Memory over long runs: resident set size (RSS) against episodes played.

1. An evaluation's episode loop (``imanet_sumo.evaluate.play_episodes``, the
   code ``imanet-sumo evaluate`` runs) with an IMANet model on
   ``grid-junction-hard``, B = 50: without attention, with attention kept in
   memory (``collect_attention``), and with attention written to ``.npy``
   files batch by batch (what ``evaluate`` does);
2. single SUMO envs (B = 1, random policy, seeded resets as in evaluation) on
   ``sumo-junction-easy``, ``sumo-kinematic-easy`` and ``sumo-intersection``
   (on the easy level's network).

RSS is sampled after every chunk of episodes; the slope of a least-squares
line through the samples after the first chunk (which holds one-off costs:
imports, SUMO's start, the allocator's first arenas) is the growth in MB per
1,000 episodes.

    .venv/bin/python benchmarks/soak.py                       # 10,000 grid, 2,000 SUMO episodes
    .venv/bin/python benchmarks/soak.py --grid 2000 --sumo 400
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from imanet_sumo import make_batch_env  # noqa: E402


def rss_mb(kind: str = "VmRSS") -> float:
    """This process's resident set size in MB (Linux /proc): ``VmRSS`` all of it,
    ``RssAnon`` only the memory no file backs (what the kernel cannot drop)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(kind + ":"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no {kind} in /proc/self/status")


def slope(samples: list[tuple[int, float]]) -> float:
    """MB per 1,000 episodes of a least-squares line through (episodes, MB), first sample left out."""
    pts = np.array(samples[1:], dtype=np.float64)
    if len(pts) < 2:
        return float("nan")
    return float(np.polyfit(pts[:, 0], pts[:, 1], 1)[0] * 1000.0)


def grid_evaluation(episodes: int, chunk: int, record_attention: bool, to_disk: bool = False) -> list[tuple[int, float]]:
    from imanet_sumo.agents import build_agent
    from imanet_sumo.evaluate import play_episodes

    torch.manual_seed(0)
    env = make_batch_env("grid-junction-hard", num_envs=50)
    model = build_agent("imanet", env.obs_dim, env.n_actions, hidden_size=128)
    samples = []
    kept = []  # what evaluate keeps of each chunk: the per-episode metrics (and attention, if recorded)
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for done in range(0, episodes, chunk):
            folder = Path(tmp) / str(done)  # as evaluate: the records of each part in files
            folder.mkdir()
            played = play_episodes(model, env, chunk, seed=done, greedy=False, record_attention=record_attention,
                                   record_to=folder if to_disk else None)
            kept.append(played)
            samples.append((done + chunk, rss_mb()))
    return samples


def sumo_episodes(env_id: str, episodes: int, chunk: int, **overrides) -> list[tuple[int, float]]:
    core = make_batch_env(env_id, 1, **overrides)
    rng = np.random.default_rng(0)
    samples = []
    try:
        for ep in range(episodes):
            core.reset(seed=ep)
            while not core.step(rng.integers(0, 2, (1, core.n_agents))).done[0]:
                pass
            if (ep + 1) % chunk == 0:
                samples.append((ep + 1, rss_mb()))
    finally:
        core.close()
    return samples


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grid", type=int, default=10_000, help="grid evaluation episodes")
    parser.add_argument("--sumo", type=int, default=2_000, help="SUMO episodes per env")
    args = parser.parse_args(argv)
    import networks

    print(f"{'what':<48} {'episodes':>8} {'RSS start':>10} {'RSS end':>8} {'MB/1000 ep':>11}")

    def show(what: str, samples) -> None:
        print(f"{what:<48} {samples[-1][0]:>8} {samples[0][1]:>10.1f} {samples[-1][1]:>8.1f} {slope(samples):>11.2f}")

    if args.grid:
        chunk = max(args.grid // 10, 50)
        show("grid-junction-hard evaluation, no attention", grid_evaluation(args.grid, chunk, False))
        attn = max(args.grid // 10, 50)
        show("grid-junction-hard evaluation, attention in memory", grid_evaluation(attn * 4, attn, True))
        show("grid-junction-hard evaluation, attention to disk", grid_evaluation(attn * 4, attn, True, to_disk=True))
    if args.sumo:
        chunk = max(args.sumo // 8, 25)
        show("sumo-junction-easy, B = 1", sumo_episodes("sumo-junction-easy", args.sumo, chunk))
        show("sumo-kinematic-easy, B = 1", sumo_episodes("sumo-kinematic-easy", args.sumo, chunk))
        show("sumo-intersection (easy level's network), B = 1",
             sumo_episodes("sumo-intersection", args.sumo, chunk, net_file=str(networks.network_files("easy")["net"]),
                           max_steps=20, p_arrive=0.25, n_max=4))
    return 0


if __name__ == "__main__":
    sys.exit(main())
