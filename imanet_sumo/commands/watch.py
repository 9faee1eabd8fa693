"""``imanet-sumo watch``: show a trained policy (or a fixed one) driving the cars.

With ``--gui`` the SUMO Traffic Junction runs through TraCI in ``sumo-gui`` (on a
machine with a screen); without it, each step is printed as a text frame. Each
episode ends with its metrics and its collision events.
"""

from __future__ import annotations

import argparse

from imanet_sumo.commands.common import add_override_argument, parse_overrides


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "watch",
        help="watch a trained policy (or a random/forward one) drive, in sumo-gui or as text",
        description="Play episodes of ENV with the policy of RUN_DIR (its checkpoint) or with a "
        "fixed policy, showing every step: in sumo-gui with --gui (SUMO envs, through TraCI), "
        "else as text frames in the terminal.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="?",
                   help="a run folder written by 'imanet-sumo train' (omit with --policy random/forward)")
    p.add_argument("--env", dest="env_id", metavar="ENV_ID",
                   help="env id to play on (default: the run's own env); e.g. sumo-junction-easy")
    p.add_argument("--policy", choices=("model", "random", "forward"), default="model",
                   help="model: the run's checkpoint (needs RUN_DIR); random / forward: a fixed policy "
                   "(default: model)")
    p.add_argument("--checkpoint", choices=("best", "last"), default="best",
                   help="which checkpoint of RUN_DIR to load (default: best)")
    p.add_argument("--sample", action="store_true",
                   help="sample actions from the policy, as training and evaluate do (default: the most likely "
                   "action, for a replay that is easy to follow)")
    p.add_argument("--episodes", type=int, default=1, help="episodes to play (default: 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (default: 0)")
    p.add_argument("--gui", action="store_true",
                   help="show the simulation in sumo-gui (SUMO envs; uses the TraCI backend)")
    p.add_argument("--delay", type=int, default=100,
                   help="sumo-gui delay between SUMO steps in ms (default: 100)")
    p.add_argument("--quiet", action="store_true", help="print episode metrics only, no frames")
    add_override_argument(p)
    p.set_defaults(func=run)


def _env_overrides(args: argparse.Namespace, env_id: str, run_overrides: dict) -> dict:
    from imanet_sumo.cli import UsageError
    from imanet_sumo.registry import SUMO_FAMILIES, env_spec

    overrides = {**run_overrides, **parse_overrides(args.overrides)}
    if args.gui:
        if env_spec(env_id).family not in SUMO_FAMILIES:
            raise UsageError(f"--gui: {env_id} is not a SUMO env (sumo-junction-*, sumo-kinematic-*, sumo-intersection)")
        overrides["backend"] = "traci"
        overrides["gui"] = True
        extra = overrides.get("sumo_options", "")
        overrides["sumo_options"] = f"{extra} --delay {int(args.delay)}".strip()
    return overrides


def run(args: argparse.Namespace) -> int:
    from imanet_sumo.cli import UsageError
    from imanet_sumo.sumo_sim import SumoError

    try:
        return _watch(args)
    except SumoError as err:  # SUMO that fails to start or crashes: its cause, without a traceback
        raise UsageError(str(err)) from err


def _watch(args: argparse.Namespace) -> int:
    from gridworld.core import check_int
    from imanet_sumo.cli import UsageError
    from imanet_sumo.registry import make_batch_env

    episodes = check_int("--episodes", args.episodes, 1)
    seed = check_int("--seed", args.seed, 0)
    check_int("--delay", args.delay, 0)
    model, run_config = None, {}
    if args.policy == "model":
        if not args.run_dir:
            raise UsageError("RUN_DIR is needed with --policy model (or use --policy random/forward)")
        from imanet_sumo.train import load_model

        model, run_config = load_model(args.run_dir, args.checkpoint)
    if args.run_dir and not run_config and not args.env_id:  # --policy random/forward on the run's own task
        from imanet_sumo.runs import load_config

        run_config = load_config(args.run_dir)
    env_id = args.env_id or run_config.get("env_id")
    if not env_id:
        raise UsageError("--env is needed when no RUN_DIR is given")
    # A policy trained on one version of a task runs on the other: the run's task, as an
    # evaluation plays it (its parameters that env has; its routes only on its own network).
    from imanet_sumo.evaluate import standard_overrides

    given = parse_overrides(args.overrides)
    standard = standard_overrides(run_config, env_id, given) if run_config else {}
    core = make_batch_env(env_id, 1, **_env_overrides(args, env_id, standard))
    try:
        if model is not None and (core.obs_dim, core.n_agents) != (run_config["obs_dim"], run_config["n_agents"]):
            raise ValueError(
                f"{env_id}: observations of {core.obs_dim} values for {core.n_agents} agents, but the run "
                f"{args.run_dir} was trained on {run_config['obs_dim']} for {run_config['n_agents']}"
            )
        from imanet_sumo.rollout import run_episodes

        policy = _policy(args, core, model, seed)
        for k in range(episodes):
            events: list[dict] = []
            frame = None if args.quiet else (lambda: print(core.render_text(0)))
            [metrics] = run_episodes(core, policy, 1, seed + k, before_step=frame,
                                     after_step=lambda res: events.extend(res.infos[0].get("collision_events", [])))
            print(f"episode {k + 1}/{episodes} (seed {seed + k}): "
                  + ", ".join(f"{name} {value:.3g}" for name, value in metrics.items()))
            for e in events:
                place = f"junction {e['junction']}" if e["junction"] else f"lane {e['lane']}"
                print(f"  collision step {e['step']} t={e['sumo_time']:.2f}s (SUMO type {e['type']}) on {place} "
                      f"({e['x']:.1f}, {e['y']:.1f}): car {e['car_a']} ({e['route_a']}) and car {e['car_b']} "
                      f"({e['route_b']})")
    finally:
        core.close()
    return 0


def _policy(args, core, model, seed: int):
    """``policy(obs, alive) -> actions`` for the chosen policy."""
    import numpy as np

    if model is None:
        from imanet_sumo.rollout import make_policy

        return make_policy(args.policy, core, seed)
    import torch

    from imanet_sumo.train import select_actions

    generator = torch.Generator().manual_seed(seed)
    state = {"h": None}

    def policy(obs, alive):
        if state["h"] is None:
            state["h"] = model.initial_state(*alive.shape)
        # no_grad here, not a global switch: a library call must not turn autograd off for its caller.
        with torch.no_grad():
            logits, _, state["h"], _ = model(torch.from_numpy(np.asarray(obs, dtype=np.float32)), state["h"],
                                             torch.from_numpy(np.asarray(alive, dtype=bool)))
        actions = select_actions(logits, not args.sample, generator)
        state["h"] = model.after_actions(state["h"], actions)
        return model.env_actions(actions).numpy().astype(np.int64)

    policy.reset = lambda: state.update(h=None)  # type: ignore[attr-defined]
    return policy
