"""Training throughput: env steps per CPU second of whole updates, solo and with K seeds stacked.

For each env and agent, times training updates (default batch of 500 env steps
per seed) of one seed alone (the baseline, the same code a solo ``train`` runs)
and of K seeds stacked into one model on one batch of K*B envs (``train --seeds``),
in this process, one after the other. Prints env steps per CPU second
summed over the seeds, the ratio to solo, and the share of the time spent in the
env (reset + step), in the model's forward pass (with action sampling) and in
the update (returns, losses, backward, RMSProp step). Times are CPU seconds of
this process (``time.process_time``), so a busy second core does not skew them.
Single-threaded torch, as training runs by default.

It also prints how fast the model's matrix products run inside training:
the FLOPs of every matmul of a solo update (forward and backward, counted by
torch's FLOP counter) over its time, against a plain ``torch.mm`` of the
LSTM's input shape in the same process, the CPU's practical limit.

    .venv/bin/python benchmarks/train_throughput.py [--updates 6] [--stack 1 2 5] [--envs ...] [--agents ...]

With ``--estimate SWEEP.toml ...`` it instead times every cell (env x agent) of
those sweep files, solo and stacked with the file's seeds, and prints what the
files cost at their full length: core-hours, and hours on ``--cores`` cores
(cells spread over the cores, the way ``imanet-sumo sweep --workers`` does).

    .venv/bin/python benchmarks/train_throughput.py --estimate sweeps/paper-*.toml --cores 2
"""

from __future__ import annotations

import argparse
import time

import torch

from imanet_sumo.agents import AGENTS, build_agent
from imanet_sumo.agents.stacked import stack_agents
from imanet_sumo.registry import make_batch_env
from imanet_sumo.train import TrainConfig, collect_batches, num_envs_for, resolve_reward_mode, update_losses

ENVS = ("grid-junction-easy", "grid-junction-hard", "predator-prey-large", "sumo-junction-hard")


class Case:
    """K seeds of one agent on one env, stacked, with their optimizer: one update at a time."""

    def __init__(self, env_id: str, agent: str, stack: int, config: TrainConfig, device: str = "cpu",
                 model_options: dict | None = None):
        probe = make_batch_env(env_id, num_envs=1)
        max_steps = probe.max_steps
        probe.close()
        self.batch = num_envs_for(config, max_steps)
        self.env = make_batch_env(env_id, num_envs=self.batch * stack)  # the K seeds' envs in one core
        models = []
        for seed in range(stack):
            torch.manual_seed(seed)
            models.append(build_agent(agent, self.env.obs_dim, self.env.n_actions, **(model_options or {})))
        self.model = stack_agents(models).to(device)
        self.optimizer = torch.optim.RMSprop(self.model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha,
                                             eps=config.rmsprop_eps)
        self.config, self.mode, self.stack = config, resolve_reward_mode(config.reward_mode, agent), stack
        self.timers: dict[str, float] = {}
        self.steps = 0
        self.cpu = 0.0
        self.update = 0

    def run_update(self, timed: bool = True) -> None:
        timers: dict[str, float] = {}
        start = time.process_time()
        batches = collect_batches(self.model, self.env, self.config, list(range(self.stack)), [0] * self.stack,
                                  self.update, timers=timers)
        tick = time.process_time()
        losses = [update_losses(b, self.config, self.mode)[0] for b in batches]
        self.optimizer.zero_grad(set_to_none=True)
        sum(losses).backward()
        self.optimizer.step()
        end = time.process_time()
        self.update += 1
        if timed:
            # timers holds wall seconds of env and forward; scale them to this update's CPU time.
            rollout_wall = timers.get("env", 0.0) + timers.get("forward", 0.0)
            share = (tick - start) / rollout_wall if rollout_wall > 0 else 1.0
            for key in ("env", "forward"):
                self.timers[key] = self.timers.get(key, 0.0) + timers.get(key, 0.0) * share
            self.timers["update"] = self.timers.get("update", 0.0) + end - tick
            self.cpu += end - start
            self.steps += sum(ro.env_steps for b in batches for ro in b)

    def close(self) -> None:
        self.env.close()


def matmul_gflops(env_id: str, agent: str, config: TrainConfig) -> tuple[float, float]:
    """(GFLOP/s of the matmuls inside a solo update, GFLOP/s of a plain torch.mm of the LSTM input's shape)."""
    from torch.utils.flop_counter import FlopCounterMode

    case = Case(env_id, agent, 1, config)
    case.run_update(timed=False)
    with FlopCounterMode(display=False) as counter:
        case.run_update(timed=False)
    flops = counter.get_total_flops()
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        case.run_update(timed=False)
    matmul_us = sum(e.self_cpu_time_total for e in prof.key_averages()
                    if e.key in ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::mv", "aten::addmv"))
    rows = case.batch * case.env.n_agents
    width = case.model.lstm.weight_ih.shape[1]
    case.close()
    a, b = torch.randn(rows, width), torch.randn(width, 4 * case.model.hidden_size)
    for _ in range(20):
        a @ b
    start, reps = time.process_time(), 300
    for _ in range(reps):
        a @ b
    plain = 2 * rows * width * b.shape[1] * reps / (time.process_time() - start)
    return flops / (matmul_us * 1e-6) / 1e9, plain / 1e9


def estimate(files: list[str], updates: int, cores: int) -> None:
    """Time each cell of the sweep files (solo and stacked) and print the cost of the files at full length."""
    from imanet_sumo.sweep_file import load_sweep, train_options

    print(f"{'sweep':<24}{'env':<24}{'agent':<9}{'K':>3}{'steps/run':>11}{'solo/s':>9}{'stack/s':>9}"
          f"{'solo h':>9}{'stack h':>9}")
    totals = {"solo": 0.0, "stack": 0.0}
    cells: list[float] = []
    for path in files:
        sweep = load_sweep(path)
        if sweep.overrides != ({},):
            raise SystemExit(f"{path}: override sweeps are not estimated")
        options = {k: v for k, v in sweep.train.items() if k in ("updates_per_epoch", "batch_size", "num_envs")}
        config = TrainConfig(**options)
        k = len(sweep.seeds)
        for env_id in sweep.envs:
            for entry in sweep.agents:
                agent = sweep.agent_of(entry)
                rates, per_update = {}, 0.0
                model = train_options(sweep.train_of(entry), agent)[1]  # e.g. TarMAC's comm_rounds
                for stack in (1, k):
                    case = Case(env_id, agent, stack, config, model_options=model)
                    try:
                        case.run_update(timed=False)
                        for _ in range(updates):
                            case.run_update()
                    finally:
                        case.close()
                    rates[stack] = case.steps / case.cpu
                    per_update = case.steps / (updates * stack)  # a seed's env steps per update
                steps = per_update * config.updates_per_epoch * sweep.epochs
                solo_h, stack_h = k * steps / rates[1] / 3600, k * steps / rates[k] / 3600
                totals["solo"] += solo_h
                totals["stack"] += stack_h
                cells.append(stack_h)
                print(f"{sweep.name:<24}{env_id:<24}{entry:<9}{k:>3}{steps:>11.3g}{rates[1]:>9.0f}{rates[k]:>9.0f}"
                      f"{solo_h:>9.2f}{stack_h:>9.2f}", flush=True)
    # cells to the least loaded core, longest first: what a pool of `cores` workers does at best
    load = [0.0] * cores
    for hours in sorted(cells, reverse=True):
        load[load.index(min(load))] += hours
    print(f"total: {totals['solo']:.1f} core-hours solo, {totals['stack']:.1f} stacked "
          f"({totals['solo'] / totals['stack']:.2f}x); on {cores} cores: {totals['solo'] / cores:.1f} h solo, "
          f"{max(load):.1f} h stacked (longest core)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=6, help="timed updates per case, after one warm-up (default: 6)")
    parser.add_argument("--batch-size", type=int, default=500, help="env steps per update and seed (default: 500)")
    parser.add_argument("--stack", type=int, nargs="+", default=[1, 2, 5], help="K values (default: 1 2 5)")
    parser.add_argument("--envs", nargs="+", default=list(ENVS), help=f"env ids (default: {' '.join(ENVS)})")
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), help="agents (default: all)")
    parser.add_argument("--no-gflops", action="store_true", help="skip the matmul GFLOP/s lines")
    parser.add_argument("--estimate", nargs="+", metavar="SWEEP.toml", help="estimate these sweep files instead")
    parser.add_argument("--cores", type=int, default=2, help="cores for --estimate (default: 2)")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda where a GPU exists: the GPU's figures "
                        "(times are then this process's CPU seconds plus the GPU waits they include)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.estimate:
        estimate(args.estimate, args.updates, args.cores)
        return
    config = TrainConfig(batch_size=args.batch_size)
    print(f"torch {torch.__version__}, 1 thread, batch {args.batch_size} env steps per seed, "
          f"{args.updates} updates per case; env steps per CPU second, summed over the K seeds")
    print(f"{'env':<22}{'agent':<9}{'K':>3}{'B':>4}{'steps/s':>10}{'vs solo':>9}{'env':>7}{'forward':>9}{'update':>8}")
    for env_id in args.envs:
        for agent in args.agents:
            solo = None
            for k in sorted(set([1, *args.stack])):
                # One case at a time: a process holds one libsumo simulation.
                case = Case(env_id, agent, k, config, args.device)
                try:
                    case.run_update(timed=False)  # warm-up: allocators and caches
                    for _ in range(args.updates):
                        case.run_update()
                finally:
                    case.close()
                rate = case.steps / case.cpu
                solo = solo or rate
                t = case.timers
                print(f"{env_id:<22}{agent:<9}{k:>3}{case.batch:>4}{rate:>10.0f}{rate / solo:>8.2f}x"
                      f"{t['env'] / case.cpu:>7.0%}{t['forward'] / case.cpu:>9.0%}{t['update'] / case.cpu:>8.0%}",
                      flush=True)
            if not args.no_gflops and args.device == "cpu":
                inside, plain = matmul_gflops(env_id, agent, config)
                print(f"{'':<31}matmuls in a solo update: {inside:.0f} GFLOP/s; plain torch.mm: {plain:.0f} GFLOP/s "
                      f"({inside / plain:.0%})")


if __name__ == "__main__":
    main()
