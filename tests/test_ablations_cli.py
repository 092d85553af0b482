"""Fast tests of the ablation studies, budgets, CLI validation and tidy export (no Ray)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ablations import export
from ablations.budgets import BUDGETS
from ablations.studies import (
    BASE_PRESET,
    ONE_FACTOR,
    PAPER_ENVS,
    STUDIES,
    PlanError,
    column_value,
    parse_envs,
    parse_set,
    plan,
)
from algos import components
from algos.config import ConfigError, make_config

REPO = Path(__file__).resolve().parents[1]


def cli(*args: str, timeout: float = 60, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ablations", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, **kwargs)


# ---- studies as data -------------------------------------------------------------------


def test_every_study_is_listed_with_its_factors():
    declared = [s.name for s in components.studies()]  # each component's own (algos.components)
    assert list(STUDIES) == ["components", "init", "warmup", "hidden", "shaping",
                             "failure-replay", "adaptive-weight", "bc-alpha", "schedule",
                             *declared, "memory", "all"]
    assert STUDIES["components"].variant_names == ["td3", "td3-fork", "td3-bc", "td3-fork-bc"]
    assert STUDIES["components"].factors == ("fork", "bc")
    assert STUDIES["init"].variant_names == ["init=xavier", "init=orthogonal", "init=default"]
    assert STUDIES["warmup"].variant_names == ["warmup=10000", "warmup=5000", "warmup=20000"]
    assert STUDIES["hidden"].variant_names == ["hidden=400-300", "hidden=256-256"]
    assert STUDIES["bc-alpha"].variant_names == ["bc_alpha=2.5", "bc_alpha=1", "bc_alpha=10",
                                                 "bc_normalise=all"]
    assert STUDIES["bc-alpha"].factors == ("bc_alpha", "bc_normalise")
    assert STUDIES["failure-replay"].variant_names == ["failure_replay=on", "failure_replay=off",
                                                       "failure_rule=notebook"]
    assert STUDIES["failure-replay"].factors == ("failure_replay", "failure_rule")
    assert [v.levels for v in STUDIES["failure-replay"].variants] == [
        {"failure_replay": True, "failure_rule": "bank"},
        {"failure_replay": False, "failure_rule": "bank"},
        {"failure_replay": True, "failure_rule": "notebook"}]
    assert STUDIES["schedule"].factors == ("update_schedule",)
    assert STUDIES["shaping"].variant_names == ["reward_shaping=on", "reward_shaping=off"]
    assert STUDIES["memory"].variant_names == ["td3-fork-bc", "lstm-td3-fork-bc", "td3", "lstm-td3"]
    assert STUDIES["memory"].factors == ("memory", "fork", "bc")


@pytest.mark.parametrize("name", list(ONE_FACTOR))
def test_one_factor_study_baseline_is_the_base_agent_and_others_flip_one_setting(name):
    study = STUDIES[name]
    base = make_config(BASE_PRESET).to_dict()
    assert study.factors[0] == ONE_FACTOR[name][0]
    first = study.variants[0].nominal_config().to_dict()
    assert first == base, f"{name}: the first variant must be the base agent (its baseline)"
    for v in study.variants[1:]:
        cfg = v.nominal_config().to_dict()
        changed = [k for k in cfg if cfg[k] != base[k]]
        assert len(changed) == 1 and changed[0] in study.factors, (v.name, changed)
        assert v.name.startswith(changed[0] + "=")
        assert v.levels == {f: column_value(getattr(v.nominal_config(), f)) for f in study.factors}


@pytest.mark.parametrize("name", list(ONE_FACTOR))
def test_a_variant_name_reads_back_as_its_setting(name):
    """``key=label`` names the arm as ``--set key=label`` would set it."""
    for v in STUDIES[name].variants:
        parsed = parse_set([v.name])
        assert {k: (x, type(x)) for k, x in parsed.items()} == {
            k: (x, type(x)) for k, x in v.overrides.items()}, v.name


def test_all_runs_each_distinct_config_once():
    everything = [v.nominal_config() for s in STUDIES.values() if s.name != "all"
                  for v in s.variants]
    distinct = {json.dumps(c.to_dict(), sort_keys=True) for c in everything}
    union = STUDIES["all"]
    declared_arms = sum(len(s.levels) - 1 for s in components.studies())
    # 17 + lstm-td3, lstm-td3-fork-bc, and each declared component study's other levels
    assert len(union.variants) == len(distinct) == 19 + declared_arms
    assert union.variant_names[0] == BASE_PRESET
    assert set(union.factors) >= {"fork", "bc", "init", "warmup", "hidden", "reward_shaping",
                                  "failure_replay", "failure_rule", "adaptive_weight",
                                  "bc_alpha", "bc_normalise", "update_schedule", "memory"}
    assert set(union.member_of[BASE_PRESET]) == set(STUDIES) - {"all"}
    p = plan("all", "paper", check_envs=False)
    assert len(p.trials) == (19 + declared_arms) * 2 * 5
    assert len({json.dumps(t.config.to_dict(), sort_keys=True) for t in p.trials}) == len(p.trials)


def test_budgets():
    p = plan("components", "paper", check_envs=False)
    walker, hardcore = (p.env_config(e) for e in PAPER_ENVS)
    assert (walker.steps, walker.episodes) == (1_000_000, 800)
    assert (hardcore.steps, hardcore.episodes) == (3_000_000, 1800)
    assert p.seeds == (0, 1, 2, 3, 4) and walker.warmup == 10_000
    q = plan("components", "quick", check_envs=False)
    assert q.env_config(PAPER_ENVS[0]).steps == 100_000 and len(q.seeds) == 3
    assert q.env_config(PAPER_ENVS[0]).eval_every == 5000
    s = plan("warmup", "smoke", check_envs=False)
    cfg = s.env_config(PAPER_ENVS[0])
    assert (cfg.steps, cfg.eval_every, cfg.max_episode_steps, len(s.seeds)) == (3000, 1000, 500, 2)
    warm = {t.variant: t.config.warmup for t in s.trials if t.env == PAPER_ENVS[0]}
    assert warm == {"warmup=10000": 30, "warmup=5000": 15, "warmup=20000": 60}
    assert {t.levels["warmup"] for t in s.trials} == {10000, 5000, 20000}  # nominal levels
    assert "scaled" in s.warmup_note and "10000 -> 30" in s.warmup_note
    o = plan("components", "paper", steps=20000, seeds=1, envs=["BipedalWalker-v3"],
             check_envs=False)
    assert o.env_config("BipedalWalker-v3").steps == 20000 and o.seeds == (0,)
    assert set(BUDGETS) == {"smoke", "quick", "paper"}


def test_plan_validation():
    with pytest.raises(PlanError, match="unknown study 'foo'; valid: components, init"):
        plan("foo")
    with pytest.raises(PlanError, match="unknown budget"):
        plan("components", "huge")
    with pytest.raises(ConfigError, match="unknown env"):
        plan("components", envs=["NoSuchEnv-v0"])
    with pytest.raises(PlanError, match="unknown variant 'td4'"):
        plan("components", variants=["td4"], check_envs=False)
    with pytest.raises(PlanError, match="factor of study 'init'"):
        plan("init", overrides={"init": "orthogonal"}, check_envs=False)
    with pytest.raises(ConfigError, match="unknown init 'foo'"):
        plan("components", overrides={"init": "foo"}, check_envs=False)
    with pytest.raises(PlanError, match="--device"):
        plan("components", overrides={"device": "cuda"}, check_envs=False)
    assert parse_envs(["A-v0,B-v1", "C-v2"]) == ("A-v0", "B-v1", "C-v2")
    assert parse_set(["hidden=64,64", "fork=off", "lr=1e-3", "steps=none"]) == {
        "hidden": (64, 64), "fork": False, "lr": 1e-3, "steps": None}


def test_variant_subset_keeps_the_study_order():
    p = plan("components", envs=["Pendulum-v1"], variants=["td3-fork-bc", "td3"], seeds=1)
    assert p.variants == ("td3", "td3-fork-bc")


# ---- the CLI: fast, one line, exit 2, before Ray -----------------------------------------


def test_list_is_fast_and_does_not_import_ray():
    start = time.monotonic()
    res = cli("list")
    assert res.returncode == 0, res.stderr
    assert time.monotonic() - start < 20
    for name in STUDIES:
        assert name in res.stdout
    assert "components       fork, bc                       16     24     40" in res.stdout
    probe = subprocess.run([sys.executable, "-c",
                            "import sys, ablations.studies, ablations.__main__; "
                            "print('ray' in sys.modules)"],
                           cwd=REPO, capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip() == "False"


@pytest.mark.parametrize("args, message", [
    (["run", "foo"], "error: unknown study 'foo'; valid: components, init, warmup"),
    (["run", "components", "--budget", "huge"], "error: unknown budget 'huge'; valid: smoke"),
    (["run", "components", "--envs", "NoSuchEnv-v0"], "error: unknown env 'NoSuchEnv-v0'"),
    (["run", "components", "--envs", "CartPole-v1"], "Discrete action space"),
    (["run", "init", "--variants", "init=foo"], "error: unknown variant 'init=foo'"),
    (["run", "components", "--set", "init=foo"], "error: unknown init 'foo'; valid: xavier"),
    (["run", "components", "--set", "bogus=1"], "error: unknown setting 'bogus'"),
    (["run", "components", "--seeds", "0"], "error: argument --seeds"),
    (["run", "components", "--seed-list", "-1"], "error: argument --seed-list"),
    (["run", "components", "--seed-list", "3", "3"], "error: --seed-list names a seed twice: [3, 3]"),
    (["run", "components", "--seeds", "2", "--seed-list", "3"], "not allowed with argument"),
    (["run", "components", "--device", "tpu"], "error: unknown device 'tpu'"),
    (["run", "components", "--gpus-per-trial", "0.5"], "error: --gpus-per-trial needs --device cuda"),
    (["list", "--envs", "Foo-v0"], "error: unknown env 'Foo-v0'; any Gymnasium id"),
    (["list", "--envs", "Pendulum-v1,BipedalWalkr-v3"],
     "error: unknown env 'BipedalWalkr-v3' (did you mean BipedalWalker-v3, "),
    (["run", "components", "--set", "lr=fast"],
     "error: bad value 'fast' for lr in --set: expected a float, e.g. lr=0.0003"),
    (["run", "components", "--set", "fork=maybe"], "for fork in --set: expected on or off"),
    (["run", "components", "--set", "hidden=a,b"],
     "for hidden in --set: expected integers joined by commas or dashes, e.g. hidden=400,300"),
    (["run", "components", "--set", "warmup=1.5"],
     "for warmup in --set: expected an integer, e.g. warmup=10000"),
    (["run", "components", "--set", "steps=many"], "for steps in --set: expected an integer or none"),
])
def test_bad_input_fails_with_one_line_before_ray(args, message):
    start = time.monotonic()
    res = cli(*args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert message in lines[0]
    assert "Ray" not in res.stdout + res.stderr
    assert time.monotonic() - start < 20


def test_a_seed_list_runs_exactly_those_seeds():
    p = plan("components", "quick", envs=["Pendulum-v1"], variants=["td3"], seeds=[4, 3])
    assert p.seeds == (3, 4)
    assert [(t.seed, t.config.seed) for t in p.trials] == [(3, 3), (4, 4)]
    assert p.identity()["seeds"] == [3, 4]
    for bad, message in (([], "takes seeds >= 0"), ([1, -2], "takes seeds >= 0"),
                         ([True], "takes seeds >= 0"), ("3", "must be a positive integer")):
        with pytest.raises(PlanError, match=message):
            plan("components", "quick", envs=["Pendulum-v1"], seeds=bad)


def test_an_experiment_stored_before_the_later_settings_keeps_its_identity():
    """failure_rule and bc_normalise came later: at their defaults they are not part of an
    experiment's identity (so one stored before them still resumes); set, they are."""
    p = plan("failure-replay", "quick", envs=["Pendulum-v1"], seeds=1, check_envs=False)
    configs = p.identity()["configs"]
    assert "failure_rule" not in configs["failure_replay=on/Pendulum-v1/s0"]
    assert "bc_normalise" not in configs["failure_replay=on/Pendulum-v1/s0"]
    assert configs["failure_rule=notebook/Pendulum-v1/s0"]["failure_rule"] == "notebook"
    assert "warmup" in configs["failure_replay=on/Pendulum-v1/s0"]


def test_dry_run_prints_the_grid(tmp_path):
    res = cli("run", "hidden", "--budget", "smoke", "--envs", "Pendulum-v1", "--dry-run",
              "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "4 trials = 2 variant(s) x 1 env(s) x 2 seed(s)" in res.stdout
    assert "hidden=256-256/Pendulum-v1/s1" in res.stdout
    assert not (tmp_path / "hidden").exists()


def test_a_stored_experiment_of_another_grid_is_refused_before_ray(tmp_path):
    from ablations.storage import IDENTITY_FILE

    exp = tmp_path / "components"
    exp.mkdir()
    other = plan("components", "quick", envs=["Pendulum-v1"], seeds=1).identity()
    (exp / IDENTITY_FILE).write_text(json.dumps(other))
    res = cli("run", "components", "--budget", "smoke", "--envs", "Pendulum-v1", "--seeds", "1",
              "--out", str(tmp_path))
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line and "holds another experiment" in line
    assert "budget quick vs smoke" in line
    assert "Ray" not in res.stdout + res.stderr


# ---- the tidy export -------------------------------------------------------------------


def _record(seed: int, steps: list[int], status: str = "finished") -> export.TrialRecord:
    progress = pd.DataFrame({"step": steps, "episode": list(range(len(steps))),
                             "eval_return_mean": [float(s) for s in steps],
                             "eval_return_std": 0.0, "critic_loss": 1.0, "wall_time_s": 2.0})
    episodes = pd.DataFrame({"episode": [1, 2], "step": [100, 200], "return": [-1.0, -2.0],
                             "length": [100, 100], "fell": [0, 1], "stored": [1, 1]})
    return export.TrialRecord(trial_id=f"t_{seed}", variant="init=orthogonal", env="Pendulum-v1",
                              seed=seed, status=status, error_line="", path="x",
                              progress=progress, episodes=episodes)


def test_tidy_table_has_the_factor_columns_and_no_duplicated_steps(tmp_path):
    p = plan("init", envs=["Pendulum-v1"], variants=["init=orthogonal"], seeds=2)
    records = [_record(0, [0, 200, 200, 400]), _record(1, [0, 200], status="error")]
    tidy = export.tidy_table(p, records)
    assert list(tidy.columns[:8]) == ["study", "variant", "env", "seed", "step", "episode",
                                      "eval_return_mean", "eval_return_std"]
    assert {"init", "trial_id", "status", "critic_loss", "warmup_steps"} <= set(tidy.columns)
    assert tidy["init"].unique().tolist() == ["orthogonal"]
    assert tidy.groupby("trial_id")["step"].apply(list).to_dict() == {
        "t_0": [0, 200, 400], "t_1": [0, 200]}
    assert tidy.loc[tidy["seed"] == 1, "status"].unique().tolist() == ["error"]
    meta = {"study": "init"}
    rows = export.write_all(tmp_path, p, records, meta)
    assert rows == 5
    assert len(pd.read_parquet(tmp_path / "tidy.parquet")) == 5
    eps = pd.read_csv(tmp_path / "episodes.csv")
    assert {"study", "variant", "env", "seed", "init", "trial_id", "episode", "return"} <= set(eps)
    assert len(eps) == 4
    trials = pd.read_csv(tmp_path / "trials.csv")
    assert trials["status"].tolist() == ["finished", "error"]


# ---- meta.json: the code that ran ------------------------------------------------------


def test_meta_names_the_commit_each_session_started_with(tmp_path):
    from ablations.meta import carry_sessions, session_meta

    p = plan("hidden", envs=["Pendulum-v1"], seeds=1)
    path = tmp_path / "meta.json"

    def session(started: str, commit: str, resumed: bool, wall: float | None = 10.0) -> dict:
        meta = session_meta(p, f"run {commit}", started, wall, [], {"CPU": 2.0}, "cpu", 1, 0, "x",
                     {"cpu": "AMD EPYC", "commit": commit})
        carry_sessions(meta, path, resumed)
        export.write_meta(tmp_path, meta)
        return meta

    session("2026-12-01T10:00:00+00:00", "aaaaaaa", False, wall=None)  # provisional
    meta = session("2026-12-01T10:00:00+00:00", "aaaaaaa", False)  # the same session's end
    assert meta["machine"]["commit"] == "aaaaaaa"
    assert [s["commit"] for s in meta["sessions"]] == ["aaaaaaa"]
    meta = session("2026-12-02T10:00:00+00:00", "aaaaaaa", True)
    assert meta["machine"]["commit"] == "aaaaaaa" and len(meta["sessions"]) == 2
    meta = session("2026-12-03T10:00:00+00:00", "bbbbbbb+dirty", True)
    assert [s["commit"] for s in meta["sessions"]] == ["aaaaaaa", "aaaaaaa", "bbbbbbb+dirty"]
    assert meta["machine"] == {"cpu": "AMD EPYC",
                               "commit": "aaaaaaa (session 1, session 2); bbbbbbb+dirty (session 3)"}
    assert meta["started"] == "2026-12-01T10:00:00+00:00" and meta["wall_time_s"] == 30.0
    # a new experiment in the same place starts its own list
    meta = session("2026-12-04T10:00:00+00:00", "ccccccc", False)
    assert meta["machine"]["commit"] == "ccccccc" and len(meta["sessions"]) == 1


# ---- the OS: no CUDA, an unwritable or full --out ------------------------------------------


def test_device_cuda_without_cuda_is_refused_by_a_dry_run_too(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    res = cli("run", "components", "--envs", "Pendulum-v1", "--device", "cuda", "--dry-run",
              "--out", str(tmp_path / "results"), timeout=120)
    assert res.returncode == 2
    assert res.stderr.startswith("error: device 'cuda' is not available here: ")
    assert len(res.stderr.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


@pytest.mark.parametrize("command", [
    ["run", "components", "--envs", "Pendulum-v1", "--dry-run", "--out", "/sys/walkbench"],
    ["run", "components", "--envs", "Pendulum-v1", "--out", "/sys/walkbench"],
    ["run", "components", "--envs", "Pendulum-v1", "--storage", "/sys/walkbench/tune",
     "--out", "{tmp}/results"],
    ["merge", "{tmp}/part", "--out", "/sys/walkbench/merged"],
])
def test_an_unwritable_folder_is_refused_in_one_line_before_ray(tmp_path, command):
    res = cli(*(a.format(tmp=tmp_path) for a in command), timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: cannot write to --"), res.stderr
    assert "/sys/walkbench" in lines[0] and "Ray" not in res.stdout
    assert not list(tmp_path.iterdir())


def test_a_full_disk_while_merging_is_one_line_and_leaves_no_folder(tmp_path, monkeypatch,
                                                                   capsys):
    from ablations.__main__ import main
    from tests.test_ablations_merge import make_part

    part = make_part(tmp_path / "a", ["td3"], steps=10000)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "merged" / "tidy.csv"))

    monkeypatch.setattr(export, "write_tables", full_disk)
    assert main(["merge", str(part), "--out", str(tmp_path / "merged")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: cannot write or read a file: No space left on device "
                   f"({tmp_path / 'merged' / 'tidy.csv'})"]
    assert not (tmp_path / "merged").exists()


@pytest.mark.parametrize("args, hint", [
    (["run", "compnents"], "(did you mean components?)"),
    (["run", "components", "--budget", "quik"], "(did you mean quick?)"),
    (["run", "init", "--variants", "init=orthogonl"], "(did you mean init=orthogonal?)"),
    (["run", "init", "--set", "lrr=1"], "(did you mean lr?)"),
    (["run", "components", "--set", "init=xavir"], "(did you mean xavier?)"),
    (["run", "components", "--envs", "BipedalWalkr-v3"], "(did you mean BipedalWalker-v3, "),
])
def test_a_mistyped_name_gets_its_closest_matches(args, hint):
    res = cli(*args, "--dry-run", timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and hint in lines[0], res.stderr


def test_an_unknown_env_reads_as_trains_does(tmp_path):
    for env in ("Foo-v0", "bipedalwalker-v3"):
        ours = cli("run", "components", "--envs", env, "--dry-run", timeout=120)
        train = subprocess.run([sys.executable, "-m", "algos.train", "--env", env, "--out",
                                str(tmp_path / "run")], cwd=REPO, capture_output=True, text=True,
                               timeout=120)
        assert ours.returncode == train.returncode == 2
        assert ours.stderr == train.stderr, (ours.stderr, train.stderr)
