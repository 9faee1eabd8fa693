"""The physics of one SUMO Traffic Junction env: its cars in SUMO, addressed by slot.

Two dynamics (``SumoJunctionConfig.dynamics``), one bookkeeping:

- ``"cell"``: every car ignores SUMO's limits (speed mode 32). A car that goes
  forward is given the speed that takes it from its place in its cell to the
  same place in the next cell of its route in one decision step; a braking car
  is given 0 and stands still at once. SUMO only checks the collisions of grid
  moves.
- ``"kinematic"``: SUMO moves the cars within their vehicle type's limits
  (speed mode 38: acceleration and deceleration limits regarded, nothing else;
  type ``car`` with ``accel`` / ``decel``, by default SUMO's passenger 2.6 and
  4.5 m/s^2). Forward asks for the lane speed, brake for standstill; SUMO gets
  there as fast as the limits allow, so no car stops or starts within one SUMO
  step. The lane speed on the generated networks is the *cruising speed* that
  crosses one cell per decision step (cell length / decision seconds, 10 m/s by
  default), so a car at cruising speed moves exactly as in the cell dynamics.
  A new car enters at ``depart_speed`` (default: the cruising speed).

Common to both:

- A car's place in a cell is its centre at the middle of the cell along the
  route (``CAR_PLACE``); its cell is read back from SUMO's odometer through the
  route's cell boundaries (:mod:`networks.tracks`), centre of the car.
- Collisions are the pairs that ``simulation.getCollisions()`` reports on any
  of the step's SUMO steps, one per pair per decision step.
- A car that drives past its route's end arrives in SUMO and leaves the grid.
- An arriving car is inserted at once at its place in the first cell (even onto
  another car, as in the grid). A refusal is reported, never dropped.
- SUMO keeps each lane's cars in an order it never re-sorts, and these cars can
  pass through each other. After each step a lane whose SUMO order disagrees
  with the cars' positions is re-seated in place (their speeds kept), or SUMO
  would report the pair as colliding until one of them left the lane.
- With the SSM device on (``ssm``), the episode's end reloads SUMO so that its
  conflict file is complete (:mod:`imanet_sumo.ssm`); the conflicts of this
  env's cars become records like the collision events.

Seeds: SUMO draws no random numbers for these cars (sigma 0, no speed spread,
every speed commanded, SSM devices assigned deterministically), so a SUMO run
does not depend on its ``--seed``. A seeded reset therefore reloads SUMO only
when it must (the first start, after a crash, or an SSM file to close); otherwise
it takes the cars off the road, which gives the same episode as a reload (tested).
"""

from __future__ import annotations

import bisect
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np

import networks
from networks.cache import cells_file_length
from gridworld.junction_layout import build_layout
from gridworld.core import check_float, check_int
from imanet_sumo.ssm import SsmSettings, read_conflicts
from imanet_sumo.sumo_sim import BACKENDS, KINEMATIC_SPEED_MODE, SumoSim, parse_options

# Where a car sits in its cell at the end of a decision step: its centre at this
# fraction of the cell's length along the route. The middle, so that two cars in
# one grid cell overlap in SUMO too (and a 5 m car stays inside its cell, front
# before the route's end in the last one).
CAR_PLACE = 0.5
DYNAMICS = ("cell", "kinematic")
BATCHINGS = ("copies", "workers")
KINEMATIC_TYPE = "car_kinematic"  # the routes file's "car" with the config's accel / decel
#: The keys of a conflict record (:meth:`JunctionPhysics.conflict_records`).
CONFLICT_KEYS = ("episode", "step", "end_step", "begin", "end", "car_a", "car_b", "route_a", "route_b",
                 "junction", "kind", "min_ttc", "pet", "max_drac", "x", "y")


def check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name}={value!r}: must be True or False")
    return value


@dataclass(frozen=True)
class SumoSettings:
    """How SUMO runs and moves the cars: the parameters every SUMO env shares.

    Attributes:
        step_length: SUMO's step length in seconds.
        substeps: SUMO steps per decision step.
        backend: ``"libsumo"`` (fast, in-process) or ``"traci"`` (a SUMO
            server; needed for the GUI).
        gui: show the simulation in ``sumo-gui`` (TraCI backend).
        sumo_options: extra SUMO command-line options, as one string.
        batching: how B > 1 envs run (:mod:`imanet_sumo.sumo_batching`):
            ``"copies"`` (one simulation of B network copies) or ``"workers"``
            (one SUMO process each).
        accel, decel: the kinematic cars' acceleration and deceleration limits
            (m/s^2; SUMO's passenger car 2.6 and 4.5).
        depart_speed: a new kinematic car's speed (m/s); None for the env's
            default (the lane speed: it arrives from outside).
        hard_brake: a car-step counts as a hard brake when the car's speed fell
            by more than this (m/s^2) times the decision seconds.
        ssm: put SUMO's SSM device on every car and report its conflicts
            (:mod:`imanet_sumo.ssm`; each episode's end then reloads SUMO).
        ssm_ttc, ssm_pet, ssm_drac: conflict thresholds (s, s, m/s^2).
    """

    step_length: float = 0.25
    substeps: int = 4
    backend: str = "libsumo"
    gui: bool = False
    sumo_options: str = ""
    batching: str = "copies"
    accel: float = 2.6
    decel: float = 4.5
    depart_speed: float | None = None
    hard_brake: float = 4.0
    ssm: bool = False
    ssm_ttc: float = 3.0
    ssm_pet: float = 2.0
    ssm_drac: float = 3.0

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:  # the task's own checks first (a config that is also a task config)
            parent()
        object.__setattr__(self, "step_length", check_float("step_length", self.step_length, 0.001, 10.0))
        object.__setattr__(self, "substeps", check_int("substeps", self.substeps, 1, 1000))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend={self.backend!r}: must be one of {', '.join(BACKENDS)}")
        check_bool("gui", self.gui)
        if self.gui and self.backend != "traci":
            raise ValueError("gui=True: sumo-gui needs backend='traci'")
        if not isinstance(self.sumo_options, str):
            raise ValueError(f"sumo_options={self.sumo_options!r}: must be a string of SUMO options")
        parse_options(self.sumo_options)
        if self.batching not in BATCHINGS:
            raise ValueError(f"batching={self.batching!r}: must be one of {', '.join(BATCHINGS)}")
        object.__setattr__(self, "accel", check_float("accel", self.accel, 0.1, 50.0))
        object.__setattr__(self, "decel", check_float("decel", self.decel, 0.1, 50.0))
        if self.depart_speed is not None:
            object.__setattr__(self, "depart_speed", check_float("depart_speed", self.depart_speed, 0.0, 100.0))
        object.__setattr__(self, "hard_brake", check_float("hard_brake", self.hard_brake, 0.0, 100.0))
        check_bool("ssm", self.ssm)
        self.ssm_settings()  # validates the thresholds

    def worker_processes(self, num_envs: int) -> int:
        """SUMO worker processes that ``num_envs`` envs of this config start beside the run's own
        (:func:`imanet_sumo.sumo_batching.worker_processes`): what a sweep declares besides threads."""
        from imanet_sumo.sumo_batching import worker_processes

        # a junction on networks of the user's folder cannot copy them (sumo_junction.make_batch)
        return worker_processes(num_envs, self.batching, self.backend, copies_allowed=not getattr(self, "net_dir", ""))

    @property
    def decision_seconds(self) -> float:
        """SUMO seconds per decision step."""
        return self.step_length * self.substeps

    def ssm_settings(self) -> SsmSettings:
        return SsmSettings(ttc=self.ssm_ttc, pet=self.ssm_pet, drac=self.ssm_drac)


@dataclass(frozen=True)
class PhysicsSpec:
    """Everything one env's SUMO physics needs (picklable, for worker processes).

    Attributes:
        level: the Traffic Junction level (route table).
        net_file, route_file, cells_file: the network files (paths as str).
        n_slots: N_max.
        step_length, substeps: SUMO step length (s) and steps per decision step.
        backend, gui, sumo_options: how SUMO runs.
        car_length: vehicle length of the routes file's ``car`` type (m).
        dynamics: ``"cell"`` or ``"kinematic"`` (module docstring).
        accel, decel: the kinematic cars' limits (m/s^2).
        cruise_speed: the lane speed of the kinematic dynamics (m/s).
        depart_speed: a new kinematic car's speed (m/s).
        ssm: the SSM device's settings, or None for no device.
    """

    level: str
    net_file: str
    route_file: str
    cells_file: str
    n_slots: int
    step_length: float
    substeps: int
    backend: str
    gui: bool
    sumo_options: str
    car_length: float
    dynamics: str = "cell"
    accel: float = 2.6
    decel: float = 4.5
    cruise_speed: float = 10.0
    depart_speed: float = 10.0
    ssm: SsmSettings | None = None

    @property
    def decision_seconds(self) -> float:
        return self.step_length * self.substeps

    def make_sim(self, net_file: str | None = None, route_file: str | None = None) -> SumoSim:
        """A simulation of this spec's network (or of other files: network copies)."""
        sim = SumoSim(net_file or self.net_file, route_file or self.route_file, step_length=self.step_length,
                      backend=self.backend, gui=self.gui, extra_options=parse_options(self.sumo_options),
                      ssm=self.ssm)
        if self.dynamics == "kinematic":
            sim.define_type(KINEMATIC_TYPE, "car", self.accel, self.decel)
        return sim

    def make_physics(self, sim: SumoSim | None = None, prefix: str = "", x_offset: float = 0.0) -> JunctionPhysics:
        """One env's physics (on its own simulation, or on copy ``prefix`` of a shared one)."""
        return JunctionPhysics(self, sim, prefix, x_offset)

    def copies(self, num_envs: int):
        """``(net_file, route_file, span)`` of ``num_envs`` copies of the network side by side."""
        from networks.cache import copies_network

        return copies_network(self.level, self.net_file, self.route_file, self.cells_file, num_envs)

    def empty_state(self, num_envs: int) -> np.ndarray:
        """What ``move`` returns per car for envs that did not move: [B, N] cell indices."""
        return np.zeros((num_envs, self.n_slots), dtype=np.int64)


def car_length(route_file) -> float:
    """Length of the ``car`` vType, or SUMO's default 5 m (an unreadable file fails later, in SUMO)."""
    try:
        for el in ET.parse(route_file).getroot().iter("vType"):
            if el.get("id") == "car":
                return float(el.get("length", 5.0))
    except (ET.ParseError, OSError, ValueError):
        pass
    return 5.0


def sumo_seed(seed: int) -> int:
    """SUMO's ``--seed`` for an env seed (SUMO takes a 31-bit integer)."""
    return int(seed) % 2**31


def start_sim(sim: SumoSim, seed: int | None) -> None:
    """(Re)start ``sim`` with the SUMO seed of ``seed``; None keeps its last seed (or draws one)."""
    if seed is None:
        seed = sim.seed if sim.seed is not None else int(np.random.SeedSequence().entropy % 2**31)
    sim.start(sumo_seed(seed))


def prepare_sim(sim: SumoSim, seed: int | None, fresh: bool, vehicles: list[str]) -> None:
    """Make ``sim`` ready for a new episode at the least cost that gives the same episode.

    Args:
        fresh: ``sim`` was reloaded at the end of the last episode (SSM) and
            nothing happened in it since: it is ready as it is.
        vehicles: the cars of the last episode still on the road.

    A simulation that is not running is started. One with SSM devices whose last
    episode was cut short is reloaded (its conflicts belong to no finished
    episode). Otherwise the cars are taken off the road: SUMO draws no random
    numbers here, so a reload with the new seed would give the same episode.
    """
    if not sim.live:
        start_sim(sim, seed)
    elif fresh:
        return
    elif sim.ssm is not None:
        start_sim(sim, seed)
    else:
        sim.remove(vehicles)


def end_ssm_run(sim: SumoSim) -> list:
    """Reload ``sim`` so that its SSM file is complete, and return that file's conflicts
    (:class:`imanet_sumo.ssm.Conflict`, SUMO ids): the end of an episode with SSM devices."""
    start_sim(sim, sim.seed)
    return read_conflicts(sim.finished_ssm_file)


def repair_lane_order(sim: SumoSim, cars, after=None) -> int:
    """Re-seat the cars of any lane where SUMO's order disagrees with their positions.

    SUMO keeps each lane's cars in an order it never re-sorts, and cars that
    ignore safety can pass through each other; SUMO would then report the pair
    as colliding until one of them left the lane. Each such lane's cars are taken
    off it and put back upstream-first (:meth:`SumoSim.reseat_out` / ``reseat_in``).

    Args:
        cars: ``(lane, pos, key, vid, via_lanes)`` per car on the road: its lane,
            position on it (m), a sort key for equal positions (the slot), SUMO
            id, and two lanes of its route to step out onto (the first that is
            not ``lane`` is used).
        after: called with each re-seated lane's ``[(pos, key, vid), ...]``
            (sorted), to put back what the re-seat changed (speeds, odometers).

    Returns:
        The number of cars re-seated.
    """
    by_lane: dict[str, list[tuple]] = {}
    for lane, pos, key, vid, via in cars:
        by_lane.setdefault(lane, []).append((pos, key, vid, via))
    moved = 0
    for lane, group in by_lane.items():
        if len(group) < 2:
            continue
        group.sort(key=lambda g: (g[0], g[1]))
        pos_of = {vid: p for p, _, vid, _ in group}
        order = [v for v in sim.lane_order(lane) if v in pos_of]
        if all(pos_of[u] <= pos_of[v] + 1e-6 for u, v in zip(order[:-1], order[1:])):
            continue
        for _, _, vid, via in group:  # off the lane first, then back upstream-first into sorted places
            sim.reseat_out(vid, via[0] if via[0] != lane else via[1])
        for pos, _, vid, _ in group:
            sim.reseat_in(vid, lane, pos)
        moved += len(group)
        if after is not None:
            after([(p, k, v) for p, k, v, _ in group])
    return moved


def _slot_color(slot: int, n_slots: int) -> tuple[int, int, int]:
    """A colour per slot on a hue wheel (for sumo-gui), away from red, SUMO's warning colour."""
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(0.12 + 0.76 * slot / max(n_slots, 1), 0.9, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def _prefixed(name: str, prefix: str) -> str:
    """SUMO id of ``name`` in the network copy ``prefix`` (internal ids keep their ``:``)."""
    if not prefix:
        return name
    return ":" + prefix + name[1:] if name.startswith(":") else prefix + name


def _junction_of(lane: str) -> str:
    """The junction of an internal lane (``:J3_3_1_0`` -> ``J3_3``), "" for a normal lane."""
    return lane[1:].rsplit("_", 2)[0] if lane.startswith(":") else ""


class SlotCars:
    """What every env's cars in SUMO share, addressed by slot: episodes, events, conflicts.

    A subclass sets ``spec`` (with ``substeps``, ``step_length``), ``sim``,
    ``prefix``, ``x_offset``, ``seconds``, ``_route_names`` and, per episode,
    ``veh`` (SUMO id per slot), ``route``, ``slot_of``, ``history`` and ``t0``;
    it implements ``begin``, ``enter``, ``command``, ``settle`` and
    ``_junction_at`` (the junction at a point, for conflicts).
    """

    def reset(self, seed: int | None, episode: int) -> None:
        """Start an episode: (re)load SUMO where needed (module docstring), else clear the cars."""
        prepare_sim(self.sim, seed, self._fresh, self.vehicles())
        self.begin(episode)

    _fresh = False  # the simulation was (re)loaded at the end of the last episode and is untouched since

    def vehicles(self) -> list[str]:
        """SUMO ids of this env's cars on the road."""
        return [v for v in self.veh if v is not None]

    def move(self, forward, step: int):
        """Drive one decision step.

        Args:
            forward: [N] bool, cars that go forward (the others brake).
            step: the decision step number (for the event records).

        Returns:
            ``(progress, d, events, speed)``: [N] cell index of each car along its
            route (its route length once it left), [N] SUMO collisions per car,
            one event record per colliding pair, and [N] speed (m/s) of each car
            at the end of the step (0 for empty slots and cars that left).
        """
        self.command(forward)
        collisions, arrived = self.sim.advance(self.spec.substeps)
        return self.settle(collisions, arrived, step)

    def _unprefix(self, lane: str) -> str:
        """A lane id as in a single env (network copies carry a prefix)."""
        if not self.prefix or not lane:
            return lane
        return ":" + lane[1 + len(self.prefix):] if lane.startswith(":") else lane[len(self.prefix):]

    def _event(self, c, a: int, b: int, step: int) -> dict[str, Any]:
        lane = self._unprefix(c.lane)
        return {
            "episode": self.episode, "step": step, "sumo_time": c.time - self.t0,  # seconds into the episode
            "junction": _junction_of(lane), "lane": lane,
            "x": c.x - self.x_offset, "y": c.y, "car_a": a, "car_b": b,
            "route_a": self._route_names[self.route[a]], "route_b": self._route_names[self.route[b]],
            "speed_a": c.collider_speed, "speed_b": c.victim_speed, "type": c.kind,
        }

    def conflict_records(self, conflicts) -> list[dict[str, Any]]:
        """The SSM conflicts (:class:`imanet_sumo.ssm.Conflict`) between this episode's cars, as records.

        ``step`` / ``end_step`` are the decision steps in which the conflict
        began / ended, numbered as the collision events; ``begin`` / ``end`` are
        on the collision events' clock too (SUMO seconds since the episode
        started, at the end of the SUMO step: SSM stamps a step with the time at
        its start, one step length earlier); ``junction`` is the SUMO junction
        whose crossing cell holds the conflict's position ("" on a road);
        ``kind`` is the encounter (following, merging, crossing, collision); a
        measure SUMO could not compute is NaN.
        """
        out = []
        dt, shift = self.seconds, self.spec.step_length - self.t0

        def step_of(t: float) -> int:
            return max(1, math.ceil(t / dt - 1e-9))

        for c in conflicts:
            a, b = self.history.get(c.ego), self.history.get(c.foe)
            if a is None or b is None:
                continue  # another env's cars (network copies)
            (sa, ra), (sb, rb) = sorted((a, b))
            x = c.x - self.x_offset
            begin, end = c.begin + shift, c.end + shift
            out.append({
                "episode": self.episode, "step": step_of(begin), "end_step": step_of(end),
                "begin": begin, "end": end, "car_a": sa, "car_b": sb,
                "route_a": self._route_names[ra], "route_b": self._route_names[rb],
                "junction": self._junction_at(x, c.y), "kind": c.kind,
                "min_ttc": c.min_ttc, "pet": c.pet, "max_drac": c.max_drac, "x": x, "y": c.y,
            })
        return out

    def finish(self) -> list[dict[str, Any]]:
        """End the episode's SUMO run: reload to complete the SSM file and return its conflicts."""
        if self.sim.ssm is None:
            return []
        conflicts = end_ssm_run(self.sim)
        self._fresh = True
        return self.conflict_records(conflicts)

    def close(self) -> None:
        """End the simulation (a shared one is closed by its owner)."""
        if not self.prefix:
            self.sim.close()


class JunctionPhysics(SlotCars):
    """One env's cars in one SUMO simulation, addressed by slot.

    Args:
        spec: the env's files and SUMO settings.
        sim: a simulation shared with other envs (each on its own copy of the
            network, see :mod:`imanet_sumo.sumo_batching`); None to run its own.
        prefix: the id prefix of this env's network copy in ``sim``.
        x_offset: how far east of the original this copy lies (m), taken off
            event positions so they read as in a single env.
    """

    def __init__(self, spec: PhysicsSpec, sim: SumoSim | None = None, prefix: str = "", x_offset: float = 0.0):
        self.spec = spec
        self.layout = build_layout(spec.level)
        self.tracks = networks.load_tracks(spec.cells_file) if os.path.isfile(spec.cells_file) else ()
        self.sim = sim if sim is not None else spec.make_sim()
        self.prefix = prefix
        self.x_offset = x_offset
        self.half = spec.car_length / 2
        self.seconds = spec.decision_seconds
        self.kinematic = spec.dynamics == "kinematic"
        # Per route: lists (fast scalar bisect) of cell starts, and the front
        # position of a car placed in each cell (plus one past the end: leaving).
        self._starts = [list(map(float, t.cell_start)) for t in self.tracks]
        self._place = []
        for t in self.tracks:
            ends = np.append(t.cell_start[1:], t.length)
            front = t.cell_start + CAR_PLACE * (ends - t.cell_start) + self.half
            self._place.append(list(map(float, np.append(front, front[-1] + (ends[-1] - t.cell_start[-1])))))
        self._entry = []
        for t, place in zip(self.tracks, self._place):
            lane, pos = t.lane_at(place[0])
            self._entry.append((_prefixed(lane, prefix), pos))
        self._n_cells = [t.n_cells for t in self.tracks]
        self._lanes = [tuple(_prefixed(lane, prefix) for lane in t.lanes) for t in self.tracks]
        self._lane_starts = [list(map(float, t.lane_start)) for t in self.tracks]
        self._route_names = [r.name for r in self.layout.routes]
        # Crossing cells (one SUMO junction node at each centre): (node id, x, y, half a cell).
        length = cells_file_length(spec.cells_file) if self.tracks else 10.0
        g = self.layout.grid_size
        self._crossings = [(f"J{r}_{c}", (c + 0.5) * length, (g - r - 0.5) * length, length / 2)
                           for cells in self.layout.junctions for r, c in cells]
        self._sumo_routes = [_prefixed(r, prefix) for r in self._route_names]
        self.episode = 0
        # Diagnostics: cars re-seated to mend SUMO's lane order, and cars taken off
        # the road because SUMO had not arrived them past the grid's end.
        self.reseats = 0
        self.removed_stale = 0
        self._clear_state()

    def _clear_state(self) -> None:
        n = self.spec.n_slots
        self.veh: list[str | None] = [None] * n
        self.route = [0] * n
        self.cell = [0] * n
        self.front = [0.0] * n  # route distance of the front bumper
        self.odo0 = [0.0] * n  # front distance at odometer zero
        self.speed = [0.0] * n  # m/s at the end of the last step (0 once gone)
        self.target = [None] * n  # the speed last commanded (kinematic: sent only when it changes)
        self.slot_of: dict[str, int] = {}
        self.history: dict[str, tuple[int, int]] = {}  # every car of the episode: vid -> (slot, route)

    def car_places(self, slots: list[int]) -> list[dict[str, Any]]:
        """Where SUMO has each slot's car now: ``lane`` (SUMO id, with this copy's
        prefix), ``lane_pos`` (m), ``x``, ``y`` (m, as in a single env), ``route``
        and ``cell`` (index along the route); a slot without a car on the road
        gets ``lane`` "" and NaN positions."""
        out = []
        for slot in slots:
            vid = self.veh[slot]
            if vid is None:
                out.append({"lane": "", "lane_pos": float("nan"), "x": float("nan"), "y": float("nan"),
                            "route": "", "cell": -1})
                continue
            (lane, pos), = self.sim.lane_positions([vid])
            x, y = self.sim.position(vid)
            out.append({"lane": lane, "lane_pos": float(pos), "x": float(x) - self.x_offset, "y": float(y),
                        "route": self._route_names[self.route[slot]], "cell": int(self.cell[slot])})
        return out

    def begin(self, episode: int) -> None:
        """Forget the cars (the simulation was reloaded or they were removed)."""
        if len(self.tracks) != self.layout.n_routes:
            raise ValueError(f"cells file {self.spec.cells_file}: has {len(self.tracks)} routes, "
                             f"level {self.spec.level} has {self.layout.n_routes}")
        self.episode = episode
        self._fresh = False
        self.t0 = self.sim.time()  # SUMO time at the episode's start (conflict steps count from it)
        self._clear_state()

    def enter(self, slots, routes, step: int) -> list[dict[str, Any]]:
        """Insert new cars in ``slots`` at the start of ``routes``; return the refusals."""
        failures = []
        kinematic = self.kinematic
        for slot, route in zip(map(int, slots), map(int, routes)):
            vid = self.sim.new_vehicle_id(f"{self.prefix}s{slot}")
            lane, pos = self._entry[route]
            color = _slot_color(slot, self.spec.n_slots) if self.spec.gui else None
            if kinematic:
                reason = self.sim.insert(vid, self._sumo_routes[route], lane, pos, type_id=KINEMATIC_TYPE,
                                         color=color, speed=self.spec.depart_speed, speed_mode=KINEMATIC_SPEED_MODE)
            else:
                reason = self.sim.insert(vid, self._sumo_routes[route], lane, pos, color=color)
            if reason is not None:
                failures.append({"episode": self.episode, "step": step, "slot": slot,
                                 "route": self._route_names[route], "reason": reason})
                continue
            self.veh[slot], self.route[slot], self.cell[slot] = vid, route, 0
            self.front[slot] = self.odo0[slot] = self._place[route][0]
            self.speed[slot] = self.spec.depart_speed if kinematic else 0.0
            self.target[slot] = self.speed[slot]
            self.slot_of[vid] = slot
            self.history[vid] = (slot, route)
        return failures

    def command(self, forward) -> None:
        """Give every car its speed for the coming decision step (forward or brake)."""
        forward = forward.tolist() if isinstance(forward, np.ndarray) else list(forward)
        veh, target = self.veh, self.target
        live = [i for i, v in enumerate(veh) if v is not None]
        if self.kinematic:
            # A commanded speed stays in force, so only changes are sent.
            cruise = self.spec.cruise_speed
            changed = [(i, cruise if forward[i] else 0.0) for i in live
                       if target[i] != (cruise if forward[i] else 0.0)]
            if changed:
                for i, s in changed:
                    target[i] = s
                self.sim.set_speeds([veh[i] for i, _ in changed], [s for _, s in changed])
            return
        route, cell, front = self.route, self.cell, self.front
        speeds = [(self._place[route[i]][cell[i] + 1] - front[i]) / self.seconds if forward[i] else 0.0
                  for i in live]
        for i, s in zip(live, speeds):
            target[i] = s
        self.sim.set_speeds([veh[i] for i in live], speeds)

    def settle(self, collisions, arrived: set[str], step: int):
        """Read back where the cars got to after the SUMO steps; see :meth:`move`."""
        veh, route, cell, front, speed = self.veh, self.route, self.cell, self.front, self.speed
        live = [i for i, v in enumerate(veh) if v is not None]
        d = np.zeros(self.spec.n_slots, dtype=np.int64)
        events = []
        for c in collisions:
            a, b = self.slot_of.get(c.collider), self.slot_of.get(c.victim)
            if a is None or b is None:
                continue  # another env's pair (network copies), or a leftover of an earlier run
            d[a] += 1
            d[b] += 1
            events.append(self._event(c, a, b, step))

        on_road = [i for i in live if veh[i] not in arrived]
        gone = [i for i in live if veh[i] in arrived]
        if on_road:
            ids = [veh[i] for i in on_road]
            for i, dist in zip(on_road, self.sim.distances(ids)):
                front[i] = self.odo0[i] + dist
                cell[i] = bisect.bisect_right(self._starts[route[i]], front[i] - self.half) - 1
            if self.kinematic:
                for i, s in zip(on_road, self.sim.speeds(ids)):
                    speed[i] = s
            else:  # the commanded speed is the speed: no SUMO call needed
                for i in on_road:
                    speed[i] = self.target[i]
            stale = [i for i in on_road if cell[i] >= self._n_cells[route[i]]]
            if stale:  # past the grid's end but not arrived in SUMO: take it off the road
                self.sim.remove([veh[i] for i in stale])
                self.removed_stale += len(stale)
                gone += stale
        for i in gone:
            cell[i] = self._n_cells[route[i]]
            speed[i] = 0.0
            del self.slot_of[veh[i]]
            veh[i] = None
        if len(on_road) > 1:
            self._repair_lane_order([i for i in on_road if veh[i] is not None])
        return np.array(cell, dtype=np.int64), d, events, np.array(speed, dtype=np.float64)

    def _junction_at(self, x: float, y: float) -> str:
        """The junction node whose crossing cell holds ``(x, y)``, "" if none."""
        for node, cx, cy, half in self._crossings:
            if abs(x - cx) <= half and abs(y - cy) <= half:
                return node
        return ""

    def _lane_of(self, i: int) -> tuple[str, float]:
        """``(lane id, lane position)`` of car ``i``'s front."""
        r = self.route[i]
        starts = self._lane_starts[r]
        k = max(0, min(bisect.bisect_right(starts, self.front[i]) - 1, len(starts) - 1))
        return self._lanes[r][k], self.front[i] - starts[k]

    def _repair_lane_order(self, cars: list[int]) -> None:
        """Mend SUMO's lane order (:func:`repair_lane_order`), keeping speeds and odometers."""
        entries = []
        for i in cars:
            lane, pos = self._lane_of(i)
            lanes = self._lanes[self.route[i]]
            entries.append((lane, pos, i, self.veh[i], (lanes[0], lanes[-1])))

        def restore(group) -> None:
            ids = [vid for _, _, vid in group]
            if self.kinematic:  # a re-seat must not change how fast the cars go
                self.sim.set_previous_speeds(ids, [self.speed[i] for _, i, _ in group])
            for (_, i, _), dist in zip(group, self.sim.distances(ids)):
                self.odo0[i] = self.front[i] - dist

        self.reseats += repair_lane_order(self.sim, entries, restore)
