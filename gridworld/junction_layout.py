"""Road layout, route table and observation encoding of the Traffic Junction levels.

This module is the single source of truth shared by the grid Traffic Junction
(``gridworld.traffic_junction``), the SUMO network generator (``networks``) and
the SUMO environment: they all import it, none keeps a copy.

Coordinates are grid cells ``(row, col)``, rows growing southwards. Traffic keeps
to the right, so on a two-way road of rows (r, r+1) westbound cars use the
northern row r and eastbound cars the southern row r+1; on a two-way road of
columns (c, c+1) southbound cars use the western column c and northbound cars the
eastern column c+1.

Levels (TASKS.md):

=======  =========================================  ==========  =======
level    roads                                      junctions   routes
=======  =========================================  ==========  =======
easy     row G//2 west->east, col G//2 north->south  1           2
medium   two-way rows/cols (G//2-1, G//2)            1 (2x2)     12
hard     two-way rows/cols (a, a+1), (G-2-a, G-1-a)  4 (2x2)     40
=======  =========================================  ==========  =======

with a = G//5 (rows 3,4 and 10,11 on the 15x15 grid). Routes from each arrival
point (a road end at the grid edge): straight, plus, on two-way levels, one right
or one left turn at any junction the entry carriageway passes. A route turns at
most once (as in Sukhbaatar et al. 2016 and IC3Net).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

LEVELS = ("easy", "medium", "hard")
#: The grid size of each level (TASKS.md): the one table of it (the registry's ids,
#: the SUMO networks and the layout default all read it).
LEVEL_GRID = {"easy": 7, "medium": 14, "hard": 15}

# Unit steps (d_row, d_col) of the four headings.
HEADINGS = {"E": (0, 1), "W": (0, -1), "S": (1, 0), "N": (-1, 0)}

Cell = tuple[int, int]


@dataclass(frozen=True)
class Lane:
    """One one-lane carriageway crossing the whole grid.

    Attributes:
        name: e.g. ``"E3"`` (eastbound on row 3) or ``"S6"`` (southbound on col 6).
        heading: one of N, S, E, W.
        cells: the cells in driving order, from the grid edge where cars enter.
    """

    name: str
    heading: str
    cells: tuple[Cell, ...]


@dataclass(frozen=True)
class Route:
    """A path a car follows from an arrival point to the grid edge.

    Attributes:
        name: e.g. ``"E3-straight"``, ``"E7-right@S6"``.
        entry: name of the lane the car enters on (its arrival point).
        exit: name of the lane it leaves on (== entry when straight).
        turn: ``"straight"``, ``"right"`` or ``"left"``.
        turn_at: index in ``cells`` of the cell where the car changes lane (the
            crossing of entry and exit lanes); -1 when straight.
        cells: the cells in driving order; the car leaves after the last one.
    """

    name: str
    entry: str
    exit: str
    turn: str
    turn_at: int
    cells: tuple[Cell, ...]


@dataclass(frozen=True)
class Layout:
    """The roads, junctions and routes of one level at one grid size.

    Attributes:
        level: easy, medium or hard.
        grid_size: G, the grid is G x G.
        lanes: every carriageway.
        routes: the route table; a route's index is its route id.
        junctions: per junction, the sorted cells it covers (1 or 2x2).
        road_cells: [C, 2] every cell on a road, row-major; index = cell id.
        cell_id: [G, G] int, cell id of each grid cell or -1 off the road.
        route_cells: [R, L_max, 2] int, each route's cells, padded with -1.
        route_length: [R] int, number of cells of each route.
        entries: arrival points (entry lane names), in route-table order.
    """

    level: str
    grid_size: int
    lanes: tuple[Lane, ...]
    routes: tuple[Route, ...]
    junctions: tuple[tuple[Cell, ...], ...]
    road_cells: np.ndarray
    cell_id: np.ndarray
    route_cells: np.ndarray
    route_length: np.ndarray
    entries: tuple[str, ...]

    @property
    def n_routes(self) -> int:
        return len(self.routes)

    @property
    def n_cells(self) -> int:
        return len(self.road_cells)

    def routes_from(self, entry: str) -> list[int]:
        """Route ids that start at arrival point ``entry``."""
        return [i for i, r in enumerate(self.routes) if r.entry == entry]

    def lane(self, name: str) -> Lane:
        return next(lane for lane in self.lanes if lane.name == name)


def _lane(heading: str, index: int, g: int) -> Lane:
    """The lane with ``heading`` on row (E/W) or column (N/S) ``index``."""
    span = range(g) if heading in "ES" else range(g - 1, -1, -1)
    cells = tuple((index, k) for k in span) if heading in "EW" else tuple((k, index) for k in span)
    return Lane(f"{heading}{index}", heading, cells)


def _right_of(heading: str) -> str:
    dr, dc = HEADINGS[heading]
    return next(h for h, v in HEADINGS.items() if v == (dc, -dr))


def _left_of(heading: str) -> str:
    dr, dc = HEADINGS[heading]
    return next(h for h, v in HEADINGS.items() if v == (-dc, dr))


def _lanes_for(level: str, g: int) -> tuple[list[Lane], bool]:
    """The lanes of a level and whether its roads are two-way."""
    if level == "easy":
        c = g // 2
        return [_lane("E", c, g), _lane("S", c, g)], False
    if level == "medium":
        starts = [g // 2 - 1]
    else:
        a = g // 5
        starts = [a, g - 2 - a]
    lanes = []
    for r in starts:  # horizontal roads: westbound north row, eastbound south row
        lanes += [_lane("E", r + 1, g), _lane("W", r, g)]
    for c in starts:  # vertical roads: southbound west column, northbound east column
        lanes += [_lane("S", c, g), _lane("N", c + 1, g)]
    return lanes, True


def _min_grid(level: str) -> int:
    return {"easy": 3, "medium": 4, "hard": 10}[level]


@lru_cache(maxsize=None)
def build_layout(level: str, grid_size: int | None = None) -> Layout:
    """Build (and cache) the layout of ``level`` on a ``grid_size`` grid.

    Raises:
        ValueError: unknown level, or a grid too small for the level's roads.
    """
    if level not in LEVELS:
        raise ValueError(f"level={level!r}: must be one of {', '.join(LEVELS)}")
    g = LEVEL_GRID[level] if grid_size is None else grid_size
    if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < _min_grid(level):
        raise ValueError(f"grid_size={g!r}: must be an integer >= {_min_grid(level)} for level {level}")
    g = int(g)
    lanes, two_way = _lanes_for(level, g)

    routes: list[Route] = []
    for lane in lanes:
        routes.append(Route(f"{lane.name}-straight", lane.name, lane.name, "straight", -1, lane.cells))
        if not two_way:
            continue
        on_lane = set(lane.cells)
        for turn, side in (("right", _right_of(lane.heading)), ("left", _left_of(lane.heading))):
            # Perpendicular lanes of the wanted heading, in the order this lane meets them.
            targets = [t for t in lanes if t.heading == side]
            crossings = sorted(
                ((lane.cells.index(x), t) for t in targets for x in t.cells if x in on_lane),
                key=lambda item: item[0],
            )
            for k, target in crossings:
                x = lane.cells[k]
                cells = lane.cells[: k + 1] + target.cells[target.cells.index(x) + 1 :]
                name = f"{lane.name}-{turn}@{target.name}"
                routes.append(Route(name, lane.name, target.name, turn, k, cells))
    # Order: by arrival point, straight first, then turns in driving order (right first).
    order = {lane.name: i for i, lane in enumerate(lanes)}
    routes.sort(key=lambda r: (order[r.entry], r.turn_at, r.turn != "right"))

    road = sorted({c for lane in lanes for c in lane.cells})
    cell_id = np.full((g, g), -1, dtype=np.int64)
    for i, (r, c) in enumerate(road):
        cell_id[r, c] = i
    l_max = max(len(r.cells) for r in routes)
    route_cells = np.full((len(routes), l_max, 2), -1, dtype=np.int64)
    for i, r in enumerate(routes):
        route_cells[i, : len(r.cells)] = r.cells
    route_length = np.array([len(r.cells) for r in routes], dtype=np.int64)

    return Layout(
        level=level,
        grid_size=g,
        lanes=tuple(lanes),
        routes=tuple(routes),
        junctions=_junctions(lanes, two_way),
        road_cells=np.array(road, dtype=np.int64),
        cell_id=cell_id,
        route_cells=route_cells,
        route_length=route_length,
        entries=tuple(lane.name for lane in lanes),
    )


def _junctions(lanes: list[Lane], two_way: bool) -> tuple[tuple[Cell, ...], ...]:
    """Cells where lanes of different axes cross, grouped into junction blocks."""
    horizontal = [set(lane.cells) for lane in lanes if lane.heading in "EW"]
    vertical = [set(lane.cells) for lane in lanes if lane.heading in "NS"]
    crossing = sorted({c for h in horizontal for v in vertical for c in h & v})
    if not two_way:
        return tuple((c,) for c in crossing)
    blocks: list[list[Cell]] = []
    for cell in crossing:  # a two-way crossing is a 2x2 block of neighbouring cells
        for block in blocks:
            if any(abs(cell[0] - b[0]) <= 1 and abs(cell[1] - b[1]) <= 1 for b in block):
                block.append(cell)
                break
        else:
            blocks.append([cell])
    return tuple(tuple(sorted(b)) for b in blocks)


# ----------------------------------------------------------------- observations


@dataclass(frozen=True)
class ObsLayout:
    """Where each part of a car's observation vector lies (same in grid and SUMO).

    The vector is the concatenation, in this order, of: one-hot slot id [N_max],
    one-hot route id [R], one-hot current road cell [C], the (2v+1)^2 window of
    other cars' occupancy (row-major, 1 where at least one other car is, 0 off
    the grid), and the one-hot last action [2] (zeros before the car's first
    action).
    """

    n_slots: int
    n_routes: int
    n_cells: int
    vision: int
    n_actions: int = 2

    @property
    def window(self) -> int:
        return 2 * self.vision + 1

    @property
    def slices(self) -> dict[str, slice]:
        sizes = {
            "slot": self.n_slots,
            "route": self.n_routes,
            "cell": self.n_cells,
            "window": self.window**2,
            "last_action": self.n_actions,
        }
        out, start = {}, 0
        for name, size in sizes.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def dim(self) -> int:
        return self.slices["last_action"].stop


def car_cells(layout: Layout, route: np.ndarray, progress: np.ndarray) -> np.ndarray:
    """Grid cells [..., 2] of cars on ``route`` at index ``progress`` along it.

    Entries for dead slots may hold any route/progress; callers mask them.
    """
    p = np.clip(progress, 0, layout.route_cells.shape[1] - 1)
    return layout.route_cells[route, p]


@lru_cache(maxsize=None)
def _obs_tables(level: str, grid_size: int, vision: int) -> tuple[np.ndarray, np.ndarray]:
    """Lookup tables that turn the observation encoding into flat gathers.

    Returns:
        ``pos_cell`` [R * L_max]: road cell id at (route, progress), progress
        clipped like :func:`car_cells`; ``window_cells`` [C, (2v+1)^2]: road cell
        id of each window cell around a road cell, row-major, ``C`` (a bin no
        car ever occupies) where the window cell is off the road or the grid.
    """
    layout = build_layout(level, grid_size)
    g, c = layout.grid_size, layout.n_cells
    rc = layout.route_cells
    pos_cell = np.where(rc[..., 0] >= 0, layout.cell_id[rc[..., 0], rc[..., 1]], -1).reshape(-1)
    # A padded position (past a short route's end) behaves like car_cells' clip: it
    # never occurs for a live car, so any valid id will do; keep -1 out of indexing.
    pos_cell = np.where(pos_cell >= 0, pos_cell, 0)
    d = np.arange(-vision, vision + 1)
    rows = layout.road_cells[:, 0, None, None] + d[None, :, None]
    cols = layout.road_cells[:, 1, None, None] + d[None, None, :]
    inside = (rows >= 0) & (rows < g) & (cols >= 0) & (cols < g)
    ids = layout.cell_id[np.clip(rows, 0, g - 1), np.clip(cols, 0, g - 1)]
    window_cells = np.where(inside & (ids >= 0), ids, c).reshape(c, -1)
    return pos_cell, window_cells


@lru_cache(maxsize=None)
def _obs_lists(level: str, grid_size: int, vision: int) -> tuple[list[int], list[dict[int, int]]]:
    """:func:`_obs_tables` as Python lists, for the few-cars path of :func:`encode_observations`.

    Returns:
        ``pos_cell`` as a list, and per road cell a dict {road cell id: window
        square} of the road cells in its window (off-road squares left out).
    """
    pos_cell, window_cells = _obs_tables(level, grid_size, vision)
    n_cells = window_cells.shape[0]
    squares = [{int(w): k for k, w in enumerate(row) if w != n_cells} for row in window_cells.tolist()]
    return pos_cell.tolist(), squares


@lru_cache(maxsize=None)
def _obs_offsets(obs_layout: ObsLayout) -> tuple[int, int, int, int, int, int]:
    """Start of the slot, route, cell, window and last-action parts of ``obs_layout``, and its dim
    (cached: the properties build a dict on every call)."""
    sl = obs_layout.slices
    return (sl["slot"].start, sl["route"].start, sl["cell"].start, sl["window"].start, sl["last_action"].start,
            obs_layout.dim)


# Up to this many live cars, observations are encoded with plain Python: at that
# size each numpy call costs more than the work it does (the B = 1 SUMO env).
_FEW_CARS = 16


def encode_observations(
    layout: Layout,
    obs_layout: ObsLayout,
    alive: np.ndarray,
    route: np.ndarray,
    progress: np.ndarray,
    last_action: np.ndarray,
) -> np.ndarray:
    """Observations [B, N, D] float32 of every car, zero for dead slots.

    Args:
        alive: [B, N] bool, the slot holds a car on the grid.
        route: [B, N] int, route id of each slot's car.
        progress: [B, N] int, index of the car's cell along its route.
        last_action: [B, N] int, the car's previous action, -1 before its first.
    """
    b, n = alive.shape
    slot0, route0, cell0, window0, action0, dim = _obs_offsets(obs_layout)
    # Everything is written through flat indices into one buffer: scattering
    # with (env, slot, feature) index triples costs several times more.
    obs = np.zeros(b * n * dim, dtype=np.float32)
    flat = np.flatnonzero(alive)
    if flat.size == 0:
        return obs.reshape(b, n, dim)
    if flat.size <= _FEW_CARS:
        obs[_few_car_ones(layout, obs_layout, flat.tolist(), n, route, progress, last_action)] = 1.0
        return obs.reshape(b, n, dim)
    pos_cell, window_cells = _obs_tables(layout.level, layout.grid_size, obs_layout.vision)
    env, slot = np.divmod(flat, n)
    rt = route.reshape(-1)[flat]
    l_max = layout.route_cells.shape[1]
    cell = pos_cell[rt * l_max + np.clip(progress.reshape(-1)[flat], 0, l_max - 1)]
    base = flat * dim

    # Cars per road cell and env (one spare bin per env for off-road window cells).
    bins = layout.n_cells + 1
    env_bin = env * bins
    counts = np.bincount(env_bin + cell, minlength=b * bins)
    window = counts[env_bin[:, None] + window_cells[cell]]  # [K, (2v+1)^2]
    window[:, window.shape[1] // 2] -= 1  # the car itself
    # Few windows hold a car: write only the ones. (A 1-d flatnonzero is several
    # times faster than a 2-d nonzero.)
    car, square = np.divmod(np.flatnonzero(window > 0), window.shape[1])

    last = last_action.reshape(-1)[flat]
    acted = last >= 0
    ones = np.concatenate([
        base + (slot0 + slot),
        base + (route0 + rt),
        base + (cell0 + cell),
        base[car] + (window0 + square),
        base[acted] + (action0 + last[acted]),
    ])
    obs[ones] = 1.0
    return obs.reshape(b, n, dim)


def _few_car_ones(layout: Layout, obs_layout: ObsLayout, cars: list[int], n: int, route: np.ndarray,
                  progress: np.ndarray, last_action: np.ndarray) -> list[int]:
    """Flat indices of the ones of :func:`encode_observations` for the live slots ``cars`` (flat ids)."""
    pos_cell, squares = _obs_lists(layout.level, layout.grid_size, obs_layout.vision)
    slot0, route0, cell0, window0, action0, dim = _obs_offsets(obs_layout)
    l_max = layout.route_cells.shape[1]
    routes, prog, last = route.reshape(-1).tolist(), progress.reshape(-1).tolist(), last_action.reshape(-1).tolist()
    cells = [pos_cell[routes[i] * l_max + min(max(prog[i], 0), l_max - 1)] for i in cars]
    ones = []
    for i, c in zip(cars, cells):
        base = i * dim
        ones += (base + slot0 + i % n, base + route0 + routes[i], base + cell0 + c)
        if last[i] >= 0:
            ones.append(base + action0 + last[i])
        # A window square is 1 where another car of the same env is (duplicates are harmless).
        window, env = squares[c], i // n
        for j, other in zip(cars, cells):
            if j != i and j // n == env and other in window:
                ones.append(base + window0 + window[other])
    return ones


def speed_features(layout: Layout, obs_layout: ObsLayout, alive: np.ndarray, route: np.ndarray,
                   progress: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """The ``obs_speed`` part of a SUMO car's observation, [B, N, 1 + (2v+1)^2] float32.

    Feature 0 is the car's own speed; then, in the window's row-major order of
    :class:`ObsLayout`, the highest speed among the *other* cars in each window
    cell (0 where there is none or the cell is off the road). ``speed`` [B, N]
    is already normalised (speed / lane speed); dead slots get zeros.
    """
    b, n = alive.shape
    width = obs_layout.window ** 2
    out = np.zeros((b, n, 1 + width), dtype=np.float32)
    if not alive.any():
        return out
    pos_cell, window_cells = _obs_tables(layout.level, layout.grid_size, obs_layout.vision)
    l_max = layout.route_cells.shape[1]
    cell = pos_cell[route * l_max + np.clip(progress, 0, l_max - 1)]  # [B, N] road cell id
    spd = np.where(alive, speed, 0.0).astype(np.float32)
    out[..., 0] = spd
    # Highest speed per (env, road cell), one spare bin per env for off-road window cells.
    bins = layout.n_cells + 1
    flat = (np.arange(b)[:, None] * bins + cell)[alive]
    top = np.zeros(b * bins, dtype=np.float32)
    np.maximum.at(top, flat, spd[alive])
    env = np.broadcast_to(np.arange(b)[:, None, None] * bins, (b, n, 1))
    out[..., 1:] = top[env + window_cells[cell]]
    # The centre square is the car's own cell: only the others count there.
    same = (cell[:, :, None] == cell[:, None, :]) & alive[:, :, None] & alive[:, None, :]
    same &= ~np.eye(n, dtype=bool)[None]
    out[..., 1 + width // 2] = np.where(same, spd[:, None, :], 0.0).max(axis=2)
    out[~alive] = 0.0
    return out


def same_cell_collisions(cells: np.ndarray, alive: np.ndarray, grid_size: int) -> np.ndarray:
    """Grid-rule collisions: per car, how many other live cars share its cell.

    Args:
        cells: [B, N, 2] int grid cells of every slot.
        alive: [B, N] bool.

    Returns:
        [B, N] int, d_i(t) of eq. 27 (0 for dead slots). The number of colliding
        pairs of env b is ``d[b].sum() // 2``.
    """
    b, n = alive.shape
    cells_per_env = grid_size * grid_size
    key = (np.arange(b)[:, None] * cells_per_env + cells[..., 0] * grid_size + cells[..., 1])[alive]
    counts = np.bincount(key, minlength=b * cells_per_env)
    d = np.zeros((b, n), dtype=np.int64)
    d[alive] = counts[key] - 1
    return d
