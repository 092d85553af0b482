"""``headline.csv``: what a report says in one place, written with the report, from which
README.md's headline and reports/README.md are made alone (:mod:`analysis.writing.readme_block`):
one record per row by ``kind``, ``fact``, ``verdict``, ``caption``, ``line`` or ``figure``
(its columns: ``analysis/README.md``)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..numbers import machines, verdict_records
from ..numbers.intervals import IQM_MIN_RUNS
from ..numbers.load import read_meta
from . import hardcore_sections
from . import markdown as md


def _records(study, *rows: dict) -> pd.DataFrame:
    """The records of a report of ``study``: its facts (the reports' index's line: command,
    budget, steps, seeds, wall time and machine), then ``rows``."""
    meta, tidy = study.meta or {}, study.tidy
    machine = meta.get("machine") or {}
    if "source" in machine:
        where = machine["source"]
    else:
        where = "; ".join(f"{k} {machines.counted(tidy, k)}" if tidy is not None and k in tidy
                          else f"{k} {machine[k]}" for k in ("cpu", "cores", "torch", "commit")
                          if k in machine or (tidy is not None and k in tidy))
    steps, seeds, wall = meta.get("steps"), meta.get("seeds"), meta.get("wall_time_s")
    values = {
        "command": f"`{meta.get('command', '-').strip()}`",
        "budget": str(meta.get("budget", "-")),
        "steps": md.per_env(md.steps)(steps) if steps is not None else "-",
        "seeds": f"{len(seeds)} ({', '.join(map(str, seeds))})" if seeds else "-",
        "wall time": f"{wall:,.0f} s" if isinstance(wall, (int, float)) else "-",
        "machine": where or "-"}
    return verdict_records.table([*({"kind": "fact", "question": k, "text": v}
                                    for k, v in values.items()), *rows])


def _texts(kind: str, texts: list[str]) -> list[dict]:
    return [{"kind": kind, "text": x} for x in texts]


def study_rows(a, out: str | Path) -> pd.DataFrame:
    """A study report's records: its facts, verdicts and the index's table of its variants."""
    return _records(a.study, *verdict_records.headline(a, Path(out).name), *_study_lines(a, out))


def _study_lines(a, out: str | Path) -> list[dict]:
    folder = Path(out).name
    final = a.aggregates[a.aggregates["metric"] == "final_return"]
    center = "mean" if (final["n"] < IQM_MIN_RUNS).all() else "IQM"
    seq = (a.study.meta or {}).get("sequential")
    counts = [len(s) for s in seq["looks"][-1]["seeds"].values()] if seq else []
    seeds = (f"{min(counts)}{f' to {max(counts)}' if max(counts) != min(counts) else ''} "
             "seeds (group-sequential)" if seq else f"{a.scores['seed'].nunique()} seeds")
    over = ("mean over seeds (the IQM of fewer than 4 runs is the mean)" if center == "mean"
            else "IQM over seeds")
    thr = f"{a.options.threshold:g}"
    lines = [f"{seeds} x {int(a.scores['last_step'].max()):,} steps per run ([{folder}/]"
             f"({folder}/README.md)); final return = {a.scores.attrs['final_definition']}, "
             f"{over} [95% CI]:", ""]
    rows = []
    versus = a.comparisons[a.comparisons["metric"] == "final_return"].set_index(["env", "variant"])
    for r in final.itertuples():
        runs = a.scores[(a.scores["env"] == r.env) & (a.scores["variant"] == r.variant)]
        stayed = runs["frac_above_after"].median()
        diff, p = "baseline", "-"
        if (r.env, r.variant) in versus.index:
            c = versus.loc[(r.env, r.variant)]
            diff, p = md.with_ci(c, "diff", sign=True), md.p2(c["p_holm"])
        rows.append([r.env, r.variant, md.with_ci(r._asdict(), "iqm"),
                     f"{int(runs['reached_threshold'].sum())}/{len(runs)}",
                     "-" if pd.isna(stayed) else f"{stayed:.2f}", diff, p])
    lines += md.table([
        "env", "variant", f"{center} final return", f"runs reaching {thr}",
        f"median fraction of later evals >= {thr}", f"vs baseline: {center} difference",
        "Holm-corrected p (Welch)"], rows).splitlines()
    crossing = machines.crossing(a.scores, a.baseline)
    if crossing:
        envs = {env for env, _ in crossing}
        sides = [(v, e) for e, v in a.scores[["env", "variant"]].drop_duplicates()
                 .itertuples(index=False) if e in envs]
        lines += ["", "The baseline and the arms ran on different CPU models (a run repeats "
                  "exactly only on one): " + "; ".join(
                      f"{v} on {', '.join(machines.cpu_models(a.scores, v, e))}"
                      for v, e in sides) + "."]
    return _texts("line", lines) + [{"kind": "figure", "question": f"{folder} learning curves",
                                     "text": f"{folder}/figures/learning_curves_steps.png"}]


def walker_rows(w, out: str | Path, milestones: str) -> pd.DataFrame:
    """The walker report's records: its facts, README's GIF caption, the index's seeds (the
    ``milestones`` table the report gives)."""
    folder, thr = Path(out).name, f"{w.threshold:g}"
    m = w.milestones
    gif = read_meta(out, "gif.json")
    reached = m[m["train_mean_reached"].astype(bool)]
    which = (f"{len(reached)} of {len(m)} seeds" if len(reached) < len(m)
             else "both seeds" if len(m) == 2 else f"all {len(m)} seeds")
    learned = (f"the 100-episode training mean of {which} reached {thr}, after "
               + " and ".join(f"{int(e):,}" for e in reached["episodes_to_train_mean"])
               + " episodes" if len(reached) else
               f"no seed's 100-episode training mean reached {thr}")
    caption = [] if gif is None else [
        f"![the trained walker](reports/{folder}/{gif['gif']})", "",
        f"*`{w.variant}` on {w.env}, seed {gif['seed']}'s final actor, one evaluation episode: "
        f"return {gif['return']:.1f} in {gif['length']:,} steps; {learned} "
        f"([reports/{folder}/](reports/{folder}/README.md)).*"]
    lines = [f"`{w.variant}` on {w.env}, {len(m)} seeds, each run until the mean return of its "
             f"last 100 training episodes reached {thr} ([{folder}/]({folder}/README.md)):", "",
             *milestones.splitlines()]
    lines += ["", "The study reports 300 first reached between training episodes 300 and 400; "
              "the report compares each seed with it and with the FORK authors' TD3-FORK."]
    return _records(w.study, *_texts("caption", caption), *_texts("line", lines),
                    {"kind": "figure", "question": "evaluation curves",
                     "text": f"{folder}/figures/evaluations.png"})


def hardcore_rows(h, out: str | Path) -> pd.DataFrame:
    """The Hardcore report's records: its facts, its question (two runs per arm: no test)
    and the index's runs."""
    folder, progress = Path(out).name, h.progress
    baseline, arm = h.variants[0], next(v for v in h.variants if v != h.variants[0])
    tested = "fixed courses finished"
    if h.falls is not None:
        best = h.falls.outcomes.query("actor == 'best'").set_index("variant")
        if {arm, baseline} <= set(best.index):
            b = best.loc[arm]
            each = (f"{int(b['runs'])} runs x {int(b['episodes']) // int(b['runs'])} courses"
                    if b["runs"] and b["episodes"] % b["runs"] == 0 else "")
            tested += (f" by the best actors, {b['finished_rate']:.2f} vs "
                       f"{best.loc[baseline, 'finished_rate']:.2f} (of {int(b['episodes'])} "
                       f"episodes each{': ' + each if each else ''})")
    status = ("finished; two runs per arm: no test" if (progress["status"] == "finished").all()
              else _in_progress(progress))
    seeds = progress.groupby("variant")["seed"].nunique()
    verdict = {"kind": "verdict", "whose": "question", "question": "BC helps TD3-FORK on Hardcore",
               "arm": arm, "baseline": baseline, "env": h.study.tidy["env"].iloc[0],
               "text": tested, "design": "no test", "status": status, "verdict": status,
               "seeds_arm": seeds[arm], "seeds_baseline": seeds[baseline]}
    return _records(h.study, verdict, *_texts("line", _hardcore_lines(h, folder)))


def _in_progress(progress: pd.DataFrame) -> str:
    """E.g. ``in progress: 1 of 4 runs finished; 2 running, at 1,632 and 29 of 1,800
    episodes; 1 pending``, each part where it applies."""
    status = progress["status"]
    running = progress[~status.isin(["finished", "pending"])]
    parts = [f"{int((status == 'finished').sum())} of {len(progress)} runs finished"]
    if len(running):
        parts.append(f"{len(running)} running, at "
                     + " and ".join(f"{int(e):,}" for e in running["episodes"])
                     + f" of {int(progress['episode_limit'].max()):,} episodes")
    if (status == "pending").any():
        parts.append(f"{int((status == 'pending').sum())} pending")
    return "in progress: " + "; ".join(parts)


def _hardcore_lines(h, folder: str) -> list[str]:
    arms = " and ".join(f"`{v}`" for v in h.variants)
    lines = [f"{arms} on {h.study.tidy['env'].iloc[0]}, "
             f"{h.progress['seed'].nunique()} seeds each, at the study's 1,800 episodes "
             f"([{folder}/]({folder}/README.md)"
             + ("; **in progress**, as exported" if h.in_progress else "") + "):", "",
             *hardcore_sections.progress_table(h).splitlines(), ""]
    for o in (h.falls.outcomes.itertuples() if h.falls is not None else []):
        lines.append(f"- {o.variant}, {o.actor} actors on {o.episodes} fixed courses: finished "
                     f"{o.finished_rate:.2f}, fell {o.fell_rate:.2f}, median "
                     f"{o.distance_median:.2f} of the course reached.")
    return lines + ["", "Two runs per arm is an anecdote, as the study's one run per variant; "
                    "the report says where each arm's walkers fall (stumps, stairs, pits) and "
                    "how many seeds a test would need."]
