"""Throughput benchmark: ``python -m bench`` (``make bench``).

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
import sys
from pathlib import Path

import torch

from algos.cli import OneLineParser
from algos.config import VARIANTS
from algos.machine import describe_machine
from bench.concurrency import measure
from bench.report import write_report
from bench.throughput import bench_variant


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m bench", description=__doc__,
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
    results = {"command": "python -m bench " + " ".join(argv or sys.argv[1:]),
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
        conc = results["concurrency"] = measure(2)
        print(f"Ray Tune: 1 trial {conc['alone_steps_per_sec']:.1f} env steps/s, "
              f"2 at once {conc['concurrent_steps_per_sec']:.1f} ({conc['speedup']:.2f}x)")
    write_report(results, args.out)
    print(f"wrote {args.out}/bench.json and {args.out}/README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
