"""Agent models: shapes, dead-slot handling, CommNet averaging, IMANet attention masks."""

from __future__ import annotations

import math

import pytest
import torch

from imanet_sumo.agents import AGENTS, AgentState, build_agent, check_model_options, model_options
from imanet_sumo.agents.base import other_live_mask

D, A, H = 6, 3, 8


def _model(name, **kw):
    torch.manual_seed(0)
    return build_agent(name, D, A, hidden_size=H, **kw)


def _random_state(batch, n, alive, gate=None):
    g = torch.Generator().manual_seed(1)
    h = torch.randn(batch, n, H, generator=g) * alive.unsqueeze(-1)
    # every agent speaks, so that IC3Net's channel is open in the tests of communication
    return AgentState(h, torch.randn(batch, n, H, generator=g) * alive.unsqueeze(-1),
                      torch.ones(batch, n) if gate is None else gate)


@pytest.mark.parametrize("name", list(AGENTS))
def test_forward_shapes_and_dead_slots_zeroed(name):
    model = _model(name)
    alive = torch.tensor([[True, True, False, True], [False, False, False, True]])
    obs = torch.randn(2, 4, D) * alive.unsqueeze(-1)
    logits, value, state, info = model(obs, _random_state(2, 4, alive), alive)
    # IC3Net draws an action and a gate together: 2A logits, the env gets the action.
    choices = 2 * A if name == "ic3net" else A
    assert logits.shape == (2, 4, choices) and value.shape == (2, 4)
    drawn = torch.arange(2 * 4).view(2, 4) % choices
    assert torch.equal(model.env_actions(drawn), drawn // 2 if name == "ic3net" else drawn)
    assert state.h.shape == state.s.shape == (2, 4, H)
    assert torch.all(state.h[~alive] == 0) and torch.all(state.s[~alive] == 0)
    assert torch.all(state.h[alive].abs().sum(-1) > 0)
    if model.has_attention:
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
    out_p = model(obs[:, perm], AgentState(state.h[:, perm], state.s[:, perm], state.gate[:, perm]), alive[:, perm])
    assert torch.allclose(out[0][:, perm], out_p[0], atol=1e-6)
    assert torch.allclose(out[1][:, perm], out_p[1], atol=1e-6)


COMMUNICATING = [name for name in AGENTS if name != "nc"]


@pytest.mark.parametrize("name", COMMUNICATING)
def test_dead_slot_content_never_reaches_live_agents(name):
    model = _model(name)
    alive = torch.tensor([[True, True, False]])
    obs = torch.randn(1, 3, D)
    state = _random_state(1, 3, torch.ones(1, 3, dtype=torch.bool))  # garbage in the dead slot
    base = model(obs, state, alive)[0]
    obs2, h2 = obs.clone(), state.h.clone()
    obs2[0, 2] += 5.0
    h2[0, 2] += 5.0
    other = model(obs2, state._replace(h=h2), alive)[0]
    assert torch.allclose(base[0, :2], other[0, :2])


@pytest.mark.parametrize("name", COMMUNICATING)
def test_communication_changes_what_an_agent_does(name):
    # The other live agent's hidden state must matter (else there is no channel).
    model = _model(name)
    alive = torch.ones(1, 2, dtype=torch.bool)
    obs = torch.randn(1, 2, D)
    state = _random_state(1, 2, alive)
    h2 = state.h.clone()
    h2[0, 1] = -h2[0, 1] * 3.0
    a = model(obs, state, alive)[0][0, 0]
    b = model(obs, state._replace(h=h2), alive)[0][0, 0]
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
    assert model_options("imanet") == {"hidden_size": 128, "scale_scores": False, "attention": "dot", "comm_rounds": 1}
    assert model_options("tarmac") == {"hidden_size": 128, "comm_rounds": 1, "key_size": 16, "value_size": 32}
    for bad, match in (({"comm_rounds": 0}, "comm_rounds=0"), ({"key_size": True}, "key_size=True")):
        with pytest.raises(ValueError, match=match):
            build_agent("tarmac", D, A, **bad)
    with pytest.raises(ValueError, match="attention='soft'.*dot, uniform, qk"):
        build_agent("imanet", D, A, attention="soft")
    # the same checks without building weights (what a command runs before it starts SUMO)
    for name, bad, match in (("nc", {"hidden_size": 0}, "hidden_size=0"), ("tarmac", {"comm_rounds": 0}, "comm_rounds=0"),
                             ("imanet", {"attention": "soft"}, "attention='soft'"), ("nc", {"key_size": 4}, "key_size")):
        with pytest.raises(ValueError, match=match):
            check_model_options(name, **bad)
    rng = torch.get_rng_state()
    for name in AGENTS:
        check_model_options(name, hidden_size=1 << 20)  # on meta: not the terabytes of weights it stands for
    assert torch.equal(torch.get_rng_state(), rng)  # a later build's weights are those it would have had
    check_model_options("imanet", attention="qk")  # its maps start as the identity: copied on meta too
    model = _model("imanet")
    with pytest.raises(ValueError, match="observation size 7"):
        model(torch.zeros(1, 2, 7), model.initial_state(1, 2), torch.ones(1, 2, dtype=torch.bool))


# ------------------------------------------------------------ IC3Net and TarMAC


def test_ic3net_gate_silences_an_agent_and_is_drawn_with_the_action():
    model = _model("ic3net")
    alive = torch.ones(1, 2, dtype=torch.bool)
    obs = torch.randn(1, 2, D)
    silent = _random_state(1, 2, alive, gate=torch.tensor([[1.0, 0.0]]))
    h2 = silent.h.clone()
    h2[0, 1] *= -3.0  # agent 1 is silent: agent 0 cannot hear the change
    assert torch.allclose(model(obs, silent, alive)[0][0, 0], model(obs, silent._replace(h=h2), alive)[0][0, 0])
    speaking = silent._replace(gate=torch.ones(1, 2))
    assert not torch.allclose(model(obs, speaking, alive)[0][0, 0],
                              model(obs, speaking._replace(h=h2), alive)[0][0, 0])
    # log p(a, g) = log pi(a) + log sigma(g): the pair's softmax factorises
    logits, _, state, _ = model(obs, speaking, alive)
    h = state.h
    joint = torch.log_softmax(logits, -1).view(1, 2, A, 2)
    want = torch.log_softmax(model.policy_head(h), -1).unsqueeze(-1) + torch.log_softmax(model.gate_head(h), -1).unsqueeze(-2)
    assert torch.allclose(joint, want, atol=1e-6)
    drawn = torch.tensor([[2 * 1 + 1, 2 * 2 + 0]])
    assert torch.equal(model.env_actions(drawn), torch.tensor([[1, 2]]))
    assert torch.equal(model.after_actions(state, drawn).gate, torch.tensor([[1.0, 0.0]]))
    assert torch.equal(model.initial_state(3, 2).gate, torch.zeros(3, 2))


def test_tarmac_attention_is_a_softmax_of_signatures_over_the_other_live_agents():
    model = _model("tarmac")
    alive = torch.tensor([[True, True, False, True], [True, False, False, False]])
    h = torch.randn(2, 4, H)
    comm, weights = model.communicate(h, alive)
    assert comm.shape == (2, 4, 32)
    scores = model.query(h[0]) @ model.key(h[0]).T / math.sqrt(16)
    live = [0, 1, 3]
    want = torch.softmax(scores[0, [1, 3]], -1)
    assert torch.allclose(weights[0, 0, [1, 3]], want, atol=1e-6) and weights[0, 0, [0, 2]].abs().sum() == 0
    assert torch.allclose(weights[0, live].sum(-1), torch.ones(3)) and weights[0, 2].abs().sum() == 0
    assert weights[1].abs().sum() == 0 and comm[1].abs().sum() == 0  # a lone agent hears nothing
    assert torch.allclose(comm[0, 0], want @ model.value(h[0])[[1, 3]], atol=1e-6)


@pytest.mark.parametrize("name", ["imanet", "commnet", "ic3net", "tarmac"])
def test_a_second_round_hears_the_first_rounds_states(name):
    one, two = _model(name), _model(name, comm_rounds=2)
    two.load_state_dict(one.state_dict())  # no weights of its own: the same model, run twice a step
    alive = torch.tensor([[True, True, False, True]])
    gate = torch.tensor([[1.0, 0.0, 0.0, 1.0]])  # IC3Net: agent 1 silent, in both rounds
    obs, state = torch.randn(1, 4, D), _random_state(1, 4, alive, gate)
    out_one, out_two = one(obs, state, alive), two(obs, state, alive)
    # round 2 = round 1 applied again to round 1's states (IC3Net: under the same gates)
    again = one(obs, out_one[2]._replace(gate=gate), alive)
    for got, want in zip(out_two[:2], again[:2]):
        assert torch.allclose(got, want, atol=1e-6)
    assert not torch.allclose(out_one[0], out_two[0])
    assert out_two[2].h[0, 2].abs().sum() == 0  # a dead slot stays empty through both rounds
    if name == "ic3net":  # the silent agent is not heard in either round
        assert not torch.allclose(two(obs, _random_state(1, 4, alive), alive)[0], out_two[0])
    assert two.model_config()["comm_rounds"] == 2
    assert ("comm_rounds" in one.model_config()) == (name == "tarmac")  # 1 round: configs as before the option


def test_comm_rounds_is_an_option_of_the_agents_that_communicate():
    assert {name for name in AGENTS if "comm_rounds" in model_options(name)} == {"imanet", "commnet", "ic3net", "tarmac"}
    with pytest.raises(ValueError, match="unknown option.*comm_rounds"):
        build_agent("nc", D, A, comm_rounds=2)  # nothing to say, so no rounds
    for bad in (0, True, 1.5):
        with pytest.raises(ValueError, match=f"comm_rounds={bad!r}: must be an integer >= 1"):
            build_agent("commnet", D, A, comm_rounds=bad)


def test_imanet_ablations_uniform_weights_and_qk_starting_as_the_paper():
    alive = torch.tensor([[True, True, False, True]])
    h = torch.randn(1, 4, H)
    uniform = _model("imanet", attention="uniform")
    w = uniform.attention_weights(h, alive)
    assert torch.allclose(w[0, 0], torch.tensor([0.0, 0.5, 0.0, 0.5])) and w[0, 2].abs().sum() == 0
    dot, qk = _model("imanet"), _model("imanet", attention="qk")
    qk.load_state_dict({**qk.state_dict(), **dot.state_dict()})
    assert torch.allclose(dot.attention_weights(h, alive), qk.attention_weights(h, alive), atol=1e-6)
    assert dot.model_config() == {"hidden_size": H, "scale_scores": False}  # the paper's model: config as before
    assert qk.model_config()["attention"] == "qk" and len(list(qk.parameters())) == len(list(dot.parameters())) + 2
