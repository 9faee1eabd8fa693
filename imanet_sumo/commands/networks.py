"""``imanet-sumo networks build`` (the Traffic Junction levels' SUMO networks) and
``imanet-sumo networks inspect NET_FILE`` (what ``sumo-intersection`` uses of a network)."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "networks",
        help="build the Traffic Junction levels' SUMO networks, or inspect a network of your own",
        description="build: generate the SUMO networks (netconvert, from the eclipse-sumo wheel) of the "
        "Traffic Junction levels from the grid layout and route table. inspect: show what the "
        "sumo-intersection env will use of a network you bring, or why it cannot use it.",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = actions.add_parser(
        "build",
        help="(re)generate the network files of some levels",
        description="Write <level>.{nod,edg,con,net,rou,cells}.xml of each level into DIR/<level>/. "
        "The SUMO envs read networks built elsewhere with --set net_dir=DIR; --out networks/data (the "
        "package's own folder) replaces the networks every sumo-junction-* and sumo-kinematic-* env "
        "reads by default, so it is never the default.",
    )
    b.add_argument("--out", metavar="DIR", required=True,
                   help="output folder; each level goes into DIR/<level>/ (an env reads it with --set net_dir=DIR)")
    b.add_argument("--cell-length", metavar="L", type=float, default=10.0,
                   help="metres of lane per grid cell (default 10; must exceed 6.2 m so that the 5 m car and a junction fit in a cell)")
    b.add_argument("--levels", metavar="LIST", default="easy,medium,hard",
                   help="comma-separated levels to build (default easy,medium,hard)")
    b.set_defaults(func=run_build)
    i = actions.add_parser(
        "inspect",
        help="show what sumo-intersection uses of a network (junctions, entries, exits, routes, signals)",
        description="Read NET_FILE as the sumo-intersection env does and print its junctions (id, type; "
        "SUMO must be able to detect collisions on each), entries, exits, routes (count, lengths), "
        "speed limits and signals (and what happens to them). A network the env cannot use is an "
        "error that names the reason (exit status 2).",
    )
    i.add_argument("net_file", metavar="NET_FILE", help="a SUMO network (.net.xml)")
    i.add_argument("--route-file", metavar="FILE", default="",
                   help="a routes file whose <route> elements replace the routes derived from the network")
    i.add_argument("--keep-signals", action="store_true",
                   help="report the traffic lights as kept and obeyed (the env's keep_signals=True)")
    i.set_defaults(func=run_inspect)


def run_inspect(args: argparse.Namespace) -> int:
    from networks.intersection import read_network

    print(read_network(args.net_file, args.route_file).describe(keep_signals=args.keep_signals))
    return 0


def run_build(args: argparse.Namespace) -> int:
    from pathlib import Path

    # Submodules, not the package: imported this way the package __init__ need not run.
    from networks.generate import LEVELS, build, check_cell_length, check_level
    from networks.tracks import load_tracks

    levels = [s.strip() for s in args.levels.split(",") if s.strip()]
    if not levels:
        raise ValueError(f"--levels {args.levels!r}: give at least one of {', '.join(LEVELS)}")
    for level in levels:  # validate everything before writing anything
        check_level(level)
    check_cell_length(args.cell_length)
    root = Path(args.out)
    for path in (root, *(root / level for level in levels)):
        if path.exists() and not path.is_dir():
            raise ValueError(f"--out {args.out!r}: {path} is a file, not a folder")
    for level in levels:
        files = build(level, root / level, cell_length=args.cell_length)
        tracks = load_tracks(files["cells"])
        print(f"{level:7s} {files['net']}  routes={len(tracks)}  cell_length={args.cell_length:g} m")
    return 0
