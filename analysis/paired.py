"""Paired differences by seed: agent A minus agent B, seed for seed.

Two agents trained on one env with the same seed meet the same env seeds in
training and (with one evaluation seed) the same evaluation episodes, so the
difference of their final values seed by seed removes much of what the seeds
share; its mean, its spread and the count of seeds on which A is ahead say more
than two means ± std side by side.

Who is paired: runs of one training env, one set of env overrides, one basis of
their final value (evaluation or progress, :func:`analysis.tables.final_metrics`)
and one number of epochs trained. Within that, every two (agent, setting) groups
(:mod:`analysis.runs`) with at least two seeds in common make a pair, over the
seeds they share. A is the agent first in :data:`PAIR_ORDER` (IMANet, the paper's
subject, before the baselines); two settings of one agent go by their labels.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

#: who is A in a pair: the earlier agent here (agents not listed come after, by name).
PAIR_ORDER = ("imanet", "tarmac", "ic3net", "commnet", "nc")
#: what makes runs comparable at all (besides sharing a seed).
PAIR_KEYS = ("env_id", "overrides", "basis", "epochs")
COLUMNS = (*PAIR_KEYS, "a_agent", "a_setting", "b_agent", "b_setting", "seeds", "n", "mean", "std",
           "ahead", "behind", "per_seed")


def _rank(agent: str, setting: str) -> tuple:
    agent = str(agent)
    place = PAIR_ORDER.index(agent) if agent in PAIR_ORDER else len(PAIR_ORDER)
    return place, agent, str(setting)


def paired_differences(final: pd.DataFrame, metric: str = "success", min_seeds: int = 2,
                       digits: int = 3) -> pd.DataFrame:
    """A - B of ``metric`` per seed, for every pair of agents (and settings) that can be paired.

    Args:
        final: the frame of :func:`analysis.tables.final_metrics`.
        metric: one of its value columns (``success``, ``steps``, ``reward``), in its units.
        min_seeds: the fewest shared seeds that make a pair (a spread needs two).
        digits: decimals of the differences in ``per_seed``.

    Returns:
        One row per pair, columns :data:`COLUMNS`: ``seeds`` the shared seeds
        (``"0,1,2"``), ``n`` their count, ``mean`` and ``std`` (sample, ddof 1) of
        the per-seed differences, ``ahead`` / ``behind`` the seeds on which A is
        above / below B, and ``per_seed`` the differences in seed order. A seed
        with two runs in one group (two copies of a run) counts with their mean.

    Raises:
        ValueError: ``metric`` is not a column of ``final``, or ``min_seeds`` < 1.
    """
    if metric not in final.columns:
        raise ValueError(f"metric {metric!r} is not a column of the final values; columns: "
                         f"{', '.join(map(str, final.columns))}")
    if isinstance(min_seeds, bool) or not isinstance(min_seeds, (int, np.integer)) or min_seeds < 1:
        raise ValueError(f"min_seeds={min_seeds!r}: must be an integer >= 1")
    rows = []
    values = final.assign(value=pd.to_numeric(final[metric], errors="coerce")).dropna(subset=["value"])
    for keys, frame in values.groupby(list(PAIR_KEYS), sort=True, dropna=False):
        by_group = {group: seeds.groupby("seed")["value"].mean()
                    for group, seeds in frame.groupby(["agent", "setting"], sort=False)}
        for a, b in itertools.combinations(sorted(by_group, key=lambda g: _rank(*g)), 2):
            shared = by_group[a].index.intersection(by_group[b].index).sort_values()
            if len(shared) < min_seeds:
                continue
            diff = (by_group[a][shared] - by_group[b][shared]).to_numpy(dtype=float)
            rows.append({**dict(zip(PAIR_KEYS, keys)), "a_agent": a[0], "a_setting": a[1],
                         "b_agent": b[0], "b_setting": b[1], "seeds": ",".join(str(int(s)) for s in shared),
                         "n": len(shared), "mean": float(diff.mean()),
                         "std": float(diff.std(ddof=1)) if len(diff) > 1 else np.nan,
                         "ahead": int((diff > 0).sum()), "behind": int((diff < 0).sum()),
                         "per_seed": ", ".join(f"{d:+.{digits}f}" for d in diff)})
    return pd.DataFrame(rows, columns=list(COLUMNS))
