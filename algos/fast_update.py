"""The fast path's machinery: how ``algos.agent.TD3Agent.update`` gets its speed.

None of this changes the maths. ``algos.reference.ReferenceTD3`` is the same update written
the plain way (one call per network, one unfused Adam per network, every parameter
requiring grad), and ``tests/test_reference_update.py`` checks that both give the same
losses, gradients and weights. ``make bench`` measures what each trick buys.
"""

from __future__ import annotations

import torch
from torch import nn

from algos.memory import History


def fused_adam(params, lr: float, device: torch.device) -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel, where the device has one."""
    # Fused Adam is about 2.7x faster than foreach on these shapes (measured by make bench).
    return torch.optim.Adam(params, lr=lr, fused=True if device.type in ("cpu", "cuda") else None)


def parameters_of(*nets: nn.Module) -> list[torch.Tensor]:
    """Every parameter of ``nets`` in one flat list: one fused Polyak update over all of
    them (``algos.losses.polyak_update``) instead of one per network."""
    return [p for net in nets for p in net.parameters()]


class NoWeightGrad:
    """Context in which ``modules`` pass gradients to their inputs but compute none for their
    own weights (the actor step needs dQ/da, not dQ/dtheta)."""

    def __init__(self, *modules: nn.Module) -> None:
        self.params = parameters_of(*modules)

    def __enter__(self) -> None:
        for p in self.params:
            p.requires_grad_(False)

    def __exit__(self, *exc) -> None:
        for p in self.params:
            p.requires_grad_(True)


def in_one_call(net: nn.Module, first: tuple[torch.Tensor, History | None],
                second: tuple[torch.Tensor, History | None]) -> tuple[torch.Tensor, torch.Tensor]:
    """``net`` on two batches, each ``(input, history or None)``, as one call on their
    stacked rows: fewer, larger matrix products than two calls."""
    (x1, h1), (x2, h2) = first, second
    out = net(torch.cat([x1, x2], 0), None if h1 is None else History.cat([h1, h2]))
    n = x1.shape[0]
    return out[:n], out[n:]


def minimise(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """One gradient step of ``optimizer`` on ``loss``. For the critics and FORK's models
    ``loss`` is the sum of their independent losses: each network's gradient is that of its
    own loss, and Adam is per parameter, so one backward and one step over all of them are
    the same maths as one optimizer per network, with a third of the per-call overhead."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
