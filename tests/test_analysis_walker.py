"""The walker report (``python -m analysis walker``) on synthetic runs with known returns:
every milestone pinned, the per-seed verdicts for runs that do and do not reach 300, the
byte-for-byte check, the GIF section and the CLI's one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis import AnalysisError
from analysis.__main__ import main
from analysis.numbers.scores import censored_median, streaks
from analysis.numbers.walker_analysis import analyse_walker
from analysis.writing.long_run import check_walker_report, write_walker_report

from .conftest_analysis import write_study
from .test_analysis_report import assert_one_line_error, run_cli

EPISODE_LENGTH = 1_000  # every synthetic episode: episode n ends at step 1000 n
EVAL_EVERY = 20_000
TRIAL = "walker/td3-fork-bc/BipedalWalker-v3/seed{}"


def seed0_returns() -> np.ndarray:
    """Reaches the target: one early 305 at episode 81, then exactly 300 from episode 101,
    so the 100-episode mean first reaches 300 at episode 200 (a full window of 300s)."""
    returns = np.zeros(200)
    returns[80] = 305.0
    returns[100:] = 300.0
    return returns


def seed1_returns() -> np.ndarray:
    """Never reaches 300: 400 episodes at 250, the best one 299.9."""
    returns = np.full(400, 250.0)
    returns[10] = 299.9
    return returns


def seed2_returns() -> np.ndarray:
    """Single 300+ episodes and streaks, but never a 300 mean: 5 x 320 from episode 50,
    37 x 310 from episode 300, one 301 at episode 380, else 200."""
    returns = np.full(400, 200.0)
    returns[49:54] = 320.0
    returns[299:336] = 310.0
    returns[379] = 301.0
    return returns


EVALS = {
    0: [-100, -50, 0, 50, 100, 150, 200, 250, 290, 330, 320],  # first >= 300 at 180k
    1: [-100 + 19 * i for i in range(20)] + [280],  # never; best and last 280 at 400k
    2: [0] * 15 + [300, 310, 250, 240, 260, 270],  # first >= 300 at 300k, best 310 at 320k
}
WALL_TIME = {0: 4_000.0, 1: 8_000.0, 2: 10_000.0}


def walker_tables(seeds=(0, 1, 2)) -> tuple[pd.DataFrame, pd.DataFrame]:
    returns = {0: seed0_returns(), 1: seed1_returns(), 2: seed2_returns()}
    tidy_rows, episode_rows = [], []
    for seed in seeds:
        for i, value in enumerate(returns[seed], start=1):
            episode_rows.append({
                "study": "components", "variant": "td3-fork-bc", "env": "BipedalWalker-v3",
                "seed": seed, "fork": True, "bc": True, "warmup_steps": 10_000,
                "trial_id": TRIAL.format(seed), "episode": i, "step": i * EPISODE_LENGTH,
                "return": value, "length": EPISODE_LENGTH, "fell": 0, "stored": 1,
            })
        evals = EVALS[seed]
        for i, value in enumerate(evals):
            step = i * EVAL_EVERY
            tidy_rows.append({
                "study": "components", "variant": "td3-fork-bc", "env": "BipedalWalker-v3",
                "seed": seed, "step": step, "episode": float(step // EPISODE_LENGTH),
                "eval_return_mean": float(value), "eval_return_std": 1.0, "fork": True, "bc": True,
                "trial_id": TRIAL.format(seed), "status": "finished",
                "wall_time_s": WALL_TIME[seed] * i / (len(evals) - 1),
            })
    return pd.DataFrame(tidy_rows), pd.DataFrame(episode_rows)


def walker_meta(seeds=(0, 1, 2)) -> dict:
    return {
        "study": "components", "budget": "quick", "seeds": list(seeds), "steps": 400_000,
        "episodes": None, "envs": ["BipedalWalker-v3"], "variants": ["td3-fork-bc"],
        "factors": ["fork", "bc"],
        "command": "python -m ablations run components --budget quick --variants td3-fork-bc "
        "--envs BipedalWalker-v3 --seeds 3 --steps 400000 --set target_return=300 --out results/walker",
        "machine": {"cpu": "synthetic", "cores": 2, "torch": "2.13.0+cpu", "commit": "abc1234"},
        "started": "2027-01-01T00:00:00+00:00", "finished": "2027-01-01T03:00:00+00:00",
        "wall_time_s": 10_800.0, "eval": {"every": EVAL_EVERY, "episodes": 10},
        "overrides": {"target_return": 300.0},
    }


@pytest.fixture
def results(tmp_path):
    tidy, episodes = walker_tables()
    return write_study(tmp_path / "results", tidy, episodes, walker_meta())


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("walker")
    tidy, episodes = walker_tables()
    results = write_study(root / "results", tidy, episodes, walker_meta())
    return results, write_walker_report(results, root / "report")


def test_streaks_are_runs_of_consecutive_hits():
    above = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1], dtype=bool)
    assert streaks(above) == [(0, 2), (3, 3), (8, 1)]
    assert streaks(np.zeros(4, dtype=bool)) == []


def test_censored_median_counts_a_seed_that_never_got_there_as_latest():
    assert censored_median(pd.Series([280_000, 590_000, 320_000, 395_000, 215_000])) == 320_000
    assert censored_median(pd.Series([100, pd.NA, 300], dtype="Int64")) == 300
    assert censored_median(pd.Series([100, pd.NA, pd.NA], dtype="Int64")) == np.inf


def test_every_milestone_is_pinned(results):
    table = analyse_walker(results, reference=None).milestones.set_index("seed")
    reached = table.loc[0]
    assert reached["steps"] == 200_000 and reached["episodes"] == 200
    assert reached["stop_reason"] == "target"
    assert (reached["first_episode_at_threshold"], reached["first_episode_step"]) == (81, 81_000)
    assert reached["train_mean_reached"]
    assert (reached["episodes_to_train_mean"], reached["steps_to_train_mean"]) == (200, 200_000)
    assert reached["best_train_mean"] == 300.0
    assert (reached["longest_streak"], reached["longest_streak_from"]) == (100, 101)
    assert reached["streak_100_from"] == 101
    assert reached["first_eval_at_threshold_step"] == 180_000
    assert (reached["best_eval"], reached["best_eval_step"]) == (330.0, 180_000)
    assert (reached["last_eval"], reached["last_eval_step"]) == (320.0, 200_000)
    assert reached["steps_per_sec"] == pytest.approx(50.0)

    never = table.loc[1]
    assert never["steps"] == 400_000 and never["episodes"] == 400
    assert never["stop_reason"] == "step_limit"
    assert pd.isna(never["first_episode_at_threshold"]) and pd.isna(never["first_episode_step"])
    assert never["best_episode_return"] == 299.9
    assert not never["train_mean_reached"] and pd.isna(never["episodes_to_train_mean"])
    assert never["best_train_mean"] == pytest.approx(250.499)
    assert never["longest_streak"] == 0 and pd.isna(never["longest_streak_from"])
    assert pd.isna(never["first_eval_at_threshold_step"])
    assert (never["best_eval"], never["best_eval_step"]) == (280.0, 400_000)

    streaky = table.loc[2]
    assert (streaky["first_episode_at_threshold"], streaky["first_episode_step"]) == (50, 50_000)
    assert (streaky["longest_streak"], streaky["longest_streak_from"]) == (37, 300)
    assert pd.isna(streaky["streak_100_from"]) and not streaky["train_mean_reached"]
    assert streaky["best_train_mean"] == pytest.approx((37 * 310 + 301 + 62 * 200) / 100)
    assert streaky["first_eval_at_threshold_step"] == 300_000
    assert (streaky["best_eval"], streaky["best_eval_step"]) == (310.0, 320_000)
    assert streaky["steps_per_sec"] == pytest.approx(40.0)


def test_another_threshold_moves_the_milestones(results):
    table = analyse_walker(results, threshold=250.0, reference=None).milestones.set_index("seed")
    assert table.loc[1, "first_episode_at_threshold"] == 1
    assert table.loc[1, "longest_streak"] == 400 and table.loc[1, "episodes_to_train_mean"] == 100
    assert table.loc[1, "stop_reason"] == "step_limit"  # the stop uses meta.json's target


def test_readme_says_per_seed_whether_300_was_reached(report):
    _, out = report
    readme = (out / "README.md").read_text()
    assert "# Learning to walk: `td3-fork-bc` on BipedalWalker-v3" in readme
    assert "\npython -m analysis walker " in readme and "/tidy.csv --out " in readme
    fork = "the FORK authors' TD3-FORK median (320,000 steps)"
    for line in (
        "**seed 0 vs the study** (first training episode >= 300): **Earlier than the study's "
        "episodes 300-400**; episode 81.",
        "**seed 0 vs the study** (first of 100 consecutive training episodes >= 300): **Earlier "
        "than the study (from episode 645)**; from episode 101.",
        f"**seed 0 vs {fork}** (steps to 300): **Fewer steps**; step 180,000.",
        "**seed 1 vs the study** (first training episode >= 300): **Never reached**; never in "
        "400 episodes (400,000 steps).",
        "**seed 1 vs the study** (first of 100 consecutive training episodes >= 300): **Never**; "
        "longest streak 0 by episode 400.",
        f"**seed 1 vs {fork}** (steps to 300): **Slower than their median seed**; not reached "
        "within 400,000 steps.",
        f"**seed 2 vs {fork}** (steps to 300): **Fewer steps**; step 300,000.",
    ):
        assert f"- {line}\n" in readme, line
    assert "| 100-episode training mean >= 300 | after 200 episodes (step 200,000) | not reached " \
           "(censored at 400 episodes; best 250.5) |" in readme
    assert (
        "first evaluated at 300 or more at step 280,000 (seed 0), 590,000 (seed 1), 320,000 (seed 2), "
        "395,000 (seed 3), 215,000 (seed 4); median 320,000."
    ) in readme
    assert "## Warnings\n\nNone." in readme  # seed 0 stopping early is by design
    assert (
        "| Status | target: the 100-episode training mean reached 300 | "
        "step limit (400,000 steps) |"
    ) in readme
    assert "| 100-episode training mean >= 300 | after 200 episodes (step 200,000) | not reached " \
           "(censored at 400 episodes; best 250.5) |" in readme
    assert (
        "| Env steps/s (wall time of the run) | 50.0 (4,000 s) | 50.0 (8,000 s) | 40.0 (10,000 s) |"
    ) in readme
    assert "| Machine | cpu: synthetic; cores: 2; torch: 2.13.0+cpu; commit: abc1234 |" in readme
    assert "| Target return (stops a run) | 300, the mean of the last 100 training episodes |" in readme
    assert "## The walker" not in readme


def test_a_run_that_stops_before_the_fork_median_is_not_called_slower(tmp_path):
    tidy, episodes = walker_tables(seeds=(1,))
    tidy = tidy[tidy["step"] <= 200_000]
    episodes = episodes[episodes["step"] <= 200_000]
    meta = walker_meta(seeds=(1,)) | {"steps": 300_000}
    results = write_study(tmp_path / "r", tidy, episodes, meta)
    readme = (write_walker_report(results, tmp_path / "o") / "README.md").read_text()
    assert "(steps to 300): **Stopped too early to tell**; not reached within 200,000 steps." in readme
    assert "ended at step 200,000, before the step limit of 300,000; trial status finished" in readme


def test_write_then_check_passes_and_edits_are_caught(report, tmp_path, capsys):
    results, out = report
    for name in ("tidy.csv", "episodes.csv", "meta.json", "milestones.csv", "README.md"):
        assert (out / name).is_file(), name
    for name in ("training_episodes.png", "evaluations.png"):
        assert (out / "figures" / name).stat().st_size > 10_000, name
    assert check_walker_report(results, out) == []
    assert check_walker_report(out / "tidy.csv", out) == []  # it regenerates from itself
    assert main(["walker-check", str(out / "tidy.csv"), "--out", str(out)]) == 0
    assert check_walker_report(results, out, threshold=250.0)[0].startswith("README.md differs")

    stale = tmp_path / "stale"
    write_walker_report(results, stale)
    milestones = (stale / "milestones.csv").read_text()
    (stale / "milestones.csv").write_text(milestones.replace(",200,", ",201,", 1))
    readme = (stale / "README.md").read_text()
    (stale / "README.md").write_text(readme.replace("seed 0", "seed zero", 1))
    capsys.readouterr()
    assert main(["walker-check", str(results), "--out", str(stale)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{stale} is out of date: README.md differs")
    assert "milestones.csv differs (first at line 2)" in err[0]


def test_figures_are_deterministic(report, tmp_path):
    results, out = report
    again = write_walker_report(results, tmp_path / "again")
    for name in ("training_episodes.png", "evaluations.png"):
        assert (again / "figures" / name).read_bytes() == (out / "figures" / name).read_bytes()


def test_gif_section_follows_gif_json(results, tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    gif = {"gif": "walker.gif", "seed": 0, "return": 312.34, "length": 1044,
           "actor": "actor_seed0.pt", "command": "python -m algos.evaluate --gif walker.gif"}
    (out / "gif.json").write_text(json.dumps(gif))
    for name in ("walker.gif", "actor_seed0.pt", "actor_seed2.pt"):
        (out / name).write_bytes(b"x")
    readme = (write_walker_report(results, out) / "README.md").read_text()
    assert "## The walker\n\n![walker](walker.gif)\n" in readme
    assert "return 312.3, 1,044 steps. Made with `python -m algos.evaluate --gif walker.gif`." in readme
    assert "Actors in this folder: `actor_seed0.pt`, `actor_seed2.pt`." in readme
    assert check_walker_report(out / "tidy.csv", out) == []
    (out / "gif.json").unlink()
    assert check_walker_report(out / "tidy.csv", out)[0].startswith("README.md differs")
    assert "## The walker" not in (write_walker_report(results, out) / "README.md").read_text()


def test_reference_none_leaves_out_the_fork_comparison(results, tmp_path):
    readme = (write_walker_report(results, tmp_path / "o", reference=None) / "README.md").read_text()
    assert "FORK authors' TD3-FORK median" not in readme
    assert "--reference none" in readme
    assert check_walker_report(tmp_path / "o" / "tidy.csv", tmp_path / "o", reference=None) == []


@pytest.mark.slow  # ten command runs in subprocesses
def test_bad_input_is_one_line_and_exit_2_before_any_work(results, tmp_path):
    out = tmp_path / "o"
    assert_one_line_error(run_cli("walker", tmp_path / "nowhere", "--out", out), "does not exist")
    bare = tmp_path / "bare"
    bare.mkdir()
    (results / "tidy.csv").rename(bare / "tidy.csv")
    assert_one_line_error(run_cli("walker", bare, "--out", out), "no episodes.csv")
    assert_one_line_error(run_cli("walker", results.parent / "results", "--out", out), "no results in")
    tidy, episodes = walker_tables()
    good = write_study(tmp_path / "good", tidy, episodes, walker_meta())
    assert_one_line_error(
        run_cli("walker", good, "--out", out, "--threshold", "-5"), "threshold must be a non-negative"
    )
    assert_one_line_error(run_cli("walker", good, "--out", out, "--threshold", "nan"), "finite")
    assert_one_line_error(
        run_cli("walker", good, "--out", out, "--reference", tmp_path / "missing"), "does not exist"
    )
    assert_one_line_error(run_cli("walker-check", good, "--out", out, "--threshold", "x"), "invalid float")
    two = write_study(tmp_path / "two", pd.concat([tidy, tidy.assign(variant="td3")]), episodes)
    assert_one_line_error(run_cli("walker", two, "--out", out), "one variant on one env")
    (good / "gif.json").write_text("{")
    (out).mkdir()
    (out / "gif.json").write_text("{")
    assert_one_line_error(run_cli("walker", good, "--out", out), "gif.json is not valid JSON")
    assert sorted(p.name for p in out.iterdir()) == ["gif.json"]  # nothing written


def test_api_errors_are_analysis_errors(results, tmp_path):
    with pytest.raises(AnalysisError, match="threshold"):
        write_walker_report(results, tmp_path / "o", threshold=-1.0)
    with pytest.raises(AnalysisError, match="no training episodes for seed 2"):
        episodes = pd.read_csv(results / "episodes.csv")
        episodes[episodes["seed"] != 2].to_csv(results / "episodes.csv", index=False)
        analyse_walker(results)
    assert not (tmp_path / "o").exists()


def test_parquet_results_regenerate_from_the_csv_copy(tmp_path):
    tidy, episodes = walker_tables()
    results = write_study(tmp_path / "results", tidy, episodes, walker_meta())
    tidy.to_parquet(results / "tidy.parquet", index=False)  # as the harness writes it; preferred
    out = write_walker_report(results, tmp_path / "report")
    assert check_walker_report(out / "tidy.csv", out) == []


def test_without_meta_or_wall_time_the_report_says_unknown(tmp_path):
    tidy, episodes = walker_tables(seeds=(0,))
    results = write_study(tmp_path / "results", tidy.drop(columns="wall_time_s"), episodes)
    out = write_walker_report(results, tmp_path / "report", reference=None)
    readme = (out / "README.md").read_text()
    assert "| meta.json | absent: setup fields are unknown |" in readme
    assert "| Status | unknown (no meta.json) |" in readme
    assert "Env steps/s" not in readme
    assert "steps_per_sec" not in (out / "milestones.csv").read_text()
    assert check_walker_report(out / "tidy.csv", out, reference=None) == []


def test_runs_stopped_by_the_target_are_said_to_be_censored(report):
    _, out = report
    readme = (out / "README.md").read_text()
    assert "**Seed 0 was stopped by the target rule**: a run ends at the first training episode" in readme
    assert "every milestone that needs later episodes is censored at the stop" in readme
    # Seed 0 had its 100-episode streak before the stop: a milestone, not a censored one.
    assert "| First 100 consecutive training episodes >= 300 | from episode 101 | none | none |" in readme


def test_a_target_stop_before_a_streak_is_censored_not_none(tmp_path):
    tidy, episodes = walker_tables(seeds=(0,))
    episodes.loc[episodes["episode"] == 150, "return"] = 0.0  # breaks the streak at 150...
    episodes.loc[episodes["episode"] > 150, "return"] = 400.0  # ... the mean still gets there
    stop = int(np.flatnonzero(episodes["return"].rolling(100).mean().to_numpy() >= 300)[0]) + 1
    episodes = episodes[episodes["episode"] <= stop]
    tidy = tidy[tidy["step"] <= stop * EPISODE_LENGTH]
    results = write_study(tmp_path / "r", tidy, episodes, walker_meta(seeds=(0,)))
    readme = (write_walker_report(results, tmp_path / "out") / "README.md").read_text()
    assert f"| censored: stopped at episode {stop:,} |" in readme
    assert ("(first of 100 consecutive training episodes >= 300): **Censored: the target rule "
            "stopped it**; longest streak") in readme and f"by episode {stop:,}." in readme


def test_same_config_study_is_checked_and_its_collapse_named(results, tmp_path):
    tidy = pd.read_csv(results / "tidy.csv")
    other = tidy[tidy["seed"].isin([0, 1])].copy()  # seeds 0 and 1: the same runs ...
    other.loc[(other["seed"] == 1) & (other["step"] == 2 * EVAL_EVERY), "eval_return_mean"] += 1.0
    collapse = tidy[tidy["seed"] == 0].assign(seed=5, trial_id="other/seed5").copy()
    collapse.loc[collapse["step"] == collapse["step"].max(), "eval_return_mean"] = -40.0  # 330 -> -40
    other = pd.concat([other, collapse], ignore_index=True)
    folder = write_study(tmp_path / "other", other.assign(study="components"))
    out = write_walker_report(results, tmp_path / "out", same_config=str(folder))
    readme = (out / "README.md").read_text()
    assert "## The same config in another study" in readme
    assert "Seed 0 is in both: its evaluations agree exactly up to step 200,000." in readme
    assert "Seed 1 is in both, but its evaluations differ from step 40,000" in readme
    assert (
        "seed 5 (not run in this report) reached 300 at step 180,000 (best evaluation 330.0) and "
        "then collapsed to -40.0 at step 200,000 (a drop of 370.0 from its best)"
    ) in readme
    assert "--same-config " in readme  # kept in the regenerate command
    assert check_walker_report(results, tmp_path / "out", same_config=str(folder)) == []
    with pytest.raises(AnalysisError, match="has no runs of td3-fork-bc"):
        write_walker_report(results, tmp_path / "x", same_config=str(write_study(
            tmp_path / "o2", other.assign(variant="td3"))))


def test_reference_curves_stop_at_the_last_step(report):
    _, out = report
    readme = (out / "README.md").read_text()
    assert "median and min-max, up to step 400,000, the last step of these runs." in readme
