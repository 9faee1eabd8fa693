"""Learning curves: mean ± std over seeds of a progress.csv metric against the epoch.

Like the paper's Figures 9 (average reward) and 10 (steps taken): one figure per
env, every agent in it, one panel per metric, a line for the mean over seeds and a
band of ± one std. Runs of one agent with different trainer settings (the
``setting`` of :mod:`analysis.runs`) are separate lines, never averaged together.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._io import new_figure, save_figure
from analysis.tables import AGENT_NAMES

#: metrics drawn by default, with their axis labels.
CURVE_METRICS = {"reward": "average reward", "steps": "steps taken", "success": "success rate",
                 "collisions": "collisions per episode"}


def _check_smooth(smooth: int) -> int:
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 1:
        raise ValueError(f"smooth={smooth!r}: the smoothing window must be an integer >= 1 (1 = none)")
    return int(smooth)


def curve_table(runs: pd.DataFrame, metric: str, smooth: int = 1, ddof: int = 1) -> pd.DataFrame:
    """The numbers behind the curves of ``metric``.

    Each run's series is first smoothed with a trailing rolling mean of ``smooth``
    epochs (shorter at the start), then mean and std are taken over the runs of one
    env, agent and setting that reached that epoch.

    Args:
        runs: the frame of :func:`analysis.runs.load_runs`.
        metric: a progress.csv column, e.g. ``reward``.
        smooth: rolling window in epochs (1: none).
        ddof: delta degrees of freedom of the std (1: sample std; NaN for one run).

    Returns:
        Columns ``env_id, agent, setting, epoch, mean, std, n`` (n = runs at that epoch).

    Raises:
        ValueError: ``metric`` is not a column of ``runs``, or a bad ``smooth``.
    """
    smooth = _check_smooth(smooth)
    if metric not in runs.columns:
        raise ValueError(f"metric {metric!r} is not a progress column; columns: {', '.join(map(str, runs.columns))}")
    keys = ["env_id", "agent", "setting", "epoch"]
    cols = [*keys, "mean", "std", "n"]
    if runs.empty:
        return pd.DataFrame(columns=cols)
    frame = runs[["run", *keys, metric]].copy()
    frame[metric] = pd.to_numeric(frame[metric], errors="coerce")
    frame = frame.sort_values(["run", "epoch"], kind="stable")
    frame["value"] = frame.groupby("run", sort=False)[metric].transform(lambda s: s.rolling(smooth, min_periods=1).mean())
    grouped = frame.groupby(keys, sort=True)["value"]
    out = grouped.agg(mean="mean", n="count").reset_index()
    out["std"] = grouped.std(ddof=ddof).to_numpy()
    return out[cols]


def learning_curve_table(runs: pd.DataFrame, env_id: str, metrics: tuple[str, ...] = tuple(CURVE_METRICS),
                         smooth: int = 1) -> pd.DataFrame:
    """The numbers behind the figure of ``env_id``, long form: :func:`curve_table` of each
    recorded metric (the same ones the figure draws), with a ``metric`` column.

    Raises:
        ValueError: no run of ``env_id`` in ``runs``, or none of ``metrics`` recorded.
    """
    sel = runs[runs["env_id"] == env_id]
    shown = _shown_metrics(runs, sel, env_id, metrics)
    tables = [curve_table(sel, m, smooth=smooth).assign(metric=m) for m in shown]
    out = pd.concat(tables, ignore_index=True)
    return out[["env_id", "agent", "setting", "metric", "epoch", "mean", "std", "n"]]


def _shown_metrics(runs: pd.DataFrame, sel: pd.DataFrame, env_id: str, metrics: tuple[str, ...]) -> list[str]:
    if sel.empty:
        known = ", ".join(sorted(runs["env_id"].unique())) or "none"
        raise ValueError(f"env_id {env_id!r} has no runs here; envs with runs: {known}")
    values = {m: pd.to_numeric(sel[m], errors="coerce").dropna() for m in metrics if m in sel.columns}
    recorded = [m for m in metrics if m in values and not values[m].empty]
    # A constant panel says nothing, unless every recorded metric is constant.
    shown = [m for m in recorded if values[m].nunique() > 1] or recorded
    if not shown:
        raise ValueError(f"none of the metrics {', '.join(metrics)} is recorded in the runs of {env_id!r}")
    return shown


def line_label(agent: str, setting: str, n: int) -> str:
    """The legend of one line: ``"IMANet [entropy_coef=0.02] (5 seeds)"``, no brackets without a setting."""
    name = AGENT_NAMES.get(str(agent).lower(), agent)
    return f"{name}{f' [{setting}]' if setting else ''} ({n} seed{'s' if n != 1 else ''})"


def plot_learning_curves(
    runs: pd.DataFrame,
    env_id: str,
    path: str | os.PathLike,
    metrics: tuple[str, ...] = tuple(CURVE_METRICS),
    smooth: int = 1,
) -> Path:
    """Draw the learning curves of ``env_id`` (one panel per metric, a line per agent and setting) to a PNG.

    Metrics that the runs do not record (absent or all empty) are left out, and
    so are those that never change (steps on the Traffic Junction, always T_max)
    when another metric does.

    Raises:
        ValueError: no run of ``env_id`` in ``runs``, or none of ``metrics`` recorded.
    """
    sel = runs[runs["env_id"] == env_id]
    shown = _shown_metrics(runs, sel, env_id, metrics)
    # One colour per (agent, setting) line, the same in every panel.
    colours = {line: f"C{i}" for i, line in enumerate(sorted(set(zip(sel["agent"], sel["setting"]))))}
    # The legend goes under the panels: labels with settings are too long to sit inside one.
    # As many columns as fit the figure's width (about 0.065 in per character at
    # "small", plus the line sample), so that no label is cut at the edges.
    width = 4.2 * len(shown)
    longest = max(len(line_label(a, st, 99)) for a, st in colours)
    ncol = max(1, min(3, len(colours), int(width // (0.065 * longest + 0.7))))
    fig = new_figure(width, 3.4 + 0.22 * -(-len(colours) // ncol))
    axes = fig.subplots(1, len(shown), squeeze=False)[0]
    for ax, metric in zip(axes, shown):
        table = curve_table(sel, metric, smooth=smooth)
        for (agent, setting), curve in table.groupby(["agent", "setting"], sort=True):
            colour = colours[(agent, setting)]
            ax.plot(curve["epoch"], curve["mean"], color=colour, lw=1.5,
                    label=line_label(agent, setting, int(curve["n"].max())))
            std = curve["std"].fillna(0.0)
            ax.fill_between(curve["epoch"], curve["mean"] - std, curve["mean"] + std, color=colour, alpha=0.2, lw=0)
        ax.set_xlabel("epoch")
        ax.set_ylabel(CURVE_METRICS.get(metric, metric))
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=ncol, fontsize="small")
    smooth_note = f", rolling mean of {smooth} epochs" if smooth > 1 else ""
    fig.suptitle(f"{env_id}: mean ± std over seeds{smooth_note}")
    return save_figure(fig, path)
