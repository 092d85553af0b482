"""The Setup table's run time: each run's own training and evaluation time, summed, so a
study (or look) that reused all its runs does not read as costing 0 s."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.numbers.load import Study
from analysis.writing.setup_section import setup_section

ENV = "BipedalWalker-v3"


def _study(wall: dict[tuple[str, int], list[float | None]], meta: dict) -> Study:
    """Runs keyed (variant, seed), with the ``wall_time_s`` of each evaluation row."""
    rows = [{"study": "s", "variant": v, "env": ENV, "seed": seed, "step": 1000 * i,
             "eval_return_mean": 0.0, "wall_time_s": t}
            for (v, seed), times in wall.items() for i, t in enumerate(times)]
    return Study(tidy=pd.DataFrame(rows), episodes=None, meta=meta, source=Path("tidy.csv"))


def _row(study: Study) -> str | None:
    lines = [ln for ln in setup_section(study, "a").splitlines() if ln.startswith("| Run time")]
    return lines[0].split(" | ")[1].removesuffix(" |") if lines else None


def test_run_time_sums_each_runs_last_wall_time():
    # a s0 ran 3,600 s (its last row, not its sum), a s1 1,800 s: 1.5 h, 45 min per run.
    study = _study({("a", 0): [1.0, 2000.0, 3600.0], ("a", 1): [5.0, 1800.0]}, {})
    assert _row(study) == ("1.5 h over 2 runs (45 min per run; each run's own training and "
                           "evaluation time, `wall_time_s`)")


def test_reused_and_imported_runs_are_counted_apart():
    meta = {"reused": [{"trial": f"a/{ENV}/s0"}],
            "external": [{"variants": ["b"], "envs": [ENV], "source": "x"}]}
    study = _study({("a", 0): [9000.0], ("a", 1): [60.0], ("b", 0): [600.0]}, meta)
    assert _row(study).endswith("; trained by this study: 1 run, 60 s; reused from earlier "
                                "results: 1 run, 2.5 h; imported: 1 run, 10 min")


def test_an_all_reused_study_says_so_and_unknown_times_are_counted():
    meta = {"reused": [{"trial": f"a/{ENV}/s0"}, {"trial": f"a/{ENV}/s1"}]}
    study = _study({("a", 0): [7200.0], ("a", 1): [7200.0], ("a", 2): [None]}, meta)
    assert _row(study) == ("4.0 h over 2 runs (2.0 h per run; each run's own training and "
                           "evaluation time, `wall_time_s`); reused from earlier results: 2 "
                           "runs, 4.0 h; unknown for 1 run")


def test_no_row_without_wall_times():
    assert _row(_study({("a", 0): [None]}, {})) is None
    study = _study({("a", 0): [1.0]}, {})
    assert _row(Study(study.tidy.drop(columns="wall_time_s"), None, {}, Path("t"))) is None
