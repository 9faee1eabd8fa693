"""NC: independent controllers without communication (paper eqs. 1-3)."""

from __future__ import annotations

import torch

from imanet_sumo.agents.base import BaseAgent


class NCAgent(BaseAgent):
    """No Communication baseline, paper eqs. 1-3.

    s_j^{t+1}, h_j^{t+1} = LSTM(e(o_j^t), h_j^t, s_j^t)   (eqs. 1-2)
    a_j^t ~ pi(h_j^{t+1})                                   (eq. 3, read as in
    :mod:`imanet_sumo.agents.base`)

    All agents share the parameters of e, the LSTM, pi and V.
    """

    name = "nc"

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128):
        super().__init__(obs_dim, n_actions, hidden_size, comm_size=0)

    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[None, None]:
        """No communication: the LSTM input is e(o_j^t) alone."""
        return None, None
