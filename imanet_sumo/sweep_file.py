"""The sweep file: its format, and :func:`load_sweep`, which reads and checks it.

A sweep file names what to cross and how to train::

    name = "paper-predator-prey"          # optional, default: the file's stem
    out = "runs/paper-predator-prey"      # relative to the current directory (or give --out)
    agents = ["nc", "commnet", "imanet"]
    envs = ["predator-prey-small", "predator-prey-medium"]
    seeds = [0, 1, 2, 3, 4]
    order = "seeds"                       # optional: "envs" (default) or "seeds", see below
    stack_seeds = true                    # optional (default true): a cell's seeds in one process

    [overrides]        # env parameters; a list sweeps its values, a scalar is fixed
    vision = [1, 2]

    [train]            # TrainConfig fields, model options, logger (dashes or underscores)
    epochs = 1000      # required: a run is finished when it has trained them all
    threads = 1        # torch threads per run; default: cores // workers

    [train.imanet]     # optional, one per agent: model options for that agent's runs only,
    attention = "qk"   # over [train]'s (an option the other agents lack goes here)

    [train.tarmac-2]   # a variant: a table with `agent` names a second setting of that
    agent = "tarmac"   # agent, listed in `agents` by the table's name; its runs go to
    comm_rounds = 2    # <env>/tarmac-2/seed-S, beside tarmac's own. It builds on [train]
                       # only, not on [train.tarmac]

    [evaluate]         # optional: evaluate each run after training
    episodes = 100     # imanet_sumo.evaluate.OPTIONS (evaluate's keywords), plus
    envs = ["grid-junction-easy"]   # the env ids to evaluate on (default: the run's), each
                                    # playing the run's task (its overrides that env has)
    checkpoints = ["best", "last"]  # evaluate both, each in its own folder (default: the one
                                    # `checkpoint` names, best)

    [quick]            # what --quick changes, for a smoke run
    seeds = [0]
    train = { epochs = 2 }   # an agent's or variant's table here (imanet = { ... }) adds to
                             # the file's; its value wins over [train]'s for that agent

Runs start in the order env x override set x agent x seed (``order = "envs"``),
or seed x env x override set x agent (``order = "seeds"``): then a sweep stopped
part-way has every agent of its first seeds, pairs to compare, rather than all
seeds of its first agents.

Every value of ``[train]`` and ``[evaluate]`` is checked when the file loads, by
the types and checks of the trainer's own configs (``TrainConfig``, each agent's
model, :func:`imanet_sumo.evaluate.check_options`): a bad one never waits for its run.
So are the ``[quick]`` table (without ``--quick`` too), repeated values, and each
``[evaluate] envs`` entry against the trained envs: one that cannot play the
policy (another action count, or on grid envs another observation size) is refused,
and so are ``[overrides]`` naming a network file that is not there (``*_file``) or a
``net_dir`` without the level's network files, and an arrival curriculum on an env
that has no arrivals to ramp.

Running the loaded :class:`Sweep` is :mod:`imanet_sumo.sweep`.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from imanet_sumo import runs

_TOP_KEYS = ("name", "out", "agents", "envs", "seeds", "order", "stack_seeds", "overrides", "train", "evaluate",
             "quick")
ORDERS = ("envs", "seeds")
_QUICK_KEYS = ("out", "agents", "envs", "seeds", "overrides", "train", "evaluate")
# train/evaluate settings that the sweep sets itself for every run
_RESERVED_TRAIN = ("env", "env_id", "agent", "seed", "seeds", "out", "resume", "set", "overrides", "progress",
                   "no_progress")
_RESERVED_EVAL = ("env", "env_id", "set", "overrides", "run_dir")


# ----------------------------------------------------------------- the sweep file


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    Attributes:
        env_id: the env id it trains on.
        agent: the agent name (the model it trains).
        seed: the training seed.
        overrides: env parameters passed as ``--set KEY=VALUE``.
        name: its folder relative to the sweep's output folder.
        variant: the sweep's name of the agent's variant it is a run of (its
            ``[train.NAME]`` table with ``agent = ...``), "" for the agent itself.
    """

    env_id: str
    agent: str
    seed: int
    overrides: dict[str, Any]
    name: str
    variant: str = ""

    @property
    def entry(self) -> str:
        """Its name in the sweep's ``agents``: the variant's, else the agent's."""
        return self.variant or self.agent


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file (after ``--quick`` is applied).

    Attributes:
        name: the sweep's name (progress bar, messages).
        out: the output folder; each run is a folder below it.
        agents, envs, seeds: the lists crossed; an entry of ``agents`` is an agent's
            name or a variant's (see ``variants``).
        overrides: the env override sets crossed (``[{}]`` for none).
        train: the ``imanet-sumo train`` options of every run, ``epochs`` among them.
        agent_train: entry of ``agents`` -> the model options of its runs only (its
            ``[train.NAME]`` table), over ``train``'s; see :meth:`train_of`.
        variants: variant name -> the agent it trains (a table with ``agent = ...``).
        evaluate: the ``imanet-sumo evaluate`` options, or None for no evaluation.
        eval_envs: env ids to evaluate on; empty means each run's own env.
        eval_checkpoints: the checkpoints each is evaluated of, one evaluation each
            (``eval/`` and ``eval-last/``); empty means ``evaluate``'s own ``checkpoint``.
        source: the file it came from.
        order: ``"envs"`` or ``"seeds"``, the outermost loop of :meth:`runs`.
        stack_seeds: train the seeds of one cell in one process, stacked
            (``train --seeds``: the same runs, faster per core).
    """

    name: str
    out: Path
    agents: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    overrides: tuple[dict[str, Any], ...]
    train: dict[str, Any]
    evaluate: dict[str, Any] | None
    eval_envs: tuple[str, ...] = ()
    eval_checkpoints: tuple[str, ...] = ()
    source: Path | None = None
    order: str = "envs"
    stack_seeds: bool = True
    agent_train: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    variants: dict[str, str] = dataclasses.field(default_factory=dict)

    def train_of(self, entry: str) -> dict[str, Any]:
        """The ``[train]`` options of the runs of ``entry`` (an agent or a variant of
        ``agents``): the shared ones and its own table."""
        return {**self.train, **self.agent_train.get(entry, {})}

    def agent_of(self, entry: str) -> str:
        """The agent an entry of ``agents`` trains: a variant's agent, else the entry itself."""
        return self.variants.get(entry, entry)

    @property
    def epochs(self) -> int:
        """Epochs per run (``train.epochs``)."""
        return int(self.train["epochs"])

    def runs(self) -> list[RunSpec]:
        """The cross product env x override set x agent x seed, in that order, or
        with the seed outermost (``order = "seeds"``)."""
        if self.order == "seeds":
            combos = [(e, o, a, s) for s, e, o, a in itertools.product(self.seeds, self.envs, self.overrides, self.agents)]
        else:
            combos = list(itertools.product(self.envs, self.overrides, self.agents, self.seeds))
        return [RunSpec(env_id, self.agent_of(entry), seed, dict(ov), run_name(env_id, entry, seed, ov),
                        entry if entry in self.variants else "")
                for env_id, ov, entry, seed in combos]

    def eval_envs_of(self, run: RunSpec) -> tuple[str, ...]:
        """The env ids ``run`` is evaluated on (none if evaluation is off)."""
        if self.evaluate is None:
            return ()
        return self.eval_envs or (run.env_id,)


def run_name(env_id: str, entry: str, seed: int, overrides: dict[str, Any]) -> str:
    """The folder of a run relative to the sweep's output: ``env[+tag]/entry/seed-S``, where
    ``entry`` is the agent's name or a variant's."""
    return f"{env_id}{runs.override_tag(overrides)}/{runs.agent_seed_folder(entry, seed)}"


def known_agents() -> tuple[str, ...] | None:
    """The agent names the trainer knows (its registry dict); None without the agents package."""
    try:
        from imanet_sumo.agents import AGENTS
    except ImportError:
        return None
    return tuple(AGENTS)


def _fail(source: str, msg: str) -> None:
    raise ValueError(f"{source}: {msg}")


def _check_keys(source: str, table: dict, allowed: Iterable[str], where: str) -> None:
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            _fail(source, f"unknown key {key!r} in {where}; allowed: {', '.join(allowed)}")


def _str_list(source: str, value: Any, key: str, allowed: Sequence[str] | None) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        _fail(source, f"{key} = {value!r}: must be a non-empty list of strings")
    if len(set(value)) != len(value):
        _fail(source, f"{key} = {value!r}: has duplicates")
    if allowed is not None:
        for v in value:
            if v not in allowed:
                _fail(source, f"{key}: unknown {key[:-1]} {v!r}; allowed: {', '.join(allowed)}")
    return tuple(value)


def _seeds(source: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
    ):
        _fail(source, f"seeds = {value!r}: must be a non-empty list of integers >= 0")
    if len(set(value)) != len(value):
        _fail(source, f"seeds = {value!r}: has duplicates")
    return tuple(value)


def _override_sets(source: str, table: Any) -> tuple[dict[str, Any], ...]:
    if not isinstance(table, dict):
        _fail(source, f"overrides = {table!r}: must be a table of env parameters")
    keys = sorted(table)
    choices = []
    for key in keys:
        values = table[key] if isinstance(table[key], list) else [table[key]]
        if not values:
            _fail(source, f"overrides.{key} = []: give at least one value")
        if any(v == w for i, v in enumerate(values) for w in values[i + 1:]):
            _fail(source, f"overrides.{key} = {values!r}: has duplicates")
        choices.append(values)
    return tuple(dict(zip(keys, combo)) for combo in itertools.product(*choices))


def _check_eval_shapes(source: str, envs: Sequence[str], sets: Sequence[dict], eval_envs: Sequence[str]) -> None:
    """Each ``[evaluate] envs`` entry against each trained env: the policy needs the same
    action count and observation size there, else its evaluation would fail after the
    whole training. The observation size is compared where both envs are grid envs (cheap
    to build); SUMO envs are compared by action count only."""
    from imanet_sumo.evaluate import standard_overrides
    from imanet_sumo.registry import SUMO_FAMILIES, env_spec

    def shape(env_id: str, overrides: dict) -> tuple[int, int | None]:
        spec = env_spec(env_id)
        if spec.family in SUMO_FAMILIES:
            return 2, None  # brake/forward; its observation is only known once SUMO has loaded the network
        core = spec.make_core(1, **overrides)
        return core.n_actions, core.obs_dim

    for env_id in envs:
        for ov in sets:
            own = None
            for other in eval_envs:
                if other == env_id:
                    continue
                try:
                    own = own or shape(env_id, ov)
                    there = shape(other, standard_overrides({"env_id": env_id, "overrides": ov}, other))
                except (ImportError, ValueError, TypeError):
                    continue  # the run itself reports what is wrong with these
                if own[0] != there[0] or None not in (own[1], there[1]) and own[1] != there[1]:
                    _fail(source, f"evaluate.envs: {other!r} cannot play a policy trained on {env_id!r}"
                          f"{' with ' + str(ov) if ov else ''}: {there[0]} actions and observation size "
                          f"{there[1] or '?'} there, {own[0]} and {own[1] or '?'} in training")


def _check_overrides(source: str, envs: Sequence[str], sets: Sequence[dict]) -> None:
    from imanet_sumo.registry import env_spec

    for env_id in envs:
        for ov in sets:
            try:
                resolved = env_spec(env_id).resolved(ov)  # the config, checked, with its paths made absolute
            except ImportError:
                # the env's module needs an extra that is missing here; the run will
                # fail with the trainer's own message and be recorded in failed.json
                break
            except (ValueError, TypeError) as err:
                _fail(source, f"overrides {ov} on {env_id}: {err}")
            for key, path in resolved.items():
                # a missing network would pass every check here and fail each run after its start
                if key.endswith("_file") and isinstance(path, str) and path and not os.path.isfile(path):
                    _fail(source, f"overrides on {env_id}: {key}={ov[key]!r}: no such file ({path}; a "
                          "relative path is read from the folder the sweep runs in)")
            if resolved.get("net_dir"):
                _check_net_dir(source, env_id, ov)


def _check_curriculum(source: str, envs: Sequence[str], sets: Sequence[dict], p_arrive: float) -> None:
    """An arrival curriculum on an env without arrivals (or starting at its own rate) fails each
    run at its start; say so now."""
    from imanet_sumo.registry import env_spec
    from imanet_sumo.train import check_curriculum_env

    for env_id in envs:
        for ov in sets:
            try:
                check_curriculum_env(env_id, env_spec(env_id).config(**ov), p_arrive)
            except ImportError:
                break  # as in _check_overrides: the run names the missing extra
            except ValueError as err:
                _fail(source, f"[train] {err}" + (f" (with overrides {ov})" if ov else ""))


def _check_net_dir(source: str, env_id: str, overrides: dict) -> None:
    """A ``net_dir`` missing the level's files fails every run after its start; say so now."""
    from imanet_sumo.registry import env_spec
    from networks.cache import level_files

    config = env_spec(env_id).config(**overrides)
    try:
        level_files(config.level, config.cell_length, config.net_dir)
    except (FileNotFoundError, ValueError) as err:
        _fail(source, f"overrides on {env_id}: net_dir={config.net_dir!r}: {err} (a relative path is read "
              "from the folder the sweep runs in)")


def load_sweep(
    path: str | os.PathLike,
    quick: bool = False,
    out: str | os.PathLike | None = None,
) -> Sweep:
    """Read and validate a sweep file.

    The file is checked as it is and, when it has a ``[quick]`` table, with that
    table applied too, whichever is asked for: a typo in ``[quick]`` fails now,
    not at the first smoke run, and an error says which of the two it was found in.
    So ``--quick`` needs the file to be valid as it is as well (but its ``out``).

    Args:
        path: the TOML file.
        quick: apply its ``[quick]`` table (a smoke-run scale). Without ``out`` in
            that table, the quick sweep writes to ``<out>-quick`` so that it never
            mixes with the full-size runs.
        out: replaces the file's output folder (``--out``).

    Raises:
        ValueError: naming the bad key or value and what is allowed.
        FileNotFoundError: if the file does not exist.
    """
    # under --quick the file as it is is only checked: its own output folder may be left to [quick]
    full, has_quick = _read_sweep(Path(path), False, out if out is not None or not quick else os.devnull)
    if not has_quick:
        if quick:
            _fail(str(path), "--quick needs a [quick] table in the sweep file")
        return full
    try:
        small, _ = _read_sweep(Path(path), True, out)
    except ValueError as err:
        raise ValueError(f"{err} (in the [quick] table, which --quick applies)") from None
    return small if quick else full


def _read_sweep(path: Path, quick: bool, out: str | os.PathLike | None) -> tuple[Sweep, bool]:
    """:func:`load_sweep`'s work for one of the file's two forms; also whether it has a ``[quick]`` table."""
    source = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {source} " + ("is a folder" if path.is_dir() else "does not exist"))
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as err:
            _fail(source, f"not valid TOML: {err}")
    _check_keys(source, data, _TOP_KEYS, "the sweep file")
    for key in ("agents", "envs", "seeds", "train"):
        if key not in data:
            _fail(source, f"missing key {key!r}")
    file_agents = data["agents"]  # an agent table may name one that [quick] leaves out
    has_quick = "quick" in data
    if quick:
        extra = data.get("quick")
        if not isinstance(extra, dict):
            _fail(source, "quick must be a table (what --quick changes)")
        _check_keys(source, extra, _QUICK_KEYS, "[quick]")
        for key in ("train", "evaluate"):
            if key in extra and not isinstance(extra[key], dict):
                _fail(source, f"quick.{key} must be a table")
        merged = dict(data)
        merged.update({k: v for k, v in extra.items() if k not in ("train", "evaluate", "out")})
        merged["train"] = {**data["train"], **extra.get("train", {})}
        for key, table in extra.get("train", {}).items():  # [quick]'s agent table adds to the file's
            if isinstance(table, dict) and isinstance(data["train"].get(key), dict):
                if "agent" in table and table["agent"] != data["train"][key].get("agent"):
                    _fail(source, f"[quick] train.{key}.agent = {table['agent']!r}: a smoke run trains the "
                          f"agent the file's [train.{key}] names")
                merged["train"][key] = {**data["train"][key], **table}
        if "evaluate" in extra:
            base = dict(data.get("evaluate", {}))
            for one, other in (("checkpoint", "checkpoints"), ("checkpoints", "checkpoint")):
                if one in extra["evaluate"]:  # [quick]'s choice of checkpoints replaces the file's
                    base.pop(other, None)
            merged["evaluate"] = {**base, **extra["evaluate"]}
        own_out = data.get("out")
        merged["out"] = extra.get("out", f"{own_out}-quick" if isinstance(own_out, str) else own_out)
        data = merged

    if data.get("out") is None and out is None:
        _fail(source, "missing key 'out' (the output folder; or give --out)")

    from imanet_sumo.registry import ENV_IDS

    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        _fail(source, f"name = {name!r}: must be a non-empty string")
    out_dir = data.get("out") if out is None else os.fspath(out)
    if not isinstance(out_dir, str) or not out_dir:
        _fail(source, f"out = {out_dir!r}: must be a folder path")
    raw_train = data["train"]
    if not isinstance(raw_train, dict):
        _fail(source, "train must be a table of `imanet-sumo train` options")
    # options take dashes or underscores; a table's name (an agent's or a variant's, which
    # names the runs' folder) stays as written
    train = {k.replace("-", "_"): v for k, v in raw_train.items() if not isinstance(v, dict)}
    agent_train = {key: {k.replace("-", "_"): v for k, v in table.items()}
                   for key, table in raw_train.items() if isinstance(table, dict)}
    registered = known_agents()
    variants = _variants(source, agent_train, registered)
    agents = _str_list(source, data["agents"], "agents", None if registered is None else (*registered, *variants))
    envs = _str_list(source, data["envs"], "envs", ENV_IDS)
    seeds = _seeds(source, data["seeds"])
    order = data.get("order", "envs")
    if order not in ORDERS:
        _fail(source, f"order = {order!r}: must be one of {', '.join(map(repr, ORDERS))}")
    stack_seeds = data.get("stack_seeds", True)
    if not isinstance(stack_seeds, bool):
        _fail(source, f"stack_seeds = {stack_seeds!r}: must be true or false")
    sets = _override_sets(source, data.get("overrides", {}))
    _check_overrides(source, envs, sets)

    for key in agent_train:
        if key not in agents and not (isinstance(file_agents, list) and key in file_agents):
            _fail(source, f"[train.{key}]: {key!r} is not an agent of this sweep (agents: {', '.join(agents)}); "
                  "a table in [train] holds the model options of one agent's runs (with agent = ..., of a variant's)")
    epochs = train.get("epochs")
    if not isinstance(epochs, int) or isinstance(epochs, bool) or epochs < 1:
        _fail(source, f"train.epochs = {epochs!r}: required, an integer >= 1")

    evaluate = data.get("evaluate")
    eval_envs: tuple[str, ...] = ()
    eval_checkpoints: tuple[str, ...] = ()
    if evaluate is not None:
        if not isinstance(evaluate, dict):
            _fail(source, "evaluate must be a table of `imanet-sumo evaluate` options")
        evaluate = {k.replace("-", "_"): v for k, v in evaluate.items()}
        if "envs" in evaluate:
            eval_envs = _str_list(source, evaluate.pop("envs"), "evaluate.envs", ENV_IDS)
        if "checkpoints" in evaluate:
            if "checkpoint" in evaluate:
                _fail(source, "[evaluate] has checkpoint and checkpoints: give one "
                      "(checkpoints = [\"best\", \"last\"] evaluates both)")
            eval_checkpoints = _str_list(source, evaluate.pop("checkpoints"), "evaluate.checkpoints",
                                         tuple(runs.EVAL_DIRS))
    p_arrive = train.get("curriculum_p_arrive")
    if isinstance(p_arrive, (int, float)) and not isinstance(p_arrive, bool) and 0 < p_arrive <= 1:
        _check_curriculum(source, envs, sets, p_arrive)  # the env first, then the ramp (as `train` does)
    _check_train(source, train, agents, agent_train, variants)
    _check_repeats(source, train, agents, agent_train, variants)
    agent_train = {key: table for key, table in agent_train.items() if key in agents}  # checked, then kept if run
    variants = {key: agent for key, agent in variants.items() if key in agents}
    if evaluate is not None:
        _check_evaluate(source, evaluate)
    _check_eval_shapes(source, envs, sets, eval_envs)
    return Sweep(
        name=name, out=Path(out_dir), agents=agents, envs=envs, seeds=seeds, overrides=sets,
        train=train, evaluate=evaluate, eval_envs=eval_envs, eval_checkpoints=eval_checkpoints, source=path,
        order=order, stack_seeds=stack_seeds, agent_train=agent_train, variants=variants,
    ), has_quick


def _variants(source: str, agent_train: dict[str, dict[str, Any]],
              registered: tuple[str, ...] | None) -> dict[str, str]:
    """The variants among the ``[train.NAME]`` tables (those with ``agent = ...``, which
    this takes out of the table): name -> agent. ``registered``: :func:`known_agents`."""
    variants = {}
    for name, table in agent_train.items():
        if "agent" not in table:
            continue
        agent = table.pop("agent")
        if not isinstance(agent, str) or (registered is not None and agent not in registered):
            _fail(source, f"[train.{name}] agent = {agent!r}: must name an agent"
                  + (f" ({', '.join(registered)})" if registered is not None else ""))
        if registered is not None and name.lower() in (a.lower() for a in registered):
            _fail(source, f"[train.{name}] agent = {agent!r}: a table named after an agent holds that agent's "
                  "options; give a variant a name of its own (e.g. [train.tarmac-2])")
        if not name or any(not (c.isalnum() or c in "-_.") for c in name) or name.startswith("."):
            _fail(source, f"[train.{name}]: a variant's name names its runs' folder; use letters, digits, "
                  "'-', '_' and '.'")
        if name.lower() in (v.lower() for v in variants):  # one folder on a case-blind file system
            _fail(source, f"[train.{name}]: another variant's name differs from it only in case")
        variants[name] = agent
    return variants


def _check_repeats(source: str, train: dict[str, Any], entries: Sequence[str],
                   agent_train: dict[str, dict[str, Any]], variants: dict[str, str]) -> None:
    """Refuse two entries of ``agents`` that train one agent with the same options (its own
    table's over ``[train]``'s, a model option left out at its default): the variant's runs
    would repeat the other's, in another folder, at the cost of a whole cell."""
    seen: dict[str, str] = {}
    for entry in entries:
        agent = variants.get(entry, entry)
        fields = _model_fields(agent)
        options = {**{name: default for name, (_, default) in fields.items()}, **train, **agent_train.get(entry, {})}
        key = json.dumps([agent, options], sort_keys=True, default=str)
        if key in seen:  # one of the two is a variant (two agents never share a name)
            variant, other = (entry, seen[key]) if entry in variants else (seen[key], entry)
            _fail(source, f"[train.{variant}] trains {agent} with the same model options as {other!r}: its runs "
                  f"would repeat those in another folder; set one of {agent}'s options ({', '.join(fields)}) "
                  "to a value of its own there")
        seen[key] = entry


# ------------------------------------------------- [train] and [evaluate] options

#: [train] keys that are neither a TrainConfig field nor a model option.
_TRAIN_EXTRAS = ("logger",)
#: `imanet-sumo evaluate` switches and the evaluate() options they turn off.
_EVAL_SWITCHES = {"no_attention": "save_attention", "no_greedy_replay": "greedy_replay"}


def _kind_name(kind: type) -> str:
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(kind, str(kind))


def _check_type(source: str, table: str, key: str, value: Any, kind: Any) -> None:
    """A TOML value against a field's annotation: the bad value fails when the file loads,
    not when each run starts (or, for [evaluate], after the whole training)."""
    kinds = typing.get_args(kind) if typing.get_origin(kind) in (typing.Union, types.UnionType) else (kind,)
    ok = False
    for k in kinds:
        if k is Any:
            ok = True
        elif k is type(None):
            ok = ok or value is None
        elif k is bool:
            ok = ok or isinstance(value, bool)
        elif k is float:
            ok = ok or (isinstance(value, (int, float)) and not isinstance(value, bool))
        elif isinstance(k, type):
            ok = ok or (isinstance(value, k) and not isinstance(value, bool))
        else:
            ok = True  # an annotation this check does not know: the config's own check decides
    if not ok:
        what = " or ".join(_kind_name(k) for k in kinds if k is not type(None))
        _fail(source, f"[{table}] {key} = {value!r}: must be {what}")


def _model_fields(agent: str) -> dict[str, tuple[Any, Any]]:
    """The model options of ``agent``: name -> (annotation, default), from the model's ``__init__``."""
    from imanet_sumo.agents import agent_class, model_options

    hints = typing.get_type_hints(agent_class(agent).__init__)
    return {name: (hints.get(name, Any), default) for name, default in model_options(agent).items()}


def agent_model_options(train: dict[str, Any], agent: str) -> dict[str, Any]:
    """The model options of ``train`` that ``agent`` takes. One it does not take is left out
    when its value is the default of the agents that do (``scale_scores = false`` with NC
    beside IMANet: the same as not giving it); any other value is a ValueError."""
    from imanet_sumo.agents import AGENTS

    taken = _model_fields(agent)
    options = {}
    for key, value in train.items():
        if key in taken:
            options[key] = value
            continue
        defaults = [fields[key][1] for fields in map(_model_fields, AGENTS) if key in fields]
        if defaults and any(value != d for d in defaults):
            owners = [a for a in AGENTS if key in _model_fields(a)]
            raise ValueError(f"{key}: agent {agent!r} has no such option (it takes: {', '.join(taken)}); "
                             f"set it in a [train.AGENT] table of the agent that takes it ({', '.join(owners)})")
    return options


def _check_train(source: str, train: dict[str, Any], entries: Sequence[str],
                 agent_train: dict[str, dict[str, Any]], variants: dict[str, str]) -> None:
    """[train] and its agent and variant tables through the trainer's own types: TrainConfig
    (fields and ranges), each agent's model options (the model's own checks, no weights
    built) and the logger. ``entries`` are those of ``agents`` (agents and variants)."""
    from imanet_sumo.agents import check_model_options
    from imanet_sumo.tensorboard_log import LOGGERS
    from imanet_sumo.train import TrainConfig

    config_fields = typing.get_type_hints(TrainConfig)
    agents = [variants.get(entry, entry) for entry in entries]
    model_fields: dict[str, Any] = {}
    for agent in agents:
        model_fields.update({k: kind for k, (kind, _) in _model_fields(agent).items()})
    allowed = [*config_fields, *model_fields, *_TRAIN_EXTRAS]
    for key, value in train.items():
        if key in _RESERVED_TRAIN:
            _fail(source, f"[train] {key}: set by the sweep for each run, not in the file")
        if key.startswith("no_") and key[3:] in allowed:  # a command-line switch's spelling
            _fail(source, f"[train] {key}: write {key[3:]} = false")
        if key not in allowed:
            _fail(source, f"[train] unknown option {key!r}; training takes: {', '.join(allowed)}")
        _check_type(source, "train", key, value, config_fields.get(key) or model_fields.get(key, Any))
    if train.get("logger", "csv") not in LOGGERS:
        _fail(source, f"[train] logger = {train['logger']!r}: must be one of {', '.join(LOGGERS)}")
    try:
        TrainConfig(**{k: v for k, v in train.items() if k in config_fields})
    except (TypeError, ValueError) as err:
        _fail(source, f"[train] {err}")
    for entry, table in agent_train.items():
        agent = variants.get(entry, entry)
        own = _model_fields(agent)
        for key, value in table.items():
            if key not in own:
                _fail(source, f"[train.{entry}] {key}: not a model option of {agent} (it takes: {', '.join(own)}); "
                      "options of the whole training go in [train]")
            _check_type(source, f"train.{entry}", key, value, own[key][0])
        if entry not in entries:  # left out by [quick]: its own values still get the model's checks
            try:
                check_model_options(agent, **table)
            except (TypeError, ValueError) as err:
                _fail(source, f"[train.{entry}] {err}")
    for entry, agent in zip(entries, agents):
        try:
            options = agent_model_options(train, agent)
        except ValueError as err:
            _fail(source, f"[train] {err}")
        try:
            check_model_options(agent, **options)
        except (TypeError, ValueError) as err:
            _fail(source, f"[train] {agent}: {err}")
        if entry in agent_train:
            try:
                check_model_options(agent, **{**options, **agent_train[entry]})
            except (TypeError, ValueError) as err:
                _fail(source, f"[train.{entry}] {err}")


def _check_evaluate(source: str, evaluate: dict[str, Any]) -> None:
    """[evaluate] through :func:`imanet_sumo.evaluate.check_options` (names, types, ranges)."""
    from imanet_sumo import evaluate as ev

    for key in evaluate:
        if key in _RESERVED_EVAL:
            _fail(source, f"[evaluate] {key}: set by the sweep for each run, not in the file")
        if key in _EVAL_SWITCHES:  # the command line's spelling
            _fail(source, f"[evaluate] {key}: write {_EVAL_SWITCHES[key]} = false")
        if key not in ev.OPTIONS:
            _fail(source, f"[evaluate] unknown option {key!r}; evaluation takes: envs, checkpoints, "
                  f"{', '.join(ev.OPTIONS)}")
    if evaluate.get("greedy") is True:
        # greedy-only episodes go to eval/<env>+greedy/, which tables never read as the run's result
        _fail(source, "[evaluate] greedy = true: a sweep's evaluation is the standard one, with sampled actions; "
              "it replays every episode greedily beside them (episodes_greedy.csv, the tables' success_greedy), "
              "so leave greedy out")
    hints = typing.get_type_hints(ev.evaluate)
    for key, value in evaluate.items():
        _check_type(source, "evaluate", key, value, hints[key])
    try:
        ev.check_options(**evaluate)
    except ValueError as err:
        _fail(source, f"[evaluate] {err}")


def train_options(options: dict[str, Any], agent: str) -> tuple[Any, dict[str, Any], str]:
    """A [train] table as the trainer takes it for ``agent``: (TrainConfig, model options, logger)."""
    from imanet_sumo.train import TrainConfig

    names = {f.name for f in dataclasses.fields(TrainConfig)}
    config = TrainConfig(**{k: v for k, v in options.items() if k in names})
    return config, agent_model_options(options, agent), options.get("logger", "csv")
