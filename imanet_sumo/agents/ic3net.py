"""IC3Net: CommNet with a learned, per-agent gate on speaking (Singh et al. 2019)."""

from __future__ import annotations

import torch
from torch import nn

from imanet_sumo.agents.base import AgentState, BaseAgent, other_live_mask


class IC3NetAgent(BaseAgent):
    """IC3Net (Individualized Controlled Continuous Communication), in the paper's notation.

    g_i^t in {0, 1}: agent i's choice, drawn at step t-1, to speak at step t
    c_j^t = C * mean_{i != j, i alive} g_i^t h_i^t   (zero when j is alone)
    s_j^{t+1}, h_j^{t+1} = LSTM([e(o_j^t), c_j^t], h_j^t, s_j^t)
    a_j^t ~ pi(h_j^{t+1}),  g_j^{t+1} ~ sigma(h_j^{t+1})   (the gate head, 2 logits)

    Each agent draws its env action and its gate together: the logits the
    trainer samples are those of the pair (a, g), index ``2 a + g``, with
    log p(a, g) = log pi(a) + log sigma(g), so the gate is trained by the same
    policy gradient (and entropy bonus) as the action, as in IC3Net. The mean
    runs over the other live agents (silent ones add zero), like our CommNet's;
    every agent starts an episode silent (g^0 = 0, and h^0 = 0 anyway).

    Args:
        obs_dim, n_actions, hidden_size: as :class:`BaseAgent`.
        comm_rounds: communication rounds per step (1 by default, IC3Net's
            ``comm_passes``); the gate drawn at t-1 holds for every round of step t.
    """

    name = "ic3net"

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128, comm_rounds: int = 1):
        super().__init__(obs_dim, n_actions, hidden_size, comm_size=hidden_size, comm_rounds=comm_rounds)
        self.comm_map = nn.Linear(hidden_size, hidden_size, bias=False)
        self.gate_head = nn.Linear(hidden_size, 2)

    def initial_state(self, num_envs: int, n_agents: int) -> AgentState:
        state = super().initial_state(num_envs, n_agents)
        return state._replace(gate=torch.zeros(num_envs, n_agents, device=state.h.device))

    def spoken(self, h: torch.Tensor, state: AgentState) -> torch.Tensor:
        """g_i^t h_i^t: a silent agent puts zero on the channel."""
        return h if state.gate is None else h * state.gate.unsqueeze(-1)

    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[torch.Tensor, None]:
        """c^t [B, N, H]: the mapped mean of what the other live agents said."""
        comm_mask = other_live_mask(alive).to(h.dtype)
        mean = torch.bmm(comm_mask, h) / comm_mask.sum(-1, keepdim=True).clamp(min=1.0)
        return self.comm_map(mean), None

    def action_logits(self, h_next: torch.Tensor) -> torch.Tensor:
        """Logits [B, N, 2A] of the pairs (a, g), index 2a + g: log pi(a) + log sigma(g) after softmax."""
        actions = self.policy_head(h_next)
        gate = self.gate_head(h_next)
        return (actions.unsqueeze(-1) + gate.unsqueeze(-2)).flatten(-2)

    def after_actions(self, state: AgentState, actions: torch.Tensor) -> AgentState:
        return state._replace(gate=(actions % 2).to(state.h.dtype))

    def env_actions(self, actions: torch.Tensor) -> torch.Tensor:
        return actions // 2
