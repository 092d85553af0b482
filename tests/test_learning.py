"""A short real run must show each variant learning Pendulum-v1.

10k steps with a 1k warm-up and an evaluation every 1000 steps, every other switch at its
default (the study's agent: 400-300, xavier, shaping, failure replay, adaptive weight).
"Final return" is the project's own score (``analysis.score_runs``): the mean of the last 3
evaluations, here at 8k, 9k and 10k steps, so one unlucky evaluation does not decide the
test. On this machine's seed 0 every variant below is past -250 there (the untrained
policy: about -1400), so the -400 bar leaves room without letting a broken agent through.
The runs share the machine's cores through a process pool, slowest first.

The variants: TD3 itself, FORK alone, the study's agent (FORK and BC) and LSTM-TD3 (the
study's future work: a 5-step history through a 32-wide memory branch, where LSTM-TD3 uses
128, to keep the test's time down; Pendulum is fully observed, so the test asks only that
memory does not stop learning). TD3+BC alone is left out: online from a random warm-up its
BC term pulls the actor toward that data, and it improves slowly (on seed 0, about 250 by
10k steps where the others gain over 1100), too little to tell learning from noise in a
test's budget; the BC term is pinned by tests/test_losses.py and tests/test_agent.py, and
learns here as part of the study's agent.
"""

import multiprocessing as mp
import os
from pathlib import Path

import pandas as pd
import pytest

from algos.config import make_config
from algos.loop import train

VARIANTS = ("td3-fork", "td3-fork-bc", "lstm-td3", "td3")  # slowest first
TEST_SETTINGS = {"lstm-td3": {"memory_hidden": 32}}
STEPS = 10_000
K_FINAL = 3
START_FIRST = True  # the longest module: tests/conftest.py hands it out first


def _run(args):
    variant, out = args
    cfg = make_config(variant, env="Pendulum-v1", steps=STEPS, warmup=1_000, seed=0,
                      eval_every=1_000, **TEST_SETTINGS.get(variant, {}))
    train(cfg, out, show_progress=False)
    return variant, pd.read_csv(Path(out) / "progress.csv")


@pytest.fixture(scope="module")
def curves(tmp_path_factory):
    root = tmp_path_factory.mktemp("learning")
    jobs = [(v, str(root / v)) for v in VARIANTS]
    workers = min(len(jobs), max(1, os.cpu_count() or 1))
    with mp.get_context("spawn").Pool(workers) as pool:
        results = dict(pool.map(_run, jobs, chunksize=1))
    for variant, df in results.items():
        print(f"{variant}: step-0 eval {df['eval_return_mean'].iloc[0]:.0f}, "
              f"last eval {df['eval_return_mean'].iloc[-1]:.0f}, final return (mean of last "
              f"{K_FINAL}) {final_return(df):.0f}")
    return results


def final_return(df):
    return df["eval_return_mean"].iloc[-K_FINAL:].mean()


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_variant_learns_pendulum(curves, variant):
    df = curves[variant]
    assert df["step"].iloc[-1] == STEPS
    assert df["eval_return_mean"].iloc[0] < -900  # the untrained policy
    assert final_return(df) > -400
