"""Returns, advantages and masked losses on hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from imanet_sumo import returns as R


def _t(values):
    return torch.tensor(values, dtype=torch.float32)


def test_discounted_returns_with_gamma_and_alive_cut():
    # T=3, B=1, N=2. Slot 1 dies at t=1 and a new agent holds it at t=2.
    rewards = _t([[[1.0, 1.0]], [[2.0, 5.0]], [[3.0, 4.0]]])
    alive = torch.tensor([[[True, True]], [[True, False]], [[True, True]]])
    got = R.discounted_returns(rewards, alive, gamma=0.5)
    # slot 0: 3; 2 + 0.5*3 = 3.5; 1 + 0.5*3.5 = 2.75
    # slot 1: the t=2 agent's 4 must not leak into the t=0 agent: [1, 0, 4]
    want = _t([[[2.75, 1.0]], [[3.5, 0.0]], [[3.0, 4.0]]])
    assert torch.allclose(got, want)


def test_discounted_returns_gamma_one_is_plain_sum_and_dead_reward_ignored():
    rewards = _t([[[-1.0]], [[-1.0]], [[7.0]]])
    alive = torch.tensor([[[True]], [[True]], [[False]]])
    got = R.discounted_returns(rewards, alive, gamma=1.0)
    assert got.flatten().tolist() == [-2.0, -1.0, 0.0]


def test_discounted_returns_rejects_bad_gamma_and_shapes():
    rewards, alive = torch.zeros(2, 1, 1), torch.ones(2, 1, 1, dtype=torch.bool)
    with pytest.raises(ValueError, match="gamma=1.5"):
        R.discounted_returns(rewards, alive, 1.5)
    with pytest.raises(ValueError, match="shape"):
        R.discounted_returns(rewards, torch.ones(3, 1, 1, dtype=torch.bool), 0.9)


def test_team_rewards_mean_over_live_agents_only():
    rewards = _t([[[1.0, 3.0, 100.0]], [[0.0, 0.0, 0.0]]])
    alive = torch.tensor([[[True, True, False]], [[False, False, False]]])
    got = R.team_rewards(rewards, alive)
    assert torch.allclose(got, _t([[[2.0, 2.0, 0.0]], [[0.0, 0.0, 0.0]]]))


def test_advantages_plain_and_normalised():
    returns = _t([[3.0, 1.0, 9.0]])
    values = _t([[1.0, 2.0, 0.0]]).requires_grad_()
    alive = torch.tensor([[True, True, False]])
    plain = R.advantages(returns, values, alive)
    assert plain.tolist() == [[2.0, -1.0, 0.0]]
    assert not plain.requires_grad  # the baseline gets no policy gradient
    norm = R.advantages(returns, values, alive, normalize=True)
    # live advantages 2, -1: mean 0.5, std 1.5 -> 1, -1; dead stays 0
    assert torch.allclose(norm, _t([[1.0, -1.0, 0.0]]), atol=1e-6)


def test_policy_and_value_losses_mask_dead_entries():
    logp = _t([math.log(0.5), math.log(0.25), -50.0]).requires_grad_()
    adv = _t([2.0, -4.0, 1000.0])
    alive = torch.tensor([True, True, False])
    p = R.policy_loss(logp, adv, alive)
    want = -(math.log(0.5) * 2.0 + math.log(0.25) * -4.0) / 2
    assert p.item() == pytest.approx(want, rel=1e-6)
    p.backward()
    assert logp.grad.tolist() == pytest.approx([-1.0, 2.0, 0.0])

    values = _t([1.0, 0.0, 5.0]).requires_grad_()
    v = R.value_loss(values, _t([3.0, 1.0, -5.0]), alive)
    assert v.item() == pytest.approx((0.5 * 4 + 0.5 * 1) / 2)
    v.backward()
    assert values.grad.tolist() == pytest.approx([-1.0, -0.5, 0.0])


def test_masked_mean_of_nothing_is_zero():
    assert R.masked_mean(_t([1.0, 2.0]), torch.tensor([False, False])).item() == 0.0
