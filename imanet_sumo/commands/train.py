"""``imanet-sumo train``: train an agent on an env into a run folder (or resume one)."""

from __future__ import annotations

import argparse
import typing
from dataclasses import fields

from imanet_sumo.commands.common import add_override_argument, flag, named_as_flags, parse_overrides


def add_parser(subparsers) -> None:
    from imanet_sumo.agents import AGENTS
    from imanet_sumo.agents.imanet import ATTENTIONS
    from imanet_sumo.tensorboard_log import LOGGERS
    from imanet_sumo.train import TrainConfig, field_docs

    p = subparsers.add_parser(
        "train",
        help="train an agent (NC, CommNet, IMANet, IC3Net, TarMAC) on an env (policy gradient with a value baseline)",
        description="Train AGENT on ENV_ID with REINFORCE and a learned value baseline (paper eqs. "
        "13-15). Writes a run folder: config.json, progress.csv (one row per epoch), "
        "checkpoints/last.pt and best.pt. An existing, non-empty folder is never overwritten; "
        "--resume RUN_DIR continues a stopped run.",
    )
    p.add_argument("--env", dest="env_id", metavar="ENV_ID", help="an env id from 'imanet-sumo envs' (required unless --resume)")
    p.add_argument("--agent", choices=tuple(AGENTS), help="agent model (required unless --resume)")
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, default=None, help="run seed: weights, env seeds and action sampling "
                       "(default: 0)")
    seeds.add_argument("--seeds", metavar="LIST", type=parse_seeds, help="train one run per seed in this process, "
                       "stacked into one model (faster per core; each run is the one its seed gives alone): e.g. "
                       "0-4 or 0,2,7")
    p.add_argument("--out", metavar="DIR", help="run folder (default: runs/ENV_ID/AGENT/seed-SEED); with --seeds, the "
                   "folder that holds AGENT/seed-SEED for each seed, or a path with {seed} in it, e.g. runs/x/seed-{seed}")
    p.add_argument("--resume", metavar="RUN_DIR", nargs="+", help="continue these stopped runs with their saved "
                   "configs (of the training options only --epochs may change them); runs that differ only in the seed are stacked")
    p.add_argument("--hidden-size", type=int, default=None, help="encoder and LSTM width H (default: 128)")
    p.add_argument("--scale-scores", action="store_true", help="IMANet only: divide attention scores by sqrt(H)")
    p.add_argument("--attention", choices=ATTENTIONS, default=None, help="IMANet only: dot (the paper's inner "
                   "product of hidden states, default), uniform (the same weight for every other live agent) or qk "
                   "(learned query and key maps that start as the identity)")
    p.add_argument("--comm-rounds", type=int, default=None, help="IMANet, CommNet, IC3Net and TarMAC: "
                   "communication rounds per step, each formed from the previous round's hidden states (default: 1)")
    p.add_argument("--key-size", type=int, default=None, help="TarMAC only: width d_k of its signatures and "
                   "queries (default: 16)")
    p.add_argument("--value-size", type=int, default=None, help="TarMAC only: width d_v of its messages "
                   "(default: 32)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--logger", choices=LOGGERS, default="csv", help="csv: progress.csv only (default); "
                   "tensorboard: also each epoch's row as TensorBoard scalars in RUN_DIR/tensorboard/ "
                   "(needs pip install 'imanet-sumo[tensorboard]')")
    # One flag per TrainConfig field, typed by the field's (resolved) annotation, with its help.
    docs, hints = field_docs(TrainConfig), typing.get_type_hints(TrainConfig)
    group = p.add_argument_group("training hyper-parameters")
    for f in fields(TrainConfig):
        kind = hints[f.name]
        text = f"{docs[f.name]} (default: {f.default})"
        if kind is bool:
            group.add_argument(flag(f.name), action=argparse.BooleanOptionalAction, default=None, help=text)
        else:
            group.add_argument(flag(f.name), type=kind, choices=f.metadata.get("choices"), default=None, help=text)
    add_override_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from imanet_sumo.cli import UsageError
    from imanet_sumo.train import TrainConfig, resume, resume_seeds, train, train_seeds

    given = {f.name: getattr(args, f.name) for f in fields(TrainConfig) if getattr(args, f.name) is not None}
    common = dict(progress=not args.no_progress, logger=args.logger)
    if args.resume:
        extra = [flag(k) for k in sorted(given) if k != "epochs"]
        named = {"--env": args.env_id, "--agent": args.agent, "--out": args.out, "--set": args.overrides,
                 "--seed": args.seed, "--seeds": args.seeds, **{flag(key): value for key, value in _model(args).items()}}
        extra += [name for name, value in named.items() if value is not None and value != []]
        if extra:
            raise UsageError(f"--resume continues a run with its saved config, so {', '.join(sorted(extra))} "
                             "cannot be given: of the training options only --epochs may change it (--logger "
                             "and --no-progress may be given too)")
        if "epochs" in given:
            _train_config({"epochs": given["epochs"]})  # a bad --epochs named as typed
        finished = [f for f in (_finished(run_dir, given.get("epochs")) for run_dir in args.resume) if f]
        if len(args.resume) == 1:
            try:
                code = _done([resume(args.resume[0], epochs=given.get("epochs"), **common)])
            except ValueError as err:  # e.g. --epochs below what the run has done
                raise named_as_flags(err, _train_names()) from None
        else:
            result = resume_seeds(args.resume, epochs=given.get("epochs"), **common)
            code = _done(result.run_dirs, result.failed)
        for run_dir, epochs in finished:
            print(f"{run_dir}: already trained its {epochs} epochs, nothing to do; "
                  f"--epochs N (more than {epochs}) trains it on")
        for run_dir in args.resume:
            _note_stale_evaluations(run_dir)
        return code
    if not args.env_id or not args.agent:
        raise UsageError("--env and --agent are required (or --resume RUN_DIR)")
    model = _model(args)
    _check_model_flags(args.agent, model)
    overrides = parse_overrides(args.overrides)
    if given.get("curriculum_p_arrive"):  # whether the env can ramp one, before how the ramp is given
        _check_curriculum_env(args.env_id, overrides, given["curriculum_p_arrive"])
    options = dict(config=_train_config(given), model_options=model, overrides=overrides, **common)
    try:  # train() checks the seed and the model options before SUMO starts; named here as typed
        if args.seeds is None:
            seed = args.seed or 0
            out = args.out.replace("{seed}", str(seed)) if args.out else None  # as with --seeds
            return _done([train(args.env_id, args.agent, seed=seed, out=out, **options)])
        result = train_seeds(args.env_id, args.agent, args.seeds, out=args.out, **options)
    except ValueError as err:
        raise named_as_flags(err, ["seed", *model]) from None
    return _done(result.run_dirs, result.failed)


def _model(args: argparse.Namespace) -> dict:
    """The model options given on the command line (those left out: the model's defaults)."""
    model = {key: getattr(args, key) for key in ("hidden_size", "attention", "comm_rounds", "key_size", "value_size")
             if getattr(args, key) is not None}
    return {**model, "scale_scores": True} if args.scale_scores else model


def _train_names() -> list[str]:
    """The training options (TrainConfig's fields), each set by its flag."""
    from imanet_sumo.train import TrainConfig

    return [f.name for f in fields(TrainConfig)]


def _train_config(given: dict):
    """TrainConfig(**given), with a bad value named by its flag (``--epochs=0``, as typed)."""
    from imanet_sumo.train import TrainConfig

    try:
        return TrainConfig(**given)
    except ValueError as err:
        raise named_as_flags(err, _train_names()) from None


def _check_curriculum_env(env_id: str, overrides: dict, p_arrive: float) -> None:
    """train()'s check that the env has an arrival probability to ramp, run before TrainConfig's own
    checks of the ramp, so that a curriculum on Predator-Prey is refused first for that."""
    from imanet_sumo.registry import env_spec
    from imanet_sumo.train import check_curriculum_env

    spec = env_spec(env_id)  # a bad env or --set is named as train() would
    task = spec.config(**spec.resolved(overrides))
    try:
        check_curriculum_env(env_id, task, p_arrive)
    except ValueError as err:
        raise named_as_flags(err, _train_names()) from None


def _check_model_flags(agent: str, model: dict) -> None:
    """A model option given for an agent without it, named by its flag and the agents that take it
    (its range is the model's own check, which train() runs before the env starts)."""
    from imanet_sumo.agents import AGENTS, model_options
    from imanet_sumo.cli import UsageError

    taken = model_options(agent)  # an unknown agent: its ValueError lists the agents
    for key in model:
        if key not in taken:
            owners = [name for name in AGENTS if key in model_options(name)]
            raise UsageError(f"{flag(key)} is an option of {', '.join(owners)}, not of {agent}")


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,2,7"`` and mixes such as ``"0-2,9"`` too."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            low, dash, high = part.strip().partition("-")
            first, last = int(low), int(high) if dash else int(low)
            if first < 0 or last < first:
                raise ValueError
            seeds.extend(range(first, last + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give seeds as non-negative integers and ranges, e.g. 0-4 or 0,2,7") from None
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: a seed is given more than once")
    return seeds


def _finished(run_dir: str, epochs: int | None = None) -> tuple[str, int] | None:
    """``(run_dir, epochs)`` where a run's last checkpoint is of all its epochs (``epochs``, or
    those its config asks for), else None: a resume with nothing to train."""
    from imanet_sumo import runs

    try:
        epochs = epochs or int(runs.load_config(run_dir)["train"]["epochs"])
        return (run_dir, epochs) if runs.checkpoint_epoch(run_dir, "last") == epochs else None
    except (OSError, ValueError, KeyError, TypeError):
        return None  # resume says what is wrong with the folder


def _note_stale_evaluations(run_dir: str) -> None:
    """Say which evaluations are of a checkpoint that training has since replaced: tables
    would read them as the run's result (a sweep evaluates such a run again by itself)."""
    import json
    from pathlib import Path

    from imanet_sumo import runs

    for which, folder in runs.EVAL_DIRS.items():
        now = None
        for summary_file in sorted((Path(run_dir) / folder).glob(f"*/{runs.SUMMARY_FILE}")):
            try:
                summary = json.loads(summary_file.read_text())
                then = int(summary["checkpoint_epoch"])
            except (OSError, ValueError, KeyError, TypeError):
                continue  # a summary that does not say what it evaluated is taken as it is
            now = runs.checkpoint_epoch(run_dir, which) if now is None else now
            if now and then != now:
                env = f" --env {summary['env_id']}" if isinstance(summary.get("env_id"), str) else ""
                last = " --checkpoint last" if which == "last" else ""
                greedy = " --greedy" if summary.get("greedy") is True else ""
                print(f"note: {summary_file.parent} evaluated the {which} checkpoint of epoch {then}; that "
                      f"checkpoint is of epoch {now} now: imanet-sumo evaluate {run_dir}{env}{last}{greedy} "
                      "with that evaluation's --episodes, --seed and --set (its summary.json records them) "
                      "evaluates it again")


def _outcome(run_dir) -> str:
    """`` (N epochs; training success ...)``: what the run reached, by its progress.csv and the
    epoch of checkpoints/best.pt."""
    from imanet_sumo import runs

    rows = runs.read_progress(run_dir)
    best = runs.checkpoint_epoch(run_dir, "best")
    at_best = [row for row in rows if row.get("epoch") == str(best)]
    try:  # a line for the user only: a progress.csv edited by hand leaves it out rather than fail a finished run
        text = f" ({len(rows)} epochs; training success {float(rows[-1]['success']):.1%} in the last epoch"
        if at_best:
            text += f", best {float(at_best[0]['success']):.1%} at epoch {best}"
    except (IndexError, KeyError, TypeError, ValueError):
        return ""
    return text + ")"


def _done(run_dirs, failed=None) -> int:
    """Print each run folder (and each failure); exit status 1 if any run failed."""
    for run_dir in run_dirs:
        print(f"run folder: {run_dir}{_outcome(run_dir)}")
    for run_dir, message in (failed or {}).items():
        print(f"failed: {run_dir}: {named_as_flags(ValueError(message), _train_names())}")
    return 1 if failed else 0
