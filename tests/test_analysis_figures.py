"""The report's figures at small n: every run drawn under the centre curve, a y-axis that
follows the data (the band cut and said so), episode curves to the longest run with the
runs behind each point counted, and probability-of-improvement points and labels in sight."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.numbers import tables
from analysis.writing import figures


@pytest.fixture
def captured(monkeypatch):
    """The figure each plot function would save, kept open for inspection."""
    kept = {}

    def keep(fig, path):
        kept["fig"] = fig
        return path

    monkeypatch.setattr(figures, "save_figure", keep)
    yield kept
    if "fig" in kept:
        figures.plt.close(kept["fig"])


def three_seed_tidy() -> pd.DataFrame:
    """Two variants, 3 seeds, one of which (b seed 2) runs many more episodes; the runs of
    a spread so that the t band of 3 runs is far wider than the runs themselves."""
    rows = []
    finals = {"a": [300.0, 100.0, 280.0], "b": [-60.0, -50.0, -90.0]}
    for variant, ends in finals.items():
        for seed, end in enumerate(ends):
            per_step = 1 + (variant == "b" and seed == 2)  # episodes per 1000 steps
            for step in range(0, 11_000, 1000):
                rows.append({"study": "s", "variant": variant, "env": "E", "seed": seed,
                             "step": step, "episode": per_step * step // 1000,
                             "eval_return_mean": -100 + (end + 100) * step / 10_000})
    return pd.DataFrame(rows)


def test_learning_curves_draw_every_run_and_a_range_that_follows_the_data(captured, tmp_path):
    tidy = three_seed_tidy()
    curves = tables.learning_curve(tidy, "step")
    figures.plot_learning_curves(curves, tmp_path / "c.png", x="step", tidy=tidy)
    ax = captured["fig"].axes[0]
    drawn = [tuple(np.round(line.get_ydata(), 6)) for line in ax.lines]
    for _, run in tidy.groupby(["variant", "seed"]):
        assert tuple(np.round(run["eval_return_mean"].to_numpy(), 6)) in drawn
    low, high = ax.get_ylim()
    values = tidy["eval_return_mean"]
    span = values.max() - values.min()
    assert low == pytest.approx(values.min() - 0.05 * span)
    assert high == pytest.approx(values.max() + 0.05 * span)
    assert curves["ci_high"].max() > high + 100  # a's band of 3 runs: cut at the top
    assert figures.band_beyond(curves, "E", low, high) == (curves["ci_low"].min(),
                                                            curves["ci_high"].max())
    assert len(captured["fig"].axes) == 1  # every run at every step: no count strip


def test_episode_curves_reach_the_longest_run_and_count_the_runs_behind_each_point(
        captured, tmp_path):
    tidy = three_seed_tidy()
    curves = tables.learning_curve(tidy, "episode", grid_points=21)
    assert curves["episode"].max() == 20  # b seed 2's 20 episodes; the others ran 10
    b = curves[curves["variant"] == "b"].set_index("episode")
    assert b.loc[10, "n"] == 3 and b.loc[20, "n"] == 1
    assert curves[curves["variant"] == "a"].set_index("episode").loc[20, "n"] == 0
    assert figures.runs_drop_out(curves)
    figures.plot_learning_curves(curves, tmp_path / "e.png", x="episode", tidy=tidy)
    main, strip = captured["fig"].axes[:2]
    assert main.get_xlim() == (0, 20)
    counts = sorted({round(float(y)) for line in strip.lines for y in line.get_ydata()})
    assert counts == [0, 1, 3]


def test_the_report_captions_say_the_runs_are_drawn_and_the_band_is_cut(tmp_path):
    from analysis.writing.report import ReportOptions, write_report
    from tests.conftest_analysis import write_study

    folder = write_study(tmp_path / "results", three_seed_tidy())
    out = write_report(folder, tmp_path / "report", ReportOptions(reference=None, threshold=300.0),
                       render_figures=False)
    readme = (out / "README.md").read_text()
    assert "over each run (thin, in its variant's colour)" in readme
    assert "The y-axis follows the runs, not the band: the band is cut at the panel's edge" in readme
    assert "up to the longest run's last episode" in readme
    assert "the strip under each panel counts the runs behind each point" in readme
    assert "from 3 runs per variant; no bands" in readme


def test_probability_of_improvement_keeps_a_point_at_zero_and_long_names_in_sight(
        captured, tmp_path):
    rows = pd.DataFrame({"env": "BipedalWalker-v3", "variant": ["reward_shaping=off", "x"],
                         "baseline": "reward_shaping=on", "prob_improvement": [0.0, 1.0],
                         "poi_ci_low": np.nan, "poi_ci_high": np.nan})
    figures.plot_probability_of_improvement(rows, tmp_path / "p.png", label="final return")
    fig = captured["fig"]
    ax = fig.axes[0]
    low, high = ax.get_xlim()
    assert low < -0.05 and high > 1.05  # 0.00 and 1.00 off the frame
    assert [t.get_text() for t in ax.get_yticklabels()] == ["reward_shaping=off", "x"]
    assert sorted(t.get_text() for t in ax.texts) == ["0.00", "1.00"]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for label in ax.get_yticklabels():
        assert label.get_window_extent(renderer).x0 >= 0  # the name fits in the figure
    assert ax.get_position().width > 0.5  # and the panel is not squeezed by it
