"""Traffic Junction, grid version: cars cross junctions without colliding.

=====================  ======================================================
Agents                 ``car_0`` ... ``car_{N_max-1}``: N_max slots; a slot
                       holds at most one car at a time and is *dead* (zero
                       observation, ``alive == False``) while empty.
Actions                Discrete(2): 0 = forward (advance one cell along the
                       route), 1 = brake (stay).
Observation            float32 vector of length N_max + R + C + (2v+1)^2 + 2
                       (:class:`gridworld.junction_layout.ObsLayout`): one-hot
                       slot, one-hot route, one-hot current road cell, window
                       of other cars' occupancy, one-hot last action.
Reward (eq. 27)        ``r_i(t) = -10 d_i(t) - 0.01 tau_i(t)`` for every car that
                       acted at t; d_i = other cars in its cell after the moves,
                       tau_i = steps since it entered, this step included.
Episode end            always after ``max_steps`` steps (truncation:
                       ``infos[b]["terminated"] == False``).
Metrics                success (no collision in the episode), steps,
                       steps_per_agent (steps / N_max), avg_reward (mean return
                       of the cars that entered), collisions (colliding pairs
                       summed over steps), cars_entered, cars_completed,
                       travel_steps (mean steps of the completed cars).
Levels                 easy 7x7 / medium 14x14 / hard 15x15 (TASKS.md), with
                       the layout and route table of
                       :mod:`gridworld.junction_layout`.
Version                v1 (this module's first release).
=====================  ======================================================

One step, in order (all of it vectorised over the B envs):

1. every live car with ``forward`` advances one cell; a brake stays. A car that
   steps past the last cell of its route leaves: its slot dies and the car counts
   as completed;
2. collisions among the cars still on the grid: d_i is the number of other cars
   in car i's cell;
3. eq. 27 rewards for every car that acted (a car that left on this step still
   pays its time penalty);
4. arrivals: each arrival point, with probability ``p_arrive``, adds a car on a
   uniformly random route from that point into the lowest free slot. A slot freed
   on this very step is not reused before the next step, so two cars in one slot
   are always separated by at least one dead step (docs/CONTRACTS.md);
5. observations.

Choices where TASKS.md is silent:

- The episode starts with one round of arrivals (step 4 alone) at ``reset``, so the
  first observation can already hold cars.
- Arrivals are not blocked by a car sitting on the entry cell: the new car shares
  the cell, which is a collision if both are still there after the next moves
  (the newcomer sees the other car in its window first). Arrival points are
  handled in the layout's order, so with one free slot the first point wins.
- No arrivals on the final step (those cars could never act).
- ``avg_reward`` is 0.0 and ``travel_steps`` NaN when no car entered / completed.
- A car's travel time is its tau on the step it leaves: the route length when it
  never brakes.

Subclassing (the SUMO Traffic Junction reuses everything but the physics): only
the movement of cars and the detection of collisions are overridable, through
:meth:`TrafficJunctionCore._move_and_collide`; slot bookkeeping, arrivals drawn
from :class:`gridworld.core.CounterRNG`, rewards, metrics and observations stay
here. The hooks :meth:`~TrafficJunctionCore._on_reset`,
:meth:`~TrafficJunctionCore._on_enter` and :meth:`~TrafficJunctionCore._on_leave`
are no-ops on the grid and tell a simulator which cars to create or remove.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gridworld.core import MAX_AGENTS_LIMIT, MAX_GRID_LIMIT, MAX_STEPS_LIMIT, BatchCore, CounterRNG, StepResult, check_float, check_int
from gridworld.junction_layout import (
    LEVELS,
    Layout,
    ObsLayout,
    build_layout,
    car_cells,
    encode_observations,
    same_cell_collisions,
)
from gridworld.render import rgb_frame, text_frame

FORWARD, BRAKE = 0, 1
COLLISION_PENALTY = 10.0  # eq. 27
TIME_PENALTY = 0.01  # eq. 27
_DRAW_AHEAD = 32  # steps of arrival draws taken from the RNG in one call
# Up to this many arrival draws per step (B = 1 and small batches) the new cars are
# placed in plain Python, cheaper there than numpy (tests force both paths).
FEW_ARRIVAL_DRAWS = 128

# Render codes: 0 off-road, 1 empty road, 2 collision (two or more cars), 3 + i car in slot i.
_SLOT_CHARS = "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"


@dataclass(frozen=True)
class TrafficJunctionConfig:
    """Parameters of one Traffic Junction task (defaults: the easy level).

    Attributes:
        level: ``easy``, ``medium`` or ``hard`` (roads and junctions).
        grid_size: G, the grid is G x G (at least 3 / 4 / 10 by level).
        n_max: N_max, the number of car slots.
        p_arrive: probability that an arrival point adds a car at a step.
        max_steps: T_max, the length of every episode.
        vision: v, the occupancy window is (2v+1) x (2v+1) cells.
    """

    level: str = "easy"
    grid_size: int = 7
    n_max: int = 4
    p_arrive: float = 0.25
    max_steps: int = 20
    vision: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.level, str) or self.level not in LEVELS:
            raise ValueError(f"level={self.level!r}: must be one of {', '.join(LEVELS)}")
        grid_size = check_int("grid_size", self.grid_size, 1, MAX_GRID_LIMIT)
        build_layout(self.level, grid_size)  # raises if the grid is too small for the level
        object.__setattr__(self, "grid_size", grid_size)
        object.__setattr__(self, "n_max", check_int("n_max", self.n_max, 1, MAX_AGENTS_LIMIT))
        object.__setattr__(self, "p_arrive", check_float("p_arrive", self.p_arrive, 0, 1))
        object.__setattr__(self, "max_steps", check_int("max_steps", self.max_steps, 1, MAX_STEPS_LIMIT))
        object.__setattr__(self, "vision", check_int("vision", self.vision, 0, grid_size))


class TrafficJunctionCore(BatchCore):
    """B grid Traffic Junctions stepped together (see the module docstring).

    State (numpy arrays, B envs x N slots): ``alive``, ``route`` (route id),
    ``progress`` (index of the car's cell along its route), ``tau`` (steps since
    it entered), ``last_action`` (-1 before its first action), ``car_return``;
    per env ``t``, ``done``, ``collisions`` (pairs), ``cars_entered``,
    ``cars_completed``, ``travel_sum`` and ``return_sum``.

    Hooks for subclasses that simulate the cars elsewhere (SUMO):

    - ``_move_and_collide(forward)``: the physics of one step (see there).
    - ``_on_reset(seed)``: called by ``reset`` after the state is cleared and
      before the first arrivals.
    - ``_on_enter(env_idx, slot_idx, route_idx)``: cars just placed (arrays of
      equal length; progress 0 of their route).
    - ``_on_leave(env_idx, slot_idx)``: cars that passed the end of their route
      on this step (called after ``_move_and_collide``; their slots are already
      dead). Cars still on the road when an episode ends are simply dropped from
      the state; a simulator clears them in its next ``_on_reset``.
    - ``_metrics(b)``: the metrics dict of env b at its episode end; extend it
      with ``super()._metrics(b)`` to report more (e.g. SUMO's grid collisions).

    Args:
        config: the task parameters.
        num_envs: B.
    """

    agent_prefix = "car"
    action_names = ("forward", "brake")
    n_actions = 2

    def __init__(self, config: TrafficJunctionConfig, num_envs: int = 1):
        if not isinstance(config, TrafficJunctionConfig):
            raise ValueError(f"config={config!r}: must be a TrafficJunctionConfig")
        self.layout: Layout = build_layout(config.level, config.grid_size)
        self.obs_layout = ObsLayout(config.n_max, self.layout.n_routes, self.layout.n_cells, config.vision)
        self.obs_dim = self.obs_layout.dim
        self._init_slots(config, num_envs, [self.layout.routes_from(e) for e in self.layout.entries],
                         self.layout.route_length)

    def _init_slots(self, config, num_envs: int, per_entry: list[list[int]], route_length: np.ndarray) -> None:
        """The state of B envs' car slots, and the arrival table.

        A task with another road model (a user's SUMO network) calls this instead
        of ``__init__``: it needs only ``config.n_max``, ``p_arrive`` and
        ``max_steps``, the route ids of each arrival point (``per_entry``) and
        each route's length in progress units (a car leaves at that progress).
        """
        self.config = config
        self.num_envs = check_int("num_envs", num_envs, 1)
        self.n_agents = config.n_max
        self.max_steps = config.max_steps
        # The arrival probability in force: the task's, unless training's arrival curriculum
        # (imanet_sumo.train) lowers it for an epoch. The arrival draws do not depend on it.
        self.p_arrive = config.p_arrive
        self.rng = CounterRNG(self.num_envs)
        self._draws: np.ndarray | None = None  # arrival draws taken ahead, [B, _DRAW_AHEAD, 2, E]
        self._draw_next = 0

        # Arrival table: per arrival point, its route ids (padded with its first one).
        width = max(len(r) for r in per_entry)
        self._entry_routes = np.array([r + [r[0]] * (width - len(r)) for r in per_entry], dtype=np.int64)
        self._entry_n_routes = np.array([len(r) for r in per_entry], dtype=np.int64)
        self._route_length = np.asarray(route_length, dtype=np.int64)

        b, n = self.num_envs, self.n_agents
        self.alive = np.zeros((b, n), dtype=bool)
        self.route = np.zeros((b, n), dtype=np.int64)
        self.progress = np.zeros((b, n), dtype=np.int64)
        self.tau = np.zeros((b, n), dtype=np.int64)
        self.last_action = np.full((b, n), -1, dtype=np.int64)
        self.car_return = np.zeros((b, n), dtype=np.float64)
        self.t = np.zeros(b, dtype=np.int64)
        self.done = np.ones(b, dtype=bool)  # no episode until reset
        self.collisions = np.zeros(b, dtype=np.int64)
        self.cars_entered = np.zeros(b, dtype=np.int64)
        self.cars_completed = np.zeros(b, dtype=np.int64)
        self.travel_sum = np.zeros(b, dtype=np.int64)
        self.return_sum = np.zeros(b, dtype=np.float64)

    # ------------------------------------------------------------------ hooks

    def _move_and_collide(self, forward: np.ndarray) -> tuple[np.ndarray, list[dict[str, Any]] | None]:
        """Move the cars of one step and detect their collisions (the physics).

        Advances ``self.progress`` by one for the cars where ``forward`` is True;
        a car whose progress reaches its route length has left (the caller turns
        its slot dead). ``self.alive`` still holds the cars that acted. A
        simulator overrides this to drive its cars and write back into
        ``self.progress`` the cell each car is in (its route length once it has
        left the network); d then counts the collisions it detected.

        Args:
            forward: [B, N] bool, live cars of running envs that chose forward.

        Returns:
            ``(d, extra)``: d [B, N] int, the number of collisions each car is in
            on this step (d sums to an even number per env: one per car of each
            pair), and ``extra``, None or one dict per env merged into
            ``infos[b]``.
        """
        self.progress += forward
        on_grid = self.alive & (self.progress < self._route_length[self.route])
        cells = car_cells(self.layout, self.route, self.progress)
        return same_cell_collisions(cells, on_grid, self.layout.grid_size), None

    def _on_reset(self, seed: int | Sequence[int] | None) -> None:
        """Called by ``reset`` once the state is cleared; ``seed`` as given to reset."""

    def _on_enter(self, env_idx: np.ndarray, slot_idx: np.ndarray, route_idx: np.ndarray) -> None:
        """Cars placed at the start of route ``route_idx`` in ``(env_idx, slot_idx)``."""

    def _on_leave(self, env_idx: np.ndarray, slot_idx: np.ndarray) -> None:
        """Cars in ``(env_idx, slot_idx)`` that left the grid on this step."""

    # -------------------------------------------------------------- interface

    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in every env; return (obs, alive); ``seed`` as in :meth:`BatchCore.reset`."""
        if seed is not None:
            self.rng.seed(seed)
            self._draws = None  # numbers drawn ahead from the old stream
        for arr in (self.route, self.progress, self.tau, self.t, self.collisions, self.cars_entered,
                    self.cars_completed, self.travel_sum):
            arr.fill(0)
        self.alive.fill(False)
        self.last_action.fill(-1)
        self.car_return.fill(0.0)
        self.return_sum.fill(0.0)
        self.done.fill(False)
        self._on_reset(seed)
        self._arrive(np.ones(self.num_envs, dtype=bool), np.zeros_like(self.alive))
        return self._observe(), self.alive.copy()

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply ``actions`` [B, N] (0 forward, 1 brake); ignored for empty slots."""
        actions = self.check_actions(actions)
        running = ~self.done
        acted = self.alive.copy()  # finished envs hold no live car
        self.t += running
        self.tau += acted
        np.copyto(self.last_action, actions, where=acted)

        d, extra = self._move_and_collide(acted & (actions == FORWARD))
        d = np.where(acted, d, 0)
        left = acted & (self.progress >= self._route_length[self.route])
        if left.any():
            self.alive &= ~left
            self.cars_completed += left.sum(axis=1)
            self.travel_sum += np.where(left, self.tau, 0).sum(axis=1)
            self._on_leave(*np.divmod(np.flatnonzero(left), self.n_agents))

        rewards = np.where(acted, -COLLISION_PENALTY * d - TIME_PENALTY * self.tau, 0.0)
        self.car_return += rewards
        self.return_sum += rewards.sum(axis=1)
        self.collisions += d.sum(axis=1) // 2

        finishing = running & (self.t >= self.max_steps)
        self._arrive(running & ~finishing, left)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)] if extra is None else extra
        if finishing.any():
            for b in np.flatnonzero(finishing):
                infos[b]["metrics"] = self._metrics(b)
                infos[b]["terminated"] = False
            self.alive[finishing] = False
            self.done |= finishing
        return StepResult(self._observe(), self.alive.copy(), rewards.astype(np.float32), self.done.copy(), infos)

    # ---------------------------------------------------------------- helpers

    def _arrive(self, open_envs: np.ndarray, freed: np.ndarray) -> None:
        """Step 4: new cars at the arrival points of ``open_envs``.

        The draws have the same shape whatever the state, so env b's stream does
        not depend on the other envs of the batch. Arrival points claim the free
        slots in the layout's order, lowest slot first; slots in ``freed`` (left
        on this step) wait one step.
        """
        n_entries = len(self._entry_routes)
        u = self._arrival_draws(n_entries)  # [B, 2, E]: arrive?, which route
        if u.size <= FEW_ARRIVAL_DRAWS:
            placed = self._place_few(u, open_envs, freed)
            if placed is None:
                return
            env, slot, route = placed
        else:
            want = (u[:, 0] < self.p_arrive) & open_envs[:, None]
            if not want.any():
                return
            free = ~(self.alive | freed)
            rank = np.cumsum(want, axis=1) - 1  # k-th wanting point of its env takes its k-th free slot
            accept = want & (rank < free.sum(axis=1)[:, None])
            env, point = np.divmod(np.flatnonzero(accept), n_entries)  # faster than a 2-d nonzero
            if env.size == 0:
                return
            # The (r+1)-th free slot is the first whose running count of free slots exceeds r.
            slot = (np.cumsum(free[env], axis=1) <= rank[env, point][:, None]).sum(axis=1)
            n_routes = self._entry_n_routes[point]
            pick = np.minimum((u[env, 1, point] * n_routes).astype(np.int64), n_routes - 1)
            route = self._entry_routes[point, pick]
        self.alive[env, slot] = True
        self.route[env, slot] = route
        self.progress[env, slot] = 0
        self.tau[env, slot] = 0
        self.last_action[env, slot] = -1
        self.car_return[env, slot] = 0.0
        self.cars_entered += np.bincount(env, minlength=self.num_envs)
        self._on_enter(env, slot, route)

    def _arrival_draws(self, n_entries: int) -> np.ndarray:
        """This step's arrival draws [B, 2, E]: exactly what ``self.rng.random(2, E)`` returns.

        The RNG hands out consecutive numbers of each env's stream, so drawing
        ``_DRAW_AHEAD`` steps' worth at once gives the same numbers in the same
        order; one call then serves that many steps (at B = 1 the call's cost is
        all overhead). ``self.rng`` is drawn from nowhere else, and ``reset(seed)``
        drops the unused rest (the stream starts again), so every result is as with
        one draw per step.
        """
        if self._draws is None or self._draw_next == self._draws.shape[1]:
            self._draws = self.rng.random(_DRAW_AHEAD, 2, n_entries)
            self._draw_next = 0
        u = self._draws[:, self._draw_next]
        self._draw_next += 1
        return u

    def _place_few(self, u: np.ndarray, open_envs: np.ndarray,
                   freed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`_arrive`'s choice of (env, slot, route) for the new cars, in plain
        Python: for a few envs (B = 1) cheaper than numpy's per-call overhead. None if no car arrives."""
        p_arrive = self.p_arrive
        n_routes, routes = self._entry_n_routes.tolist(), self._entry_routes.tolist()
        busy = None
        env, slot, route = [], [], []
        for b, (is_open, (arrive, which)) in enumerate(zip(open_envs.tolist(), u.tolist())):
            wants = [e for e, x in enumerate(arrive) if x < p_arrive] if is_open else ()
            if not wants:
                continue
            if busy is None:
                busy = (self.alive | freed).tolist()
            free = [i for i, x in enumerate(busy[b]) if not x]
            for e, i in zip(wants, free):  # arrival points in order take the lowest free slots
                k = n_routes[e]
                env.append(b)
                slot.append(i)
                route.append(routes[e][min(int(which[e] * k), k - 1)])
        if not env:
            return None
        return np.array(env, dtype=np.int64), np.array(slot, dtype=np.int64), np.array(route, dtype=np.int64)

    def _observe(self) -> np.ndarray:
        return encode_observations(self.layout, self.obs_layout, self.alive, self.route, self.progress,
                                   self.last_action)

    def _metrics(self, b: int) -> dict[str, float]:
        """Episode metrics of env ``b`` (a flat dict of floats, CONTRACTS.md)."""
        entered, completed = int(self.cars_entered[b]), int(self.cars_completed[b])
        steps = int(self.t[b])
        return {
            "success": float(self.collisions[b] == 0),
            "steps": float(steps),
            "steps_per_agent": steps / self.n_agents,
            "avg_reward": float(self.return_sum[b] / entered) if entered else 0.0,
            "collisions": float(self.collisions[b]),
            "cars_entered": float(entered),
            "cars_completed": float(completed),
            "travel_steps": float(self.travel_sum[b] / completed) if completed else float("nan"),
        }

    # -------------------------------------------------------------- rendering

    def _codes(self, b: int) -> np.ndarray:
        self._check_index(b)
        g = self.layout.grid_size
        codes = np.zeros((g, g), dtype=np.int64)
        road = self.layout.road_cells
        codes[road[:, 0], road[:, 1]] = 1
        slots = np.flatnonzero(self.alive[b])
        if slots.size:
            cells = car_cells(self.layout, self.route[b, slots], self.progress[b, slots])
            codes[cells[:, 0], cells[:, 1]] = 3 + slots
            flat = cells[:, 0] * g + cells[:, 1]
            shared = np.bincount(flat, minlength=g * g) > 1
            codes.reshape(-1)[shared] = 2
        return codes

    def _check_index(self, b: int) -> None:
        check_int("env_index", b, 0, self.num_envs - 1)

    def agent_cells(self) -> np.ndarray:
        """[B, N, 2] grid cell of every car (a route's last cell once it has left)."""
        return self.layout.route_cells[self.route, np.minimum(self.progress, self.layout.route_cells.shape[1] - 1)]

    def render_text(self, env_index: int = 0) -> str:
        """A text frame of env ``env_index`` under a header line (t, cars, collisions).

        Symbols: ``#`` off-road, ``.`` road, the slot's digit/letter (0-9, a-z,
        A-Z, then ``+``) for a car, ``X`` for a cell two or more cars share.
        """
        codes = self._codes(env_index)
        slot_chars = "".join(_SLOT_CHARS[i] if i < len(_SLOT_CHARS) else "+" for i in range(self.n_agents))
        b = env_index
        header = (f"t={int(self.t[b])}/{self.max_steps} cars={int(self.alive[b].sum())} "
                  f"collisions={int(self.collisions[b])}")
        return text_frame(codes, "#.X" + slot_chars, header)

    def render_rgb(self, env_index: int = 0) -> np.ndarray:
        """An RGB frame [16G, 16G, 3] uint8 of env ``env_index``.

        Green off-road, grey road, one colour per slot, red where cars share a cell.
        """
        codes = self._codes(env_index)
        hues = 0.12 + 0.76 * np.arange(self.n_agents) / self.n_agents  # keep clear of red
        # A simple hue wheel (HSV with s = v = 0.9) keeps slots apart in a GIF.
        k = (np.array([5.0, 3.0, 1.0])[None, :] + hues[:, None] * 6.0) % 6.0
        cars = 0.9 - 0.9 * 0.9 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
        palette = np.vstack([[30, 110, 40], [200, 200, 200], [230, 20, 20], (cars * 255).round()])
        return rgb_frame(codes, palette.astype(np.uint8))
