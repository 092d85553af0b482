"""The report's solved threshold follows the study's envs: 300 is the walkers' (Gymnasium's
registered reward_threshold), never applied silently to an env without one. And what the
report says on the console: its stages as they start and its warnings, on stderr."""

from __future__ import annotations

import pytest

from analysis.__main__ import main
from analysis.numbers.formats import display_path
from analysis.numbers.study_analysis import ReportOptions, default_threshold

from .conftest_analysis import components_meta, components_tables, write_study


@pytest.mark.parametrize("envs, expected", [
    (["BipedalWalker-v3"], 300.0),
    (["BipedalWalker-v3", "BipedalWalkerHardcore-v3"], 300.0),
    (["LunarLanderContinuous-v3"], 200.0),
    (["Pendulum-v1"], None),  # registers none
    (["BipedalWalker-v3", "Pendulum-v1"], None),  # no common one
    (["BipedalWalker-v3", "LunarLanderContinuous-v3"], None),  # two different ones
    (["NoSuchEnv-v0"], None),
])
def test_the_default_threshold_is_the_envs_registered_one(envs, expected):
    assert default_threshold(envs) == expected


def _study(tmp_path, envs):
    tidy, episodes = components_tables(seeds=2, envs=envs, steps=20_000)
    return write_study(tmp_path / "study", tidy, episodes, components_meta(tidy))


def test_a_pendulum_report_needs_a_threshold_given(tmp_path, capsys):
    study = _study(tmp_path, ("Pendulum-v1",))
    assert main(["report", str(study), "--out", str(tmp_path / "r"), "--reference", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Gymnasium registers none common to the study's envs " \
        "(Pendulum-v1 none); give --threshold" in err[0]
    assert not (tmp_path / "r").exists()
    assert main(["report", str(study), "--out", str(tmp_path / "r"), "--reference", "none",
                 "--threshold", "-200"]) == 0
    readme = (tmp_path / "r" / "README.md").read_text()
    assert "--reference none --threshold -200" not in readme  # flags in their usual order
    assert "--threshold -200 --reference none" in readme and "**Threshold -200**" in readme


def test_a_walker_report_keeps_300_and_its_regenerate_line(tmp_path, capsys):
    study = _study(tmp_path, ("BipedalWalker-v3",))
    for given in ([], ["--threshold", "300"]):
        out = tmp_path / f"r{len(given)}"
        assert main(["report", str(study), "--out", str(out), "--reference", "none",
                     *given]) == 0
        readme = (out / "README.md").read_text()
        assert "**Threshold 300**" in readme and "--threshold" not in readme
    assert ReportOptions(threshold=250.0, env_threshold=300.0).flags() == "--threshold 250"


# ---- what the report says on the console -------------------------------------------------


def test_the_report_says_its_stages_and_warnings_on_stderr_and_writes_the_same_files(
        tmp_path, capsys):
    from analysis.writing.report import write_report

    tidy, episodes = components_tables(seeds=2, envs=("BipedalWalker-v3",), steps=20_000)
    tidy.loc[(tidy["variant"] == "td3") & (tidy["seed"] == 1) & (tidy["step"] == 5000),
             "eval_return_mean"] = float("nan")  # a diverged evaluation, dropped
    study = write_study(tmp_path / "study", tidy, episodes, components_meta(tidy))
    capsys.readouterr()
    assert main(["report", str(study), "--out", str(tmp_path / "cli"), "--reference", "none"]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip().splitlines() == [f"wrote {tmp_path / 'cli'}/README.md"]
    err = captured.err.strip().splitlines()
    stages = [line.split("] ", 1)[1] for line in err if line.startswith("report: [")]
    assert stages[:2] == [f"scoring 8 runs of {display_path(study)}",
                          "comparing every variant with td3 (tests and bootstrap intervals)"]
    assert "drawing figure 1 of 6: learning_curves_steps.png" in stages
    assert ("warning: dropped 1 evaluation(s) with NaN eval_return_mean: "
            "td3/BipedalWalker-v3/s1 (steps 5000)") in err
    quiet = write_report(study, tmp_path / "cli", ReportOptions(reference=None),
                         write_to=tmp_path / "quiet")
    for name in ("README.md", "scores.csv", "comparisons.csv", "aggregates.csv"):
        assert (quiet / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert main(["export", str(study), "--rliable", "--out", str(tmp_path / "s.npz")]) == 0
    assert "warning: dropped 1 evaluation(s) with NaN eval_return_mean" in capsys.readouterr().err
