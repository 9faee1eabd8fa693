"""Where the network files of each level live, and the API to build and read them."""

from __future__ import annotations

import os
from pathlib import Path

from networks.generate import check_level
from networks.tracks import RouteTrack, load_tracks

DATA_DIR = Path(__file__).resolve().parent / "data"
FILE_KINDS = ("net", "routes", "cells", "nodes", "edges", "connections")
_EXT = {"net": "net", "routes": "rou", "cells": "cells", "nodes": "nod", "edges": "edg", "connections": "con"}


def network_files(level: str, data_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """Paths of the files of ``level`` (keys :data:`FILE_KINDS`).

    Args:
        level: easy, medium or hard.
        data_dir: folder holding ``<level>/`` subfolders (as written by
            :func:`networks.generate.build` with ``out_dir=data_dir/level``); default the shipped data.

    Raises:
        ValueError: unknown level.
        FileNotFoundError: the network or routes file is missing.
    """
    check_level(level)
    root = DATA_DIR if data_dir is None else Path(data_dir)
    files = {k: root / level / f"{level}.{_EXT[k]}.xml" for k in FILE_KINDS}
    for kind in ("net", "routes", "cells"):
        if not files[kind].is_file():
            raise FileNotFoundError(f"{kind} file of level {level} not found: {files[kind]} "
                                    f"(run imanet-sumo networks build --out {root} --levels {level})")
    return files


def tracks(level: str, data_dir: str | os.PathLike | None = None) -> tuple[RouteTrack, ...]:
    """The route tracks (cell boundaries) of ``level``, index = route id.

    Raises:
        ValueError: unknown level.
    """
    return load_tracks(network_files(level, data_dir)["cells"])

