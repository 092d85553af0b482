"""The Hardcore report: its milestones on tiny synthetic runs with known answers, the fall
summaries on a hand-made fall evaluation, what two runs per arm can tell, the report's
regeneration and its bad input."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from analysis.__main__ import main
from analysis.numbers.errors import AnalysisError
from analysis.numbers.formats import display_path
from analysis.numbers.hardcore_analysis import analyse_hardcore
from analysis.numbers.hardcore_falls import load_falls
from analysis.writing.headline import render_reports_index
from analysis.writing.long_run import check_hardcore_report, write_hardcore_report
from analysis.writing.report_kind import regenerate_args

ENV = "BipedalWalkerHardcore-v3"


def _episodes(returns, length):
    returns = np.asarray(returns, float)
    n = len(returns)
    return pd.DataFrame({"episode": np.arange(1, n + 1), "step": length * np.arange(1, n + 1),
                         "return": returns, "length": length, "fell": 1, "stored": 1})


RUNS = {  # (variant, seed): (training returns, episode length, evaluation means)
    ("td3-fork", 0): (np.r_[np.full(100, -100.0), np.full(100, 300.0), np.zeros(50)], 10,
                      [-100.0, 50.0, 20.0, 140.0]),
    ("td3-fork", 1): (np.arange(1, 1801) / 10, 2, [-90.0, 3.0, 0.0, 0.0]),
    ("td3-fork-bc", 0): (np.full(99, 250.0), 10, [-80.0, 1.0, 2.0, 0.0]),
    ("td3-fork-bc", 1): (np.r_[np.full(99, 299.99), [300.0]], 10, [-70.0, 2.0, 4.0, 6.0]),
}


FINISHED = "2026-01-02T00:00:00+00:00"


def _study(folder, finished=FINISHED, env=ENV, episodes=True, seeds=(0, 1)):
    tidy, eps = [], []
    for (variant, seed), (returns, length, evals) in RUNS.items():
        steps = np.linspace(0, length * len(returns), len(evals)).astype(int)
        tidy.append(pd.DataFrame({
            "study": "components", "variant": variant, "env": env, "seed": seed, "step": steps,
            "episode": (steps // length).astype(int), "eval_return_mean": evals,
            "eval_return_std": np.arange(len(evals), dtype=float) + seed,
            "trial_id": f"{variant}-{seed}",
            "status": "finished" if finished else "unfinished", "wall_time_s": 100.0 + steps}))
        eps.append(_episodes(returns, length).assign(study="components", variant=variant,
                                                     env=env, seed=seed))
    folder.mkdir(parents=True, exist_ok=True)
    pd.concat(tidy).to_csv(folder / "tidy.csv", index=False)
    if episodes:
        pd.concat(eps).to_csv(folder / "episodes.csv", index=False)
    (folder / "meta.json").write_text(json.dumps({
        "study": "components", "budget": "paper", "seeds": list(seeds),
        "variants": ["td3-fork", "td3-fork-bc"], "envs": [env], "steps": 3000000,
        "episodes": 1800, "steps_by_env": {env: 3000000}, "episodes_by_env": {env: 1800},
        "eval": {"every": 5000, "episodes": 10}, "finished": finished,
        "exported": {"at": "2026-01-01T00:00:00+00:00"}}))
    return folder


def test_milestones_on_runs_with_known_answers(tmp_path):
    h = analyse_hardcore(_study(tmp_path / "study"), tmp_path / "out")
    m = h.milestones.set_index(["variant", "seed"])
    a = m.loc[("td3-fork", 0)]
    assert (a["first_episode_at_threshold"], a["first_episode_step"]) == (101, 1010)
    assert (a["best_train_mean"], a["best_train_mean_episode"], a["best_train_mean_step"]) == (
        300.0, 200, 2000)
    assert a["frac_last_100_at_threshold"] == 0.5 and a["train_mean_last_100"] == 150.0
    assert math.isnan(a["train_mean_at_study_episodes"]) and pd.isna(a["step_at_study_episodes"])
    assert a["final_return"] == pytest.approx((50 + 20 + 140) / 3)
    assert (a["last_eval"], a["last_eval_std"], a["last_eval_step"]) == (140.0, 3.0, 2500)
    assert (a["steps"], a["episodes"]) == (2500, 250)
    b = m.loc[("td3-fork", 1)]
    assert b["train_mean_at_study_episodes"] == pytest.approx(175.05)
    assert b["step_at_study_episodes"] == 3600
    assert (b["best_train_mean_episode"], b["frac_last_100_at_threshold"]) == (1800, 0.0)
    assert pd.isna(b["first_episode_at_threshold"])
    c = m.loc[("td3-fork-bc", 0)]  # 99 episodes: no full window
    assert math.isnan(c["best_train_mean"]) and math.isnan(c["frac_last_100_at_threshold"])
    assert pd.isna(c["best_train_mean_episode"])
    d = m.loc[("td3-fork-bc", 1)]  # exactly 100: one window; 300 counts, 299.99 does not
    assert d["frac_last_100_at_threshold"] == 0.01 and d["first_episode_at_threshold"] == 100
    assert d["best_train_mean"] == pytest.approx(299.9901) and d["best_train_mean_episode"] == 100
    assert m.loc[("td3-fork", 1), "stop_reason"] == "episode_limit"
    assert m.loc[("td3-fork", 0), "stop_reason"] == "early"
    progress = h.progress.set_index(["variant", "seed"])
    assert (progress["status"] == "finished").all()
    assert progress.loc[("td3-fork", 0), "episode_limit"] == 1800


@pytest.mark.parametrize("seeds, finished, named", [
    ((0, 1, 2), FINISHED, "2 of 6 planned runs"),  # seed 2 planned, no data yet
    ((0, 1), None, "4 of 4 planned runs"),  # every run still training
])
def test_runs_not_finished_are_refused_for_the_progress_page(tmp_path, seeds, finished, named):
    with pytest.raises(AnalysisError) as error:
        analyse_hardcore(_study(tmp_path / "study", finished, seeds=seeds), tmp_path / "out")
    message = str(error.value)
    assert named in message and "python -m ablations.progress" in message
    assert ("td3-fork seed 2: pending" in message) == (2 in seeds)
    assert ("td3-fork seed 0: unfinished" in message) == (finished is None)


def test_two_runs_per_arm_give_a_g_and_the_seeds_a_test_needs(tmp_path):
    h = analyse_hardcore(_study(tmp_path / "study"), tmp_path / "out")
    e = h.evidence.set_index("metric").loc["final_return"]
    # td3-fork-bc: final returns 1.0 and 4.0; td3-fork: 70.0 and 1.0
    assert (e["values_variant"], e["values_baseline"]) == ("1 4", "70 1")
    x, y = np.array([1.0, 4.0]), np.array([70.0, 1.0])
    pooled = math.sqrt((np.var(x, ddof=1) + np.var(y, ddof=1)) / 2)
    assert e["hedges_g"] == pytest.approx((1 - 3 / 7) * (x.mean() - y.mean()) / pooled)
    # |g| = 0.55 at 0.05 and 80% power: about 2 (1.96 + 0.84)^2 / g^2 = 53 seeds per arm
    assert e["hedges_g"] == pytest.approx(-0.546, abs=1e-3)
    assert 50 <= e["seeds_needed"] <= 60


def _falls_folder(folder):
    """Four episodes of td3-fork seed 0's best actor on course 0 (stump, pit, stairs):
    fell at the pit, finished, stopped at the stump, fell on open ground after the stump."""
    folder.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"course": 0, "course_seed": 7, "number": [1, 2, 3],
                  "kind": ["stump", "pit", "stairs"], "size": ["2 high", "3 wide", "up, 3 steps"],
                  "first": [20, 30, 40], "last": [21, 34, 51], "x_start": [9.3, 14.0, 18.7],
                  "x_end": [10.3, 16.3, 24.3]}).to_csv(folder / "courses.csv", index=False)
    pd.DataFrame({
        "variant": "td3-fork", "env": ENV, "seed": 0, "actor": "best", "actor_step": 5000,
        "course": 0, "course_seed": 7, "return": [-100.0, 300.0, -20.0, -110.0],
        "length": [300, 1500, 2000, 200],
        "outcome": ["fell", "finished", "time-limited", "fell"],
        "hull_x": [14.0, 89.0, 9.0, 12.0], "max_hull_x": [14.0, 89.0, 9.0, 12.0],
        "course_fraction": [0.11, 1.01, 0.05, 0.09], "under_hull": "grass",
        "obstacle": ["pit", "none", "stump", "none"],
        "obstacle_size": ["3 wide", "", "2 high", ""], "obstacle_number": [2, None, 1, None],
        "obstacles_passed": [1, 3, 0, 1]}).to_csv(folder / "falls.csv", index=False)
    (folder / "falls.json").write_text(json.dumps({"episodes": 4, "course_seed": 0}))
    return folder


def test_falls_per_obstacle_reached_and_the_outcomes(tmp_path):
    falls = load_falls(_falls_folder(tmp_path / "out"), ["td3-fork", "td3-fork-bc"])
    o = falls.outcomes.iloc[0]
    assert (o["episodes"], o["fell"], o["time_limited"], o["finished"]) == (4, 2, 1, 1)
    # Clopper-Pearson 95% for 2 of 4: [0.0676, 0.9324]
    assert (o["fell_ci_low"], o["fell_ci_high"]) == pytest.approx((0.0676, 0.9324), abs=1e-4)
    assert o["distance_median"] == pytest.approx(0.10)
    table = falls.obstacles.set_index(["kind", "size"])
    # reached: the stump by all four, the pit by the first two, the stairs by the finisher
    assert table.loc[("stump", ""), ["reached", "falls"]].tolist() == [4, 0]
    assert table.loc[("pit", ""), ["reached", "falls", "falls_per_reached"]].tolist() == [2, 1, 0.5]
    assert table.loc[("stairs", ""), ["reached", "falls"]].tolist() == [1, 0]
    assert table.loc[("pit", "3 wide"), "falls"] == 1
    assert table.loc[("none", ""), ["falls", "share_of_falls"]].tolist() == [1, 0.5]
    assert table.loc[("pit", ""), "share_of_falls"] == 0.5


def test_the_report_regenerates_and_its_check_sees_a_change(tmp_path):
    study, out = _study(tmp_path / "study"), _falls_folder(tmp_path / "report")
    write_hardcore_report(study, out)
    readme = (out / "README.md").read_text()
    assert "in progress" not in readme.lower() and "Every planned run has finished." in readme
    assert "**Two runs per arm is an anecdote**" in readme
    assert "this report has 2 runs of td3-fork and 2 runs of td3-fork-bc." in readme
    assert "| pit | " in readme and "1/2 = 0.50 [" in readme
    for name in ("training", "evaluations", "distance", "obstacles"):
        assert (out / "figures" / f"{name}.png").is_file()
    args = regenerate_args(readme, check=True)
    assert args[0] == "hardcore-check" and args[-2:] == ["--out", display_path(out)]
    assert check_hardcore_report(out / "tidy.csv", out) == []
    (out / "falls_by_run.csv").write_text("changed\n")
    assert check_hardcore_report(out / "tidy.csv", out) == ["falls_by_run.csv differs (first at line 1)"]
    (out / "falls.csv").unlink()
    (out / "courses.csv").unlink()
    problems = check_hardcore_report(out / "tidy.csv", out)
    assert "README.md differs" in problems[0] and "falls_by_run.csv should not exist" in problems


def test_the_readme_block_names_the_runs_and_what_they_cannot_tell(tmp_path):
    write_hardcore_report(_study(tmp_path / "study"), tmp_path / "reports" / "hardcore",
                          render_figures=False)
    index = render_reports_index(tmp_path)
    part = index.split("### Does BC help TD3-FORK on Hardcore?\n", 1)[1].split("\n### ", 1)[0]
    lines = [x for x in part.splitlines() if x]
    assert lines[0].startswith("`td3-fork` and `td3-fork-bc` on BipedalWalkerHardcore-v3, 2 seeds")
    assert any(x.startswith("| td3-fork s0 | finished | 2,500 of ") and "| 250 of 1,800 |" in x
               for x in lines)  # the report's progress table
    assert any("anecdote" in x for x in lines)


def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    def refused(args, message):
        assert main(["hardcore", *map(str, args)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("error: ") and message in err, err

    out = tmp_path / "out"
    normal = _study(tmp_path / "normal", env="BipedalWalker-v3")
    refused([normal, "--out", out], "covers BipedalWalkerHardcore-v3")
    refused([_study(tmp_path / "noeps", episodes=False), "--out", out], "needs the training episodes")
    refused([_study(tmp_path / "open", None), "--out", out], "4 of 4 planned runs in ")
    study = _study(tmp_path / "study")
    refused([study, "--out", out, "--threshold", "nan"], "threshold must be")
    refused([tmp_path / "nowhere", "--out", out], "does not exist")
    assert not out.exists()
    falls = _falls_folder(tmp_path / "bad")
    bad = pd.read_csv(falls / "falls.csv")
    bad.assign(outcome="flew").to_csv(falls / "falls.csv", index=False)
    refused([study, "--out", falls], "unknown outcome 'flew'; valid: fell, time-limited, finished")
    bad.assign(seed=7).to_csv(falls / "falls.csv", index=False)
    refused([study, "--out", falls], "has runs the study does not: td3-fork seed 7")
    bad.to_csv(falls / "falls.csv", index=False)
    (falls / "courses.csv").unlink()
    refused([study, "--out", falls], "has no courses.csv beside it")
    assert not (falls / "README.md").exists()
    with pytest.raises(AnalysisError):
        analyse_hardcore(normal, out)


@pytest.mark.parametrize("variant, baseline", [([0.0, 0.0], [0.0, 0.0]),  # all the same
                                               ([0.0, 0.0], [0.1, 0.1])])  # the same per arm
def test_an_evidence_line_without_spread_plans_nothing(variant, baseline):
    from types import SimpleNamespace

    from analysis.numbers import verdict_records
    from analysis.numbers.hardcore_analysis import _evidence_row
    from analysis.writing.verdicts import records, sentence

    row = _evidence_row("finish_rate_best", "fraction finished", {"b": variant, "a": baseline},
                        "b", "a")
    h = SimpleNamespace(evidence=pd.DataFrame([row]), threshold=300.0,
                        study=SimpleNamespace(tidy=pd.DataFrame({"env": ["E"]})))
    [line] = [sentence(r) for r in records(verdict_records.hardcore(h))]
    assert "**No test: no spread to plan from** with 2 vs 2 seeds" in line
    assert "n/a" not in line and "seeds per side" not in line


def test_the_run_time_says_which_actors_an_earlier_command_ran():
    from analysis.writing.hardcore_sections import _last_command

    assert _last_command({"wall_time_s": 812.5}) == "the whole evaluation 812.5 s"
    meta = {"wall_time_s": 240.0, "reused": ["a seed 0 best"] * 6, "evaluated": [{}] * 8}
    assert _last_command(meta) == (
        "the last command 240.0 s: it ran 2 of the 8 actors and reused the episodes of 6 from "
        "an earlier one on the same actor files, counted here with the time they took then")
    carried = [{"carried_from": "reports/hardcore"}] * 8
    meta = {"wall_time_s": 47.3, "reused": ["a seed 0 best"] * 4, "evaluated": [{}] * 8 + carried}
    assert _last_command(meta) == (
        "the last command 47.3 s: it ran 4 of the 16 actors and reused the episodes of 4 from "
        "an earlier one on the same actor files and carried those of 8 (above), counted here "
        "with the time they took then")
    meta = {"wall_time_s": 9.0, "reused": [], "evaluated": [{}] * 2 + carried[:2]}
    assert _last_command(meta).startswith("the last command 9.0 s: it ran 2 of the 4 actors "
                                          "and carried those of 2 (above), counted")
    meta = {"wall_time_s": 30.0, "reused": ["a seed 0 best"], "resumed": ["a seed 1 best"] * 2,
            "evaluated": [{}] * 5}
    assert _last_command(meta) == (
        "the last command 30.0 s: it ran 2 of the 5 actors and reused the episodes of 1 from "
        "an earlier one on the same actor files and resumed those of 2 that an interrupted run "
        "of it had finished, counted here with the time they took then")


def test_carried_episodes_are_told_per_folder_with_that_folder_s_setting():
    from analysis.writing.hardcore_sections import _carried

    assert _carried({"evaluated": [{"variant": "a", "seed": 0, "actor": "best"}]}) == ""
    here = {"episodes": 100, "box2d_world": "new each episode"}
    old = {"episodes": 100}  # before the setting was recorded: one world per actor
    meta = {"setting": here, "evaluated": [
        {"variant": "a", "seed": 2, "actor": "best"},
        {"variant": "a", "seed": 0, "actor": "best", "carried_from": "reports/one",
         "carried_setting": old},
        {"variant": "b", "seed": 1, "actor": "final", "carried_from": "reports/two",
         "carried_setting": here},
        {"variant": "b", "seed": 0, "actor": "final", "carried_from": "reports/one",
         "carried_setting": old}]}
    one, two = _carried(meta).strip().split(". The ")
    assert one.startswith("The episodes of 2 actors (a seed 0 best, b seed 0 final) come from "
                          "the earlier evaluation in `reports/one`")
    assert "another setting (box2d_world); it ran each actor's courses in one Box2D world" in one
    assert two.startswith("episodes of 1 actor (b seed 1 final) come from the earlier "
                          "evaluation in `reports/two`")
    assert "another setting" not in two and two.endswith("the same courses.")
