"""Tests of the SUMO networks of the Traffic Junction levels (real netconvert, sumolib, libsumo)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import sumolib  # noqa: E402 - the sumo extra that make test installs

import networks  # noqa: E402
from gridworld.junction_layout import build_layout  # noqa: E402
from imanet_sumo import cli  # noqa: E402

pytestmark = pytest.mark.sumo
LEVELS = ("easy", "medium", "hard")
L = 10.0


def _net(level):
    return sumolib.net.readNet(str(networks.network_files(level)["net"]), withInternal=True)


def _routes(level):
    root = ET.parse(networks.network_files(level)["routes"]).getroot()
    return [(r.get("id"), r.get("edges").split()) for r in root.iter("route")]


def _cell_of_xy(x, y, grid_size, cell_length=L):
    return grid_size - 1 - math.floor(y / cell_length), math.floor(x / cell_length)


@pytest.mark.parametrize("level", LEVELS)
def test_regeneration_reproduces_committed_files(tmp_path, level):
    files = networks.build(level, tmp_path / level)
    committed = networks.network_files(level)
    assert set(files) == set(networks.FILE_KINDS)
    for kind, path in files.items():
        assert path.name.endswith(".xml")
        assert path.read_bytes() == committed[kind].read_bytes(), f"{kind} of {level} differs from the committed file"


@pytest.mark.parametrize("level", LEVELS)
def test_routes_are_the_table_and_connected(level):
    layout = build_layout(level)
    net = _net(level)
    routes = _routes(level)
    assert [name for name, _ in routes] == [r.name for r in layout.routes]
    moves = set()
    for name, edges in routes:
        for a, b in zip(edges[:-1], edges[1:]):
            outgoing = {e.getID() for e in net.getEdge(a).getOutgoing()}
            assert b in outgoing, f"route {name}: no connection {a} -> {b}"
            moves.add((a, b))
        # starts and ends on the grid boundary (dead ends)
        assert net.getEdge(edges[0]).getFromNode().getType() == "dead_end"
        assert net.getEdge(edges[-1]).getToNode().getType() == "dead_end"
    # exactly the moves of the route table: no other connection between normal edges
    built = {
        (e.getID(), to.getID())
        for e in net.getEdges(withInternal=False)
        for to in e.getOutgoing()
    }
    assert built == moves


@pytest.mark.parametrize("level", LEVELS)
def test_junction_types_and_internal_links(level):
    layout = build_layout(level)
    net = _net(level)
    crossings = {c for block in layout.junctions for c in block}
    types = {n.getID(): n.getType() for n in net.getNodes()}
    assert "unregulated" not in types.values()
    regulated = sorted(k for k, t in types.items() if t == "priority")
    assert regulated == sorted(f"J{r}_{c}" for r, c in crossings)
    assert set(types.values()) <= {"priority", "dead_end", "internal"}
    internal = [e for e in net.getEdges(withInternal=True) if e.getID().startswith(":")]
    assert internal
    for e in net.getEdges(withInternal=False):
        for conns in e.getOutgoing().values():
            for c in conns:
                assert c.getViaLaneID().startswith(":"), f"{e.getID()}: connection without internal lane"


@pytest.mark.parametrize("level", LEVELS)
def test_tracks_match_grid_cells(level):
    layout = build_layout(level)
    net = _net(level)
    tracks = networks.tracks(level)
    assert [t.route for t in tracks] == [r.name for r in layout.routes]
    for route, track in zip(layout.routes, tracks):
        assert track.n_cells == len(route.cells)
        assert track.cell_start[0] == 0.0 and np.all(np.diff(track.cell_start) > 0)
        assert track.lanes[0] == f"{track.edges[0]}_0" and track.lanes[-1] == f"{track.edges[-1]}_0"
        assert track.length == pytest.approx(sum(net.getLane(x).getLength() for x in track.lanes), abs=0.02)
        if route.turn == "straight":
            assert track.length == pytest.approx(len(route.cells) * L, abs=0.02)
        else:  # the turn curve cuts the corner of its cell, by less than a car length
            assert len(route.cells) * L - 5.0 < track.length < len(route.cells) * L
        # The middle of each cell along the track lies, in SUMO's own geometry, in that cell.
        ends = np.append(track.cell_start[1:], track.length)
        for k, (a, b) in enumerate(zip(track.cell_start, ends)):
            mid = (a + b) / 2
            lane, pos = track.lane_at(mid)
            shape = net.getLane(lane).getShape()
            x, y = sumolib.geomhelper.positionAtShapeOffset(shape, pos * sumolib.geomhelper.polyLength(shape) / net.getLane(lane).getLength())
            assert _cell_of_xy(x, y, layout.grid_size) == route.cells[k], (route.name, k)
            assert track.cell_index(mid) == k
            assert track.distance(lane, pos) == pytest.approx(mid)
        assert track.cell_index(-0.1) == -1 and track.cell_index(track.length) == track.n_cells
        np.testing.assert_array_equal(track.cell_index(track.cell_start), np.arange(track.n_cells))


@pytest.mark.parametrize("cell_length", [12.5, 7.0])
def test_other_cell_length_scales_routes(tmp_path, cell_length):
    files = networks.build("medium", tmp_path, cell_length=cell_length)
    layout = build_layout("medium")
    for route, track in zip(layout.routes, networks.load_tracks(files["cells"])):
        n = len(route.cells)
        assert n * cell_length - 5.0 < track.length <= n * cell_length + 0.02
    root = ET.parse(files["nodes"]).getroot()
    xs = [float(n.get("x")) for n in root.iter("node")]
    assert max(xs) == pytest.approx(layout.grid_size * cell_length)


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="level='foo'"):
        networks.build("foo", tmp_path)
    with pytest.raises(ValueError, match="level='foo'"):
        networks.network_files("foo")
    for bad in (0, -1.0, 5.0, 6.2, 3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="cell_length"):
            networks.build("easy", tmp_path, cell_length=bad)
    with pytest.raises(ValueError, match="must be a number"):
        networks.build("easy", tmp_path, cell_length="10")
    with pytest.raises(FileNotFoundError):
        networks.network_files("easy", data_dir=tmp_path / "missing")
    track = networks.tracks("easy")[0]
    with pytest.raises(ValueError, match="not on route"):
        track.distance("S3_0_0", 1.0)
    with pytest.raises(ValueError, match="distance"):
        track.lane_at(track.length + 1)
    assert not any(tmp_path.iterdir())  # nothing written by a refused build


def test_cli_build(tmp_path, capsys):
    out = tmp_path / "nets"
    assert cli.main(["networks", "build", "--out", str(out), "--levels", "easy"]) == 0
    assert (out / "easy" / "easy.net.xml").read_bytes() == networks.network_files("easy")["net"].read_bytes()
    assert not (out / "medium").exists()
    assert cli.main(["networks", "build", "--out", str(out), "--levels", "easy,bogus"]) == 2
    assert "level='bogus'" in capsys.readouterr().err
    assert cli.main(["networks", "build", "--out", str(tmp_path / "x"), "--cell-length", "0"]) == 2
    assert "cell_length=0.0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    # never the package's own networks by default; a file as the folder is named
    with pytest.raises(SystemExit):
        cli.main(["networks", "build", "--levels", "easy"])
    assert "--out" in capsys.readouterr().err
    (tmp_path / "afile").write_text("mine")
    assert cli.main(["networks", "build", "--out", str(tmp_path / "afile"), "--levels", "easy"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err and (tmp_path / "afile").read_text() == "mine"


def _crossing_pair(level):
    """Two straight routes of ``level`` that cross, and the route distance of their crossing."""
    layout = build_layout(level)
    tracks = networks.tracks(level)
    for i, a in enumerate(layout.routes):
        for j, b in enumerate(layout.routes):
            common = set(a.cells) & set(b.cells)
            if a.turn == b.turn == "straight" and i < j and common:
                cell = common.pop()
                d = []
                for idx, r in ((i, a), (j, b)):
                    k = r.cells.index(cell)
                    end = tracks[idx].cell_start[k + 1]
                    d.append((tracks[idx].cell_start[k] + end) / 2)
                return (i, d[0]), (j, d[1])
    raise AssertionError("no crossing routes")


@pytest.mark.parametrize("level", LEVELS)
def test_sumo_drives_every_route_and_detects_junction_collisions(level):
    """Real SUMO: every route drivable end to end, positions map to the route's cells,
    and two cars meeting on a crossing give a junction collision."""
    import libsumo as traci

    layout = build_layout(level)
    tracks = networks.tracks(level)
    files = networks.network_files(level)
    traci.start([
        "sumo", "-n", str(files["net"]), "-r", str(files["routes"]), "--step-length", "0.25",
        "--collision.action", "warn", "--collision.check-junctions", "true",
        "--time-to-teleport", "-1", "--seed", "1", "--no-step-log", "true", "--no-warnings", "true",
    ])
    try:
        assert set(traci.route.getIDList()) == {r.name for r in layout.routes}
        # one car per route, 5 s apart (cars of different entries may still meet: not checked here)
        for i, route in enumerate(layout.routes):
            traci.vehicle.add(f"v{i}", route.name, "car", depart=str(5.0 * i), departPos="0", departSpeed="0")
        seen: dict[str, list[int]] = {}
        arrived = set()
        while traci.simulation.getMinExpectedNumber() > 0:
            for v in traci.simulation.getDepartedIDList():
                traci.vehicle.setSpeedMode(v, 32)
                traci.vehicle.setLaneChangeMode(v, 0)
                traci.vehicle.setSpeed(v, 10.0)
            traci.simulationStep()
            arrived.update(traci.simulation.getArrivedIDList())
            for v in traci.vehicle.getIDList():
                i = int(v[1:])
                track = tracks[i]
                d = track.distance(traci.vehicle.getLaneID(v), traci.vehicle.getLanePosition(v))
                k = track.cell_index(d)
                on_line = np.min(np.abs(np.append(track.cell_start, track.length) - d)) < 0.05
                if k < track.n_cells and not on_line:  # a point on a grid line is in both cells
                    x, y = traci.vehicle.getPosition(v)  # the car's front
                    assert _cell_of_xy(x, y, layout.grid_size) == layout.routes[i].cells[k]
                if k < track.n_cells:
                    seen.setdefault(v, []).append(k)
        assert arrived == {f"v{i}" for i in range(len(layout.routes))}
        for v, ks in seen.items():
            assert ks == sorted(ks) and ks[-1] == tracks[int(v[1:])].n_cells - 1

        # Two cars at the same distance from a crossing: SUMO reports a junction collision.
        (i, di), (j, dj) = _crossing_pair(level)
        t0 = traci.simulation.getTime() + 1.0
        ahead = max(di, dj) - min(di, dj)
        for name, idx, d in (("a", i, di), ("b", j, dj)):
            pos = ahead if d == max(di, dj) else 0.0
            traci.vehicle.add(name, layout.routes[idx].name, "car", depart=str(t0), departPos=f"{pos + 5.0:.2f}", departSpeed="0")
        events, left = [], set()
        while traci.simulation.getMinExpectedNumber() > 0:
            for v in traci.simulation.getDepartedIDList():
                traci.vehicle.setSpeedMode(v, 32)
                traci.vehicle.setLaneChangeMode(v, 0)
                traci.vehicle.setSpeed(v, 10.0)
            traci.simulationStep()
            events += traci.simulation.getCollisions()
            left.update(traci.simulation.getArrivedIDList())
        assert events and {e.type for e in events} == {"junction"}
        assert {frozenset((e.collider, e.victim)) for e in events} == {frozenset("ab")}
        assert left == {"a", "b"}  # the collision changed nothing: both drove to their route's end
    finally:
        traci.close()
