"""Other libraries' results: SB3 / RL Zoo ``evaluations.npz`` (and ``monitor.csv``) into the
tidy schema, rliable's score layout out, and an imported baseline in a study's report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import AnalysisError
from analysis.__main__ import main
from analysis.numbers.export import rliable_scores
from analysis.numbers.formats import display_path
from analysis.numbers.importers import read_sb3

from .conftest_analysis import components_meta, components_tables, write_study

ENV = "BipedalWalker-v3"
MONITOR = '#{"t_start": 1700000000.0, "env_id": "BipedalWalker-v3"}\nr,l,t\n'


def write_run(folder: Path, timesteps, results, monitor: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "evaluations.npz", timesteps=np.asarray(timesteps),
             results=np.asarray(results, dtype=float),
             ep_lengths=np.full(np.shape(results), 1600))
    if monitor is not None:
        (folder / "0.monitor.csv").write_text(MONITOR + monitor)
    return folder


@pytest.fixture
def zoo(tmp_path) -> Path:
    """RL Zoo's layout: logs/<algo>/<env>_<N>/evaluations.npz."""
    logs = tmp_path / "logs"
    write_run(logs / "td3" / f"{ENV}_10", [5000, 10000], [[0.0, 2.0], [10.0, 30.0]])
    write_run(logs / "td3" / f"{ENV}_2", [5000, 10000, 15000],
              [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 12.0]],
              monitor="-100.5,4000,1.5\n-50.0,3000,2.5\n10.0,5000,4.0\n")
    write_run(logs / "td3" / f"{ENV}_1", [5000], [[-5.0]])
    write_run(logs / "sac" / "Pendulum-v1_1", [1000, 2000], [[-900.0], [-300.0]])
    return logs


def test_evaluations_npz_become_tidy_rows_with_runs_in_experiment_order(zoo, tmp_path, capsys):
    assert main(["import", str(zoo), "--out", str(tmp_path / "sb3")]) == 0
    assert "(sb3)" in capsys.readouterr().out
    tidy = pd.read_csv(tmp_path / "sb3" / "tidy.csv")
    td3 = tidy[tidy["variant"] == "sb3-td3"]
    # seeds: the runs' order by experiment id (1, 2, 10), not by name
    assert td3.groupby("seed")["source_file"].first().tolist() == [
        f"td3/{ENV}_1/evaluations.npz", f"td3/{ENV}_2/evaluations.npz",
        f"td3/{ENV}_10/evaluations.npz"]
    run = td3[td3["seed"] == 1]
    assert run["step"].tolist() == [5000, 10000, 15000]
    assert run["eval_return_mean"].tolist() == [2.0, 5.0, 9.0]
    np.testing.assert_allclose(run["eval_return_std"], [np.sqrt(2 / 3), np.sqrt(2 / 3),
                                                        np.sqrt(14 / 3)])
    assert run["episode"].tolist() == [1, 2, 3]  # monitor episodes ended by 4000, 7000, 12000
    assert td3[td3["seed"] == 2]["eval_return_mean"].tolist() == [1.0, 20.0]
    assert td3[td3["seed"] == 0]["episode"].isna().all()  # no monitor file
    sac = tidy[tidy["variant"] == "sb3-sac"]
    assert sac[["env", "seed", "step", "eval_return_mean"]].values.tolist() == [
        ["Pendulum-v1", 0, 1000, -900.0], ["Pendulum-v1", 0, 2000, -300.0]]
    assert set(tidy["study"]) == {"sb3"}

    episodes = pd.read_csv(tmp_path / "sb3" / "episodes.csv")
    assert episodes[["variant", "env", "seed", "episode", "step", "return", "length"]].values.tolist() == [
        ["sb3-td3", ENV, 1, 1, 4000, -100.5, 4000], ["sb3-td3", ENV, 1, 2, 7000, -50.0, 3000],
        ["sb3-td3", ENV, 1, 3, 12000, 10.0, 5000]]
    meta = json.loads((tmp_path / "sb3" / "meta.json").read_text())
    assert meta["variants"] == ["sb3-td3", "sb3-sac"] and meta["envs"] == [ENV, "Pendulum-v1"]
    assert meta["runs"][f"sb3/sb3-td3/{ENV}/seed2"] == f"td3/{ENV}_10/evaluations.npz"
    assert meta["eval"] == {"episodes": [1, 2, 3]} and meta["seeds"] == [0, 1, 2]


def test_names_can_be_given_and_bad_files_are_named(tmp_path, capsys):
    run = write_run(tmp_path / "mine" / "run-a", [100, 200], [[1.0], [2.0]])
    with pytest.raises(AnalysisError, match="cannot tell the env of .*give --env"):
        read_sb3(tmp_path / "mine")
    tidy, episodes = read_sb3(run / "evaluations.npz", study="baselines", variant="td3-sb3",
                              env="Pendulum-v1")
    assert tidy[["study", "variant", "env", "seed", "step"]].values.tolist() == [
        ["baselines", "td3-sb3", "Pendulum-v1", 0, 100], ["baselines", "td3-sb3", "Pendulum-v1", 0, 200]]
    assert episodes is None

    np.savez(run / "evaluations.npz", timesteps=np.array([100, 200]))
    assert main(["import", str(tmp_path / "mine"), "--out", str(tmp_path / "o"), "--env", ENV]) == 2
    assert "has no results array (it holds timesteps)" in capsys.readouterr().err
    np.savez(run / "evaluations.npz", timesteps=np.array([100, 200]), results=np.ones((3, 2)))
    assert main(["import", str(tmp_path / "mine"), "--out", str(tmp_path / "o"), "--env", ENV]) == 2
    assert "expected (n_evals,) and (n_evals, n_eval_episodes)" in capsys.readouterr().err
    write_run(run, [100], [[1.0]], monitor="1.0,10,0.1\n")
    (run / "1.monitor.csv").write_text(MONITOR)
    assert main(["import", str(tmp_path / "mine"), "--out", str(tmp_path / "o"), "--env", ENV]) == 2
    assert "holds 2 monitor files" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_sb3_options_are_refused_for_the_fork_authors_files(tmp_path, capsys):
    (tmp_path / "fork").mkdir()
    assert main(["import", str(tmp_path / "fork"), "--out", str(tmp_path / "o"),
                 "--variant", "x"]) == 2
    assert "--variant apply to evaluations.npz imports only" in capsys.readouterr().err


def _tiny_study(tmp_path) -> Path:
    rows = []
    finals = {("a", "env-1"): [1.0, 2.0, 3.0], ("a", "env-2"): [10.0, 20.0, 30.0],
              ("b", "env-1"): [4.0, 5.0, 6.0], ("b", "env-2"): [40.0, 50.0, 60.0]}
    for (variant, env), values in finals.items():
        for seed, value in zip([2, 0, 1], values):  # rows out of seed order
            rows += [{"study": "s", "variant": variant, "env": env, "seed": seed, "step": 0,
                      "eval_return_mean": -1.0},
                     {"study": "s", "variant": variant, "env": env, "seed": seed, "step": 100,
                      "eval_return_mean": value}]
    return write_study(tmp_path / "study", pd.DataFrame(rows))


def test_rliable_export_is_runs_by_tasks_per_variant(tmp_path, capsys):
    study = _tiny_study(tmp_path)
    out = tmp_path / "export" / "scores.npz"
    assert main(["export", str(study), "--rliable", "--out", str(out), "--k-final", "1"]) == 0
    with np.load(out) as data:
        arrays = {k: data[k] for k in data.files}
    # rows: seeds 0, 1, 2; columns: env-1, env-2
    np.testing.assert_array_equal(arrays["a"], [[2.0, 20.0], [3.0, 30.0], [1.0, 10.0]])
    np.testing.assert_array_equal(arrays["b"], [[5.0, 50.0], [6.0, 60.0], [4.0, 40.0]])
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["tasks"] == ["env-1", "env-2"] and record["algorithms"] == ["a", "b"]
    assert record["seeds"]["a"] == {"env-1": [0, 1, 2], "env-2": [0, 1, 2]}
    assert record["scores"]["a"] == arrays["a"].tolist()
    assert record["metric"] == "final_return" and "last 1 evaluation" in record["definition"]

    assert main(["export", str(study), "--rliable", "--out", str(out), "--metric", "auc"]) == 0
    with np.load(out) as data:
        np.testing.assert_array_equal(data["a"][:, 0], [0.5, 1.0, 0.0])  # mean of -1 and final


def test_rliable_export_refuses_uneven_runs(tmp_path):
    scores = pd.DataFrame({"variant": ["a", "a", "a"], "env": ["e1", "e1", "e2"],
                           "seed": [0, 1, 0], "final_return": [1.0, 2.0, 3.0]})
    with pytest.raises(AnalysisError, match="variant a has 2 run.* on e1, 1 run.* on e2"):
        rliable_scores(scores)
    with pytest.raises(AnalysisError, match="unknown metric 'steps_to_threshold'"):
        rliable_scores(scores, "steps_to_threshold")


def test_a_report_compares_a_study_with_an_imported_baseline(tmp_path, capsys):
    tidy, episodes = components_tables(seeds=2, envs=(ENV,), steps=20_000)
    study = write_study(tmp_path / "components", tidy, episodes, components_meta(tidy))
    for i in (1, 2, 3):
        write_run(tmp_path / "logs" / "td3" / f"{ENV}_{i}", [5000, 10000, 15000, 20000],
                  [[-100.0, -90.0], [0.0, 10.0], [100.0, 120.0], [200.0 + i, 210.0]],
                  monitor="-100.0,8000,1.0\n150.0,9000,2.0\n")
    write_run(tmp_path / "logs" / "td3" / "Pendulum-v1_1", [5000], [[-200.0]])  # not in the study
    assert main(["import", str(tmp_path / "logs"), "--out", str(tmp_path / "sb3")]) == 0
    out = tmp_path / "report"
    assert main(["report", str(study), "--out", str(out), "--baseline-from",
                 str(tmp_path / "sb3")]) == 0

    comparisons = pd.read_csv(out / "comparisons.csv")
    assert set(comparisons["baseline"]) == {"sb3-td3"}
    assert set(comparisons["variant"]) == {"td3", "td3-fork", "td3-bc", "td3-fork-bc"}
    assert set(comparisons["env"]) == {ENV}  # the imported Pendulum run is left out
    scores = pd.read_csv(out / "scores.csv")
    imported = scores[scores["variant"] == "sb3-td3"].sort_values("seed")
    assert imported["final_return"].tolist() == pytest.approx(  # the last 3 evaluations
        [(5.0 + 110.0 + 205.5) / 3, (5.0 + 110.0 + 206.0) / 3, (5.0 + 110.0 + 206.5) / 3],
        rel=1e-5)  # scores.csv keeps 6 significant digits
    assert imported["train_episodes"].tolist() == [2, 2, 2]
    assert (out / "effects.csv").is_file()  # the 2x2 of the study still gets its effects
    readme = (out / "README.md").read_text()
    assert "| Imported runs | sb3-td3 on BipedalWalker-v3, from `" in readme
    shown = display_path(out)  # as the README prints it: repository-relative where it can
    assert f"python -m analysis report {shown}/tidy.csv --out {shown} --baseline sb3-td3" in readme
    joined = pd.read_csv(out / "tidy.csv")
    assert set(joined["study"]) == {"components"} and (joined["variant"] == "sb3-td3").sum() == 12
    capsys.readouterr()
    assert main(["regenerate", str(out), "--check"]) == 0  # regenerates from its own folder
    assert "is up to date" in capsys.readouterr().out


def test_an_imported_baseline_must_not_reuse_a_variant_name(tmp_path, capsys):
    tidy, episodes = components_tables(seeds=2, envs=(ENV,), steps=10_000)
    study = write_study(tmp_path / "components", tidy, episodes, components_meta(tidy))
    write_run(tmp_path / "logs" / "td3" / f"{ENV}_1", [5000], [[1.0]])
    assert main(["import", str(tmp_path / "logs"), "--out", str(tmp_path / "sb3"),
                 "--variant", "td3"]) == 0
    assert main(["report", str(study), "--out", str(tmp_path / "r"), "--baseline-from",
                 str(tmp_path / "sb3")]) == 2
    assert "imported variant(s) td3 are also variants of study components; import again " \
           "with --variant NAME" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    write_run(tmp_path / "pend" / "td3" / "Pendulum-v1_1", [5000], [[1.0]])
    assert main(["import", str(tmp_path / "pend"), "--out", str(tmp_path / "p")]) == 0
    assert main(["report", str(study), "--out", str(tmp_path / "r"), "--baseline-from",
                 str(tmp_path / "p")]) == 2
    assert "no env in common" in capsys.readouterr().err


def test_the_study_s_claims_stay_against_its_own_baseline(tmp_path):
    from analysis.numbers.baseline import join_external
    from analysis.numbers.study_analysis import ReportOptions, analyse
    from analysis.writing.report_sections import claims_section

    rows = [{"study": "hidden", "variant": v, "env": ENV, "seed": seed, "step": step,
             "eval_return_mean": base + seed + step / 100, "hidden": v.split("=")[1]}
            for v, base in (("hidden=400-300", 100.0), ("hidden=256-256", 50.0))
            for seed in range(3) for step in (0, 5000, 10000)]
    study = write_study(tmp_path / "hidden", pd.DataFrame(rows), meta={
        "study": "hidden", "variants": ["hidden=400-300", "hidden=256-256"],
        "baseline": "hidden=400-300", "factors": ["hidden"], "seeds": [0, 1, 2]})
    write_run(tmp_path / "logs" / "td3" / f"{ENV}_1", [5000, 10000], [[1.0], [2.0]])
    assert main(["import", str(tmp_path / "logs"), "--out", str(tmp_path / "sb3")]) == 0
    joined, imported = join_external(study, tmp_path / "sb3", tmp_path / "joined")
    a = analyse(joined, ReportOptions(baseline=imported[0], reference=None))
    assert a.baseline == "sb3-td3"
    text, table, arms = claims_section(a), a.claims, a.arms
    assert f"**hidden=256-256 vs hidden=400-300 on {ENV}**" in text and "sb3-td3" not in text
    assert set(table["variant"]) == {"hidden=256-256"} and set(arms["baseline"]) == {"hidden=400-300"}
