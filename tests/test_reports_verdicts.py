"""What every committed report says can be taken at its word: one test, one corrected p and
one verdict wherever it is printed (claims, verdicts, tables, CSVs), no rank-test p below
the smallest p the test can reach, and learning curves that show the runs."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDY_REPORTS = sorted(p.parent for p in (ROOT / "reports").glob("*/comparisons.csv"))
TOLERANCE = 1e-9  # both sides are written with the same 6 significant digits

LABEL = r"(?P<label>final return|AUC|steps to \S+|fraction of later evals >= \S+|return at step \S+)"
CLAIM_LINE = re.compile(
    r"^- \*\*(?P<variant>\S+) vs (?P<baseline>\S+?)(?: on (?P<env>\S+))?\*\* \(" + LABEL
    + r"\), .*?: \*\*(?P<word>Supported|Contradicted|Not decidable)\*\*.*?"
    r"(?P<test>Welch's t-test|Mann-Whitney U) p=(?P<p>\S+), "
    r"Holm-corrected p=(?P<holm><0\.001|\d\.\d{3}|n/a)")
VERDICT_LINE = re.compile(
    r"^- \*\*(?P<variant>\S+) vs (?P<baseline>\S+) on (?P<env>\S+)\*\* \((?P<label>[^)]+)\): "
    r"\*\*(?P<word>Significant|Not significant)\*\*.*?"
    r"Holm-corrected p=(?P<holm><0\.001|\d\.\d{3}|n/a)")
SAME_DECISION = {"Supported": "significant", "Contradicted": "significant",
                 "Not decidable": "not significant"}


def section(readme: str, title_start: str) -> str:
    """The body of the first ``## `` section whose title starts with ``title_start``."""
    parts = re.split(r"^## ", readme, flags=re.M)
    found = [p for p in parts if p.startswith(title_start)]
    return found[0] if found else ""


def table_rows(text: str, title_start: str) -> list[dict]:
    """The rows of the first Markdown table in a section, as header -> cell."""
    lines = [line for line in section(text, title_start).splitlines() if line.startswith("|")]
    if not lines:
        return []
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    return [dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=True))
            for line in lines[2:]]


def verdicts_in(readme: str) -> tuple[list[dict], dict]:
    """The claims' lines and the verdict lines of a README, parsed."""
    claims = [m.groupdict() for line in section(readme, "The study's claim").splitlines()
              if (m := CLAIM_LINE.match(line))]
    verdicts = {}
    for line in section(readme, "Verdicts against").splitlines():
        if m := VERDICT_LINE.match(line):
            key = (m["variant"], m["baseline"], m["env"], m["label"])
            assert key not in verdicts, f"two verdict lines for {key}"
            verdicts[key] = m.groupdict()
    return claims, verdicts


def one_verdict_per_test(readme: str) -> list[str]:
    """Every disagreement between two places that print the same test: a claim tested by a
    comparison and that comparison's verdict line and table row, and the 2x2 flags."""
    problems = []
    claims, verdicts = verdicts_in(readme)
    envs = {key[2] for key in verdicts}
    for c in claims:
        if c["test"] != "Welch's t-test":
            continue
        env = c["env"] or (next(iter(envs)) if len(envs) == 1 else None)
        v = verdicts.get((c["variant"], c["baseline"], env, c["label"]))
        if v is None:
            problems.append(f"claim on {c['variant']} ({c['label']}) has no verdict line")
        elif (v["holm"], v["word"].lower()) != (c["holm"], SAME_DECISION[c["word"]]):
            problems.append(f"{c['variant']} ({c['label']}): claim {c['word']} at Holm p "
                            f"{c['holm']}, verdict {v['word']} at {v['holm']}")
    for row in table_rows(readme, "Comparisons against"):
        v = verdicts.get((row["variant"], readme_baseline(readme), row["env"], row["score"]))
        if v is not None and v["holm"] != row["Holm p (Welch)"]:
            problems.append(f"{row['variant']} ({row['score']}): verdict Holm p {v['holm']}, "
                            f"table {row['Holm p (Welch)']}")
    for row in table_rows(readme, "FORK x BC"):
        flag = next(v for k, v in row.items() if k.startswith("verdict"))
        p = row["Holm p"]
        expected = "n/a" if p == "n/a" else (
            "significant" if p == "<0.001" or float(p) < 0.05 else "not significant")
        if flag != expected:
            problems.append(f"2x2 {row['effect']} ({row['score']}): Holm p {p} flagged {flag}")
    return problems


def readme_baseline(readme: str) -> str:
    m = re.search(r"^## Comparisons against `([^`]+)`", readme, flags=re.M)
    return m.group(1) if m else ""


@pytest.mark.parametrize("folder", STUDY_REPORTS, ids=lambda p: p.name)
def test_no_report_gives_two_verdicts_for_one_test(folder):
    readme = (folder / "README.md").read_text(encoding="utf-8")
    claims, verdicts = verdicts_in(readme)
    if (folder / "claims.csv").is_file():
        assert len(claims) == len(pd.read_csv(folder / "claims.csv")), "a claim line not parsed"
    assert len(verdicts) == sum(1 for line in section(readme, "Verdicts against").splitlines()
                                if "Holm-corrected p=" in line), "a verdict line not parsed"
    assert one_verdict_per_test(readme) == []


@pytest.mark.parametrize("folder", [p for p in STUDY_REPORTS if (p / "claims.csv").is_file()],
                         ids=lambda p: p.name)
def test_a_claim_and_its_comparison_share_one_corrected_p_in_the_csvs(folder):
    claims = pd.read_csv(folder / "claims.csv")
    comparisons = pd.read_csv(folder / "comparisons.csv")
    welch = claims[claims["test"] == "Welch's t-test"]
    for r in welch.itertuples():
        same = comparisons[(comparisons["metric"] == r.score) & (comparisons["env"] == r.env)
                           & (comparisons["variant"] == r.variant)
                           & (comparisons["baseline"] == r.baseline)]
        assert len(same) == 1
        c = same.iloc[0]
        assert c["p_welch"] == pytest.approx(r.p, rel=TOLERANCE)
        assert c["p_holm"] == pytest.approx(r.p_holm, rel=TOLERANCE)
        assert c["verdict"] == SAME_DECISION[r.verdict.capitalize()]
    # the verdicts follow from the corrected p alone
    decided = claims["verdict"] != "not decidable"
    assert (claims.loc[decided, "p_holm"] < 0.05).all()
    undecided = claims[~decided]
    assert ((undecided["p_holm"] >= 0.05) | undecided["p_holm"].isna()
            | undecided["diff"].fillna(0).eq(0)).all()


@pytest.mark.parametrize("folder", STUDY_REPORTS, ids=lambda p: p.name)
def test_no_rank_test_p_is_below_its_smallest_attainable_p(folder):
    comparisons = pd.read_csv(folder / "comparisons.csv")
    both = comparisons.dropna(subset=["p_mwu", "p_mwu_min"])
    assert (both["p_mwu"] >= both["p_mwu_min"] * (1 - TOLERANCE)).all(), both[
        ["metric", "variant", "p_mwu", "p_mwu_min"]]
    for name, p, floor in (("arms.csv", "p_mwu", "min_attainable_p"),
                           ("claims.csv", "p", "min_attainable_p")):
        if not (folder / name).is_file():
            continue
        table = pd.read_csv(folder / name)
        if name == "claims.csv":
            table = table[table["test"] == "Mann-Whitney U"]
        table = table.dropna(subset=[p, floor])
        assert (table[p] >= table[floor] * (1 - TOLERANCE)).all(), table


@pytest.mark.parametrize("folder", [p for p in STUDY_REPORTS if (p / "arms.csv").is_file()],
                         ids=lambda p: p.name)
def test_the_arms_table_and_the_comparisons_give_one_rank_p(folder):
    arms = pd.read_csv(folder / "arms.csv")
    comparisons = pd.read_csv(folder / "comparisons.csv")
    for r in arms[arms["score"].isin(["final_return", "auc"])].itertuples():
        same = comparisons[(comparisons["metric"] == r.score) & (comparisons["env"] == r.env)
                           & (comparisons["variant"] == r.variant)
                           & (comparisons["baseline"] == r.baseline)]
        if len(same):
            assert same["p_mwu"].iloc[0] == pytest.approx(r.p_mwu, rel=TOLERANCE)


@pytest.mark.parametrize("folder", STUDY_REPORTS, ids=lambda p: p.name)
def test_every_learning_curve_figure_shows_the_runs(folder):
    readme = (folder / "README.md").read_text(encoding="utf-8")
    steps = section(readme, "Figures").split("### Learning curves against environment steps")[1]
    assert "over each run (thin, in its variant's colour)" in steps.split("###")[0]
    assert (folder / "figures" / "learning_curves_steps.png").is_file()
    if (folder / "figures" / "learning_curves_episodes.png").is_file():
        episodes = section(readme, "Figures").split("### Learning curves against training "
                                                    "episodes")[1].split("###")[0]
        assert "each run is drawn up to its last evaluation" in episodes


def test_the_checker_finds_two_verdicts_for_one_test():
    """The check above on the shaping report as it was: the claim supported at Holm p 0.036,
    its AUC comparison not significant at 0.062."""
    readme = "\n".join([
        "## The study's claim", "",
        "- **off vs on on E** (AUC), this harness's hypothesis: q; the claim holds if x: "
        "**Supported** with 3 vs 3 seeds; mean difference -1 [-2, -0]; off: m; on: m; "
        "Welch's t-test p=0.036, Holm-corrected p=0.036.", "",
        "## Verdicts against `on`", "",
        "- **off vs on on E** (AUC): **Not significant** with 3 vs 3 seeds; mean difference -1 "
        "[-2, -0]; Welch's t-test p=0.036, Holm-corrected p=0.062.",
        "", "## Comparisons against `on`", "",
        "| env | score | variant | Holm p (Welch) |", "|---|---|---|---|",
        "| E | AUC | off | 0.036 |", ""])
    assert one_verdict_per_test(readme) == [
        "off (AUC): claim Supported at Holm p 0.036, verdict Not significant at 0.062",
        "off (AUC): verdict Holm p 0.062, table 0.036"]
