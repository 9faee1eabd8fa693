"""``imanet-sumo networks build``: regenerate the SUMO networks of the Traffic Junction levels."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "networks",
        help="generate the SUMO networks of the Traffic Junction levels",
        description="Generate the SUMO networks (netconvert, from the eclipse-sumo wheel) of the "
        "Traffic Junction levels from the grid layout and route table.",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = actions.add_parser(
        "build",
        help="(re)generate the network files of some levels",
        description="Write <level>.{nod,edg,con,net,rou,cells}.xml of each level into DIR/<level>/ "
        "(default: the package data folder the SUMO envs read).",
    )
    b.add_argument("--out", metavar="DIR", default=None,
                   help="output folder; each level goes into DIR/<level>/ (default: the package data folder)")
    b.add_argument("--cell-length", metavar="L", type=float, default=10.0,
                   help="metres of lane per grid cell (default 10; must exceed 6.2 m so that the 5 m car and a junction fit in a cell)")
    b.add_argument("--levels", metavar="LIST", default="easy,medium,hard",
                   help="comma-separated levels to build (default easy,medium,hard)")
    b.set_defaults(func=run_build)


def run_build(args: argparse.Namespace) -> int:
    from pathlib import Path

    # Submodules, not the package: imported this way the package __init__ need not run.
    from networks.files import DATA_DIR
    from networks.generate import LEVELS, build, check_cell_length, check_level
    from networks.tracks import load_tracks

    levels = [s.strip() for s in args.levels.split(",") if s.strip()]
    if not levels:
        raise ValueError(f"--levels {args.levels!r}: give at least one of {', '.join(LEVELS)}")
    for level in levels:  # validate everything before writing anything
        check_level(level)
    check_cell_length(args.cell_length)
    root = DATA_DIR if args.out is None else Path(args.out)
    for level in levels:
        files = build(level, root / level, cell_length=args.cell_length)
        tracks = load_tracks(files["cells"])
        print(f"{level:7s} {files['net']}  routes={len(tracks)}  cell_length={args.cell_length:g} m")
    return 0
