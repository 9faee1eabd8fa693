"""Agent models: one registry dict that the CLI, the trainer and the tests iterate over.

Every model shares :class:`~imanet_sumo.agents.base.BaseAgent`'s signature
``forward(obs, state, alive) -> (logits, value, new_state, info)``.
"""

from __future__ import annotations

import inspect
from typing import Any

from imanet_sumo.agent_info import AGENT_INFO
from imanet_sumo.agents.base import AgentState, BaseAgent
from imanet_sumo.agents.commnet import CommNetAgent
from imanet_sumo.agents.ic3net import IC3NetAgent
from imanet_sumo.agents.imanet import IMANetAgent
from imanet_sumo.agents.nc import NCAgent
from imanet_sumo.agents.tarmac import TarMACAgent

AGENTS: dict[str, type[BaseAgent]] = {
    "nc": NCAgent,
    "commnet": CommNetAgent,
    "imanet": IMANetAgent,
    "ic3net": IC3NetAgent,
    "tarmac": TarMACAgent,
}

if set(AGENTS) != set(AGENT_INFO):  # one table of agent facts: every model has its entry
    raise ImportError(f"imanet_sumo.agent_info.AGENT_INFO lists {sorted(AGENT_INFO)}, the models are {sorted(AGENTS)}")

#: The reward each agent is trained on by default (``--reward-mode``), from :data:`AGENT_INFO`.
DEFAULT_REWARD_MODE: dict[str, str] = {name: info.reward_mode for name, info in AGENT_INFO.items()}


def model_options(name: str) -> dict[str, Any]:
    """The keyword options (and defaults) that agent ``name`` accepts besides sizes."""
    cls = agent_class(name)
    params = inspect.signature(cls.__init__).parameters
    return {k: p.default for k, p in params.items() if k not in ("self", "obs_dim", "n_actions")}


def agent_class(name: str) -> type[BaseAgent]:
    """The model class registered as ``name``; ValueError listing the names if unknown."""
    try:
        return AGENTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"agent {name!r} is not registered; known agents: {', '.join(AGENTS)}") from None


def build_agent(name: str, obs_dim: int, n_actions: int, **options: Any) -> BaseAgent:
    """Build agent ``name``; options not taken by that model raise a ValueError.

    Args:
        name: a key of :data:`AGENTS`.
        obs_dim: observation length D of the env.
        n_actions: action count A of the env.
        **options: model options, e.g. ``hidden_size``, ``scale_scores`` (IMANet).
    """
    allowed = model_options(name)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(
            f"agent {name!r}: unknown option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        )
    return agent_class(name)(obs_dim, n_actions, **options)


def check_model_options(name: str, **options: Any) -> None:
    """Raise the ValueError that :func:`build_agent` would for these options, without weights.

    The model is built on PyTorch's ``meta`` device, which allocates nothing, so a
    command can refuse a bad ``hidden_size`` before it starts an env (SUMO) and the
    bounds stay written once, in the model's constructor.
    """
    import torch

    with torch.device("meta"):
        build_agent(name, 1, 1, **options)


__all__ = ["AGENTS", "DEFAULT_REWARD_MODE", "AgentState", "BaseAgent", "agent_class", "build_agent", "check_model_options",
           "model_options"]
