"""K models of one agent type as one model: several seeds trained in one process.

Small models on a CPU spend most of a step on per-operation overhead, not on
arithmetic (a profile of a grid-junction update: matrix kernels ~35 % of the
time). Stacking the K seeds' weights into [K, ...] tensors runs one operation
where K solo models run K, each on K times the data.

:func:`stack_agents` copies the first model and replaces each of its layers
(``nn.Linear``, ``nn.LSTMCell``) by a stacked one holding the K models' weights
under the same parameter names. The copy keeps the agent's own ``forward`` and
``communicate``: inputs come with the K seeds' envs one after the other along
the env axis ([K*B, N, ...]), communication only ever mixes slots of one env,
and a stacked layer applies seed k's weights to seed k's rows. So a new agent
stacks with no code of its own as long as its parameters live in those layers.

The stacked layers use the same kernels, in the same order, as the layers they
replace (``baddbmm`` slices are the ``addmm`` of one seed on this CPU; the
LSTM cell is ATen's CPU cell written out), so seed k's numbers are those of
its solo model: tests compare a stacked run with the solo runs bit for bit.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from torch import nn

from imanet_sumo.agents.base import BaseAgent


def _rows_of(x: torch.Tensor, k: int) -> torch.Tensor:
    """[K*M..., F] -> [K, M, F]: each seed's rows, seeds one after another."""
    return x.reshape(k, -1, x.shape[-1])


def _linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """Seed k's ``x[k] @ weight[k].T + bias[k]`` for every k: x [K, M, in] -> [K, M, out]."""
    if bias is None:
        return torch.bmm(x, weight.transpose(1, 2))
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))


class StackedLinear(nn.Module):
    """K ``nn.Linear`` layers of one shape; input [K*M..., in] with seed k's rows in block k."""

    def __init__(self, layers: list[nn.Linear]):
        super().__init__()
        self.k = len(layers)
        self.weight = nn.Parameter(torch.stack([layer.weight.detach() for layer in layers]))
        has_bias = layers[0].bias is not None
        self.bias = nn.Parameter(torch.stack([layer.bias.detach() for layer in layers])) if has_bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows = _rows_of(x, self.k)
        if self.weight.shape[1] == 1:
            # A one-output layer (the value head) is a matrix-vector product, for which
            # the solo layer's kernel differs from a batched one; one call per seed keeps its numbers.
            bias = [None] * self.k if self.bias is None else self.bias
            out = torch.stack([nn.functional.linear(rows[k], self.weight[k], bias[k]) for k in range(self.k)])
        else:
            out = _linear(rows, self.weight, self.bias)
        return out.reshape(*x.shape[:-1], out.shape[-1])


class StackedLSTMCell(nn.Module):
    """K ``nn.LSTMCell`` layers of one shape, computed as ATen's CPU cell does.

    gates = (h W_hh^T + b_hh) + (x W_ih^T + b_ih); i, f, g, o = the four quarters;
    c' = sigmoid(f) * c + sigmoid(i) * tanh(g); h' = sigmoid(o) * tanh(c').
    """

    def __init__(self, cells: list[nn.LSTMCell]):
        super().__init__()
        self.k = len(cells)
        if any(cell.bias_ih is None for cell in cells):
            raise TypeError("stacking an nn.LSTMCell without biases is not supported")
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            setattr(self, name, nn.Parameter(torch.stack([getattr(cell, name).detach() for cell in cells])))

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state
        k = self.k
        gates = _linear(_rows_of(h, k), self.weight_hh, self.bias_hh).add_(
            _linear(_rows_of(x, k), self.weight_ih, self.bias_ih))
        gates = gates.reshape(h.shape[0], -1)
        in_gate, forget_gate, cell_gate, out_gate = gates.unsafe_chunk(4, 1)
        c_next = (forget_gate.sigmoid() * c).add_(in_gate.sigmoid() * cell_gate.tanh())
        return out_gate.sigmoid() * c_next.tanh(), c_next


_STACKED = {nn.Linear: StackedLinear, nn.LSTMCell: StackedLSTMCell}


def stack_agents(models: list[BaseAgent]) -> BaseAgent:
    """One model that runs ``models`` (same class and sizes) side by side; see the module docstring.

    The result's parameters are new leaves holding copies of the models'
    weights; :func:`member_state` gives seed k's back in the solo format. One
    model is returned as it is.

    Raises:
        ValueError: the models differ in class or configuration.
        TypeError: a parameter lives outside ``nn.Linear`` and ``nn.LSTMCell``.
    """
    if len(models) == 1:
        return models[0]
    first = models[0]
    for other in models[1:]:
        if type(other) is not type(first) or other.model_config() != first.model_config() or \
                (other.obs_dim, other.n_actions) != (first.obs_dim, first.n_actions):
            raise ValueError("only models of one agent and one configuration can be stacked")
    stacked = copy.deepcopy(first)
    for name, module in list(first.named_modules()):
        kind = _STACKED.get(type(module))
        if kind is None:
            if any(True for _ in module.parameters(recurse=False)):
                raise TypeError(f"{type(first).__name__}.{name} ({type(module).__name__}) holds parameters that "
                                "cannot be stacked: put them in nn.Linear or nn.LSTMCell layers")
            continue
        parent_name, _, attr = name.rpartition(".")
        parent = stacked.get_submodule(parent_name) if parent_name else stacked
        parent._modules[attr] = kind([m.get_submodule(name) for m in models])  # same key, same order
    stacked.num_stacked = len(models)
    return stacked


def num_stacked(model: nn.Module) -> int:
    """K, the number of models that ``model`` runs side by side (1 for a plain model)."""
    return int(getattr(model, "num_stacked", 1))


def member_state(model: nn.Module, k: int) -> dict[str, torch.Tensor]:
    """Seed k's weights as the ``state_dict`` of its solo model, on the CPU."""
    if num_stacked(model) == 1:
        return {name: value.detach().to("cpu", copy=True) for name, value in model.state_dict().items()}
    return {name: value[k].detach().to("cpu", copy=True) for name, value in model.state_dict().items()}


def load_member_states(model: nn.Module, states: list[dict[str, torch.Tensor]]) -> None:
    """Put K solo state dicts into a stacked model (raises as ``load_state_dict`` does)."""
    if num_stacked(model) == 1:
        model.load_state_dict(states[0])
        return
    keys = list(model.state_dict())
    for state in states:
        if sorted(state) != sorted(keys):
            missing, extra = sorted(set(keys) - set(state)), sorted(set(state) - set(keys))
            raise RuntimeError(f"state dict does not fit: missing {missing}, unexpected {extra}")
    model.load_state_dict({key: torch.stack([state[key] for state in states]) for key in keys})


def member_optimizer_state(optimizer: torch.optim.Optimizer, model: nn.Module, k: int) -> dict[str, Any]:
    """Seed k's part of an optimizer over ``model.parameters()``, as its solo optimizer's ``state_dict``.

    Per-parameter tensors of the stacked shape are sliced; anything else (the
    step count) is the same for every seed and copied.
    """
    full = optimizer.state_dict()
    stacked = num_stacked(model) > 1
    shapes = [p.shape for p in model.parameters()]

    def part(index: int, value: Any) -> Any:
        if not torch.is_tensor(value):
            return copy.deepcopy(value)
        if stacked and value.shape == shapes[index]:
            value = value[k]
        return value.detach().to("cpu", copy=True)

    state = {index: {key: part(index, value) for key, value in per_param.items()}
             for index, per_param in full["state"].items()}
    return {"state": state, "param_groups": copy.deepcopy(full["param_groups"])}


def load_member_optimizer_states(optimizer: torch.optim.Optimizer, model: nn.Module, states: list[dict]) -> None:
    """Put K solo optimizer state dicts into the optimizer of a stacked model."""
    if num_stacked(model) == 1:
        optimizer.load_state_dict(states[0])
        return
    first = states[0]
    shapes = [p.shape[1:] for p in model.parameters()]
    merged: dict[int, dict[str, Any]] = {}
    for index, per_param in first["state"].items():
        merged[index] = {}
        for key, value in per_param.items():
            if torch.is_tensor(value) and value.shape == shapes[index]:
                merged[index][key] = torch.stack([s["state"][index][key] for s in states])
            else:
                merged[index][key] = value
    optimizer.load_state_dict({"state": merged, "param_groups": first["param_groups"]})
