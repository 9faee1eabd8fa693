"""Whom do IMANet's cars listen to? Attention weight against distance and shared junctions.

Input (written by the evaluation as ``eval/<env_id>/attention.npz``, or passed as
arrays), for T recorded decision steps of N slots, steps of several episodes
concatenated in order:

============  =============  ===============================================
key           shape, dtype   meaning
============  =============  ===============================================
weights       [T, N, N] f    ``weights[t, i, j]``: weight that car i's attention
                             gives to car j's message at step t (eq. 18); rows
                             of live cars sum to 1 over the live j != i. The
                             diagonal and dead slots are ignored.
alive         [T, N] bool    slot holds a car at step t
positions     [T, N, 2] f    car position: SUMO (x, y) metres, or grid
                             (row, col); anything for dead slots. Optional if
                             ``cells`` is given (then distances are in cells).
junction      [T, N] int     id of the junction the car is in at step t, -1
                             off junctions. Optional: derived from ``cells``
                             and the level's layout when those are given.
cells         [T, N, 2] int  optional grid cell (row, col) of each car
episode       [T] int        optional episode of each step (default all 0)
============  =============  ===============================================

The evaluator (``imanet_sumo.evaluate``) stores the same arrays per episode:
``attention`` (an alias of ``weights``) [E, T, N, N], ``alive`` [E, T, N],
``length`` [E] and, where recorded, ``positions`` / ``cells`` [E, T, N, 2] and
``junction`` [E, T, N]; :func:`flatten_attention` turns that into the layout
above (steps past an episode's length dropped, ``episode`` = index e).

A pair (i, j) at step t *crosses the same junction next step* when both cars are
alive at t + 1 of the same episode and in the same junction then. Between two cars
in one slot there is always a dead step (docs/CONTRACTS.md), so alive at t and
t + 1 is the same car.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._io import new_figure, save_figure
from imanet_sumo.runs import ATTENTION_FILE
PAIR_COLUMNS = ("episode", "t", "i", "j", "weight", "distance", "same_junction_next", "n_others", "uniform")


def junctions_from_cells(cells: np.ndarray, level: str, grid_size: int | None = None) -> np.ndarray:
    """Junction index [...] of grid cells [..., 2] on ``level``'s layout, -1 off junctions."""
    from gridworld.junction_layout import build_layout

    layout = build_layout(level, grid_size)
    cells = np.asarray(cells, dtype=np.int64)
    g = layout.grid_size
    table = np.full((g, g), -1, dtype=np.int64)
    for k, block in enumerate(layout.junctions):
        for r, c in block:
            table[r, c] = k
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < g) & (cells[..., 1] >= 0) & (cells[..., 1] < g)
    out = np.full(cells.shape[:-1], -1, dtype=np.int64)
    out[inside] = table[cells[..., 0][inside], cells[..., 1][inside]]
    return out


def load_attention(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read an ``attention.npz`` (or the one in an ``eval/<env_id>/`` folder) as a dict of arrays.

    Raises:
        ValueError: the file does not exist or is not a readable npz.
    """
    path = Path(path)
    if path.is_dir():
        path = path / ATTENTION_FILE
    if not path.is_file():
        raise ValueError(f"attention file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError) as err:
        raise ValueError(f"attention file {str(path)!r} is not a readable npz ({err})") from None


def flatten_attention(data: dict[str, np.ndarray]) -> dict[str, np.ndarray | None]:
    """The arrays of an attention file in the [T, ...] layout of :func:`attention_pairs`.

    Accepts the per-step layout (``weights`` [T, N, N]) or the evaluator's
    per-episode one (``attention`` or ``weights`` [E, T, N, N], with ``length``
    [E]). Missing optional arrays are None.

    Raises:
        ValueError: no weights, or arrays whose shapes disagree.
    """
    weights = data.get("weights", data.get("attention"))
    if weights is None:
        raise ValueError(f"attention data has no 'weights' or 'attention' array; keys: {', '.join(sorted(data))}")
    weights = np.asarray(weights)
    keys = ("alive", "positions", "cells", "junction")
    if "alive" not in data:
        raise ValueError(f"attention data has no 'alive' array; keys: {', '.join(sorted(data))}")
    if weights.ndim == 3:
        return {"weights": weights, "episode": data.get("episode"), **{k: data.get(k) for k in keys}}
    if weights.ndim != 4:
        raise ValueError(f"attention weights shape {weights.shape}: must be [T, N, N] or [E, T, N, N]")
    e, t_max = weights.shape[:2]
    length = np.asarray(data.get("length", np.full(e, t_max)), dtype=np.int64)
    if length.shape != (e,) or (length < 0).any() or (length > t_max).any():
        raise ValueError(f"length {length.tolist()!r}: must be [E] = {(e,)} values in 0..{t_max}")
    # step t of episode e is kept when t < length[e]
    keep = np.arange(t_max)[None, :] < length[:, None]
    out: dict[str, np.ndarray | None] = {"weights": weights[keep], "episode": np.nonzero(keep)[0]}
    for k in keys:
        arr = data.get(k)
        if arr is not None:
            arr = np.asarray(arr)
            if arr.shape[:2] != (e, t_max):
                raise ValueError(f"{k} shape {arr.shape}: must start with [E, T] = {(e, t_max)}")
            arr = arr[keep]
        out[k] = arr
    return out


def attention_pairs(
    weights: np.ndarray,
    alive: np.ndarray,
    positions: np.ndarray | None = None,
    junction: np.ndarray | None = None,
    episode: np.ndarray | None = None,
    cells: np.ndarray | None = None,
    level: str | None = None,
    min_others: int = 2,
) -> pd.DataFrame:
    """One row per step and ordered pair of live cars (i listens, j speaks), i != j.

    Args:
        weights, alive, positions, junction, episode, cells: see the module docstring.
        level: with ``cells`` and no ``junction``, the Traffic Junction level whose
            layout gives the junctions.
        min_others: keep only steps where car i hears at least this many cars; with
            a single other car its weight is 1 whatever it attends to.

    Returns:
        Columns :data:`PAIR_COLUMNS`: ``t`` indexes the [T] arrays, ``distance`` between the two cars,
        ``same_junction_next`` (bool; False where no junction data), ``n_others``
        (live cars i hears) and ``uniform`` = 1 / n_others, the weight of an agent
        that listens to all alike.

    Raises:
        ValueError: arrays of inconsistent shapes, or neither positions nor cells.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 3 or w.shape[1] != w.shape[2]:
        raise ValueError(f"weights shape {w.shape}: must be [T, N, N]")
    t_len, n = w.shape[:2]
    alive = np.asarray(alive, dtype=bool)
    if alive.shape != (t_len, n):
        raise ValueError(f"alive shape {alive.shape}: must be [T, N] = {(t_len, n)}")
    if positions is None:
        if cells is None:
            raise ValueError("attention_pairs needs positions [T, N, 2] or cells [T, N, 2]; got neither")
        positions = cells
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (t_len, n, 2):
        raise ValueError(f"positions shape {pos.shape}: must be [T, N, 2] = {(t_len, n, 2)}")
    if junction is None and cells is not None and level is not None:
        junction = junctions_from_cells(cells, level)
    if junction is not None:
        junction = np.asarray(junction, dtype=np.int64)
        if junction.shape != (t_len, n):
            raise ValueError(f"junction shape {junction.shape}: must be [T, N] = {(t_len, n)}")
    ep = np.zeros(t_len, dtype=np.int64) if episode is None else np.asarray(episode, dtype=np.int64)
    if ep.shape != (t_len,):
        raise ValueError(f"episode shape {ep.shape}: must be [T] = {(t_len,)}")
    if isinstance(min_others, bool) or not isinstance(min_others, (int, np.integer)) or min_others < 1:
        raise ValueError(f"min_others={min_others!r}: must be an integer >= 1")

    pair = alive[:, :, None] & alive[:, None, :] & ~np.eye(n, dtype=bool)[None]
    n_others = pair.sum(axis=2)  # [T, N]
    pair &= (n_others >= min_others)[:, :, None]
    same_next = np.zeros_like(pair)
    if junction is not None and t_len > 1:
        nxt_alive = alive[1:]
        nxt_j = junction[1:]
        same = (
            (ep[1:] == ep[:-1])[:, None, None]
            & nxt_alive[:, :, None] & nxt_alive[:, None, :]
            & (nxt_j[:, :, None] == nxt_j[:, None, :]) & (nxt_j[:, :, None] >= 0)
        )
        same_next[:-1] = same
    t, i, j = np.nonzero(pair)
    dist = np.linalg.norm(pos[t, i] - pos[t, j], axis=1)
    others = n_others[t, i]
    return pd.DataFrame({
        "episode": ep[t], "t": t, "i": i, "j": j,
        "weight": w[t, i, j], "distance": dist,
        "same_junction_next": same_next[t, i, j],
        "n_others": others, "uniform": 1.0 / np.maximum(others, 1),
    }, columns=list(PAIR_COLUMNS))


def _summary(groups) -> pd.DataFrame:
    out = groups.agg(pairs=("weight", "size"), mean_weight=("weight", "mean"),
                     std_weight=("weight", "std"), mean_uniform=("uniform", "mean"))
    out["ratio"] = out["mean_weight"] / out["mean_uniform"]
    return out


def attention_by_distance(pairs: pd.DataFrame, bins=None) -> pd.DataFrame:
    """Mean attention weight per distance bin.

    Args:
        pairs: the frame of :func:`attention_pairs`.
        bins: increasing bin edges (left-closed intervals ``[a, b)``); default 10
            equal bins from 0 to just above the largest distance.

    Returns:
        Columns ``bin_left, bin_right, pairs, mean_weight, std_weight,
        mean_uniform, ratio`` (mean weight / mean uniform weight: above 1, cars at
        that distance get more than an equal share); empty bins are left out.

    Raises:
        ValueError: ``bins`` not increasing or with fewer than 2 edges.
    """
    if bins is None:
        top = float(pairs["distance"].max()) if len(pairs) else 1.0
        bins = np.linspace(0.0, np.nextafter(max(top, 1e-9), np.inf), 11)
    edges = np.asarray(bins, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"bins={list(edges)!r}: must be at least 2 strictly increasing edges")
    k = np.searchsorted(edges, pairs["distance"].to_numpy(), side="right") - 1
    keep = (k >= 0) & (k < edges.size - 1)
    frame = pairs[keep].assign(bin=k[keep])
    out = _summary(frame.groupby("bin", sort=True)).reset_index()
    out.insert(1, "bin_left", edges[out["bin"].to_numpy()])
    out.insert(2, "bin_right", edges[out["bin"].to_numpy() + 1])
    return out.drop(columns="bin")


def attention_by_junction(pairs: pd.DataFrame) -> pd.DataFrame:
    """Mean attention weight for pairs that do / do not cross the same junction next step.

    Returns:
        Index-free frame with ``same_junction_next`` (False, True) and the columns of
        :func:`attention_by_distance` after the bin edges.
    """
    return _summary(pairs.groupby("same_junction_next", sort=True)).reset_index()


def plot_attention(pairs: pd.DataFrame, path: str | os.PathLike, bins=None, title: str = "IMANet attention") -> Path:
    """Two panels: mean weight against distance (± standard error), and against sharing a junction next step.

    The dashed line / grey bars are the uniform weight 1 / n_others of a car that
    listens to all alike.
    """
    by_d = attention_by_distance(pairs, bins)
    by_j = attention_by_junction(pairs)
    fig = new_figure(9.0, 3.6)
    left, right = fig.subplots(1, 2, width_ratios=[2, 1])
    if len(by_d):
        mid = (by_d["bin_left"] + by_d["bin_right"]) / 2
        se = by_d["std_weight"].fillna(0.0) / np.sqrt(by_d["pairs"])
        left.errorbar(mid, by_d["mean_weight"], yerr=se, marker="o", capsize=3, label="mean weight")
        left.plot(mid, by_d["mean_uniform"], ls="--", color="0.4", label="uniform 1/n")
        left.legend(fontsize="small")
    left.set_xlabel("distance between the two cars")
    left.set_ylabel("attention weight of i on j")
    left.grid(alpha=0.3)
    labels = []
    for x, flag in enumerate((False, True)):
        row = by_j[by_j["same_junction_next"] == flag]
        count = int(row["pairs"].iloc[0]) if len(row) else 0
        labels.append(f"{'yes' if flag else 'no'}\n(n={count})")
        if count:
            right.bar(x - 0.2, row["mean_weight"].iloc[0], width=0.4, color="C0", label="mean weight")
            right.bar(x + 0.2, row["mean_uniform"].iloc[0], width=0.4, color="0.7", label="uniform 1/n")
    handles, names = right.get_legend_handles_labels()
    if handles:
        right.legend(handles[:2], names[:2], fontsize="small")
    right.set_xticks([0, 1], labels)
    right.set_xlabel("same junction next step")
    fig.suptitle(f"{title} ({len(pairs)} listener-speaker pairs)")
    return save_figure(fig, path)
