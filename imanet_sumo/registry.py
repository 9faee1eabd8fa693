"""The env registry: one table of every env id, its defaults and its factory.

``make_env`` gives a PettingZoo ``ParallelEnv`` and ``make_batch_env`` the batched
interface of :mod:`gridworld.core`; both build from the same spec, so an id means
the same task everywhere (CLI, training, tests).
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from typing import Any

from gridworld.core import BatchCore, config_from_overrides
from gridworld.junction_layout import LEVEL_GRID
from gridworld.parallel import BatchParallelEnv


@dataclass(frozen=True)
class EnvSpec:
    """One registered env.

    Attributes:
        env_id: e.g. ``"grid-junction-easy"``.
        family: ``predator-prey``, ``grid-junction``, ``sumo-junction`` (SUMO,
            cell dynamics), ``sumo-kinematic`` (SUMO's vehicle dynamics) or
            ``sumo-intersection`` (a user's network).
        module: module holding ``config_cls`` and ``core_cls`` (imported lazily, so
            the grid envs work without SUMO installed).
        config_cls: name of the frozen config dataclass in ``module``.
        core_cls: name of the :class:`BatchCore` subclass in ``module``.
        defaults: the config values of this id (TASKS.md).
        description: one line for ``imanet-sumo envs``.
    """

    env_id: str
    family: str
    module: str
    config_cls: str
    core_cls: str
    defaults: dict[str, Any]
    description: str

    def _attr(self, name: str):
        return getattr(importlib.import_module(self.module), name)

    def config(self, **overrides: Any):
        """The validated config of this id with ``overrides`` applied."""
        return config_from_overrides(self._attr(self.config_cls), self.defaults, overrides, self.env_id)

    def resolved(self, overrides: dict[str, Any]) -> dict[str, Any]:
        """``overrides`` with the file parameters (``net_file``, ``route_file``) as the
        absolute paths the config made of them, so a run folder names its network wherever it is read."""
        config = self.config(**overrides)
        paths = getattr(config, "PATHS", ())
        return {k: (getattr(config, k) if k in paths and v else v) for k, v in overrides.items()}

    def parameters(self) -> dict[str, Any]:
        """Every parameter of this id with its default (for ``imanet-sumo envs``)."""
        cls = self._attr(self.config_cls)
        return {f.name: self.defaults.get(f.name, f.default) for f in dataclasses.fields(cls)}

    def make_core(self, num_envs: int, **overrides: Any) -> BatchCore:
        return self._attr(self.core_cls)(self.config(**overrides), num_envs=num_envs)


_PP_SCENARIOS = {  # name: (grid, predators, T_max), TASKS.md
    "small": (4, 3, 20),
    "medium": (8, 5, 40),
    "large": (15, 8, 75),
    "sparse": (10, 6, 40),
    "normal": (10, 8, 40),
    "crowded": (10, 10, 40),
}
_TJ_LEVELS = {  # name: (N_max, p_arrive, T_max), TASKS.md; grid sizes: gridworld.junction_layout.LEVEL_GRID
    "easy": (4, 0.25, 20),
    "medium": (10, 0.20, 40),
    "hard": (14, 0.05, 80),
}


def _build_specs() -> dict[str, EnvSpec]:
    specs: dict[str, EnvSpec] = {}
    for name, (g, n, t) in _PP_SCENARIOS.items():
        specs[f"predator-prey-{name}"] = EnvSpec(
            f"predator-prey-{name}", "predator-prey", "gridworld.predator_prey",
            "PredatorPreyConfig", "PredatorPreyCore",
            {"grid_size": g, "n_agents": n, "max_steps": t},
            f"Predator-Prey {g}x{g}, {n} predators, T_max {t}",
        )
    for level, (n, p, t) in _TJ_LEVELS.items():
        g = LEVEL_GRID[level]
        defaults = {"level": level, "grid_size": g, "n_max": n, "p_arrive": p, "max_steps": t}
        specs[f"grid-junction-{level}"] = EnvSpec(
            f"grid-junction-{level}", "grid-junction", "gridworld.traffic_junction",
            "TrafficJunctionConfig", "TrafficJunctionCore", defaults,
            f"grid Traffic Junction {level}: {g}x{g}, N_max {n}, p_arrive {p}, T_max {t}",
        )
        specs[f"sumo-junction-{level}"] = EnvSpec(
            f"sumo-junction-{level}", "sumo-junction", "imanet_sumo.sumo_junction",
            "SumoJunctionConfig", "SumoJunctionCore", defaults,
            f"SUMO Traffic Junction {level}: {g}x{g} layout, N_max {n}, p_arrive {p}, T_max {t}; one cell per step",
        )
        specs[f"sumo-kinematic-{level}"] = EnvSpec(
            f"sumo-kinematic-{level}", "sumo-kinematic", "imanet_sumo.sumo_junction",
            "SumoJunctionConfig", "SumoJunctionCore", {**defaults, "dynamics": "kinematic"},
            f"SUMO Traffic Junction {level}: {g}x{g} layout, N_max {n}, p_arrive {p}, T_max {t}; "
            "SUMO's vehicle dynamics (accel 2.6, decel 4.5 m/s^2)",
        )
    specs["sumo-intersection"] = EnvSpec(
        "sumo-intersection", "sumo-intersection", "imanet_sumo.sumo_intersection",
        "SumoIntersectionConfig", "SumoIntersectionCore", {},
        "any SUMO network you bring (--set net_file=NET.net.xml): routes from its fringe edges, SUMO's "
        "vehicle dynamics; imanet-sumo networks inspect NET shows what it uses",
    )
    return specs


SPECS: dict[str, EnvSpec] = _build_specs()
ENV_IDS: tuple[str, ...] = tuple(SPECS)
#: The env families that run SUMO.
SUMO_FAMILIES = ("sumo-junction", "sumo-kinematic", "sumo-intersection")
#: The Traffic Junction families on a grid layout (cells per car).
JUNCTION_FAMILIES = ("grid-junction", "sumo-junction", "sumo-kinematic")


def env_spec(env_id: str) -> EnvSpec:
    """The spec of ``env_id``; a ValueError listing the ids if it is unknown."""
    try:
        return SPECS[env_id]
    except (KeyError, TypeError):
        raise ValueError(f"env id {env_id!r} is not registered; known ids: {', '.join(ENV_IDS)}") from None


def make_batch_env(env_id: str, num_envs: int = 1, **overrides: Any) -> BatchCore:
    """B copies of ``env_id`` stepped together (see :mod:`gridworld.core`)."""
    from gridworld.core import check_int

    num_envs = check_int("num_envs", num_envs, 1)
    return env_spec(env_id).make_core(num_envs, **overrides)


def make_env(env_id: str, render_mode: str | None = None, **overrides: Any) -> BatchParallelEnv:
    """A PettingZoo ``ParallelEnv`` of ``env_id`` with ``overrides`` applied."""
    spec = env_spec(env_id)
    spec.config(**overrides)  # fail on bad input before building anything
    return BatchParallelEnv(lambda n: spec.make_core(n, **overrides), env_id, render_mode=render_mode)
