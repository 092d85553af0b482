"""The looks of a group-sequential study in its report (a study whose ``meta.json`` has
``sequential``: ``python -m ablations run STUDY --until-decided``), recomputed from the
report's scores and the design and seeds meta.json records; a decision that differs from
the one recorded when the study ran is named in a warning."""

from __future__ import annotations

import math
from collections.abc import Mapping

import pandas as pd
from scipy import special

from ..numbers.scores import run_times, score_runs
from ..numbers.sequential import Look, State, next_counts
from ..numbers.sequential_study import design_words, margin_text, smallest_p, state_from_record
from . import markdown as md
from .verdicts import records, sentence


def interval(look: Look, score: str) -> str:
    return f"[{md.diff_value(look.interval[0], score)}, {md.diff_value(look.interval[1], score)}]"


def statistic(look: Look, test: str) -> str:
    if md.missing(look.statistic):
        return "n/a"
    if test == "welch":
        return f"t = {look.statistic:+.2f} (df {look.df:.1f})"
    return f"U = {look.statistic:g} of {look.n * look.n_baseline}"


def boundary(look: Look) -> str:
    """The boundary as the p the test must reach, and as |t| for Welch's (at its df)."""
    if math.isinf(look.boundary):
        return "none (spends nothing)"
    t = "" if md.missing(look.df) else (
        f"|t| >= {-float(special.stdtrit(look.df, look.level / 2)):.2f}, ")
    return f"p <= {p_text(look.level)} ({t}|z| >= {look.boundary:.2f})"


def p_text(p: float) -> str:
    return "n/a" if md.missing(p) else f"{p:.3g}"


def _mismatches(seq: Mapping, state: State) -> list[str]:
    """Decisions recomputed from the data that differ from those recorded at run time."""
    out = []
    for rec in seq["comparisons"]:
        recorded = [x["status"] for x in rec["looks"]]
        now = [x.status for x in state.history.get(rec["name"], [])]
        if recorded != now:
            out.append(f"{rec['name']} (recorded {', '.join(recorded) or 'none'}; recomputed "
                       f"{', '.join(now) or 'none'})")
    return out


def coverage(state: State) -> str:
    """The repeated intervals' coverage over every look of a comparison: 1 - alpha / m."""
    return f"{100 * (1 - state.design.alpha / len(state.comparisons)):.4g}%"


def _table(state: State, looks, baseline: str, falls=None) -> str:
    rows = []
    for c in state.comparisons:
        for x in state.history[c.name]:
            seeds = looks[x.look - 1]
            rows.append([c.name, str(x.look), f"{len(seeds[c.arm])} / {len(seeds[baseline])}",
                         f"{x.n} / {x.n_baseline}",
                         f"{x.fraction:.2f}", f"{md.diff_value(x.estimate, c.score)} {interval(x, c.score)}",
                         statistic(x, c.test), p_text(x.p), f"{x.alpha:.4g}",
                         boundary(x), _decision(x, c.test)] + ([] if falls is None else [
                             f"{finished(falls, c.arm, seeds[c.arm])} / "
                             f"{finished(falls, baseline, seeds[baseline])}"]))
    return md.table(["comparison", "look", "seeds (arm / baseline)", "runs scored",
                     "information", "estimate [repeated CI]", "statistic", "p", "Holm alpha",
                     "boundary", "decision"] + ([] if falls is None else [
                         "finished courses, final actors (arm / baseline)"]), rows)


def finished(falls, arm: str, seeds) -> str:
    """The fraction of the fall courses the final actors of ``arm``'s ``seeds`` finished,
    pooled over the runs evaluated (their count when some are not)."""
    runs = falls.by_run
    mine = runs[(runs["variant"] == arm) & (runs["actor"] == "final") & runs["seed"].isin(seeds)]
    if mine.empty:
        return "-"
    share = mine["finished"].sum() / mine["episodes"].sum()
    return f"{share:.2f}" + ("" if len(mine) == len(seeds) else f" ({len(mine)} of {len(seeds)} runs)")


def _decision(look: Look, test: str) -> str:
    floor = smallest_p(look, test)
    return look.status + (f" (out of reach: p >= {p_text(floor)})" if floor is not None else "")


def section(a) -> str:
    """The report's "Group-sequential design" section; empty for a study without looks.
    Runs are scored as the design scored them (its ``k_final`` and threshold), whatever
    the report's own options."""
    study, meta, tidy = str(a.study.tidy["study"].iloc[0]), a.study.meta, a.study.tidy
    seq = (meta or {}).get("sequential")
    if not seq:
        return ""
    threshold = float(seq["design"]["threshold"])
    scores = score_runs(tidy, k_final=int(seq["design"]["k_final"]), threshold=threshold)
    state, comps = state_from_record(seq, scores)
    looks, baseline = [x["seeds"] for x in seq["looks"]], seq["baseline"]
    d = state.design
    margins = ", ".join(f"{md.score_label(s, threshold)} +-{margin_text(d.margin(s), s)}"
                        for s in dict.fromkeys(c.score for c in comps))
    overall = (f"; {100 * (1 - d.alpha):.4g}% over every look and comparison together"
               if len(comps) > 1 else "")
    lines = [md.text("sequential", study=study, coverage=coverage(state), overall=overall,
                     design=design_words(d, len(comps), seq["design"]["first_seeds"]),
                     margins=margins, max_seeds=d.max_seeds), ""]
    wrong = _mismatches(seq, state)
    if wrong:
        lines += [md.text("sequential-mismatch", wrong="; ".join(wrong)), ""]
    lines += [f"- {sentence(r)}" for r in records(a.verdicts, "sequential")]
    lines += ["", _runs_line(looks, d.max_seeds) + _next_look(state, looks, baseline, tidy), "",
              _table(state, looks, baseline, a.falls)]
    return "\n".join(lines)


def _next_look(state: State, looks, baseline: str, tidy: pd.DataFrame) -> str:
    """While a comparison is open: the runs the next look adds and what they would take at
    the mean run time so far (each run's own ``wall_time_s``)."""
    have = {v: len(s) for v, s in looks[-1].items()}
    grow = next_counts(state, have, baseline)
    if not grow:
        return ""
    runs = sum(n - have[v] for v, n in grow.items())
    text = (f" Look {len(looks) + 1} adds {runs} runs ("
            + ", ".join(f"{v} to {n} seeds" for v, n in grow.items())
            + "; fewer to train where another study on the same `--out` has them)")
    per_run = run_times(tidy).dropna()
    if len(per_run):
        text += ": " + md.text("sequential-next", hours=f"{runs * per_run.mean() / 3600:.1f}",
                               minutes=f"{per_run.mean() / 60:.0f}")
    return text + "."


def _runs_line(looks, max_seeds: int) -> str:
    """The runs the looks have so far against a fixed design at the cap: what the looks
    save (or, while comparisons are open, have spent so far)."""
    last, first = looks[-1], looks[0]
    runs = sum(len(s) for s in last.values())
    fixed = max_seeds * len(last)
    per_arm = ", ".join(f"{arm} {len(s)}" for arm, s in last.items())
    earlier = (f", {sum(map(len, first.values()))} of them from look 1" if len(looks) > 1
               else "")
    return md.text("sequential-runs", look=len(looks), runs=runs, per_arm=per_arm,
                   earlier=earlier, fixed=fixed, max_seeds=max_seeds)
