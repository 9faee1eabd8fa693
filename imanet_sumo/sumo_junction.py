"""Traffic Junction on real SUMO networks: the grid task's rules, SUMO's physics.

=====================  ======================================================
Agents                 ``car_0`` ... ``car_{N_max-1}``, as in the grid version.
Actions                Discrete(2): 0 = forward (drive one cell along the route
                       within the decision step), 1 = brake (stop at once).
Observation            exactly the grid layout
                       (:class:`gridworld.junction_layout.ObsLayout`), the
                       current cell being where SUMO has the car.
Reward (eq. 27)        ``r_i(t) = -10 d_i(t) - 0.01 tau_i(t)``; d_i = the
                       collisions SUMO reported for car i during the step.
Episode end            always after ``max_steps`` decision steps.
Metrics                the grid ones (``collisions`` = SUMO's pairs) plus
                       ``grid_collisions`` (same-cell pairs from SUMO positions)
                       and ``insert_failures``.
Infos per step         ``collision_events`` (one dict per colliding pair),
                       ``grid_collision_pairs`` (same-cell pairs: step,
                       car_a, car_b), ``sumo_collisions``, ``grid_collisions``,
                       ``insert_failures`` (records of cars SUMO refused;
                       those of the reset's arrivals come with step 1).
Levels                 ``sumo-junction-{easy,medium,hard}`` on the networks of
                       :mod:`networks` (generated from the same layout).
Version                v1.
=====================  ======================================================

One implementation of the rules: :class:`SumoJunctionCore` subclasses the grid
:class:`gridworld.traffic_junction.TrafficJunctionCore` and replaces only the
physics hook ``_move_and_collide`` (and uses the enter/reset hooks to create and
clear SUMO vehicles). Slots, arrivals from the counter RNG, rewards, metrics and
observations are the grid code, so a policy trained on one version runs on the
other.

How a decision step runs in SUMO (one env; :class:`JunctionPhysics`):

- Every car ignores SUMO's safety (speed mode 32, lane-change mode 0). A car
  that goes forward is given the speed that takes it from its place in its cell
  to the same place in the next cell of its route in one decision step
  (``substeps`` SUMO steps of ``step_length`` s: 4 x 0.25 s by default, because
  at 1 s steps SUMO misses most junction crossings); a braking car is given 0.
- A car's place in a cell is its centre at the middle of the cell along the
  route (``CAR_PLACE``); its cell is read back from SUMO's odometer through
  the route's cell boundaries (:mod:`networks.tracks`), centre of the car. With
  the middle, two cars that share a grid cell overlap in SUMO too, so SUMO sees
  every grid-rule collision.
- Collisions are the pairs that ``simulation.getCollisions()`` reports on any of
  the step's SUMO steps, one per pair per decision step (junction checks on,
  ``--collision.action warn``: nothing happens to the cars). Bodies overlap for
  a while around the moment they meet, so a contact that spans the end of a
  decision step counts in both steps: two cars crossing the junction side by
  side and driving on are 2 SUMO collisions (1 on the grid). ``grid_collisions``
  is reported next to it for comparison.
- A car that drives past its route's end arrives in SUMO and leaves the grid.
- An arriving car is inserted at once at its place in the first cell
  (``vehicle.add`` + ``moveTo``, even onto another car, as in the grid). If SUMO
  refuses it, the car is not created: the slot stays empty, the refusal is in
  ``infos[b]["insert_failures"]`` and counted in the metric ``insert_failures``.
- SUMO keeps each lane's cars in an order it never re-sorts, and these cars can
  pass through each other. After each step a lane whose SUMO order disagrees
  with the cars' positions is re-seated in place (:meth:`SumoSim.reseat_out` / ``reseat_in``), or
  SUMO would report the pair as colliding until one of them left the lane.

Seeds: ``reset(seed)`` (re)loads SUMO with ``--seed (seed + b) % 2**31`` for env
b (a batch of network copies shares one simulation: ``--seed`` of env 0), so a
seeded reset replays the same trajectories (a reload costs about 6-10 ms);
``reset()`` keeps the running simulation and only removes the cars. SUMO draws
no random numbers for these cars (sigma 0, no speed spread, every speed set by
the env), so batched envs equal single ones.

Batches: B = 1 runs SUMO in this process; B > 1 runs one simulation of B network
copies in this process (``batching="copies"``, the default) or one SUMO per
worker process (``"workers"``), see :mod:`imanet_sumo.sumo_workers`. libsumo
allows one simulation per process: a second live libsumo env here raises
:class:`~imanet_sumo.sumo_sim.SumoInstanceError` (close the first; worker
batches and the TraCI backend do not count).
"""

from __future__ import annotations

import bisect
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import networks
from gridworld.core import check_float, check_int
from gridworld.junction_layout import build_layout, same_cell_collisions
from gridworld.traffic_junction import TrafficJunctionConfig, TrafficJunctionCore
from imanet_sumo.sumo_sim import BACKENDS, SumoCrashError, SumoSim, parse_options

# Where a car sits in its cell at the end of a decision step: its centre at this
# fraction of the cell's length along the route. The middle, so that two cars in
# one grid cell overlap in SUMO too (and a 5 m car stays inside its cell, front
# before the route's end in the last one).
CAR_PLACE = 0.5
_DEFAULT_GRID = {"easy": 7, "medium": 14, "hard": 15}
BATCHINGS = ("copies", "workers")


@dataclass(frozen=True)
class SumoJunctionConfig(TrafficJunctionConfig):
    """The grid Traffic Junction parameters plus the SUMO ones.

    Attributes:
        cell_length: L, metres of lane per grid cell (networks are generated for
            it; the shipped ones are for 10 m).
        step_length: SUMO's step length in seconds.
        substeps: SUMO steps per decision step.
        backend: ``"libsumo"`` (fast, in-process) or ``"traci"`` (a SUMO
            server; needed for the GUI).
        gui: show the simulation in ``sumo-gui`` (TraCI backend).
        sumo_options: extra SUMO command-line options, as one string.
        net_dir: folder holding ``<level>/<level>.{net,rou,cells}.xml``; empty
            for the shipped networks (or ones generated for ``cell_length``).
        batching: how B > 1 envs run (:mod:`imanet_sumo.sumo_workers`):
            ``"copies"`` (one simulation of B network copies; not with
            ``net_dir``, which uses workers) or ``"workers"`` (one SUMO process each).
    """

    cell_length: float = 10.0
    step_length: float = 0.25
    substeps: int = 4
    backend: str = "libsumo"
    gui: bool = False
    sumo_options: str = ""
    net_dir: str = ""
    batching: str = "copies"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.grid_size != _DEFAULT_GRID[self.level]:
            raise ValueError(
                f"grid_size={self.grid_size!r}: the SUMO networks of level {self.level} are built for "
                f"grid_size={_DEFAULT_GRID[self.level]} only"
            )
        object.__setattr__(self, "cell_length", networks.check_cell_length(self.cell_length))
        object.__setattr__(self, "step_length", check_float("step_length", self.step_length, 0.001, 10.0))
        object.__setattr__(self, "substeps", check_int("substeps", self.substeps, 1, 1000))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend={self.backend!r}: must be one of {', '.join(BACKENDS)}")
        if not isinstance(self.gui, bool):
            raise ValueError(f"gui={self.gui!r}: must be True or False")
        if self.gui and self.backend != "traci":
            raise ValueError("gui=True: sumo-gui needs backend='traci'")
        if not isinstance(self.sumo_options, str):
            raise ValueError(f"sumo_options={self.sumo_options!r}: must be a string of SUMO options")
        parse_options(self.sumo_options)
        if self.batching not in BATCHINGS:
            raise ValueError(f"batching={self.batching!r}: must be one of {', '.join(BATCHINGS)}")
        if not isinstance(self.net_dir, str):
            raise ValueError(f"net_dir={self.net_dir!r}: must be a folder path (or '' for the shipped networks)")

    @property
    def decision_seconds(self) -> float:
        """SUMO seconds per decision step."""
        return self.step_length * self.substeps


def _cells_file_length(cells_file: Path) -> float:
    return float(ET.parse(cells_file).getroot().get("cellLength"))


def generator_version() -> str:
    """A short hash of the network generator's code: cached networks of another version are not reused."""
    import hashlib

    digest = hashlib.sha1()
    for name in ("generate.py", "tracks.py"):
        digest.update((Path(networks.__file__).parent / name).read_bytes())
    return digest.hexdigest()[:12]


def _generated_dir(level: str, cell_length: float) -> Path:
    """A folder holding the networks of ``level`` generated for ``cell_length`` (cached)."""
    root = Path(tempfile.gettempdir()) / f"imanet-sumo-networks-{os.getuid()}"
    target = root / f"L{cell_length:g}-{generator_version()}"
    if not (target / level / f"{level}.cells.xml").is_file():
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{level}-", dir=root))
        networks.build(level, tmp / level, cell_length)
        target.mkdir(exist_ok=True)
        try:
            os.replace(tmp / level, target / level)  # atomic: a reader sees all files or none
        except OSError:
            if not (target / level).is_dir():  # not a concurrent build of the same files
                raise
        finally:
            if tmp.exists():
                import shutil

                shutil.rmtree(tmp, ignore_errors=True)
    return target


def network_files(config: SumoJunctionConfig) -> dict[str, Path]:
    """The network, routes and cells files that ``config`` runs on.

    Raises:
        FileNotFoundError: a file of ``config.net_dir`` is missing.
        ValueError: ``net_dir`` holds networks of another cell length.
    """
    if config.net_dir:
        files = networks.network_files(config.level, config.net_dir)
        length = _cells_file_length(files["cells"]) if files["cells"].is_file() else None
        if length is not None and length != config.cell_length:
            raise ValueError(
                f"cell_length={config.cell_length!r}: the networks in net_dir={config.net_dir!r} "
                f"are built for {length:g} m"
            )
        return files
    files = networks.network_files(config.level)
    if _cells_file_length(files["cells"]) != config.cell_length:
        files = networks.network_files(config.level, _generated_dir(config.level, config.cell_length))
    return files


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

    @classmethod
    def from_config(cls, config: SumoJunctionConfig) -> PhysicsSpec:
        files = network_files(config)
        return cls(
            level=config.level, net_file=str(files["net"]), route_file=str(files["routes"]),
            cells_file=str(files["cells"]), n_slots=config.n_max, step_length=config.step_length,
            substeps=config.substeps, backend=config.backend, gui=config.gui,
            sumo_options=config.sumo_options, car_length=_car_length(files["routes"]),
        )


def _car_length(route_file: Path) -> float:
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


class JunctionPhysics:
    """One env's cars in one SUMO simulation, addressed by slot.

    Args:
        spec: the env's files and SUMO settings.
        sim: a simulation shared with other envs (each on its own copy of the
            network, see :mod:`imanet_sumo.sumo_workers`); None to run its own.
        prefix: the id prefix of this env's network copy in ``sim``.
        x_offset: how far east of the original this copy lies (m), taken off
            collision positions so they read as in a single env.
    """

    def __init__(self, spec: PhysicsSpec, sim: SumoSim | None = None, prefix: str = "", x_offset: float = 0.0):
        self.spec = spec
        self.layout = build_layout(spec.level)
        self.tracks = networks.load_tracks(spec.cells_file) if os.path.isfile(spec.cells_file) else ()
        if sim is None:
            sim = SumoSim(spec.net_file, spec.route_file, step_length=spec.step_length, backend=spec.backend,
                          gui=spec.gui, extra_options=parse_options(spec.sumo_options))
        self.sim = sim
        self.prefix = prefix
        self.x_offset = x_offset
        self.half = spec.car_length / 2
        self.seconds = spec.step_length * spec.substeps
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
        self.slot_of: dict[str, int] = {}

    def reset(self, seed: int | None, episode: int) -> None:
        """Start an episode: (re)load SUMO with ``seed``, or clear the cars if None."""
        if seed is not None or not self.sim.live:
            start_sim(self.sim, seed)
        else:
            self.sim.remove(self.vehicles())
        self.begin(episode)

    def vehicles(self) -> list[str]:
        """SUMO ids of this env's cars on the road."""
        return [v for v in self.veh if v is not None]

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
        self._clear_state()

    def enter(self, slots, routes, step: int) -> list[dict[str, Any]]:
        """Insert new cars in ``slots`` at the start of ``routes``; return the refusals."""
        failures = []
        for slot, route in zip(map(int, slots), map(int, routes)):
            vid = self.sim.new_vehicle_id(f"{self.prefix}s{slot}")
            lane, pos = self._entry[route]
            color = _slot_color(slot, self.spec.n_slots) if self.spec.gui else None
            reason = self.sim.insert(vid, self._sumo_routes[route], lane, pos, color=color)
            if reason is not None:
                failures.append({"episode": self.episode, "step": step, "slot": slot,
                                 "route": self._route_names[route], "reason": reason})
                continue
            self.veh[slot], self.route[slot], self.cell[slot] = vid, route, 0
            self.front[slot] = self.odo0[slot] = self._place[route][0]
            self.slot_of[vid] = slot
        return failures

    def move(self, forward, step: int) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Drive one decision step.

        Args:
            forward: [N] bool, cars that go forward (the others brake).
            step: the decision step number (for the event records).

        Returns:
            ``(progress, d, events)``: [N] cell index of each car along its route
            (its route length once it left), [N] SUMO collisions per car, and
            one event record per colliding pair.
        """
        self.command(forward)
        collisions, arrived = self.sim.advance(self.spec.substeps)
        return self.settle(collisions, arrived, step)

    def command(self, forward) -> None:
        """Give every car its speed for the coming decision step (forward or stop)."""
        forward = forward.tolist() if isinstance(forward, np.ndarray) else list(forward)
        veh, route, cell, front = self.veh, self.route, self.cell, self.front
        live = [i for i, v in enumerate(veh) if v is not None]
        speeds = [(self._place[route[i]][cell[i] + 1] - front[i]) / self.seconds if forward[i] else 0.0
                  for i in live]
        self.sim.set_speeds([veh[i] for i in live], speeds)

    def settle(self, collisions, arrived: set[str], step: int) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Read back where the cars got to after the SUMO steps; see :meth:`move`."""
        veh, route, cell, front = self.veh, self.route, self.cell, self.front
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
            for i, dist in zip(on_road, self.sim.distances([veh[i] for i in on_road])):
                front[i] = self.odo0[i] + dist
                cell[i] = bisect.bisect_right(self._starts[route[i]], front[i] - self.half) - 1
            stale = [i for i in on_road if cell[i] >= self._n_cells[route[i]]]
            if stale:  # past the grid's end but not arrived in SUMO: take it off the road
                self.sim.remove([veh[i] for i in stale])
                self.removed_stale += len(stale)
                gone += stale
        for i in gone:
            cell[i] = self._n_cells[route[i]]
            del self.slot_of[veh[i]]
            veh[i] = None
        if len(on_road) > 1:
            self._repair_lane_order([i for i in on_road if veh[i] is not None])
        return np.array(cell, dtype=np.int64), d, events

    def _event(self, c, a: int, b: int, step: int) -> dict[str, Any]:
        lane = c.lane
        if self.prefix:  # report ids as in a single env
            lane = ":" + lane[1 + len(self.prefix):] if lane.startswith(":") else lane[len(self.prefix):]
        junction = lane[1:].rsplit("_", 2)[0] if lane.startswith(":") else ""
        return {
            "episode": self.episode, "step": step, "sumo_time": c.time, "junction": junction, "lane": lane,
            "x": c.x - self.x_offset, "y": c.y, "car_a": a, "car_b": b,
            "route_a": self._route_names[self.route[a]], "route_b": self._route_names[self.route[b]],
            "speed_a": c.collider_speed, "speed_b": c.victim_speed, "type": c.kind,
        }

    def _lane_of(self, i: int) -> tuple[str, float]:
        """``(lane id, lane position)`` of car ``i``'s front."""
        r = self.route[i]
        starts = self._lane_starts[r]
        k = max(0, min(bisect.bisect_right(starts, self.front[i]) - 1, len(starts) - 1))
        return self._lanes[r][k], self.front[i] - starts[k]

    def _repair_lane_order(self, cars: list[int]) -> None:
        """Re-seat the cars of any lane where SUMO's order disagrees with their positions."""
        by_lane: dict[str, list[tuple[float, int]]] = {}
        for i in cars:
            lane, pos = self._lane_of(i)
            by_lane.setdefault(lane, []).append((pos, i))
        for lane, group in by_lane.items():
            if len(group) < 2:
                continue
            pos_of = {self.veh[i]: p for p, i in group}
            order = [v for v in self.sim.lane_order(lane) if v in pos_of]
            if all(pos_of[u] <= pos_of[v] + 1e-6 for u, v in zip(order[:-1], order[1:])):
                continue
            group.sort()
            for _, i in group:  # off the lane first, then back upstream-first into sorted places
                lanes = self._lanes[self.route[i]]
                self.sim.reseat_out(self.veh[i], lanes[0] if lanes[0] != lane else lanes[-1])
            for pos, i in group:
                self.sim.reseat_in(self.veh[i], lane, pos)
            self.reseats += len(group)
            for (_, i), dist in zip(group, self.sim.distances([self.veh[i] for _, i in group])):
                self.odo0[i] = self.front[i] - dist

    def close(self) -> None:
        """End the simulation (a shared one is closed by its owner)."""
        if not self.prefix:
            self.sim.close()


class LocalBatch:
    """B envs' physics in this process (B = 1 with libsumo; any B with TraCI)."""

    def __init__(self, spec: PhysicsSpec, num_envs: int):
        self.envs = [JunctionPhysics(spec) for _ in range(num_envs)]

    def reset(self, seeds: list[int | None], episode: np.ndarray) -> None:
        for env, seed, ep in zip(self.envs, seeds, episode):
            env.reset(seed, int(ep))

    def enter(self, per_env: dict[int, tuple[list[int], list[int]]], step: np.ndarray) -> dict[int, list[dict]]:
        return {b: self.envs[b].enter(slots, routes, int(step[b])) for b, (slots, routes) in per_env.items()}

    def move(self, forward: np.ndarray, running: np.ndarray, step: np.ndarray):
        if len(self.envs) == 1:  # the common case, without the batch bookkeeping
            if not running[0]:
                return np.zeros(forward.shape, dtype=np.int64), np.zeros(forward.shape, dtype=np.int64), [[]]
            progress, d, events = self.envs[0].move(forward[0], int(step[0]))
            return progress[None], d[None], [events]
        progress = np.zeros(forward.shape, dtype=np.int64)
        d = np.zeros(forward.shape, dtype=np.int64)
        events: list[list[dict]] = [[] for _ in self.envs]
        for b in np.flatnonzero(running):
            progress[b], d[b], events[b] = self.envs[b].move(forward[b], int(step[b]))
        return progress, d, events

    def close(self) -> None:
        for env in self.envs:
            env.close()


class SumoJunctionCore(TrafficJunctionCore):
    """B SUMO Traffic Junctions stepped together (see the module docstring).

    Args:
        config: the task and SUMO parameters.
        num_envs: B.
    """

    def __init__(self, config: SumoJunctionConfig, num_envs: int = 1):
        if not isinstance(config, SumoJunctionConfig):
            raise ValueError(f"config={config!r}: must be a SumoJunctionConfig")
        super().__init__(config, num_envs)
        self.spec = PhysicsSpec.from_config(config)
        if self.num_envs > 1 and config.batching == "copies" and not config.net_dir:
            from imanet_sumo.sumo_workers import CopiesBatch

            self._physics = CopiesBatch(self.spec, self.num_envs)
        elif self.num_envs > 1 and config.backend == "libsumo":
            from imanet_sumo.sumo_workers import WorkerBatch

            self._physics = WorkerBatch(self.spec, self.num_envs)
        else:
            self._physics = LocalBatch(self.spec, self.num_envs)
        b = self.num_envs
        self._last_index = self.layout.route_cells.shape[1] - 1
        self.episode = np.zeros(b, dtype=np.int64)
        self.grid_collisions = np.zeros(b, dtype=np.int64)
        self.insert_failures = np.zeros(b, dtype=np.int64)
        self._entering: dict[int, tuple[list[int], list[int]]] = {}
        self._failures: list[list[dict]] = [[] for _ in range(b)]  # shown in the next infos
        self._infos: list[dict[str, Any]] | None = None
        self._flat_cell_list: list[int] | None = None

    # ------------------------------------------------------------------ hooks

    def _on_reset(self, seed: int | None) -> None:
        self.episode += 1
        self.grid_collisions.fill(0)
        self.insert_failures.fill(0)
        self._failures = [[] for _ in range(self.num_envs)]
        self._infos = None
        seeds = [None if seed is None else int(seed) + b for b in range(self.num_envs)]
        self._physics.reset(seeds, self.episode)

    def _on_enter(self, env_idx: np.ndarray, slot_idx: np.ndarray, route_idx: np.ndarray) -> None:
        for b, slot, route in zip(env_idx.tolist(), slot_idx.tolist(), route_idx.tolist()):
            slots, routes = self._entering.setdefault(b, ([], []))
            slots.append(slot)
            routes.append(route)

    def _arrive(self, open_envs: np.ndarray, freed: np.ndarray) -> None:
        """The grid's arrivals, then the new cars go into SUMO in one batch."""
        super()._arrive(open_envs, freed)
        if not self._entering:
            return
        entering, self._entering = self._entering, {}
        for b, failures in self._physics.enter(entering, self.t).items():
            for f in failures:
                # SUMO refused the car: it never existed, so its slot stays empty.
                self.alive[b, f["slot"]] = False
                self.cars_entered[b] -= 1
                self.insert_failures[b] += 1
                (self._infos[b]["insert_failures"] if self._infos is not None else self._failures[b]).append(f)

    def _move_and_collide(self, forward: np.ndarray) -> tuple[np.ndarray, list[dict[str, Any]]]:
        acted = self.alive
        progress, d, events = self._physics.move(forward, ~self.done, self.t)
        self.progress = np.where(acted, progress, self.progress)
        pairs = self._grid_pairs(acted)
        grid_pairs = [len(p) for p in pairs]  # the same-cell pairs of each env
        self.grid_collisions += grid_pairs
        sumo_pairs = (d.sum(axis=1) // 2).tolist()
        infos = []
        for b in range(self.num_envs):
            infos.append({
                "collision_events": events[b],
                "grid_collision_pairs": pairs[b],
                "sumo_collisions": sumo_pairs[b],
                "grid_collisions": grid_pairs[b],
                "insert_failures": self._failures[b],
            })
        self._failures = [[] for _ in range(self.num_envs)]
        self._infos = infos
        return d, infos

    def _grid_pairs(self, acted: np.ndarray) -> list[list[dict]]:
        """The same-cell pairs of this step per env (cars of ``acted`` still on the grid),
        so that SUMO's pairs can be matched against them (``imanet-sumo compare``)."""
        pairs: list[list[dict]] = [[] for _ in range(self.num_envs)]
        g = self.layout.grid_size
        if acted.size <= 64:
            # Few slots (B = 1): plain Python costs less than the numpy calls below.
            flat_cell, l_max = self._flat_cells(), self._last_index + 1
            lengths = self._route_length.tolist()
            steps = self.t.tolist()
            for b, (alive, route, prog) in enumerate(zip(acted.tolist(), self.route.tolist(), self.progress.tolist())):
                cars = [(i, flat_cell[r * l_max + p]) for i, (a, r, p) in enumerate(zip(alive, route, prog))
                        if a and p < lengths[r]]
                for x, (i, ci) in enumerate(cars):
                    for j, cj in cars[x + 1:]:
                        if ci == cj:
                            pairs[b].append({"step": steps[b], "car_a": i, "car_b": j})
            return pairs
        on_grid = acted & (self.progress < self._route_length[self.route])
        cells = self.layout.route_cells[self.route, np.minimum(self.progress, self._last_index)]  # car_cells, cheaper
        counts = same_cell_collisions(cells, on_grid, g).sum(axis=1) // 2
        for b in np.flatnonzero(counts):  # only envs with any pair are searched
            slots = np.flatnonzero(on_grid[b])
            flat = cells[b, slots, 0] * g + cells[b, slots, 1]
            for x in range(len(slots)):
                for y in range(x + 1, len(slots)):
                    if flat[x] == flat[y]:
                        pairs[b].append({"step": int(self.t[b]), "car_a": int(slots[x]), "car_b": int(slots[y])})
        return pairs

    def _flat_cells(self) -> list[int]:
        """Grid cell ``row * G + col`` at each (route, progress along it), flat, as a list (cached)."""
        if self._flat_cell_list is None:
            rc = self.layout.route_cells
            self._flat_cell_list = (rc[..., 0] * self.layout.grid_size + rc[..., 1]).reshape(-1).tolist()
        return self._flat_cell_list

    def car_places(self, slots: list[int]) -> list[dict[str, Any]]:
        """:meth:`JunctionPhysics.car_places` of env 0 (B = 1: SUMO runs in this process).

        Raises:
            ValueError: a batch (B > 1), whose cars live in a shared or worker simulation.
        """
        if not isinstance(self._physics, LocalBatch) or self.num_envs != 1:
            raise ValueError(f"car_places needs num_envs=1 (got num_envs={self.num_envs})")
        return self._physics.envs[0].car_places(slots)

    def _metrics(self, b: int) -> dict[str, float]:
        metrics = super()._metrics(b)
        metrics["grid_collisions"] = float(self.grid_collisions[b])
        metrics["insert_failures"] = float(self.insert_failures[b])
        return metrics

    def step(self, actions: np.ndarray):
        """Apply ``actions`` [B, N] (0 forward, 1 brake); see :meth:`TrafficJunctionCore.step`."""
        try:
            return super().step(actions)
        finally:
            self._infos = None

    def close(self) -> None:
        """End every SUMO simulation (and worker process)."""
        physics = getattr(self, "_physics", None)
        if physics is not None:
            physics.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


__all__ = ["SumoJunctionConfig", "SumoJunctionCore", "JunctionPhysics", "PhysicsSpec", "SumoCrashError"]
