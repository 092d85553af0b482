"""A study with nothing to test (one variant, one seed per variant, or no run of the baseline)
is reported without its comparison sections, and the report says why, instead of ending in
a traceback."""

from __future__ import annotations

import pytest

from analysis.__main__ import main

from .conftest_analysis import components_meta, components_tables, write_study


def _study(tmp_path, keep) -> tuple:
    tidy, episodes = components_tables(seeds=3, envs=("BipedalWalker-v3",))
    tidy, episodes = tidy[keep(tidy)], episodes[keep(episodes)]
    meta = components_meta(tidy)
    meta["variants"] = list(dict.fromkeys(tidy["variant"]))
    return write_study(tmp_path / "study", tidy, episodes, meta)


@pytest.mark.parametrize("keep, why", [
    (lambda t: t["variant"] == "td3-fork-bc", "one variant (`td3-fork-bc`)"),
    (lambda t: t["seed"] == 0, "a single seed"),
    (lambda t: t["variant"] == "td3", "one variant (`td3`)"),
])
def test_a_study_without_a_test_is_reported_without_comparisons_and_says_why(
        tmp_path, capsys, keep, why):
    results = _study(tmp_path, keep)
    out = tmp_path / "report"
    assert main(["report", str(results), "--out", str(out), "--reference", "none"]) == 0
    readme = (out / "README.md").read_text()
    assert "## No test" in readme and why in readme, readme[:3000]
    for section in ("## Comparisons against", "## Verdicts against", "2x2) effects",
                    "One family of tests"):
        assert section not in readme
    assert "## Scores per variant" in readme and "## Per-run scores" in readme
    assert main(["check", str(results), "--out", str(out), "--reference", "none"]) == 0


def test_a_baseline_that_shares_no_env_with_the_others_is_said_to(tmp_path):
    tidy, episodes = components_tables(seeds=3)
    apart = lambda t: (((t["variant"] == "td3") & (t["env"] == "BipedalWalker-v3"))  # noqa: E731
                       | ((t["variant"] == "td3-fork") & (t["env"] == "Pendulum-v1")))
    meta = components_meta(tidy[apart(tidy)])
    meta["variants"] = ["td3", "td3-fork"]
    results = write_study(tmp_path / "study", tidy[apart(tidy)], episodes[apart(episodes)], meta)
    out = tmp_path / "report"
    assert main(["report", str(results), "--out", str(out), "--reference", "none",
                 "--threshold", "-200"]) == 0
    readme = (out / "README.md").read_text()
    assert "## No test" in readme and "no other variant shares an env with the baseline" in readme
