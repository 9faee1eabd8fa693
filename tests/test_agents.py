"""Agent models: shapes, dead-slot handling, CommNet averaging, IMANet attention masks."""

from __future__ import annotations

import math

import pytest
import torch

from imanet_sumo.agents import AGENTS, AgentState, build_agent, model_options
from imanet_sumo.agents.base import other_live_mask

D, A, H = 6, 3, 8


def _model(name, **kw):
    torch.manual_seed(0)
    return build_agent(name, D, A, hidden_size=H, **kw)


def _random_state(batch, n, alive):
    g = torch.Generator().manual_seed(1)
    h = torch.randn(batch, n, H, generator=g) * alive.unsqueeze(-1)
    return AgentState(h, torch.randn(batch, n, H, generator=g) * alive.unsqueeze(-1))


@pytest.mark.parametrize("name", list(AGENTS))
def test_forward_shapes_and_dead_slots_zeroed(name):
    model = _model(name)
    alive = torch.tensor([[True, True, False, True], [False, False, False, True]])
    obs = torch.randn(2, 4, D) * alive.unsqueeze(-1)
    logits, value, state, info = model(obs, _random_state(2, 4, alive), alive)
    assert logits.shape == (2, 4, A) and value.shape == (2, 4)
    assert state.h.shape == state.s.shape == (2, 4, H)
    assert torch.all(state.h[~alive] == 0) and torch.all(state.s[~alive] == 0)
    assert torch.all(state.h[alive].abs().sum(-1) > 0)
    if name == "imanet":
        assert info["attention"].shape == (2, 4, 4)
    else:
        assert info["attention"] is None


@pytest.mark.parametrize("name", list(AGENTS))
def test_permuting_agents_permutes_outputs(name):
    # One shared network, no slot-specific parameters: the model is equivariant.
    model = _model(name)
    alive = torch.tensor([[True, True, False, True, True]])
    obs = torch.randn(1, 5, D)
    state = _random_state(1, 5, alive)
    perm = torch.tensor([3, 0, 4, 2, 1])
    out = model(obs, state, alive)
    out_p = model(obs[:, perm], AgentState(state.h[:, perm], state.s[:, perm]), alive[:, perm])
    assert torch.allclose(out[0][:, perm], out_p[0], atol=1e-6)
    assert torch.allclose(out[1][:, perm], out_p[1], atol=1e-6)


@pytest.mark.parametrize("name", ["commnet", "imanet"])
def test_dead_slot_content_never_reaches_live_agents(name):
    model = _model(name)
    alive = torch.tensor([[True, True, False]])
    obs = torch.randn(1, 3, D)
    state = _random_state(1, 3, torch.ones(1, 3, dtype=torch.bool))  # garbage in the dead slot
    base = model(obs, state, alive)[0]
    obs2, h2 = obs.clone(), state.h.clone()
    obs2[0, 2] += 5.0
    h2[0, 2] += 5.0
    other = model(obs2, AgentState(h2, state.s), alive)[0]
    assert torch.allclose(base[0, :2], other[0, :2])


@pytest.mark.parametrize("name", ["commnet", "imanet"])
def test_communication_changes_what_an_agent_does(name):
    # The other live agent's hidden state must matter (else there is no channel).
    model = _model(name)
    alive = torch.ones(1, 2, dtype=torch.bool)
    obs = torch.randn(1, 2, D)
    state = _random_state(1, 2, alive)
    h2 = state.h.clone()
    h2[0, 1] = -h2[0, 1] * 3.0
    a = model(obs, state, alive)[0][0, 0]
    b = model(obs, AgentState(h2, state.s), alive)[0][0, 0]
    assert not torch.allclose(a, b)


def test_comm_mask_excludes_self_and_dead():
    alive = torch.tensor([[True, False, True]])
    want = torch.tensor([[[False, False, True], [False, False, False], [True, False, False]]])
    assert torch.equal(other_live_mask(alive), want)


def test_commnet_message_is_mean_of_other_live_hidden_states():
    model = _model("commnet")
    with torch.no_grad():
        model.comm_map.weight.copy_(torch.eye(H))
    alive = torch.tensor([[True, True, True, False], [True, False, False, False]])
    h = torch.randn(2, 4, H)
    comm, att = model.communicate(h, alive)
    assert att is None
    assert torch.allclose(comm[0, 0], (h[0, 1] + h[0, 2]) / 2)
    assert torch.allclose(comm[0, 2], (h[0, 0] + h[0, 1]) / 2)
    assert torch.all(comm[1, 0] == 0)  # alone: hears nothing


def test_imanet_attention_matches_softmax_of_inner_products():
    model = _model("imanet")
    alive = torch.tensor([[True, True, True, False]])
    h = torch.randn(1, 4, H)
    w = model.attention_weights(h, alive)
    scores = torch.tensor([h[0, 0] @ h[0, 1], h[0, 0] @ h[0, 2]])
    assert torch.allclose(w[0, 0, 1:3], torch.softmax(scores, 0), atol=1e-6)
    comm, att = model.communicate(h, alive)
    assert torch.equal(att, w)
    assert torch.allclose(comm[0, 0], w[0, 0, 1] * h[0, 1] + w[0, 0, 2] * h[0, 2], atol=1e-6)


def test_imanet_attention_masks_sums_and_lone_agent():
    model = _model("imanet")
    alive = torch.tensor([[True, False, True, True, False], [False, True, False, False, False]])
    h = torch.randn(2, 5, H) * 10  # large scores: masking must still hold exactly
    w = model.attention_weights(h, alive)
    mask = other_live_mask(alive)
    assert torch.all(w[~mask] == 0)  # self, dead speakers and dead listeners get 0
    assert torch.all(torch.diagonal(w, dim1=1, dim2=2) == 0)
    sums = w.sum(-1)
    assert torch.allclose(sums[0, [0, 2, 3]], torch.ones(3))
    assert torch.all(sums[1] == 0)  # the lone agent of env 1 listens to nobody
    comm, _ = model.communicate(h, alive)
    assert torch.all(comm[1, 1] == 0)


def test_imanet_lone_agent_gradients_are_finite():
    model = _model("imanet")
    alive = torch.tensor([[True, False, False], [False, False, False]])
    obs = torch.randn(2, 3, D)
    logits, value, _, _ = model(obs, _random_state(2, 3, alive), alive)
    (logits.sum() + value.sum()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_scale_scores_divides_by_sqrt_hidden_size():
    plain, scaled = _model("imanet"), _model("imanet", scale_scores=True)
    alive = torch.ones(1, 3, dtype=torch.bool)
    h = torch.randn(1, 3, H)
    w_scaled = scaled.attention_weights(h, alive)
    w_manual = plain.attention_weights(h / math.sqrt(math.sqrt(H)), alive)  # <h/c, h/c> = <h,h>/c^2
    assert torch.allclose(w_scaled, w_manual, atol=1e-6)
    assert not torch.allclose(w_scaled, plain.attention_weights(h, alive))


def test_registry_errors_and_options():
    with pytest.raises(ValueError, match="'dqn'.*nc, commnet, imanet"):
        build_agent("dqn", D, A)
    with pytest.raises(ValueError, match="scale_scores"):
        build_agent("nc", D, A, scale_scores=True)
    with pytest.raises(ValueError, match="hidden_size=0"):
        build_agent("nc", D, A, hidden_size=0)
    assert model_options("imanet") == {"hidden_size": 128, "scale_scores": False}
    model = _model("imanet")
    with pytest.raises(ValueError, match="observation size 7"):
        model(torch.zeros(1, 2, 7), model.initial_state(1, 2), torch.ones(1, 2, dtype=torch.bool))
