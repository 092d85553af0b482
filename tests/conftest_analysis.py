"""Synthetic studies with known truth, and the FORK authors' data, for the analysis tests.

Plain helpers (not a conftest.py, so nothing leaks into the other test suites); the
analysis test modules import them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
# The FORK authors' published curves, committed with the tests (tests/data/fork-authors/README.md)
FORK_AUTHORS = REPO_ROOT / "tests" / "data" / "fork-authors"

COMPONENT_VARIANTS = {  # variant -> (fork, bc, plateau on BipedalWalker)
    "td3": (False, False, 220.0),
    "td3-fork": (True, False, 290.0),
    "td3-bc": (False, True, 240.0),
    "td3-fork-bc": (True, True, 310.0),
}
# Pendulum-v1 returns live on another scale: (start, plateau) per variant offset.
ENV_SCALE = {"BipedalWalker-v3": (-110.0, 1.0), "Pendulum-v1": (-1400.0, 0.5)}


def fork_authors_dir() -> Path:
    if not (FORK_AUTHORS / "BipedalWalker-v3").is_dir():
        pytest.skip(f"FORK authors' reference data not found at {FORK_AUTHORS}")
    return FORK_AUTHORS


def components_tables(
    seeds: int = 5,
    envs: tuple[str, ...] = ("BipedalWalker-v3", "Pendulum-v1"),
    steps: int = 100_000,
    every: int = 5_000,
    rng_seed: int = 1,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A small 2x2 components study: (tidy, episodes). Learning curves rise to a variant's
    plateau; training episodes follow the same curve with noise."""
    rng = np.random.default_rng(rng_seed)
    tidy_rows, episode_rows = [], []
    for variant, (fork, bc, plateau) in COMPONENT_VARIANTS.items():
        for env in envs:
            start, scale = ENV_SCALE[env]
            top = plateau if env.startswith("Bipedal") else -1400 + scale * (plateau + 600)
            for seed in range(seeds):
                trial = f"components/{variant}/{env}/seed{seed}"
                speed = rng.uniform(0.7, 1.3)
                seed_top = top + rng.normal(0, 25)

                def curve(step, start=start, seed_top=seed_top, speed=speed):
                    progress = 1 / (1 + np.exp(-(step / steps * 10 * speed - 4)))
                    return start + (seed_top - start) * progress

                mean_length = rng.uniform(400, 900)
                step, episode = 0, 0
                lengths = []
                while step < steps:
                    length = int(rng.uniform(0.5, 1.5) * mean_length)
                    step += length
                    episode += 1
                    lengths.append(step)
                    episode_rows.append(
                        {
                            "study": "components",
                            "variant": variant,
                            "env": env,
                            "seed": seed,
                            "trial_id": trial,
                            "episode": episode,
                            "step": step,
                            "return": curve(step) + rng.normal(0, 30),
                            "length": length,
                            "fell": bool(rng.random() < 0.3),
                            "fork": fork,
                            "bc": bc,
                        }
                    )
                for eval_step in range(0, steps + 1, every):
                    tidy_rows.append(
                        {
                            "study": "components",
                            "variant": variant,
                            "env": env,
                            "seed": seed,
                            "step": eval_step,
                            "episode": int(np.searchsorted(lengths, eval_step, side="right")),
                            "eval_return_mean": curve(eval_step) + rng.normal(0, 10),
                            "eval_return_std": abs(rng.normal(5, 2)),
                            "trial_id": trial,
                            "fork": fork,
                            "bc": bc,
                            "critic_loss": rng.random(),
                        }
                    )
    return pd.DataFrame(tidy_rows), pd.DataFrame(episode_rows)


def write_study(
    folder: Path, tidy: pd.DataFrame, episodes: pd.DataFrame | None = None, meta: dict | None = None
) -> Path:
    """Write a results folder as the harness does: tidy.csv, episodes.csv, meta.json."""
    folder.mkdir(parents=True, exist_ok=True)
    tidy.to_csv(folder / "tidy.csv", index=False)
    if episodes is not None:
        episodes.to_csv(folder / "episodes.csv", index=False)
    if meta is not None:
        (folder / "meta.json").write_text(json.dumps(meta), encoding="utf-8")
    return folder


def components_meta(tidy: pd.DataFrame) -> dict:
    return {
        "study": "components",
        "budget": "smoke",
        "seeds": sorted(tidy["seed"].unique().tolist()),
        "steps": int(tidy["step"].max()),
        "episodes": None,
        "envs": list(pd.unique(tidy["env"])),
        "variants": list(COMPONENT_VARIANTS),
        "factors": ["fork", "bc"],
        "command": "python -m ablations components --budget smoke",
        "machine": {"cpu": "synthetic", "cores": 2},
        "started": "2025-01-01T00:00:00",
        "finished": "2025-01-01T01:00:00",
        "wall_time_s": 3600.0,
    }


def scores_frame(
    groups: dict[str, np.ndarray], env: str = "env-a", metric: str = "final_return"
) -> pd.DataFrame:
    """A per-run score table straight from arrays: {variant: scores per seed}."""
    rows = [
        {"variant": v, "env": env, "seed": i, metric: float(x)}
        for v, xs in groups.items()
        for i, x in enumerate(xs)
    ]
    return pd.DataFrame(rows)
