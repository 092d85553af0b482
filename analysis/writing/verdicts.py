"""Every verdict in words, from its record (:mod:`analysis.numbers.verdict_records`): one
function for its table cells, one for its sentence, whatever test made it (a comparison, a
2x2 effect, a claim, a group-sequential look, a long run's milestone, a planned test)."""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from . import markdown as md

# Where the two sides of a verdict ran on different CPU models, its verdict cell says so.
CPU_MARK = " (CPUs differ)"


def records(table: pd.DataFrame, kind: str | None = None) -> list[dict]:
    """The records of ``table`` (of one ``kind``), as the functions below take them."""
    rows = table if kind is None else table[table["kind"] == kind]
    return [{k: (None if md.missing(v) or v == "" else v) for k, v in r.items()}
            for r in rows.to_dict("records")]


def short_label(metric: str, scores: pd.DataFrame) -> str:
    """The score's name in a study report (:func:`analysis.writing.markdown.score_label`)."""
    return md.score_label(metric, scores.attrs.get("threshold"),
                          scores.attrs.get("final_definition", ""))


def _label(r: Mapping) -> str:
    return md.score_label(r["score"], r.get("threshold"), r.get("definition") or "")


def crosses(r: Mapping) -> bool:
    arm, base = r.get("cpu_arm"), r.get("cpu_baseline")
    return bool(isinstance(arm, str) and isinstance(base, str) and arm and base
                and (arm != base or ", " in arm))


def _look(r: Mapping) -> int | None:
    """The look of a group-sequential verdict, None for any other (and for an open one,
    whose verdict names its look already)."""
    if r.get("design") != "group-sequential" or str(r["verdict"]).startswith("open after look"):
        return None
    return int(r["look"])


def _seeds(r: Mapping) -> str:
    if r.get("seeds_arm") is None:
        return ""
    seeds = f"{int(r['seeds_arm'])} vs {int(r['seeds_baseline'])}"
    if r.get("scored_arm") is not None and (int(r["scored_arm"]), int(r["scored_baseline"])) != (
            int(r["seeds_arm"]), int(r["seeds_baseline"])):  # runs that never reached it: no score
        seeds += f" ({int(r['scored_arm'])} vs {int(r['scored_baseline'])} with a score)"
    return seeds


def _estimate(r: Mapping) -> str:
    score = r["score"]
    if r.get("estimate") is None:
        return r.get("text") or f"{_label(r)}: n/a"
    text = f"{r['estimate_name']} {md.diff_value(r['estimate'], score)}"
    if r.get("interval"):
        text += (f"{'' if r['interval'] == '95% CI' else ', ' + r['interval']} "
                 f"[{md.diff_value(r['ci_low'], score)}, {md.diff_value(r['ci_high'], score)}]")
    return text


def cells(r: Mapping) -> dict[str, str]:
    """A verdict's table cells: what it was tested on (with the estimate), its verdict
    (the design's look; whether the two sides' CPUs differ), the seeds and the p."""
    look = "" if _look(r) is None else f", look {_look(r)}"
    verdict = str(r["verdict"]) + (f" (group-sequential{look})"
                                   if r.get("design") == "group-sequential" else "")
    return {"tested": (f"{_label(r)}, " if r.get("estimate") is not None else "") + _estimate(r),
            "verdict": verdict + (CPU_MARK if crosses(r) else ""), "seeds": _seeds(r),
            "p": md.p2(r.get("p")) if r.get("design") == "fixed" else "-"}


def sentence(r: Mapping, reading: str = "") -> str:
    """A verdict in a sentence: the question, the verdict with its seeds, the estimate,
    the test's p against what it had to reach, the values, what seeds a test would need.
    ``reading`` follows the verdict where it is not the study's own (" as one fixed sample"
    in a group-sequential study)."""
    label = _label(r)
    where = f" on {r['env']}" if r.get("env") and r.get("kind") != "milestone" else ""
    head = f"**{r['arm']} vs {r['baseline']}{where}** ({label})" + (
        f", {r['question']}" if r.get("question") else "")
    verdict = str(r["verdict"])
    at = "" if _look(r) is None else f" at look {_look(r)}"
    # at the cap the verdict ("not decided at 10 seeds") names the seeds already
    seeds = f" with {_seeds(r)} seeds" if _seeds(r) and r.get("status") != "at the cap" else ""
    parts = [_estimate(r)]
    if r.get("values_arm"):
        parts.append(f"{r['arm']}: {r['values_arm']}; {r['baseline']}: {r['values_baseline']}")
    if r.get("p_test") is not None:
        parts.append(f"{r['test']} p={md.p_value(r['p_test'])}" + (
            f", Holm-corrected p={md.p_value(r['p'])}" if r.get("p") is not None else "")
            + (f" against its boundary p <= {r['boundary']:.3g}" if r.get("boundary") is not None
               else ""))
    if r.get("p_floor") is not None:
        parts.append(f"the smallest p these runs allow is {r['p_floor']:.3g}")
    if r.get("g") is not None:
        parts.append(f"Hedges' g {md.num(r['g'], 2, sign=True)}" + (
            f": {md.seeds_needed(r['seeds_needed'])} seeds per side would give 80% power at "
            f"{r['level']:.3g}" if r.get("seeds_needed") is not None else ""))
    text = f"{head}: **{verdict[0].upper()}{verdict[1:]}**{reading}{at}{seeds}; " + "; ".join(parts) + "."
    return text + _lean(r) + _cpus(r)


def design_verdict(r: Mapping) -> str:
    """A group-sequential verdict in a few words: "supported at look 3", "not decided at 6
    seeds", "open after look 2"."""
    return str(r["verdict"]) + ("" if _look(r) is None else f" at look {_look(r)}")


def _lean(r: Mapping) -> str:
    """Where a claim is not decided: which way its estimate points."""
    if r.get("direction") is None or r.get("status") in ("supported", "contradicted", "decided") \
            or not r.get("estimate") or str(r.get("verdict")).startswith("equivalent"):
        return ""
    same = (r["estimate"] > 0) == (r["direction"] > 0)
    return f" The estimate points {'the claimed' if same else 'the other'} way."


def _cpus(r: Mapping) -> str:
    if not crosses(r):
        return ""
    return " " + md.text("verdict-cpus", arm=r["arm"], cpu_arm=r["cpu_arm"],
                         baseline=r["baseline"], cpu_baseline=r["cpu_baseline"])


def comparability_lines(meta: dict | None) -> list[str]:
    """The verdicts' first lines where the study joins runs measured differently (allowed
    with ``--allow-mismatch``) or runs whose protocol is partly not recorded: meta.json's
    ``comparability`` (``algos.protocol``)."""
    entry = (meta or {}).get("comparability") or {}
    lines = []
    if entry.get("mismatches"):
        who = ", ".join(entry.get("variants") or []) or "some runs"
        lines.append(md.text("measured-differently", mismatches="; ".join(entry["mismatches"]),
                             who=who))
    if entry.get("unknown"):
        lines.append(f"Not checked, as not recorded: {'; '.join(entry['unknown'])}.")
    return lines
