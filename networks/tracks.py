"""Where the grid cells of every route lie along the route in the SUMO network.

A *track* is one route of the table as SUMO drives it: the lanes in driving order
(normal lanes and the internal lanes of the junctions between them), the route
distance at which each lane begins, and the route distance at which each grid cell
of the route begins. Route distance is metres from the start of the route's first
lane, in SUMO's lane-length units, so for a car on lane ``lane`` at lane position
``pos`` (``vehicle.getLaneID`` / ``vehicle.getLanePosition``, both the car's front)
the route distance is ``lane_start[lanes.index(lane)] + pos``, and its cell index
along the route is the last ``k`` with ``cell_start[k] <= distance``. A distance at
or past ``length`` means the car has left the grid.

Cell boundaries are found geometrically: the lane shapes of the route are cut at
the grid lines ``x = k*L`` and ``y = k*L`` and each piece is assigned the grid cell
it lies in. :func:`write_tracks` checks that the cells met this way are exactly
the route's cells in the route table, so the SUMO geometry and the grid agree.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gridworld.junction_layout import build_layout

if TYPE_CHECKING:
    from networks.generate import Plan


@dataclass(frozen=True)
class RouteTrack:
    """One route along the SUMO network, with its grid-cell boundaries.

    Attributes:
        route: route id (the layout's route name, also the SUMO route id).
        edges: the route's normal SUMO edges in driving order.
        lanes: every lane the route drives on, internal lanes included, in order.
        lane_start: [K] route distance at which each of ``lanes`` begins.
        lane_length: [K] SUMO length of each of ``lanes``.
        cell_start: [C] route distance at which each of the route's cells begins
            (``cell_start[0] == 0``).
        length: total route length; the last cell ends here.
    """

    route: str
    edges: tuple[str, ...]
    lanes: tuple[str, ...]
    lane_start: np.ndarray
    lane_length: np.ndarray
    cell_start: np.ndarray
    length: float

    @property
    def n_cells(self) -> int:
        return len(self.cell_start)

    def distance(self, lane: str, pos: float) -> float:
        """Route distance of lane position ``pos`` on ``lane``.

        Raises:
            ValueError: ``lane`` is not on this route.
        """
        try:
            k = self.lanes.index(lane)
        except ValueError:
            raise ValueError(f"lane={lane!r} is not on route {self.route!r}: lanes are {', '.join(self.lanes)}") from None
        return float(self.lane_start[k] + pos)

    def cell_index(self, distance):
        """Index along the route of the cell at route ``distance`` (float or array).

        Returns -1 before the route start and ``n_cells`` at or past its end.
        """
        d = np.asarray(distance, dtype=np.float64)
        k = np.searchsorted(self.cell_start, d, side="right") - 1
        k = np.where(d < 0, -1, np.where(d >= self.length, self.n_cells, k))
        return int(k) if k.ndim == 0 else k

    def lane_at(self, distance: float) -> tuple[str, float]:
        """``(lane, lane position)`` at route ``distance`` (e.g. to place a car).

        Raises:
            ValueError: ``distance`` outside ``[0, length]``.
        """
        if not 0.0 <= distance <= self.length:
            raise ValueError(f"distance={distance!r}: must be within [0, {self.length}] on route {self.route!r}")
        k = int(np.searchsorted(self.lane_start, distance, side="right") - 1)
        k = min(k, len(self.lanes) - 1)
        return self.lanes[k], float(min(distance - self.lane_start[k], self.lane_length[k]))


def _read_net(net_file: Path):
    """Lane lengths and shapes, and connection vias, of a SUMO ``.net.xml``."""
    lanes: dict[str, tuple[float, list[tuple[float, float]]]] = {}
    via: dict[tuple[str, str], str] = {}
    for _, el in ET.iterparse(net_file):
        if el.tag == "lane":
            shape = [tuple(map(float, p.split(","))) for p in el.get("shape").split()]
            lanes[el.get("id")] = (float(el.get("length")), shape)
        elif el.tag == "connection" and el.get("via"):
            via[(el.get("from"), el.get("to"))] = el.get("via")
    return lanes, via


def _edge_of(lane: str) -> str:
    return lane.rsplit("_", 1)[0]


def _route_lanes(edges: tuple[str, ...], via: dict[tuple[str, str], str]) -> list[str]:
    """Lanes driven along ``edges``, following each connection's internal lanes."""
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        out.append(f"{a}_0")
        inner = via.get((a, b))
        if inner is None:
            raise RuntimeError(f"no internal link from edge {a} to {b} (internal links must be on)")
        while inner is not None:  # an internal lane may be split by an internal junction
            out.append(inner)
            inner = via.get((_edge_of(inner), b))
    out.append(f"{edges[-1]}_0")
    return out


# Pieces shorter than this are rounding slivers at a grid line (the net's
# coordinates have 0.01 m precision), not visits of the next cell.
_MIN_PIECE = 1e-3


def _cell_pieces(shape, factor, start, cell_length, grid_size):
    """``(route distance, cell)`` of each piece of ``shape`` cut at the grid lines."""
    pieces = []
    along = 0.0
    for (x0, y0), (x1, y1) in zip(shape[:-1], shape[1:]):
        seg = math.hypot(x1 - x0, y1 - y0)
        if seg == 0.0:
            continue
        cuts = {0.0, 1.0}
        for a, b in ((x0, x1), (y0, y1)):
            if a != b:
                lo, hi = sorted((a, b))
                for k in range(math.ceil(lo / cell_length), math.floor(hi / cell_length) + 1):
                    t = (k * cell_length - a) / (b - a)
                    if 0.0 < t < 1.0:
                        cuts.add(t)
        ts = sorted(cuts)
        for t0, t1 in zip(ts[:-1], ts[1:]):
            if (t1 - t0) * seg < _MIN_PIECE:
                continue
            tm = (t0 + t1) / 2
            x, y = x0 + tm * (x1 - x0), y0 + tm * (y1 - y0)
            cell = (grid_size - 1 - math.floor(y / cell_length), math.floor(x / cell_length))
            pieces.append((start + (along + t0 * seg) * factor, cell))
        along += seg
    return pieces


def compute_tracks(level: str, route_edges, net_file: Path, cell_length: float) -> list[RouteTrack]:
    """Tracks of every route of ``level`` in the network ``net_file``.

    Raises:
        RuntimeError: a route is not connected by internal links, or the cells its
            lanes pass through differ from its cells in the route table.
    """
    layout = build_layout(level)
    lanes, via = _read_net(Path(net_file))
    tracks = []
    for route, edges in zip(layout.routes, route_edges):
        names = _route_lanes(tuple(edges), via)
        starts, lengths, pieces = [], [], []
        total = 0.0
        for name in names:
            length, shape = lanes[name]
            shape_len = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(shape[:-1], shape[1:]))
            factor = length / shape_len if shape_len > 0 else 0.0
            pieces += _cell_pieces(shape, factor, total, cell_length, layout.grid_size)
            starts.append(total)
            lengths.append(length)
            total += length
        cells, cell_start = [], []
        for dist, cell in pieces:
            if not cells or cells[-1] != cell:
                cells.append(cell)
                cell_start.append(dist)
        if tuple(cells) != route.cells:
            raise RuntimeError(
                f"route {route.name}: SUMO lanes pass through cells {cells}, route table has {list(route.cells)}"
            )
        tracks.append(RouteTrack(
            route=route.name,
            edges=tuple(edges),
            lanes=tuple(names),
            lane_start=np.round(np.array(starts), 2),
            lane_length=np.array(lengths),
            cell_start=np.round(np.array(cell_start), 2),
            length=round(total, 2),
        ))
    return tracks


def write_tracks(plan: Plan, net_file: Path, out_file: Path) -> None:
    """Compute the tracks of ``plan`` (a :class:`networks.generate.Plan`) and write them."""
    from networks.generate import fmt, write_xml

    tracks = compute_tracks(plan.level, plan.route_edges, net_file, plan.cell_length)
    root = ET.Element("tracks", {
        "level": plan.level, "cellLength": fmt(plan.cell_length),
        "gridSize": str(build_layout(plan.level).grid_size), "net": Path(net_file).name,
    })
    for t in tracks:
        ET.SubElement(root, "track", {
            "route": t.route,
            "length": fmt(t.length),
            "edges": " ".join(t.edges),
            "lanes": " ".join(t.lanes),
            "laneStarts": " ".join(map(fmt, t.lane_start)),
            "laneLengths": " ".join(map(fmt, t.lane_length)),
            "cellStarts": " ".join(map(fmt, t.cell_start)),
        })
    write_xml(root, Path(out_file))


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()], dtype=np.float64)


def _rebuild(path: str | os.PathLike) -> str:
    """The command that writes a level's files again where ``path`` (``DIR/<level>/<level>.cells.xml``) lies."""
    return f"imanet-sumo networks build --out {Path(path).parent.parent} --levels {Path(path).parent.name}"


def read_cells_root(path: str | os.PathLike) -> ET.Element:
    """The root of a ``.cells.xml`` file; a file that is not one is a ValueError naming it."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise ValueError(f"cells file {os.fspath(path)} is corrupt: not well-formed XML ({err}); "
                         f"rebuild it with {_rebuild(path)}") from None
    if root.get("cellLength") is None:
        raise ValueError(f"cells file {os.fspath(path)} is not a cells file of this tool (no cellLength); "
                         f"rebuild it with {_rebuild(path)}")
    return root


@lru_cache(maxsize=None)
def _load(path: str, mtime_ns: int) -> tuple[RouteTrack, ...]:
    root = read_cells_root(path)
    try:
        return _tracks(root)
    except (AttributeError, TypeError, ValueError) as err:
        raise ValueError(f"cells file {path} has a damaged <track> ({type(err).__name__}: {err}); "
                         f"rebuild it with {_rebuild(path)}") from None


def _tracks(root: ET.Element) -> tuple[RouteTrack, ...]:
    return tuple(
        RouteTrack(
            route=el.get("route"),
            edges=tuple(el.get("edges").split()),
            lanes=tuple(el.get("lanes").split()),
            lane_start=_floats(el.get("laneStarts")),
            lane_length=_floats(el.get("laneLengths")),
            cell_start=_floats(el.get("cellStarts")),
            length=float(el.get("length")),
        )
        for el in root.iter("track")
    )


def load_tracks(cells_file: str | os.PathLike) -> tuple[RouteTrack, ...]:
    """The tracks stored in a ``.cells.xml`` file, in route-table order (cached)."""
    path = os.fspath(cells_file)
    return _load(path, os.stat(path).st_mtime_ns)
