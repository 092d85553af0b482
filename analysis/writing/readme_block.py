"""README.md's headline, generated from the committed reports.

``python -m analysis readme`` rewrites the block between the two markers below in README.md:
the walker GIF with a one-line caption (``reports/walker/gif.json``, ``milestones.csv``),
one table with a row per claim a report tests (its ``claims.csv``), the Hardcore question
(``reports/hardcore``'s progress and fall tables) and the headline comparison of the
studies without claims (their ``comparisons.csv``), then a line on throughput
(``reports/bench/bench.json``). It writes ``reports/README.md`` too
(:mod:`analysis.writing.reports_index`: the index and every study's detail). ``--check`` exits 1
when either differs (a test runs it), so no number in them is typed by hand.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from ..numbers import machines
from ..numbers.claims import CLAIMS, claims_for
from ..numbers.errors import AnalysisError
from ..numbers.intervals import IQM_MIN_RUNS
from . import sequential_report
from .reports_index import render_reports_index

BEGIN = "<!-- begin generated: python -m analysis readme -->"
END = "<!-- end generated -->"
ROOT = Path(__file__).resolve().parents[2]

HEADER = ["claim or question", "arm vs baseline", "tested on (arm - baseline)", "verdict",
          "seeds per arm", "Holm-corrected p", "report"]
SCORE_LABELS = {"final_return": "final return", "auc": "AUC", "steps_to_threshold": "steps to 300",
                "frac_above_after": "fraction of later evals >= 300"}
# Said under the table once a row is a group-sequential study's verdict.
SEQUENTIAL_NOTE = ("; a group-sequential study's verdict is its design's, at the look that "
                   "closed the comparison (its report gives every look)")
# Where the two sides of a verdict ran on different CPU models, its verdict cell says so
# and a line under the table names the models.
CPU_MARK = " (CPUs differ)"

# The studies without claims, by the one comparison their report exists for: report
# folder -> (arm, score, the question in a few words); the arm is compared with the
# report's baseline.
COMPARISONS = {
    "components": ("td3-fork-bc", "final_return", "FORK+BC together vs plain TD3"),
    "failure-replay": ("failure_replay=off", "final_return", "without 5:1 failure replay"),
    "schedule": ("update_schedule=episode", "final_return",
                 "updates in a burst per episode, not per step"),
}


def _report(root: Path, name: str) -> tuple[dict, pd.DataFrame] | None:
    """A study report's ``meta.json`` and ``scores.csv``; None when it is not committed."""
    folder = root / "reports" / name
    if not (folder / "scores.csv").is_file():
        return None
    meta = json.loads((folder / "meta.json").read_text()) if (folder / "meta.json").is_file() else {}
    return meta, pd.read_csv(folder / "scores.csv")


def _seeds(scores: pd.DataFrame, env: str, arm: str, baseline: str, tested=None) -> str:
    """``3 vs 3``; with ``tested`` (runs with a score, e.g. those that reached 300), also
    ``(1 vs 3 with a score)`` where fewer."""
    def count(variant):
        return scores[(scores["env"] == env) & (scores["variant"] == variant)]["seed"].nunique()

    text = f"{count(arm)} vs {count(baseline)}"
    if tested is not None and tested != (count(arm), count(baseline)):
        text += f" ({tested[0]} vs {tested[1]} with a score)"
    return text


def _difference(score: str, test: str, diff: float, low: float, high: float, n: int) -> str:
    """The tested score and the arm's difference from the baseline: the mean (or IQM) with
    its 95% CI for a Welch test, the median for a rank test."""
    label = SCORE_LABELS.get(score, score)
    if math.isnan(diff):
        return f"{label}: n/a"
    if test.startswith("Welch"):
        center = "mean" if n < IQM_MIN_RUNS else "IQM"
        return f"{label}, {center} {diff:+.1f} [{low:+.1f}, {high:+.1f}]"
    if score == "steps_to_threshold":
        return f"{label}, median " + ("censored" if math.isinf(diff) else f"{int(diff):+,}")
    return f"{label}, median {diff:+.{2 if score == 'frac_above_after' else 1}f}"


def _p(p: float) -> str:
    return "n/a" if pd.isna(p) else f"{p:.2f}"


def _versus(arm: str, baseline: str) -> str:
    return f"`{arm}` vs `{baseline}`"


def _link(name: str) -> str:
    return f"[{name}](reports/{name}/README.md)"


def _claim_rows(root: Path, crossing: dict) -> list[list[str]]:
    """A row per row of every committed report's ``claims.csv``: the claim in a few words
    (:data:`analysis.numbers.claims.CLAIMS`), the tested score, the verdict of the report's one
    family of tests, its seeds and Holm-corrected p. ``crossing`` collects the CPU models
    of each verdict whose two sides ran on different ones."""
    studies = list(dict.fromkeys(c.study for c in CLAIMS))
    studies += sorted(f.parent.name for f in (root / "reports").glob("*/claims.csv")
                      if f.parent.name not in studies)
    rows = []
    for name in studies:
        path, report = root / "reports" / name / "claims.csv", _report(root, name)
        if not path.is_file() or report is None:
            continue
        meta, scores = report
        claims = {(c.variant, c.score): c for c in claims_for(name)}
        table = pd.read_csv(path)
        for r in table.itertuples():
            claim = claims.get((r.variant, r.score))
            words = claim.headline if claim else f"{r.variant} vs {r.baseline}"
            if claim and claim.source != "the study":
                words += " (this harness's hypothesis)"
            if table["env"].nunique() > 1:
                words += f" on {r.env}"
            tested = _difference(r.score, r.test, r.diff, r.diff_ci_low, r.diff_ci_high,
                                 max(r.n, r.n_baseline))
            verdict = r.verdict
            seeds = _seeds(scores, r.env, r.variant, r.baseline, (r.n, r.n_baseline))
            p = _p(r.p_holm)
            sequential = sequential_report.headline_cells(meta, r.variant, r.score, r.env)
            if sequential:  # its design's verdict, seeds and interval; no fixed-sample p
                (verdict, seeds, tested), p = sequential, "-"
            rows.append([words, _versus(r.variant, r.baseline), tested,
                         verdict + _crossing(meta, scores, r.env, r.variant, r.baseline,
                                             name, crossing), seeds, p, _link(name)])
    return rows


def _crossing(meta: dict, scores: pd.DataFrame, env: str, arm: str, baseline: str, study: str,
              crossing: dict) -> str:
    """:data:`CPU_MARK` when the arm's runs and the baseline's ran on different CPU models
    (a run repeats exactly only on its own: the machine changes along with the arm); the
    models go into ``crossing``, with the study."""
    found = machines.crossing(scores, baseline).get((env, arm))
    if found is None:
        return ""
    crossing.setdefault(tuple(", ".join(m) for m in found), {})[study] = 0
    return CPU_MARK


def _comparison_rows(root: Path, crossing: dict) -> list[list[str]]:
    """The one headline comparison of each committed study of :data:`COMPARISONS`, from its
    ``comparisons.csv``."""
    rows = []
    for name, (arm, score, words) in COMPARISONS.items():
        report, path = _report(root, name), root / "reports" / name / "comparisons.csv"
        if report is None or not path.is_file():
            continue
        meta, scores = report
        found = pd.read_csv(path).query("variant == @arm and metric == @score")
        for c in found.itertuples():
            rows.append([words + (f" on {c.env}" if len(found) > 1 else ""),
                         _versus(arm, c.baseline),
                         _difference(score, "Welch", c.diff, c.diff_ci_low, c.diff_ci_high,
                                     max(c.n, c.n_baseline)),
                         c.verdict + _crossing(meta, scores, c.env, arm, c.baseline, name,
                                               crossing),
                         _seeds(scores, c.env, arm, c.baseline), _p(c.p_holm), _link(name)])
    return rows


def _hardcore_status(progress: pd.DataFrame, limit: int) -> str:
    """E.g. ``in progress: 1 of 4 runs finished; 2 running, at 1,632 and 29 of 1,800
    episodes; 1 pending``, each part where it applies."""
    status = progress["status"]
    running = progress[~status.isin(["finished", "pending"])]
    parts = [f"{int((status == 'finished').sum())} of {len(progress)} runs finished"]
    if len(running):
        at = " and ".join(f"{int(e):,}" for e in running["episodes"])
        parts.append(f"{len(running)} running, at {at} of {limit:,} episodes")
    if (status == "pending").any():
        parts.append(f"{int((status == 'pending').sum())} pending")
    return "in progress: " + "; ".join(parts)


def _hardcore_row(root: Path) -> list[list[str]]:
    """Does BC help TD3-FORK on BipedalWalkerHardcore-v3: where its runs stand (in progress
    until every run finished) and the share of fixed courses each arm's best actors
    finish. Two runs per arm: no test, so no p."""
    folder = root / "reports" / "hardcore"
    if not (folder / "progress.csv").is_file():
        return []
    progress = pd.read_csv(folder / "progress.csv")
    meta = json.loads((folder / "meta.json").read_text())
    baseline = meta["baseline"]
    arm = next(v for v in pd.unique(progress["variant"]) if v != baseline)
    limit = int(progress["episode_limit"].max())
    if (progress["status"] == "finished").all():
        status = "finished; two runs per arm: no test"
    else:
        status = _hardcore_status(progress, limit)
    tested = "fixed courses finished"
    outcomes = folder / "fall_outcomes.csv"
    if outcomes.is_file():
        best = pd.read_csv(outcomes).query("actor == 'best'").set_index("variant")
        if {arm, baseline} <= set(best.index):
            tested = (f"{tested} by the best actors, {best.loc[arm, 'finished_rate']:.2f} vs "
                      f"{best.loc[baseline, 'finished_rate']:.2f} "
                      f"{_episodes_of(best.loc[arm])}")
    seeds = progress.groupby("variant")["seed"].nunique()
    return [["BC helps TD3-FORK on Hardcore", _versus(arm, baseline), tested, status,
             f"{seeds[arm]} vs {seeds[baseline]}", "-", _link("hardcore")]]


def _table(rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER),
            *("| " + " | ".join(r) + " |" for r in rows)]


def _walker_caption(root: Path) -> list[str]:
    """The walker GIF and its caption: the episode shown and when each seed's 100-episode
    training mean reached the threshold (``reports/walker``)."""
    folder = root / "reports" / "walker"
    if not (folder / "gif.json").is_file() or not (folder / "milestones.csv").is_file():
        return ["No walker report yet (`reports/walker/`)."]
    gif = json.loads((folder / "gif.json").read_text())
    rows = pd.read_csv(folder / "milestones.csv")
    reached = rows[rows["train_mean_reached"].astype(bool)]
    threshold = f"{rows['threshold'].iloc[0]:g}"
    if len(reached):
        after = " and ".join(f"{int(e):,}" for e in reached["episodes_to_train_mean"])
        which = (f"{len(reached)} of {len(rows)} seeds" if len(reached) < len(rows)
                 else "both seeds" if len(rows) == 2 else f"all {len(rows)} seeds")
        learned = (f"the 100-episode training mean of {which} reached {threshold}, after "
                   f"{after} episodes")
    else:
        learned = f"no seed's 100-episode training mean reached {threshold}"
    return [f"![the trained walker](reports/walker/{gif['gif']})", "",
            f"*`{rows['variant'].iloc[0]}` on {rows['env'].iloc[0]}, seed {gif['seed']}'s final "
            f"actor, one evaluation episode: return {gif['return']:.1f} in {gif['length']:,} "
            f"steps; {learned} ([reports/walker/](reports/walker/README.md)).*"]


def _bench_line(root: Path) -> str:
    path = root / "reports" / "bench" / "bench.json"
    if not path.is_file():
        return "No benchmark yet (`make bench`)."
    bench = json.loads(path.read_text())
    m, variants = bench["machine"], bench["variants"]
    floor = sorted(round(v["pct_of_floor"]) for v in variants)
    line = (f"Throughput, `{bench['command'].strip()}` on {m['cores']} cores ({m['cpu']}, torch "
            f"{m['torch']}), env steps/s: "
            + ", ".join(f"{v['variant']} {v['steps_per_sec']:.1f}" for v in variants)
            + f" ({floor[0]}-{floor[-1]}% of the compute floor")
    c = bench.get("concurrency")
    if c:
        line += f"; {c['n_trials']} concurrent Ray Tune trials: {c['speedup']:.2f}x the steps/s of one"
    return line + "; [reports/bench/](reports/bench/README.md))."


def _cpu_lines(crossing: dict) -> list[str]:
    """One line per pair of CPU-model lists, naming its studies; where some runs' entries
    name several models (joined folders), how many, as the reports' verdicts say."""
    lines = []
    for (arm, base), studies in crossing.items():
        joined = "; ".join(f"{n} runs of {study}" for study, n in studies.items() if n)
        lines.append(f"CPUs differ: in {', '.join(studies)}, the arm ran on {arm} and the "
                     f"baseline on {base}; a run repeats exactly only on its own CPU model, so "
                     "the machine changes along with the arm."
                     + (f" ({joined} came from folders that joined runs of several CPU models; "
                        "each is counted under all of them.)" if joined else ""))
    return lines


def render_block(root: Path = ROOT) -> str:
    crossing: dict = {}
    rows = _claim_rows(root, crossing) + _hardcore_row(root) + _comparison_rows(root, crossing)
    table = _table(rows) if rows else ["No study report yet (`reports/`)."]
    body = [*_walker_caption(root), "", *table, "",
            *(line for text in _cpu_lines(crossing) for line in (text, "")),
            "Supported or contradicted only where the Holm-corrected p (over each report's "
            "one family of tests) is below 0.05; otherwise not decidable, or not significant, "
            "at these seeds" + SEQUENTIAL_NOTE * any("(group-sequential" in r[3] for r in rows)
            + ". Every study's table, curves and the walker's milestones: "
            "[reports/README.md](reports/README.md).", "", _bench_line(root)]
    return "\n".join([BEGIN, *body, END])


def _split(text: str) -> tuple[str, str]:
    if BEGIN not in text or END not in text:
        raise AnalysisError(f"README.md has no generated block; add the lines {BEGIN!r} and {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head, tail


def update_readme(root: Path = ROOT, check: bool = False) -> bool:
    """Rewrite (or with ``check``, compare) README.md's generated block; True if current."""
    readme = root / "README.md"
    text = readme.read_text(encoding="utf-8")
    head, tail = _split(text)
    new = head + render_block(root) + tail
    if check:
        return new == text
    readme.write_text(new, encoding="utf-8")
    return True


def update_all(root: Path = ROOT, check: bool = False) -> list[str]:
    """README.md's block and reports/README.md; the names of those out of date (check) or
    written."""
    stale = []
    if not update_readme(root, check):
        stale.append("README.md")
    index = root / "reports" / "README.md"
    text = render_reports_index(root)
    if check:
        if not index.is_file() or index.read_text(encoding="utf-8") != text:
            stale.append("reports/README.md")
    else:
        index.write_text(text, encoding="utf-8")
    return stale


def _episodes_of(row: pd.Series) -> str:
    """``(of 200 episodes each: 2 runs x 100 courses)``: what a finished rate is out of."""
    episodes, runs = int(row["episodes"]), int(row["runs"])
    if runs > 0 and episodes % runs == 0:
        return f"(of {episodes} episodes each: {runs} runs x {episodes // runs} courses)"
    return f"(of {episodes} episodes each)"
