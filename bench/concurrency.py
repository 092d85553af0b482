"""How well trials scale under Ray Tune: env steps/s of 1 trial alone vs N at once.

``measure(n_trials=2, steps=6000)`` runs one short TD3 trial on BipedalWalker-v3 alone,
then ``n_trials`` of them concurrently (1 CPU and 1 torch thread each), all through Ray
Tune, and returns the total env steps/s of each setting, counted after the warm-up and,
for the concurrent run, only over the window in which all trials were running (so
staggered starts and ends do not flatter it). Evaluations (1 episode of at most 400 steps
every quarter of the run) fall inside the window in both settings alike.

    python -m bench.concurrency --trials 2 --steps 6000 --min-speedup 1.7

prints the result as JSON and exits 1 if the speedup is below ``--min-speedup``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from algos.cli import OneLineParser
from algos.config import make_config

ENV = "BipedalWalker-v3"


def _bench_trainable(config: dict) -> None:
    # Ray and torch load only when measuring, so that the CLI refuses bad input at once.
    from ray import tune

    from algos.loop import train

    cfg = make_config("td3", env=config["env"], seed=int(config["seed"]), steps=config["steps"],
                      warmup=config["warmup"], eval_every=config["eval_every"],
                      checkpoint_every=config["steps"], eval_episodes=1,
                      max_episode_steps=400, torch_threads=1)

    def on_evaluation(row: dict, _checkpoint) -> None:
        tune.report({"step": int(row["step"]), "time": time.time(),
                     "timesteps_total": int(row["step"]), "episodes_total": int(row["episode"])})

    with tempfile.TemporaryDirectory() as out:
        train(cfg, out, on_evaluation=on_evaluation, show_progress=False)


def _window_rate(curves: list[list[tuple[float, int]]], warmup: int) -> tuple[float, float]:
    """Total steps/s over the window where every curve is past ``warmup`` and running."""
    starts, ends = [], []
    for curve in curves:
        after = [(t, s) for t, s in curve if s >= warmup]
        if len(after) < 2:
            raise ValueError("too few evaluations after the warm-up; raise steps")
        starts.append(after[0][0])
        ends.append(after[-1][0])
    lo, hi = max(starts), min(ends)
    if hi - lo <= 0:
        raise ValueError("the trials never ran at the same time after warm-up; raise steps")

    def step_at(curve, t):
        for (t0, s0), (t1, s1) in zip(curve, curve[1:], strict=False):
            if t0 <= t <= t1:
                return s0 + (s1 - s0) * (t - t0) / (t1 - t0) if t1 > t0 else s1
        raise ValueError("time outside the curve")

    total = sum(step_at(c, hi) - step_at(c, lo) for c in curves)
    return total / (hi - lo), hi - lo


def _throughput(n: int, steps: int, warmup: int, env: str, storage: str) -> dict:
    from ray import tune

    eval_every = max(1, steps // 4)
    steps = eval_every * 4
    tuner = tune.Tuner(
        tune.with_resources(_bench_trainable, {"cpu": 1}),
        param_space={"seed": tune.grid_search(list(range(n))), "env": env, "steps": steps,
                     "warmup": warmup, "eval_every": eval_every},
        tune_config=tune.TuneConfig(max_concurrent_trials=n),
        run_config=tune.RunConfig(name=f"bench-{n}", storage_path=storage, verbose=0),
    )
    grid = tuner.fit()
    if grid.errors:
        raise RuntimeError(f"a benchmark trial failed: {grid.errors[0]}")
    curves = []
    for result in grid:
        df = result.metrics_dataframe.sort_values("time")
        curves.append(list(zip(df["time"].tolist(), df["step"].astype(int).tolist(), strict=True)))
    rate, window = _window_rate(curves, warmup)
    return {"steps_per_sec": round(rate, 1), "window_s": round(window, 1)}


def measure(n_trials: int = 2, steps: int = 6000, *, warmup: int = 1000,
            env: str = ENV) -> dict:
    """Total env steps/s of 1 trial alone and of ``n_trials`` concurrent ones (see the
    module docstring); starts a local Ray instance unless one is running."""
    import ray

    if n_trials < 2:
        raise ValueError("n_trials must be >= 2")
    if warmup >= steps:
        raise ValueError("steps must exceed the warm-up")
    started = False
    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS") or "local", include_dashboard=False,
                 logging_level="WARNING")
        started = True
    try:
        cpus = ray.cluster_resources().get("CPU", 0)
        if cpus < n_trials:
            raise ValueError(f"{n_trials} concurrent trials need {n_trials} CPUs; "
                             f"the Ray cluster has {cpus:g}")
        os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
        with tempfile.TemporaryDirectory() as storage:
            alone = _throughput(1, steps, warmup, env, storage)
            together = _throughput(n_trials, steps, warmup, env, storage)
    finally:
        if started:
            ray.shutdown()
    return {
        "env": env, "variant": "td3", "steps": steps, "warmup": warmup, "n_trials": n_trials,
        "alone_steps_per_sec": alone["steps_per_sec"],
        "concurrent_steps_per_sec": together["steps_per_sec"],
        "speedup": round(together["steps_per_sec"] / alone["steps_per_sec"], 2),
        "window_s": {"alone": alone["window_s"], "concurrent": together["window_s"]},
    }


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m bench.concurrency",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=2, help="concurrent trials (default 2)")
    p.add_argument("--steps", type=int, default=6000, help="env steps per trial (default 6000)")
    p.add_argument("--warmup", type=int, default=1000, help="warm-up steps (default 1000)")
    p.add_argument("--min-speedup", type=float, default=None,
                   help="exit 1 if concurrent/alone throughput is below this")
    args = p.parse_args(argv)
    if args.trials < 2 or args.warmup < 0 or args.steps <= args.warmup:
        p.error(f"--trials must be >= 2, --warmup >= 0 and --steps above --warmup, got "
                f"{args.trials}, {args.warmup} and {args.steps}")
    if args.min_speedup is not None and not args.min_speedup > 0:
        p.error(f"--min-speedup must be > 0, got {args.min_speedup}")
    try:
        result = measure(args.trials, args.steps, warmup=args.warmup)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    if args.min_speedup is not None and result["speedup"] < args.min_speedup:
        print(f"speedup {result['speedup']} < {args.min_speedup}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
