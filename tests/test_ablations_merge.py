"""``python -m ablations merge``: one study folder from parts run separately (no Ray)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ablations import export
from ablations import meta as meta_module
from ablations.__main__ import main
from ablations.studies import STUDIES, plan
from algos.schema import TIDY_DTYPES
from analysis.numbers.load import load_study
from analysis.writing.report import ReportOptions, write_report

REPO = Path(__file__).resolve().parents[1]
STEPS = [0, 5000, 10000]


def _record(trial, trial_id: str) -> export.TrialRecord:
    base = {"td3": 0.0, "td3-fork": 10.0, "td3-bc": 20.0}.get(trial.variant, 30.0)
    progress = pd.DataFrame({"step": STEPS, "episode": [0, 4, 9],
                             "eval_return_mean": [base + trial.seed + s / 1000 for s in STEPS],
                             "eval_return_std": 1.5, "critic_loss": [float("nan"), 0.5, 0.25]})
    episodes = pd.DataFrame({"episode": [1, 2], "step": [2500, 5000], "return": [-90.5, -80.25],
                             "length": [2500, 2500], "fell": [1, 0], "stored": [1, 1]})
    return export.TrialRecord(trial_id=trial_id, variant=trial.variant, env=trial.env,
                              seed=trial.seed, status="finished", error_line="",
                              path=f"/x/{trial_id}", progress=progress, episodes=episodes)


def make_part(root: Path, variants: list[str], envs=("BipedalWalker-v3",), *, budget="quick",
              steps=None, overrides=None, commit="aaaaaaa", started="2026-12-01T10:00:00+00:00",
              wall=100.0, study="components", seeds=2) -> Path:
    """An exported study folder as ``python -m ablations run`` writes it: root/<study>/;
    ``study``: a built-in study's name or a user's :class:`ablations.studies.Study`."""
    p = plan(study, budget, envs=list(envs), seeds=seeds, steps=steps, variants=variants,
             overrides=overrides, check_envs=False)
    name = p.study.name
    records = [_record(t, f"{root.name}_{i:05d}") for i, t in enumerate(p.trials)]
    machine = {"cpu": "AMD EPYC", "cores": 2, "commit": commit, "hostname": "vm"}
    command = f"python -m ablations run {name} --variants {' '.join(p.variants)} --out {root}"
    meta = meta_module.session_meta(p, command, started, wall, records, {"CPU": 2.0}, "cpu", 1, 0,
                      str(root / name), machine)
    meta_module.carry_sessions(meta, root / name / "meta.json", resumed=False)
    export.write_all(root / name, p, records, meta)
    return root / name


def run_merge(capsys, *args) -> tuple[int, str, str]:
    code = main(["merge", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_rows_come_in_the_study_order_with_their_trial_ids(tmp_path, capsys):
    # parts split by variant and by env, given out of the study's order
    a = make_part(tmp_path / "a", ["td3-fork-bc", "td3-fork"], ["Pendulum-v1", "BipedalWalker-v3"])
    b = make_part(tmp_path / "b", ["td3-bc", "td3"])
    c = make_part(tmp_path / "c", ["td3"], ["BipedalWalkerHardcore-v3"])
    code, out, err = run_merge(capsys, a, b, c, "--out", tmp_path / "m")
    assert (code, err) == (0, "")
    assert "merged 3 part(s) of study components: 14 trials" in out

    tidy = pd.read_csv(tmp_path / "m" / "tidy.csv", dtype=TIDY_DTYPES)  # as the readers read it
    runs = list(dict.fromkeys(zip(tidy["variant"], tidy["env"], tidy["seed"])))
    assert runs == [
        ("td3", "BipedalWalker-v3", 0), ("td3", "BipedalWalker-v3", 1),
        ("td3", "BipedalWalkerHardcore-v3", 0), ("td3", "BipedalWalkerHardcore-v3", 1),
        ("td3-fork", "BipedalWalker-v3", 0), ("td3-fork", "BipedalWalker-v3", 1),
        ("td3-fork", "Pendulum-v1", 0), ("td3-fork", "Pendulum-v1", 1),
        ("td3-bc", "BipedalWalker-v3", 0), ("td3-bc", "BipedalWalker-v3", 1),
        ("td3-fork-bc", "BipedalWalker-v3", 0), ("td3-fork-bc", "BipedalWalker-v3", 1),
        ("td3-fork-bc", "Pendulum-v1", 0), ("td3-fork-bc", "Pendulum-v1", 1)]
    assert tidy.groupby(["variant", "env", "seed"])["step"].apply(list).map(STEPS.__eq__).all()
    parts = [pd.read_csv(p / "tidy.csv", dtype=TIDY_DTYPES) for p in (a, b, c)]
    assert sorted(tidy["trial_id"].unique()) == sorted(pd.concat(parts)["trial_id"].unique())
    assert list(tidy.columns) == list(parts[0].columns)  # the export's columns, in its order
    # each run's rows are its part's rows, unchanged
    part_a = parts[0].set_index(["trial_id", "step"])
    merged_a = tidy.set_index(["trial_id", "step"]).loc[part_a.index]
    pd.testing.assert_frame_equal(merged_a, part_a)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "m" / "tidy.parquet"), tidy)

    episodes = pd.read_csv(tmp_path / "m" / "episodes.csv")
    assert list(dict.fromkeys(zip(episodes["variant"], episodes["env"], episodes["seed"]))) == runs
    assert len(episodes) == 2 * len(runs)
    trials = pd.read_csv(tmp_path / "m" / "trials.csv")
    assert list(zip(trials["variant"], trials["env"], trials["seed"])) == runs


def test_merged_meta_says_where_each_part_came_from(tmp_path, capsys):
    a = make_part(tmp_path / "a", ["td3-fork", "td3-fork-bc"], commit="aaaaaaa",
                  started="2026-12-01T10:00:00+00:00", wall=100.0)
    b = make_part(tmp_path / "b", ["td3", "td3-bc"], ["BipedalWalker-v3", "Pendulum-v1"],
                  commit="bbbbbbb", started="2026-12-02T09:00:00+00:00", wall=250.5)
    code, _, err = run_merge(capsys, a, b, "--out", tmp_path / "m")
    assert code == 0, err
    meta = json.loads((tmp_path / "m" / "meta.json").read_text())
    part_metas = [json.loads((p / "meta.json").read_text()) for p in (a, b)]
    assert meta["study"] == "components" and meta["budget"] == "quick"
    assert meta["variants"] == ["td3", "td3-fork", "td3-bc", "td3-fork-bc"]
    assert meta["baseline"] == "td3"
    assert meta["envs"] == ["BipedalWalker-v3", "Pendulum-v1"]
    assert meta["seeds"] == [0, 1]
    assert meta["factors"] == ["fork", "bc"]
    assert meta["steps"] == 100_000 and meta["episodes"] is None
    assert meta["steps_by_env"] == {"BipedalWalker-v3": 100_000, "Pendulum-v1": 100_000}
    assert meta["command"] == f"python -m ablations merge {a} {b} --out {tmp_path / 'm'}"
    assert meta["machine"]["cpu"] == "AMD EPYC" and meta["machine"]["cores"] == 2
    assert meta["machine"]["commit"] == f"aaaaaaa ({a}); bbbbbbb ({b})"
    assert meta["started"] == "2026-12-01T10:00:00+00:00"
    assert meta["finished"] == max(m["finished"] for m in part_metas)
    assert meta["wall_time_s"] == 350.5
    assert meta["trials"] == 12
    assert meta["trial_status"] == {"finished": 12, "error": 0, "unfinished": 0}
    assert [p["path"] for p in meta["parts"]] == [str(a), str(b)]
    for entry, part in zip(meta["parts"], part_metas):
        for key in ("command", "machine", "started", "finished", "wall_time_s", "trials",
                    "trial_status"):
            assert entry[key] == part[key], key
    assert meta["parts"][1]["machine"]["commit"] == "bbbbbbb"


def test_the_analysis_loads_a_merged_study_as_one_study(tmp_path, capsys):
    a = make_part(tmp_path / "a", ["td3", "td3-bc"])
    b = make_part(tmp_path / "b", ["td3-fork", "td3-fork-bc"])
    assert run_merge(capsys, a, b, "--out", tmp_path / "m")[0] == 0
    study = load_study(tmp_path / "m")
    assert study.warnings == []
    assert study.tidy["variant"].unique().tolist() == ["td3", "td3-fork", "td3-bc", "td3-fork-bc"]
    assert study.tidy.groupby(["variant", "env", "seed"]).ngroups == 8
    assert study.episodes is not None and len(study.episodes) == 16
    machine = json.loads((tmp_path / "m" / "meta.json").read_text())["machine"]
    assert machine == {"cpu": "AMD EPYC", "cores": 2, "commit": "aaaaaaa", "hostname": "vm"}


def test_parts_split_by_seed_join_into_one_study(tmp_path, capsys):
    a = make_part(tmp_path / "a", ["td3", "td3-bc"], seeds=2)
    b = make_part(tmp_path / "b", ["td3", "td3-bc"], seeds=[2, 3])
    code, _, err = run_merge(capsys, b, a, "--out", tmp_path / "m")
    assert (code, err) == (0, "")
    assert json.loads((tmp_path / "m" / "meta.json").read_text())["seeds"] == [0, 1, 2, 3]
    tidy = pd.read_csv(tmp_path / "m" / "tidy.csv")
    runs = list(dict.fromkeys(zip(tidy["variant"], tidy["seed"])))
    assert runs == [("td3", 0), ("td3", 1), ("td3", 2), ("td3", 3),
                    ("td3-bc", 0), ("td3-bc", 1), ("td3-bc", 2), ("td3-bc", 3)]
    # the same seed in two parts is one run twice
    c = make_part(tmp_path / "c", ["td3"], seeds=[1])
    code, _, err = run_merge(capsys, a, c, "--out", tmp_path / "m2")
    assert code == 2 and "td3/BipedalWalker-v3/s1" in err


def _command(part) -> str:
    return json.loads((part / "meta.json").read_text())["command"]


def _parts_row(readme: str, part) -> list[str]:
    """The cells of the parts table's row for ``part``."""
    row = next(line for line in readme.splitlines() if line.startswith(f"| `{part}` |"))
    return [c.strip() for c in row.strip("|").split(" | ")]


def test_the_report_of_a_merged_study_lists_each_part(tmp_path, capsys):
    a = make_part(tmp_path / "a", ["td3", "td3-bc"], commit="aaaaaaa", wall=100.0)
    b = make_part(tmp_path / "b", ["td3-fork", "td3-fork-bc"], commit="bbbbbbb", wall=250.5)
    assert run_merge(capsys, a, b, "--out", tmp_path / "m")[0] == 0
    readme = write_report(tmp_path / "m", tmp_path / "r", ReportOptions(reference=None),
                          render_figures=False).joinpath("README.md").read_text()
    assert "| Wall time (sum over the parts) | 350 s |" in readme
    for part, commit, wall in ((a, "aaaaaaa", "100 s"), (b, "bbbbbbb", "250 s")):
        cells = _parts_row(readme, part)
        assert cells[1:3] == [f"`{_command(part)}`", commit] and cells[4:] == [wall, "4"]
    # a part run by the study's own command (a look of a sequential study) points to it
    meta_path = tmp_path / "m" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["command"] = _command(a)
    meta_path.write_text(json.dumps(meta))
    readme = write_report(tmp_path / "m", tmp_path / "r2", ReportOptions(reference=None),
                          render_figures=False).joinpath("README.md").read_text()
    commands = {part: _parts_row(readme, part)[1] for part in (a, b)}
    assert commands == {a: "the command above", b: f"`{_command(b)}`"}
    # an unmerged study has no parts table
    single = write_report(a, tmp_path / "r1", ReportOptions(reference=None),
                          render_figures=False).joinpath("README.md").read_text()
    assert "run in parts" not in single and "| Wall time | 100 s |" in single


def test_the_command_line(tmp_path):
    a = make_part(tmp_path / "a", ["td3"])
    b = make_part(tmp_path / "b", ["td3-bc"])
    res = subprocess.run([sys.executable, "-m", "ablations", "merge", str(a), str(b), "--out",
                          str(tmp_path / "m")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"-> {tmp_path / 'm'}/tidy.csv" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "ablations", "merge", str(a), str(a), "--out",
                          str(tmp_path / "n")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.startswith("error: run td3/BipedalWalker-v3/s0 is in part ")
    assert not (tmp_path / "n").exists()


def _edit_meta(folder: Path, **changes) -> None:
    meta = json.loads((folder / "meta.json").read_text())
    (folder / "meta.json").write_text(json.dumps({**meta, **changes}))


BAD = {
    "missing": (lambda t, a: (t / "nowhere", a), "part {t}/nowhere does not exist (expected an exported "
                "study folder)"),
    "not a study folder": (lambda t, a: (a, make_part(t / "b", ["td3-bc"]).parent),
                           "part {t}/b is not an exported study folder: no meta.json (expected "
                           "meta.json, tidy.csv, episodes.csv, trials.csv); did you mean "
                           "{t}/b/components?"),
    "study": (lambda t, a: (a, make_part(t / "b", ["hidden=400-300"], study="hidden")),
              "part {t}/b/hidden has study 'hidden', expected 'components' (as part {a})"),
    "budget": (lambda t, a: (a, make_part(t / "b", ["td3-bc"], budget="smoke")),
               "part {t}/b/components has budget 'smoke', expected 'quick' (as part {a})"),
    "overrides": (lambda t, a: (a, make_part(t / "b", ["td3-bc"], overrides={"lr": 0.001})),
                  'part {t}/b/components has overrides {{"lr": 0.001}}, expected {{}} '
                  "(as part {a})"),
    "steps": (lambda t, a: (a, make_part(t / "b", ["td3-bc"], steps=150_000)),
              "part {t}/b/components runs BipedalWalker-v3 for 150000 steps, expected 100000 "
              "(as part {a}); the runs of one env must have the same length"),
    "twice": (lambda t, a: (a, make_part(t / "b", ["td3-bc", "td3"])),
              "run td3/BipedalWalker-v3/s0 is in part {a} and in part {t}/b/components; each "
              "(variant, env, seed) must come from one part"),
    "variant": (lambda t, a: (a, _edit_meta(b := make_part(t / "b", ["td3-bc"]),
                                            variants=["td3-bc", "td3-foo"]) or b),
                "part {t}/b/components has variant 'td3-foo', not a variant of study "
                f"'components'; valid: {', '.join(STUDIES['components'].variant_names)}"),
    "newer schema": (lambda t, a: (a, _edit_meta(b := make_part(t / "b", ["td3-bc"]),
                                                 schema_version=99) or b),
                     "part {t}/b/components: meta.json has schema_version 99; this code reads "
                     "versions up to 1 (update walkbench)"),
    "unfinished": (lambda t, a: (a, _edit_meta(b := make_part(t / "b", ["td3-bc"]),
                                               finished=None) or b),
                   "part {t}/b/components did not finish (meta.json 'finished' is null: its "
                   "last session was killed); run its command again, then merge"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_parts_fail_with_one_line_naming_the_value(tmp_path, capsys, case):
    a = make_part(tmp_path / "a", ["td3"])
    (tmp_path / "b").mkdir()
    build, message = BAD[case]
    parts = build(tmp_path, a)
    code, out, err = run_merge(capsys, *parts, "--out", tmp_path / "m")
    assert code == 2
    assert err == f"error: {message.format(t=tmp_path, a=a)}\n"
    assert not (tmp_path / "m").exists()


def test_out_may_not_be_a_part(tmp_path, capsys):
    a = make_part(tmp_path / "a", ["td3"])
    b = make_part(tmp_path / "b", ["td3-bc"])
    before = (a / "tidy.csv").read_bytes()
    code, _, err = run_merge(capsys, a, b, "--out", a)
    assert code == 2 and err == f"error: --out {a} is part {a}; merge into another folder\n"
    assert (a / "tidy.csv").read_bytes() == before


def test_a_part_exported_before_its_study_gained_a_factor_gets_that_column(tmp_path, capsys):
    """failure-replay's first two arms ran before failure_rule existed: merged with a part
    running the notebook arm, their rows read failure_rule=bank, as the study defines them."""
    old = make_part(tmp_path / "old", ["failure_replay=on", "failure_replay=off"],
                    study="failure-replay")
    for name in ("tidy.csv", "episodes.csv"):
        df = pd.read_csv(old / name)
        df.drop(columns=["failure_rule"]).to_csv(old / name, index=False)
    new = make_part(tmp_path / "new", ["failure_rule=notebook"], study="failure-replay")
    code, _, err = run_merge(capsys, old, new, "--out", tmp_path / "m")
    assert (code, err) == (0, "")
    tidy = pd.read_csv(tmp_path / "m" / "tidy.csv")
    assert list(tidy.columns) == list(pd.read_csv(new / "tidy.csv").columns)
    rules = tidy.groupby("variant", sort=False)[["failure_replay", "failure_rule"]].first()
    assert rules.to_dict("index") == {
        "failure_replay=on": {"failure_replay": True, "failure_rule": "bank"},
        "failure_replay=off": {"failure_replay": False, "failure_rule": "bank"},
        "failure_rule=notebook": {"failure_replay": True, "failure_rule": "notebook"}}
    episodes = pd.read_csv(tmp_path / "m" / "episodes.csv")
    assert list(episodes.columns) == list(pd.read_csv(new / "episodes.csv").columns)
    assert set(episodes.loc[episodes["variant"] == "failure_replay=off", "failure_rule"]) == {"bank"}
    assert json.loads((tmp_path / "m" / "meta.json").read_text())["factors"] == [
        "failure_replay", "failure_rule"]
