"""TarMAC: targeted communication by signature attention (Das et al. 2019)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from imanet_sumo.agents.base import BaseAgent, check_sizes, other_live_mask


class TarMACAgent(BaseAgent):
    """TarMAC, in the paper's notation, with 1 or more communication rounds.

    Every agent i sends a signature (key) k_i = W_k h_i and a value v_i = W_v h_i;
    agent j asks with a query q_j = W_q h_j:

    a_ji = softmax over the other live agents i of <q_j, k_i> / sqrt(d_k)
    c_j = sum_{i != j} a_ji v_i
    s_j, h_j = LSTM([e(o_j^t), c_j], h_j, s_j)   (repeated ``comm_rounds`` times
    per step, each round's c from the previous round's h, as TarMAC's multi-round)
    a_j^t ~ pi(h_j^{t+1})

    The difference to IMANet (closest relative): learned query, key and value maps of
    sizes d_k and d_v instead of the raw hidden states. The softmax runs over the
    other live agents (as IMANet's and our CommNet's means; TarMAC's paper also lets
    an agent attend to itself); a lone agent hears zero. ``info["attention"]`` holds
    the last round's weights [B, N(listener), N(speaker)].

    Args:
        obs_dim, n_actions, hidden_size: as :class:`BaseAgent`.
        comm_rounds: communication rounds per step (TarMAC's paper: 1 or 2).
        key_size: d_k (TarMAC: 16).
        value_size: d_v (TarMAC: 32).
    """

    name = "tarmac"
    has_attention = True

    def __init__(self, obs_dim: int, n_actions: int, hidden_size: int = 128, comm_rounds: int = 1,
                 key_size: int = 16, value_size: int = 32):
        check_sizes(key_size=key_size, value_size=value_size)
        super().__init__(obs_dim, n_actions, hidden_size, comm_size=value_size, comm_rounds=comm_rounds)
        self.key_size, self.value_size = key_size, value_size
        self.query = nn.Linear(hidden_size, key_size)
        self.key = nn.Linear(hidden_size, key_size)
        self.value = nn.Linear(hidden_size, value_size)

    def model_config(self) -> dict[str, Any]:  # TarMAC's configs always held its rounds
        return {**super().model_config(), "comm_rounds": self.comm_rounds, "key_size": self.key_size,
                "value_size": self.value_size}

    def communicate(self, h: torch.Tensor, alive: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """c [B, N, d_v] and the weights a [B, N, N] that made it."""
        scores = torch.bmm(self.query(h), self.key(h).transpose(1, 2)) / math.sqrt(self.key_size)
        comm_mask = other_live_mask(alive)
        masked = scores.masked_fill(~comm_mask, torch.finfo(scores.dtype).min)
        weights = torch.softmax(masked, dim=-1) * comm_mask.to(scores.dtype)
        return torch.bmm(weights, self.value(h)), weights
