"""A short commit hash can be all digits (1481522) or read as a number in exponent form
(12e4567). Every reader of a tidy CSV keeps it text, so that a table joining such a run with
others (a reused or merged run beside a new one) can still be written as parquet."""

import json

import pandas as pd
import pytest

from ablations.merge import read_part
from ablations.reuse import read_source
from analysis.numbers.load import read_table

HASHES = ["1481522", "12e4567", "0123456"]


@pytest.fixture
def folder(tmp_path):
    rows = [{"study": "components", "variant": "td3", "env": "Pendulum-v1", "seed": i,
             "step": 1000, "eval_return_mean": -500.0, "cpu": "1234", "torch": "2.13",
             "commit": h} for i, h in enumerate(HASHES)]
    pd.DataFrame(rows).to_csv(tmp_path / "tidy.csv", index=False)
    pd.DataFrame({"variant": ["td3"], "env": ["Pendulum-v1"], "seed": [0], "episode": [1],
                  "return": [-1.0]}).to_csv(tmp_path / "episodes.csv", index=False)
    pd.DataFrame({"trial_id": ["a_0"]}).to_csv(tmp_path / "trials.csv", index=False)
    (tmp_path / "meta.json").write_text(json.dumps(
        {"study": "components", "budget": "smoke", "envs": ["Pendulum-v1"], "seeds": [0, 1, 2],
         "variants": ["td3"], "steps_by_env": {"Pendulum-v1": 1000},
         "episodes_by_env": {"Pendulum-v1": None}, "machine": {}}))
    return tmp_path


def _written_beside_a_new_run(tidy: pd.DataFrame, tmp_path) -> list:
    new = tidy.iloc[:1].assign(commit="abc1234")
    joined = pd.concat([tidy, new], ignore_index=True)
    joined.to_parquet(tmp_path / "joined.parquet", index=False)
    return pd.read_parquet(tmp_path / "joined.parquet")["commit"].tolist()


def test_a_reused_folder_keeps_its_commits_as_text(folder, tmp_path):
    tidy = read_source(folder).tidy
    assert tidy["commit"].tolist() == HASHES
    assert tidy["cpu"].tolist() == ["1234"] * 3 and tidy["torch"].tolist() == ["2.13"] * 3
    assert _written_beside_a_new_run(tidy, tmp_path) == [*HASHES, "abc1234"]


def test_a_merged_part_and_the_analysis_keep_the_commits_as_text(folder, tmp_path):
    assert read_part(folder).tidy["commit"].tolist() == HASHES
    tidy = read_table(folder / "tidy.csv")
    assert tidy["commit"].tolist() == HASHES
    assert tidy["seed"].tolist() == [0, 1, 2]  # the other columns keep their types
    assert _written_beside_a_new_run(tidy, tmp_path) == [*HASHES, "abc1234"]
