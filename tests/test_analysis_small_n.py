"""What the reports say at 3 seeds: the IQM named the mean, Mann-Whitney's unreachable level,
seeds planned at the corrected level, the 2x2 flags under Holm, AUC to --at-step, pipeline
checks, the episodes failure replay discarded, and the FORK authors' own file layout."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from analysis import compare, import_results, load_results, score_runs
from analysis.numbers.fork_authors import read_fork_authors
from analysis.numbers.stats import seeds_needed
from analysis.writing.report import ReportOptions, write_report

from .conftest_analysis import components_meta, components_tables, fork_authors_dir, write_study


@pytest.fixture(scope="module")
def three_seed_report(tmp_path_factory):
    tidy, episodes = components_tables(seeds=3, envs=("BipedalWalker-v3",), steps=20_000)
    episodes["stored"] = 1
    root = tmp_path_factory.mktemp("three")
    folder = write_study(root / "results", tidy, episodes, components_meta(tidy))
    out = write_report(folder, root / "report", ReportOptions(pipeline_check=True), render_figures=False)
    return folder, out


def test_three_seeds_call_the_iqm_the_mean_and_mann_whitney_unreachable(three_seed_report):
    _, out = three_seed_report
    readme = (out / "README.md").read_text()
    assert readme.startswith("# Pipeline check: study `components`\n\n> **A pipeline check, not a result.**")
    assert "--pipeline-check" in readme  # kept in the regenerate command
    assert "mean difference " in readme and "IQM difference" not in readme
    assert "n/a (min 0.100)" in readme and "| = mean |" in readme
    assert "probably smaller" not in readme and "percentile bootstrap CIs are too narrow" not in readme
    assert "no IQM panel, since with fewer than 4 runs" in readme
    assert "from 3 runs per variant; no bands" in readme


def test_seeds_needed_are_planned_at_the_holm_level(three_seed_report):
    _, out = three_seed_report
    table = pd.read_csv(out / "comparisons.csv")
    effects = pd.read_csv(out / "effects.csv")
    # The family: 6 comparisons and the 6 2x2 effects; seeds are planned at 0.05 / 12.
    tests = int(table["p_welch"].notna().sum()) + int(effects["p"].notna().sum())
    assert tests == 12 and np.allclose(table["seeds_needed_alpha"], 0.05 / 12, rtol=1e-5)
    for _, row in table.iterrows():
        assert row["seeds_needed"] == seeds_needed(row["hedges_g"], alpha=0.05 / 12)
    # Planning at 0.05 / 6 asks for more seeds than at 0.05 (here, for d = 1: 17 -> 28).
    assert seeds_needed(1.0, alpha=0.05 / 6) > seeds_needed(1.0)
    assert np.allclose(table["p_mwu_min"], 0.1)
    assert table["poi_ci_low"].isna().all()  # no P(improvement) CI below 10 seeds per group


def test_the_2x2_flags_use_holm(three_seed_report):
    _, out = three_seed_report
    effects = pd.read_csv(out / "effects.csv")
    assert len(effects) == 6 and (effects["p_holm"] >= effects["p"]).all()
    readme = (out / "README.md").read_text()
    assert "| verdict at 0.05 (Holm) |" in readme and "CI excludes 0" not in readme


def test_auc_is_scored_to_the_same_step_as_the_final_return():
    tidy = pd.DataFrame(
        {"study": "s", "variant": "v", "env": "e", "seed": 0, "step": [0, 10, 20, 30],
         "eval_return_mean": [0.0, 10.0, 20.0, 100.0]}
    )
    whole = score_runs(tidy).iloc[0]
    at = score_runs(tidy, at_step=20).iloc[0]
    assert whole["auc"] == pytest.approx(32.5)
    assert (at["final_return"], at["auc"]) == (20.0, pytest.approx(10.0))  # mean of 0, 10, 20


def test_failure_replay_study_that_discarded_nothing_is_warned(tmp_path):
    tidy, episodes = components_tables(seeds=2, envs=("BipedalWalker-v3",), steps=10_000)
    keep = {"td3": "failure_replay=on", "td3-fork": "failure_replay=off"}
    tidy = tidy[tidy["variant"].isin(keep)].replace({"variant": keep}).drop(columns=["fork", "bc"])
    episodes = episodes[episodes["variant"].isin(keep)].replace({"variant": keep})
    episodes = episodes.drop(columns=["fork", "bc"]).assign(stored=1)
    meta = components_meta(tidy) | {"study": "components", "variants": list(keep.values()),
                                    "factors": ["failure_replay"]}
    folder = write_study(tmp_path / "r", tidy, episodes, meta)
    readme = (write_report(folder, tmp_path / "out", render_figures=False) / "README.md").read_text()
    assert "## Episodes kept in replay" in readme
    assert "no run discarded a single training episode" in readme
    assert "the arms saw the same data" in readme
    # One discarded episode: the warning goes, the count is shown per arm and per seed.
    first = episodes.index[episodes["variant"] == "failure_replay=on"][0]
    episodes.loc[first, "stored"] = 0
    folder = write_study(tmp_path / "r2", tidy, episodes, meta)
    readme = (write_report(folder, tmp_path / "out2", render_figures=False) / "README.md").read_text()
    assert "the arms saw the same data" not in readme
    assert "| BipedalWalker-v3 | failure_replay=on | " in readme
    assert any(line.startswith("| BipedalWalker-v3 | failure_replay=on | ") and line.endswith("| 1 | 1, 0 |")
               for line in readme.splitlines())


def test_importer_reads_the_fork_authors_own_layout(tmp_path):
    """Their repository keeps data/<env>/<algorithm>/seedN/progress.csv (and variant.json);
    the committed copies are the same files renamed seedN.csv. Both import the same."""
    src = fork_authors_dir()
    theirs = tmp_path / "data"
    for path in sorted(src.rglob("seed*.csv")):
        run = theirs / path.parent.relative_to(src) / path.stem
        run.mkdir(parents=True)
        shutil.copyfile(path, run / "progress.csv")
        (run / "variant.json").write_text(f'{{"algorithm": "{path.parent.name}"}}')
    ours = read_fork_authors(src).drop(columns="source_file")
    read = read_fork_authors(theirs)
    assert sorted(read["source_file"].unique())[0] == "BipedalWalker-v3/TD3/seed0/progress.csv"
    pd.testing.assert_frame_equal(read.drop(columns="source_file"), ours)
    out = import_results(theirs, tmp_path / "imported")
    assert len(load_results(out)) == 10 * 201
    # An env taken from the path when the files lack the env column.
    bare = tmp_path / "bare" / "Walker-x" / "TD3" / "seed7"
    bare.mkdir(parents=True)
    raw = pd.read_csv(src / "BipedalWalker-v3" / "TD3" / "seed0.csv").drop(columns="env")
    raw.to_csv(bare / "progress.csv", index=False)
    one = read_fork_authors(tmp_path / "bare")
    assert set(one["env"]) == {"Walker-x"} and set(one["seed"]) == {7}


def test_compare_with_enough_seeds_gives_a_poi_interval():
    rng = np.random.default_rng(0)
    from .conftest_analysis import scores_frame

    scores = scores_frame({"a": rng.normal(0, 1, 10), "b": rng.normal(1, 1, 10)})
    row = compare(scores, metrics=["final_return"], n_resamples=500).iloc[0]
    assert row["poi_ci_low"] <= row["prob_improvement"] <= row["poi_ci_high"]
