"""Networks of the TD3 family and their initialisation schemes.

All networks are plain ReLU MLPs. Inputs that the paper writes as several arguments
(Q(s, a), F(s, a), R(s, a, s')) arrive here already concatenated: the replay buffer stores
each transition as one row ``[s | a | s' | r | not_done]``, so ``row[:, :obs+act]`` is (s, a)
and ``row[:, :2*obs+act]`` is (s, a, s') without a copy (see ``algos.replay``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from algos.config import TD3Config
from algos.memory import History, MemoryEncoder

XAVIER_BIAS = 0.001  # eq. 10 of the study: Xavier-uniform weights, every bias 0.001
ORTHOGONAL_HIDDEN_GAIN = math.sqrt(2.0)  # torch.nn.init.calculate_gain("relu")
ORTHOGONAL_OUTPUT_GAIN = 1.0


class MLP(nn.Module):
    """``in_dim -> hidden[0] -> ... -> out_dim`` with ReLU between layers, none at the end."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int) -> None:
        super().__init__()
        sizes = [in_dim, *hidden, out_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: torch.Tensor, memory: History | None = None) -> torch.Tensor:
        if memory is not None:
            raise ValueError("a feed-forward network was given a history; build it with memory")
        *hidden, last = self.layers
        for layer in hidden:
            x = layer(x).relu_()  # in place: Linear's backward does not need its output
        return last(x)


class MemoryMLP(nn.Module):
    """LSTM-TD3's network: the memory branch's features of the history, concatenated with
    the current input (s for the actor, (s, a) for a critic), into the usual MLP."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, step_dim: int,
                 memory_hidden: int) -> None:
        super().__init__()
        # Registered before the MLP so that its last Linear stays the output layer (init).
        self.memory = MemoryEncoder(step_dim, memory_hidden)
        self.net = MLP(in_dim + memory_hidden, hidden, out_dim)

    def forward(self, x: torch.Tensor, memory: History | None = None) -> torch.Tensor:
        if memory is None:
            raise ValueError("a memory network needs the history of its input")
        return self.net(torch.cat([x, self.memory(memory)], 1))


def make_mlp(in_dim: int, hidden: Sequence[int], out_dim: int,
             memory: tuple[int, int] | None = None) -> nn.Module:
    """An MLP, or with ``memory = (step_dim, memory_hidden)`` a :class:`MemoryMLP`."""
    if memory is None:
        return MLP(in_dim, hidden, out_dim)
    return MemoryMLP(in_dim, hidden, out_dim, *memory)


class Actor(nn.Module):
    """pi(s): a tanh-squashed MLP scaled to the env's action box (with ``memory``, pi(s, h)
    reading the history h too)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int],
                 action_low: torch.Tensor, action_high: torch.Tensor,
                 memory: tuple[int, int] | None = None) -> None:
        super().__init__()
        self.net = make_mlp(obs_dim, hidden, act_dim, memory)
        self.uses_memory = memory is not None
        self.register_buffer("action_scale", (action_high - action_low) / 2)
        self.register_buffer("action_center", (action_high + action_low) / 2)

    def forward(self, obs: torch.Tensor, memory: History | None = None) -> torch.Tensor:
        return torch.addcmul(self.action_center, self.action_scale,
                             torch.tanh(self.net(obs, memory)))


def memory_branch(cfg: TD3Config, obs_dim: int, act_dim: int) -> tuple[int, int] | None:
    """The memory branch ``cfg`` asks for, as ``(step_dim, memory_hidden)`` for
    :func:`make_mlp`; None without memory. History length 0 builds no branch: the agent is
    then the feed-forward one."""
    if cfg.memory != "lstm" or cfg.history == 0:
        return None
    return obs_dim + act_dim, cfg.memory_hidden


def build_actor(cfg: TD3Config, obs_dim: int, act_dim: int, action_low,
                action_high) -> Actor:
    """The untrained actor ``cfg`` describes (hidden sizes, memory branch) for an env with
    these sizes and action bounds, on the CPU."""
    low, high = (torch.as_tensor(np.asarray(b, dtype=np.float32)) for b in (action_low, action_high))
    return Actor(obs_dim, act_dim, cfg.hidden, low, high, memory_branch(cfg, obs_dim, act_dim))


def init_weights(module: nn.Module, scheme: str) -> None:
    """Initialise every Linear layer of ``module`` in place.

    - ``xavier``: Xavier-uniform weights, U(-b, b) with b = sqrt(6 / (fan_in + fan_out)),
      biases 0.001 (eq. 10 of the study; the FORK authors' system network uses the same).
    - ``orthogonal``: orthogonal weights with gain sqrt(2) (ReLU) on hidden layers and 1 on
      the output layer, zero biases.
    - ``default``: PyTorch's own Linear initialisation (Kaiming-uniform, a = sqrt(5)).

    An LSTM of the memory branch keeps PyTorch's initialisation under every scheme (the
    schemes above are defined for Linear layers; LSTM-TD3 did the same).
    """
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    if scheme == "default":
        return
    for i, layer in enumerate(linears):
        if scheme == "xavier":
            nn.init.xavier_uniform_(layer.weight)
            nn.init.constant_(layer.bias, XAVIER_BIAS)
        elif scheme == "orthogonal":
            gain = ORTHOGONAL_OUTPUT_GAIN if i == len(linears) - 1 else ORTHOGONAL_HIDDEN_GAIN
            nn.init.orthogonal_(layer.weight, gain=gain)
            nn.init.zeros_(layer.bias)
        else:
            raise ValueError(f"unknown init {scheme!r}; valid: xavier, orthogonal, default")
