"""The td3-fork-bc baseline at 150k steps on BipedalWalker-v3 is trained once per seed: the
design card's studies (each names it its baseline variant) and the components study (its
td3-fork-bc arm) all hold the same run, one trial id per seed, whichever study trained it."""

import json
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
DESIGN_CARD = ["shaping", "hidden", "warmup", "init"]
ENV = "BipedalWalker-v3"


def baseline_rows(study: str) -> pd.DataFrame:
    folder = ROOT / "reports" / study
    variant = ("td3-fork-bc" if study == "components"
               else json.loads((folder / "meta.json").read_text())["baseline"])
    tidy = pd.read_csv(folder / "tidy.csv")
    rows = tidy[(tidy["variant"] == variant) & (tidy["env"] == ENV)]
    return rows.assign(report=study)


def test_each_baseline_seed_is_one_run_in_every_report():
    rows = pd.concat([baseline_rows(s) for s in ["components", *DESIGN_CARD]])
    assert set(rows["report"]) == {"components", *DESIGN_CARD}
    assert set(rows.groupby("trial_id")["step"].max()) == {150_000}
    trials = rows.groupby("seed")["trial_id"].unique()
    paid_twice = {int(seed): sorted(ids) for seed, ids in trials.items() if len(ids) > 1}
    assert not paid_twice, f"baseline seeds trained more than once: {paid_twice}"
