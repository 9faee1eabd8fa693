"""Traffic Junction on any SUMO network a user brings (``sumo-intersection``).

=====================  ======================================================
Agents                 ``car_0`` ... ``car_{N_max-1}``: N_max slots, as in
                       the grid Traffic Junction.
Actions                Discrete(2): 0 = forward (accelerate toward the speed
                       limit of the lane the car is on, at most ``accel``),
                       1 = brake (decelerate toward standstill, at most
                       ``decel``); SUMO's vehicle dynamics, no safety rules.
Observation            float32 vector of length N_max + 3 + 6k + 2, the same
                       on every network: one-hot slot; own speed / speed
                       limit, distance to the next junction / ``radius``
                       (1 beyond it, 0 inside a junction), progress along the
                       route (0 to 1); for the ``k`` nearest other cars within
                       ``radius`` metres (nearest first, zero-padded): present,
                       position ahead and to the left in the car's own frame
                       / ``radius``, cos and sin of the heading difference,
                       speed / own speed limit; one-hot last action.
Reward (eq. 27)        ``r_i(t) = -10 d_i(t) - 0.01 tau_i(t)``; d_i = the
                       collisions SUMO reported for car i during the step.
Episode end            always after ``max_steps`` decision steps.
Metrics                the grid ones (``collisions`` = SUMO's pairs) plus
                       ``insert_failures``, ``mean_speed`` (m/s),
                       ``travel_time`` (s, completed cars), ``hard_brakes``,
                       ``throughput`` (cars completed per hour of simulated
                       time) and, with ``ssm``, ``conflicts``.
Infos per step         ``collision_events``, ``insert_failures`` and, at an
                       episode's end with ``ssm``, ``conflicts``, with the
                       keys of the grid-layout SUMO env.
Version                v1.
=====================  ======================================================

What the env takes from the network (entries, exits, routes, junctions,
signals, and every reason it refuses one) is :mod:`networks.intersection`;
``imanet-sumo networks inspect NET_FILE`` prints it. Each entry adds a car with
probability ``p_arrive`` per decision step on a uniformly random route from it,
into the lowest free slot (the grid Traffic Junction's slot and arrival code,
:meth:`gridworld.traffic_junction.TrafficJunctionCore._init_slots`, with one
"progress" unit per route: 0 on the road, 1 once the car arrived). A new car
stands with its front 5 m into its entry lane at the lane's speed limit
(``depart_speed`` changes it). Traffic lights are switched off (the agents are
the control) unless ``keep_signals``; kept lights are obeyed (SUMO's speed mode
bit "brake hard for a red light" on).

Cars never change lanes; SUMO's lane order is mended as in the grid layouts
(:func:`imanet_sumo.sumo_physics.repair_lane_order`). Batches of B > 1 envs run
as one simulation of B copies of the network (:func:`networks.intersection.copies_of`)
or as worker processes, as the grid-layout SUMO env does.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gridworld.core import MAX_AGENTS_LIMIT, MAX_STEPS_LIMIT, check_float, check_int
from gridworld.traffic_junction import TrafficJunctionCore
from imanet_sumo.ssm import SsmSettings
from imanet_sumo.sumo_batching import make_batch
from imanet_sumo.sumo_core import SumoCore
from imanet_sumo.sumo_physics import KINEMATIC_TYPE, SlotCars, SumoSettings, _prefixed, _slot_color
from imanet_sumo.sumo_physics import check_bool, repair_lane_order
from imanet_sumo.sumo_sim import KINEMATIC_SPEED_MODE, SumoSim, parse_options
from networks.intersection import IntersectionNetwork, read_network, route_file_for

#: Per-car state the physics reports after each step (``state[..., k]``).
STATE = ("x", "y", "angle", "speed", "allowed", "to_junction", "progress", "left")
X, Y, ANGLE, SPEED, ALLOWED, TO_JUNCTION, PROGRESS, LEFT = range(len(STATE))
RED_LIGHT_BIT = 16  # speed mode: brake hard to avoid passing a red light
OTHER_FEATURES = 6  # present, ahead, left, cos, sin, speed


@dataclass(frozen=True)
class IntersectionTask:
    """The task parameters of ``sumo-intersection`` (:class:`SumoIntersectionConfig` adds the SUMO ones).

    Attributes:
        net_file: the SUMO network (``.net.xml``), required; kept as an absolute path.
        route_file: a routes file whose ``<route>`` elements replace the routes
            derived from the network ("" for derived ones).
        n_max: N_max, car slots.
        p_arrive: probability that an entry adds a car at a decision step.
        max_steps: T_max, decision steps per episode.
        k: other cars in the observation.
        radius: how far a car sees (m).
        keep_signals: keep the network's traffic lights and obey them.
    """

    PATHS = ("net_file", "route_file")  # file parameters, stored as absolute paths (EnvSpec.resolved)

    net_file: str = ""
    route_file: str = ""
    n_max: int = 10
    p_arrive: float = 0.05
    max_steps: int = 60
    k: int = 4
    radius: float = 50.0
    keep_signals: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.net_file, str) or not self.net_file:
            raise ValueError(f"net_file={self.net_file!r}: required, the path of a SUMO network "
                             "(e.g. --set net_file=my.net.xml; see imanet-sumo networks inspect)")
        object.__setattr__(self, "net_file", os.path.abspath(self.net_file))
        if not isinstance(self.route_file, str):
            raise ValueError(f"route_file={self.route_file!r}: must be a path of a routes file, or ''")
        if self.route_file:
            object.__setattr__(self, "route_file", os.path.abspath(self.route_file))
        object.__setattr__(self, "n_max", check_int("n_max", self.n_max, 1, MAX_AGENTS_LIMIT))
        object.__setattr__(self, "p_arrive", check_float("p_arrive", self.p_arrive, 0.0, 1.0))
        object.__setattr__(self, "max_steps", check_int("max_steps", self.max_steps, 1, MAX_STEPS_LIMIT))
        object.__setattr__(self, "k", check_int("k", self.k, 0, 64))
        object.__setattr__(self, "radius", check_float("radius", self.radius, 1.0, 10_000.0))
        check_bool("keep_signals", self.keep_signals)


@dataclass(frozen=True)
class SumoIntersectionConfig(SumoSettings, IntersectionTask):
    """Parameters of ``sumo-intersection``: :class:`IntersectionTask` and :class:`SumoSettings`."""

    def network(self) -> IntersectionNetwork:
        """The network as the env uses it (a :class:`~networks.intersection.NetworkError` if it cannot)."""
        return read_network(self.net_file, self.route_file)


@dataclass(frozen=True)
class IntersectionSpec:
    """What one env's physics needs (picklable, for worker processes)."""

    net_file: str
    route_file: str  # the user's, or ""
    sumo_routes: str  # the routes file SUMO loads (networks.intersection.route_file_for)
    n_slots: int
    step_length: float
    substeps: int
    backend: str
    gui: bool
    sumo_options: str
    accel: float
    decel: float
    depart_speed: float | None
    keep_signals: bool
    ssm: SsmSettings | None = None

    @property
    def decision_seconds(self) -> float:
        return self.step_length * self.substeps

    def network(self) -> IntersectionNetwork:
        return read_network(self.net_file, self.route_file)

    def make_sim(self, net_file: str | None = None, route_file: str | None = None) -> SumoSim:
        sim = SumoSim(net_file or self.net_file, route_file or self.sumo_routes, step_length=self.step_length,
                      backend=self.backend, gui=self.gui, extra_options=parse_options(self.sumo_options),
                      ssm=self.ssm)
        sim.define_type(KINEMATIC_TYPE, "car", self.accel, self.decel)
        return sim

    def make_physics(self, sim: SumoSim | None = None, prefix: str = "", x_offset: float = 0.0):
        return IntersectionPhysics(self, sim, prefix, x_offset)

    def copies(self, num_envs: int):
        from networks.intersection import copies_of

        return copies_of(self.network(), num_envs)

    def empty_state(self, num_envs: int) -> np.ndarray:
        return np.zeros((num_envs, self.n_slots, len(STATE)), dtype=np.float64)


def depart_speed(network: IntersectionNetwork, route: int, configured: float | None) -> float:
    """A new car's speed on ``route``: the configured ``depart_speed``, else its entry lane's limit."""
    return configured if configured is not None else network.lane_speed[network.routes[route].lane]


def entry_state(network: IntersectionNetwork, route: int, speed: float) -> list[float]:
    """The state of a car that has just entered on ``route`` at ``speed`` (no SUMO call needed)."""
    r = network.routes[route]
    return [r.x, r.y, r.angle, speed, network.lane_speed[r.lane], network.lane_length[r.lane] - r.start,
            r.start / r.length, 0.0]


class IntersectionPhysics(SlotCars):
    """One env's cars on a user's network, addressed by slot (see the module docstring).

    Args:
        spec: the env's files and SUMO settings.
        sim: a simulation shared with other envs (network copies), or None for its own.
        prefix: the id prefix of this env's copy in ``sim``.
        x_offset: how far east of the original this copy lies (m).
    """

    def __init__(self, spec: IntersectionSpec, sim: SumoSim | None = None, prefix: str = "", x_offset: float = 0.0):
        self.spec = spec
        self.net = spec.network()
        self.sim = sim if sim is not None else spec.make_sim()
        self.prefix = prefix
        self.x_offset = x_offset
        self.seconds = spec.decision_seconds
        if not spec.keep_signals and self.net.signals:
            self.sim.signals_off = self.sim.signals_off + tuple(_prefixed(t, prefix) for t in self.net.signals)
        self._speed_mode = KINEMATIC_SPEED_MODE | (RED_LIGHT_BIT if spec.keep_signals else 0)
        routes = self.net.routes
        self._route_names = [r.name for r in routes]
        self._sumo_routes = [f"{prefix}r{i}" for i in range(len(routes))]
        self._lane = [_prefixed(r.lane, prefix) for r in routes]
        self._via = [(_prefixed(r.lane, prefix), _prefixed(r.last_lane, prefix)) for r in routes]
        self._length = [r.length for r in routes]
        self._start = [r.start for r in routes]
        # Lane speed limits and lengths under this copy's ids (a dict lookup per car and step).
        self._allowed = {_prefixed(lane, prefix): s for lane, s in self.net.lane_speed.items()}
        self._lane_length = {_prefixed(lane, prefix): v for lane, v in self.net.lane_length.items()}
        self.episode = 0
        self.reseats = 0
        self._clear_state()

    def _clear_state(self) -> None:
        n = self.spec.n_slots
        self.veh: list[str | None] = [None] * n
        self.route = [0] * n
        self.base = [0.0] * n  # route distance of the front at odometer zero
        self.state = [[0.0] * len(STATE) for _ in range(n)]
        self.target = [None] * n
        self.slot_of: dict[str, int] = {}
        self.history: dict[str, tuple[int, int]] = {}

    def begin(self, episode: int) -> None:
        self.episode = episode
        self._fresh = False
        self.t0 = self.sim.time()
        self._clear_state()

    def enter(self, slots, routes, step: int) -> list[dict[str, Any]]:
        failures = []
        for slot, route in zip(map(int, slots), map(int, routes)):
            vid = self.sim.new_vehicle_id(f"{self.prefix}s{slot}")
            speed = depart_speed(self.net, route, self.spec.depart_speed)
            color = _slot_color(slot, self.spec.n_slots) if self.spec.gui else None
            reason = self.sim.insert(vid, self._sumo_routes[route], self._lane[route], self._start[route],
                                     type_id=KINEMATIC_TYPE, color=color, speed=speed, speed_mode=self._speed_mode)
            if reason is not None:
                failures.append({"episode": self.episode, "step": step, "slot": slot,
                                 "route": self._route_names[route], "reason": reason})
                continue
            self.veh[slot], self.route[slot] = vid, route
            self.base[slot] = self._start[route]
            self.state[slot] = entry_state(self.net, route, speed)
            self.target[slot] = speed
            self.slot_of[vid] = slot
            self.history[vid] = (slot, route)
        return failures

    def command(self, forward) -> None:
        """Forward: the speed limit of the car's lane; brake: 0 (SUMO gets there within accel/decel)."""
        forward = forward.tolist() if isinstance(forward, np.ndarray) else list(forward)
        changed = []
        for i, vid in enumerate(self.veh):
            if vid is None:
                continue
            want = self.state[i][ALLOWED] if forward[i] else 0.0
            if self.target[i] != want:
                self.target[i] = want
                changed.append((vid, want))
        if changed:
            self.sim.set_speeds([v for v, _ in changed], [s for _, s in changed])

    def settle(self, collisions, arrived: set[str], step: int):
        """Read back the cars after the SUMO steps: ``(state [N, S], d [N], events, speed [N])``."""
        veh = self.veh
        d = np.zeros(self.spec.n_slots, dtype=np.int64)
        events = []
        for c in collisions:
            a, b = self.slot_of.get(c.collider), self.slot_of.get(c.victim)
            if a is None or b is None:
                continue  # another env's pair (network copies)
            d[a] += 1
            d[b] += 1
            events.append(self._event(c, a, b, step))
        on_road = []
        gone = [i for i, vid in enumerate(veh) if vid is not None and vid in arrived]
        for i in gone:
            st = self.state[i]
            st[SPEED], st[PROGRESS], st[LEFT] = 0.0, 1.0, 1.0
            del self.slot_of[veh[i]]
            veh[i] = None
        live = [i for i, vid in enumerate(veh) if vid is not None]
        for i, ((x, y), angle, speed, lane, pos, dist) in zip(live, self.sim.car_states([veh[i] for i in live])):
            vid = veh[i]
            # Positions and headings to 1e-6 (m, degrees), as in a single env: a network
            # copy lies further east and SUMO's sums there round differently in the last bits.
            x, y, angle = round(x - self.x_offset, 6), round(y, 6), round(angle, 6)
            allowed = self._allowed.get(lane, self.state[i][ALLOWED])
            to_junction = 0.0 if lane.startswith(":") else max(0.0, self._lane_length.get(lane, pos) - pos)
            progress = min(1.0, max(0.0, (self.base[i] + dist) / self._length[self.route[i]]))
            self.state[i] = [x, y, angle, speed, allowed, to_junction, progress, 0.0]
            on_road.append((lane, pos, i, vid, self._via[self.route[i]], dist))
        if len(on_road) > 1:
            dist_of = {vid: dist for _, _, _, vid, _, dist in on_road}

            def restore(group) -> None:  # a re-seat keeps the speed and moves the odometer
                ids = [vid for _, _, vid in group]
                self.sim.set_previous_speeds(ids, [self.state[i][SPEED] for _, i, _ in group])
                for (_, i, vid), new in zip(group, self.sim.distances(ids)):
                    self.base[i] += dist_of[vid] - new

            self.reseats += repair_lane_order(self.sim, [c[:5] for c in on_road], restore)
        state = np.array(self.state, dtype=np.float64)
        for i, vid in enumerate(veh):  # a car that left keeps no state for the slot's next car
            if vid is None:
                self.state[i] = [0.0] * len(STATE)
        return state, d, events, state[:, SPEED].copy()

    def _junction_at(self, x: float, y: float) -> str:
        return self.net.junction_at(x, y)

    def _event(self, c, a: int, b: int, step: int) -> dict[str, Any]:
        event = super()._event(c, a, b, step)
        event["x"], event["y"] = round(event["x"], 6), round(event["y"], 6)  # as in a single env (see settle)
        return event

    def conflict_records(self, conflicts) -> list[dict[str, Any]]:
        records = super().conflict_records(conflicts)
        for r in records:
            r["x"], r["y"] = round(r["x"], 6), round(r["y"], 6)  # as in a single env (see settle)
        return records


def intersection_spec(config: SumoIntersectionConfig) -> IntersectionSpec:
    network = config.network()
    return IntersectionSpec(
        net_file=config.net_file, route_file=config.route_file, sumo_routes=str(route_file_for(network)),
        n_slots=config.n_max, step_length=config.step_length, substeps=config.substeps, backend=config.backend,
        gui=config.gui, sumo_options=config.sumo_options, accel=config.accel, decel=config.decel,
        depart_speed=config.depart_speed, keep_signals=config.keep_signals,
        ssm=config.ssm_settings() if config.ssm else None,
    )


class SumoIntersectionCore(SumoCore, TrafficJunctionCore):
    """B envs on one user's network stepped together (see the module docstring).

    The slot, arrival, reward and metric code is the grid Traffic Junction's;
    the road model (routes, observations, physics) is the network's.
    """

    def __init__(self, config: SumoIntersectionConfig, num_envs: int = 1):
        if not isinstance(config, SumoIntersectionConfig):
            raise ValueError(f"config={config!r}: must be a SumoIntersectionConfig")
        self.network = config.network()
        per_entry = [self.network.routes_from(e) for e in self.network.entries]
        self._init_slots(config, num_envs, per_entry, np.ones(len(self.network.routes), dtype=np.int64))
        self.k = config.k
        self.obs_dim = self.n_agents + 3 + OTHER_FEATURES * self.k + 2
        self.spec = intersection_spec(config)
        self._physics = make_batch(self.spec, self.num_envs, config.batching)
        self._init_sumo(config)
        self.state = np.zeros((self.num_envs, self.n_agents, len(STATE)), dtype=np.float64)
        self._entry_states = [entry_state(self.network, r, depart_speed(self.network, r, config.depart_speed))
                              for r in range(len(self.network.routes))]

    # ------------------------------------------------------------------ hooks

    def _on_reset(self, seed: int | Sequence[int] | None) -> None:
        self._reset_sumo(seed, (self.state,))

    def _on_enter(self, env_idx: np.ndarray, slot_idx: np.ndarray, route_idx: np.ndarray) -> None:
        self._queue_entering(env_idx, slot_idx, route_idx)
        for b, slot, route in zip(env_idx.tolist(), slot_idx.tolist(), route_idx.tolist()):
            self.state[b, slot] = self._entry_states[route]

    def _refused(self, b: int, slot: int) -> None:
        self.state[b, slot] = 0.0

    def _move_and_collide(self, forward: np.ndarray) -> tuple[np.ndarray, list[dict[str, Any]]]:
        acted = self.alive
        state, d, events, speed = self._physics.move(forward, ~self.done, self.t)
        self._count_speeds(acted & (state[..., LEFT] == 0.0), self.state[..., SPEED], speed)
        self.state = np.where(acted[..., None], state, self.state)
        self.progress = np.where(acted, state[..., LEFT].astype(np.int64), self.progress)
        failures = self._take_failures()
        infos = [{"collision_events": events[b], "insert_failures": failures[b]} for b in range(self.num_envs)]
        self._finish_ssm(infos)
        return d, infos

    def _metrics(self, b: int) -> dict[str, float]:
        metrics = super()._metrics(b)
        seconds = int(self.t[b]) * self.config.decision_seconds
        self._sumo_metrics(metrics, b, {"throughput": metrics["cars_completed"] * 3600.0 / seconds})
        return metrics

    def _observe(self) -> np.ndarray:
        return encode_intersection(self.state, self.alive, self.last_action, self.k, self.config.radius)

    # ---------------------------------------------------------- no grid here

    def agent_cells(self) -> None:
        return None

    def agent_positions(self) -> np.ndarray:
        """[B, N, 2] (x, y) metres of every car (its last place once it left)."""
        return self.state[..., [X, Y]].copy()

    def render_text(self, env_index: int = 0) -> str:
        """A header line, then one line per slot: its car's route, progress, speed and place
        ("-" for an empty slot); there is no grid to draw."""
        self._check_index(env_index)
        b = env_index
        lines = [f"t={int(self.t[b])}/{self.max_steps} cars={int(self.alive[b].sum())} "
                 f"collisions={int(self.collisions[b])}"]
        for i in range(self.n_agents):
            if not self.alive[b, i]:
                lines.append(f"  car_{i}: -")
                continue
            s = self.state[b, i]
            lines.append(f"  car_{i}: {self.network.routes[self.route[b, i]].name} {100 * s[PROGRESS]:5.1f} % "
                         f"{s[SPEED]:5.2f} m/s at ({s[X]:.1f}, {s[Y]:.1f})")
        return "\n".join(lines)

    def render_rgb(self, env_index: int = 0, size: int = 256) -> np.ndarray:
        """An RGB frame [H, W, 3] uint8 of env ``env_index``: the lanes in grey on green, each
        car a square in its slot's colour (red where two cars overlap); north up.
        For the real thing watch it in sumo-gui (``--set backend=traci --set gui=true``)."""
        self._check_index(env_index)
        xmin, ymin, xmax, ymax = self.network.boundary
        scale = (size - 9) / max(xmax - xmin, ymax - ymin, 1.0)
        w, h = int((xmax - xmin) * scale) + 9, int((ymax - ymin) * scale) + 9
        frame = np.empty((h, w, 3), dtype=np.uint8)
        frame[:] = (30, 110, 40)

        def pixels(x, y):
            return (h - 5 - np.round((np.asarray(y) - ymin) * scale)).astype(int), \
                (4 + np.round((np.asarray(x) - xmin) * scale)).astype(int)

        for shape in self.network.lane_shapes.values():
            for (x0, y0), (x1, y1) in zip(shape[:-1], shape[1:]):
                t = np.linspace(0.0, 1.0, max(2, int(np.hypot(x1 - x0, y1 - y0) * scale) + 1))
                r, c = pixels(x0 + t * (x1 - x0), y0 + t * (y1 - y0))
                frame[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)] = (200, 200, 200)
        slots = np.flatnonzero(self.alive[env_index])
        if slots.size:
            r, c = pixels(self.state[env_index, slots, X], self.state[env_index, slots, Y])
            hits = np.zeros((h, w), dtype=np.int64)
            for i, ri, ci in zip(slots, r, c):
                rs, cs = slice(max(ri - 2, 0), ri + 3), slice(max(ci - 2, 0), ci + 3)
                hits[rs, cs] += 1
                frame[rs, cs] = _slot_color(int(i), self.n_agents)
            frame[hits > 1] = (230, 20, 20)
        return frame


@functools.lru_cache(maxsize=8)
def _eye(n: int) -> np.ndarray:
    return np.eye(n, dtype=np.float32)


def encode_intersection(state: np.ndarray, alive: np.ndarray, last_action: np.ndarray, k: int,
                        radius: float) -> np.ndarray:
    """The observations [B, N, N + 3 + 6k + 2] of the cars' states [B, N, S] (module docstring)."""
    b, n = alive.shape
    obs = np.zeros((b, n, n + 3 + OTHER_FEATURES * k + 2), dtype=np.float32)
    if not alive.any():
        return obs
    eye = _eye(n)
    obs[:, :, :n] = eye
    allowed = state[..., ALLOWED]
    with np.errstate(divide="ignore", invalid="ignore"):
        own_speed = np.where(allowed > 0, state[..., SPEED] / allowed, 0.0)
    obs[:, :, n] = own_speed
    obs[:, :, n + 1] = np.minimum(state[..., TO_JUNCTION] / radius, 1.0)
    obs[:, :, n + 2] = state[..., PROGRESS]
    if k:
        # Pairwise distances pick the k nearest; their features are then computed
        # for those k only (not for all N x N pairs).
        x, y, heading = state[..., X], state[..., Y], np.radians(state[..., ANGLE])
        dx = x[:, None, :] - x[:, :, None]  # [B, i, j]: j relative to i
        dy = y[:, None, :] - y[:, :, None]
        dist = np.hypot(dx, dy)
        valid = alive[:, :, None] & alive[:, None, :] & (eye == 0) & (dist <= radius)
        order = np.argsort(np.where(valid, dist, np.inf), axis=2, kind="stable")[:, :, :k]  # k > N: N columns
        present = np.take_along_axis(valid, order, axis=2)
        ddx, ddy = np.take_along_axis(dx, order, axis=2), np.take_along_axis(dy, order, axis=2)
        other = np.arange(b)[:, None, None] * n + order  # the neighbours' flat car index
        sin_h, cos_h = np.sin(heading)[..., None], np.cos(heading)[..., None]
        feats = np.empty((b, n, order.shape[2], OTHER_FEATURES), dtype=np.float64)
        feats[..., 0] = 1.0
        feats[..., 1] = (ddx * sin_h + ddy * cos_h) / radius  # ahead (SUMO headings: clockwise from north)
        feats[..., 2] = (-ddx * cos_h + ddy * sin_h) / radius  # to the left
        dh = heading.reshape(-1)[other] - heading[..., None]
        feats[..., 3], feats[..., 4] = np.cos(dh), np.sin(dh)
        with np.errstate(divide="ignore", invalid="ignore"):
            feats[..., 5] = np.where(allowed[..., None] > 0, state[..., SPEED].reshape(-1)[other] / allowed[..., None],
                                     0.0)
        feats *= present[..., None]
        obs[:, :, n + 3:n + 3 + OTHER_FEATURES * order.shape[2]] = feats.reshape(b, n, -1)
    act = last_action
    obs[:, :, -2] = act == 0
    obs[:, :, -1] = act == 1
    obs[~alive] = 0.0
    return obs


__all__ = ["IntersectionPhysics", "SumoIntersectionConfig", "SumoIntersectionCore", "encode_intersection"]
