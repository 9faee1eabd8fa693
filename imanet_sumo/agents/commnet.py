"""CommNet: broadcast communication by averaging (Sukhbaatar et al. 2016)."""

from __future__ import annotations

import torch
from torch import nn

from imanet_sumo.agents.base import BaseAgent, other_live_mask


class CommNetAgent(BaseAgent):
    """CommNet with an LSTM module, in the paper's notation.

    c_j^t = C * mean_{i != j, i alive} h_i^t   (zero when j is alone)
    s_j^{t+1}, h_j^{t+1} = LSTM([e(o_j^t), c_j^t], h_j^t, s_j^t)
    a_j^t ~ pi(h_j^{t+1})

    C is a learned linear map (no bias, so a lone agent really hears zero). The
    mean runs over the *live* other agents only, as IC3Net does with its alive
    mask, so dead slots never dilute the message.

    Args:
        obs_dim, n_actions, hidden_size: as :class:`BaseAgent`.
        comm_rounds: communication rounds per step (1 by default; CommNet's paper
            stacks K communication steps, each mean formed from the previous one's h).
    """

    name = "commnet"

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128, comm_rounds: int = 1):
        super().__init__(obs_dim, n_actions, hidden_size, comm_size=hidden_size, comm_rounds=comm_rounds)
        self.comm_map = nn.Linear(hidden_size, hidden_size, bias=False)

    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[torch.Tensor, None]:
        """c^t [B, N, H]: the mapped mean of the other live agents' h^t."""
        comm_mask = other_live_mask(alive).to(h.dtype)  # [B, N(listener), N(speaker)]
        count = comm_mask.sum(-1, keepdim=True)
        mean = torch.bmm(comm_mask, h) / count.clamp(min=1.0)
        return self.comm_map(mean), None
