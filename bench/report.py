"""The benchmark's results as ``bench.json`` and its tables as ``README.md``."""

from __future__ import annotations

import json
from pathlib import Path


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
                  "(`bench/concurrency.py`).", "",
                  "| trials at once | total env steps/s | speed-up |", "|---|---|---|",
                  f"| 1 | {conc['alone_steps_per_sec']:.1f} | 1.00x |",
                  f"| {conc['n_trials']} | {conc['concurrent_steps_per_sec']:.1f} "
                  f"| {conc['speedup']:.2f}x |"]
    (out_dir / "README.md").write_text("\n".join(lines) + "\n")
