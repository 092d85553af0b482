"""Memory for LSTM-TD3 (Meng et al. 2021, "Memory-based Deep Reinforcement Learning for
POMDPs"): a short history of past (observation, action) pairs and the LSTM branch that
reads it.

A history of observation s_t holds the up to ``L`` pairs *before* it in the same episode,
(s_{t-n}, a_{t-n}), ..., (s_{t-1}, a_{t-1}) with n = min(L, t), never s_t itself and never
a step of another episode. It is stored left-aligned: the n real steps first, oldest
first, then L - n zero rows, with the true length n beside it. The LSTM reads all L rows,
and its output is taken at step n - 1; the LSTM is causal, so that output never depends on
the padding. An empty history (n = 0, the first step of an episode) gives zero features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn


@dataclass(frozen=True)
class History:
    """A batch of histories: ``steps`` (B, L, obs+act), left-aligned and zero-padded, and
    ``length`` (B,) int64, the number of real steps of each."""

    steps: torch.Tensor
    length: torch.Tensor

    @staticmethod
    def cat(histories: list[History]) -> History:
        """Histories of stacked batches, in the order given (as ``torch.cat(dim=0)``)."""
        return History(torch.cat([h.steps for h in histories], 0),
                       torch.cat([h.length for h in histories], 0))

    def advance(self, obs: torch.Tensor, action: torch.Tensor) -> History:
        """The history of the state that follows ``obs`` when ``action`` is taken: this
        history with (obs, action) appended, the oldest step dropped once it is full.

        FORK's look-ahead gives its predicted states s~' = F(s, pi(s)) this history: the
        real history of s advanced by (s, pi(s)), and s~'' the one of s~' advanced by
        (s~', pi(s~')). The appended pair is a constant (detached), like the predicted
        states themselves."""
        steps, length = self.steps, self.length
        big = steps.shape[1]
        if big == 0:
            return self
        new = torch.cat([obs, action], 1).detach().unsqueeze(1)  # (B, 1, obs+act)
        extended = torch.cat([steps, torch.zeros_like(new)], 1)  # (B, L+1, d)
        full = length >= big
        # Not full: write the pair at position `length`. Full: shift left by one, write last.
        position = torch.where(full, torch.full_like(length, big), length)
        index = torch.arange(big + 1, device=steps.device).unsqueeze(0)
        extended = torch.where((index == position.unsqueeze(1)).unsqueeze(2), new, extended)
        shifted = torch.where(full.view(-1, 1, 1), extended[:, 1:], extended[:, :big])
        return History(shifted, torch.clamp(length + 1, max=big))


class HistoryWindow:
    """The current episode's recent (obs, action) pairs while acting (training and
    evaluation): ``reset()`` at every episode start, ``push()`` after every env step."""

    def __init__(self, obs_dim: int, act_dim: int, length: int) -> None:
        self.length = length
        self.steps = np.zeros((length, obs_dim + act_dim), dtype=np.float32)
        self.filled = 0
        self.obs_dim = obs_dim

    def reset(self) -> None:
        self.steps[:] = 0.0
        self.filled = 0

    def push(self, obs: np.ndarray, action: np.ndarray) -> None:
        if self.length == 0:
            return
        if self.filled == self.length:
            self.steps[:-1] = self.steps[1:]
            row = self.length - 1
        else:
            row = self.filled
            self.filled += 1
        self.steps[row, :self.obs_dim] = obs
        self.steps[row, self.obs_dim:] = action

    def as_history(self, device: torch.device) -> History:
        """A batch of one, in the layout the networks read."""
        return History(torch.from_numpy(self.steps.copy()).to(device).unsqueeze(0),
                       torch.tensor([self.filled], dtype=torch.int64, device=device))


class MemoryEncoder(nn.Module):
    """LSTM-TD3's memory branch: Linear + ReLU on each past (s, a), an LSTM over the
    history, and its hidden state at the last real step (zeros for an empty history)."""

    def __init__(self, step_dim: int, hidden: int) -> None:
        super().__init__()
        self.pre = nn.Linear(step_dim, hidden)
        self.lstm = nn.LSTM(hidden, hidden, batch_first=True)

    def forward(self, history: History) -> torch.Tensor:
        outputs, _ = self.lstm(self.pre(history.steps).relu())  # (B, L, H), causal
        last = (history.length - 1).clamp(min=0)
        picked = outputs.gather(1, last.view(-1, 1, 1).expand(-1, 1, outputs.shape[2])).squeeze(1)
        return picked * (history.length > 0).unsqueeze(1).to(picked.dtype)
