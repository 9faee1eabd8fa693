"""What the two SUMO batch cores share (the grid layouts' and a user's network).

:class:`SumoCore` sits between a SUMO task's core and
:class:`gridworld.traffic_junction.TrafficJunctionCore` in the class order and
does the SUMO side of the grid code's hooks: new cars go into SUMO in one batch
after the grid's arrivals (a refused car never existed, its slot stays empty and
the refusal is reported), the speed metrics of each step, the SSM conflicts when
an episode's SUMO run ends, and closing the simulations. A subclass sets
``self._physics`` (a batch of :mod:`imanet_sumo.sumo_batching`) and calls
:meth:`_init_sumo` in its ``__init__``.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from gridworld.core import env_seeds


class SumoCore:
    """The shared SUMO side of a Traffic Junction batch core (module docstring)."""

    def _init_sumo(self, config) -> None:
        b = self.num_envs
        self.episode = np.zeros(b, dtype=np.int64)
        self.insert_failures = np.zeros(b, dtype=np.int64)
        self.speed_sum = np.zeros(b, dtype=np.float64)
        self.speed_count = np.zeros(b, dtype=np.int64)
        self.hard_brakes = np.zeros(b, dtype=np.int64)
        self.conflicts = np.zeros(b, dtype=np.int64)
        self._entering: dict[int, tuple[list[int], list[int]]] = {}
        self._failures: list[list[dict]] = [[] for _ in range(b)]  # shown in the next infos
        self._infos: list[dict[str, Any]] | None = None
        self._hard_drop = config.hard_brake * config.decision_seconds  # m/s lost in one step that is hard

    def _reset_sumo(self, seed: int | Sequence[int] | None, arrays) -> None:
        """A new episode: clear the SUMO counters and ``arrays``, then reset the physics."""
        self.episode += 1
        for arr in (*arrays, self.insert_failures, self.speed_sum, self.speed_count, self.hard_brakes,
                    self.conflicts):
            arr.fill(0)
        self._failures = [[] for _ in range(self.num_envs)]
        self._infos = None
        seeds = [None] * self.num_envs if seed is None else env_seeds(seed, self.num_envs)
        self._physics.reset(seeds, self.episode)

    def _queue_entering(self, env_idx: np.ndarray, slot_idx: np.ndarray, route_idx: np.ndarray) -> None:
        for b, slot, route in zip(env_idx.tolist(), slot_idx.tolist(), route_idx.tolist()):
            slots, routes = self._entering.setdefault(b, ([], []))
            slots.append(slot)
            routes.append(route)

    def _refused(self, b: int, slot: int) -> None:
        """Hook: SUMO refused the car of (env ``b``, ``slot``); the slot is already dead."""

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
                self._refused(b, f["slot"])
                self.cars_entered[b] -= 1
                self.insert_failures[b] += 1
                (self._infos[b]["insert_failures"] if self._infos is not None else self._failures[b]).append(f)

    def _count_speeds(self, on_road: np.ndarray, before: np.ndarray, speed: np.ndarray) -> None:
        """This step's speed metrics of the cars ``on_road`` (speeds ``before`` and after it)."""
        self.hard_brakes += (on_road & (before - speed > self._hard_drop)).sum(axis=1)
        self.speed_sum += np.where(on_road, speed, 0.0).sum(axis=1)
        self.speed_count += on_road.sum(axis=1)

    def _take_failures(self) -> list[list[dict]]:
        """The refusals to show in this step's infos (and a fresh list for the next step)."""
        failures, self._failures = self._failures, [[] for _ in range(self.num_envs)]
        return failures

    def _finish_ssm(self, infos: list[dict[str, Any]]) -> None:
        """Envs whose episode ends on this step: their SUMO run ends, so their conflicts are complete."""
        finishing = ~self.done & (self.t >= self.max_steps)
        if self.config.ssm and finishing.any():
            for b, records in self._physics.finish(finishing).items():
                infos[b]["conflicts"] = records
                self.conflicts[b] = len(records)
        self._infos = infos

    def _sumo_metrics(self, metrics: dict[str, float], b: int, extra: dict[str, float] | None = None) -> None:
        """Add the SUMO metrics of env ``b`` to ``metrics`` (``extra`` before the conflicts)."""
        metrics["insert_failures"] = float(self.insert_failures[b])
        count = int(self.speed_count[b])
        metrics["mean_speed"] = float(self.speed_sum[b] / count) if count else float("nan")
        metrics["travel_time"] = metrics["travel_steps"] * self.config.decision_seconds
        metrics["hard_brakes"] = float(self.hard_brakes[b])
        metrics.update(extra or {})
        if self.config.ssm:
            metrics["conflicts"] = float(self.conflicts[b])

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
