"""Argument helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Iterable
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


def flag(name: str) -> str:
    """The command-line flag of a library keyword: ``hidden_size`` -> ``--hidden-size``."""
    return "--" + name.replace("_", "-")


def named_as_flags(error: ValueError, names: Iterable[str]) -> ValueError:
    """``error`` with the library keywords ``names`` written as the flags that set them.

    The library's checks name a value as its keyword (``epochs=0``); a command names
    it as the user typed it (``--epochs=0``). ``NAME=`` is rewritten for every name,
    a bare name only where it holds an underscore (``give curriculum_end too``), so
    that plain words such as "epochs" in the rest of a message stay words.
    """
    names = sorted(set(names), key=len, reverse=True)
    if not names:
        return error
    text = re.sub(r"(?<![\w-])(" + "|".join(map(re.escape, names)) + r")=",
                  lambda m: flag(m.group(1)) + "=", str(error))
    joined = [n for n in names if "_" in n]
    if joined:
        text = re.sub(r"(?<![\w-])(" + "|".join(map(re.escape, joined)) + r")\b",
                      lambda m: flag(m.group(1)), text)
    return ValueError(text)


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
