"""The parts every agent model shares: encoder, one LSTM cell, policy and value heads.

All models follow one call signature so that the trainer never branches on the
model type::

    logits, value, new_state, info = model(obs [B, N, D], state, alive [B, N])

with ``logits`` [B, N, A], ``value`` [B, N], ``new_state`` an :class:`AgentState`
and ``info["attention"]`` the [B, N, N] attention weights (IMANet) or None.

Reading of the paper's eqs. 3 and 6 (``a_j^t = pi(h_j^t)``): the policy and the
value are computed from the state *after* the LSTM has read the current
observation, i.e. from h_j^{t+1} of eqs. 2 and 5, so that the action taken at
step t depends on o_j^t. Taken literally, eq. 3 would act on h_j^t, which has not
yet seen o_j^t, and no agent could react to what it sees.
"""

from __future__ import annotations

import abc
from typing import Any, NamedTuple

import torch
from torch import nn


class AgentState(NamedTuple):
    """Recurrent state of every slot: hidden h and memory cell s, each [B, N, H]; ``gate``
    [B, N] is IC3Net's choice to speak at the next step (None for agents without one)."""

    h: torch.Tensor
    s: torch.Tensor
    gate: torch.Tensor | None = None


def check_sizes(**sizes: Any) -> None:
    """Refuse any of ``sizes`` that is not an integer >= 1 (a bool is not one), naming it."""
    for label, value in sizes.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{label}={value!r}: must be an integer >= 1")


class BaseAgent(nn.Module, abc.ABC):
    """Shared encoder e(o), LSTM cell, policy head pi(h) and value head V(h).

    One LSTM cell serves every agent (shared parameters, paper section 4.2); the
    N slots of the B envs are flattened into one batch of B*N rows, so one
    forward call handles all envs and agents of a time step with no loop over
    agents. Subclasses only say how the communication vector c_j^t is formed
    from the previous hidden states (:meth:`communicate`).

    Args:
        obs_dim: D, length of one agent's observation.
        n_actions: A, size of the discrete action space.
        hidden_size: H, width of the encoder output and of the LSTM state.
        comm_size: width of the communication vector that enters the LSTM
            beside e(o) (0 for no communication).
        comm_rounds: communication rounds per step (see :attr:`comm_rounds`); the
            agents that communicate take it as an option.
    """

    #: Short registry name, set by each subclass.
    name: str = ""
    #: Whether ``info["attention"]`` holds attention weights [B, N, N] (what an evaluation records).
    has_attention: bool = False
    #: Communication rounds per step: the LSTM reads [e(o), c] this many times, c formed
    #: anew from its latest h each time (TarMAC's multi-round communication; IC3Net's
    #: and CommNet's code call them communication passes).
    comm_rounds: int = 1

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128, comm_size: int = 0,
                 comm_rounds: int = 1):
        super().__init__()
        check_sizes(obs_dim=obs_dim, n_actions=n_actions, hidden_size=hidden_size, comm_rounds=comm_rounds)
        self.comm_rounds = comm_rounds
        self.obs_dim = obs_dim
        self.n_actions = n_actions
        self.hidden_size = hidden_size
        self.encoder = nn.Sequential(nn.Linear(obs_dim, hidden_size), nn.Tanh())
        self.lstm = nn.LSTMCell(hidden_size + comm_size, hidden_size)
        self.policy_head = nn.Linear(hidden_size, n_actions)
        self.value_head = nn.Linear(hidden_size, 1)

    def model_config(self) -> dict[str, Any]:
        """The constructor keywords (besides sizes) that rebuild this model. One round, the
        default, is left out: the configs of runs from before the option read as they did."""
        config: dict[str, Any] = {"hidden_size": self.hidden_size}
        if self.comm_rounds != 1:
            config["comm_rounds"] = self.comm_rounds
        return config

    def initial_state(self, num_envs: int, n_agents: int) -> AgentState:
        """The all-zero state every agent starts an episode with."""
        zeros = torch.zeros(num_envs, n_agents, self.hidden_size, device=self.policy_head.weight.device)
        return AgentState(zeros, zeros.clone())

    @abc.abstractmethod
    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """The communication vectors c^t [B, N, C] (None for none) and attention [B, N, N] or None,
        from ``h``: what each agent says (:meth:`spoken`)."""

    def spoken(self, h: torch.Tensor, state: AgentState) -> torch.Tensor:
        """What each agent puts on the channel: its hidden state (IC3Net silences agents by their gate)."""
        return h

    def action_logits(self, h_next: torch.Tensor) -> torch.Tensor:
        """The logits of the actions the trainer samples, [B, N, *]: the env's actions pi(h)."""
        return self.policy_head(h_next)

    def after_actions(self, state: AgentState, actions: torch.Tensor) -> AgentState:
        """The state once ``actions`` (indices into :meth:`action_logits`) are drawn; most agents keep none."""
        return state

    def env_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """The env's part of the drawn ``actions`` (all of it, unless the agent also chooses to speak)."""
        return actions

    def forward(
        self, obs: torch.Tensor, state: AgentState, alive: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, AgentState, dict[str, Any]]:
        """One decision step for all B envs and N slots.

        Args:
            obs: o^t, [B, N, D] float.
            state: (h^t, s^t), each [B, N, H].
            alive: [B, N] bool, the slots holding an agent at step t.

        Returns:
            logits [B, N, A] and value [B, N] from h^{t+1}; the new state
            (h^{t+1}, s^{t+1}), zero for dead slots so that the next agent in a
            slot starts fresh; ``info`` with ``"attention"`` and ``"comm"``.
        """
        batch, n_agents, obs_dim = obs.shape
        if obs_dim != self.obs_dim:
            raise ValueError(f"observation size {obs_dim}: this model was built for {self.obs_dim}")
        if alive.shape != (batch, n_agents):
            raise ValueError(f"alive of shape {tuple(alive.shape)}: must be {(batch, n_agents)}")
        alive_f = alive.to(obs.dtype).unsqueeze(-1)
        # Dead slots hold no agent: their state is zero and they say nothing.
        h_next, s_next = state.h * alive_f, state.s * alive_f
        encoded = self.encoder(obs)  # e(o_j^t)
        flat = batch * n_agents
        for _ in range(self.comm_rounds):
            comm, attention = self.communicate(self.spoken(h_next, state), alive)  # c_j^t from h_i^t
            lstm_in = encoded if comm is None else torch.cat([encoded, comm], dim=-1)
            h_next, s_next = self.lstm(lstm_in.reshape(flat, -1), (h_next.reshape(flat, -1), s_next.reshape(flat, -1)))
            h_next = h_next.view(batch, n_agents, -1) * alive_f
            s_next = s_next.view(batch, n_agents, -1) * alive_f
        logits = self.action_logits(h_next)  # pi(h_j^{t+1}), see module docstring
        value = self.value_head(h_next).squeeze(-1)
        return logits, value, state._replace(h=h_next, s=s_next), {"attention": attention, "comm": comm}


def other_live_mask(alive: torch.Tensor) -> torch.Tensor:
    """``comm_mask`` [B, N, N]: entry (j, i) is True when i != j and both slots are alive.

    Agent j listens to agent i only if i is another live agent; a dead j hears
    nobody (its state is discarded anyway).
    """
    n_agents = alive.shape[-1]
    not_self = ~torch.eye(n_agents, dtype=torch.bool, device=alive.device)
    return alive.unsqueeze(-1) & alive.unsqueeze(-2) & not_self
