"""Studies of a user's own (``run --vary``, study files) and the built-in table they share a
builder with: validation before anything runs, the full factorial, the definition an
experiment records (resume by name, merge, reuse, export), and register_one_factor.
No Ray, no training: exported folders come from tests/test_ablations_merge.make_part."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ablations import builtin_studies, reuse, studies
from ablations.__main__ import main
from ablations.definitions import PlanError, build_study
from ablations.sequential import comparisons
from ablations.snapshot import experiment_plan
from ablations.studies import STUDIES, plan, register_one_factor, study_of
from ablations.user_studies import committed_files, parse_vary, read_study_file, resolve
from algos.config import make_config
from tests.test_ablations_merge import make_part

ENV = "Pendulum-v1"
INIT_HIDDEN = ["init=xavier,orthogonal", "hidden=400-300,256-256"]


def run_cli(capsys, *args) -> tuple[int, str, str]:
    try:
        code = main(["run", *map(str, args)])
    except SystemExit as exc:  # a usage error, from argparse
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def same_arms(a, b) -> bool:
    return ([(v.name, v.preset, dict(v.overrides), dict(v.levels)) for v in a.variants]
            == [(v.name, v.preset, dict(v.overrides), dict(v.levels)) for v in b.variants])


# ---- --vary ----------------------------------------------------------------------------------


def test_one_vary_is_a_one_factor_study_whose_first_level_is_the_baseline():
    st = parse_vary(["tau=0.005,0.02"], "tau", None)
    assert st.variant_names == ["tau=0.005", "tau=0.02"]
    assert st.factors == ("tau",)
    assert st.description == "tau 0.005 vs 0.02 (on td3-fork-bc)"
    assert st.variants[0].nominal_config() == make_config("td3-fork-bc")  # its default
    assert [v.levels for v in st.variants] == [{"tau": 0.005}, {"tau": 0.02}]
    assert st.kind == "--vary" and st.recorded == st.definition


def test_several_vary_are_a_full_factorial_first_factor_outermost():
    st = parse_vary(INIT_HIDDEN, "init-x-hidden", "td3-fork")
    assert st.variant_names == ["init=xavier+hidden=400-300", "init=xavier+hidden=256-256",
                                "init=orthogonal+hidden=400-300", "init=orthogonal+hidden=256-256"]
    assert st.factors == ("init", "hidden")
    assert {v.preset for v in st.variants} == {"td3-fork"}
    assert st.variants[3].levels == {"init": "orthogonal", "hidden": "256-256"}
    assert st.variants[3].overrides == {"init": "orthogonal", "hidden": (256, 256)}
    three = parse_vary(["tau=0.005,0.01,0.02", "lr=3e-4,1e-3"], "t", None)
    assert len(three.variants) == 6 and three.variant_names[1] == "tau=0.005+lr=0.001"


OUT = "--out"


@pytest.mark.parametrize("args, message", [
    (["--vary", "tua=0.005,0.02", "--name", "t"],
     "unknown setting 'tua' in --vary; valid: "),
    (["--vary", "tau=fast,0.02", "--name", "t"],
     "bad value 'fast' for tau in --vary: expected a float, e.g. tau=0.005"),
    (["--vary", "tau=0.005,2", "--name", "t"], "tau must be in (0, 1], got 2.0 (in --vary)"),
    (["--vary", "tau=0.005", "--name", "t"], "factor 'tau' in --vary has 1 level(s)"),
    (["--vary", "tau=0.005,5e-3", "--name", "t"],
     "levels '0.005' and '5e-3' of 'tau' in --vary are the same value, 0.005"),
    (["--vary", "reward_shaping=on,true", "--name", "t"],
     "levels 'on' and 'true' of 'reward_shaping' in --vary are the same value, on"),
    (["--vary", "hidden=400-300,400,300,400-300", "--name", "t"], "levels '400-300' and '400-300'"),
    (["--vary", "device=cpu,cuda", "--name", "t"],
     "cannot vary 'device' in --vary: it is a runtime setting: where a run runs, not what it "
     "computes; use --device"),
    (["--vary", "torch_threads=1,2", "--name", "t"], "use --cpus-per-trial"),
    (["--vary", "env=Pendulum-v1,MountainCarContinuous-v0", "--name", "t"], "use --envs"),
    (["--vary", "seed=0,1", "--name", "t"], "use --seeds"),
    (["--vary", "variant=td3,td3-bc", "--name", "t"], "use --base"),
    (["--vary", "steps=1000,2000", "--name", "t"], "use --steps or --budget"),
    (["--vary", "tau=0.005,0.02", "--name", "init"], "--name 'init' is a built-in study"),
    (["--vary", "tau=0.005,0.02", "--name", "init-hidden"],
     "--name 'init-hidden' is the study of studies/init-hidden.toml; run it by name"),
    (["--vary", "tau=0.005,0.02", "--name", "a/b"], "bad study name 'a/b' in --name"),
    (["--vary", "tau=0.005,0.02"], "--vary needs --name NAME"),
    (["--vary", "tau", "--name", "t"], "--vary needs KEY=V1,V2,..., got 'tau'"),
    (["--vary", "tau=0.005,,0.02", "--name", "t"], "has an empty level"),
    (["--vary", "tau=0.005,0.02", "--vary", "tau=0.01,0.03", "--name", "t"],
     "factor 'tau' is given twice in --vary"),
    (["--vary", "tau=0.005,0.02", "--name", "t", "--set", "tau=0.01"],
     "cannot override 'tau': it is a factor of study 't'"),
    (["--vary", "tau=0.005,0.02", "--name", "t", "--base", "td4"],
     "unknown base preset 'td4' in --vary; valid: td3, "),
    (["components", "--vary", "tau=0.005,0.02", "--name", "t"], "give a study ('components') or --vary"),
    (["components", "--base", "td3"], "--base goes with --vary"),
    ([], "the following arguments are required: study (or --vary KEY=V1,V2 --name NAME)"),
])
def test_bad_vary_input_is_one_line_exit_2_and_nothing_runs(capsys, tmp_path, args, message):
    out = tmp_path / "out"
    code, stdout, stderr = run_cli(capsys, *args, "--envs", ENV, OUT, out)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and stderr.startswith("error: ") and message in stderr, stderr
    assert not out.exists()  # no folder, no experiment, no Ray


def test_a_vary_dry_run_prints_the_factorial_grid(capsys, tmp_path):
    code, out, err = run_cli(capsys, *sum((["--vary", v] for v in INIT_HIDDEN), []), "--name",
                             "ih", "--envs", ENV, "--dry-run", OUT, tmp_path)
    assert (code, err) == (0, "")
    assert "study ih (init xavier vs orthogonal x hidden 400-300 vs 256-256 (on td3-fork-bc))" in out
    assert "8 trials = 4 variant(s) x 1 env(s) x 2 seed(s)" in out
    assert "variants (first = baseline): init=xavier+hidden=400-300, " in out


# ---- study files ----------------------------------------------------------------------------


def write(tmp_path: Path, text: str, name: str = "mine.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


TAU_FILE = """
name = "tau-file"
description = "target-network rate"
base = "td3-fork-bc"
[[factors]]
key = "tau"
levels = [0.005, 0.02]
[[arms]]
set = { lr = 1e-3 }
[[claims]]
arm = "tau=0.02"
score = "final_return"
direction = "lower"
"""


def test_a_study_file_holds_factors_arms_and_claims(tmp_path):
    st = read_study_file(write(tmp_path, TAU_FILE))
    assert st.variant_names == ["tau=0.005", "tau=0.02", "lr=0.001"]
    assert st.factors == ("tau", "lr")
    assert st.variants[2].levels == {"tau": 0.005, "lr": 0.001}
    assert st.claims == [{"arm": "tau=0.02", "score": "final_return", "direction": -1}]
    assert st.description == "target-network rate (on td3-fork-bc)"
    assert st.kind.startswith("file ") and st.kind.endswith("mine.toml")


def test_a_vary_study_and_the_same_study_file_plan_the_same_configs(tmp_path):
    path = write(tmp_path, 'name = "ih"\n' + "".join(
        f'[[factors]]\nkey = "{k}"\nlevels = {json.dumps(v.split(","))}\n'
        for k, v in (x.split("=") for x in INIT_HIDDEN)))
    a, b = parse_vary(INIT_HIDDEN, "ih", None), read_study_file(path)
    assert same_arms(a, b)
    ia, ib = (plan(s, "smoke", envs=[ENV]).identity() for s in (a, b))
    assert ia["configs_sha256"] == ib["configs_sha256"] and ia["configs"] == ib["configs"]


@pytest.mark.parametrize("text, message", [
    ('name = "x"\nfactor = []', "unknown key of a study 'factor' in "),
    ('name = "x"\n[[factors]]\nkey = "tau"\nlevels = [0.005, 0.02]\nlevel = 1',
     "unknown key of a factor 'level'"),
    ('name = "x"\n[[factors]]\nlevels = [1, 2]', "has no key"),
    ('name = "x"\n[[factors]]\nkey = "tau"\nlevels = [0.005, 5e-3]', "the same value, 0.005"),
    ('[[factors]]\nkey = "tau"\nlevels = [0.005, 0.02]', "has no name"),
    ('name = "hidden"\n[[factors]]\nkey = "tau"\nlevels = [0.005, 0.02]', "'hidden' is a built-in study"),
    ('name = "x"\n[[factors]]\nkey = "tau"\nlevels = [0.005, 0.02]\n[[arms]]\nset = { tau = 0.005 }',
     "has two arms named 'tau=0.005'"),
    ('name = "x"\n[[factors]]\nkey = "tau"\nlevels = [0.005, 0.02]\n[[arms]]\nname = "same"\n'
     'set = { tau = 0.005 }', "arms 'tau=0.005' and 'same' of "),
    ('name = "x"\n[[arms]]\npreset = "td3"', "has 1 arm(s)"),
    ('name = "x"\n[[arms]]\npreset = "td9"\n[[arms]]\npreset = "td3"', "unknown preset 'td9' of an arm"),
    ('name = "x"\nfactors = [{key = "tau", levels = [0.005, 0.02]}]\n'
     'claims = [{arm = "tau=0.005", score = "auc", direction = "higher"}]',
     "unknown arm 'tau=0.005' in a claim of "),
    ('name = "x"\nfactors = [{key = "tau", levels = [0.005, 0.02]}]\n'
     'claims = [{arm = "tau=0.02", score = "speed", direction = "higher"}]',
     "unknown score 'speed' in a claim of "),
    ('name = "x"\nfactors = [{key = "tau", levels = [0.005, 0.02]}]\n'
     'claims = [{arm = "tau=0.02", score = "auc", direction = "up"}]',
     "bad direction 'up' in a claim of "),
    ('name = "x"\nfactors = [{key = "tau", levels = [0.005, 0.02]', "is not valid TOML"),
])
def test_a_bad_study_file_is_one_line_naming_it(capsys, tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(PlanError, match=None) as err:
        read_study_file(path)
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)
    code, out, stderr = run_cli(capsys, path, "--envs", ENV, OUT, tmp_path / "out")
    assert code == 2 and stderr.count("\n") == 1 and not (tmp_path / "out").exists()


def test_every_committed_study_file_is_valid_and_runs_by_its_name(tmp_path):
    files = committed_files()
    assert "init-hidden" in files
    for name, path in files.items():
        st = resolve(name, None, None, None, None, tmp_path)
        assert st.name == name and same_arms(st, read_study_file(path))
        assert not set(st.variant_names) & set(STUDIES)  # no arm named like a study


def test_list_shows_built_in_studies_and_committed_files(capsys):
    assert main(["list", "--envs", ENV]) == 0
    out = capsys.readouterr().out
    assert "components       fork, bc                        8     12     20" in out
    files = out[out.index("study files in studies/"):]
    assert "init-hidden      init, hidden                    8     12     20" in files


# ---- what an experiment records -------------------------------------------------------------


def test_a_recorded_definition_rebuilds_the_same_study(tmp_path):
    for st in (parse_vary(INIT_HIDDEN, "ih", "td3-bc"), read_study_file(write(tmp_path, TAU_FILE))):
        again = build_study(json.loads(json.dumps(st.definition)), kind="recorded")
        assert same_arms(st, again) and again.factors == st.factors
        assert (again.description, again.claims) == (st.description, st.claims)
        assert plan(again, "quick", envs=[ENV]).identity() == plan(st, "quick", envs=[ENV]).identity()


def test_an_identity_records_a_users_study_and_not_a_built_in_one():
    assert "definition" not in plan("hidden", "smoke", envs=[ENV]).identity()
    st = parse_vary(["tau=0.005,0.02"], "tau", None)
    identity = plan(st, "smoke", envs=[ENV]).identity()
    assert identity["definition"] == st.definition
    assert same_arms(study_of(identity), st)


def test_a_users_experiment_resumes_merges_and_exports_by_its_name_alone(tmp_path, capsys):
    st = parse_vary(INIT_HIDDEN, "ih", None)
    a = make_part(tmp_path / "a", None, [ENV], study=st, seeds=1)
    b = make_part(tmp_path / "b", None, [ENV], study=st, seeds=2, budget="quick")
    meta = json.loads((a / "meta.json").read_text())
    assert meta["definition"] == st.definition and meta["factors"] == ["init", "hidden"]
    # run ih --out a: the study recorded there, without --vary
    found = resolve("ih", None, None, None, None, tmp_path / "a")
    assert same_arms(found, st) and found.kind.startswith("recorded in ")
    code, out, err = run_cli(capsys, "ih", "--envs", ENV, "--seeds", "1", "--dry-run", OUT, tmp_path / "a")
    assert (code, err) == (0, "") and "study ih (" in out
    # merge: parts of one study (their definitions agree); not with another definition
    assert main(["merge", str(a), "--out", str(tmp_path / "m")]) == 0
    merged = json.loads((tmp_path / "m" / "meta.json").read_text())
    assert merged["definition"] == st.definition and merged["factors"] == ["init", "hidden"]
    other = make_part(tmp_path / "c", None, [ENV], study=parse_vary(INIT_HIDDEN[:1], "ih", None))
    capsys.readouterr()
    assert main(["merge", str(a), str(other), "--out", str(tmp_path / "m2")]) == 2
    assert "has definition" in capsys.readouterr().err
    del b


def test_export_rebuilds_a_users_plan_from_its_identity(tmp_path):
    from ablations.storage import write_identity

    st = parse_vary(["tau=0.005,0.02"], "tau", None)
    p = plan(st, "smoke", envs=[ENV])
    write_identity(str(tmp_path / "tau"), p.identity())
    again = experiment_plan(tmp_path / "tau")
    assert again.identity() == p.identity()


def test_a_users_study_reuses_a_built_in_studys_runs_of_the_same_config(tmp_path):
    """--reuse matches runs by config, from any study: the 2x2's Xavier arms are the hidden
    study's two arms."""
    src = make_part(tmp_path / "hidden", None, [ENV], study="hidden", budget="smoke")
    p = plan(parse_vary(INIT_HIDDEN, "ih", None), "smoke", envs=[ENV])
    found = reuse.reuse(p, [src])
    assert sorted(r.key for r in found) == [f"init=xavier+hidden={h}/{ENV}/s{s}"
                                            for h in ("256-256", "400-300") for s in (0, 1)]


def test_a_sequential_study_tests_the_claims_its_definition_holds(tmp_path):
    st = read_study_file(write(tmp_path, TAU_FILE))
    p = plan(st, "smoke", envs=[ENV])
    (c,) = comparisons(p, p.variants[0])
    assert (c.arm, c.score, c.test, c.direction) == ("tau=0.02", "final_return", "welch", -1)
    plain = plan(parse_vary(["tau=0.005,0.02"], "tau", None), "smoke", envs=[ENV])
    assert [(c.arm, c.score) for c in comparisons(plain, "tau=0.005")] == [("tau=0.02", "final_return")]


# ---- the built-in table ---------------------------------------------------------------------


@pytest.fixture
def restored_table():
    """register_one_factor changes the module's table: put it back afterwards."""
    table, built = list(builtin_studies.BUILT_IN), dict(STUDIES)
    yield
    builtin_studies.BUILT_IN[:] = table
    STUDIES.clear()
    STUDIES.update(built)
    studies._one_factor_index()


def test_register_one_factor_adds_a_built_in_study_after_the_others(restored_table, tmp_path):
    before = {n: plan(n, "smoke", envs=[ENV]).identity()["configs_sha256"] for n in STUDIES if n != "all"}
    old_all = STUDIES["all"].variant_names
    st = register_one_factor("tau", "tau", (0.005, 0.02), "target-network update rate")
    assert list(STUDIES)[-2:] == ["tau", "all"] and STUDIES["tau"] is st
    assert st.variant_names == ["tau=0.005", "tau=0.02"] and st.kind == "built-in"
    assert st.recorded is None  # a built-in study is known by its name
    assert studies.ONE_FACTOR["tau"] == ("tau", (0.005, 0.02), "target-network update rate")
    assert STUDIES["all"].variant_names == [*old_all, "tau=0.02"]
    assert "tau" in STUDIES["all"].member_of["td3-fork-bc"]
    for n, sha in before.items():
        assert plan(n, "smoke", envs=[ENV]).identity()["configs_sha256"] == sha, n
    assert resolve("tau", None, None, None, None, tmp_path) is st
    with pytest.raises(PlanError, match="study 'tau' already exists"):
        register_one_factor("tau", "tau", (0.005, 0.01), "again")
    with pytest.raises(PlanError, match="its first level 0.01 must be td3-fork-bc's default 0.005"):
        register_one_factor("tau2", "tau", (0.01, 0.005), "not the default first")
    with pytest.raises(PlanError, match="unknown setting 'tua'"):
        register_one_factor("tua", "tua", (1, 2), "a typo")


def test_a_users_study_runs_until_decided_and_resumes_by_its_name(tmp_path):
    from ablations.sequential import Request, run_until_decided
    from analysis.numbers.sequential import Design
    from tests.sequential_fakes import FakeRunner

    st = read_study_file(write(tmp_path, TAU_FILE))
    fake = FakeRunner({"tau=0.005": (300, 20), "tau=0.02": (200, 20), "lr=0.001": (300, 20)})
    req = Request(st.name, "smoke", (ENV,), 3, 3000, None, {}, Design(max_seeds=5), tmp_path / "out",
                  command="python -m ablations run mine.toml --until-decided", threshold=300.0,
                  spec=st)
    assert run_until_decided(req, runner=fake, echo=lambda _: None) == 0
    meta = json.loads((tmp_path / "out" / st.name / "meta.json").read_text())
    assert meta["definition"] == st.definition
    (c,) = meta["sequential"]["comparisons"]  # the file's one claim, not each arm
    assert (c["arm"], c["score"], c["verdict"]) == ("tau=0.02", "final_return", "supported")
    again = resolve(st.name, None, None, None, None, tmp_path / "out")
    assert same_arms(again, st)
    trained = len(fake.trained)
    resumed = Request(**{**req.__dict__, "spec": again})
    assert run_until_decided(resumed, runner=fake, echo=lambda _: None) == 0
    assert len(fake.trained) == trained  # every look read back, nothing trained again
    from analysis.writing.report import ReportOptions, write_report

    report = write_report(tmp_path / "out" / st.name, tmp_path / "r",
                          ReportOptions(reference=None, threshold=300.0), render_figures=False)
    readme = (report / "README.md").read_text()
    said = ("this harness's hypothesis (a claim of the study's definition): tau=0.02 scores "
            "lower than the baseline on final_return")
    assert readme.count(said) == 2  # the sequential verdict and the claims section quote it


@pytest.mark.slow  # four tiny training runs through Ray Tune, a resume and a report
def test_a_vary_study_trains_resumes_by_name_and_reports(tmp_path):
    import subprocess
    import sys

    from tests.test_ablations_tune import TINY_CLI

    repo = Path(__file__).resolve().parents[1]
    common = ["--budget", "smoke", "--envs", ENV, "--seeds", "2", "--steps", "600", *TINY_CLI,
              "--out", str(tmp_path / "out")]

    def cli(*args):
        return subprocess.run([sys.executable, "-m", *args], cwd=repo, capture_output=True,
                              text=True, timeout=600)

    first = cli("ablations", "run", "--vary", "tau=0.005,0.02", "--name", "tau", *common)
    assert first.returncode == 0, first.stderr[-2000:]
    again = cli("ablations", "run", "tau", *common)  # the recorded study, the same experiment
    assert again.returncode == 0, again.stderr[-2000:]
    assert "study tau (tau 0.005 vs 0.02 (on td3-fork-bc))" in again.stdout
    assert "4 of 4 trials finished" in again.stdout
    report = cli("analysis", "report", str(tmp_path / "out" / "tau"), "--out", str(tmp_path / "r"),
                 "--threshold", "-200")
    assert report.returncode == 0, report.stderr[-2000:]
    readme = (tmp_path / "r" / "README.md").read_text()
    assert "# Study `tau`" in readme and "tau=0.02" in readme
