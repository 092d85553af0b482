"""Run reuse (``python -m ablations run ... --reuse DIR``): which earlier trials a study takes
instead of running them, and that their rows arrive unchanged. No Ray: a grid whose every
trial is reused writes its tables without starting it (the Ray path is in
tests/test_ablations_tune.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from ablations import reuse, tune
from ablations.__main__ import main
from ablations.studies import plan
from algos.config import make_config
from algos.loop import train
from tests.test_ablations_merge import make_part

REPO = Path(__file__).resolve().parents[1]
MEASURED = ["step", "episode", "eval_return_mean", "eval_return_std", "critic_loss"]


def _plan(study="components", variants=None, seeds=2, steps=None, overrides=None):
    return plan(study, "quick", envs=["BipedalWalker-v3"], seeds=seeds, steps=steps,
                variants=variants, overrides=overrides, check_envs=False)


def _write(tmp_path, p, reused):
    outcome = tune.run(p, out=tmp_path / "out", command="pytest", reused=reused)
    assert outcome.exit_code == 0
    return tmp_path / "out" / p.study.name


def test_a_grid_runs_only_the_trials_it_cannot_reuse(tmp_path):
    src = make_part(tmp_path / "a", ["td3"], steps=10000)
    p = _plan(variants=["td3", "td3-bc"], steps=10000)
    found = reuse.reuse(p, [src])
    assert [r.key for r in found] == ["td3/BipedalWalker-v3/s0", "td3/BipedalWalker-v3/s1"]
    left = p.without({r.key for r in found})
    assert [(t.variant, t.seed) for t in left.trials] == [("td3-bc", 0), ("td3-bc", 1)]
    assert tune._param_space(left)["run"]["grid_search"] == [
        {"variant": "td3-bc", "env": "BipedalWalker-v3", "seed": 0},
        {"variant": "td3-bc", "env": "BipedalWalker-v3", "seed": 1}]


def test_reused_rows_are_byte_identical_to_the_source(tmp_path):
    src = make_part(tmp_path / "a", ["td3", "td3-bc"], steps=10000)
    p = _plan(variants=["td3", "td3-bc"], steps=10000)
    out = _write(tmp_path, p, reuse.reuse(p, [src]))
    for name in ("tidy.csv", "episodes.csv"):
        assert (out / name).read_text() == (src / name).read_text(), name
    meta = json.loads((out / "meta.json").read_text())
    assert (meta["trials"], meta["trials_run"], meta["trials_reused"]) == (4, 0, 4)
    first = meta["reused"][0]
    assert first["source"] == str(src) and first["trial_id"] == "a_00000"
    assert first["commit"] == "aaaaaaa" and first["machine"]["cpu"] == "AMD EPYC"
    # nothing ran here: the study's machine is where its reused runs ran
    assert (meta["machine"]["cpu"], meta["machine"]["commit"]) == ("AMD EPYC", "aaaaaaa")
    assert meta["sessions"][0]["commit"] not in (None, "aaaaaaa")  # this command's checkout
    trials = pd.read_csv(out / "trials.csv")
    assert trials["path"].str.startswith(f"reused from {src}").all()


def test_a_trial_of_another_study_keeps_its_measurements_under_the_new_labels(tmp_path):
    src = make_part(tmp_path / "a", ["td3-fork-bc"], steps=10000)
    p = _plan("init", steps=10000)
    found = reuse.reuse(p, [src])
    assert [r.key for r in found] == ["init=xavier/BipedalWalker-v3/s0",
                                      "init=xavier/BipedalWalker-v3/s1"]
    new = pd.read_csv(_write(tmp_path, p.without({
        t for t in (f"{v}/BipedalWalker-v3/s{s}" for v in ("init=orthogonal", "init=default")
                    for s in (0, 1))}), found) / "tidy.csv")
    old = pd.read_csv(src / "tidy.csv")
    assert set(new["variant"]) == {"init=xavier"} and set(new["init"]) == {"xavier"}
    assert "fork" not in new.columns and set(new["study"]) == {"init"}
    pd.testing.assert_frame_equal(new[MEASURED + ["trial_id"]], old[MEASURED + ["trial_id"]])


@pytest.mark.parametrize("override", [{"lr": 1e-3}, {"tau": 0.01}, {"reward_shaping": False}])
def test_a_trial_whose_config_differs_in_one_field_is_not_reused(tmp_path, override):
    src = make_part(tmp_path / "a", ["td3"], steps=10000, overrides=override)
    assert reuse.reuse(_plan(variants=["td3"], steps=10000), [src]) == []
    # the same source serves a plan with the same override
    assert len(reuse.reuse(_plan(variants=["td3"], steps=10000, overrides=override), [src])) == 2


def test_other_seed_env_or_variant_is_not_reused(tmp_path):
    src = make_part(tmp_path / "a", ["td3"], steps=10000, seeds=1)
    assert reuse.reuse(_plan(variants=["td3-bc"], steps=10000), [src]) == []
    assert [r.key for r in reuse.reuse(_plan(variants=["td3"], seeds=2, steps=10000), [src])] \
        == ["td3/BipedalWalker-v3/s0"]


SHORT = {"warmup": 1000}  # the quick budget's 10000-step warm-up would exceed 5000 steps


def test_a_longer_run_gives_its_prefix_and_a_shorter_one_nothing(tmp_path):
    # evaluations at 0, 5000, 10000
    src = make_part(tmp_path / "a", ["td3"], steps=10000, overrides=SHORT)
    found = reuse.reuse(_plan(variants=["td3"], steps=5000, overrides=SHORT), [src])
    assert [r.needed_steps for r in found] == [5000, 5000]
    assert found[0].record.progress["step"].tolist() == [0, 5000]
    assert found[0].record.episodes["step"].tolist() == [2500, 5000]
    assert reuse.reuse(_plan(variants=["td3"], steps=20000, overrides=SHORT), [src]) == []
    # a budget off the evaluation grid ends with an evaluation the longer run lacks
    assert reuse.reuse(_plan(variants=["td3"], steps=7000, overrides=SHORT), [src]) == []


def test_the_exact_budget_wins_over_a_longer_run(tmp_path):
    long = make_part(tmp_path / "long", ["td3"], steps=10000, overrides=SHORT)
    exact = make_part(tmp_path / "exact", ["td3"], steps=5000, overrides=SHORT)
    found = reuse.reuse(_plan(variants=["td3"], steps=5000, overrides=SHORT), [long, exact])
    assert {r.candidate.source.path for r in found} == {exact}


def test_a_field_the_source_does_not_record_counts_as_its_default(tmp_path):
    src = make_part(tmp_path / "a", ["td3"], steps=10000)
    configs = json.loads((src / "configs.json").read_text())
    for cfg in configs.values():
        del cfg["history"]  # as if the field had been added after the run
    (src / "configs.json").write_text(json.dumps(configs))
    assert len(reuse.reuse(_plan(variants=["td3"], steps=10000), [src])) == 2
    assert reuse.reuse(_plan(variants=["td3"], steps=10000, overrides={"history": 7}), [src]) == []


def test_a_folder_without_configs_json_is_matched_by_its_meta(tmp_path):
    src = make_part(tmp_path / "a", ["td3"], steps=10000, overrides={"lr": 1e-3})
    (src / "configs.json").unlink()
    assert len(reuse.reuse(_plan(variants=["td3"], steps=10000, overrides={"lr": 1e-3}),
                           [src])) == 2
    assert reuse.reuse(_plan(variants=["td3"], steps=10000), [src]) == []


def test_unfinished_trials_are_not_reused(tmp_path):
    src = make_part(tmp_path / "a", ["td3"], steps=10000)
    tidy = pd.read_csv(src / "tidy.csv")
    tidy.loc[tidy["seed"] == 1, "status"] = "unfinished"
    tidy.to_csv(src / "tidy.csv", index=False)
    assert [r.key for r in reuse.reuse(_plan(variants=["td3"], steps=10000), [src])] \
        == ["td3/BipedalWalker-v3/s0"]


def test_sources_are_found_below_a_folder_and_bad_folders_fail_in_one_line(tmp_path, capsys):
    make_part(tmp_path / "store" / "a", ["td3"], steps=10000)
    assert len(reuse.reuse(_plan(variants=["td3"], steps=10000), [tmp_path / "store"])) == 2
    (tmp_path / "empty").mkdir()
    for bad, words in ((tmp_path / "nope", "does not exist"), (tmp_path / "empty", "holds no")):
        code = main(["run", "components", "--budget", "quick", "--envs", "BipedalWalker-v3",
                     "--reuse", str(bad), "--dry-run"])
        err = capsys.readouterr().err
        assert code == 2 and words in err and len(err.strip().splitlines()) == 1


def test_merge_carries_each_parts_reused_trials(tmp_path):
    src = make_part(tmp_path / "a", ["td3"], steps=10000)
    p = _plan(variants=["td3"], steps=10000)
    reused_part = _write(tmp_path, p, reuse.reuse(p, [src]))
    other = make_part(tmp_path / "b", ["td3-bc"], steps=10000)
    assert main(["merge", str(reused_part), str(other), "--out", str(tmp_path / "m")]) == 0
    meta = json.loads((tmp_path / "m" / "meta.json").read_text())
    assert (meta["trials_run"], meta["trials_reused"]) == (2, 2)
    assert [r["part"] for r in meta["reused"]] == [str(reused_part)] * 2
    assert {r["source"] for r in meta["reused"]} == {str(src)}
    other_meta = json.loads((other / "meta.json").read_text())
    other_meta["machine"]["cpu"] = "Intel Xeon"
    (other / "meta.json").write_text(json.dumps(other_meta))
    assert main(["merge", str(reused_part), str(other), "--out", str(tmp_path / "m2")]) == 0
    machine = json.loads((tmp_path / "m2" / "meta.json").read_text())["machine"]
    assert machine["cpu"] == f"AMD EPYC (reused from {src}); Intel Xeon ({other})"
    assert set(json.loads((tmp_path / "m" / "configs.json").read_text())) == {
        f"{v}/BipedalWalker-v3/s{s}" for v in ("td3", "td3-bc") for s in (0, 1)}


def test_the_committed_components_runs_are_the_init_studys_baseline():
    p = plan("init", "quick", envs=["BipedalWalker-v3"], seeds=3, steps=150000, check_envs=False)
    found = reuse.reuse(p, [REPO / "reports" / "components" / "parts"])
    assert [r.key for r in found] == [f"init=xavier/BipedalWalker-v3/s{s}" for s in (0, 1, 2)]
    assert {r.candidate.variant for r in found} == {"td3-fork-bc"}


@pytest.mark.slow  # two training runs
def test_a_longer_runs_prefix_equals_the_shorter_run(tmp_path):
    """What prefix reuse rests on: the first N steps of a seeded run do not depend on its
    budget (Pendulum-v1, td3-fork-bc with its replay and schedule defaults)."""
    tiny = {"env": "Pendulum-v1", "eval_every": 200, "eval_episodes": 1, "warmup": 100,
            "checkpoint_every": 200, "batch_size": 32, "max_episode_steps": 150,
            "hidden": (32, 32), "system_hidden": (32, 32), "reward_hidden": (32, 32)}
    for steps in (400, 800):
        train(make_config("td3-fork-bc", steps=steps, **tiny), tmp_path / str(steps),
              show_progress=False)
    timing = ["steps_per_sec", "wall_time_s"]
    short, long = (pd.read_csv(tmp_path / s / "progress.csv").drop(columns=timing)
                   for s in ("400", "800"))
    pd.testing.assert_frame_equal(short, long[long["step"] <= 400])
    short, long = (pd.read_csv(tmp_path / s / "episodes.csv") for s in ("400", "800"))
    pd.testing.assert_frame_equal(short, long[long["step"] <= 400])
    assert len(long) > len(short) > 0


def test_the_report_says_which_runs_ran_where(tmp_path):
    from analysis.writing.report import ReportOptions, write_report

    src = make_part(tmp_path / "a", ["td3-fork-bc"], steps=10000, commit="1111111")
    p = _plan("init", variants=["init=xavier"], steps=10000)
    baseline = _write(tmp_path, p, reuse.reuse(p, [src]))
    arms = make_part(tmp_path / "b", ["init=orthogonal"], steps=10000, commit="2222222",
                     study="init")
    assert main(["merge", str(baseline), str(arms), "--out", str(tmp_path / "m")]) == 0
    readme = write_report(tmp_path / "m", tmp_path / "r", ReportOptions(reference=None),
                          render_figures=False).joinpath("README.md").read_text()
    rows = readme.split("Where each run ran")[1].split("\n\n")[1].splitlines()[2:]
    assert rows == [
        f"| init=orthogonal s0, s1 | run by part `{arms}` | 2222222 | AMD EPYC |",
        f"| init=xavier s0, s1 | reused from `{src}` (study components, variant td3-fork-bc, "
        "trials a_00000, a_00001) | 1111111 | AMD EPYC |"]
    assert f"| `{baseline}` |" in readme and "| 2 (2 reused) |" in readme
    # the parts table names the commit each part's command ran at, not its sources'
    part_row = next(line for line in readme.splitlines() if line.startswith(f"| `{baseline}` |"))
    session_commit = json.loads((baseline / "meta.json").read_text())["sessions"][0]["commit"]
    assert part_row.split(" | ")[2] == session_commit != "1111111"


def test_a_reused_run_keeps_the_machine_that_trained_it_not_its_folders_joined_one():
    from ablations.reuse import run_machine

    intel = {"cpu": "Intel(R) Xeon(R) Processor", "commit": "aaa1111"}
    amd = {"cpu": "AMD EPYC", "commit": "bbb2222"}
    joined = {"cpu": "AMD EPYC (reused from x); Intel(R) Xeon(R) Processor (part 2)",
              "commit": "aaa1111 (part 2); bbb2222 (reused from x)"}
    meta = {"machine": joined,
            "parts": [{"trials": 2, "trials_reused": 2, "runs": ["v/E/s0", "v/E/s1"],
                       "machine": joined},
                      {"trials": 2, "trials_reused": 0, "runs": ["v/E/s2", "v/E/s3"],
                       "machine": intel}],
            "reused": [{"trial": "v/E/s0", "trial_id": "ab_00000", "commit": "bbb2222",
                        "machine": {"cpu": "AMD EPYC"}}]}
    assert run_machine(meta, "ab_00000", "v/E/s0") == amd  # its own reused entry
    assert run_machine(meta, "cd_00001", "v/E/s3") == intel  # the part that trained it
    assert run_machine({"machine": amd}, "ef_00000", "v/E/s0") == amd  # a plain run's folder


def test_a_trial_is_taken_from_the_folder_that_trained_it_not_one_that_reused_it(tmp_path):
    trained = make_part(tmp_path / "a", ["td3"], steps=10000)
    p = _plan(variants=["td3"], steps=10000)
    second_hand = _write(tmp_path / "b", p, reuse.reuse(p, [trained]))  # reused every trial
    for order in ([second_hand, trained], [trained, second_hand]):
        found = reuse.reuse(p, order)
        assert {str(r.candidate.source.path) for r in found} == {str(trained)}, order


def _origins(folder: Path) -> dict[str, dict | None]:
    meta = json.loads((folder / "meta.json").read_text())
    return {r["trial"]: r.get("origin") for r in meta["reused"]}


def test_a_run_reused_second_hand_names_the_folder_that_trained_it(tmp_path):
    trained = make_part(tmp_path / "a", ["td3"], steps=10000, started="2026-12-01T10:00:00+00:00")
    p = _plan(variants=["td3"], steps=10000)
    second = _write(tmp_path / "b", p, reuse.reuse(p, [trained]))
    # the folder that trained them is its own origin: nothing to add
    assert set(_origins(second).values()) == {None}
    third = _write(tmp_path / "c", p, reuse.reuse(p, [second]))
    command = json.loads((trained / "meta.json").read_text())["command"]
    assert _origins(third) == {f"td3/BipedalWalker-v3/s{s}": {
        "source": str(trained), "study": "components", "variant": "td3", "command": command,
        "started": "2026-12-01T10:00:00+00:00"} for s in (0, 1)}
    # once written, the origin travels on, even when the folder that trained it is gone
    for name in ("meta.json", "tidy.csv", "episodes.csv"):
        (trained / name).unlink()
    fourth = _write(tmp_path / "d", p, reuse.reuse(p, [third]))
    assert _origins(fourth) == _origins(third)
    # and without a written origin, the reuse entry's source is what is known
    fifth = _write(tmp_path / "e", p, reuse.reuse(p, [second]))
    assert set(map(json.dumps, _origins(fifth).values())) == {json.dumps(
        {"source": str(trained), "study": "components", "variant": "td3"})}


def test_a_run_trained_by_a_part_of_a_joined_folder_names_that_part(tmp_path):
    part = make_part(tmp_path / "a", ["td3"], steps=10000, started="2026-12-02T08:00:00+00:00")
    other = make_part(tmp_path / "b", ["td3-bc"], steps=10000)
    assert main(["merge", str(part), str(other), "--out", str(tmp_path / "m")]) == 0
    p = _plan(variants=["td3"], steps=10000)
    reused_again = _write(tmp_path / "c", p, reuse.reuse(p, [tmp_path / "m"]))
    first = _origins(reused_again)["td3/BipedalWalker-v3/s1"]
    assert first == {"source": str(tmp_path / "m"), "study": "components", "variant": "td3",
                     "part": str(part),
                     "command": json.loads((part / "meta.json").read_text())["command"],
                     "started": "2026-12-02T08:00:00+00:00"}


def test_a_folder_that_names_itself_as_a_runs_source_is_followed_once(tmp_path):
    meta = {"study": "components", "reused": [
        {"trial": "td3/E/s0", "trial_id": "x_00000", "source": str(tmp_path),
         "source_study": "components", "source_variant": "td3"}]}
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    assert reuse.origin(tmp_path, meta, "x_00000", "td3/E/s0") == {
        "source": str(tmp_path), "study": "components", "variant": "td3"}
    assert reuse.origin(tmp_path, meta, "y_00000", "td3/E/s1") is None  # its own run


def test_the_report_tells_runs_of_an_earlier_run_of_the_study_from_runs_of_others(tmp_path):
    """A study run again from its committed report (its runs folder lost, say) reuses its
    own earlier runs: the report names the part that trained them and counts them as
    trained by the study; a run the report had from another study names that study."""
    from analysis.writing.report import ReportOptions, write_report

    looks = make_part(tmp_path / "a", ["td3", "td3-bc"], steps=10000, commit="1111111",
                      started="2026-12-03T09:00:00+00:00")
    assert main(["merge", str(looks), "--out", str(tmp_path / "report")]) == 0
    p = _plan(variants=["td3", "td3-bc"], steps=10000)
    again = _write(tmp_path / "c", p, reuse.reuse(p, [tmp_path / "report"]))
    later = make_part(tmp_path / "d", ["td3-fork"], steps=10000, commit="2222222")
    assert main(["merge", str(again), str(later), "--out", str(tmp_path / "m")]) == 0
    tidy = pd.read_csv(tmp_path / "m" / "tidy.csv")
    tidy.assign(wall_time_s=tidy["step"] / 100).to_csv(tmp_path / "m" / "tidy.csv", index=False)
    readme = write_report(tmp_path / "m" / "tidy.csv", tmp_path / "r",
                          ReportOptions(reference=None),
                          render_figures=False).joinpath("README.md").read_text()
    rows = readme.split("Where each run ran")[1].split("\n\n")[1].splitlines()[2:]
    command = json.loads((looks / "meta.json").read_text())["command"]
    assert rows == [
        f"| td3-fork s0, s1 | run by part `{later}` | 2222222 | AMD EPYC |",
        f"| td3 s0, s1; td3-bc s0, s1 | trained by this study's part `{looks}` (started "
        f"2026-12-03T09:00:00+00:00, command `{command}`), reused from `{tmp_path / 'report'}` "
        "(trials a_00000, a_00001, a_00002, a_00003) | 1111111 | AMD EPYC |"]
    run_time = next(line for line in readme.splitlines() if line.startswith("| Run time"))
    assert "6 runs" in run_time and "reused from earlier results" not in run_time
    # another study's part: named with its study, and the runs count as reused
    meta = json.loads((tmp_path / "m" / "meta.json").read_text())
    for r in meta["reused"]:
        r["origin"]["study"] = "init"
    (tmp_path / "m" / "meta.json").write_text(json.dumps(meta))
    readme = write_report(tmp_path / "m" / "tidy.csv", tmp_path / "r2",
                          ReportOptions(reference=None),
                          render_figures=False).joinpath("README.md").read_text()
    assert (f"| td3 s0, s1 | reused from `{tmp_path / 'report'}` (study components, variant "
            f"td3, trials a_00000, a_00001); trained by study init's part `{looks}` (started "
            "2026-12-03T09:00:00+00:00, command `") in readme
    run_time = next(line for line in readme.splitlines() if line.startswith("| Run time"))
    assert "reused from earlier results: 4 runs" in run_time
