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

Seed k's numbers are those of its solo model, bit for bit (tests compare
stacked runs with solo runs): a stacked layer runs the K seeds as one batched
product (the LSTM cell as ATen's CPU cell written out) only where a check on
that input shape finds the batched kernels give each seed its solo numbers,
forward and backward; elsewhere (small layers, one-output layers, another
device's kernels) it makes one solo call per seed.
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
    """Seed k's ``x[k] @ weight[k].T + bias[k]`` for every k, batched: x [K, M, in] -> [K, M, out]."""
    if bias is None:
        return torch.bmm(x, weight.transpose(1, 2))
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))


def _linear_per_seed(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """The same, one solo ``F.linear`` per seed: the solo layer's own kernel."""
    biases = [None] * x.shape[0] if bias is None else bias.unbind(0)
    return torch.stack([nn.functional.linear(xk, wk, bk) for xk, wk, bk in zip(x.unbind(0), weight.unbind(0), biases)])


def _same_numbers(batched, per_seed, shapes: list[torch.Size | None], like: torch.Tensor) -> bool:
    """Whether ``batched(*args)`` equals ``per_seed(*args)`` bit for bit, outputs and gradients,
    on random arguments of ``shapes`` (None: the argument is None).

    Which kernel a product uses depends on its shapes and the machine, not on the
    numbers: one check per shape tells whether the batched path gives each seed
    its solo numbers (on this CPU it does at the default sizes, not for every
    small one). Random numbers come from a generator of their own, so torch's
    global random state is left as it was.
    """
    generator = torch.Generator().manual_seed(0)
    args = [None if shape is None else
            torch.randn(shape, generator=generator).to(like).requires_grad_() for shape in shapes]
    leaves = [a for a in args if a is not None]
    with torch.enable_grad():
        outs = [batched(*args), per_seed(*args)]
        outs = [o if isinstance(o, tuple) else (o,) for o in outs]
        upstream = [torch.randn(o.shape, generator=generator).to(like) for o in outs[0]]
        grads = [torch.autograd.grad(o, leaves, upstream) for o in outs]
    return all(torch.equal(a, b) for a, b in zip(outs[0], outs[1])) and \
        all(torch.equal(a, b) for a, b in zip(*grads))


class StackedLinear(nn.Module):
    """K ``nn.Linear`` layers of one shape; input [K*M..., in] with seed k's rows in block k.

    Runs as one batched product where that gives each seed its solo numbers
    (checked once per input shape, :func:`_same_numbers`), else one solo call
    per seed (e.g. a one-output layer such as the value head: a matrix-vector
    product, whose solo kernel differs from a batched one).
    """

    def __init__(self, layers: list[nn.Linear]):
        super().__init__()
        self.k = len(layers)
        self.weight = nn.Parameter(torch.stack([layer.weight.detach() for layer in layers]))
        has_bias = layers[0].bias is not None
        self.bias = nn.Parameter(torch.stack([layer.bias.detach() for layer in layers])) if has_bias else None
        self._batched_ok: dict[tuple, bool] = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows = _rows_of(x, self.k)
        key = (tuple(rows.shape), rows.dtype, rows.device)
        if key not in self._batched_ok:
            shapes = [rows.shape, self.weight.shape, None if self.bias is None else self.bias.shape]
            self._batched_ok[key] = _same_numbers(_linear, _linear_per_seed, shapes, rows)
        path = _linear if self._batched_ok[key] else _linear_per_seed
        out = path(rows, self.weight, self.bias)
        return out.reshape(*x.shape[:-1], out.shape[-1])


def _lstm_cell(x, h, c, weight_ih, weight_hh, bias_ih, bias_hh) -> tuple[torch.Tensor, torch.Tensor]:
    """K LSTM cells, batched, computed as ATen's CPU cell does: x [K, M, in], h, c [K, M, H].

    gates = (h W_hh^T + b_hh) + (x W_ih^T + b_ih); i, f, g, o = the four quarters;
    c' = sigmoid(f) * c + sigmoid(i) * tanh(g); h' = sigmoid(o) * tanh(c').
    """
    gates = _linear(h, weight_hh, bias_hh).add_(_linear(x, weight_ih, bias_ih))
    in_gate, forget_gate, cell_gate, out_gate = gates.unsafe_chunk(4, -1)
    c_next = (forget_gate.sigmoid() * c).add_(in_gate.sigmoid() * cell_gate.tanh())
    return out_gate.sigmoid() * c_next.tanh(), c_next


def _lstm_cell_per_seed(x, h, c, weight_ih, weight_hh, bias_ih, bias_hh) -> tuple[torch.Tensor, torch.Tensor]:
    """The same, one solo ``lstm_cell`` per seed (what ``nn.LSTMCell`` calls)."""
    out = [torch.lstm_cell(*args) for args in zip(x.unbind(0), zip(h.unbind(0), c.unbind(0)), weight_ih.unbind(0),
                                                   weight_hh.unbind(0), bias_ih.unbind(0), bias_hh.unbind(0))]
    return torch.stack([o[0] for o in out]), torch.stack([o[1] for o in out])


class StackedLSTMCell(nn.Module):
    """K ``nn.LSTMCell`` layers of one shape: batched (:func:`_lstm_cell`) where that gives each
    seed its solo numbers (checked once per input shape), else one solo cell per seed."""

    def __init__(self, cells: list[nn.LSTMCell]):
        super().__init__()
        self.k = len(cells)
        if any(cell.bias_ih is None for cell in cells):
            raise TypeError("stacking an nn.LSTMCell without biases is not supported")
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            setattr(self, name, nn.Parameter(torch.stack([getattr(cell, name).detach() for cell in cells])))
        self._batched_ok: dict[tuple, bool] = {}

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state
        rows_x, rows_h, rows_c = _rows_of(x, self.k), _rows_of(h, self.k), _rows_of(c, self.k)
        params = (self.weight_ih, self.weight_hh, self.bias_ih, self.bias_hh)
        key = (tuple(rows_x.shape), tuple(rows_h.shape), rows_x.dtype, rows_x.device)
        if key not in self._batched_ok:
            shapes = [rows_x.shape, rows_h.shape, rows_c.shape, *(p.shape for p in params)]
            self._batched_ok[key] = _same_numbers(_lstm_cell, _lstm_cell_per_seed, shapes, rows_x)
        path = _lstm_cell if self._batched_ok[key] else _lstm_cell_per_seed
        h_next, c_next = path(rows_x, rows_h, rows_c, *params)
        return h_next.reshape(h.shape), c_next.reshape(c.shape)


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
