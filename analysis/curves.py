"""Learning curves: mean ± std over seeds of a progress.csv metric against the epoch.

Like the paper's Figures 9 (average reward) and 10 (steps taken): one figure per
env, every agent in it, one panel per metric, a line for the mean over seeds and a
band of ± one std. Runs of one agent with different trainer settings (the
``setting`` of :mod:`analysis.runs`) are separate lines, never averaged together.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from analysis._io import new_figure, save_figure
from analysis.runs import short_overrides
from analysis.tables import int_at_least, display_name

#: metrics drawn by default, with their axis labels.
CURVE_METRICS = {"reward": "average reward", "steps": "steps taken", "success": "success rate",
                 "collisions": "collisions per episode"}


def _check_smooth(smooth: int) -> int:
    return int_at_least(smooth, "smooth", "the smoothing window", note=" (1 = none)")


def curve_table(runs: pd.DataFrame, metric: str, smooth: int = 1, ddof: int = 1) -> pd.DataFrame:
    """The numbers behind the curves of ``metric``.

    Each run's series is first smoothed with a trailing rolling mean of ``smooth``
    epochs (shorter at the start), then mean and std are taken over the runs of one
    env, agent, setting and env overrides that reached that epoch (runs with other
    overrides, such as another network, are another experiment).

    Args:
        runs: the frame of :func:`analysis.runs.load_runs`.
        metric: a progress.csv column, e.g. ``reward``.
        smooth: rolling window in epochs (1: none).
        ddof: delta degrees of freedom of the std (1: sample std; NaN for one run).

    Returns:
        Columns ``env_id, agent, setting, overrides, epoch, mean, std, n_runs`` (runs at that epoch;
        ``overrides`` only where ``runs`` has that column).

    Raises:
        ValueError: ``metric`` is not a column of ``runs``, or a bad ``smooth``.
    """
    smooth = _check_smooth(smooth)
    if metric not in runs.columns:
        raise ValueError(f"metric {metric!r} is not a progress column; columns: {', '.join(map(str, runs.columns))}")
    keys = ["env_id", "agent", "setting", *(["overrides"] if "overrides" in runs.columns else []), "epoch"]
    cols = [*keys, "mean", "std", "n_runs"]
    if runs.empty:
        return pd.DataFrame(columns=cols)
    frame = runs[["run", *keys, metric]].copy()
    frame[metric] = pd.to_numeric(frame[metric], errors="coerce")
    frame = frame.sort_values(["run", "epoch"], kind="stable")
    frame["value"] = frame.groupby("run", sort=False)[metric].transform(lambda s: s.rolling(smooth, min_periods=1).mean())
    grouped = frame.groupby(keys, sort=True)["value"]
    out = grouped.agg(mean="mean", n_runs="count").reset_index()
    out["std"] = grouped.std(ddof=ddof).to_numpy()
    return out[cols]


def learning_curve_table(runs: pd.DataFrame, env_id: str, metrics: tuple[str, ...] = tuple(CURVE_METRICS),
                         smooth: int = 1) -> pd.DataFrame:
    """The numbers the figure of ``env_id`` draws, long form.

    Args:
        runs: the frame of :func:`analysis.runs.load_runs`.
        env_id: the training env.
        metrics: progress.csv columns; those the runs do not record are left out, and
            so are those that never change (steps on the Traffic Junction, always
            T_max) when another one does.
        smooth: rolling window in epochs (1: none).

    Returns:
        :func:`curve_table` of each metric kept, one below the other, with a ``metric`` column.

    Raises:
        ValueError: no run of ``env_id`` in ``runs``, none of ``metrics`` recorded, or a bad ``smooth``.
    """
    smooth = _check_smooth(smooth)
    sel = runs[runs["env_id"] == env_id]
    if sel.empty:
        known = ", ".join(sorted(runs["env_id"].unique())) or "none"
        raise ValueError(f"env_id {env_id!r} has no runs here; envs with runs: {known}")
    values = {m: pd.to_numeric(sel[m], errors="coerce").dropna() for m in metrics if m in sel.columns}
    recorded = [m for m in metrics if m in values and not values[m].empty]
    # A constant panel says nothing, unless every recorded metric is constant.
    shown = [m for m in recorded if values[m].nunique() > 1] or recorded
    if not shown:
        raise ValueError(f"none of the metrics {', '.join(metrics)} is recorded in the runs of {env_id!r}")
    out = pd.concat([curve_table(sel, m, smooth=smooth).assign(metric=m) for m in shown], ignore_index=True)
    return out[["metric", *(c for c in out.columns if c != "metric")]]


def line_label(agent: str, setting: str, n: int | None = None, overrides: str = "") -> str:
    """The legend of one line: ``"IMANet [entropy_coef=0.02] (5 seeds)"``: the setting and the
    env overrides (canonical JSON) in brackets where there are any, the seed count where ``n`` is given."""
    extra = ", ".join(part for part in (setting, short_overrides(overrides)) if part)
    count = "" if n is None else f" ({n} seed{'s' if n != 1 else ''})"
    return f"{display_name(agent)}{f' [{extra}]' if extra else ''}{count}"


def plot_learning_curves(
    runs: pd.DataFrame,
    env_id: str,
    path: str | os.PathLike,
    metrics: tuple[str, ...] = tuple(CURVE_METRICS),
    smooth: int = 1,
    table: pd.DataFrame | None = None,
) -> Path:
    """Draw the learning curves of ``env_id`` (one panel per metric, a line per agent, setting and
    env overrides) to a PNG.

    The numbers are :func:`learning_curve_table`'s (which metrics, and why some are
    left out); pass its result as ``table`` to draw exactly those (``smooth`` then only
    titles the figure).

    Raises:
        ValueError: no run of ``env_id`` in ``runs``, or none of ``metrics`` recorded
            (without ``table``); an empty ``table``.
    """
    if table is None:
        table = learning_curve_table(runs, env_id, metrics, smooth=smooth)
    if table.empty:
        raise ValueError(f"no curve numbers to draw for {env_id!r}: the table is empty")
    if "overrides" not in table:
        table = table.assign(overrides="")
    shown = list(dict.fromkeys(table["metric"]))
    lines = ["agent", "setting", "overrides"]
    # One colour per line, the same in every panel.
    colours = {line: f"C{i}" for i, line in enumerate(sorted(set(map(tuple, table[lines].to_numpy().tolist()))))}
    # The legend goes under the panels: labels with settings are too long to sit inside one.
    # As many columns as fit the figure's width (about 0.065 in per character at
    # "small", plus the line sample), so that no label is cut at the edges.
    width = 4.2 * len(shown)
    longest = max(len(line_label(a, st, 99, ov)) for a, st, ov in colours)
    ncol = max(1, min(3, len(colours), int(width // (0.065 * longest + 0.7))))
    fig = new_figure(width, 3.4 + 0.22 * -(-len(colours) // ncol))
    axes = fig.subplots(1, len(shown), squeeze=False)[0]
    for ax, metric in zip(axes, shown):
        for line, curve in table[table["metric"] == metric].groupby(lines, sort=True):
            colour = colours[line]
            ax.plot(curve["epoch"], curve["mean"], color=colour, lw=1.5,
                    label=line_label(line[0], line[1], int(curve["n_runs"].max()), line[2]))
            std = curve["std"].fillna(0.0)
            ax.fill_between(curve["epoch"], curve["mean"] - std, curve["mean"] + std, color=colour, alpha=0.2, lw=0)
        ax.set_xlabel("epoch")
        ax.set_ylabel(CURVE_METRICS.get(metric, metric))
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=ncol, fontsize="small")
    smooth_note = f", rolling mean of {smooth} epochs" if smooth > 1 else ""
    fig.suptitle(f"{env_id}: mean ± std over seeds{smooth_note}")
    return save_figure(fig, path)
