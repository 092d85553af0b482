"""The varied components' logged terms (analysis/numbers/logged_terms.py): each run's mean
per third of its steps, the median over runs, rows only where a component logged, and only
for the components whose settings the study varies."""

from types import SimpleNamespace

import numpy as np
import pandas as pd

from analysis.numbers.logged_terms import COLUMNS, logged_terms, third_of
from analysis.writing.report_sections import logged_terms_section

STEPS = np.arange(0, 100, 10)  # 0..90: thirds 0-20, 30-50, 60-90 (the last step joins the last)


def _run(variant: str, seed: int, bc_term, bc_lambda) -> pd.DataFrame:
    return pd.DataFrame({"study": "s", "variant": variant, "env": "E", "seed": seed,
                         "step": STEPS, "eval_return_mean": 0.0, "bc_term": bc_term,
                         "bc_lambda": bc_lambda, "bc_filter_frac": np.nan})


def _tidy() -> pd.DataFrame:
    seed0 = STEPS / 10.0
    seed0[0] = np.nan  # no update before the first evaluation
    return pd.concat([
        _run("off", 0, np.nan, np.nan),  # BC off: the columns stay empty
        _run("on", 0, seed0, 0.5),
        _run("on", 1, 2 * STEPS / 10.0, 0.25),
    ], ignore_index=True)


def test_third_of_splits_a_run_s_steps_into_three_with_the_last_step_in_the_last():
    assert third_of(pd.Series(STEPS)).tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 2]
    assert third_of(pd.Series([0])).tolist() == [0]


def test_each_run_s_third_is_averaged_and_the_arm_takes_the_median_of_its_runs():
    table = logged_terms(_tidy(), {"factors": ["bc"]}, ["off", "on"])
    assert list(table.columns) == COLUMNS
    assert table[["variant", "term"]].values.tolist() == [["on", "bc_term"], ["on", "bc_lambda"]]
    term = table.iloc[0]
    # seed 0: (1+2)/2, (3+4+5)/3, (6+7+8+9)/4; seed 1: twice (0+1+2)/3, ... ; medians of two
    assert [term.first_third, term.middle_third, term.last_third] == [
        (1.5 + 2.0) / 2, (4.0 + 8.0) / 2, (7.5 + 15.0) / 2]
    assert term.runs == 2 and term.help.startswith("||pi(s) - a||^2")
    assert table.iloc[1][["first_third", "middle_third", "last_third"]].tolist() == [0.375] * 3


def test_a_study_that_varies_no_component_or_whose_runs_logged_nothing_has_no_rows():
    assert logged_terms(_tidy(), {"factors": ["hidden"]}).empty
    assert logged_terms(_tidy(), {}).empty
    off = _tidy()[lambda t: t["variant"] == "off"]
    assert logged_terms(off, {"factors": ["bc_filter"]}).empty


def test_the_section_lists_each_term_s_meaning_and_one_row_per_arm_and_term():
    table = logged_terms(_tidy(), {"factors": ["bc_alpha"]})
    text = logged_terms_section(SimpleNamespace(logged_terms=table))
    assert text.startswith("## The varied components' terms in training")
    assert "- `bc_lambda`: lambda = alpha / mean|Q1(s, pi(s))|" in text
    assert "| E | on | `bc_term` | 1.75 | 6 | 11.2 | 2 |" in text
    assert logged_terms_section(SimpleNamespace(logged_terms=pd.DataFrame())) == ""
