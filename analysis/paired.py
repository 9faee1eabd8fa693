"""Paired differences by seed: agent A minus agent B, seed for seed.

Two agents trained on one env with the same seed meet the same env seeds in
training and (with one evaluation seed) the same evaluation episodes, so the
difference of their final values seed by seed removes much of what the seeds
share; its mean, its spread and the count of seeds on which A is ahead say more
than two means ± std side by side.

Who is paired: runs of one training env, one set of env overrides, one set of
trainer settings (the run's ``train`` column of :mod:`analysis.runs`: every
``config["train"]`` key that makes an experiment, epochs included, apart from
the reward and the arrival curriculum of :data:`RECIPE_KEYS`), one basis of
their final value (evaluation or progress, :func:`analysis.tables.final_metrics`; an evaluation on the run's
own training env; the report adds ``eval-last``, the last checkpoint's evaluation) and one number of epochs trained. So a pair differs in its
agent, its model options (an ablation such as ``attention=uniform``), its
reward or (two settings of one agent) its arrival curriculum, and in nothing
else the trainer did. The reward counts with the agent:
CommNet's own recipe is the team mean, the others' individual rewards, and
CommNet on individual rewards is a second setting of CommNet. Within that, every two (agent, setting) groups with at least ``min_seeds``
seeds in common make a pair, over the seeds they share. A is the agent first in
:data:`PAIR_ORDER` (IMANet, the paper's subject, before the baselines); two
settings of one agent go by their labels.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd

from analysis.tables import curriculum_of, int_at_least
from imanet_sumo.runs import TRAIN_OPTIONAL

#: who is A in a pair: the earlier agent here (agents not listed come after, by name).
PAIR_ORDER = ("imanet", "tarmac", "ic3net", "commnet", "nc")
#: what pairs must share (besides a seed); "train" without RECIPE_KEYS.
PAIR_KEYS = ("env_id", "overrides", "train", "basis", "epochs")
#: config["train"] keys that belong to an agent's recipe, and so may differ within a pair: the
#: reward, and the arrival curriculum (only between two settings of one agent: two agents
#: are paired only where both trained with the same curriculum, or both without).
RECIPE_KEYS = ("reward_mode", *TRAIN_OPTIONAL)
COLUMNS = ("metric", *PAIR_KEYS, "a_agent", "a_setting", "b_agent", "b_setting", "seeds", "n_seeds",
           "a_runs", "b_runs", "mean", "std", "ahead", "behind", "per_seed")


def _rank(group: tuple[str, str]) -> tuple:
    agent = str(group[0]).lower()
    place = PAIR_ORDER.index(agent) if agent in PAIR_ORDER else len(PAIR_ORDER)
    return place, agent, str(group[1])


def _trainer_settings(train) -> str:
    """A run's ``train`` column without :data:`RECIPE_KEYS` (canonical JSON; text that is not JSON as it is)."""
    try:
        settings = json.loads(train)
    except (TypeError, ValueError):
        return "" if pd.isna(train) else str(train)
    if not isinstance(settings, dict):
        return str(train)
    return json.dumps({k: v for k, v in settings.items() if k not in RECIPE_KEYS}, sort_keys=True)


def paired_differences(final: pd.DataFrame, metric: str = "success", min_seeds: int = 2,
                       digits: int = 3) -> pd.DataFrame:
    """A - B of ``metric`` per seed, for every two agents (or settings) that can be paired.

    Args:
        final: the frame of :func:`analysis.tables.final_metrics` (or its ``final.csv``).
        metric: one of its value columns (``success``, ``steps``, ``reward``), in its units.
        min_seeds: the fewest shared seeds that make a pair (a spread needs two).
        digits: decimals of the differences in ``per_seed``.

    Returns:
        One row per pair, columns :data:`COLUMNS`: ``train`` the trainer settings
        both share (without :data:`RECIPE_KEYS`), ``seeds`` the shared seeds
        (``"0,1,2"``), ``n_seeds`` their count, ``a_runs`` / ``b_runs`` the runs
        behind them (more than ``n_seeds`` where a seed was run twice: its runs
        count with their mean), ``mean`` and ``std`` (sample, ddof 1) of the
        per-seed differences, ``ahead`` / ``behind`` how many seeds A is above /
        below B on (equal values are neither), and ``per_seed`` the differences
        in seed order. Runs without a value of ``metric`` are left out.

    Raises:
        ValueError: ``metric`` or a column of :data:`PAIR_KEYS` is not in ``final``;
            a bad ``min_seeds`` or ``digits``.
    """
    missing = [c for c in (metric, *PAIR_KEYS, "agent", "setting", "seed") if c not in final.columns]
    if missing:
        raise ValueError(f"final values without the column(s) {', '.join(missing)}; columns: "
                         f"{', '.join(map(str, final.columns))}")
    min_seeds = int_at_least(min_seeds, "min_seeds", "the fewest shared seeds")
    digits = int_at_least(digits, "digits", "the decimals shown", minimum=0)
    values = final.assign(value=pd.to_numeric(final[metric], errors="coerce"),
                          # final.csv read back gives NaN for an empty setting or overrides
                          setting=final["setting"].fillna("").astype(str),
                          overrides=final["overrides"].fillna("").astype(str),
                          train=final["train"].map(_trainer_settings),
                          curriculum=final["train"].map(lambda t: json.dumps(curriculum_of(t), sort_keys=True)))
    values = values.dropna(subset=["value"])
    rows = []
    for keys, frame in values.groupby(list(PAIR_KEYS), sort=True, dropna=False):
        per_seed = {group: runs.groupby("seed")["value"].agg(["mean", "size"])
                    for group, runs in frame.groupby(["agent", "setting", "curriculum"], sort=False)}
        for a, b in itertools.combinations(sorted(per_seed, key=_rank), 2):
            if a[0] != b[0] and a[2] != b[2]:
                continue  # two agents, one with a curriculum: two differences at once
            shared = per_seed[a].index.intersection(per_seed[b].index).sort_values()
            if len(shared) < min_seeds:
                continue
            va, vb = per_seed[a].loc[shared, "mean"].to_numpy(float), per_seed[b].loc[shared, "mean"].to_numpy(float)
            diff = va - vb
            tie = np.isclose(va, vb, rtol=1e-9, atol=1e-12)  # 0.1 + 0.2 against 0.3 is a tie
            rows.append({"metric": metric, **dict(zip(PAIR_KEYS, keys)),
                         "a_agent": a[0], "a_setting": a[1], "b_agent": b[0], "b_setting": b[1],
                         "seeds": ",".join(str(s) for s in shared), "n_seeds": len(shared),
                         "a_runs": int(per_seed[a].loc[shared, "size"].sum()),
                         "b_runs": int(per_seed[b].loc[shared, "size"].sum()),
                         "mean": float(diff.mean()), "std": float(diff.std(ddof=1)) if len(diff) > 1 else np.nan,
                         "ahead": int(((diff > 0) & ~tie).sum()), "behind": int(((diff < 0) & ~tie).sum()),
                         "per_seed": ", ".join(f"{0.0 if t else d:+.{digits}f}" for d, t in zip(diff, tie))})
    return pd.DataFrame(rows, columns=list(COLUMNS))
