"""The compute floor of one update: its matrix products counted from the layer shapes, and
the time of exactly those products run alone on this machine."""

from __future__ import annotations

import functools
import time
from collections import Counter

import torch

from algos.config import TD3Config
from algos.networks import memory_branch

Gemm = tuple[int, int, int]  # (M, K, N): an (M, K) @ (K, N) product, 2 M K N FLOPs


def _linear_shapes(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> list[tuple[int, int]]:
    sizes = [in_dim, *hidden, out_dim]
    return list(zip(sizes[:-1], sizes[1:]))


def _mlp_gemms(batch: int, layers: list[tuple[int, int]], forward: bool = True,
               weight_grad: bool = False, input_grad: bool = False,
               first_input_grad: bool = False) -> list[Gemm]:
    """The matrix products of one MLP pass on ``batch`` rows: the forward product of every
    layer, and in the backward pass dL/dW (weight_grad) and dL/dx (input_grad; for the first
    layer only if its input needs a gradient)."""
    gemms: list[Gemm] = []
    for i, (fan_in, fan_out) in enumerate(layers):
        if forward:
            gemms.append((batch, fan_in, fan_out))
        if weight_grad:
            gemms.append((fan_out, batch, fan_in))
        if input_grad and (i > 0 or first_input_grad):
            gemms.append((batch, fan_out, fan_in))
    return gemms


def memory_gemms(batch: int, length: int, step_dim: int, hidden: int,
                 backward: bool = False) -> list[Gemm]:
    """The matrix products of one memory branch pass (``algos.memory.MemoryEncoder``) over
    ``length`` steps, padding included: the per-step Linear and the LSTM's input and
    recurrent products (4 gates); with ``backward``, their weight and input gradients (the
    history itself needs no gradient)."""
    rows = batch * length
    gemms: list[Gemm] = [(rows, step_dim, hidden), (rows, hidden, 4 * hidden)]
    gemms += length * [(batch, hidden, 4 * hidden)]
    if backward:
        gemms += [(hidden, rows, step_dim), (4 * hidden, rows, hidden), (rows, 4 * hidden, hidden)]
        gemms += length * [(4 * hidden, batch, hidden), (batch, 4 * hidden, hidden)]
    return gemms


def update_gemms(cfg: TD3Config, obs_dim: int, act_dim: int) -> tuple[list[Gemm], list[Gemm]]:
    """The GEMMs of one critic update (every step) and of one actor update (every
    ``policy_delay`` steps), derived from the layer shapes alone."""
    b = cfg.batch_size
    branch = memory_branch(cfg, obs_dim, act_dim)
    extra = cfg.memory_hidden if branch else 0  # memory features enter each first layer

    def mem(batch: int, backward: bool = False) -> list[Gemm]:
        if branch is None:
            return []
        return memory_gemms(batch, cfg.history, *branch, backward)

    actor = _linear_shapes(obs_dim + extra, cfg.hidden, act_dim)
    critic = _linear_shapes(obs_dim + act_dim + extra, cfg.hidden, 1)
    every: list[Gemm] = []
    every += _mlp_gemms(b, actor) + mem(b)             # pi'(s') for the target
    every += 2 * (_mlp_gemms(b, critic) + mem(b))      # Q1'(s', a'), Q2'(s', a')
    every += 2 * (_mlp_gemms(b, critic, weight_grad=True, input_grad=True)  # Q1, Q2 fit
                  + mem(b, backward=True))
    actor_step: list[Gemm] = []
    actor_step += _mlp_gemms(b, actor, weight_grad=True, input_grad=True) + mem(b, True)  # pi(s)
    # Q1(s, pi): its memory branch reads a history that needs no gradient: forward only.
    q_batch = 2 * b if cfg.fork else b  # FORK stacks Q1(s, pi) and Q1(s~'', pi(s~''))
    actor_step += _mlp_gemms(q_batch, critic, input_grad=True, first_input_grad=True)
    actor_step += mem(q_batch)
    if cfg.fork:
        system = _linear_shapes(obs_dim + act_dim, cfg.system_hidden, obs_dim)
        reward = _linear_shapes(2 * obs_dim + act_dim, cfg.reward_hidden, 1)
        every += _mlp_gemms(b, system, weight_grad=True, input_grad=True)
        every += _mlp_gemms(b, reward, weight_grad=True, input_grad=True)
        actor_step += 2 * _mlp_gemms(b, system)        # s~', s~'' (constants)
        actor_step += 2 * (_mlp_gemms(b, actor, weight_grad=True, input_grad=True)  # pi(s~'), pi(s~'')
                           + mem(b, backward=True))
        actor_step += 2 * _mlp_gemms(b, reward, input_grad=True, first_input_grad=True)
    return every, actor_step


@functools.cache
def time_gemm(m: int, k: int, n: int, repeats: int = 200, rounds: int = 7) -> float:
    """Seconds of one (m, k) @ (k, n) product alone, best of ``rounds``. Cached, so every
    variant's floor uses the same timing of a shape they share."""
    a, w = torch.randn(m, k), torch.randn(k, n)
    for _ in range(20):
        torch.mm(a, w)
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeats):
            torch.mm(a, w)
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def time_gemms(gemms: list[Gemm]) -> float:
    """Seconds to run every product of ``gemms`` alone on this machine."""
    return sum(time_gemm(*shape) * count for shape, count in Counter(gemms).items())


def flops(gemms: list[Gemm]) -> int:
    return sum(2 * m * k * n for m, k, n in gemms)
