"""Atomic writes of analysis outputs (:func:`imanet_sumo.runs.atomic_write`): a temp file
in the target folder, then rename.

A report folder is read while it is being rebuilt (a browser, a second command),
so no output file may ever be seen half-written.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from imanet_sumo.runs import atomic_write  # the one atomic write (the run-folder module owns it)

TABLE_FORMATS = (".csv", ".parquet")


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    return atomic_write(path, write)


def write_table(frame: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Write ``frame`` atomically as CSV or Parquet, chosen by the file extension.

    Raises:
        ValueError: the extension is neither ``.csv`` nor ``.parquet``.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in TABLE_FORMATS:
        raise ValueError(f"table file {str(path)!r}: extension {suffix!r} is not one of {', '.join(TABLE_FORMATS)}")
    if suffix == ".csv":
        return atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False))
    return atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))


def new_figure(width: float, height: float):
    """A matplotlib :class:`~matplotlib.figure.Figure` of ``width`` x ``height`` inches.

    Built without pyplot, so it renders with Agg whatever backend the caller's
    process has selected, and no global figure list keeps it alive.
    """
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def save_figure(fig, path: str | os.PathLike, dpi: int = 100) -> Path:
    """Save a matplotlib figure atomically as PNG."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
