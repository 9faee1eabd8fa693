"""Reading run folders (docs/CONTRACTS.md) into tidy pandas tables.

A run folder holds ``config.json`` and ``progress.csv`` (one row per epoch), and
after evaluation ``eval/<env_id>/episodes.csv`` (``eval-last/`` for the last checkpoint).
:func:`load_runs` and :func:`load_episodes` accept run folders or any folder above
them (or the runs :func:`read_runs` returned, see :func:`runs_at`), find the runs
recursively, and skip (with a warning naming the folder and the reason) every run
that is broken or half-written, so that one crashed run never stops a report.

Every frame carries a run's ``setting``: runs of one agent and env trained with
different trainer or model settings are different experiments, and averaging
them into one table cell or curve would be wrong, so the tables, curves and
reports group by it. The rule: over all runs read in one call, for each agent
separately, the settings (every key of ``config["train"]`` except those of
:data:`SETTING_IGNORED`, and every key of ``config["model"]``) whose value is
not the same in all runs of that agent; a run's ``setting`` is those keys with
its own values, sorted by key, as ``"key=value"`` joined by ``", "`` (e.g.
``"entropy_coef=0.02, reward_mode=individual"``), and ``""`` when nothing
varies. A key missing from an older config counts as the value None, except a
model option (its agent's default) and a key of ``imanet_sumo.runs.TRAIN_OPTIONAL``
(its off value; those keys are named only in the labels of runs where the curriculum
is on, so a run without one is labelled as if they did not vary). The label
thus depends on the set of runs loaded together: a run alone is always ``""``.
The ``train`` column holds all of a run's trainer settings (canonical JSON, the
ignored keys left out), for what must be equal whatever varies
(:mod:`analysis.paired`); the ``model`` column its model options (canonical JSON,
an option an older config leaves out at its agent's default).
"""

from __future__ import annotations

import csv
import json
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

from imanet_sumo.registry import SUMO_FAMILIES  # noqa: F401 - re-exported: the families that run SUMO
from imanet_sumo.runs import (CONFIG_FILE, EPISODES_FILE, EVAL_DIR, EVAL_DIRS, FAILED_FILE,  # noqa: F401 - re-exported
                              GREEDY_EPISODES_FILE, GREEDY_TAG, PROGRESS_FILE, TRAIN_OPTIONAL, eval_dir_name,
                              evaluated_net_file, network_name)

#: progress.csv columns a run must have to be usable (the rest are optional).
REQUIRED_PROGRESS = ("epoch", "success", "steps", "reward")
#: episodes.csv columns an evaluation must have to be usable.
REQUIRED_EPISODES = ("episode", "success", "steps")
#: env families, by the prefix of their env ids (imanet_sumo/registry.py).
FAMILIES = ("predator-prey", "grid-junction", "sumo-junction", "sumo-kinematic", "sumo-intersection")
#: The family whose id names no scenario: a user's network (``@<network>`` in an eval folder's name).
NETWORK_FAMILY = "sumo-intersection"
#: columns describing a run, first in every frame this module returns.
RUN_COLUMNS = ("run", "run_name", "env_id", "family", "level", "scenario", "agent", "setting", "seed", "overrides",
               "train", "model")
#: config["train"] keys that are not part of a run's setting: threads changes speed, not
#: results; num_envs is derived from batch_size and the env's T_max, so it differs between
#: envs of one sweep without being a choice; the device changes rounding, not the experiment.
SETTING_IGNORED = ("threads", "num_envs", "device")


class BrokenRunWarning(UserWarning):
    """A run folder, or one of its files, could not be read and was skipped."""


@dataclass(frozen=True)
class RunInfo:
    """One readable run folder.

    Attributes:
        path: the run folder.
        config: the parsed ``config.json``.
        env_id, agent, seed: from the config.
        overrides: the env overrides the run was trained with (may be empty).
        train, model: ``config["train"]`` and ``config["model"]`` (empty if absent).
        setting: the settings that tell this run apart from the other runs of its
            agent read with it (module docstring); set by :func:`read_runs`.
    """

    path: Path
    config: dict[str, Any]
    env_id: str
    agent: str
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)
    setting: str = ""


def split_env_id(env_id: str) -> tuple[str | None, str | None, str | None]:
    """``(family, level, scenario)`` of an env id.

    ``scenario`` is the part after the family (``small``, ``sparse``, ``easy``...);
    ``level`` is the same for the junction families and None for Predator-Prey.
    An id of no known family gives ``(None, None, None)``. An evaluation folder's
    ``+key=value`` tags (an evaluation of another task) are not part of either.

    >>> split_env_id("sumo-junction-hard")
    ('sumo-junction', 'hard', 'hard')
    >>> split_env_id("sumo-intersection@star5")
    ('sumo-intersection', None, 'star5')
    >>> split_env_id("grid-junction-easy+p_arrive=0.3")
    ('grid-junction', 'easy', 'easy')
    """
    env_id = env_id.partition("+")[0]
    if env_id == NETWORK_FAMILY or env_id.startswith(NETWORK_FAMILY + "@"):
        return NETWORK_FAMILY, None, env_id.partition("@")[2] or None
    for family in FAMILIES:
        if env_id.startswith(family + "-"):
            scenario = env_id[len(family) + 1 :]
            return family, (None if family == "predator-prey" else scenario), scenario
    return None, None, None


def discover_runs(paths: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """Every run folder at or below ``paths``, sorted, without duplicates.

    A folder is a run when it holds ``config.json`` or ``progress.csv`` (a run
    without its config is broken, and is reported by :func:`read_run`); the search
    does not descend into a run folder.

    Raises:
        ValueError: a path that does not exist.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    found: dict[Path, None] = {}
    for p in paths:
        root = Path(p)
        if not root.exists():
            raise ValueError(f"run path {str(p)!r} does not exist; give run folders or folders holding them")
        if root.is_file():
            if root.name != CONFIG_FILE:
                raise ValueError(f"run path {str(p)!r} is a file; give a run folder (or its {CONFIG_FILE})")
            root = root.parent
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            if CONFIG_FILE in filenames or PROGRESS_FILE in filenames:
                found[Path(dirpath).resolve()] = None
                dirnames.clear()
    return sorted(found)


def _warn(folder: Path, why: str) -> None:
    warnings.warn(f"skipping run folder {str(folder)!r}: {why}", BrokenRunWarning, stacklevel=3)


def read_config(folder: Path) -> RunInfo:
    """The :class:`RunInfo` of ``folder`` from its ``config.json``.

    Raises:
        ValueError: config.json missing, not valid JSON, or lacking env_id, agent or
            an integer seed (the message says which).
    """
    path = folder / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"{CONFIG_FILE} is missing")
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{CONFIG_FILE} is not valid JSON ({err})") from None
    if not isinstance(config, dict):
        raise ValueError(f"{CONFIG_FILE} holds a {type(config).__name__}, not an object")
    for key in ("env_id", "agent"):
        if not isinstance(config.get(key), str) or not config[key]:
            raise ValueError(f"{CONFIG_FILE} has no {key!r} string (got {config.get(key)!r})")
    seed = config.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"{CONFIG_FILE} has no integer 'seed' (got {seed!r})")
    overrides = config.get("overrides") or {}
    if not isinstance(overrides, dict):
        raise ValueError(f"{CONFIG_FILE} 'overrides' is a {type(overrides).__name__}, not an object")
    # An old config without (or with a malformed) train/model block has no settings to compare.
    train, model = (config.get(key) if isinstance(config.get(key), dict) else {} for key in ("train", "model"))
    return RunInfo(folder, config, config["env_id"], config["agent"], seed, dict(overrides), dict(train), dict(model))


def read_csv_checked(path: Path, required: Iterable[str]) -> pd.DataFrame:
    """Read a numeric results CSV, refusing one that is empty, truncated or corrupt.

    Truncated means the last line lacks its newline or some row has the wrong
    number of fields: the writer died mid-write, so the last numbers may be cut.

    Raises:
        ValueError: what is wrong with the file.
    """
    if not path.is_file():
        raise ValueError(f"{path.name} is missing")
    text = path.read_text(encoding="utf-8", errors="replace")
    if not text.strip():
        raise ValueError(f"{path.name} is empty")
    if not text.endswith("\n"):
        raise ValueError(f"{path.name} is truncated (last line has no newline)")
    rows = list(csv.reader(text.splitlines()))
    rows = [r for r in rows if r]
    header = rows[0]
    bad = [i + 1 for i, r in enumerate(rows) if len(r) != len(header)]
    if bad:
        raise ValueError(f"{path.name} is truncated or corrupt (line {bad[0]} has the wrong number of fields)")
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{path.name} lacks column(s) {', '.join(missing)}")
    if len(rows) == 1:
        raise ValueError(f"{path.name} has a header but no rows")
    frame = pd.read_csv(path)
    for col in required:
        try:
            frame[col] = pd.to_numeric(frame[col])
        except (ValueError, TypeError):
            raise ValueError(f"{path.name} column {col!r} holds non-numeric values") from None
    return frame


def misfiled_evaluation(folder: Path, checkpoint: str) -> str | None:
    """Why an evaluation folder under ``eval_dir_name(checkpoint)`` is not what its place
    says, or None where it is, or where the summary does not say: one of another checkpoint
    (its ``summary.json`` names another: before ``eval-last/`` existed, ``--checkpoint last``
    wrote to ``eval/``), or one of greedy actions only outside a ``+greedy`` folder (before
    those had folders of their own, ``--greedy`` wrote to ``eval/<env>/``, where its
    episodes would pass for sampled ones)."""
    try:
        summary = json.loads((Path(folder) / "summary.json").read_text())
        named, greedy = summary.get("checkpoint"), summary.get("greedy")
    except (OSError, ValueError, AttributeError):
        return None
    if greedy is True and not Path(folder).name.endswith(GREEDY_TAG):
        return (f"{eval_dir_name(checkpoint)}/{Path(folder).name}/ holds episodes of greedy actions only "
                f"(summary.json), which are not sampled ones; evaluate again (without --greedy: the standard "
                f"evaluation replays its episodes greedily beside them)")
    if named in EVAL_DIRS and named != checkpoint:
        return (f"{eval_dir_name(checkpoint)}/{Path(folder).name}/ holds an evaluation of the {named} checkpoint "
                f"(summary.json), not of the {checkpoint}; evaluate again to file it under "
                f"{eval_dir_name(named)}/")
    return None


def evaluation_folders(run: Path, checkpoint: str = "best", holding: str | None = None,
                       warn: bool = True) -> list[Path]:
    """The evaluation folders of one checkpoint of a run (``RUN/eval/*`` or ``RUN/eval-last/*``),
    sorted, that hold the file ``holding`` where one is named; a folder holding the other
    checkpoint's evaluation (:func:`misfiled_evaluation`) is left out, with a
    :class:`BrokenRunWarning` unless ``warn`` is false (a caller after a loader that warned)."""
    folders = []
    for folder in sorted(p for p in (Path(run) / eval_dir_name(checkpoint)).glob("*") if p.is_dir()):
        if holding is not None and not (folder / holding).is_file():
            continue
        misfiled = misfiled_evaluation(folder, checkpoint)
        if misfiled:  # never count one checkpoint's episodes as the other's
            if warn:
                _warn(Path(run), misfiled)
            continue
        folders.append(folder)
    return folders


def _run_columns(info: RunInfo) -> dict[str, Any]:
    family, level, scenario = split_env_id(info.env_id)
    if family == NETWORK_FAMILY and scenario is None and info.overrides.get("net_file"):
        scenario = network_name(str(info.overrides["net_file"]))
    cols: dict[str, Any] = {
        "run": str(info.path),
        "run_name": info.path.name,
        "env_id": info.env_id,
        "family": family,
        "level": level,
        "scenario": scenario,
        "agent": info.agent,
        "setting": info.setting,
        "seed": info.seed,
        "overrides": json.dumps(info.overrides, sort_keys=True),
        # the trainer settings that make an experiment (canonical JSON): runs pair only when it is the same
        "train": json.dumps({k: v for k, v in info.train.items() if k not in SETTING_IGNORED}, sort_keys=True,
                            default=str),
        # the agent's model options, its defaults for those an older config leaves out (canonical JSON)
        "model": json.dumps(_model_options(info), sort_keys=True, default=str),
    }
    for key, value in sorted(info.overrides.items()):
        # An override named like a run column keeps both, the override prefixed.
        cols[f"override_{key}" if key in cols else key] = value
    return cols


def short_overrides(text: str) -> str:
    """A run's overrides (canonical JSON) for a table or a legend: file parameters by their network name."""
    try:
        overrides = json.loads(text) if isinstance(text, str) else {}
    except ValueError:
        return str(text)
    shown = {k: (network_name(v) if k.endswith("_file") and isinstance(v, str) else v) for k, v in overrides.items()}
    return ", ".join(f"{k}={v}" for k, v in sorted(shown.items()))


def _prepend(frame: pd.DataFrame, cols: dict[str, Any]) -> pd.DataFrame:
    clash = [c for c in cols if c in frame.columns]
    frame = frame.drop(columns=clash)
    head = pd.DataFrame({k: [v] * len(frame) for k, v in cols.items()}, index=frame.index)
    return pd.concat([head, frame], axis=1)


def _model_options(info: RunInfo) -> dict[str, Any]:
    from imanet_sumo.agent_info import AGENT_INFO

    known = AGENT_INFO[info.agent].model_defaults if info.agent in AGENT_INFO else {}
    return {**known, **info.model}  # an option the config leaves out has its default value


def _settings(info: RunInfo) -> dict[str, Any]:
    # a trainer option a config leaves out where it is off (the curriculum) has its off value
    settings = {k: v for k, v in {**TRAIN_OPTIONAL, **info.train}.items() if k not in SETTING_IGNORED}
    model = _model_options(info)
    settings.update({(f"model.{k}" if k in settings else k): v for k, v in model.items()})
    return settings


def _plain(value: Any) -> str:
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    return str(value)  # 0.02, True, individual, None: no quotes


def setting_labels(infos: list[RunInfo]) -> list[str]:
    """The ``setting`` of each run of ``infos``, by the rule of the module docstring.

    >>> a = RunInfo(Path("a"), {}, "e", "commnet", 0, train={"reward_mode": "team", "threads": 1})
    >>> b = RunInfo(Path("b"), {}, "e", "commnet", 1, train={"reward_mode": "individual", "threads": 4})
    >>> setting_labels([a, b])
    ['reward_mode=team', 'reward_mode=individual']
    """
    settings = [_settings(i) for i in infos]
    varying: dict[str, list[str]] = {}
    for agent in {i.agent for i in infos}:
        mine = [s for i, s in zip(infos, settings) if i.agent == agent]
        keys = set().union(*mine)
        # Compare canonical JSON: a missing key is null, and True is not 1.
        values = {k: {json.dumps(s.get(k), sort_keys=True, default=str) for s in mine} for k in keys}
        varying[agent] = sorted(k for k in keys if len(values[k]) > 1)
    # an option that is off where it is not in use (the curriculum) is named only where it is on,
    # so that one curriculum study does not relabel every other run of its agent
    off = [all(s.get(k) == v for k, v in TRAIN_OPTIONAL.items()) for s in settings]
    return [", ".join(f"{k}={_plain(s.get(k))}" for k in varying[i.agent] if not (k in TRAIN_OPTIONAL and is_off))
            for i, s, is_off in zip(infos, settings, off)]


def read_runs(paths) -> list[RunInfo]:
    """The readable runs at or below ``paths``, with their ``setting`` among them.

    Broken configs and failed runs are warned and skipped (and play no part in the
    settings of the others).
    """
    infos = []
    for folder in discover_runs(paths):
        if (folder / FAILED_FILE).exists():
            _warn(folder, f"the run failed ({FAILED_FILE} is there)")
            continue
        try:
            infos.append(read_config(folder))
        except ValueError as err:
            _warn(folder, str(err))
    # After all configs: a run's label depends on every run read with it.
    return [replace(info, setting=label) for info, label in zip(infos, setting_labels(infos))]


def runs_at(paths) -> list[RunInfo]:
    """The runs at ``paths`` (:func:`read_runs`), or, when ``paths`` is a list of
    :class:`RunInfo` (what :func:`read_runs` returned), those runs without reading a file:
    a caller with several loaders reads the folders once, and hears of a broken run once.
    Their ``setting`` is worked out again over the list given, by the module's rule.

    Raises:
        ValueError: a list mixing runs and paths.
    """
    if isinstance(paths, (list, tuple)) and any(isinstance(p, RunInfo) for p in paths):
        if not all(isinstance(p, RunInfo) for p in paths):
            raise ValueError("run paths: a list of runs read (RunInfo) and paths mixed; give one or the other")
        return [replace(info, setting=label) for info, label in zip(paths, setting_labels(list(paths)))]
    return read_runs(paths)


def load_runs(paths) -> pd.DataFrame:
    """Every run's config and ``progress.csv`` in one tidy frame.

    Args:
        paths: a run folder, a folder holding run folders (searched recursively),
            or a list of those; or the runs :func:`read_runs` returned (see :func:`runs_at`).

    Returns:
        One row per run and epoch: the columns of :data:`RUN_COLUMNS` (``overrides``
        is the overrides as canonical JSON, for grouping; ``setting`` the trainer
        and model settings that vary among the agent's runs, see the module
        docstring; ``train`` all of the run's trainer settings but those of
        :data:`SETTING_IGNORED`, canonical JSON; ``model`` its model options,
        canonical JSON), one column per env
        override (named like the override; ``override_<name>`` if that name is
        taken), then the ``progress.csv`` columns. Sorted by run and epoch. Runs that
        are broken or half-written (config.json missing or invalid, progress.csv
        missing, empty, truncated or without the columns of
        :data:`REQUIRED_PROGRESS`) are skipped with a :class:`BrokenRunWarning`.

    Raises:
        ValueError: a path that does not exist.
    """
    frames = []
    for info in runs_at(paths):
        try:
            progress = read_csv_checked(info.path / PROGRESS_FILE, REQUIRED_PROGRESS)
        except ValueError as err:
            _warn(info.path, str(err))
            continue
        frames.append(_prepend(progress, _run_columns(info)))
    if not frames:
        return pd.DataFrame(columns=[*RUN_COLUMNS, *REQUIRED_PROGRESS])
    out = pd.concat(frames, ignore_index=True)
    return out.sort_values(["run", "epoch"], kind="stable", ignore_index=True)


def load_episodes(paths, actions: str = "sampled", checkpoint: str = "best") -> pd.DataFrame:
    """Every evaluation episode (``eval/<env_id>/episodes.csv``) of the runs at ``paths``
    (what :func:`load_runs` takes).

    ``actions="greedy"`` reads the greedy replays of the same episodes instead
    (``episodes_greedy.csv``, where an evaluation has one); ``checkpoint="last"``
    the evaluations of the last checkpoint (``eval-last/<env_id>/``).

    Returns:
        One row per run, evaluation env and episode: the run columns of
        :func:`load_runs` (``env_id``, ``family``, ``level``, ``scenario`` describe
        the *training* env), ``train_env`` (== ``env_id``), ``eval_env``,
        ``eval_family``, ``eval_level``, ``eval_scenario``, then the columns of
        episodes.csv. A run without evaluations adds nothing; an unreadable
        episodes.csv is skipped with a :class:`BrokenRunWarning`.
    """
    if actions not in ("sampled", "greedy"):
        raise ValueError(f"actions={actions!r}: must be sampled or greedy")
    eval_dir = eval_dir_name(checkpoint)
    frames = []
    for info in runs_at(paths):
        name = EPISODES_FILE if actions == "sampled" else GREEDY_EPISODES_FILE
        for folder in evaluation_folders(info.path, checkpoint, name):
            eval_env = folder.name
            try:
                episodes = read_csv_checked(folder / name, REQUIRED_EPISODES)
            except ValueError as err:
                _warn(info.path, f"{eval_dir}/{eval_env}/{err}")
                continue
            cols = _run_columns(info)
            e_family, e_level, e_scenario = split_env_id(eval_env)
            if e_family == NETWORK_FAMILY and e_scenario is None:  # evaluated on its own network
                e_scenario = cols["scenario"]
            cols.update(
                train_env=info.env_id,
                eval_env=eval_env,
                eval_family=e_family,
                eval_level=e_level,
                eval_scenario=e_scenario,
            )
            frames.append(_prepend(episodes, cols))
    if not frames:
        return pd.DataFrame(columns=[*RUN_COLUMNS, "train_env", "eval_env", *REQUIRED_EPISODES])
    out = pd.concat(frames, ignore_index=True)
    return out.sort_values(["run", "eval_env", "episode"], kind="stable", ignore_index=True)
