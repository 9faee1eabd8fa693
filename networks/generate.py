"""Generate the SUMO network of a Traffic Junction level from its grid layout.

The grid layout and route table come from :func:`gridworld.junction_layout.build_layout`
(imported, never copied). From them this module writes plain-XML nodes, edges and
connections with :mod:`xml.etree.ElementTree`, runs ``netconvert`` from the
``eclipse-sumo`` wheel, and writes a routes file with every route of the table.

Geometry (cell length ``L`` metres, grid ``G x G``): grid cell ``(row, col)`` is the
square ``x in [col*L, (col+1)*L]``, ``y in [(G-1-row)*L, (G-row)*L]`` (north up).
Every carriageway (grid lane) is its own one-way SUMO edge chain with one lane,
centred (``spreadType="center"``) on the centre line of its grid row or column, so
a car's lane position lies in the grid cells of its route. Every cell where a
horizontal and a vertical carriageway cross is one SUMO junction node at the cell
centre: easy has one, a 2x2 block of a two-way crossing becomes four nodes, one
per cell. Turns happen in their grid cell; the four conflict points of a two-way
crossing are the four cells of its block, as in the grid, and every route's lane
length is its number of cells times ``L`` (straight routes exactly, turning routes
less the corner the curve cuts). Edges start and end on the grid boundary.

Edge ids are ``<lane>_<k>``: segment ``k`` of grid lane ``<lane>`` (e.g. ``E3_0``,
``E3_1``) between consecutive nodes; crossing nodes are ``J<row>_<col>``, boundary
nodes ``<lane>_in`` / ``<lane>_out``.
"""

from __future__ import annotations

import numbers
import os
import re
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from gridworld.junction_layout import HEADINGS, LEVELS, Layout, build_layout

# Car and road parameters shared by the routes file and the validation of L.
CAR_LENGTH = 5.0
CAR_WIDTH = 1.8
# Speed limit of every lane (m/s): above any cell speed the env is likely to use
# (cell length per decision step); the env sets speeds itself through libsumo.
LANE_SPEED = 50.0
# Turning radius netconvert gives the corners: small enough that every turn
# curve stays inside its crossing cell for the smallest allowed cell length.
JUNCTION_RADIUS = 1.5
JUNCTION_TYPE = "priority"
LANE_WIDTH = 3.2  # SUMO's default
# Width of a crossing junction: a lane plus the turn curve on both sides.
JUNCTION_SIZE = LANE_WIDTH + 2 * JUNCTION_RADIUS
MIN_CELL_LENGTH = max(CAR_LENGTH, JUNCTION_SIZE)

# netconvert options besides the input and output files. Internal links are on
# (the default; named for clarity), turnarounds off (only the table's moves exist),
# no turn speed limit on internal lanes (the env drives at the cell speed anyway),
# and node positions are kept as written so that grid and SUMO coordinates agree.
NETCONVERT_OPTIONS = (
    "--no-internal-links", "false",
    "--no-turnarounds", "true",
    "--offset.disable-normalization", "true",
    "--default.junctions.type", JUNCTION_TYPE,
    "--default.junctions.radius", f"{JUNCTION_RADIUS}",
    "--junctions.limit-turn-speed", "-1",
    "--xml-validation", "never",
    "--no-warnings", "true",
)
NETCONVERT_TIMEOUT_S = 120


@dataclass(frozen=True)
class Plan:
    """The SUMO elements of one level, before netconvert.

    Attributes:
        level: easy, medium or hard.
        cell_length: L in metres.
        nodes: ``(id, x, y, type or "")`` in a fixed order.
        edges: ``(id, from_node, to_node)`` in a fixed order.
        connections: ``(from_edge, to_edge)``, exactly the moves of the route table.
        route_edges: per route of the table (same order), its SUMO edge ids.
    """

    level: str
    cell_length: float
    nodes: tuple[tuple[str, float, float, str], ...]
    edges: tuple[tuple[str, str, str], ...]
    connections: tuple[tuple[str, str], ...]
    route_edges: tuple[tuple[str, ...], ...]


def check_level(level: str) -> str:
    """Return ``level`` if it is a Traffic Junction level, else raise ValueError."""
    if level not in LEVELS:
        raise ValueError(f"level={level!r}: must be one of {', '.join(LEVELS)}")
    return level


def check_cell_length(cell_length: float) -> float:
    """Return ``cell_length`` as float if a car fits in a cell, else raise ValueError."""
    if isinstance(cell_length, bool) or not isinstance(cell_length, numbers.Real):
        raise ValueError(f"cell_length={cell_length!r}: must be a number of metres")
    value = float(cell_length)
    # A car must fit in one cell (SUMO counts touching cars on a junction as a
    # collision), and a junction in its cell: with less, netconvert squeezes the
    # edges between the nodes of a 2x2 block to stubs and the junctions overlap.
    if not MIN_CELL_LENGTH < value < float("inf"):  # also rejects NaN
        raise ValueError(
            f"cell_length={cell_length!r}: must be a finite number of metres greater than "
            f"{MIN_CELL_LENGTH:g} (the {CAR_LENGTH:g} m car and the {JUNCTION_SIZE:g} m junction "
            "must fit in a cell)"
        )
    return value


def cell_centre(layout: Layout, cell: tuple[int, int], cell_length: float) -> tuple[float, float]:
    """SUMO ``(x, y)`` of the centre of grid cell ``(row, col)`` (north up)."""
    row, col = cell
    return (col + 0.5) * cell_length, (layout.grid_size - row - 0.5) * cell_length


def plan(level: str, cell_length: float = 10.0) -> Plan:
    """Lay out the nodes, edges, connections and route edges of ``level``.

    Raises:
        ValueError: unknown level or bad cell length.
    """
    layout = build_layout(check_level(level))
    length = check_cell_length(cell_length)
    horizontal = {c for lane in layout.lanes if lane.heading in "EW" for c in lane.cells}
    vertical = {c for lane in layout.lanes if lane.heading in "NS" for c in lane.cells}
    crossings = horizontal & vertical

    nodes: dict[str, tuple[float, float, str]] = {}
    for cell in sorted(crossings):
        nodes[_crossing(cell)] = (*cell_centre(layout, cell, length), JUNCTION_TYPE)
    edges: list[tuple[str, str, str]] = []
    # Per grid lane: the node ids along it and, per crossing cell, the index of
    # the edge that ends at it (the edge after it starts there).
    lane_edges: dict[str, list[str]] = {}
    ends_at: dict[tuple[str, tuple[int, int]], int] = {}
    for lane in layout.lanes:
        dr, dc = HEADINGS[lane.heading]
        x0, y0 = cell_centre(layout, lane.cells[0], length)
        x1, y1 = cell_centre(layout, lane.cells[-1], length)
        # Boundary nodes half a cell beyond the first/last cell centre (y grows north).
        nodes[f"{lane.name}_in"] = (x0 - dc * length / 2, y0 + dr * length / 2, "")
        nodes[f"{lane.name}_out"] = (x1 + dc * length / 2, y1 - dr * length / 2, "")
        chain = [f"{lane.name}_in"]
        for cell in lane.cells:
            if cell in crossings:
                ends_at[(lane.name, cell)] = len(chain) - 1
                chain.append(_crossing(cell))
        chain.append(f"{lane.name}_out")
        ids = [f"{lane.name}_{k}" for k in range(len(chain) - 1)]
        edges += [(e, a, b) for e, a, b in zip(ids, chain[:-1], chain[1:])]
        lane_edges[lane.name] = ids

    route_edges = []
    for route in layout.routes:
        entry = lane_edges[route.entry]
        if route.turn == "straight":
            route_edges.append(tuple(entry))
            continue
        cell = route.cells[route.turn_at]
        head = entry[: ends_at[(route.entry, cell)] + 1]
        tail = lane_edges[route.exit][ends_at[(route.exit, cell)] + 1 :]
        route_edges.append(tuple(head + tail))
    connections = sorted({pair for r in route_edges for pair in zip(r[:-1], r[1:])})
    return Plan(
        level=level,
        cell_length=length,
        nodes=tuple((k, x, y, t) for k, (x, y, t) in nodes.items()),
        edges=tuple(edges),
        connections=tuple(connections),
        route_edges=tuple(route_edges),
    )


def _crossing(cell: tuple[int, int]) -> str:
    return f"J{cell[0]}_{cell[1]}"


def fmt(value: float) -> str:
    """A coordinate or length as written to the XML files (fixed precision)."""
    return f"{value:.2f}"


def write_xml(root: ET.Element, path: Path) -> None:
    """Write ``root`` to ``path`` atomically, indented, with an XML declaration."""
    ET.indent(root)
    tree = ET.ElementTree(root)

    def write(tmp: str) -> None:
        tree.write(tmp, encoding="UTF-8", xml_declaration=True)
        with open(tmp, "ab") as f:
            f.write(b"\n")

    _atomic(path, write)


def _atomic(path: Path, write) -> None:
    """Call ``write(tmp_path)`` then move the temp file onto ``path``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; these are shipped data files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_plain(p: Plan, out_dir: Path) -> dict[str, Path]:
    """Write the ``.nod.xml``, ``.edg.xml`` and ``.con.xml`` files of plan ``p``."""
    files = {k: out_dir / f"{p.level}.{ext}.xml" for k, ext in (("nodes", "nod"), ("edges", "edg"), ("connections", "con"))}
    nodes = ET.Element("nodes")
    for node_id, x, y, node_type in p.nodes:
        attrs = {"id": node_id, "x": fmt(x), "y": fmt(y)}
        if node_type:
            attrs["type"] = node_type
        ET.SubElement(nodes, "node", attrs)
    write_xml(nodes, files["nodes"])

    edges = ET.Element("edges")
    for edge_id, a, b in p.edges:
        ET.SubElement(edges, "edge", {
            "id": edge_id, "from": a, "to": b, "numLanes": "1", "priority": "1",
            "speed": fmt(LANE_SPEED), "width": fmt(LANE_WIDTH), "spreadType": "center",
        })
    write_xml(edges, files["edges"])

    # Listing connections for an edge stops netconvert from guessing others for it,
    # so these are the only moves in the network (the tests check that).
    cons = ET.Element("connections")
    for a, b in p.connections:
        ET.SubElement(cons, "connection", {"from": a, "to": b, "fromLane": "0", "toLane": "0"})
    write_xml(cons, files["connections"])
    return files


def write_routes(p: Plan, path: Path) -> None:
    """Write the routes file: one vType and every route of the table, in order."""
    layout = build_layout(p.level)
    root = ET.Element("routes")
    # No dawdling and no speed spread (same seed, same run); accel/decel far
    # above what reaching or losing the cell speed within a decision step needs.
    ET.SubElement(root, "vType", {
        "id": "car", "length": fmt(CAR_LENGTH), "width": fmt(CAR_WIDTH), "minGap": fmt(0.0),
        "accel": fmt(100.0), "decel": fmt(100.0), "emergencyDecel": fmt(100.0),
        "apparentDecel": fmt(100.0), "maxSpeed": fmt(LANE_SPEED), "sigma": fmt(0.0),
        "speedFactor": fmt(1.0), "speedDev": fmt(0.0),
    })
    for route, edges in zip(layout.routes, p.route_edges):
        ET.SubElement(root, "route", {"id": route.name, "edges": " ".join(edges)})
    write_xml(root, path)


def netconvert_binary() -> str:
    """Path of ``netconvert`` from the installed ``eclipse-sumo`` wheel.

    Raises:
        FileNotFoundError: the wheel (or its binary) is not installed.
    """
    try:
        import sumo  # noqa: F401  (sets SUMO_HOME)
    except ImportError as err:
        raise FileNotFoundError("netconvert: the eclipse-sumo wheel is not installed (pip install eclipse-sumo)") from err
    binary = os.path.join(sumo.SUMO_HOME, "bin", "netconvert")
    if not os.path.exists(binary):
        raise FileNotFoundError(f"netconvert not found at {binary}")
    return binary


_HEADER = re.compile(rb"<!-- generated on .*?-->\s*", re.DOTALL)


def run_netconvert(plain: dict[str, Path], net_file: Path) -> None:
    """Run netconvert on the plain files and write ``net_file`` deterministically.

    netconvert opens its output with a comment holding the date and the absolute
    input paths; it has no option to omit it, so that comment is replaced by a
    fixed one naming the options and file names only.

    Raises:
        RuntimeError: netconvert failed (its message included).
    """
    with tempfile.TemporaryDirectory(dir=net_file.parent, prefix=".netconvert.") as tmp:
        out = Path(tmp) / net_file.name
        cmd = [
            netconvert_binary(),
            "--node-files", str(plain["nodes"]),
            "--edge-files", str(plain["edges"]),
            "--connection-files", str(plain["connections"]),
            "--output-file", str(out),
            *NETCONVERT_OPTIONS,
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=NETCONVERT_TIMEOUT_S)
        if proc.returncode != 0 or not out.exists():
            raise RuntimeError(f"netconvert failed (exit {proc.returncode}): {proc.stderr.strip() or proc.stdout.strip()}")
        data = out.read_bytes()
        # "--" is not allowed inside an XML comment: options are written name=value.
        opts = " ".join(f"{k.lstrip('-')}={v}" for k, v in zip(NETCONVERT_OPTIONS[::2], NETCONVERT_OPTIONS[1::2]))
        header = (
            f"<!-- generated by networks.generate: netconvert {opts} "
            f"inputs={','.join(p.name for p in plain.values())} -->\n"
        ).encode()
        body, n = _HEADER.subn(b"", data, count=1)
        if n != 1:
            raise RuntimeError(f"netconvert output {out} lacks the expected header comment")
        decl, sep, rest = body.partition(b"\n")
        _atomic(net_file, lambda t: Path(t).write_bytes(decl + sep + header + rest))


def build(level: str, out_dir: str | os.PathLike, cell_length: float = 10.0) -> dict[str, Path]:
    """Generate every file of ``level`` into ``out_dir`` (created if missing).

    Returns:
        Paths by kind: ``nodes``, ``edges``, ``connections``, ``net``, ``routes``,
        ``cells`` (the cell boundaries along every route, see :mod:`networks.tracks`).

    Raises:
        ValueError: unknown level or bad cell length.
        RuntimeError: netconvert failed, or the network's geometry does not match
            the grid cells of a route.
    """
    from networks.tracks import write_tracks  # needs the net, so after netconvert

    p = plan(level, cell_length)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = write_plain(p, out)
    files["net"] = out / f"{level}.net.xml"
    files["routes"] = out / f"{level}.rou.xml"
    files["cells"] = out / f"{level}.cells.xml"
    run_netconvert({k: files[k] for k in ("nodes", "edges", "connections")}, files["net"])
    write_routes(p, files["routes"])
    write_tracks(p, files["net"], files["cells"])
    return files
