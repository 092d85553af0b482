"""Throughput benchmark: ``python -m algos.bench`` (``make bench``).

For each variant on BipedalWalker-v3 at the paper's settings (batch 100, 400-300, one update
per env step, 1 torch thread), after a warm-up that fills the replay buffer:

- env steps/s of the full training loop (env step + acting + one update per step);
- ms per update: the time spent inside the updates of that same loop (so it can never exceed
  the whole step), over all of the window's updates;
- the compute floor: the FLOPs of one update counted from the layer shapes, and the time
  of exactly those matrix products run alone on this machine in the same process, plus the
  env step measured inside the same loop. ``% of floor`` = floor ms / measured ms per step.

FORK's actor terms are forced on (``fork_threshold`` = inf) so the FORK variants are timed
in their steady state, where the system model is accurate enough for them to apply.
Writes ``reports/bench/bench.json`` and ``reports/bench/README.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from algos.config import VARIANTS, TD3Config, make_config
from algos.machine import describe_machine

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


def _memory_gemms(batch: int, length: int, step_dim: int, hidden: int,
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
    memory = cfg.memory == "lstm" and cfg.history > 0
    extra = cfg.memory_hidden if memory else 0  # memory features enter each first layer

    def mem(batch: int, backward: bool = False) -> list[Gemm]:
        if not memory:
            return []
        return _memory_gemms(batch, cfg.history, obs_dim + act_dim, cfg.memory_hidden, backward)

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


MEMORY_SHARE = 3  # LSTM variants: windows of steps // 3 (they run ~5x slower)


class _TimedUpdate:
    """Wraps the trainer's update and adds up the time spent in it (and the calls)."""

    def __init__(self, update, device: str) -> None:
        self._update, self._sync = update, device == "cuda"
        self.reset()

    def reset(self) -> None:
        self.seconds, self.calls = 0.0, 0

    def __call__(self) -> None:
        t0 = time.perf_counter()
        self._update()
        if self._sync:
            torch.cuda.synchronize()
        self.seconds += time.perf_counter() - t0
        self.calls += 1


def bench_variant(variant: str, warmup: int, steps: int, device: str) -> dict:
    from algos.loop import Trainer

    if VARIANTS[variant]["memory"] != "none":  # keeps make bench under 10 minutes
        steps = max(1, steps // MEMORY_SHARE)
    cfg = make_config(variant, env="BipedalWalker-v3", steps=warmup + 2 * steps, warmup=warmup,
                      eval_every=10**9, checkpoint_every=10**9, fork_threshold=float("inf"),
                      torch_threads=1, device=device)
    trainer = Trainer(cfg, Path("/nonexistent"), show_progress=False)
    # Only the loop is timed: no evaluations, checkpoints or CSV rows.
    trainer._evaluate_and_log = lambda force_checkpoint=False: None
    trainer.episodes_log = _NullLog()
    trainer.env = timed_env = _TimedEnv(trainer.env)
    while trainer.step < warmup:  # random actions fill the buffer, no updates
        trainer._run_episode(None)
    for _ in range(50):  # allocator and optimizer state warm
        trainer._update()
    # The update is timed inside the loop, over every update of the window: the same updates
    # (same buffer, same cache state) as the whole step, so it is a part of the step's time.
    trainer._update = timed_update = _TimedUpdate(trainer._update, device)
    # Best of two windows of `steps` steps: the first can pay one-off costs.
    windows = []
    for _ in range(2):
        trainer.cfg = dataclasses.replace(cfg, steps=trainer.step + steps)
        timed_env.reset_timer()
        timed_update.reset()
        step0, t0 = trainer.step, time.perf_counter()
        while not trainer._finished():
            trainer._run_episode(None)
        windows.append((time.perf_counter() - t0, trainer.step - step0, timed_env.mean(),
                        timed_update.seconds / max(timed_update.calls, 1)))
    loop_seconds, loop_steps, env_time, update_seconds = min(windows, key=lambda w: w[0] / w[1])
    trainer.env.close()
    trainer.eval_env.close()

    obs_dim = trainer.env.observation_space.shape[0]
    act_dim = trainer.env.action_space.shape[0]
    every, actor_step = update_gemms(cfg, obs_dim, act_dim)
    gemm_seconds = time_gemms(every) + time_gemms(actor_step) / cfg.policy_delay
    update_flops = flops(every) + flops(actor_step) / cfg.policy_delay
    floor = gemm_seconds + env_time
    per_step = loop_seconds / loop_steps
    return {
        "variant": variant, "steps_per_sec": loop_steps / loop_seconds,
        "ms_per_step": 1e3 * per_step, "ms_per_update": 1e3 * update_seconds,
        "env_ms_per_step": 1e3 * env_time, "update_mflop": update_flops / 1e6,
        "gemm_floor_ms": 1e3 * gemm_seconds, "floor_ms": 1e3 * floor,
        "gemm_gflops": update_flops / gemm_seconds / 1e9,
        "pct_of_floor": 100.0 * floor / per_step, "measured_steps": loop_steps,
    }


class _TimedEnv:
    """Forwards to an env and times its ``step`` calls (the env part of the floor is the env
    step along the trajectories the run actually takes)."""

    def __init__(self, env) -> None:
        self._env = env
        self.reset_timer()

    def reset_timer(self) -> None:
        self.seconds, self.calls = 0.0, 0

    def mean(self) -> float:
        return self.seconds / max(self.calls, 1)

    def step(self, action):
        t0 = time.perf_counter()
        out = self._env.step(action)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out

    def __getattr__(self, name):
        return getattr(self._env, name)


class _NullLog:
    def write(self, row) -> None:
        pass

    def close(self) -> None:
        pass


def write_report(results: dict, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench.json").write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    m = results["machine"]
    lines = [
        "# Throughput benchmark", "",
        f"Command: `{results['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}, "
        f"torch {m['torch']}, commit {m['commit']}  ",
        f"Settings: BipedalWalker-v3, batch 100, 400-300 actor and critics, one update per env "
        f"step, 1 torch thread, {results['settings']['warmup']} warm-up steps, then "
        f"two windows of {results['settings']['steps']} measured steps each (LSTM variants: a third "
        f"of that, see the table); device {results['settings']['device']}.",
        "",
        "Floor = the GEMMs of one update (counted from the layer shapes, timed alone here) + one "
        "env step (timed inside the same loop). ms/update: the time inside the updates of the "
        "same loop window, per update (a part of ms/step). FORK's terms are forced on. Each "
        "variant: best of two measured windows.", "",
        "| variant | steps/s | ms/step | ms/update | update MFLOP | GEMM floor ms | env ms "
        "| floor ms | % of floor | steps timed |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["variants"]:
        lines.append(
            f"| {r['variant']} | {r['steps_per_sec']:.1f} | {r['ms_per_step']:.2f} "
            f"| {r['ms_per_update']:.2f} | {r['update_mflop']:.0f} | {r['gemm_floor_ms']:.2f} "
            f"| {r['env_ms_per_step']:.2f} | {r['floor_ms']:.2f} | {r['pct_of_floor']:.0f}% "
            f"| {r['measured_steps']} |")
    conc = results.get("concurrency")
    if conc:
        lines += ["", "## Concurrent trials under Ray Tune", "",
                  f"`{conc['variant']}` on {conc['env']}, {conc['steps']} steps per trial "
                  f"({conc['warmup']} warm-up), 1 CPU and 1 torch thread per trial; total env "
                  "steps/s over the window in which every trial was past its warm-up "
                  "(`ablations/bench_concurrency.py`).", "",
                  "| trials at once | total env steps/s | speed-up |", "|---|---|---|",
                  f"| 1 | {conc['alone_steps_per_sec']:.1f} | 1.00x |",
                  f"| {conc['n_trials']} | {conc['concurrent_steps_per_sec']:.1f} "
                  f"| {conc['speedup']:.2f}x |"]
    (out_dir / "README.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    from algos.cli import OneLineParser

    parser = OneLineParser(prog="python -m algos.bench", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS))
    parser.add_argument("--warmup", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--concurrency", action=argparse.BooleanOptionalAction, default=True,
                        help="also time 1 vs 2 concurrent trials under Ray Tune")
    parser.add_argument("--out", type=Path, default=Path("reports/bench"))
    args = parser.parse_args(argv)
    for v in args.variants:
        if v not in VARIANTS:
            parser.error(f"unknown variant {v!r}; valid: {', '.join(VARIANTS)}")
    if args.warmup < 0 or args.steps < 1:
        parser.error(f"--warmup must be >= 0 and --steps >= 1, got {args.warmup} and {args.steps}")
    torch.set_num_threads(1)
    results = {"command": "python -m algos.bench " + " ".join(argv or sys.argv[1:]),
               "machine": describe_machine(),
               "settings": {"warmup": args.warmup, "steps": args.steps, "device": args.device},
               "variants": []}
    header = f"{'variant':<16} {'steps/s':>8} {'ms/update':>9} {'floor ms':>8} {'% floor':>7}"
    print(header)
    for v in args.variants:
        r = bench_variant(v, args.warmup, args.steps, args.device)
        results["variants"].append(r)
        print(f"{v:<16} {r['steps_per_sec']:8.1f} {r['ms_per_update']:9.2f} "
              f"{r['floor_ms']:8.2f} {r['pct_of_floor']:6.0f}%", flush=True)
    if args.concurrency:
        from ablations.bench_concurrency import measure

        conc = results["concurrency"] = measure(2)
        print(f"Ray Tune: 1 trial {conc['alone_steps_per_sec']:.1f} env steps/s, "
              f"2 at once {conc['concurrent_steps_per_sec']:.1f} ({conc['speedup']:.2f}x)")
    write_report(results, args.out)
    print(f"wrote {args.out}/bench.json and {args.out}/README.md")
    return 0


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    sys.exit(main())
