"""Grid vs SUMO: one trained policy evaluated on every version of a junction level.

:func:`compare` evaluates every run on ``grid-junction-<level>``,
``sumo-junction-<level>`` (SUMO, cell dynamics) and ``sumo-kinematic-<level>``
(SUMO's vehicle dynamics) with the same env seeds (through
:func:`imanet_sumo.evaluate.evaluate`, so the episodes land in each run's
``eval/`` folder like any evaluation; SUMO with its SSM device on), then reads
those files back and builds:

- ``side_by_side``: per run, success rate, collisions per episode, cars completed
  and mean travel steps on each env, and on the SUMO envs SSM conflicts per
  episode and hard brakes per episode (a policy trained with ``obs_speed`` has a
  larger observation than the grid's: its grid cells are NaN);
- ``agreement``: per run and SUMO env, how SUMO's collision pairs and the
  grid-rule (same cell) pairs computed from SUMO positions match, step by step:
  pairs both report, pairs only SUMO reports, pairs only the grid rule reports;
- ``matrix``: train env x eval env success rate, one row per agent and train env
  (the full 3 x 3 matrix when runs trained on each version are given);
- ``over_seeds``: the side-by-side columns as mean and std over the seeds of
  each agent, setting, train env and set of env overrides (such as
  ``obs_speed``; std with ddof 1; one seed: NaN). A run's setting is what
  varies among its agent's runs compared (``comm_rounds=2`` for a TarMAC
  variant, as in :mod:`analysis.runs`); with its overrides it is part of the
  run's name in the tables.

:func:`disagreements` (``compare --trace EPISODES``) replays SUMO episodes one at
a time and records, for every pair on which SUMO and the grid rule disagree,
where SUMO had both cars, and sorts them into the cases we found
(:data:`CASES`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from gridworld.junction_layout import LEVELS
from imanet_sumo import runs
from imanet_sumo.evaluate import (EvaluationKept, _open_env, evaluate, evaluation_target, has_greedy_replay,
                                  lost_by_replacing, play_episodes)
from imanet_sumo.registry import SUMO_FAMILIES, env_spec

#: Columns of the side-by-side table, from episodes.csv (NaN where an env has no such metric).
METRICS = {"success": "success", "collisions": "collisions/ep", "conflicts": "conflicts/ep",
           "hard_brakes": "hard brakes/ep", "cars_completed": "cars completed", "travel_steps": "travel steps"}


def eval_envs(level: str) -> tuple[str, str, str]:
    """The grid, SUMO (cell dynamics) and SUMO (kinematic) env ids of ``level``."""
    if level not in LEVELS:
        raise ValueError(f"level={level!r}: must be one of {', '.join(LEVELS)}")
    return f"grid-junction-{level}", f"sumo-junction-{level}", f"sumo-kinematic-{level}"


def trained_level(run_dirs: list[str | Path]) -> str:
    """The junction level the runs were trained on (what ``compare`` plays by default).

    Raises:
        ValueError: a run not trained on a junction level (or trained on a network of
            its own), or runs of different levels.
        FileNotFoundError: a folder that is not a run.
    """
    levels: dict[str, list[str]] = {}
    for run_dir in run_dirs:
        config = _check_run(Path(run_dir))
        # the env id's level, not a level override: evaluation plays the run's overrides on every env
        level = env_spec(config["env_id"]).defaults.get("level")
        if level is None:
            raise ValueError(f"{str(run_dir)!r} was trained on {config['env_id']}, which is not a junction level "
                             f"({', '.join(LEVELS)}): give --level to play a junction anyway")
        levels.setdefault(level, []).append(str(run_dir))
    if len(levels) > 1:
        raise ValueError("the runs were trained on different levels ("
                         + "; ".join(f"{level}: {', '.join(dirs)}" for level, dirs in levels.items())
                         + "): give --level, or compare each level's runs on their own")
    return next(iter(levels))


def _runs_on(config: dict[str, Any], env_id: str) -> bool:
    """Whether ``config``'s policy can play ``env_id``: one that observes speeds
    (``obs_speed``) cannot play the grid, which has none."""
    return not (config.get("overrides", {}).get("obs_speed") and env_spec(env_id).family not in SUMO_FAMILIES)


def _label(config: dict[str, Any], setting: str) -> str:
    """``agent (setting)@train_env+overrides/seed-S``: the run's name in every table."""
    agent = f"{config['agent']} ({setting})" if setting else config["agent"]
    tag = runs.override_tag(config.get("overrides") or {})
    return f"{agent}@{config['env_id']}{tag}/seed-{config['seed']}"


def _settings(run_dirs: list[Path]) -> dict[Path, str]:
    """Each run's ``setting`` among the runs compared (:func:`analysis.runs.setting_labels`): the
    model and trainer options that vary among one agent's runs, such as a TarMAC variant's
    ``comm_rounds=2``, so that runs of two settings are never averaged as one agent."""
    from analysis.runs import read_config, setting_labels

    infos = []
    for run_dir in run_dirs:
        try:
            infos.append(read_config(run_dir))
        except ValueError as err:
            raise ValueError(f"{str(run_dir)!r}: {err}") from None
    return dict(zip(run_dirs, setting_labels(infos)))


def _pairs(frame: pd.DataFrame) -> set[tuple[int, int, int, int]]:
    """(episode, step, lower slot, higher slot) of every pair in an event table."""
    if frame.empty:
        return set()
    lo = frame[["car_a", "car_b"]].min(axis=1).astype(int)
    hi = frame[["car_a", "car_b"]].max(axis=1).astype(int)
    return set(zip(frame["episode"].astype(int), frame["step"].astype(int), lo, hi))


def _read_events(path: Path) -> pd.DataFrame:
    return pd.read_csv(path) if path.exists() else pd.DataFrame(columns=["episode", "step", "car_a", "car_b"])


def agreement(sumo_eval_dir: str | Path) -> dict[str, int]:
    """Match SUMO's collision pairs against the grid-rule pairs of one SUMO evaluation.

    Args:
        sumo_eval_dir: ``RUN_DIR/eval/sumo-junction-<level>`` holding
            ``collisions.csv`` (SUMO's pairs) and ``grid_collision_pairs.csv``
            (same-cell pairs from SUMO positions); a missing file means no pair.

    Returns:
        ``sumo``, ``grid``, ``both``, ``sumo_only``, ``grid_only`` pair counts,
        a pair being two cars in one decision step of one episode.
    """
    folder = Path(sumo_eval_dir)
    sumo = _pairs(_read_events(folder / "collisions.csv"))
    grid = _pairs(_read_events(folder / "grid_collision_pairs.csv"))
    return {"sumo": len(sumo), "grid": len(grid), "both": len(sumo & grid),
            "sumo_only": len(sumo - grid), "grid_only": len(grid - sumo)}


#: What each disagreement case means (``case`` column of :func:`disagreements`).
CASES = {
    "junction_corner": "grid only: two cars at a junction on different lanes, one on an internal lane or "
                       "at the very start of its exit lane; the grid cell holds both, SUMO's bodies do not "
                       "touch (e.g. a right turn just out of the junction beside the opposite car's "
                       "left-turn arc, centres 4.4 m apart on the hard networks)",
    "same_lane": "grid only: both cars on one SUMO lane; SUMO checks a car against its lane leader only "
                 "(3 cars on one spot give 2 SUMO pairs, 3 grid pairs), and reports a car that just "
                 "joined the lane on top of another one step late",
    "entry_cell": "SUMO only: one car in the first cell of its route; a car inserted onto a car still "
                  "in the entry cell overlaps it until one drives on, and the grid rule, checked after "
                  "the moves and before the arrivals, never sees that",
    "other": "anything else",
}


def _case(kind: str, a: dict[str, Any], b: dict[str, Any]) -> str:
    if kind == "grid_only":
        if a["lane"] and a["lane"] == b["lane"]:
            return "same_lane"
        at_junction = [c["lane"].startswith(":") or c["lane_pos"] < 1.0 for c in (a, b)]
        if a["lane"] and b["lane"] and any(at_junction):
            return "junction_corner"
    elif 0 in (a["cell"], b["cell"]):
        return "entry_cell"
    return "other"


def _slot_pairs(records: list[dict[str, Any]]) -> set[tuple[int, int]]:
    """(lower slot, higher slot) of each pair record (``car_a``, ``car_b``) of one step."""
    return {(min(r["car_a"], r["car_b"]), max(r["car_a"], r["car_b"])) for r in records}


class _TracedEnv:
    """A B = 1 SUMO junction env that logs where the cars of each disagreeing pair are."""

    def __init__(self, core):
        self.core = core
        self.rows: list[dict[str, Any]] = []
        self.episode = -1
        self._episode_start = 0  # index in rows of this episode's first row
        self._prev_grid: set[tuple[int, int]] = set()
        self._sumo_by_step: dict[int, set[tuple[int, int]]] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self.core, name)

    def reset(self, seed: int | None = None):
        self.episode += 1
        self._episode_start = len(self.rows)
        self._prev_grid, self._sumo_by_step = set(), {}
        return self.core.reset(seed=seed)

    def step(self, actions):
        res = self.core.step(actions)
        info = res.infos[0]
        sumo, grid = (_slot_pairs(info[key]) for key in ("collision_events", "grid_collision_pairs"))
        step = int(self.core.t[0])
        self._sumo_by_step[step] = sumo
        # A SUMO pair one step after a same-cell pair of the same cars is the same
        # contact seen over two steps (see the env's docstring), not a disagreement.
        found = [("grid_only", p) for p in sorted(grid - sumo)]
        found += [("sumo_only", p) for p in sorted(sumo - grid - self._prev_grid)]
        self._prev_grid = grid
        for kind, (i, j) in found:
            a, b = self.core.car_places([i, j])
            row = {"episode": self.episode, "step": step, "car_a": i, "car_b": j, "kind": kind,
                   "case": _case(kind, a, b), "sumo_adjacent": None}  # set for grid_only at the episode's end
            row.update({f"a_{k}": v for k, v in a.items()})
            row.update({f"b_{k}": v for k, v in b.items()})
            self.rows.append(row)
        if bool(res.done[0]):
            for row in self.rows[self._episode_start:]:
                if row["kind"] == "grid_only":
                    pair, t = (row["car_a"], row["car_b"]), row["step"]
                    row["sumo_adjacent"] = any(pair in self._sumo_by_step.get(t + d, ()) for d in (-1, 1))
        return res


def disagreements(
    run_dir: str | Path, level: str, episodes: int = 50, seed: int = 0, greedy: bool = False,
    checkpoint: str = "best",
) -> pd.DataFrame:
    """Replay ``episodes`` episodes of ``run_dir`` on ``sumo-junction-<level>`` and
    record every pair on which SUMO and the grid rule disagree.

    The episodes are those of ``evaluate(run_dir, sumo env, episodes, seed,
    num_envs=1)`` (same env seeds, same action samples), played one env at a time
    so that SUMO's cars can be asked where they are.

    Returns:
        One row per disagreeing pair and decision step: ``episode``, ``step``,
        ``car_a``, ``car_b``, ``kind`` (``grid_only``: same cell, no SUMO
        collision; ``sumo_only``: a SUMO collision without a same-cell pair in this
        step or the one before), ``case`` (:data:`CASES`), ``sumo_adjacent``
        (grid only: SUMO reports the pair one step before or after) and where
        SUMO had each car after the step: ``a_lane``, ``a_lane_pos``, ``a_x``,
        ``a_y``, ``a_route``, ``a_cell`` and the same for ``b_``.
    """
    from gridworld.core import check_int
    from imanet_sumo.train import load_model

    sumo_id = eval_envs(level)[1]
    episodes, seed = check_int("episodes", episodes, 1), check_int("seed", seed, 0)
    model, config = load_model(run_dir, checkpoint)
    core, _, _ = _open_env(config, sumo_id, None, num_envs=1)  # the run's task, as evaluate plays it
    env = _TracedEnv(core)
    try:
        play_episodes(model, env, episodes, seed, greedy)  # evaluate's episodes, batch of one
    finally:
        core.close()
    columns = ["episode", "step", "car_a", "car_b", "kind", "case", "sumo_adjacent"]
    frame = pd.DataFrame(env.rows)
    if frame.empty:
        return pd.DataFrame(columns=columns)
    return frame[columns + [c for c in frame.columns if c not in columns]]


def disagreement_cases(frame: pd.DataFrame) -> pd.DataFrame:
    """Pairs per (kind, case) of a :func:`disagreements` table (with a ``run`` column if given)."""
    keys = [k for k in ("run", "kind", "case") if k in frame.columns]
    if frame.empty:
        return pd.DataFrame(columns=[*keys, "pairs"]).set_index(keys)
    return frame.groupby(keys).size().rename("pairs").to_frame()


def compare(
    run_dirs: list[str | Path], level: str, episodes: int = 100, seed: int = 0, greedy: bool = False,
    checkpoint: str = "best", num_envs: int = 25, save_attention: bool = False, replace: bool = True,
) -> dict[str, pd.DataFrame]:
    """Evaluate each run on the grid and SUMO version of ``level``; see the module docstring.

    The run's own task overrides (``p_arrive``, ``n_max``, ...) are applied on all
    three envs, so each plays the task the policy was trained on. ``save_attention``
    keeps IMANet's attention of both evaluations (``attention.npz``). An evaluation
    that kept a greedy replay or attention weights is written with them again.
    Before any run is evaluated, every run's config is read and, with
    ``replace=False``, every evaluation it would replace is checked: one of the same
    checkpoint with other episodes or another seed is refused, all of them in one
    message (:func:`imanet_sumo.evaluate.lost_by_replacing`). A checkpoint that does
    not load, or a policy that does not fit the level, is found when its run is played.

    Raises:
        ValueError: unknown level, a run whose observation size does not fit the level.
        FileNotFoundError: a folder that is not a run.
        EvaluationKept: ``replace=False`` and an evaluation would be lost.
    """
    env_ids = eval_envs(level)
    if not run_dirs:
        raise ValueError("no run folder given")
    configs = {run_dir: _check_run(run_dir) for run_dir in map(Path, run_dirs)}
    settings = _settings(list(configs))
    targets = {(run_dir, env_id): evaluation_target(run_dir, env_id, checkpoint, greedy)
               for run_dir, config in configs.items() for env_id in env_ids if _runs_on(config, env_id)}
    # what each evaluation there kept beside its episodes is written again: (greedy replay, attention)
    keep = {key: (has_greedy_replay(folder), save_attention or (folder / runs.ATTENTION_FILE).is_file())
            for key, folder in targets.items()}
    if not replace:
        epochs = {run_dir: runs.checkpoint_epoch(run_dir, checkpoint) for run_dir in configs}
        lost = [lost_by_replacing(folder, epochs[key[0]], episodes, seed, greedy, *keep[key])
                for key, folder in targets.items()]
        if any(lost):
            raise EvaluationKept("; ".join(filter(None, lost)))
    side, agree, written = [], [], set()
    for run_dir, config in configs.items():
        row: dict[str, Any] = {"run": _label(config, settings[run_dir]), "agent": config["agent"],
                               "setting": settings[run_dir], "train_env": config["env_id"],
                               "overrides": runs.override_tag(config.get("overrides") or {}),
                               "obs_speed": bool(config.get("overrides", {}).get("obs_speed", False)),
                               "seed": config["seed"]}
        for env_id in env_ids:
            if not _runs_on(config, env_id):
                row.update({(env_id, name): float("nan") for name in METRICS.values()})
                continue
            # evaluate plays the run's own task there (p_arrive, n_max, obs_speed...: standard_overrides);
            # compare reads the sampled episodes only, but a replay or weights already there are kept
            replay, attention = keep[run_dir, env_id]
            summary = evaluate(run_dir, env_id=env_id, episodes=episodes, seed=seed, greedy=greedy,
                               checkpoint=checkpoint, num_envs=min(num_envs, episodes),
                               save_attention=attention, greedy_replay=replay)
            name = summary.get("folder", env_id)  # env_id+greedy for greedy actions
            written.add(name)
            folder = runs.evaluation_dir(run_dir, name, checkpoint)  # eval/ or eval-last/
            frame = pd.read_csv(folder / runs.EPISODES_FILE)
            for column, name in METRICS.items():
                row[(env_id, name)] = float(frame[column].mean()) if column in frame else float("nan")
            if env_spec(env_id).family in SUMO_FAMILIES:
                agree.append({"run": row["run"], "env": env_id, **agreement(folder)})
        side.append(row)
    side_by_side = pd.DataFrame(side).set_index("run")
    from analysis import load_episodes
    from analysis.report import evaluation_matrix

    episodes_frame = load_episodes([str(p) for p in run_dirs], checkpoint=checkpoint)  # the checkpoint compared
    episodes_frame = episodes_frame[episodes_frame["eval_env"].isin(written)]  # this comparison's folders only
    return {
        "side_by_side": side_by_side,
        "agreement": pd.DataFrame(agree).set_index(["run", "env"]),
        "matrix": evaluation_matrix(episodes_frame, "success"),
        "over_seeds": over_seeds(side_by_side),
    }


def _check_run(run_dir: Path) -> dict[str, Any]:
    """The config of a run compare can play (one trained on a level's layout)."""
    config = runs.load_config(run_dir)
    if env_spec(config["env_id"]).family == "sumo-intersection":
        raise ValueError(f"{str(run_dir)!r} was trained on sumo-intersection (a network of its own), not a "
                         f"grid layout: compare plays the grid, SUMO cell and kinematic versions of a level. "
                         "Evaluate it on another network with: imanet-sumo evaluate RUN --env sumo-intersection "
                         "--set net_file=OTHER.net.xml (the run's n_max, p_arrive... go with it; --set changes them)")
    return config


def over_seeds(side_by_side: pd.DataFrame) -> pd.DataFrame:
    """Mean and std (ddof 1) over seeds of every (env, metric) column of ``side_by_side``,
    per agent, setting, train env and env overrides (``obs_speed``, ``p_arrive``: other
    experiments, as in ``matrix``); columns ``(env, metric, "mean" | "std")`` and ``seeds``.
    A frame without the ``setting`` or ``overrides`` column has them empty."""
    keys = ["agent", "setting", "train_env", "overrides"]
    side_by_side = side_by_side.assign(**{k: "" for k in keys if k not in side_by_side.columns})
    values = [c for c in side_by_side.columns if isinstance(c, tuple)]
    groups = side_by_side.groupby(keys, sort=True)
    out = pd.concat({"mean": groups[values].mean(), "std": groups[values].std(ddof=1)}, axis=1)
    out.columns = pd.MultiIndex.from_tuples([(*c[1], c[0]) for c in out.columns])
    out = out[sorted(out.columns, key=lambda c: (values.index(c[:2]), c[2]))]
    out[("seeds", "", "")] = groups.size()
    return out


def format_tables(tables: dict[str, pd.DataFrame]) -> str:
    """The three tables as aligned text, for the terminal."""
    side = tables["side_by_side"].copy()
    keys = [c for c in side.columns if not isinstance(c, tuple)]
    side = side.drop(columns=keys)
    side.columns = pd.MultiIndex.from_tuples(side.columns)
    fmt = lambda v: f"{v:.3f}"  # noqa: E731
    seeds = tables.get("over_seeds")
    several = seeds is not None and (seeds[("seeds", "", "")] > 1).any()
    return (
        "Grid vs SUMO (cell and kinematic dynamics), same policy, same env seeds\n"
        + side.to_string(float_format=fmt)
        + ("\n\nMean and std over seeds\n" + seeds.to_string(float_format=fmt) if several else "")
        + "\n\nSUMO collisions vs grid-rule collisions on SUMO positions (pairs per decision step)\n"
        + tables["agreement"].to_string()
        + "\n\nSuccess rate, train env x eval env\n" + tables["matrix"].to_string(float_format=fmt) + "\n"
        + (_cases_text(tables["cases"]) if "cases" in tables else "")
    )


def _cases_text(cases: pd.DataFrame) -> str:
    head = ("\nDisagreeing pairs per case (compare --trace; the cases: imanet_sumo.compare.CASES; a SUMO pair "
            "one step after a same-cell pair of the same cars is one contact, not a disagreement, though the "
            "agreement table counts it as sumo_only)\n")
    return head + ("none in the traced episodes" if cases.empty else cases.to_string()) + "\n"


def write_tables(tables: dict[str, pd.DataFrame], out_dir: str | Path) -> list[Path]:
    """Write each table as CSV and all of them as ``compare.md`` (atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, frame in tables.items():
        flat = frame.copy()
        flat.columns = [" ".join(c) if isinstance(c, tuple) else str(c) for c in flat.columns]
        path = out / f"{name}.csv"
        runs.atomic_write_text(path, flat.to_csv(index=not isinstance(flat.index, pd.RangeIndex)))
        written.append(path)
    md = out / "compare.md"
    runs.atomic_write_text(md, "```\n" + format_tables(tables) + "```\n")
    return [*written, md]
