"""A short real run must show each variant learning Pendulum-v1.

15k steps with a 1k warm-up, every other switch at its default (the study's agent:
400-300, xavier, shaping, failure replay, adaptive weight). "Final return" is the
project's own score (``analysis.score_runs``): the mean of the last 3 evaluations, here at
10k, 12.5k and 15k steps, so one unlucky evaluation does not decide the test. The runs
share the machine's cores through a process pool, slowest first. The LSTM variant reads the
default 5-step history through a 32-wide memory branch (LSTM-TD3 uses 128) to keep the
test's time down; Pendulum is fully observed, so the test asks only that memory does not
stop learning.
"""

import multiprocessing as mp
import os
from pathlib import Path

import pandas as pd
import pytest

from algos.config import make_config
from algos.loop import train

VARIANTS = ("lstm-td3-fork-bc", "td3-fork-bc", "td3-fork", "td3", "td3-bc")  # slowest first
TEST_SETTINGS = {"lstm-td3-fork-bc": {"memory_hidden": 32}}
K_FINAL = 3


def _run(args):
    variant, out = args
    cfg = make_config(variant, env="Pendulum-v1", steps=15_000, warmup=1_000, seed=0,
                      eval_every=2_500, **TEST_SETTINGS.get(variant, {}))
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
@pytest.mark.parametrize("variant", ["td3", "td3-fork", "td3-fork-bc", "lstm-td3-fork-bc"])
def test_variant_learns_pendulum(curves, variant):
    df = curves[variant]
    assert df["step"].iloc[-1] == 15_000
    assert df["eval_return_mean"].iloc[0] < -900  # the untrained policy
    assert final_return(df) > -400


@pytest.mark.slow
def test_td3_bc_improves(curves):
    df = curves["td3-bc"]
    assert final_return(df) >= df["eval_return_mean"].iloc[0] + 200
