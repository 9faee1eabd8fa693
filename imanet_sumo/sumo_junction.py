"""Traffic Junction on real SUMO networks: the grid task's rules, SUMO's physics.

=====================  ======================================================
Agents                 ``car_0`` ... ``car_{N_max-1}``, as in the grid version.
Actions                Discrete(2): 0 = forward, 1 = brake. ``dynamics="cell"``:
                       drive one cell along the route within the decision
                       step / stop at once. ``"kinematic"``: accelerate toward
                       the lane speed / decelerate toward standstill within the
                       car type's limits (:mod:`imanet_sumo.sumo_physics`).
Observation            exactly the grid layout
                       (:class:`gridworld.junction_layout.ObsLayout`), the
                       current cell being where SUMO has the car; with
                       ``obs_speed`` followed by the car's own speed and the
                       highest speed of the other cars in each window cell,
                       both / lane speed (:func:`~gridworld.junction_layout.speed_features`).
Reward (eq. 27)        ``r_i(t) = -10 d_i(t) - 0.01 tau_i(t)``; d_i = the
                       collisions SUMO reported for car i during the step.
Episode end            always after ``max_steps`` decision steps.
Metrics                the grid ones (``collisions`` = SUMO's pairs) plus
                       ``grid_collisions`` (same-cell pairs from SUMO positions),
                       ``insert_failures``, ``mean_speed`` (m/s, over the cars
                       on the road after each step), ``travel_time`` (s, of
                       the completed cars), ``hard_brakes`` (car-steps whose
                       mean deceleration exceeded ``hard_brake`` m/s^2) and,
                       with ``ssm``, ``conflicts`` (SSM conflicts).
Infos per step         ``collision_events`` (one dict per colliding pair),
                       ``grid_collision_pairs`` (same-cell pairs: step,
                       car_a, car_b), ``sumo_collisions``, ``grid_collisions``,
                       ``insert_failures`` (records of cars SUMO refused;
                       those of the reset's arrivals come with step 1); on an
                       episode's last step, with ``ssm``, ``conflicts`` (one
                       dict per SSM conflict, :meth:`JunctionPhysics.conflict_records`).
Levels                 ``sumo-junction-{easy,medium,hard}`` (cell dynamics) and
                       ``sumo-kinematic-{easy,medium,hard}`` on the networks of
                       :mod:`networks` (generated from the same layout).
Version                v2 (v1 plus the kinematic dynamics, speed metrics and SSM).
=====================  ======================================================

One implementation of the rules: :class:`SumoJunctionCore` subclasses the grid
:class:`gridworld.traffic_junction.TrafficJunctionCore` and replaces only the
physics hook ``_move_and_collide`` (and uses the enter/reset hooks to create and
clear SUMO vehicles). Slots, arrivals from the counter RNG, rewards, metrics and
observations are the grid code, so a policy trained on one version runs on the
other (the same observation size: not with ``obs_speed``).

The physics of one env (how each dynamics drives, where a car sits in its cell,
collisions, insertion, SUMO's lane order, seeds and reloads) is
:mod:`imanet_sumo.sumo_physics`; batches of B envs (one simulation of B network
copies, or worker processes) are :mod:`imanet_sumo.sumo_batching`; networks for
other cell lengths and the copies are cached by :mod:`networks.cache`. libsumo
allows one simulation per process: a second live libsumo env here raises
:class:`~imanet_sumo.sumo_sim.SumoInstanceError` (close the first; worker
batches and the TraCI backend do not count).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import networks
from gridworld.junction_layout import LEVEL_GRID, same_cell_collisions, speed_features
from gridworld.traffic_junction import TrafficJunctionConfig, TrafficJunctionCore
from imanet_sumo.sumo_batching import LocalBatch, make_batch
from imanet_sumo.sumo_physics import DYNAMICS, JunctionPhysics, PhysicsSpec, SumoSettings, car_length, check_bool
from imanet_sumo.sumo_sim import SumoCrashError
from networks.cache import level_files

#: Up to this many slots in a batch, the same-cell pairs are found in plain Python
#: (tests force both paths).
FEW_SLOTS = 64


@dataclass(frozen=True)
class SumoJunctionConfig(SumoSettings, TrafficJunctionConfig):
    """The grid Traffic Junction parameters, the SUMO ones (:class:`SumoSettings`) and these.

    Attributes:
        cell_length: L, metres of lane per grid cell (networks are generated for
            it; the shipped ones are for 10 m).
        net_dir: folder holding ``<level>/<level>.{net,rou,cells}.xml``; empty
            for the shipped networks (or ones generated for ``cell_length``);
            with it, B > 1 envs run in workers.
        dynamics: ``"cell"`` (one cell per decision step, stop at once) or
            ``"kinematic"`` (SUMO integrates the motion within ``accel`` /
            ``decel``), see :mod:`imanet_sumo.sumo_physics`.
        obs_speed: append the speed features to the observation (a model of
            another size).

    ``depart_speed`` None means the lane speed (cell length / decision seconds).
    """

    cell_length: float = 10.0
    net_dir: str = ""
    dynamics: str = "cell"
    obs_speed: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.grid_size != LEVEL_GRID[self.level]:  # the SUMO networks are generated for these only
            raise ValueError(
                f"grid_size={self.grid_size!r}: the SUMO networks of level {self.level} are built for "
                f"grid_size={LEVEL_GRID[self.level]} only"
            )
        object.__setattr__(self, "cell_length", networks.check_cell_length(self.cell_length))
        if not isinstance(self.net_dir, str):
            raise ValueError(f"net_dir={self.net_dir!r}: must be a folder path (or '' for the shipped networks)")
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics={self.dynamics!r}: must be one of {', '.join(DYNAMICS)}")
        check_bool("obs_speed", self.obs_speed)

    @property
    def cruise_speed(self) -> float:
        """The lane speed of the generated networks: one cell per decision step (m/s)."""
        return self.cell_length / self.decision_seconds


def physics_spec(config: SumoJunctionConfig) -> PhysicsSpec:
    """The :class:`PhysicsSpec` of ``config`` (its network files found or generated)."""
    files = level_files(config.level, config.cell_length, config.net_dir)
    cruise = config.cruise_speed
    return PhysicsSpec(
        level=config.level, net_file=str(files["net"]), route_file=str(files["routes"]),
        cells_file=str(files["cells"]), n_slots=config.n_max, step_length=config.step_length,
        substeps=config.substeps, backend=config.backend, gui=config.gui,
        sumo_options=config.sumo_options, car_length=car_length(files["routes"]),
        dynamics=config.dynamics, accel=config.accel, decel=config.decel, cruise_speed=cruise,
        depart_speed=cruise if config.depart_speed is None else config.depart_speed,
        ssm=config.ssm_settings() if config.ssm else None,
    )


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
        self.spec = physics_spec(config)
        self._physics = make_batch(self.spec, self.num_envs, config.batching, copies_allowed=not config.net_dir)
        if config.obs_speed:
            self.obs_dim += 1 + self.obs_layout.window ** 2
        b = self.num_envs
        self._last_index = self.layout.route_cells.shape[1] - 1
        self.episode = np.zeros(b, dtype=np.int64)
        self.grid_collisions = np.zeros(b, dtype=np.int64)
        self.insert_failures = np.zeros(b, dtype=np.int64)
        self._entering: dict[int, tuple[list[int], list[int]]] = {}
        self._failures: list[list[dict]] = [[] for _ in range(b)]  # shown in the next infos
        self._infos: list[dict[str, Any]] | None = None
        self._flat_cell_list: list[int] | None = None
        n = self.n_agents
        self.speed = np.zeros((b, n), dtype=np.float64)  # m/s at the end of the last step
        self.speed_sum = np.zeros(b, dtype=np.float64)
        self.speed_count = np.zeros(b, dtype=np.int64)
        self.hard_brakes = np.zeros(b, dtype=np.int64)
        self.conflicts = np.zeros(b, dtype=np.int64)
        self._hard_drop = config.hard_brake * config.decision_seconds  # m/s lost in one step that is hard

    # ------------------------------------------------------------------ hooks

    def _on_reset(self, seed: int | None) -> None:
        self.episode += 1
        for arr in (self.grid_collisions, self.insert_failures, self.speed, self.speed_sum, self.speed_count,
                    self.hard_brakes, self.conflicts):
            arr.fill(0)
        self._failures = [[] for _ in range(self.num_envs)]
        self._infos = None
        seeds = [None if seed is None else int(seed) + b for b in range(self.num_envs)]
        self._physics.reset(seeds, self.episode)

    def _on_enter(self, env_idx: np.ndarray, slot_idx: np.ndarray, route_idx: np.ndarray) -> None:
        for b, slot, route in zip(env_idx.tolist(), slot_idx.tolist(), route_idx.tolist()):
            slots, routes = self._entering.setdefault(b, ([], []))
            slots.append(slot)
            routes.append(route)
        self.speed[env_idx, slot_idx] = self.spec.depart_speed if self.spec.dynamics == "kinematic" else 0.0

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
        progress, d, events, speed = self._physics.move(forward, ~self.done, self.t)
        self.progress = np.where(acted, progress, self.progress)
        on_road = acted & (progress < self._route_length[self.route])
        self.hard_brakes += (on_road & (self.speed - speed > self._hard_drop)).sum(axis=1)
        self.speed_sum += np.where(on_road, speed, 0.0).sum(axis=1)
        self.speed_count += on_road.sum(axis=1)
        self.speed = np.where(on_road, speed, 0.0)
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
        finishing = ~self.done & (self.t >= self.max_steps)
        if self.config.ssm and finishing.any():  # the episode's SUMO run ends: its conflicts are complete
            for b, records in self._physics.finish(finishing).items():
                infos[b]["conflicts"] = records
                self.conflicts[b] = len(records)
        self._infos = infos
        return d, infos

    def _grid_pairs(self, acted: np.ndarray) -> list[list[dict]]:
        """The same-cell pairs of this step per env (cars of ``acted`` still on the grid),
        so that SUMO's pairs can be matched against them (``imanet-sumo compare``)."""
        pairs: list[list[dict]] = [[] for _ in range(self.num_envs)]
        g = self.layout.grid_size
        if acted.size <= FEW_SLOTS:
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
        count = int(self.speed_count[b])
        metrics["mean_speed"] = float(self.speed_sum[b] / count) if count else float("nan")
        metrics["travel_time"] = metrics["travel_steps"] * self.config.decision_seconds
        metrics["hard_brakes"] = float(self.hard_brakes[b])
        if self.config.ssm:
            metrics["conflicts"] = float(self.conflicts[b])
        return metrics

    def _observe(self) -> np.ndarray:
        obs = super()._observe()
        if not self.config.obs_speed:
            return obs
        extra = speed_features(self.layout, self.obs_layout, self.alive, self.route, self.progress,
                               self.speed / self.spec.cruise_speed)
        return np.concatenate([obs, extra], axis=2)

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


__all__ = ["SumoJunctionConfig", "SumoJunctionCore", "JunctionPhysics", "PhysicsSpec", "SumoCrashError",
           "physics_spec"]
