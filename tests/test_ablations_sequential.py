"""The sequential runner (ablations/sequential.py) with a fake runner that writes synthetic
runs (tests/sequential_fakes.py): no training, no Ray. Looks run as parts and join into
one study whose meta.json records every look; a clear effect stops early, a noisy null
runs to the cap; two studies on one --out share their baseline runs (each trained once);
an interrupted look resumes with the trials its experiment holds; a dry run writes
nothing; bad input fails in one line before torch or Ray is imported. Tests that need no
more than two looks use a design that has two (3, then 5 seeds). One slow test runs the
real runner: two looks of two tiny Pendulum-v1 runs through Ray Tune, then a resume."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from ablations.__main__ import main
from ablations.sequential import Request, SequentialError, run_until_decided, solved_threshold
from ablations.studies import plan
from analysis.numbers.sequential import Design
from tests.sequential_fakes import FakeRunner

REPO = Path(__file__).resolve().parents[1]
ENV = "Pendulum-v1"
NOISY = (300.0, 100.0)  # (mean, sd) of a variant's runs: the noise of BipedalWalker's returns
THRESHOLD = 300.0  # the fake runs' returns are about 300; Pendulum-v1 registers no threshold
SHORT = {"max_seeds": 5}  # two looks (3, then 5 seeds): for the tests that need no more


def request(out: Path, study: str, **design) -> Request:
    return Request(study, "smoke", (ENV,), 3, 3000, None, {}, Design(**design), out,
                   command=f"python -m ablations run {study} --until-decided",
                   threshold=THRESHOLD)


def run(req: Request, fake: FakeRunner, **kw) -> tuple[int, list[str]]:
    lines: list[str] = []
    return run_until_decided(req, runner=fake, echo=lines.append, **kw), lines


def sequential_meta(out: Path, study: str) -> dict:
    return json.loads((out / study / "meta.json").read_text())


def test_a_clear_effect_is_decided_early_and_every_look_is_recorded(tmp_path):
    fake = FakeRunner({"hidden=400-300": (300, 20), "hidden=256-256": (200, 20)})
    code, lines = run(request(tmp_path, "hidden"), fake)
    assert code == 0, lines
    meta = sequential_meta(tmp_path, "hidden")
    seq = meta["sequential"]
    (comparison,) = seq["comparisons"]
    assert comparison["verdict"] == "supported"  # the claim: 256-256 ends lower
    assert comparison["status"] == "decided" and comparison["seeds"] < 10
    looks = seq["looks"]
    assert [x["look"] for x in comparison["looks"]] == [x["look"] for x in looks]
    last = comparison["looks"][-1]
    assert last["p"] <= last["level"] and last["interval"][1] < 0
    assert all(x["p"] > x["level"] for x in comparison["looks"][:-1])  # not before
    # Look k has 3 + 2 (k - 1) seeds of both variants; each ran once, as a part of its own.
    n = 3 + 2 * (len(looks) - 1)
    assert looks[-1]["seeds"] == {"hidden=400-300": list(range(n)),
                                  "hidden=256-256": list(range(n))}
    assert len(fake.trained) == 2 * n == len(set(fake.trained))
    assert [x["part"] for x in looks] == [f"looks/{k}/hidden" for k in range(1, len(looks) + 1)]
    tidy = pd.read_csv(tmp_path / "hidden" / "tidy.csv")
    assert tidy.groupby("variant")["seed"].nunique().to_dict() == {"hidden=256-256": n,
                                                                  "hidden=400-300": n}
    assert meta["trials"] == 2 * n and meta["trials_reused"] == 0
    assert [p["path"] for p in meta["parts"]] == [str(tmp_path / "hidden" / x["part"])
                                                  for x in looks]


def test_a_noisy_null_runs_to_the_cap_and_says_so(tmp_path):
    fake = FakeRunner({"hidden=400-300": NOISY, "hidden=256-256": NOISY})
    code, _ = run(request(tmp_path, "hidden"), fake)
    assert code == 0
    (comparison,) = sequential_meta(tmp_path, "hidden")["sequential"]["comparisons"]
    assert comparison["status"] == "at the cap"
    assert comparison["verdict"] == "not decided at 10 seeds" and comparison["seeds"] == 10
    assert [x["n"] for x in comparison["looks"]] == [3, 5, 7, 9, 10]
    low, high = comparison["looks"][-1]["interval"]
    assert low < 0 < high and high - low > 100  # wider than the +-50 margin


def test_a_small_noise_null_stops_as_equivalent_within_the_margin(tmp_path):
    fake = FakeRunner({"hidden=400-300": (300, 5), "hidden=256-256": (301, 5)})
    code, _ = run(request(tmp_path, "hidden"), fake)
    assert code == 0
    (comparison,) = sequential_meta(tmp_path, "hidden")["sequential"]["comparisons"]
    assert comparison["verdict"] == "equivalent within +-50 points"
    low, high = comparison["looks"][-1]["interval"]
    assert -50 < low and high < 50 and comparison["seeds"] < 10


def test_two_studies_on_one_out_train_each_baseline_seed_once(tmp_path):
    fake = FakeRunner({"hidden=400-300": NOISY, "hidden=256-256": NOISY,
                       "reward_shaping=on": NOISY, "reward_shaping=off": (150, 100)})
    assert run(request(tmp_path, "hidden", **SHORT), fake)[0] == 0  # to the cap: seeds 0-4
    code, lines = run(request(tmp_path, "shaping", **SHORT), fake)
    assert code == 0, lines
    shaping = sequential_meta(tmp_path, "shaping")
    n = len(shaping["sequential"]["looks"][-1]["seeds"]["reward_shaping=on"])
    assert n == 5  # it took both looks, so the second look's baseline was shared too
    # The baseline (td3-fork-bc as it is) ran in the hidden study only: every one of its
    # seeds once; the shaping study reused them, as its meta.json says.
    baseline = [t for t in fake.trained if "=400-300/" in t or "=on/" in t]
    assert sorted(baseline) == sorted(f"hidden:hidden=400-300/{ENV}/s{s}" for s in range(5))
    assert shaping["trials_reused"] == n
    assert {r["source_study"] for r in shaping["reused"]} == {"hidden"}
    assert all(r["trial"].startswith("reward_shaping=on/") for r in shaping["reused"])


def test_an_interrupted_look_resumes_and_ends_as_an_uninterrupted_study(tmp_path):
    truth = {"hidden=400-300": NOISY, "hidden=256-256": NOISY}
    whole = FakeRunner(truth)
    run(request(tmp_path / "whole", "hidden", **SHORT), whole)
    cut = FakeRunner(truth, interrupt_at={"looks/2"})
    code, _ = run(request(tmp_path / "cut", "hidden", **SHORT), cut)
    assert code == 130
    assert len(sequential_meta(tmp_path / "cut", "hidden")["sequential"]["looks"]) == 1
    code, lines = run(request(tmp_path / "cut", "hidden", **SHORT), cut)
    assert code == 0, lines
    assert lines[1].startswith("look 1: finished")  # not run again
    assert [c[0] for c in cut.calls] == ["looks/1", "looks/2", "looks/2"]
    assert sorted(cut.trained) == sorted(whole.trained)  # nothing trained twice
    a = sequential_meta(tmp_path / "whole", "hidden")["sequential"]
    b = sequential_meta(tmp_path / "cut", "hidden")["sequential"]
    assert a["comparisons"] == b["comparisons"]


def test_until_look_stops_the_command_and_the_same_command_without_it_goes_on(tmp_path):
    truth = {"hidden=400-300": NOISY, "hidden=256-256": NOISY}
    whole = FakeRunner(truth)
    run(request(tmp_path / "whole", "hidden", **SHORT), whole)
    fake = FakeRunner(truth)
    code, lines = run(replace(request(tmp_path / "cut", "hidden", **SHORT), until_look=1), fake)
    assert code == 0 and lines[-1] == (
        "stopped after look 1, as --until-look 1 asks: look 2 would add seeds to "
        "hidden=256-256, hidden=400-300; the same command without --until-look goes on from here")
    assert len(sequential_meta(tmp_path / "cut", "hidden")["sequential"]["looks"]) == 1
    code, lines = run(replace(request(tmp_path / "cut", "hidden", **SHORT), until_look=1), fake)
    assert code == 0 and lines[1].startswith("look 1: finished") and len(fake.calls) == 1
    code, lines = run(request(tmp_path / "cut", "hidden", **SHORT), fake)
    assert code == 0 and lines[1].startswith("look 1: finished")
    assert sorted(fake.trained) == sorted(whole.trained)  # as one command, nothing twice
    a = sequential_meta(tmp_path / "whole", "hidden")["sequential"]
    b = sequential_meta(tmp_path / "cut", "hidden")["sequential"]
    assert a["comparisons"] == b["comparisons"]


def test_a_look_in_progress_keeps_its_trials_when_another_study_finishes_them(tmp_path):
    fake = FakeRunner({"hidden=400-300": NOISY, "hidden=256-256": NOISY,
                       "reward_shaping=on": NOISY, "reward_shaping=off": (150, 100)},
                      interrupt_at={"looks/2"})
    assert run(request(tmp_path, "hidden", **SHORT), fake)[0] == 130  # look 2: s3 finished
    # The shaping study's look 2 reuses that finished s3 and trains the baseline's s4 ...
    assert run(request(tmp_path, "shaping", **SHORT), fake)[0] == 0
    assert f"shaping:reward_shaping=on/{ENV}/s4" in fake.trained
    # ... which the resumed hidden look 2 does not take from it: its experiment holds s4
    # (the fake runner, like Tune, refuses another grid at the same place), so it trains it.
    code, lines = run(request(tmp_path, "hidden", **SHORT), fake)
    assert code == 0, lines
    assert fake.calls[-1][0] == "looks/2" and fake.calls[-1][2] == []
    assert f"hidden:hidden=400-300/{ENV}/s4" in fake.trained


def test_a_dry_run_shows_the_next_look_and_writes_nothing(tmp_path):
    fake = FakeRunner({"hidden=400-300": NOISY, "hidden=256-256": NOISY},
                      interrupt_at={"looks/2"})
    run(request(tmp_path, "hidden"), fake)
    before = sorted(p for p in tmp_path.rglob("*"))
    code, lines = run(request(tmp_path, "hidden"), fake, dry_run=True)
    assert code == 0
    assert sorted(p for p in tmp_path.rglob("*")) == before
    assert lines[1] == f"look 1: finished ({tmp_path / 'hidden' / 'looks' / '1' / 'hidden'})"
    assert lines[3].startswith("look 2: 4 runs; 0 reused, 4 to run")
    assert f"  run   hidden=400-300/{ENV}/s3" in lines
    assert lines[-1].startswith("(dry run: look 2 trains 4 run(s)")
    assert len(fake.calls) == 2  # the dry run called no runner


def test_a_dry_run_of_a_reused_first_look_analyses_it(tmp_path):
    fake = FakeRunner({"hidden=400-300": NOISY, "hidden=256-256": NOISY,
                       "reward_shaping=on": NOISY, "reward_shaping=off": NOISY})
    run(request(tmp_path, "hidden", max_seeds=3), fake)  # a fixed 3-seed study to reuse
    req = Request("shaping", "smoke", (ENV,), 3, 3000, None, {}, Design(), tmp_path / "new",
                  reuse=(str(tmp_path),), threshold=THRESHOLD)
    code, lines = run(req, fake, dry_run=True)
    assert code == 0
    assert lines[1] == "look 1: 6 runs; 3 reused, 3 to run"
    assert not (tmp_path / "new").exists()


def test_resuming_with_another_design_is_refused_in_one_line(tmp_path):
    fake = FakeRunner({"hidden=400-300": NOISY, "hidden=256-256": NOISY})
    run(request(tmp_path, "hidden", max_seeds=3), fake)  # one look: a fixed design
    with pytest.raises(SequentialError, match=r"another design \(max_seeds 3 vs 8"):
        run(request(tmp_path, "hidden", max_seeds=8), fake)


def test_the_baseline_must_stay_in_the_study(tmp_path):
    req = Request("hidden", "smoke", (ENV,), 3, 3000, ("hidden=256-256",), {}, Design(), tmp_path,
                  threshold=THRESHOLD)
    with pytest.raises(SequentialError, match="keep it in --variants"):
        run(req, FakeRunner({}))


BAD_INPUT = [
    (["--until-decided", "--max-seeds", "1"], "--max-seeds must be >= 2"),
    (["--until-decided", "--margin", "foo=1"], "unknown score 'foo' in --margin; valid: final_"),
    (["--until-decided", "--margin", "-3"], "bad --margin '-3'"),
    (["--seeds-per-look", "2"], "--seeds-per-look needs --until-decided"),
    (["--until-decided", "--seed-list", "3", "4"], "not --seed-list"),
    (["--until-decided", "--seeds", "12"], "look 1 has 12 seeds, more than --max-seeds 10"),
    (["--until-decided", "--alpha", "2"], "--alpha must be in (0, 1)"),
    (["--until-decided", "--variants", "hidden=256-256"], "keep it in --variants"),
    (["--threshold", "300"], "--threshold needs --until-decided"),
    (["--until-look", "1"], "--until-look needs --until-decided"),
    (["--until-decided", "--until-look", "0"], "--until-look must be >= 1 (look 1 is the first), got 0"),
    (["--until-decided", "--threshold", "nan"], "--threshold must be a finite return, got nan"),
    (["--until-decided"], "no solved threshold for the threshold scores: Gymnasium registers "
                          "none common to Pendulum-v1; give --threshold"),
]


@pytest.mark.parametrize(("flags", "message"), BAD_INPUT)
def test_bad_sequential_input_fails_in_one_line(tmp_path, capsys, flags, message):
    code = main(["run", "hidden", "--envs", ENV, "--out", str(tmp_path), *flags])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert not any(tmp_path.iterdir())


def test_bad_sequential_input_is_refused_before_torch_or_ray_is_imported(tmp_path):
    wrapper = ("import runpy, sys\n"
               "sys.argv = ['ablations', *sys.argv[1:]]\n"
               "try:\n"
               "    runpy.run_module('ablations', run_name='__main__', alter_sys=True)\n"
               "finally:\n"
               "    print(sorted(m for m in ('torch', 'ray') if m in sys.modules))\n")
    flags, message = BAD_INPUT[-1]  # the latest check: after the plan, the env's threshold
    proc = subprocess.run([sys.executable, "-c", wrapper, "run", "hidden", "--envs", ENV,
                           "--out", str(tmp_path), *flags], cwd=REPO, capture_output=True,
                          text=True, timeout=180)
    assert proc.returncode == 2 and message in proc.stderr
    assert proc.stdout.strip() == "[]"


def test_a_dry_run_from_the_command_line_creates_no_folder(tmp_path, capsys):
    out = tmp_path / "results"
    code = main(["run", "hidden", "--envs", ENV, "--out", str(out), "--until-decided",
                 "--threshold", "-200", "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 0 and lines[1] == "look 1: 4 runs; 0 reused, 4 to run"  # smoke: 2 seeds
    assert lines[-1].startswith("(dry run: look 1 trains 4 run(s)") and not out.exists()


def test_the_solved_threshold_is_the_envs_registered_one_unless_given():
    p = plan("hidden", "smoke", envs=["BipedalWalker-v3"])
    req = Request("hidden", "smoke", ("BipedalWalker-v3",), None, None, None, {}, Design(),
                  Path("unused"))
    assert solved_threshold(req, p) == 300.0
    assert solved_threshold(replace(req, threshold=250.0), p) == 250.0


@pytest.mark.slow
def test_a_tiny_sequential_study_runs_its_looks_through_ray_tune_and_resumes_without_training(
        tmp_path):
    # The real runner, as small as a sequential study gets: the shaping study's two arms on
    # Pendulum-v1, 300 steps a run; look 1 at one seed per arm (no test possible yet), look 2
    # one more (two per arm: the cap). Two looks of two runs, each a Tune experiment of its
    # own, on one local Ray instance; then the same command again trains nothing.
    import ray

    tiny = {"eval_every": 100, "checkpoint_every": 300, "warmup": 100, "eval_episodes": 1,
            "hidden": (32, 32), "system_hidden": (32, 32), "reward_hidden": (32, 32),
            "batch_size": 32, "max_episode_steps": 100}
    req = Request("shaping", "smoke", (ENV,), 1, 300, None, tiny,
                  Design(max_seeds=2, seeds_per_look=1), tmp_path / "results", command="pytest",
                  runner_options={"max_concurrent": 2}, threshold=-200.0)
    lines: list[str] = []
    started = not ray.is_initialized()
    if started:
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        assert run_until_decided(req, echo=lines.append) == 0, lines
    finally:
        if started:
            ray.shutdown()
    study = tmp_path / "results" / "shaping"
    meta = sequential_meta(tmp_path / "results", "shaping")
    arms = ("reward_shaping=on", "reward_shaping=off")
    assert meta["sequential"]["looks"] == [
        {"look": 1, "part": "looks/1/shaping", "seeds": dict.fromkeys(arms, [0])},
        {"look": 2, "part": "looks/2/shaping", "seeds": dict.fromkeys(arms, [0, 1])}]
    (comparison,) = meta["sequential"]["comparisons"]
    assert [(x["look"], x["n"], x["n_baseline"]) for x in comparison["looks"]] == [(2, 2, 2)]
    assert comparison["status"] in ("decided", "equivalent", "at the cap")
    assert (meta["trials"], meta["trial_status"]["finished"], meta["trials_reused"]) == (4, 4, 0)
    for k in (1, 2):  # each look trained its two runs in a Tune experiment of its own
        part = study / "looks" / str(k) / "shaping"
        look = json.loads((part / "meta.json").read_text())
        assert (look["trials_run"], look["trials_reused"]) == (2, 0)
        assert (part / "tuner.pkl").is_file() and look["experiment_path"] == str(part)
    again: list[str] = []

    def no_training(*args, **kwargs):
        raise AssertionError("a finished look was run again")

    assert run_until_decided(req, runner=no_training, echo=again.append) == 0
    assert [ln.split(" (")[0] for ln in again if ln.startswith("look ")] == [
        "look 1: finished", "look 2: finished"]
    assert sequential_meta(tmp_path / "results", "shaping")["sequential"] == meta["sequential"]


def test_a_first_look_that_is_all_reused_goes_through_the_real_runner_without_ray(tmp_path):
    # As for the committed studies: look 1 takes every run from --reuse, so ablations.tune.run
    # writes its part without starting Ray; the later looks here come from the fake runner.
    from ablations.tune import run as tune_run

    fake = FakeRunner({"hidden=400-300": (300, 20), "hidden=256-256": (200, 20),
                       "reward_shaping=on": (300, 20), "reward_shaping=off": (100, 20)})
    run(request(tmp_path / "earlier", "shaping", max_seeds=3), fake)  # 3 seeds, to reuse
    calls = []

    def runner(plan, *, reused, **kw):
        calls.append(len(plan.trials) == len(reused))
        return (tune_run if calls[-1] else fake)(plan, reused=reused, **kw)

    req = Request("shaping", "smoke", (ENV,), 3, 3000, None, {}, Design(**SHORT),
                  tmp_path / "new", reuse=(str(tmp_path / "earlier"),), command="pytest",
                  threshold=THRESHOLD)
    code, lines = run_until_decided(req, runner=runner, echo=(out := []).append), out
    assert code == 0, lines
    assert calls[0] is True
    look1 = json.loads((tmp_path / "new" / "shaping" / "looks" / "1" / "shaping" /
                        "meta.json").read_text())
    assert (look1["trials_run"], look1["trials_reused"]) == (0, 6)
    assert look1["experiment_path"] is None  # no Tune experiment: nothing ran
    meta = sequential_meta(tmp_path / "new", "shaping")
    assert meta["trials_reused"] >= 6 and meta["sequential"]["comparisons"][0]["looks"]
