"""Decision steps and agent-steps per second of the SUMO Traffic Junction envs.

For each level and each dynamics (``sumo-junction-*``: one cell per step;
``sumo-kinematic-*``: SUMO's vehicle dynamics), with a random policy (pre-drawn
actions):

1. the env, B = 1 (libsumo in this process), for ``--steps`` decision steps;
2. the *bare loop*: the very same SUMO work, replayed straight into libsumo with
   no env around it (the floor). The env's SUMO calls are recorded on a first,
   untimed run with the same seed and actions (inserts, speed commands, SUMO
   steps with their collision and arrival queries, odometer reads, lane-order
   checks and re-seats, removals, reloads); the bare loop issues exactly those;
3. the ratio env / bare, in the same run.

Then the batched env at ``--batch`` sizes, both ways (``batching="copies"``: one
simulation of B network copies; ``"workers"``: one SUMO per worker process),
and the bare SUMO work of B envs in one simulation of B copies (``--copies``),
the floor of the copies way, with the batched env's ratio to it (easy).

Then ``sumo-intersection`` on a network from netgenerate (or ``--network``): B = 1
against its bare loop (its per-car state reads replayed too), and
batches of copies and of workers.

Then two costs, each as a ratio in the same run: the SSM device (``ssm=True``:
its devices, and the reload at each episode's end that completes its conflict
file) against the same env without it, and a seeded reset that reloads SUMO (what
every seeded reset did before) against one that keeps it running (what it does
now where SUMO draws no random numbers), over whole seeded episodes.

An agent-step is one slot of one running env for one decision step (dead slots
count, as in ``benchmarks/env_throughput.py``).

    .venv/bin/python benchmarks/sumo_throughput.py
    .venv/bin/python benchmarks/sumo_throughput.py --levels easy --steps 1000 --batch 2 4 --dynamics kinematic
    .venv/bin/python benchmarks/sumo_throughput.py --only-intersection [--network NET_FILE]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from imanet_sumo import make_batch_env  # noqa: E402

RECORDED = ("start", "insert", "set_speeds", "advance", "distances", "speeds", "set_previous_speeds", "remove",
            "lane_order", "reseat_out", "reseat_in", "car_states")
FAMILIES = {"cell": "sumo-junction", "kinematic": "sumo-kinematic"}


def _actions(core, steps: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, core.n_actions, (steps, core.num_envs, core.n_agents))


def run_env(core, actions: np.ndarray, seed: int) -> tuple[float, int]:
    """Step ``core`` through ``actions`` (reset unseeded at episode ends); (seconds, agent-steps)."""
    core.reset(seed=seed)
    done = np.zeros(core.num_envs, dtype=bool)
    agent_steps = 0
    start = time.perf_counter()
    for a in actions:
        if done.all():
            core.reset()
            done[:] = False
        agent_steps += int((~done).sum()) * core.n_agents
        done = core.step(a).done
    return time.perf_counter() - start, agent_steps


def record(env_id: str, actions: np.ndarray, seed: int, **overrides) -> tuple[list, list[str], dict]:
    """The SUMO calls the env makes for ``actions``, the SUMO options it started with,
    and the vehicle types it defines on each start."""
    core = make_batch_env(env_id, 1, **overrides)
    sim = core._physics.envs[0].sim
    ops: list = []
    for name in RECORDED:
        method = getattr(sim, name)

        def wrapper(*args, _name=name, _method=method, **kwargs):
            kwargs.pop("color", None)  # a GUI colour changes no SUMO work here
            ops.append((_name, args, kwargs))
            return _method(*args, **kwargs)

        setattr(sim, name, wrapper)
    try:
        run_env(core, actions, seed)
        return ops, sim.options(0), dict(sim._types)
    finally:
        core.close()


def bare_loop(ops: list, options: list[str], prefixes: list[str] | None = None, types: dict | None = None) -> float:
    """Replay recorded SUMO calls straight into libsumo; return the seconds taken.

    ``ops`` holds ``(name, args, kwargs)``; with ``prefixes``, ``(name, args,
    kwargs, b)`` of several envs, and env b's vehicle, route and lane ids are
    prefixed with ``prefixes[b]`` (its copy of the network in one simulation).
    ``types``: vehicle types to create after each start, as the env does.
    """
    import libsumo as ls

    from imanet_sumo.sumo_sim import LANE_CHANGE_MODE, SPEED_MODE, sumo_binary

    veh, sim, lane_api, vtype = ls.vehicle, ls.simulation, ls.lane, ls.vehicletype
    raw_step = getattr(ls, "_libsumo_step", ls.simulationStep)  # as the env: no step listeners
    seed_at = options.index("--seed") + 1
    started = False
    p = ""

    def rn(s: str) -> str:
        return s if not p else (":" + p + s[1:] if s.startswith(":") else p + s)

    start = time.perf_counter()
    for op in ops:
        name, args, kwargs = op[0], op[1], op[2]
        if prefixes is not None:
            p = prefixes[op[3]]
        if name == "start":
            opts = list(options)
            opts[seed_at] = str(args[0])
            if started:
                sim.load(opts)
            else:
                ls.start([sumo_binary(), *opts])
                started = True
            for type_id, (base, accel, decel) in (types or {}).items():
                vtype.copy(base, type_id)
                vtype.setAccel(type_id, accel)
                vtype.setDecel(type_id, decel)
                vtype.setEmergencyDecel(type_id, decel)
        elif name == "insert":
            vid, route, lane, pos = rn(args[0]), rn(args[1]), rn(args[2]), args[3]
            speed = kwargs.get("speed", 0.0)
            veh.add(vid, route, typeID=kwargs.get("type_id", "car"), depart="now", departSpeed="0")
            veh.moveTo(vid, lane, pos)
            veh.setSpeedMode(vid, kwargs.get("speed_mode", SPEED_MODE))
            veh.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            if speed:
                veh.setPreviousSpeed(vid, speed)
            veh.setSpeed(vid, speed)
        elif name == "set_speeds":
            for v, speed in zip(*args):
                veh.setSpeed(rn(v), speed)
        elif name == "advance":
            for _ in range(args[0]):
                raw_step()
                sim.getCollisions()
                sim.getArrivedIDList()
        elif name == "distances":
            for v in args[0]:
                veh.getDistance(rn(v))
        elif name == "speeds":
            for v in args[0]:
                veh.getSpeed(rn(v))
        elif name == "set_previous_speeds":
            for v, speed in zip(*args):
                veh.setPreviousSpeed(rn(v), speed)
        elif name == "remove":
            present = set(veh.getIDList())
            for v in args[0]:
                if rn(v) in present:
                    veh.remove(rn(v))
        elif name == "lane_order":
            lane_api.getLastStepVehicleIDs(rn(args[0]))
        elif name == "reseat_out":
            veh.moveTo(rn(args[0]), rn(args[1]), 0.0)
        elif name == "reseat_in":
            veh.moveTo(rn(args[0]), rn(args[1]), args[2])
        elif name == "car_states":
            for v in args[0]:
                v = rn(v)
                veh.getPosition(v), veh.getAngle(v), veh.getSpeed(v), veh.getLaneID(v), veh.getLanePosition(v)
                veh.getDistance(v)
    elapsed = time.perf_counter() - start
    ls.close()
    return elapsed


def single(env_id: str, steps: int, seed: int, **overrides) -> dict:
    probe = make_batch_env(env_id, 1, **overrides)
    actions = _actions(probe, steps, seed)
    n_agents = probe.n_agents
    probe.close()
    ops, options, types = record(env_id, actions, seed, **overrides)
    core = make_batch_env(env_id, 1, **overrides)
    try:
        env_s, agent_steps = run_env(core, actions, seed)
    finally:
        core.close()
    bare_s = bare_loop(ops, options, types=types)
    return {"env": env_id, "n_agents": n_agents, "env_steps_s": steps / env_s, "env_agent_steps_s": agent_steps / env_s,
            "bare_steps_s": steps / bare_s, "ratio": bare_s / env_s}


def batched(env_id: str, num_envs: int, steps: int, seed: int, batching: str, **overrides) -> dict:
    t0 = time.perf_counter()
    core = make_batch_env(env_id, num_envs, batching=batching, **overrides)
    try:
        actions = _actions(core, steps, seed)
        core.reset(seed=seed)  # start the workers' SUMOs outside the timing
        startup = time.perf_counter() - t0
        secs, agent_steps = run_env(core, actions, seed)
    finally:
        core.close()
    return {"env": env_id, "B": num_envs, "batching": batching, "batch_steps_s": steps / secs,
            "env_steps_s": steps * num_envs / secs, "agent_steps_s": agent_steps / secs, "startup_s": startup}


def copies(env_id: str, num_envs: int, steps: int, seed: int) -> dict:
    """Bare SUMO work of ``num_envs`` envs in ONE simulation of a network with that many copies.

    Each env's calls are recorded as for the bare loop (seeds ``seed + b``); per
    decision step the envs' calls are issued one env after the other, then the
    one simulation takes its SUMO steps once for all of them.
    """
    from imanet_sumo.registry import env_spec
    from imanet_sumo.sumo_junction import physics_spec
    from networks.cache import copies_network, copy_prefix

    # The very network files the batched env runs on, so floor and env do the same SUMO work.
    spec = physics_spec(env_spec(env_id).config())
    net, rou, _ = copies_network(spec.level, spec.net_file, spec.route_file, spec.cells_file, num_envs)
    prefixes = [copy_prefix(b) for b in range(num_envs)]

    per_step = []  # per env: its calls, cut into decision steps (each ends with "advance")
    for b in range(num_envs):
        probe = make_batch_env(env_id, 1)
        actions = _actions(probe, steps, seed + b)
        probe.close()
        ops, options, types = record(env_id, actions, seed + b)
        chunks, chunk = [], []
        for op in ops:
            chunk.append(op)
            if op[0] == "advance":
                chunks.append(chunk)
                chunk = []
        per_step.append(chunks)
    options[options.index("--net-file") + 1] = str(net)
    options[options.index("--route-files") + 1] = str(rou)
    merged = [("start", (seed,), {}, 0)]
    n_steps = min(len(c) for c in per_step)
    for t in range(n_steps):
        for b, chunks in enumerate(per_step):
            merged += [(name, args, kw, b) for name, args, kw in chunks[t] if name not in ("start", "advance")]
        merged.append(("advance", chunks[t][-1][1], {}, 0))
    secs = bare_loop(merged, options, prefixes, types)
    return {"env": env_id, "B": num_envs, "copies_bare_batch_steps_s": n_steps / secs}


def seeded_episodes(env_id: str, episodes: int, seed: int, reload: bool, **overrides) -> float:
    """Seconds for ``episodes`` whole episodes, each after a seeded reset (as training and
    evaluation play them); ``reload`` forces SUMO to reload on each seeded reset."""
    import imanet_sumo.sumo_physics as physics

    core = make_batch_env(env_id, 1, **overrides)
    actions = _actions(core, core.max_steps, seed)
    original = physics.prepare_sim
    if reload:  # what every seeded reset did before: reload, whatever SUMO draws
        def forced(sim, seed_, fresh, vehicles):
            physics.start_sim(sim, seed_)
        physics.prepare_sim = forced
    try:
        core.reset(seed=seed)  # start SUMO outside the timing
        start = time.perf_counter()
        for ep in range(episodes):
            core.reset(seed=seed + ep)
            for a in actions:
                core.step(a)
        return time.perf_counter() - start
    finally:
        physics.prepare_sim = original
        core.close()


def netgenerate_network(folder: Path) -> Path:
    """A random network from the wheel's netgenerate (3 priority junctions, 1 lane per road)."""
    import subprocess

    from imanet_sumo.sumo_sim import sumo_home

    out = folder / "rand.net.xml"
    subprocess.run([os.path.join(sumo_home(), "bin", "netgenerate"), "--rand", "--rand.iterations", "6",
                    "--rand.max-distance", "110", "--rand.min-distance", "60", "--seed", "11", "-L", "1",
                    "--no-turnarounds", "true", "-o", str(out)], check=True, capture_output=True,
                   env={**os.environ, "SUMO_HOME": sumo_home()})
    return out


def intersection(net_file: str, steps: int, seed: int, batch: list[int]) -> None:
    """``sumo-intersection`` on ``net_file``: B = 1 against its bare loop, then batches both ways."""
    kw = {"net_file": net_file, "p_arrive": 0.12, "n_max": 8}
    print(f"\nsumo-intersection on {net_file} (p_arrive 0.12, N_max 8, random policy)")
    print(f"{'env':<22} {'env steps/s':>12} {'agent-steps/s':>14} {'bare steps/s':>13} {'env/bare':>9}")
    r = single("sumo-intersection", steps, seed, **kw)
    print(f"{'B = 1':<22} {r['env_steps_s']:>12.0f} {r['env_agent_steps_s']:>14.0f} {r['bare_steps_s']:>13.0f} "
          f"{r['ratio']:>9.2f}")
    if batch:
        print(f"{'B':>3} {'batching':>9} {'batch steps/s':>14} {'env-steps/s':>12} {'startup s':>10}")
        for b in batch:
            for batching in ("copies", "workers"):
                r = batched("sumo-intersection", b, max(steps // b, 50), seed, batching, **kw)
                print(f"{b:>3} {batching:>9} {r['batch_steps_s']:>14.0f} {r['env_steps_s']:>12.0f} "
                      f"{r['startup_s']:>10.1f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", nargs="+", default=["easy", "medium", "hard"], help="levels to measure")
    parser.add_argument("--steps", type=int, default=2000, help="decision steps per measurement")
    parser.add_argument("--batch", type=int, nargs="*", default=[2, 4], help="batch sizes (worker processes)")
    parser.add_argument("--copies", type=int, nargs="*", default=[2, 4],
                        help="B for the one-simulation-with-B-network-copies floor (easy only)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dynamics", nargs="+", choices=tuple(FAMILIES), default=list(FAMILIES),
                        help="which SUMO envs: cell (sumo-junction-*), kinematic (sumo-kinematic-*)")
    parser.add_argument("--episodes", type=int, default=30, help="seeded episodes for the SSM and reload costs")
    parser.add_argument("--network", metavar="NET_FILE", default=None,
                        help="measure sumo-intersection on this network (default: a netgenerate random one)")
    parser.add_argument("--intersection-batch", type=int, nargs="*", default=[4, 16],
                        help="batch sizes of sumo-intersection (copies and workers)")
    parser.add_argument("--only-intersection", action="store_true", help="measure sumo-intersection only")
    args = parser.parse_args(argv)
    if args.only_intersection:
        args.levels, args.batch, args.copies, args.episodes = [], [], [], 0
    families = [FAMILIES[d] for d in args.dynamics]

    print(f"{'env':<22} {'env steps/s':>12} {'agent-steps/s':>14} {'bare steps/s':>13} {'env/bare':>9}")
    for family in families:
        for level in args.levels:
            r = single(f"{family}-{level}", args.steps, args.seed)
            print(f"{r['env']:<22} {r['env_steps_s']:>12.0f} {r['env_agent_steps_s']:>14.0f} "
                  f"{r['bare_steps_s']:>13.0f} {r['ratio']:>9.2f}")
    copies_env: dict[tuple[str, int], float] = {}  # easy, batching=copies: env-steps/s by (family, B)
    if args.batch:
        print(f"\n{'env':<22} {'B':>3} {'batching':>9} {'batch steps/s':>14} {'env-steps/s':>12} "
              f"{'agent-steps/s':>14} {'startup s':>10}")
        for family in families:
            for level in args.levels:
                for b in args.batch:
                    for batching in ("copies", "workers"):
                        r = batched(f"{family}-{level}", b, max(args.steps // b, 50), args.seed, batching)
                        if level == "easy" and batching == "copies":
                            copies_env[family, b] = r["env_steps_s"]
                        print(f"{r['env']:<22} {b:>3} {batching:>9} {r['batch_steps_s']:>14.0f} "
                              f"{r['env_steps_s']:>12.0f} {r['agent_steps_s']:>14.0f} {r['startup_s']:>10.1f}")
    if args.copies:
        print("\none simulation, B network copies: bare SUMO work only (the floor of batching=copies)")
        print(f"{'env':<22} {'B':>3} {'batch steps/s':>14} {'env-steps/s':>12} {'env/bare':>9}")
        for family in families:
            for b in args.copies:
                r = copies(f"{family}-easy", b, max(args.steps // b, 50), args.seed)
                bare = r["copies_bare_batch_steps_s"] * b
                ratio = f"{copies_env[family, b] / bare:>9.2f}" if (family, b) in copies_env else f"{'-':>9}"
                print(f"{r['env']:<22} {b:>3} {r['copies_bare_batch_steps_s']:>14.0f} {bare:>12.0f} {ratio}")
    if args.episodes:
        print(f"\n{args.episodes} seeded episodes, B = 1: seconds, and the cost as a ratio")
        print(f"{'env':<22} {'no SSM':>8} {'SSM':>8} {'SSM/no':>7} {'kept':>8} {'reload':>8} {'reload/kept':>12}")
        for family in families:
            for level in args.levels:
                env_id = f"{family}-{level}"
                plain = seeded_episodes(env_id, args.episodes, args.seed, reload=False)
                ssm = seeded_episodes(env_id, args.episodes, args.seed, reload=False, ssm=True)
                reload = seeded_episodes(env_id, args.episodes, args.seed, reload=True)
                print(f"{env_id:<22} {plain:>8.2f} {ssm:>8.2f} {ssm / plain:>7.2f} {plain:>8.2f} {reload:>8.2f} "
                      f"{reload / plain:>12.2f}")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        net = args.network or str(netgenerate_network(Path(tmp)))
        intersection(net, args.steps, args.seed, args.intersection_batch)
    return 0


if __name__ == "__main__":
    sys.exit(main())
