"""A user's SUMO network read for the ``sumo-intersection`` env: what it offers, or why not.

:func:`read_network` reads a ``.net.xml`` (and optionally a routes file) with
sumolib and derives what the env needs:

- **entries**: normal edges that no other edge leads into (a turnaround from
  their own reverse edge does not count), i.e. traffic that comes from outside;
  **exits**: normal edges that lead nowhere else. Only lanes that allow
  passenger cars count.
- **routes**: from each entry the shortest path (by length) to each exit it
  can reach, a U-turn onto the entry's own reverse edge excepted; or, with a
  routes file, its ``<route>`` elements (top level or inside a ``<vehicle>``),
  whose entry is their first edge. A route must be drivable on one lane
  sequence without lane changes (the cars never change lanes): its first lane
  is the rightmost lane of the entry edge from which connections reach the end.
  Derived routes that need a lane change are left out and counted; a given one
  is an error.
- **junctions**: every node that is not a dead end; a junction SUMO cannot
  check for collisions (type ``unregulated`` or ``traffic_light_unregulated``,
  or one without internal lanes: a network built with ``--no-internal-links``)
  is an error, since collisions there would go unseen.
- **signals**: the traffic lights; the env switches them off unless told to
  keep them.

Every problem is a :class:`NetworkError` (a ``ValueError``) that names the file
and what is wrong with it. :func:`route_file_for` writes the routes SUMO loads
(the project's ``car`` type and one ``<route>`` per route) into a per-user
cache, and :func:`copies_of` the network of B copies side by side that one SUMO
simulation runs for a batch (checked lane by lane against the original).
"""

from __future__ import annotations

import functools
import hashlib
import heapq
import math
import os
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from networks.cache import cache_root, _publish
from networks.generate import CAR_LENGTH

#: Junction types on which SUMO checks no junction collisions.
NO_COLLISION_TYPES = ("unregulated", "traffic_light_unregulated")
#: Node types that are not junctions (the network's ends).
END_TYPES = ("dead_end",)
VEHICLE_CLASS = "passenger"
COPY_GAP_M = 100.0  # free space between two copies of a network


class NetworkError(ValueError):
    """A network or routes file the env cannot use; the message says what is wrong."""


@dataclass(frozen=True)
class Junction:
    """One junction: ``id``, SUMO ``type``, centre ``x``, ``y`` (m), ``radius`` (m, from
    its shape), whether it holds a traffic light (``signal``)."""

    id: str
    type: str
    x: float
    y: float
    radius: float
    signal: bool


@dataclass(frozen=True)
class Route:
    """One route: ``name`` (``entry>exit`` or the routes file's id), its ``edges``,
    the ``lane`` it starts on and the ``last_lane`` it ends on, its ``length`` (m, lanes and junction lanes, as
    SUMO will drive it) and the pose where a new car's front stands: ``x``, ``y``
    and ``angle`` (degrees clockwise from north, as SUMO reports it), ``start``
    metres along the first lane."""

    name: str
    edges: tuple[str, ...]
    lane: str
    last_lane: str
    length: float
    start: float
    x: float
    y: float
    angle: float


@dataclass(frozen=True)
class IntersectionNetwork:
    """What the env uses of a network (see the module docstring)."""

    net_file: str
    route_file: str
    junctions: tuple[Junction, ...]
    entries: tuple[str, ...]
    exits: tuple[str, ...]
    routes: tuple[Route, ...]
    signals: tuple[str, ...]
    lane_speed: dict[str, float] = field(repr=False)  # every lane the cars may use, junction lanes too
    lane_length: dict[str, float] = field(repr=False)
    lane_shapes: dict[str, tuple] = field(repr=False)  # lane id -> ((x, y), ...), for drawing
    boundary: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
    left_out: int = 0  # derived routes that would need a lane change

    def routes_from(self, entry: str) -> list[int]:
        """Indices of the routes that start on ``entry``."""
        return [i for i, r in enumerate(self.routes) if r.edges[0] == entry]

    def junction_at(self, x: float, y: float) -> str:
        """The junction whose area holds ``(x, y)`` (the nearest such centre), "" if none."""
        best, best_d = "", math.inf
        for j in self.junctions:
            d = math.hypot(x - j.x, y - j.y)
            if d <= j.radius and d < best_d:
                best, best_d = j.id, d
        return best

    def describe(self, keep_signals: bool = False) -> str:
        """A text report of what the env will use (``imanet-sumo networks inspect``)."""
        lengths = [r.length for r in self.routes]
        speeds = sorted({round(s, 2) for lane, s in self.lane_speed.items() if not lane.startswith(":")})
        lines = [
            f"network {self.net_file}",
            f"  routes from {self.route_file}" if self.route_file else "  routes derived from the network",
            f"  extent: {self.boundary[2] - self.boundary[0]:.0f} m x {self.boundary[3] - self.boundary[1]:.0f} m",
            f"junctions ({len(self.junctions)}; SUMO checks collisions on every one):",
        ]
        for j in self.junctions:
            lines.append(f"  {j.id:<16} {j.type:<22} at ({j.x:.1f}, {j.y:.1f})" + ("  signal" if j.signal else ""))
        lines.append(f"entries ({len(self.entries)}): {', '.join(self.entries)}")
        lines.append(f"exits ({len(self.exits)}): {', '.join(self.exits)}")
        lines.append(f"routes ({len(self.routes)}): length {min(lengths):.1f} to {max(lengths):.1f} m, "
                     f"mean {sum(lengths) / len(lengths):.1f} m")
        for e in self.entries:
            names = [self.routes[i].name for i in self.routes_from(e)]
            lines.append(f"  from {e}: {len(names)} ({', '.join(names[:6])}{', ...' if len(names) > 6 else ''})")
        if self.left_out:
            lines.append(f"  left out: {self.left_out} entry-exit paths that need a lane change (cars keep their lane)")
        lines.append(f"speed limits (m/s, roads): {', '.join(f'{s:g}' for s in speeds)}")
        if not self.signals:
            lines.append("signals: none")
        else:
            what = "kept and obeyed (keep_signals=True)" if keep_signals else \
                "switched off: the agents are the control (keep_signals=True keeps them)"
            lines.append(f"signals ({len(self.signals)}): {', '.join(self.signals)}; {what}")
        return "\n".join(lines)


def _fail(path, msg: str):
    raise NetworkError(f"network {path}: {msg}")


def _check_readable(path: Path, what: str) -> None:
    if not path.is_file():
        raise NetworkError(f"{what} file {path} " + ("is a folder, not a file" if path.is_dir() else "does not exist"))
    try:
        for _ in ET.iterparse(path, events=("end",)):
            pass
    except ET.ParseError as err:
        raise NetworkError(f"{what} file {path} is not well-formed XML ({err}): truncated or not a SUMO file?") \
            from None
    except OSError as err:
        raise NetworkError(f"{what} file {path} cannot be read: {err}") from None


def _stamp(path: str) -> tuple:
    st = os.stat(path)
    return (os.path.abspath(path), st.st_mtime_ns, st.st_size)


def read_network(net_file: str | os.PathLike, route_file: str | os.PathLike = "") -> IntersectionNetwork:
    """Read and check ``net_file`` (and ``route_file``); see the module docstring.

    Raises:
        NetworkError: the file is missing, unreadable, or a network the env cannot use.
    """
    net_path = Path(net_file)
    _check_readable(net_path, "network")
    if route_file:
        _check_readable(Path(route_file), "routes")
        return _read_cached(_stamp(str(net_path)), _stamp(str(route_file)))
    return _read_cached(_stamp(str(net_path)), None)


@functools.lru_cache(maxsize=16)
def _read_cached(net_stamp: tuple, route_stamp: tuple | None) -> IntersectionNetwork:
    return _read(Path(net_stamp[0]), Path(route_stamp[0]) if route_stamp else None)


def _read(net_path: Path, route_path: Path | None) -> IntersectionNetwork:
    import sumolib

    root = ET.parse(net_path).getroot()
    if root.tag != "net":
        _fail(net_path, f"the root element is <{root.tag}>, not <net>: not a SUMO network (.net.xml)")
    if root.get("version") is None or root.find("edge") is None:  # what netconvert always writes
        _fail(net_path, "a <net> without a version or any <edge>: not a network netconvert wrote "
              "(build one with netconvert or netgenerate)")
    try:
        net = sumolib.net.readNet(str(net_path), withInternal=True)
    except Exception as err:  # noqa: BLE001 - sumolib raises several kinds on bad content
        _fail(net_path, f"sumolib cannot read it: {type(err).__name__}: {err}")

    junctions, unchecked = [], []
    for node in net.getNodes():
        kind = node.getType()
        if kind in END_TYPES or kind == "internal":
            continue
        if not node.getIncoming() or not node.getOutgoing():
            continue  # a start or end point of the network, not a junction
        x, y = node.getCoord()
        shape = node.getShape() or [(x, y)]
        radius = max(3.0, max(math.hypot(px - x, py - y) for px, py in shape))
        junctions.append(Junction(node.getID(), kind, float(x), float(y), float(radius), bool(node.getTLSID())))
        if kind in NO_COLLISION_TYPES:
            unchecked.append(f"{node.getID()} (type {kind})")
        elif not any(node.getInternal()) and node.getConnections():
            unchecked.append(f"{node.getID()} (no internal lanes)")
    if not junctions:
        _fail(net_path, "it has no junction (no node that roads both enter and leave): nothing to cross")
    if unchecked:
        shown = ", ".join(unchecked[:8]) + (f" and {len(unchecked) - 8} more" if len(unchecked) > 8 else "")
        fixes = []  # only the fixes that the junctions named need
        if any("(type " in u for u in unchecked):
            fixes.append("those junctions of a type SUMO checks (priority, right_before_left, allway_stop, "
                         "traffic_light; set type=\"priority\" on the node in its plain .nod.xml or in netedit)")
        if any("(no internal lanes)" in u for u in unchecked):
            fixes.append("internal links (netconvert --no-internal-links false)")
        _fail(net_path, f"SUMO cannot detect collisions at junction(s) {shown}: rebuild it with "
                        + " and with ".join(fixes))

    lane_speed, lane_length, lane_shapes = {}, {}, {}
    edges = {}
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            if lane.allows(VEHICLE_CLASS):
                lane_speed[lane.getID()] = float(lane.getSpeed())
                lane_length[lane.getID()] = float(lane.getLength())
                lane_shapes[lane.getID()] = tuple((float(x), float(y)) for x, y in lane.getShape())
        if edge.getFunction() != "internal" and any(ln.allows(VEHICLE_CLASS) for ln in edge.getLanes()):
            edges[edge.getID()] = edge

    # next_lanes[lane] = [(to lane, via lane)], car lanes only
    next_lanes: dict[str, list[tuple[str, str]]] = {}
    for eid, edge in edges.items():
        for to_edge, conns in edge.getOutgoing().items():
            if to_edge.getID() not in edges:
                continue
            for c in conns:
                a, b = c.getFromLane().getID(), c.getToLane().getID()
                if a in lane_speed and b in lane_speed:
                    next_lanes.setdefault(a, []).append((b, c.getViaLaneID()))

    def reverse_of(a, b) -> bool:
        ea, eb = edges[a], edges[b]
        return ea.getFromNode() is eb.getToNode() and ea.getToNode() is eb.getFromNode()

    successors: dict[str, set[str]] = {e: set() for e in edges}
    for lane, outs in next_lanes.items():
        for to, _ in outs:
            successors[net.getLane(lane).getEdge().getID()].add(net.getLane(to).getEdge().getID())
    predecessors: dict[str, set[str]] = {e: set() for e in edges}
    for a, bs in successors.items():
        for b in bs:
            predecessors[b].add(a)
    entries = tuple(sorted(e for e in edges if not {p for p in predecessors[e] if not reverse_of(p, e)}))
    exits = tuple(sorted(e for e in edges if not {s for s in successors[e] if not reverse_of(e, s)}))

    def lane_path(route_edges: tuple[str, ...]) -> list[tuple[str, str]] | None:
        """[(lane, via into the next lane)] driving ``route_edges`` without a lane change, rightmost first."""
        good: list[dict[str, tuple[str, str]]] = [{} for _ in route_edges]  # lane -> (next lane, via)
        good[-1] = {ln.getID(): ("", "") for ln in edges[route_edges[-1]].getLanes() if ln.getID() in lane_speed}
        for k in range(len(route_edges) - 2, -1, -1):
            for ln in edges[route_edges[k]].getLanes():
                for to, via in next_lanes.get(ln.getID(), ()):
                    if to in good[k + 1] and ln.getID() not in good[k]:
                        good[k][ln.getID()] = (to, via)
        if not good[0]:
            return None
        lane = min(good[0], key=lambda lid: net.getLane(lid).getIndex())
        path = []
        for k in range(len(route_edges)):
            to, via = good[k][lane]
            path.append((lane, via))
            lane = to
        return path

    def make_route(name: str, route_edges: tuple[str, ...]) -> Route | None:
        path = lane_path(route_edges)
        if path is None:
            return None
        length = sum(lane_length[lane] + _via_length(net, via, nxt)
                     for (lane, via), (nxt, _) in zip(path, path[1:] + [("", "")]))
        first = path[0][0]
        start = min(CAR_LENGTH, lane_length[first])  # the whole car on the lane
        shape = net.getLane(first).getShape()
        x, y = sumolib.geomhelper.positionAtShapeOffset(shape, start)
        angle = _angle_at(shape, start)
        return Route(name, route_edges, first, path[-1][0], float(length), float(start), float(x), float(y), angle)

    routes: list[Route] = []
    left_out = 0
    if route_path is None:
        for entry in entries:
            for exit_, route_edges in _shortest_paths(entry, exits, successors, edges).items():
                if exit_ == entry or reverse_of(entry, exit_):
                    continue
                route = make_route(f"{entry}>{exit_}", route_edges)
                if route is None:
                    left_out += 1
                else:
                    routes.append(route)
        if not entries:
            _fail(net_path, "it has no entry: no edge for cars that is not reached from another edge (the "
                            "network is closed, e.g. a ring; give it roads that start at its edge)")
        if not routes:
            _fail(net_path, f"no route leads from an entry ({', '.join(entries)}) to an exit without a U-turn"
                            + (f" or a lane change ({left_out} paths need one)" if left_out else ""))
    else:
        routes = _given_routes(route_path, edges, successors, make_route)
        entries = tuple(dict.fromkeys(r.edges[0] for r in routes))
        exits = tuple(dict.fromkeys(r.edges[-1] for r in routes))

    xmin, ymin, xmax, ymax = net.getBoundary()
    return IntersectionNetwork(
        net_file=str(net_path), route_file=str(route_path) if route_path else "",
        junctions=tuple(junctions), entries=entries, exits=exits, routes=tuple(routes),
        signals=tuple(sorted(t.getID() for t in net.getTrafficLights())),
        lane_speed=lane_speed, lane_length=lane_length, lane_shapes=lane_shapes,
        boundary=(float(xmin), float(ymin), float(xmax), float(ymax)), left_out=left_out,
    )


def _via_length(net, via: str, to_lane: str) -> float:
    """Length of the junction lanes from ``via`` into ``to_lane`` (a junction lane may come in parts)."""
    total = 0.0
    while via:
        lane = net.getLane(via)
        total += lane.getLength()
        via = next((c.getViaLaneID() for c in lane.getOutgoing() if c.getToLane().getID() == to_lane), "")
    return total


def _angle_at(shape, offset: float) -> float:
    """SUMO's heading (degrees clockwise from north) of the shape segment at ``offset``."""
    walked = 0.0
    for (x0, y0), (x1, y1) in zip(shape[:-1], shape[1:]):
        seg = math.hypot(x1 - x0, y1 - y0)
        if walked + seg >= offset or (x1, y1) == tuple(shape[-1]):
            return math.degrees(math.atan2(x1 - x0, y1 - y0)) % 360.0
        walked += seg
    return 0.0


def _shortest_paths(entry: str, exits, successors, edges) -> dict[str, tuple[str, ...]]:
    """Shortest edge path (by edge length, ties by edge ids) from ``entry`` to each reachable exit."""
    targets = set(exits)
    best = {entry: 0.0}
    parent: dict[str, str | None] = {entry: None}
    heap = [(0.0, entry)]
    found: dict[str, tuple[str, ...]] = {}
    while heap:
        dist, e = heapq.heappop(heap)
        if dist > best[e]:
            continue
        if e in targets and e != entry:
            path, cur = [], e
            while cur is not None:
                path.append(cur)
                cur = parent[cur]
            found[e] = tuple(reversed(path))
            continue  # an exit leads nowhere
        for s in sorted(successors[e]):
            nd = dist + edges[s].getLength()
            if nd < best.get(s, math.inf) - 1e-9:
                best[s], parent[s] = nd, e
                heapq.heappush(heap, (nd, s))
    return dict(sorted(found.items()))


def _given_routes(route_path: Path, edges, successors, make_route) -> list[Route]:
    root = ET.parse(route_path).getroot()
    found = []
    for el in root.iter("route"):
        name = el.get("id")
        if name is None:  # a vehicle's own route
            parent = next((v for v in root.iter() if el in list(v)), None)
            name = parent.get("id", "") if parent is not None else ""
        found.append((name or f"route{len(found)}", (el.get("edges") or "").split()))
    if not found:
        raise NetworkError(f"routes file {route_path}: has no <route> element (give routes as "
                           "<route id=\"...\" edges=\"...\"/>)")
    routes = []
    for name, route_edges in found:
        missing = [e for e in route_edges if e not in edges]
        if not route_edges or missing:
            raise NetworkError(f"routes file {route_path}: route {name!r} names edge(s) the network has no "
                               f"car lane on: {', '.join(missing) or '(no edges)'}")
        for a, b in zip(route_edges[:-1], route_edges[1:]):
            if b not in successors[a]:
                raise NetworkError(f"routes file {route_path}: route {name!r} goes from edge {a} to {b}, "
                                   "which are not connected")
        route = make_route(name, tuple(route_edges))
        if route is None:
            raise NetworkError(f"routes file {route_path}: route {name!r} needs a lane change, which the cars "
                               "never make (they keep their lane)")
        routes.append(route)
    return routes


def _digest(*paths: str) -> str:
    h = hashlib.sha1()
    for p in paths:
        if p:
            h.update(Path(p).read_bytes())
    return h.hexdigest()[:12]


def _routes_xml(network: IntersectionNetwork, prefixes: list[str]) -> bytes:
    routes = ET.Element("routes")
    ET.SubElement(routes, "vType", {"id": "car", "length": f"{CAR_LENGTH:g}", "minGap": "0", "sigma": "0",
                                    "speedFactor": "1", "speedDev": "0", "maxSpeed": "70",
                                    "vClass": VEHICLE_CLASS})
    for p in prefixes:
        for i, r in enumerate(network.routes):
            ET.SubElement(routes, "route", {"id": f"{p}r{i}", "edges": " ".join(p + e for e in r.edges)})
    return ET.tostring(routes, encoding="UTF-8", xml_declaration=True)


def route_file_for(network: IntersectionNetwork) -> Path:
    """The routes file SUMO loads for ``network`` (car type, routes ``r0``, ``r1``, ...), cached."""
    target = cache_root() / "intersections" / _digest(network.net_file, network.route_file)
    path = target / "routes.rou.xml"
    if not path.is_file():
        _publish(lambda tmp: (tmp / path.name).write_bytes(_routes_xml(network, [""])), target)
    return path


def copy_prefix(b: int) -> str:
    """Id prefix of env b's copy of the network (as for the generated layouts)."""
    return f"c{b}_"


def copies_of(network: IntersectionNetwork, num_envs: int) -> tuple[Path, Path, float]:
    """Network and routes files of ``num_envs`` copies of ``network`` side by side (cached).

    Each copy is the original converted to plain XML by netconvert with its ids
    prefixed and shifted east; the copies are joined into one network, and the
    length of every lane of every copy is checked against the original.

    Returns:
        ``(net_file, route_file, span)``, span = metres between two copies.

    Raises:
        NetworkError: the joined network differs from the original (use workers).
    """
    from imanet_sumo.sumo_sim import sumo_home

    xmin, _, xmax, _ = network.boundary
    span = math.ceil(xmax - xmin + COPY_GAP_M)
    key = f"{_digest(network.net_file, network.route_file)}-B{num_envs}"
    target = cache_root() / "intersection-copies" / key
    net, rou = target / "copies.net.xml", target / "copies.rou.xml"
    if net.is_file() and rou.is_file():
        return net, rou, float(span)
    netconvert = os.path.join(sumo_home(), "bin", "netconvert")
    prefixes = [copy_prefix(b) for b in range(num_envs)]
    env = {**os.environ, "SUMO_HOME": sumo_home()}

    def run(cmd):
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise NetworkError(f"network {network.net_file}: netconvert failed while copying it: "
                               f"{(proc.stderr or proc.stdout).strip()[-400:]}")

    def build_into(tmp: Path) -> None:
        kinds = {"nod": [], "edg": [], "con": [], "tll": []}
        for b, p in enumerate(prefixes):
            run([netconvert, "-s", network.net_file, "--prefix", p, "--offset.x", str(b * span),
                 "--plain-output-prefix", str(tmp / f"part{b}")])
            for kind in kinds:
                part = tmp / f"part{b}.{kind}.xml"
                if part.is_file():
                    kinds[kind].append(str(part))
        cmd = [netconvert, "--node-files", ",".join(kinds["nod"]), "--edge-files", ",".join(kinds["edg"]),
               "--connection-files", ",".join(kinds["con"]), "-o", str(tmp / net.name), "--no-warnings", "true"]
        if kinds["tll"]:
            cmd += ["--tllogic-files", ",".join(kinds["tll"])]
        run(cmd)
        got = {el.get("id"): float(el.get("length")) for el in ET.parse(tmp / net.name).getroot().iter("lane")}
        for p in prefixes:
            for lane, length in network.lane_length.items():
                other = got.get(":" + p + lane[1:] if lane.startswith(":") else p + lane)
                if other is None or abs(other - length) > 0.011:
                    raise NetworkError(f"network {network.net_file}: its copy {p} differs (lane {lane}: "
                                       f"{other} m, the original {length} m); use batching='workers'")
        (tmp / rou.name).write_bytes(_routes_xml(network, prefixes))
        for leftover in tmp.glob("part*"):
            leftover.unlink()

    _publish(build_into, target)
    return net, rou, float(span)
