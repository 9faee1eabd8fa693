"""IMANet: targeted communication by query attention over hidden states (paper eqs. 4-18)."""

from __future__ import annotations

import math
from typing import Any

import torch

from imanet_sumo.agents.base import BaseAgent, other_live_mask


class IMANetAgent(BaseAgent):
    """IMANet, paper eqs. 4-18, forward in the paper's order.

    For agent j at step t, with h_i^t the hidden states before reading o^t:

    e_i^t = Score(h_j^t, h_i^t) = <h_j^t, h_i^t> (optionally / sqrt(H))  (eq. 17)
    w_i^t = softmax over the other live agents i of e_i^t               (eq. 18)
    c_j^t = sum_{i != j} w_i^t h_i^t                                     (eq. 16)
    s_j^{t+1}, h_j^{t+1} = LSTM([e(o_j^t), c_j^t], h_j^t, s_j^t)          (eqs. 4-5, 7-12)
    a_j^t ~ pi(h_j^{t+1})                                                (eq. 6, read as in
    :mod:`imanet_sumo.agents.base`)

    The softmax of eq. 18 runs over the other live agents only (``comm_mask``);
    self and dead slots get weight exactly 0. An agent with nobody to hear gets
    all-zero weights and c_j^t = 0. The weights of every step are returned in
    ``info["attention"]`` [B, N(listener), N(speaker)].

    Args:
        obs_dim: D, observation length.
        n_actions: A, number of actions.
        hidden_size: H.
        scale_scores: divide the scores by sqrt(H) (scaled dot product); the
            paper uses the plain inner product (False).
    """

    name = "imanet"
    has_attention = True

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128, scale_scores: bool = False):
        super().__init__(obs_dim, n_actions, hidden_size, comm_size=hidden_size)
        if not isinstance(scale_scores, bool):
            raise ValueError(f"scale_scores={scale_scores!r}: must be true or false")
        self.scale_scores = scale_scores

    def model_config(self) -> dict[str, Any]:
        return {**super().model_config(), "scale_scores": self.scale_scores}

    def attention_weights(self, h: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
        """w [B, N, N] of eqs. 17-18; rows sum to 1 over the other live agents, or are all 0."""
        scores = torch.bmm(h, h.transpose(1, 2))  # eq. 17, query h_j, keys h_i
        if self.scale_scores:
            scores = scores / math.sqrt(self.hidden_size)
        comm_mask = other_live_mask(alive)
        # A finite fill keeps softmax free of NaN for rows with nobody to hear;
        # exp of it underflows to exactly 0, and the final product zeroes lone rows.
        masked = scores.masked_fill(~comm_mask, torch.finfo(scores.dtype).min)
        return torch.softmax(masked, dim=-1) * comm_mask.to(scores.dtype)  # eq. 18

    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """c^t [B, N, H] (eq. 16) and the attention weights that made it."""
        weights = self.attention_weights(h, alive)
        return torch.bmm(weights, h), weights
