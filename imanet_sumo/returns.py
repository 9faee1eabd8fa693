"""Pure maths of policy-gradient training: returns, advantages and masked losses.

Every tensor is laid out [T, B, N] (time, env, slot); ``alive[t, b, i]`` says
that slot i of env b held an agent that acted at step t, and ``rewards[t, b, i]``
is the reward for that action. A slot that is dead at step t+1 ends its agent's
return at t: a Traffic Junction car that leaves and a new car that later takes
the slot are different agents (at least one dead step lies between them, see
docs/CONTRACTS.md), and a finished env has nobody alive.
"""

from __future__ import annotations

import torch

REWARD_MODES = ("individual", "team")


def _check_same_shape(**tensors: torch.Tensor) -> None:
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"tensors must share one [T, B, N] shape; got {shapes}")


def team_rewards(rewards: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
    """Give every live slot the mean reward of the live slots of its env at that step.

    The CommNet setting: all agents optimise the team's reward. Dead slots get 0,
    and a step with nobody alive gives 0.
    """
    _check_same_shape(rewards=rewards, alive=alive)
    live = alive.to(rewards.dtype)
    count = live.sum(-1, keepdim=True)
    mean = (rewards * live).sum(-1, keepdim=True) / count.clamp(min=1.0)
    return mean * live


def discounted_returns(rewards: torch.Tensor, alive: torch.Tensor, gamma: float) -> torch.Tensor:
    """Per-slot discounted returns, cut where the slot is dead.

    R_t = alive_t * (r_t + gamma * alive_{t+1} * R_{t+1}), with R_T = 0.

    Args:
        rewards: [T, B, N] rewards for the actions taken at each step.
        alive: [T, B, N] bool, the slots that acted at each step.
        gamma: discount factor in [0, 1].

    Returns:
        [T, B, N] returns, 0 for dead slots.
    """
    if not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma={gamma!r}: must be in [0, 1]")
    _check_same_shape(rewards=rewards, alive=alive)
    live = alive.to(rewards.dtype)
    returns = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        # live[t] zeroes the tail of a slot that is dead now, so a later agent in
        # the same slot never leaks its rewards into this one's return.
        running = live[t] * (rewards[t] + gamma * running)
        returns[t] = running
    return returns


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over the entries where ``mask`` is True (0 if none are)."""
    weights = mask.to(values.dtype)
    return (values * weights).sum() / weights.sum().clamp(min=1.0)


def advantages(
    returns: torch.Tensor, values: torch.Tensor, alive: torch.Tensor, normalize: bool = False, eps: float = 1e-8
) -> torch.Tensor:
    """A = R - V (no gradient into V), optionally normalised over the live entries.

    Normalisation subtracts the mean and divides by the (population) std of the
    live advantages; dead entries are 0 either way.
    """
    _check_same_shape(returns=returns, values=values, alive=alive)
    live = alive.to(returns.dtype)
    adv = (returns - values.detach()) * live
    if normalize:
        mean = masked_mean(adv, alive)
        var = masked_mean((adv - mean) ** 2, alive)
        adv = (adv - mean) / (var.sqrt() + eps) * live
    return adv


def policy_loss(log_probs: torch.Tensor, adv: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
    """REINFORCE with baseline (eq. 15): -mean over live entries of log pi(a) * A."""
    _check_same_shape(log_probs=log_probs, adv=adv, alive=alive)
    return -masked_mean(log_probs * adv.detach(), alive)


def value_loss(values: torch.Tensor, returns: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
    """Baseline regression: mean over live entries of 0.5 * (V - R)^2."""
    _check_same_shape(values=values, returns=returns, alive=alive)
    return masked_mean(0.5 * (values - returns.detach()) ** 2, alive)
