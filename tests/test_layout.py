"""Road layout and route table: the single source shared by grid and SUMO."""

import numpy as np
import pytest

from gridworld.junction_layout import (
    HEADINGS,
    LEVELS,
    ObsLayout,
    build_layout,
    car_cells,
    encode_observations,
    same_cell_collisions,
)


@pytest.mark.parametrize("level, routes, entries, junctions", [
    ("easy", 2, 2, 1), ("medium", 12, 4, 1), ("hard", 40, 8, 4),
])
def test_route_table_sizes(level, routes, entries, junctions):
    layout = build_layout(level)
    assert layout.n_routes == routes
    assert len(layout.entries) == entries
    assert len(layout.junctions) == junctions
    for entry in layout.entries:
        assert layout.routes_from(entry)[0] == layout.routes.index(
            next(r for r in layout.routes if r.entry == entry and r.turn == "straight"))


@pytest.mark.parametrize("level", LEVELS)
def test_routes_are_contiguous_paths_edge_to_edge(level):
    layout = build_layout(level)
    g = layout.grid_size
    for route in layout.routes:
        steps = {(b[0] - a[0], b[1] - a[1]) for a, b in zip(route.cells, route.cells[1:])}
        assert steps <= set(HEADINGS.values()), route.name
        assert len(set(route.cells)) == len(route.cells), route.name
        for r, c in (route.cells[0], route.cells[-1]):
            assert r in (0, g - 1) or c in (0, g - 1), route.name
        assert all(layout.cell_id[r, c] >= 0 for r, c in route.cells)


def test_right_hand_traffic_and_turns_on_medium():
    layout = build_layout("medium")  # roads on rows/cols 6 and 7
    assert [lane.name for lane in layout.lanes] == ["E7", "W6", "S6", "N7"]
    by_name = {r.name: r for r in layout.routes}
    right = by_name["E7-right@S6"]  # the tight turn: one junction cell
    assert right.cells[right.turn_at] == (7, 6) and right.cells[right.turn_at + 1] == (8, 6)
    left = by_name["E7-left@N7"]  # the wide turn crosses the junction block
    assert left.cells[left.turn_at - 1: left.turn_at + 2] == ((7, 6), (7, 7), (6, 7))


def test_hard_turns_at_either_junction():
    layout = build_layout("hard")
    names = [r.name for r in layout.routes if r.entry == "E4"]
    assert names == ["E4-straight", "E4-right@S3", "E4-left@N4", "E4-right@S10", "E4-left@N11"]


@pytest.mark.parametrize("level, size, message", [
    ("huge", None, "level='huge'"), ("hard", 9, "grid_size=9: must be an integer >= 10"),
])
def test_bad_layout_parameters(level, size, message):
    with pytest.raises(ValueError, match=message):
        build_layout(level, size)


def test_observation_encoding_by_hand():
    layout = build_layout("easy")  # route 0 = E3 (row 3), route 1 = S3 (col 3)
    ol = ObsLayout(n_slots=4, n_routes=2, n_cells=layout.n_cells, vision=1)
    alive = np.array([[True, True, False, False]])
    route = np.array([[0, 1, 0, 0]])
    progress = np.array([[3, 2, 0, 0]])  # (3,3) and (2,3): car 1 is just north of car 0
    last = np.array([[-1, 1, 0, 0]])
    obs = encode_observations(layout, ol, alive, route, progress, last)
    s = ol.slices
    assert obs.shape == (1, 4, ol.dim) and ol.dim == 4 + 2 + 13 + 9 + 2
    assert obs[0, 0, s["slot"]].tolist() == [1, 0, 0, 0]
    assert obs[0, 1, s["route"]].tolist() == [0, 1]
    assert obs[0, 0, s["cell"]].argmax() == layout.cell_id[3, 3]
    assert obs[0, 0, s["window"]].tolist() == [0, 1, 0, 0, 0, 0, 0, 0, 0]
    assert obs[0, 1, s["window"]].tolist() == [0, 0, 0, 0, 0, 0, 0, 1, 0]
    assert obs[0, 0, s["last_action"]].tolist() == [0, 0]
    assert obs[0, 1, s["last_action"]].tolist() == [0, 1]
    assert not obs[0, 2:].any()


def test_same_cell_collisions_counts_each_other_car():
    layout = build_layout("easy")
    alive = np.array([[True, True, True, False]])
    cells = car_cells(layout, np.array([[0, 1, 0, 0]]), np.array([[3, 3, 1, 3]]))
    d = same_cell_collisions(cells, alive, layout.grid_size)
    assert d.tolist() == [[1, 1, 0, 0]]  # the dead slot at (3,3) does not count
