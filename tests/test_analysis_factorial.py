"""A factorial study's main effects and interactions (analysis/numbers/factorial.py): the
components study's 2x2 as before, any user's full factorial (2x2, 2x3, 2x2x2) with known
truth, what is not a factorial, and the report of a user's 2x2 with its interaction row in
the report's one Holm family. Synthetic scores and fake runs: no training."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ablations.studies import plan
from ablations.user_studies import parse_vary
from analysis.numbers.factorial import Factor, contrasts, design, factorial_effects
from analysis.writing.report import ReportOptions, write_report
from tests.sequential_fakes import FakeRunner

JITTER = np.array([-0.2, -0.1, 0.0, 0.1, 0.2])


def scores_of(cells: dict[str, tuple[dict, float]], env: str = "e") -> pd.DataFrame:
    """Five runs per variant around its cell value: {variant: (factor levels, value)}."""
    return pd.DataFrame([{"variant": v, "env": env, "seed": i, **levels, "final_return": value + j}
                         for v, (levels, value) in cells.items() for i, j in enumerate(JITTER)])


def test_the_2x2_contrasts_are_the_components_studys_weights():
    fork, bc = Factor("fork", (False, True), True), Factor("bc", (False, True), True)
    assert contrasts([fork, bc]) == [
        ("FORK main effect", [-0.5, 0.5, -0.5, 0.5]),
        ("BC main effect", [-0.5, -0.5, 0.5, 0.5]),
        ("FORK x BC interaction", [0.5, -0.5, -0.5, 0.5]),
    ]


def test_a_users_2x2_recovers_its_main_effects_and_interaction():
    # cells 0, 10 (orthogonal), 5 (256-256), 25 (both): init main 15, hidden main 10,
    # interaction ((25 - 5) - (10 - 0)) / 2 = 5
    scores = scores_of({
        "init=xavier+hidden=400-300": ({"init": "xavier", "hidden": "400-300"}, 0.0),
        "init=xavier+hidden=256-256": ({"init": "xavier", "hidden": "256-256"}, 5.0),
        "init=orthogonal+hidden=400-300": ({"init": "orthogonal", "hidden": "400-300"}, 10.0),
        "init=orthogonal+hidden=256-256": ({"init": "orthogonal", "hidden": "256-256"}, 25.0),
    })
    effects = factorial_effects(scores, factors=["init", "hidden"]).set_index("effect")
    truth = {"init=orthogonal main effect": 15.0, "hidden=256-256 main effect": 10.0,
             "init=orthogonal x hidden=256-256 interaction": 5.0}
    assert list(effects.index) == list(truth)
    for name, value in truth.items():
        assert effects.loc[name, "estimate"] == pytest.approx(value)
        assert effects.loc[name, "ci_low"] <= value <= effects.loc[name, "ci_high"]
    assert effects.attrs["factors"] == ["init", "hidden"] and effects.attrs["design"] == "2x2"
    assert effects["cells"].iloc[0].startswith("init=xavier+hidden=400-300 n=5, "
                                               "init=orthogonal+hidden=400-300 n=5, ")


def test_the_reference_level_is_the_definitions_first_else_the_tables():
    cells = {"b": ({"tau": 0.02, "lr": 0.001}, 1.0), "a": ({"tau": 0.005, "lr": 0.001}, 0.0),
             "c": ({"tau": 0.005, "lr": 0.0003}, 0.0), "d": ({"tau": 0.02, "lr": 0.0003}, 1.0)}
    scores = scores_of(cells)
    seen = factorial_effects(scores, factors=["tau", "lr"])
    assert list(seen["effect"][:2]) == ["tau=0.005 main effect", "lr=0.0003 main effect"]
    definition = {"factors": [{"key": "tau", "levels": [0.005, 0.02]},
                              {"key": "lr", "levels": [0.0003, 0.001]}]}
    defined = factorial_effects(scores, factors=["tau", "lr"], definition=definition)
    assert list(defined["effect"][:2]) == ["tau=0.02 main effect", "lr=0.001 main effect"]
    assert defined["estimate"].iloc[0] == pytest.approx(1.0)


def test_a_2x3_has_a_main_effect_and_an_interaction_per_level():
    # value = 2 [init=orthogonal] + 3 [warmup=5000] - 4 [warmup=20000] + 6 [both orthogonal, 20000]
    rows = {}
    for init in ("xavier", "orthogonal"):
        for warmup in (10000, 5000, 20000):
            value = (2 * (init == "orthogonal") + 3 * (warmup == 5000) - 4 * (warmup == 20000)
                     + 6 * (init == "orthogonal" and warmup == 20000))
            rows[f"init={init}+warmup={warmup}"] = ({"init": init, "warmup": warmup}, float(value))
    effects = factorial_effects(scores_of(rows), factors=["init", "warmup"],
                                definition={"factors": [{"key": "warmup", "levels": [10000, 5000, 20000]}]})
    got = dict(zip(effects["effect"], effects["estimate"]))
    assert got == pytest.approx({  # init: no definition, so the table's first level, xavier
        "init=orthogonal main effect": 2 + 6 / 3,
        "warmup=5000 main effect": 3.0, "warmup=20000 main effect": -4 + 6 / 2,
        "init=orthogonal x warmup=5000 interaction": 0.0,
        "init=orthogonal x warmup=20000 interaction": 6 / 2})
    assert effects.attrs["design"] == "2x3"


def test_a_2x2x2_has_three_main_effects_three_pairs_and_one_triple():
    rows = {}
    for a in (False, True):
        for b in (False, True):
            for c in (False, True):
                rows[f"{a}{b}{c}"] = ({"fork": a, "bc": b, "reward_shaping": c},
                                      10.0 * a + 4.0 * (a and b) + 8.0 * (a and b and c))
    effects = factorial_effects(scores_of(rows), factors=["fork", "bc", "reward_shaping"])
    got = dict(zip(effects["effect"], effects["estimate"]))
    assert list(got) == ["FORK main effect", "BC main effect", "reward_shaping main effect",
                         "FORK x BC interaction", "FORK x reward_shaping interaction",
                         "BC x reward_shaping interaction",
                         "FORK x BC x reward_shaping interaction"]
    assert got["FORK main effect"] == pytest.approx(10 + 4 / 2 + 8 / 4)
    assert got["FORK x BC x reward_shaping interaction"] == pytest.approx(8 / 4)


@pytest.mark.parametrize("cells", [
    # one factor
    {"a": ({"tau": 0.005}, 0.0), "b": ({"tau": 0.02}, 1.0)},
    # an extra arm, as failure-replay's notebook rule: 3 of the 4 cells
    {"a": ({"failure_replay": True, "failure_rule": "bank"}, 0.0),
     "b": ({"failure_replay": False, "failure_rule": "bank"}, 0.0),
     "c": ({"failure_replay": True, "failure_rule": "notebook"}, 0.0)},
    # two variants in one cell (the memory study's fork and bc move together)
    {"a": ({"memory": "none", "fork": True}, 0.0), "b": ({"memory": "lstm", "fork": True}, 0.0),
     "c": ({"memory": "none", "fork": False}, 0.0), "d": ({"memory": "lstm", "fork": False}, 0.0),
     "e": ({"memory": "none", "fork": False}, 0.0)},
])
def test_what_is_not_a_full_factorial_has_no_effects(cells):
    scores = scores_of(cells)
    factors = [c for c in scores.columns if c not in ("variant", "env", "seed", "final_return")]
    assert design(scores, "e", factors) is None
    assert factorial_effects(scores, factors=factors).empty


def test_an_imported_baseline_sits_outside_the_factorial():
    scores = scores_of({"td3": ({"fork": False, "bc": False}, 0.0),
                        "td3-fork": ({"fork": True, "bc": False}, 1.0),
                        "td3-bc": ({"fork": False, "bc": True}, 2.0),
                        "td3-fork-bc": ({"fork": True, "bc": True}, 3.0),
                        "sb3-td3": ({"fork": None, "bc": None}, 9.0)})  # report --baseline-from
    assert len(factorial_effects(scores)) == 3


def test_a_users_2x2_report_has_its_interaction_row_in_the_one_family(tmp_path):
    st = parse_vary(["init=xavier,orthogonal", "hidden=400-300,256-256"], "ih", None)
    p = plan(st, "smoke", envs=["Pendulum-v1"], seeds=3, check_envs=False)
    FakeRunner({v: (-300.0 + 50 * i, 20.0) for i, v in enumerate(p.variants)})(
        p, out=tmp_path, command="python -m ablations run --vary ...")
    readme = write_report(tmp_path / "ih", tmp_path / "r",
                          ReportOptions(reference=None, threshold=-200.0),
                          render_figures=False)
    readme = (readme / "README.md").read_text()
    assert "## init x hidden (2x2) effects" in readme
    assert "init=orthogonal x hidden=256-256 interaction" in readme
    effects = pd.read_csv(tmp_path / "r" / "effects.csv")
    assert len(effects) == 6  # 3 effects x (final return, AUC)
    assert "the 2x2 effects (6)" in readme  # in the report's one Holm family
    assert effects["p_holm"].notna().all()


def test_a_users_2x2_keeps_its_effects_beside_an_imported_baseline(tmp_path):
    """report --baseline-from: the imported runs have no factor columns and sit outside."""
    from analysis.__main__ import main
    from tests.test_analysis_importers import ENV, write_run

    st = parse_vary(["init=xavier,orthogonal", "hidden=400-300,256-256"], "ih", None)
    p = plan(st, "smoke", envs=[ENV], seeds=2, steps=20_000, check_envs=False)
    FakeRunner({v: (100.0 + 30 * i, 20.0) for i, v in enumerate(p.variants)})(p, out=tmp_path)
    for i in (1, 2):
        write_run(tmp_path / "logs" / "td3" / f"{ENV}_{i}", [5000, 10000, 15000, 20000],
                  [[-100.0], [0.0], [100.0], [200.0 + i]])
    assert main(["import", str(tmp_path / "logs"), "--out", str(tmp_path / "sb3")]) == 0
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "ih"), "--out", str(out), "--reference", "none",
                 "--baseline-from", str(tmp_path / "sb3"), "--allow-mismatch"]) == 0
    assert set(pd.read_csv(out / "comparisons.csv")["baseline"]) == {"sb3-td3"}
    effects = pd.read_csv(out / "effects.csv")
    assert "init=orthogonal x hidden=256-256 interaction" in set(effects["effect"])
    assert "sb3-td3" not in effects["cells"].iloc[0]
