"""Runs are compared only when measured alike: env, episode time limit, evaluation episodes
and reward scale, checked when runs are joined (report --baseline-from, merge, reuse)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from algos.config import make_config
from algos.protocol import compare, run_protocol, study_protocols
from analysis.__main__ import main
from analysis.numbers.importers import sb3_protocol

from .conftest_analysis import components_meta, components_tables, write_study

ENV = "Pendulum-v1"


def _study(tmp_path, limit, eval_episodes, name="smoke") -> Path:
    """A smoke study of the components on Pendulum-v1, as ablations writes its meta.json:
    ``limit`` is its eval.max_episode_steps (500: the cap before it stopped lengthening
    Pendulum's episodes; None: the env's own 200)."""
    tidy, episodes = components_tables(seeds=2, envs=(ENV,), steps=3000)
    meta = {**components_meta(tidy), "eval": {"every": 1000, "episodes": eval_episodes,
                                              "max_episode_steps": limit}}
    return write_study(tmp_path / name, tidy, episodes, meta)


def _sb3(tmp_path, episodes=5, lengths=200, name="sb3") -> Path:
    """Three SB3 TD3 runs on Pendulum-v1 as RL Zoo leaves them, imported."""
    for i in (1, 2, 3):
        folder = tmp_path / "logs" / name / "td3" / f"{ENV}_{i}"
        folder.mkdir(parents=True)
        results = np.linspace(-1500, -150 - i, 3 * episodes).reshape(3, episodes)
        np.savez(folder / "evaluations.npz", timesteps=np.array([1000, 2000, 3000]),
                 results=results, ep_lengths=np.broadcast_to(lengths, results.shape))
    assert main(["import", str(tmp_path / "logs" / name), "--out", str(tmp_path / name)]) == 0
    return tmp_path / name


def test_the_smoke_td3_on_pendulum_against_sb3_is_refused_naming_both_sides(tmp_path, capsys):
    study, sb3 = _study(tmp_path, limit=500, eval_episodes=2), _sb3(tmp_path)
    capsys.readouterr()
    out = tmp_path / "report"
    assert main(["report", str(study), "--out", str(out), "--baseline-from", str(sb3)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: runs measured differently are not "
                                               "compared: "), err
    assert ("episode time limit on Pendulum-v1: study components 500 steps, sb3-td3 200 steps"
            in err[0])
    assert "evaluation episodes on Pendulum-v1: study components 2 episodes, sb3-td3 5 " in err[0]
    assert "(--allow-mismatch compares them anyway" in err[0]
    assert not out.exists()


def test_with_allow_mismatch_the_verdicts_say_how_the_runs_differ(tmp_path, capsys):
    study, sb3 = _study(tmp_path, limit=500, eval_episodes=2), _sb3(tmp_path)
    out = tmp_path / "report"
    assert main(["report", str(study), "--out", str(out), "--baseline-from", str(sb3),
                 "--allow-mismatch", "--reference", "none", "--threshold", "-200"]) == 0
    assert "note: Measured differently (joined with --allow-mismatch): episode time limit" \
        in capsys.readouterr().err
    readme = (out / "README.md").read_text()
    verdicts = readme.split("## Verdicts against `sb3-td3`\n\n")[1].split("\n")
    assert verdicts[0].startswith("- **Measured differently** (joined with --allow-mismatch): "
                                  "episode time limit on Pendulum-v1: study components 500 "
                                  "steps, sb3-td3 200 steps; evaluation episodes")
    assert "Every verdict that involves sb3-td3 compares returns that are not on the same " \
        "scale" in verdicts[0]
    assert verdicts[1].startswith("- Not checked, as not recorded: reward scale on "
                                  "Pendulum-v1: study components raw, not recorded for sb3-td3")
    assert json.loads((out / "meta.json").read_text())["comparability"]["mismatches"]
    capsys.readouterr()
    assert main(["regenerate", str(out), "--check"]) == 0  # from its own folder, as flagged


def test_runs_measured_alike_join_and_what_is_not_recorded_is_said(tmp_path, capsys):
    study, sb3 = _study(tmp_path, limit=None, eval_episodes=5), _sb3(tmp_path)
    out = tmp_path / "report"
    assert main(["report", str(study), "--out", str(out), "--baseline-from", str(sb3),
                 "--reference", "none", "--threshold", "-200"]) == 0
    readme = (out / "README.md").read_text()
    assert "Measured differently" not in readme
    assert ("- Not checked, as not recorded: reward scale on Pendulum-v1: study components raw, "
            "not recorded for sb3-td3.") in readme


def test_an_episode_longer_than_the_other_sides_limit_is_a_mismatch(tmp_path, capsys):
    study = _study(tmp_path, limit=None, eval_episodes=5)
    sb3 = _sb3(tmp_path, lengths=np.array([1000, 900, 1000, 800, 1000]))  # limit not shown
    assert main(["report", str(study), "--out", str(tmp_path / "r"), "--baseline-from",
                 str(sb3)]) == 2
    assert ("episode time limit on Pendulum-v1: study components 200 steps, sb3-td3 ran "
            "episodes of 1,000 steps") in capsys.readouterr().err


def test_allow_mismatch_without_baseline_from_is_refused(tmp_path, capsys):
    study = _study(tmp_path, limit=None, eval_episodes=5)
    assert main(["report", str(study), "--out", str(tmp_path / "r"), "--allow-mismatch"]) == 2
    assert "--allow-mismatch applies to --baseline-from only" in capsys.readouterr().err


# ---- the protocol itself ---------------------------------------------------------------------


def test_a_harness_study_s_protocol_comes_from_its_eval_settings():
    meta = {"eval": {"every": 1000, "episodes": 2,
                     "max_episode_steps": {"BipedalWalker-v3": 500, "Pendulum-v1": None}}}
    assert study_protocols(meta, ["BipedalWalker-v3", "Pendulum-v1"]) == {
        "BipedalWalker-v3": {"max_episode_steps": 500, "eval_episodes": 2, "returns": "raw"},
        "Pendulum-v1": {"max_episode_steps": 200, "eval_episodes": 2, "returns": "raw"}}
    unknown = {"max_episode_steps": None, "eval_episodes": None, "returns": None}
    assert study_protocols({"study": "x"}, [ENV]) == {ENV: unknown}  # nothing recorded
    assert study_protocols(None, [ENV]) == {ENV: unknown}
    cfg = make_config("td3", env=ENV, eval_episodes=7)
    assert run_protocol(cfg) == {"max_episode_steps": 200, "eval_episodes": 7, "returns": "raw"}
    assert run_protocol(make_config("td3", env=ENV, max_episode_steps=50))["max_episode_steps"] == 50


def test_compare_names_each_difference_once_with_both_sides():
    a = {ENV: {"max_episode_steps": 500, "eval_episodes": 2, "returns": "raw"},
         "Other-v0": {"max_episode_steps": 1, "eval_episodes": 1, "returns": "raw"}}
    b = {ENV: {"max_episode_steps": 200, "eval_episodes": 2, "returns": None,
               "longest_episode": 200}}
    mismatches, unknowns = compare("A", a, "B", b)
    assert mismatches == ["episode time limit on Pendulum-v1: A 500 steps, B 200 steps"]
    assert unknowns == ["reward scale on Pendulum-v1: A raw, not recorded for B"]
    same, none = compare("A", a, "A again", a)
    assert same == [] and none == []


@pytest.mark.parametrize("eval_lengths, monitor, limit, longest", [
    ([[200, 200], [200, 200]], None, 200, 200),  # every evaluation episode 200: the limit
    ([[1600, 700], [1600, 1600]], None, 1600, 1600),  # longest = the registered limit
    ([[150, 180], [190, 120]], None, None, 190),  # unknown: a lower bound only
    (None, [200, 200, 200], 200, 200),  # monitor lengths reach the registered limit
    (None, None, None, None),  # nothing recorded
])
def test_sb3_time_limit_is_inferred_only_where_the_lengths_show_it(eval_lengths, monitor, limit,
                                                                   longest):
    env = "BipedalWalker-v3" if eval_lengths and eval_lengths[0][0] == 1600 else ENV
    results = np.zeros((2, 2))
    lengths = None if eval_lengths is None else np.array(eval_lengths)
    episodes = None if monitor is None else pd.DataFrame({"length": monitor})
    protocol = sb3_protocol([("sb3-td3", env, Path("x"), None, results, episodes, lengths)])[env]
    assert (protocol["max_episode_steps"], protocol.get("longest_episode")) == (limit, longest)
    assert protocol["eval_episodes"] == 2 and protocol["returns"] is None


# ---- merge and reuse ----------------------------------------------------------------------


def _as_before_the_cap_fix(part: Path) -> None:
    """A smoke part on Pendulum-v1 exported before the cap stopped lengthening its episodes:
    its meta.json records 500-step episodes, and it has no configs.json."""
    meta = json.loads((part / "meta.json").read_text())
    meta["eval"]["max_episode_steps"] = 500
    (part / "meta.json").write_text(json.dumps(meta))
    (part / "configs.json").unlink()


def test_parts_that_measured_an_env_differently_are_not_merged(tmp_path, capsys):
    from ablations.__main__ import main as ablations
    from tests.test_ablations_merge import make_part

    old = make_part(tmp_path / "old", ["td3"], envs=(ENV,), budget="smoke")
    new = make_part(tmp_path / "new", ["td3-bc"], envs=(ENV,), budget="smoke")
    _as_before_the_cap_fix(old)
    out = tmp_path / "merged"
    assert ablations(["merge", str(old), str(new), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and (f"episode time limit on Pendulum-v1: part {old} 500 steps, "
                              f"part {new} 200 steps") in err[0]
    assert "--allow-mismatch merges them anyway" in err[0] and not out.exists()
    assert ablations(["merge", str(old), str(new), "--out", str(out), "--allow-mismatch"]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["comparability"]["mismatches"] == [
        f"episode time limit on Pendulum-v1: part {old} 500 steps, part {new} 200 steps"]
    assert main(["report", str(out), "--out", str(tmp_path / "report"), "--reference",
                 "none", "--threshold", "-200"]) == 0
    assert "- **Measured differently** (joined with --allow-mismatch): episode time limit" \
        in (tmp_path / "report" / "README.md").read_text()


def test_a_trial_measured_differently_is_not_reused(tmp_path, capsys):
    from ablations import reuse
    from ablations.reuse import ReuseError
    from ablations.studies import plan
    from tests.test_ablations_merge import make_part

    src = make_part(tmp_path / "a", ["td3"], envs=(ENV,), budget="smoke", seeds=1)
    p = plan("components", "smoke", envs=[ENV], variants=["td3"], seeds=1)
    assert [r.mismatches for r in reuse.reuse(p, [src])] == [[]]  # as recorded: reused
    _as_before_the_cap_fix(src)  # rebuilt from its meta.json with today's smoke budget
    with pytest.raises(ReuseError) as err:
        reuse.reuse(p, [src])
    assert str(err.value).startswith(f"cannot reuse td3/{ENV}/s0 from {src}: runs measured "
                                     f"differently are not compared: episode time limit on "
                                     f"{ENV}: {src} 500 steps, this plan 200 steps")
    (found,) = reuse.reuse(p, [src], allow_mismatch=True)
    assert found.provenance()["measured_differently"] == [
        f"episode time limit on {ENV}: {src} 500 steps, this plan 200 steps"]
    from ablations import tune

    outcome = tune.run(p, out=tmp_path / "out", command="pytest", reused=[found])
    meta = json.loads((outcome.out_dir / "meta.json").read_text())
    assert meta["comparability"]["mismatches"] == [
        f"td3/{ENV}/s0: episode time limit on {ENV}: {src} 500 steps, this plan 200 steps"]
