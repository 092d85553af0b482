"""python -m algos.tools.falls: how an episode ends and where, on scripted walkers with known
outcomes; the files it writes; and bad input refused before torch loads."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.box2d.bipedal_walker import BipedalWalkerHeuristics

from algos.config import make_config
from algos.rollout import EVAL_STREAM, episode_seed
from algos.tools.falls import COLUMNS, PARTIAL_DIR, course_seeds, outcome_of, run_course
from algos.tools.terrain import FINISH_X, HULL_REAR, REACH_AHEAD, replay_course

ROOT = Path(__file__).resolve().parents[1]


def gait():
    """Gymnasium's scripted walking gait (a fresh one per episode: it keeps a state)."""
    return BipedalWalkerHeuristics().step_heuristic


def test_the_gait_falls_at_the_second_obstacle_of_hardcore_course_2():
    env = gym.make("BipedalWalkerHardcore-v3")
    row = run_course(gait(), env, 2)
    env.close()
    assert row["outcome"] == "fell" and row["length"] < 2000
    assert row["obstacle"] == "stump" and row["obstacle_size"] == "2 high"
    assert row["obstacle_number"] == row["obstacles_passed"] + 1 == 2
    stump = replay_course(2).obstacles[1]
    assert stump.x_start < row["hull_x"] + REACH_AHEAD and stump.x_end > row["hull_x"] - HULL_REAR
    assert row["course_fraction"] == pytest.approx(0.1024, abs=1e-3)


def test_the_gait_finishes_the_normal_course_given_the_time():
    env = gym.make("BipedalWalker-v3", max_episode_steps=2000)
    row = run_course(gait(), env, 0)
    env.close()
    assert row["outcome"] == "finished" and row["length"] < 2000
    assert row["hull_x"] > FINISH_X and row["course_fraction"] > 1
    assert row["obstacle"] == "none" and row["obstacles_passed"] == 0 and row["return"] > 250


def test_a_walker_that_stands_still_is_time_limited_before_any_obstacle():
    env = gym.make("BipedalWalkerHardcore-v3", max_episode_steps=30)
    row = run_course(lambda obs: np.zeros(4, dtype=np.float32), env, 3)
    env.close()
    assert row["outcome"] == "time-limited" and row["length"] == 30
    assert row["obstacle"] == "none" and row["obstacles_passed"] == 0
    assert abs(row["course_fraction"]) < 0.01


@pytest.mark.parametrize("terminated, truncated, x, outcome", [
    (True, False, FINISH_X + 0.01, "finished"), (True, False, FINISH_X - 0.01, "fell"),
    (True, False, -0.1, "fell"), (False, True, 40.0, "time-limited"),
    (True, True, FINISH_X + 0.01, "finished"), (True, True, 40.0, "fell"),
])
def test_outcomes(terminated, truncated, x, outcome):
    assert outcome_of(terminated, truncated, x) == outcome


def test_the_courses_are_none_of_the_evaluation_episodes_of_training():
    courses = set(course_seeds(0, 100))
    assert len(courses) == 100
    evaluations = {episode_seed(s, EVAL_STREAM, k) for s in range(10) for k in range(100)}
    assert not courses & evaluations
    assert course_seeds(0, 5) == course_seeds(0, 100)[:5] != course_seeds(1, 5)


def _run_folder(root: Path, variant: str, seed: int, final: bool) -> Path:
    """A run folder with an untrained actor, a short time limit and a progress log."""
    import torch

    from algos.networks import build_actor

    cfg = make_config(variant, env="BipedalWalkerHardcore-v3", seed=seed, max_episode_steps=40)
    run = root / f"{variant}_s{seed}"
    run.mkdir(parents=True)
    (run / "config.json").write_text(cfg.to_json())
    torch.manual_seed(seed)
    actor = build_actor(cfg, 24, 4, [-1.0] * 4, [1.0] * 4)
    torch.save(actor.state_dict(), run / "best_actor.pt")
    if final:
        torch.save(actor.state_dict(), run / "actor.pt")
    (run / "progress.csv").write_text("step,episode,eval_return_mean\n0,0,-5\n5000,3,-2\n"
                                      "10000,6,-2\n15000,9,-9\n")
    return run


def _falls(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "algos.tools.falls", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "SDL_VIDEODRIVER": "dummy"})


def test_the_files_it_writes(tmp_path):
    runs = [_run_folder(tmp_path / "runs", "td3-fork", 0, final=True),
            _run_folder(tmp_path / "runs", "td3-fork-bc", 0, final=False)]
    proc = _falls(*runs, "--episodes", 3, "--out", tmp_path / "out", "--gif")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((tmp_path / "out" / "falls.csv").open()))
    assert list(rows[0]) == list(COLUMNS)
    # td3-fork's best and final actors, td3-fork-bc's best (it has no actor.pt yet)
    assert [(r["variant"], r["actor"], r["course"]) for r in rows] == [
        ("td3-fork", a, str(k)) for a in ("best", "final") for k in range(3)] + [
        ("td3-fork-bc", "best", str(k)) for k in range(3)]
    assert {r["actor_step"] for r in rows if r["actor"] == "best"} == {"5000"}  # first best
    assert {r["actor_step"] for r in rows if r["actor"] == "final"} == {"15000"}
    assert [int(r["course_seed"]) for r in rows[:3]] == course_seeds(0, 3)
    courses = list(csv.DictReader((tmp_path / "out" / "courses.csv").open()))
    assert {int(c["course"]) for c in courses} == {0, 1, 2}
    assert len(courses) == sum(len(replay_course(s).obstacles) for s in course_seeds(0, 3))
    meta = json.loads((tmp_path / "out" / "falls.json").read_text())
    assert meta["env_steps"] == sum(int(r["length"]) for r in rows)
    assert meta["steps_per_cpu_sec"] > 0 and meta["skipped"] == [
        "td3-fork-bc seed 0 final (no actor.pt: the run has not finished)"]
    for gif in meta["gifs"]:  # the GIF's episode is course 0's row of that actor
        assert (tmp_path / "out" / gif["gif"]).is_file()
        assert (tmp_path / "out" / gif["policy"]).is_file()
        row = next(r for r in rows if r["variant"] == gif["variant"] and r["actor"] == "best"
                   and r["course"] == "0")
        assert gif["return"] == float(row["return"]) and gif["length"] == int(row["length"])
    assert [g["variant"] for g in meta["gifs"]] == ["td3-fork", "td3-fork-bc"]
    proc = _falls(*runs, "--episodes", 3, "--out", tmp_path / "jobs", "--jobs", 2)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "jobs" / "falls.csv").read_text() == (tmp_path / "out" / "falls.csv").read_text()
    assert not any((tmp_path / d / PARTIAL_DIR).exists() for d in ("out", "jobs"))  # cleared


@pytest.mark.parametrize("flags, message", [
    (["--actors", "last"], "unknown actor 'last'; valid: best, final"),
    (["--episodes", "0"], "--episodes must be positive, got 0"),
    (["--jobs", "0"], "--jobs must be positive, got 0"),
    (["--course-seed", "-1"], "--course-seed must be >= 0, got -1"),
    (["--gif-width", "-3"], "--gif-width must be positive, got -3"),
])
def test_bad_options_are_refused_in_one_line_before_torch_loads(tmp_path, flags, message):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(make_config("td3-fork", env="BipedalWalkerHardcore-v3").to_json())
    _refused(tmp_path, [str(run), *flags], message)


def test_bad_run_folders_are_refused_in_one_line_before_torch_loads(tmp_path):
    (tmp_path / "empty").mkdir()
    _refused(tmp_path, [str(tmp_path / "empty")], "is not a run folder (no config.json)")
    pendulum = tmp_path / "pendulum"
    pendulum.mkdir()
    (pendulum / "config.json").write_text(make_config("td3", env="Pendulum-v1").to_json())
    _refused(tmp_path, [str(pendulum)], "ran on 'Pendulum-v1'; the courses are BipedalWalker's")
    twice = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.json").write_text(
            make_config("td3-fork", env="BipedalWalkerHardcore-v3").to_json())
        twice.append(str(tmp_path / name))
    _refused(tmp_path, twice, "are both td3-fork seed 0")
    normal = tmp_path / "normal"
    normal.mkdir()
    (normal / "config.json").write_text(
        make_config("td3-fork-bc", env="BipedalWalker-v3").to_json())
    _refused(tmp_path, [twice[0], str(normal)], "the runs are on several envs")
    (tmp_path / "file").write_text("")
    _refused(tmp_path, [twice[0]], "--out", out=tmp_path / "file")


def _refused(tmp_path, args, message, out=None):
    wrapper = ("import runpy, sys\n"
               "sys.argv = ['algos.tools.falls', *sys.argv[1:]]\n"
               "try:\n"
               "    runpy.run_module('algos.tools.falls', run_name='__main__', alter_sys=True)\n"
               "finally:\n"
               "    print(sorted(m for m in ('torch', 'ray') if m in sys.modules))\n")
    out = out or tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", wrapper, *args, "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], proc.stderr
    assert proc.stdout.strip() == "[]"
    assert not (tmp_path / "out").exists()


def _save_actor(run: Path, name: str, seed: int) -> None:
    import torch

    from algos.config import TD3Config
    from algos.networks import build_actor

    cfg = TD3Config.from_dict(json.loads((run / "config.json").read_text()))
    torch.manual_seed(seed)
    torch.save(build_actor(cfg, 24, 4, [-1.0] * 4, [1.0] * 4).state_dict(), run / name)


def test_reuse_runs_only_the_actors_not_evaluated_before(tmp_path):
    fork = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    bc = _run_folder(tmp_path / "runs", "td3-fork-bc", 0, final=False)
    out = tmp_path / "out"
    assert _falls(fork, bc, "--episodes", 3, "--out", out, "--reuse").returncode == 0
    _save_actor(bc, "actor.pt", seed=7)  # the td3-fork-bc run has finished since
    proc = _falls(fork, bc, "--episodes", 3, "--out", out, "--reuse", "--gif")
    assert proc.returncode == 0, proc.stderr
    meta = json.loads((out / "falls.json").read_text())
    assert meta["reused"] == ["td3-fork seed 0 best", "td3-fork seed 0 final",
                              "td3-fork-bc seed 0 best"]
    rows = list(csv.DictReader((out / "falls.csv").open()))
    assert meta["env_steps"] == sum(int(r["length"]) for r in rows)  # reused ones included
    assert [e["reused"] for e in meta["evaluated"]] == [True, True, True, False]
    assert meta["evaluated"][3]["steps"] == sum(int(r["length"]) for r in rows
                                               if r["variant"] == "td3-fork-bc" and r["actor"] == "final")
    # The same files as one evaluation of every actor from nothing, GIFs included.
    assert _falls(fork, bc, "--episodes", 3, "--out", tmp_path / "fresh", "--gif").returncode == 0
    for name in ("falls.csv", "courses.csv", "td3-fork.gif", "td3-fork-bc.gif"):
        assert (out / name).read_bytes() == (tmp_path / "fresh" / name).read_bytes(), name
    # A changed actor file is evaluated again; other courses reuse nothing, and say why.
    _save_actor(fork, "best_actor.pt", seed=8)
    assert _falls(fork, bc, "--episodes", 3, "--out", out, "--reuse").returncode == 0
    assert json.loads((out / "falls.json").read_text())["reused"] == [
        "td3-fork seed 0 final", "td3-fork-bc seed 0 best", "td3-fork-bc seed 0 final"]
    proc = _falls(fork, bc, "--episodes", 2, "--out", out, "--reuse")
    assert proc.returncode == 0 and json.loads((out / "falls.json").read_text())["reused"] == []
    assert f"reusing nothing: the earlier evaluation in {out} differs: episodes 3 -> 2" in proc.stderr


def test_carry_takes_an_earlier_evaluation_of_runs_not_given_here(tmp_path):
    fork = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    bc = _run_folder(tmp_path / "runs", "td3-fork-bc", 0, final=True)
    earlier = tmp_path / "earlier"
    assert _falls(fork, bc, "--episodes", 3, "--out", earlier, "--gif").returncode == 0
    new = _run_folder(tmp_path / "new", "td3-fork", 1, final=True)
    out = tmp_path / "out"
    # td3-fork seed 0 is given again, so it runs here; td3-fork-bc seed 0 is carried.
    proc = _falls(new, fork, "--episodes", 3, "--out", out, "--carry", earlier, "--gif")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((out / "falls.csv").open()))
    before = list(csv.DictReader((earlier / "falls.csv").open()))
    assert [(r["variant"], r["seed"], r["actor"]) for r in rows[::3]] == [
        ("td3-fork", "1", "best"), ("td3-fork", "1", "final"), ("td3-fork", "0", "best"),
        ("td3-fork", "0", "final"), ("td3-fork-bc", "0", "best"), ("td3-fork-bc", "0", "final")]
    assert rows[12:] == before[6:] and rows[6:12] == before[:6]  # the same actor, the same rows
    meta = json.loads((out / "falls.json").read_text())
    assert meta["carried"] == ["td3-fork-bc seed 0 best", "td3-fork-bc seed 0 final"]
    assert meta["reused"] == []
    carried = [e for e in meta["evaluated"] if "carried_from" in e]
    assert [e["carried_from"] for e in carried] == [str(earlier)] * 2
    assert carried[0]["sha256"] == json.loads((earlier / "falls.json").read_text())[
        "evaluated"][2]["sha256"]
    assert meta["env_steps"] == sum(int(r["length"]) for r in rows)
    # The carried arm's GIF and policy come from the earlier folder, byte for byte.
    gif = next(g for g in meta["gifs"] if g["variant"] == "td3-fork-bc")
    assert gif["carried_from"] == str(earlier)
    assert (out / gif["gif"]).read_bytes() == (earlier / gif["gif"]).read_bytes()
    # Again with --reuse: what ran here is reused, the carried episodes are carried again.
    proc = _falls(new, fork, "--episodes", 3, "--out", out, "--carry", earlier, "--reuse")
    assert proc.returncode == 0, proc.stderr
    again = json.loads((out / "falls.json").read_text())
    assert len(again["reused"]) == 4 and again["carried"] == meta["carried"]
    assert list(csv.DictReader((out / "falls.csv").open())) == rows


def test_carry_refuses_another_courses_evaluation_in_one_line(tmp_path):
    fork = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    earlier = tmp_path / "earlier"
    assert _falls(fork, "--episodes", 2, "--out", earlier).returncode == 0
    run = _run_folder(tmp_path / "new", "td3-fork", 1, final=True)
    _refused(tmp_path, [str(run), "--episodes", "3", "--carry", str(earlier)],
             f"--carry {earlier}: it ran other courses: episodes 2, here 3")
    _refused(tmp_path, [str(run), "--carry", str(tmp_path / "runs")],
             "no falls.csv and falls.json there")


def test_a_study_s_run_is_named_by_its_arm_not_its_preset(tmp_path):
    """A one-factor study's arms share a preset: bc_alpha=10 is a td3-fork-bc config."""
    experiment = tmp_path / "bc-alpha"
    run = _run_folder(experiment / "runs", "td3-fork-bc", 0, final=True)
    run = run.rename(experiment / "runs" / "bc_alpha_10_BipedalWalkerHardcore-v3_s0_b124a_00000")
    (experiment / "ablation.json").write_text(json.dumps(
        {"configs": {"bc_alpha=10/BipedalWalkerHardcore-v3/s0": {}}}))
    plain = _run_folder(tmp_path / "plain", "td3-fork-bc", 0, final=True)
    proc = _falls(run, plain, "--episodes", 2, "--out", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((tmp_path / "out" / "falls.csv").open()))
    assert [r["variant"] for r in rows[::2]] == ["bc_alpha=10"] * 2 + ["td3-fork-bc"] * 2


def test_the_machine_is_described_before_any_output_is_written(tmp_path, monkeypatch):
    # An --out inside the repository (reports/...) would otherwise record the commit as dirty
    # with the evaluation's own files.
    import algos.machine
    from algos.tools import falls

    out = tmp_path / "out"
    seen = []
    monkeypatch.setattr(algos.machine, "describe_machine",
                        lambda: seen.append(sorted(p.name for p in out.glob("*"))) or {"commit": "c"})
    run = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    assert falls.main([str(run), "--episodes", "1", "--out", str(out)]) == 0
    assert seen == [[]]
    assert json.loads((out / "falls.json").read_text())["machine"]["commit"] == "c"


def test_an_evaluation_carries_itself_when_its_runs_actor_files_are_gone(tmp_path):
    # The committed reports keep falls.csv but not every run's actor files: an evaluation of
    # the later runs alone, carrying its own --out, keeps every earlier episode and GIF.
    fork = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    bc = _run_folder(tmp_path / "runs", "td3-fork-bc", 0, final=True)
    out = tmp_path / "out"
    assert _falls(fork, bc, "--episodes", 3, "--out", out, "--gif").returncode == 0
    before = list(csv.DictReader((out / "falls.csv").open()))
    gifs = {g["variant"]: (out / g["gif"]).read_bytes()
            for g in json.loads((out / "falls.json").read_text())["gifs"]}
    new = _run_folder(tmp_path / "new", "td3-fork", 1, final=True)
    proc = _falls(new, "--episodes", 3, "--out", out, "--carry", out, "--reuse", "--gif")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((out / "falls.csv").open()))
    assert rows[:6] != before[:6] and rows[6:] == before  # seed 1 runs, the rest is carried
    meta = json.loads((out / "falls.json").read_text())
    assert meta["carried"] == ["td3-fork seed 0 best", "td3-fork seed 0 final",
                               "td3-fork-bc seed 0 best", "td3-fork-bc seed 0 final"]
    assert {e.get("carried_from") for e in meta["evaluated"][2:]} == {str(out)}
    assert (out / "td3-fork-bc.gif").read_bytes() == gifs["td3-fork-bc"]
    # Carried a second time, the episodes keep the folder they first ran in.
    proc = _falls(new, "--episodes", 3, "--out", out, "--carry", out, "--reuse", "--gif")
    assert proc.returncode == 0, proc.stderr
    assert list(csv.DictReader((out / "falls.csv").open())) == rows
    again = json.loads((out / "falls.json").read_text())
    assert again["carried"] == meta["carried"]
    assert again["reused"] == ["td3-fork seed 1 best", "td3-fork seed 1 final"]
    assert [e.get("carried_from") for e in again["evaluated"]] == [None] * 2 + [str(out)] * 4


def test_an_interrupted_evaluation_resumes_from_the_actors_it_finished(tmp_path, monkeypatch):
    from algos.tools import falls

    fork = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    bc = _run_folder(tmp_path / "runs", "td3-fork-bc", 0, final=False)
    args = [str(fork), str(bc), "--episodes", "3", "--out", str(tmp_path / "out")]
    assert falls.main([*args[:-1], str(tmp_path / "whole")]) == 0
    real, ran = falls.evaluate_actor, []

    def interrupted_at_the_second_actor(run, config, actor, seeds):
        if ran:
            raise KeyboardInterrupt
        ran.append((config["variant"], actor))
        return real(run, config, actor, seeds)

    monkeypatch.setattr(falls, "evaluate_actor", interrupted_at_the_second_actor)
    with pytest.raises(KeyboardInterrupt):
        falls.main(args)
    assert not (tmp_path / "out" / "falls.csv").exists()
    assert len(list((tmp_path / "out" / PARTIAL_DIR).glob("*.json"))) == 1

    def counted(run, config, actor, seeds):
        ran.append((config["variant"], actor))
        return real(run, config, actor, seeds)

    monkeypatch.setattr(falls, "evaluate_actor", counted)
    assert falls.main(args) == 0  # the same command again: only the two actors left run
    assert ran == [("td3-fork", "best"), ("td3-fork", "final"), ("td3-fork-bc", "best")]
    assert (tmp_path / "out" / "falls.csv").read_bytes() == (tmp_path / "whole" / "falls.csv").read_bytes()
    meta = json.loads((tmp_path / "out" / "falls.json").read_text())
    assert meta["resumed"] == ["td3-fork seed 0 best"] and meta["reused"] == []
    whole = json.loads((tmp_path / "whole" / "falls.json").read_text())
    assert meta["env_steps"] == whole["env_steps"]  # the resumed actor's episodes count
    assert not (tmp_path / "out" / PARTIAL_DIR).exists()


def test_actors_kept_on_other_courses_are_not_resumed(tmp_path, monkeypatch):
    from algos.tools import falls

    fork = _run_folder(tmp_path / "runs", "td3-fork", 0, final=True)
    out = tmp_path / "out"
    real = falls.evaluate_actor

    def interrupted_after_one(run, config, actor, seeds):
        if actor == "final":
            raise KeyboardInterrupt
        return real(run, config, actor, seeds)

    monkeypatch.setattr(falls, "evaluate_actor", interrupted_after_one)
    with pytest.raises(KeyboardInterrupt):
        falls.main([str(fork), "--episodes", "3", "--out", str(out)])
    monkeypatch.setattr(falls, "evaluate_actor", real)
    assert falls.main([str(fork), "--episodes", "2", "--out", str(out)]) == 0
    meta = json.loads((out / "falls.json").read_text())
    assert meta["resumed"] == [] and len(list(csv.DictReader((out / "falls.csv").open()))) == 4
