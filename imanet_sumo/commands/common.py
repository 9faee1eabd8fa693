"""Argument helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import json
from typing import Any


_PYTHON_WORDS = {"true": True, "false": False, "none": None, "null": None}


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """Turn ``["p_arrive=0.3", "n_max=5"]`` into ``{"p_arrive": 0.3, "n_max": 5}``.

    Values are read as JSON where they parse (numbers, true/false, null), else
    kept as strings, so ``backend=traci`` needs no quotes. ``True``, ``False`` and
    ``None`` in any case are the booleans and None too (Python's spelling, which
    error messages use).
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item!r}: must be KEY=VALUE, e.g. --set p_arrive=0.3")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = _PYTHON_WORDS.get(raw.lower(), raw)
    return out


def add_override_argument(parser: argparse.ArgumentParser, note: str = "") -> None:
    """The ``--set KEY=VALUE`` option that passes env overrides (see ``imanet-sumo envs``)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        metavar="KEY=VALUE",
        help="override an env parameter (repeatable), e.g. --set p_arrive=0.3; "
        "'imanet-sumo envs' lists the parameters of each env" + note,
    )


def summary_table(rows: list[dict]) -> str:
    """Mean and std (over rows) of every numeric metric, as an aligned text table."""
    import pandas as pd

    frame = pd.DataFrame(rows).apply(pd.to_numeric, errors="coerce").astype(float)
    stats = pd.DataFrame({"mean": frame.mean(), "std": frame.std(ddof=0)})
    return stats.to_string(float_format=lambda v: f"{v:.4f}")
