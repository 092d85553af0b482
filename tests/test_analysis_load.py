"""Loading and validating tidy tables, and importing the FORK authors' published runs."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis import AnalysisError, import_results, load_reference_curves, load_results, load_study
from analysis.numbers.fork_authors import read_fork_authors

from .conftest_analysis import components_meta, components_tables, fork_authors_dir, write_study


@pytest.fixture(scope="module")
def small_study():
    return components_tables(seeds=3, envs=("BipedalWalker-v3",), steps=20_000)


def test_loads_a_results_folder_with_episodes_and_meta(tmp_path, small_study):
    tidy, episodes = small_study
    folder = write_study(tmp_path / "r", tidy, episodes, components_meta(tidy))
    study = load_study(folder)
    assert study.warnings == []
    assert study.meta["study"] == "components"
    assert len(study.tidy) == len(tidy) and len(study.episodes) == len(episodes)
    assert list(pd.unique(study.tidy["variant"])) == ["td3", "td3-fork", "td3-bc", "td3-fork-bc"]
    assert "critic_loss" in study.tidy  # extra columns are kept
    df = load_results(folder / "tidy.csv")
    assert df.attrs["warnings"] == [] and df.attrs["meta"]["factors"] == ["fork", "bc"]


def test_a_folder_prefers_parquet_and_reads_a_bare_file(tmp_path, small_study):
    tidy, _ = small_study
    folder = write_study(tmp_path / "r", tidy)
    tidy.assign(study="from-parquet").to_parquet(folder / "tidy.parquet")
    assert load_results(folder)["study"].iloc[0] == "from-parquet"
    assert load_results(folder / "tidy.csv")["study"].iloc[0] == "components"
    assert load_study(folder / "tidy.csv").meta is None  # bare CSV: no meta.json


def test_meta_order_sets_the_variant_order(tmp_path, small_study):
    tidy, _ = small_study
    meta = components_meta(tidy) | {"variants": ["td3-fork-bc", "td3", "td3-fork", "td3-bc"]}
    folder = write_study(tmp_path / "r", tidy.iloc[::-1], None, meta)
    assert list(pd.unique(load_results(folder)["variant"]))[0] == "td3-fork-bc"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: t.drop(columns="seed"), r"missing column\(s\) seed; required: study"),
        (lambda t: t.iloc[0:0], "has no rows"),
        (
            lambda t: t.assign(seed=t["seed"].astype(float) + 0.5),
            "column 'seed' .* must hold integers",
        ),
        (lambda t: pd.concat([t, t.iloc[:1]]), "duplicate evaluations"),
        (lambda t: t.assign(study=np.where(t.index % 2, "a", "b")), "holds several studies"),
        (lambda t: t.assign(eval_return_mean=np.inf), "eval_return_mean is infinite"),
        (lambda t: t.assign(trial_id=[f"t{i}" for i in range(len(t))]), "several trial_ids"),
    ],
)
def test_bad_tables_fail_with_one_clear_line(tmp_path, small_study, change, message):
    tidy, _ = small_study
    folder = write_study(tmp_path / "r", change(tidy.reset_index(drop=True)))
    with pytest.raises(AnalysisError, match=message) as caught:
        load_results(folder)
    assert "\n" not in str(caught.value)


def test_a_folder_without_results_is_an_error(tmp_path):
    with pytest.raises(AnalysisError, match="no results in .*: expected tidy.parquet or tidy.csv"):
        load_results(tmp_path)
    with pytest.raises(AnalysisError, match="does not exist"):
        load_results(tmp_path / "nope")


def test_nan_returns_single_seeds_and_gaps_become_warnings(tmp_path, small_study):
    tidy, _ = small_study
    tidy = tidy.copy()
    tidy.loc[
        (tidy["variant"] == "td3") & (tidy["seed"] == 1) & (tidy["step"] == 5000),
        "eval_return_mean",
    ] = np.nan
    tidy = tidy[~((tidy["variant"] == "td3-bc") & (tidy["seed"] > 0))]  # one seed left
    tidy = tidy[~((tidy["variant"] == "td3-fork") & (tidy["seed"] == 2) & (tidy["step"] > 10_000))]
    meta = components_meta(tidy) | {"variants": list(components_meta(tidy)["variants"]) + ["sac"]}
    study = load_study(write_study(tmp_path / "r", tidy, None, meta))
    text = "\n".join(study.warnings)
    assert (
        "dropped 1 evaluation(s) with NaN eval_return_mean: td3/BipedalWalker-v3/s1 (steps 5000)"
        in text
    )
    assert len(study.tidy) == len(tidy) - 1
    assert "td3-bc on BipedalWalker-v3 has a single seed" in text
    assert "td3-bc on BipedalWalker-v3 has no run for seed(s) 1, 2" in text
    assert "td3-fork/BipedalWalker-v3/s2 at step 10,000" in text
    assert "meta.json lists variants with no rows in the tidy table: sac" in text


def test_episode_table_problems_are_warnings(tmp_path, small_study):
    tidy, episodes = small_study
    folder = write_study(tmp_path / "r", tidy, episodes.drop(columns="return"))
    study = load_study(folder)
    assert study.episodes is None
    assert any("missing column(s) return" in w for w in study.warnings)


def test_imports_the_fork_authors_ten_files(tmp_path):
    src = fork_authors_dir()
    tidy = read_fork_authors(src)
    assert sorted(tidy["source_file"].unique()) == sorted(
        f"BipedalWalker-v3/{a}/seed{s}.csv" for a in ("TD3", "TD3_FORK") for s in range(5)
    )
    assert list(pd.unique(tidy["variant"])) == ["td3", "td3-fork"]
    assert set(tidy["study"]) == {"fork-authors"} and set(tidy["env"]) == {"BipedalWalker-v3"}
    assert len(tidy) == 10 * 201 and tidy["episode"].isna().all()
    assert "fork-authors/td3-fork/seed3" in set(tidy["trial_id"])
    raw = pd.read_csv(src / "BipedalWalker-v3" / "TD3_FORK" / "seed3.csv")
    run = tidy[tidy["trial_id"] == "fork-authors/td3-fork/seed3"]
    np.testing.assert_array_equal(run["step"], raw["Timesteps"])
    np.testing.assert_array_equal(run["eval_return_mean"], raw["Average Return"])

    out = import_results(src, tmp_path / "fa")
    meta = json.loads((out / "meta.json").read_text())
    assert meta["variants"] == ["td3", "td3-fork"] and meta["seeds"] == [0, 1, 2, 3, 4]
    study = load_study(out)
    assert study.warnings == [] and len(study.tidy) == 2010
    pd.testing.assert_frame_equal(
        load_results(out / "tidy.csv"), load_results(out / "tidy.parquet"), check_like=True
    )


def test_importer_rejects_other_csvs(tmp_path):
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(AnalysisError, match="not a FORK-authors progress file: missing column"):
        import_results(tmp_path, tmp_path / "out")


def test_reference_curves_only_where_the_env_matches():
    src = fork_authors_dir()
    curves = load_reference_curves(src, "BipedalWalker-v3")
    assert curves.groupby(["variant", "seed"]).ngroups == 10
    assert load_reference_curves(src, "Pendulum-v1").empty
    assert load_reference_curves(None, "BipedalWalker-v3").empty
