"""Training throughput: env steps per second of rollout + update, per agent and env.

Prints, for each agent on grid-junction-easy and predator-prey-medium, the env
steps per second of whole training updates (default batch of 500 env steps) and
the share of the time spent in the env (reset + step), in the model's forward
pass (with action sampling) and in the update (returns, losses, backward,
RMSProp step); ``other`` is the rest (recording the rollout). Single-threaded torch, as training runs by default.

    .venv/bin/python benchmarks/train_throughput.py [--updates 10] [--batch-size 500]
"""

from __future__ import annotations

import argparse
import time

import torch

from imanet_sumo.agents import AGENTS, build_agent
from imanet_sumo.registry import make_batch_env
from imanet_sumo.train import TrainConfig, collect_batch, num_envs_for, resolve_reward_mode, update_losses

ENVS = ("grid-junction-easy", "predator-prey-medium")


def measure(env_id: str, agent: str, updates: int, config: TrainConfig) -> dict[str, float]:
    """Time ``updates`` training updates (after one warm-up update) of ``agent`` on ``env_id``."""
    torch.manual_seed(0)
    probe = make_batch_env(env_id, num_envs=1)
    env = make_batch_env(env_id, num_envs=num_envs_for(config, probe.max_steps))
    model = build_agent(agent, env.obs_dim, env.n_actions)
    optimizer = torch.optim.RMSprop(model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha, eps=config.rmsprop_eps)
    mode = resolve_reward_mode(config.reward_mode, agent)
    timers: dict[str, float] = {}
    steps = 0
    start = 0.0
    for update in range(updates + 1):
        if update == 1:  # the first update warms up allocators and caches
            timers, steps, start = {}, 0, time.perf_counter()
        rollouts = collect_batch(model, env, config, 0, 0, update, timers=timers)
        tick = time.perf_counter()
        loss, _ = update_losses(rollouts, config, mode)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        timers["update"] = timers.get("update", 0.0) + time.perf_counter() - tick
        steps += sum(r.env_steps for r in rollouts)
    total = time.perf_counter() - start
    env.close()
    return {"steps_per_s": steps / total, "env": timers["env"] / total, "forward": timers["forward"] / total,
            "update": timers["update"] / total, "num_envs": env.num_envs, "steps": steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=10, help="timed updates per case (default: 10)")
    parser.add_argument("--batch-size", type=int, default=500, help="env steps per update (default: 500)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = TrainConfig(batch_size=args.batch_size)
    print(f"torch {torch.__version__}, 1 thread, batch {args.batch_size} env steps, {args.updates} updates per case")
    print(f"{'env':<22}{'agent':<9}{'B':>4}{'env steps/s':>13}{'env':>8}{'forward':>9}{'update':>8}{'other':>7}")
    for env_id in ENVS:
        for agent in AGENTS:
            r = measure(env_id, agent, args.updates, config)
            print(f"{env_id:<22}{agent:<9}{r['num_envs']:>4}{r['steps_per_s']:>13.0f}"
                  f"{r['env']:>8.0%}{r['forward']:>9.0%}{r['update']:>8.0%}"
                  f"{1 - r['env'] - r['forward'] - r['update']:>7.0%}")


if __name__ == "__main__":
    main()
