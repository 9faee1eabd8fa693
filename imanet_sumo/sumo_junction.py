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
from typing import Any, Sequence

import numpy as np

import networks
from gridworld.junction_layout import LEVEL_GRID, same_cell_collisions, speed_features
from gridworld.traffic_junction import TrafficJunctionConfig, TrafficJunctionCore
from imanet_sumo.sumo_batching import LocalBatch, make_batch
from imanet_sumo.sumo_core import SumoCore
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
                f"grid_size={LEVEL_GRID[self.level]} only (each level has its env ids, e.g. "
                f"sumo-junction-{self.level}: choose the level by the env id)"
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


class SumoJunctionCore(SumoCore, TrafficJunctionCore):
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
        self._init_sumo(config)
        b = self.num_envs
        self._last_index = self.layout.route_cells.shape[1] - 1
        self.grid_collisions = np.zeros(b, dtype=np.int64)
        self._flat_cell_list: list[int] | None = None
        self.speed = np.zeros((b, self.n_agents), dtype=np.float64)  # m/s at the end of the last step

    # ------------------------------------------------------------------ hooks

    def _on_reset(self, seed: int | Sequence[int] | None) -> None:
        self._reset_sumo(seed, (self.grid_collisions, self.speed))

    def _on_enter(self, env_idx: np.ndarray, slot_idx: np.ndarray, route_idx: np.ndarray) -> None:
        self._queue_entering(env_idx, slot_idx, route_idx)
        self.speed[env_idx, slot_idx] = self.spec.depart_speed if self.spec.dynamics == "kinematic" else 0.0

    def _move_and_collide(self, forward: np.ndarray) -> tuple[np.ndarray, list[dict[str, Any]]]:
        acted = self.alive
        progress, d, events, speed = self._physics.move(forward, ~self.done, self.t)
        self.progress = np.where(acted, progress, self.progress)
        on_road = acted & (progress < self._route_length[self.route])
        self._count_speeds(on_road, self.speed, speed)
        self.speed = np.where(on_road, speed, 0.0)
        pairs = self._grid_pairs(acted)
        grid_pairs = [len(p) for p in pairs]  # the same-cell pairs of each env
        self.grid_collisions += grid_pairs
        sumo_pairs = (d.sum(axis=1) // 2).tolist()
        failures = self._take_failures()
        infos = []
        for b in range(self.num_envs):
            infos.append({
                "collision_events": events[b],
                "grid_collision_pairs": pairs[b],
                "sumo_collisions": sumo_pairs[b],
                "grid_collisions": grid_pairs[b],
                "insert_failures": failures[b],
            })
        self._finish_ssm(infos)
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
        self._sumo_metrics(metrics, b)
        return metrics

    def _observe(self) -> np.ndarray:
        obs = super()._observe()
        if not self.config.obs_speed:
            return obs
        extra = speed_features(self.layout, self.obs_layout, self.alive, self.route, self.progress,
                               self.speed / self.spec.cruise_speed)
        return np.concatenate([obs, extra], axis=2)


__all__ = ["SumoJunctionConfig", "SumoJunctionCore", "JunctionPhysics", "PhysicsSpec", "SumoCrashError",
           "physics_spec"]
