"""The report end to end: the FORK authors' data at 300k steps, every figure headless,
byte-for-byte regeneration (``check``), the committed reports/fork-authors, and the CLI's
one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from scipy import stats as sps

from analysis import compare, load_results, score_runs
from analysis.__main__ import main
from analysis.numbers.formats import display_path
from analysis.writing.report import ReportOptions, check_report, write_report

from .conftest_analysis import (
    REPO_ROOT,
    components_meta,
    components_tables,
    fork_authors_dir,
    write_study,
)

FIGURES = (
    "learning_curves_steps.png",
    "learning_curves_episodes.png",
    "training_episodes.png",
    "final_return_intervals.png",
    "performance_profiles.png",
    "probability_of_improvement.png",
)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = os.environ | {"MPLBACKEND": "Agg", "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "analysis", *map(str, args)],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def assert_one_line_error(result: subprocess.CompletedProcess, fragment: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert fragment in lines[0]
    assert "Traceback" not in result.stderr


def fork_values_at(step: int) -> dict[str, np.ndarray]:
    """Straight from the authors' CSVs: each seed's evaluation at ``step``."""
    src = fork_authors_dir() / "BipedalWalker-v3"
    values = {}
    for folder, variant in (("TD3", "td3"), ("TD3_FORK", "td3-fork")):
        per_seed = []
        for seed in range(5):
            raw = pd.read_csv(src / folder / f"seed{seed}.csv")
            per_seed.append(raw.loc[raw["Timesteps"] == step, "Average Return"].item())
        values[variant] = np.array(per_seed)
    return values


@pytest.fixture(scope="module")
def fork_report(tmp_path_factory):
    """The acceptance commands, through the CLI: import, then report at 300k steps."""
    root = tmp_path_factory.mktemp("fork")
    imported = run_cli("import", fork_authors_dir(), "--out", root / "results")
    assert imported.returncode == 0, imported.stderr
    made = run_cli("report", root / "results", "--out", root / "report", "--at-step", "300000")
    assert made.returncode == 0, made.stderr
    return root


def test_fork_authors_comparison_matches_scipy_at_300k(fork_report):
    values = fork_values_at(300_000)
    fork, td3 = values["td3-fork"], values["td3"]
    welch = sps.ttest_ind(fork, td3, equal_var=False).pvalue
    assert welch == pytest.approx(0.089, abs=0.005)  # the published per-seed values

    table = pd.read_csv(fork_report / "report" / "comparisons.csv")
    row = table[(table["metric"] == "final_return") & (table["variant"] == "td3-fork")].iloc[0]
    assert row["baseline"] == "td3" and row["n"] == 5 and row["n_baseline"] == 5
    assert row["p_welch"] == pytest.approx(welch, rel=1e-5)  # 6 significant digits in the CSV
    assert row["p_mwu"] == pytest.approx(
        sps.mannwhitneyu(fork, td3, alternative="two-sided").pvalue, rel=1e-5
    )
    diff = sps.trim_mean(fork, 0.25) - sps.trim_mean(td3, 0.25)
    assert row["diff"] == pytest.approx(diff, rel=1e-5)
    assert row["diff_ci_low"] < 0 < row["diff"] < row["diff_ci_high"]  # lead, CI includes 0
    # The CI is Yuen's, from scipy's trimmed Welch test: diff +- t(df) diff / statistic.
    yuen = sps.ttest_ind(fork, td3, equal_var=False, trim=0.25)
    half = sps.t.ppf(0.975, yuen.df) * diff / yuen.statistic
    assert (row["diff_ci_low"], row["diff_ci_high"]) == pytest.approx(
        (diff - half, diff + half), rel=1e-5
    )
    assert row["p_mwu_min"] == pytest.approx(2 / 252, rel=1e-5)  # 5 vs 5 can reach 0.05
    assert row["p_holm"] >= row["p_welch"] > 0.05

    # Seeds needed, independently: normal approximation with Guenther's t correction,
    # n = 2 (z_a + z_b)^2 / g^2 + z_a^2 / 4, from Hedges' g computed here, at the level
    # Holm asks of the smaller of the report's two p-values (final return and AUC): 0.05 / 2.
    pooled = np.sqrt((4 * fork.var(ddof=1) + 4 * td3.var(ddof=1)) / 8)
    g = (1 - 3 / (4 * 10 - 9)) * (fork.mean() - td3.mean()) / pooled
    assert row["hedges_g"] == pytest.approx(g, rel=1e-5)
    assert row["seeds_needed_alpha"] == pytest.approx(0.025)
    z_a, z_b = sps.norm.ppf(1 - 0.025 / 2), sps.norm.ppf(0.8)
    approx = 2 * (z_a + z_b) ** 2 / g**2 + z_a**2 / 4
    assert abs(row["seeds_needed"] - np.ceil(approx)) <= 1
    assert row["seeds_needed"] > 5

    # The API gives the same numbers unrounded.
    api = compare(score_runs(load_results(fork_report / "results"), at_step=300_000))
    api_row = api[api["metric"] == "final_return"].iloc[0]
    assert api_row["p_welch"] == pytest.approx(welch, rel=1e-12)
    assert api_row["diff"] == pytest.approx(diff, rel=1e-12)

    readme = (fork_report / "report" / "README.md").read_text()
    needed = int(row["seeds_needed"])
    assert (
        f"**td3-fork vs td3 on BipedalWalker-v3** (return at step 300,000): **Not significant** "
        f"with 5 vs 5 seeds; IQM difference +{diff:.1f} [{row['diff_ci_low']:+.1f}, "
        f"+{row['diff_ci_high']:.1f}]"
    ) in readme
    assert (f"Hedges' g {row['hedges_g']:+.2f}: {needed} seeds per side would give 80% power "
            "at 0.025.") in readme
    assert "probably smaller" not in readme
    assert "python -m analysis report" in readme and "--at-step 300000" in readme
    assert "| Machine | source: Wei & Ying" in readme and "| Started | unknown |" in readme


def test_fork_authors_report_is_self_contained_and_up_to_date(fork_report):
    report = fork_report / "report"
    for name in ("tidy.csv", "meta.json", "README.md", "scores.csv", "comparisons.csv"):
        assert (report / name).is_file(), name
    options = ReportOptions(at_step=300_000)
    assert check_report(report / "tidy.csv", report, options) == []
    assert check_report(fork_report / "results", report, options) == []
    assert (
        main(["check", str(report / "tidy.csv"), "--out", str(report), "--at-step", "300000"]) == 0
    )


@pytest.fixture(scope="module")
def components_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("components")
    tidy, episodes = components_tables(seeds=4, steps=60_000)
    results = write_study(root / "results", tidy, episodes, components_meta(tidy))
    # Pendulum-v1 registers no solved return: the threshold is given, as it must be
    out = write_report(results, root / "report",
                       ReportOptions(reference=str(fork_authors_dir()), threshold=300.0))
    return results, out


def test_every_figure_renders_headless(components_report):
    _, out = components_report
    readme = (out / "README.md").read_text()
    for name in FIGURES:
        path = out / "figures" / name
        assert path.is_file(), name
        assert path.stat().st_size > 10_000, name
        with Image.open(path) as image:
            width, height = image.size
        assert 400 <= width <= 4000 and 200 <= height <= 3000, (name, image.size)
        assert f"](figures/{name})" in readme


def test_components_report_has_the_2x2_effects_and_verdicts(components_report):
    _, out = components_report
    readme = (out / "README.md").read_text()
    assert "## FORK x BC (2x2) effects" in readme
    assert "**td3-fork-bc vs td3 on BipedalWalker-v3** (final return)" in readme
    assert (
        "dash-dotted (styles no variant of this study uses): the FORK authors' published "
        "curves (BipedalWalker-v3"
    ) in readme
    effects = pd.read_csv(out / "effects.csv")
    assert set(effects["effect"]) == {"FORK main effect", "BC main effect", "FORK x BC interaction"}
    comparisons = pd.read_csv(out / "comparisons.csv")
    required = [
        "env",
        "variant",
        "baseline",
        "metric",
        "iqm",
        "ci_low",
        "ci_high",
        "diff",
        "diff_ci_low",
        "diff_ci_high",
        "p_welch",
        "p_mwu",
        "p_holm",
        "hedges_g",
        "prob_improvement",
        "poi_ci_low",
        "poi_ci_high",
        "n",
        "n_baseline",
        "seeds_needed",
    ]
    assert not set(required) - set(comparisons.columns)
    assert len(comparisons) == 2 * 2 * 3  # metrics x envs x variants other than the baseline


def test_regeneration_is_byte_identical_and_check_spots_a_change(
    components_report, tmp_path, capsys
):
    results, out = components_report
    options = ReportOptions(reference=str(fork_authors_dir()), threshold=300.0)
    assert check_report(results, out, options) == []
    # A second, independent regeneration gives the same bytes.
    again = write_report(results, out, options, render_figures=False, write_to=tmp_path / "again")
    for name in ("README.md", "scores.csv", "comparisons.csv", "aggregates.csv", "effects.csv"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name
    # Other options give another report, and check says which files differ.
    assert any(
        p.startswith("README.md differs")
        for p in check_report(
            results, out, ReportOptions(threshold=250.0, reference=options.reference)
        )
    )
    stale = tmp_path / "stale"
    write_report(results, stale, options, render_figures=False)
    (stale / "comparisons.csv").write_text("edited\n")
    capsys.readouterr()
    assert (
        main(["check", str(results), "--out", str(stale), "--reference", str(fork_authors_dir()),
              "--threshold", "300"])
        == 1
    )
    assert capsys.readouterr().err.strip().splitlines() == [
        f"{stale} is out of date: comparisons.csv differs (first at line 1); "
        f"figures/{FIGURES[0]} missing; figures/{FIGURES[1]} missing; "
        f"figures/{FIGURES[2]} missing; figures/{FIGURES[3]} missing; "
        f"figures/{FIGURES[4]} missing; figures/{FIGURES[5]} missing"
    ]


def test_figures_are_deterministic(components_report, tmp_path):
    from analysis.writing import figures

    out = components_report[1]
    table = pd.read_csv(out / "comparisons.csv")
    first = figures.plot_probability_of_improvement(table, tmp_path / "a.png", label="x")
    second = figures.plot_probability_of_improvement(table, tmp_path / "b.png", label="x")
    assert first.read_bytes() == second.read_bytes()


def test_committed_fork_authors_report_is_up_to_date():
    committed = REPO_ROOT / "reports" / "fork-authors"
    assert (committed / "tidy.csv").is_file(), "reports/fork-authors is missing"
    problems = check_report(committed / "tidy.csv", committed, ReportOptions(at_step=300_000))
    assert problems == [], (
        "regenerate with: python -m analysis report reports/fork-authors/tidy.csv "
        "--out reports/fork-authors --at-step 300000"
    )


def test_cli_bad_inputs_fail_with_one_line(tmp_path, components_report):
    results, _ = components_report
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_one_line_error(run_cli("report", empty, "--out", tmp_path / "o"), "no results in")
    no_seed = tmp_path / "no_seed.csv"
    pd.read_csv(results / "tidy.csv").drop(columns="seed").to_csv(no_seed, index=False)
    assert_one_line_error(
        run_cli("report", no_seed, "--out", tmp_path / "o"), "missing column(s) seed"
    )
    assert_one_line_error(
        run_cli("report", results, "--out", tmp_path / "o", "--baseline", "sac", "--threshold",
                "300"),
        "baseline 'sac' is not a variant in the data; "
        "choose one of: td3, td3-fork, td3-bc, td3-fork-bc",
    )
    assert not (tmp_path / "o").exists()


def test_cli_usage_errors_are_one_line_too(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["report", "somewhere", "--out", "x", "--k-final", "x"])
    assert caught.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "invalid int value" in err[0]


def test_api_bad_inputs_raise(tmp_path):
    from analysis import AnalysisError

    with pytest.raises(AnalysisError, match="no results in"):
        write_report(tmp_path, tmp_path / "o")
    with pytest.raises(AnalysisError, match="reference .* does not exist"):
        write_report(
            REPO_ROOT / "reports" / "fork-authors",
            tmp_path / "o",
            ReportOptions(reference=str(tmp_path / "missing")),
        )


@pytest.mark.slow  # six report runs in subprocesses
def test_a_note_goes_under_the_title_and_into_the_regenerate_command(tmp_path, components_report):
    results, _ = components_report
    note = "A pipeline check at 3 seeds' budget, not a result: don't quote it."
    out = tmp_path / "noted"
    assert run_cli("report", results, "--out", out, "--reference", "none", "--note", note,
                   "--threshold", "300").returncode == 0
    readme = (out / "README.md").read_bytes()
    lines = readme.decode().splitlines()
    assert lines[:3] == ["# Study `components`", "", f"> **Note.** {note}"]
    regenerate = lines[lines.index("```") + 1]
    assert regenerate.endswith("--reference none --note 'A pipeline check at 3 seeds'\"'\"' "
                               "budget, not a result: don'\"'\"'t quote it.'")
    # `regenerate` reruns that line from the README: the check passes, a rerun changes nothing
    check = run_cli("regenerate", out, "--check")
    assert check.returncode == 0 and check.stdout.splitlines()[-1] == f"{display_path(out)} is up to date"
    (out / "scores.csv").write_text("stale\n")
    assert run_cli("regenerate", out, "--check").returncode == 1
    rerun = run_cli("regenerate", out)
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stdout.splitlines()[0] == "python -m analysis " + regenerate[len("python -m analysis "):]
    assert (out / "README.md").read_bytes() == readme
    assert run_cli("regenerate", out, "--check").returncode == 0
    assert_one_line_error(run_cli("report", results, "--out", tmp_path / "o", "--note", "a\nb"),
                          "--note must be one non-empty line, got 'a\\nb'")


def test_regenerate_names_the_reports_it_knows_when_given_another_folder(tmp_path):
    assert_one_line_error(run_cli("regenerate", REPO_ROOT / "reports" / "nope"),
                          "no report README in ")
    err = run_cli("regenerate", REPO_ROOT / "reports" / "nope").stderr
    assert "reports with a regenerate command: " in err and "fork-authors" in err
    (tmp_path / "README.md").write_text("# no command here\n")
    assert_one_line_error(run_cli("regenerate", tmp_path), "has no 'python -m analysis report")


def test_verdicts_say_when_the_evidence_is_insufficient():
    from analysis.numbers import family, verdict_records
    from analysis.writing.verdicts import records, sentence

    from .conftest_analysis import scores_frame

    rng = np.random.default_rng(4)
    scores = scores_frame({"base": rng.normal(0, 1, 5), "one": [3.0], "same": rng.normal(0, 1, 5)})
    scores.attrs["final_definition"] = "mean of the last 3 evaluations"
    table, _, _, tests = family.correct(compare(scores, metrics=["final_return"]))
    assert tests.size == 1  # "one" cannot be tested, so only "same" is in the family
    lines = {r["arm"]: sentence(r) for r in records(verdict_records.table(
        verdict_records.comparisons(scores, table, 300.0)))}
    assert "**Untestable** with 1 vs 5 seeds" in lines["one"]
    assert "**Not significant** with 5 vs 5 seeds" in lines["same"]
    same = table[table["variant"] == "same"].iloc[0]
    assert f"Holm-corrected p={same['p_holm']:.3f}" in lines["same"]
    assert same["p_holm"] == same["p_welch"]  # a family of one

def test_budget_values_per_env_are_shown_per_env():
    from analysis.writing.markdown import per_env, steps

    by_env = {"BipedalWalkerHardcore-v3": 3_000_000, "BipedalWalker-v3": 1_000_000}
    assert per_env(steps)(by_env) == "BipedalWalker-v3: 1,000,000; BipedalWalkerHardcore-v3: 3,000,000"
    assert per_env(steps)(300_000) == "300,000"


@pytest.mark.parametrize("n_variants", [2, 4, 9, 17])
def test_reference_curves_use_colours_and_styles_no_variant_uses(n_variants):
    """The FORK authors' curves are black and gray, dashed and dash-dotted; study variants
    (even a variant the reference shares, such as td3) are coloured and solid, whatever
    their number, so no reference curve can be taken for a variant."""
    from matplotlib.colors import to_rgb

    from analysis.writing import figures

    colors = figures.variant_colors(["td3", "td3-fork"] + [f"v{i}" for i in range(n_variants - 2)])
    references = [figures.reference_style(i) for i in range(2)]
    assert references[0] != references[1]
    assert {ls for _, ls in references}.isdisjoint({"-", ":"})  # solid: variants; dotted: threshold
    reference_rgb = [to_rgb(c) for c, _ in references]
    for color in colors.values():
        rgb = to_rgb(color)
        assert max(rgb) - min(rgb) > 0.05  # not a gray
        assert all(np.abs(np.subtract(rgb, r)).max() > 0.1 for r in reference_rgb)
    assert len(set(colors.values())) == n_variants


def test_an_unwritable_or_full_out_is_one_line_and_changes_nothing(tmp_path, components_report,
                                                                  monkeypatch, capsys):
    results, report = components_report
    for command in (["report", results, "--out", "/sys/walkbench/report"],
                    ["export", results, "--rliable", "--out", "/sys/walkbench/scores.npz"],
                    ["import", fork_authors_dir(), "--out", "/sys/walkbench/imported"]):
        assert_one_line_error(run_cli(*command), "cannot write to --out /sys/walkbench/")

    import analysis.numbers.formats

    written = []

    def full_disk(df, path):
        written.append(path)
        if len(written) > 2:
            raise OSError(28, "No space left on device", str(path))
        df.to_csv(path, index=False)

    monkeypatch.setattr(analysis.numbers.formats, "write_csv", full_disk)
    before = {p.relative_to(report): p.read_bytes() for p in report.rglob("*") if p.is_file()}
    assert main(["report", str(results), "--out", str(report), "--reference", "none",
                 "--threshold", "300"]) == 1
    *stages, error = capsys.readouterr().err.strip().splitlines()
    assert error.startswith("error: cannot write or read a file: No space ")  # one line,
    assert all(line.startswith(("report: [", "warning: ")) for line in stages)  # after work
    after = {p.relative_to(report): p.read_bytes() for p in report.rglob("*") if p.is_file()}
    assert after == before  # the earlier report, untouched: no half-written one
    assert main(["report", str(results), "--out", str(tmp_path / "new"), "--threshold", "300"]) == 1
    assert not (tmp_path / "new").exists()


def test_a_reports_commands_do_not_depend_on_where_they_are_run(tmp_path):
    """The committed smoke report's README names repository-relative paths: regenerating it
    from elsewhere, or checking it from inside reports/, finds it the same."""
    def run(cwd, *args):
        return subprocess.run([sys.executable, "-m", "analysis", *map(str, args)], cwd=cwd,
                              capture_output=True, text=True, timeout=300)

    elsewhere = run(tmp_path, "regenerate", REPO_ROOT / "reports" / "smoke", "--check")
    assert elsewhere.returncode == 0, elsewhere.stderr
    assert elsewhere.stdout.splitlines() == [
        "python -m analysis check reports/smoke/tidy.csv --out reports/smoke --pipeline-check",
        "reports/smoke is up to date"]
    inside = run(REPO_ROOT / "reports", "check", "smoke/tidy.csv", "--out", "smoke",
                 "--pipeline-check")
    assert inside.returncode == 0 and inside.stdout.strip() == "smoke is up to date", \
        inside.stdout + inside.stderr
    assert not list(tmp_path.iterdir())
