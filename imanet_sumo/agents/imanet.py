"""IMANet: targeted communication by query attention over hidden states (paper eqs. 4-18)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from imanet_sumo.agents.base import BaseAgent, other_live_mask

#: The scores of :class:`IMANetAgent`: the paper's dot product, and two ablations.
ATTENTIONS = ("dot", "uniform", "qk")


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

    Two ablations tell what the attention itself brings (``attention``):
    ``uniform`` gives every other live agent the same weight (c_j is their mean
    hidden state: no targeting, and unlike CommNet no learned map), and ``qk``
    scores <W_q h_j, W_k h_i> with learned square maps that start as the identity,
    i.e. as the paper's plain product (more parameters, same start).

    With ``comm_rounds`` R > 1 (not in the paper, which has one round) the LSTM reads
    [e(o_j^t), c_j] R times per step, each round's c_j attending over the previous
    round's hidden states, as TarMAC's rounds do; ``info["attention"]`` then holds the
    last round's weights.

    Args:
        obs_dim: D, observation length.
        n_actions: A, number of actions.
        hidden_size: H.
        scale_scores: divide the scores by sqrt(H) (scaled dot product); the
            paper uses the plain inner product (False).
        attention: ``dot`` (the paper's), ``uniform`` or ``qk`` (see above).
        comm_rounds: R, communication rounds per step (the paper: 1).
    """

    name = "imanet"
    has_attention = True

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128, scale_scores: bool = False,
                 attention: str = "dot", comm_rounds: int = 1):
        super().__init__(obs_dim, n_actions, hidden_size, comm_size=hidden_size, comm_rounds=comm_rounds)
        if not isinstance(scale_scores, bool):
            raise ValueError(f"scale_scores={scale_scores!r}: must be true or false")
        if attention not in ATTENTIONS:
            raise ValueError(f"attention={attention!r}: must be one of {', '.join(ATTENTIONS)}")
        self.scale_scores = scale_scores
        self.attention = attention
        if attention == "qk":
            self.query = nn.Linear(hidden_size, hidden_size, bias=False)
            self.key = nn.Linear(hidden_size, hidden_size, bias=False)
            with torch.no_grad():
                self.query.weight.copy_(torch.eye(hidden_size))
                self.key.weight.copy_(torch.eye(hidden_size))

    def model_config(self) -> dict[str, Any]:
        config = {**super().model_config(), "scale_scores": self.scale_scores}
        if self.attention != "dot":  # the paper's model keeps the config it always had
            config["attention"] = self.attention
        return config

    def attention_weights(self, h: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
        """w [B, N, N] of eqs. 17-18; rows sum to 1 over the other live agents, or are all 0."""
        comm_mask = other_live_mask(alive)
        if self.attention == "uniform":
            weights = comm_mask.to(h.dtype)
            return weights / weights.sum(-1, keepdim=True).clamp(min=1.0)
        if self.attention == "qk":
            scores = torch.bmm(self.query(h), self.key(h).transpose(1, 2))
        else:
            scores = torch.bmm(h, h.transpose(1, 2))  # eq. 17, query h_j, keys h_i
        if self.scale_scores:
            scores = scores / math.sqrt(self.hidden_size)
        # A finite fill keeps softmax free of NaN for rows with nobody to hear;
        # exp of it underflows to exactly 0, and the final product zeroes lone rows.
        masked = scores.masked_fill(~comm_mask, torch.finfo(scores.dtype).min)
        return torch.softmax(masked, dim=-1) * comm_mask.to(scores.dtype)  # eq. 18

    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """c^t [B, N, H] (eq. 16) and the attention weights that made it."""
        weights = self.attention_weights(h, alive)
        return torch.bmm(weights, h), weights
