"""The Hardcore report's own sections, from :class:`analysis.numbers.hardcore_analysis.Hardcore`:
progress, the references, where each arm fails on the fall evaluation (``python -m
algos.tools.falls``), the walkers, what two runs per arm can tell, and the figures."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..numbers import verdict_records
from ..numbers.hardcore_analysis import Hardcore
from ..numbers.hardcore_falls import OUTCOMES, Falls
from ..numbers.hardcore_references import (
    REFERENCES,
    SOURCES,
    STUDY_EPISODES,
    STUDY_NAME,
    STUDY_RUNS_PER_ARM,
)
from ..numbers.scores import TRAIN_WINDOW
from . import long_run_figures as plot
from . import markdown as md
from .long_run_figures import shown_references, x_limit
from .report_kind import Figure
from .verdicts import records, sentence

FALLS_COMMAND = "make hardcore-falls"
MAX_STEPS = 2000  # BipedalWalkerHardcore-v3's time limit
STANDING = 0.05  # an actor time-limited on every course short of this fraction stands still


def _of(value, limit) -> str:
    if md.missing(value):
        return "-"
    return md.steps(value) + ("" if md.missing(limit) else f" of {md.steps(limit)}")


def run_label(variant: str, seed) -> str:
    return f"{variant} s{seed}"


def progress_table(h: Hardcore) -> str:
    """Where every planned run stands: steps and episodes against the budget's limits."""
    return md.table_of([
        ("run", lambda r: run_label(r["variant"], r["seed"])), ("status", "status"),
        ("env steps", lambda r: _of(r["steps"], r["step_limit"])),
        ("training episodes", lambda r: _of(r["episodes"], r["episode_limit"])),
        ("last evaluation", lambda r: "-" if md.missing(r["last_eval"]) else
         f"{md.num(r['last_eval'])} at step {md.steps(r['last_eval_step'])}")], h.progress)


def progress_section(h: Hardcore) -> str:
    if h.in_progress:
        intro = (f"**In progress.** These are the runs as they stood when their tables were "
                 f"exported ({h.exported_at or 'unknown'}); the runs continue, and this report "
                 "is made again, by the same command, from the finished tables. A run stops at "
                 "the budget's first limit: episodes or steps. `pending`: not started yet.")
    else:
        intro = "Every planned run has finished."
    return "## Progress\n\n" + intro + "\n\n" + progress_table(h)


def references_section(h: Hardcore) -> str:
    rows = [[r.source, r.algorithm, "training, 100-episode mean" if r.measure == "training"
             else "evaluation", md.num(r.value) + ("" if r.spread is None else
                                                  f" ± {md.num(r.spread)}"),
             "-" if r.episode is None else f"{r.episode:,}", f"{r.steps:,}", r.note]
            for r in REFERENCES]
    return ("## Against the references\n\nOne run each, not a distribution: what a run of "
            "this length reached elsewhere. The notebook's run is the FORK authors' own "
            "TD3-FORK variant (their reward shaping, replay rule and update schedule), not "
            "this harness's `td3-fork`. Each run's own training mean at episode "
            f"{STUDY_EPISODES:,}, and the step it came at, is the milestones' row of that name "
            "(the notebook's run: 226.1 after 749,683 steps).\n\n"
            + md.table(["source", "algorithm", "measure", "value", "episode", "steps", "note"],
                       rows) + "\n\n" + "\n".join(f"- `{k}`: {v}." for k, v in SOURCES.items()))


def evidence_section(h: Hardcore) -> str:
    """The plain statement the report owes: two runs per arm are an anecdote."""
    runs = h.milestones.groupby("variant", sort=False)["seed"].nunique()
    per_arm = " and ".join(f"{n} run{'' if n == 1 else 's'} of {v}" for v, n in runs.items())
    text = (
        f"**Two runs per arm is an anecdote**, at the study's own level of evidence: "
        f'"{STUDY_NAME}" ran {STUDY_RUNS_PER_ARM} run per variant on Hardcore for its '
        f"{STUDY_EPISODES:,} episodes (its Figures 2 and 3); this report has {per_arm}"
        f"{' so far' if h.in_progress else ''}. Whatever the figures and tables show, they "
        "cannot tell a difference between the arms from the difference between two "
        "training seeds: no test is made here. What a test would need, planned from the "
        "spread these runs show:"
    )
    lines = [f"- {sentence(r)}" for r in records(verdict_records.hardcore(h))]
    caveat = (
        "The g of two runs per arm is itself very uncertain (its standard error is about 1 "
        "even when the true effect is 0), so these seed counts are a rough order of "
        "magnitude, not a plan. `evidence.csv` has the numbers."
    )
    if h.in_progress:
        caveat += " While the runs are in progress the scores are those of the runs so far."
    return "\n\n".join(["## What two runs per arm can tell", text, "\n".join(lines), caveat])


def _not_shown(measure: str, data_max: dict) -> str:
    """The references of ``measure`` beyond both plotted ranges, named in words."""
    shown = {(r.source, r.algorithm, r.steps) for axis in ("episode", "step")
             for r in shown_references(measure, axis, x_limit(data_max[axis], axis))}
    rest = [f"{r.label} at {r.steps:,} steps" for r in REFERENCES
            if r.measure == measure and (r.source, r.algorithm, r.steps) not in shown]
    return (" Beyond the plotted range: " + "; ".join(rest) + ".") if rest else ""


def figures(h: Hardcore) -> list[Figure]:
    episodes, tidy = h.study.episodes, h.study.tidy
    train_max = {"episode": episodes["episode"].max(), "step": episodes["step"].max()}
    eval_max = {"episode": tidy["episode"].max(), "step": tidy["step"].max()}
    marks = (f"Dashed: the study's {STUDY_EPISODES:,} episodes; black crosses: the FORK "
             "notebook's run (its 100-episode training mean or its evaluation), black "
             "diamonds with bars: RL Zoo's mean ± std; dotted: "
             f"{h.threshold:g}. Each axis reaches at least the study's {STUDY_EPISODES:,} "
             "episodes (the steps axis: the notebook's 749,683 steps for them).")
    found = [
        Figure("training.png", "Training episodes",
               f"Each training episode's return (faint) and its {TRAIN_WINDOW}-episode mean "
               "(solid), per run, against episodes (left) and the env step at the episode's "
               "end (right); one colour per arm, lighter for seed 1. " + marks
               + _not_shown("training", train_max),
               lambda p: plot.plot_training(h.study.episodes, p, h.threshold)),
        Figure("evaluations.png", "Evaluations",
               "Evaluation return per run against the training episodes run by then (left) "
               "and env steps (right). " + marks + _not_shown("evaluation", eval_max),
               lambda p: plot.plot_evaluations(h.study.tidy, p, h.threshold)),
    ]
    if h.falls is not None:
        found += [
            Figure("distance.png", "Where the fall courses end",
                   "Per arm (its runs pooled) and actor: the share of episodes that reached at "
                   "least each fraction of the course.",
                   lambda p: plot.plot_distance(h.falls, p, h.variants)),
            Figure("obstacles.png", "Falls per obstacle reached",
                   "By kind, with 95% Clopper-Pearson intervals (over the obstacles reached, "
                   "for these actors).", lambda p: plot.plot_obstacles(h.falls, p, h.variants)),
        ]
    return found



def _rate(k, n, low, high) -> str:
    if not n:
        return "-"
    return f"{int(k)}/{int(n)} = {k / n:.2f} {md.ci(low, high, digits=2)}"


def _outcome_table(rows: pd.DataFrame) -> str:
    body = []
    for r in rows.itertuples():
        cells = [r.variant, r.actor, f"{r.episodes} ({r.runs} run{'s' if r.runs != 1 else ''})"]
        for outcome in OUTCOMES:
            key = outcome.replace("-", "_")
            cells.append(_rate(getattr(r, key), r.episodes, getattr(r, f"{key}_ci_low"),
                               getattr(r, f"{key}_ci_high")))
        cells += [f"{r.distance_median:.2f} [{r.distance_q25:.2f}, {r.distance_q75:.2f}]",
                  md.num(r.return_mean)]
        body.append(cells)
    return md.table(["arm", "actor", "episodes", "fell [95% CI]", "time-limited [95% CI]",
                     "finished [95% CI]", "course reached: median [quartiles]", "mean return"],
                    body)


def _obstacle_table(falls: Falls) -> str:
    table = falls.obstacles
    arms = list(dict.fromkeys(zip(table["variant"], table["actor"], strict=True)))
    header = ["obstacle"] + [f"{v}, {a} actors" for v, a in arms]
    rows = []
    for kind, size in dict.fromkeys(zip(table["kind"], table["size"], strict=True)):
        label = ("open ground (share of falls)" if kind == "none"
                 else f"{kind}" if not size else f"&nbsp;&nbsp;{kind}, {size}")
        cells = []
        for variant, actor in arms:
            r = table[(table["variant"] == variant) & (table["actor"] == actor)
                      & (table["kind"] == kind) & (table["size"] == size)].iloc[0]
            if kind == "none":
                cells.append(f"{int(r['falls'])} ({md.num(r['share_of_falls'], 2)})")
            else:
                cells.append(_rate(r["falls"], r["reached"], r["ci_low"], r["ci_high"]))
        rows.append([label] + cells)
    return md.table(header, rows)


def _by_run_table(falls: Falls) -> str:
    """The falls per run, and the actors that stood still: on Hardcore standing (a small
    cost for the motors) scores above any walk that falls (-100 at the fall), so the best
    evaluation can pick one."""
    still = {key for key, g in falls.episodes.groupby(["variant", "seed", "actor"], sort=False)
             if (g["outcome"] == "time-limited").all() and g["course_fraction"].max() < STANDING}
    rows = [[r.variant, str(r.seed), r.actor, md.steps(r.actor_step), str(r.episodes),
             f"{r.fell_rate:.2f}", f"{r.time_limited_rate:.2f}", f"{r.finished_rate:.2f}",
             f"{r.distance_median:.2f}", md.num(r.return_mean),
             "yes" if (r.variant, r.seed, r.actor) in still else "no"]
            for r in falls.by_run.itertuples()]
    return md.table(["arm", "seed", "actor", "actor from step", "episodes", "fell", "time-limited",
                     "finished", "median course reached", "mean return", "stood still"], rows) + (
        f"\n\nStood still: every course time-limited within the first {STANDING:.0%} of it. "
        "Standing scores above a walk that falls (-100 at the fall), so the best evaluation "
        "can pick an actor that does not walk.")


def _run_time(meta: dict) -> str:
    rate, cpu_rate = meta.get("steps_per_sec"), meta.get("steps_per_cpu_sec")
    if not rate or not cpu_rate:
        return "Run time: not recorded."
    machine = meta.get("machine") or {}
    evaluated = meta.get("evaluated") or []
    runs = len({(e["variant"], e["seed"]) for e in evaluated}) or 4
    actors, courses = len(meta.get("actors") or [1, 2]), int(meta.get("episodes") or 100)
    worst = runs * actors * courses * MAX_STEPS  # every course time-limited
    return (f"Run time: {meta['env_steps']:,} env steps in {meta['episode_seconds']:,.0f} s of "
            f"episodes ({rate:,.0f} steps/s per process, {meta.get('jobs', 1)} at once; "
            f"{cpu_rate:,.0f} steps per CPU second; {_last_command(meta)}) on "
            f"{machine.get('cpu', 'unknown')} "
            f"({machine.get('cores', '?')} cores; torch {machine.get('torch', '?')}, one thread; "
            f"gymnasium {machine.get('gymnasium', '?')}; commit {machine.get('commit', '?')}). "
            f"The full evaluation, {runs} runs x {actors} actors x {courses} courses of at "
            f"most {MAX_STEPS:,} steps, is at most {worst:,} steps: about "
            f"{worst / cpu_rate / 60:,.0f} minutes of one free core at that speed.")


def _last_command(meta: dict) -> str:
    """The wall time of the command that wrote falls.csv, and the actors it took from an
    earlier command's episodes of the same actor files (``python -m algos.tools.falls --reuse``)."""
    wall = f"{meta.get('wall_time_s', 'n/a')} s"
    reused, evaluated = meta.get("reused") or [], meta.get("evaluated") or []
    if not reused:
        return f"the whole evaluation {wall}"
    return (f"the last command {wall}: it ran {len(evaluated) - len(reused)} of the "
            f"{len(evaluated)} actors and reused the episodes of {len(reused)} from an earlier "
            "one on the same actor files, counted here with the time they took then")


def _carried(meta: dict) -> str:
    """Which actors' episodes an earlier evaluation ran (``--carry``), and under what."""
    carried = [e for e in meta.get("evaluated") or [] if "carried_from" in e]
    if not carried:
        return ""
    here, sources = meta.get("setting") or {}, dict.fromkeys(e["carried_from"] for e in carried)
    differ = {k for e in carried for k in here if (e.get("carried_setting") or {}).get(k) != here[k]}
    world = ("; it ran each actor's courses in one Box2D world, one after another, where the "
             "others ran each course in a new world" if "box2d_world" in differ else "")
    return (f" The episodes of {len(carried)} actors ("
            + ", ".join(f"{e['variant']} seed {e['seed']} {e['actor']}" for e in carried)
            + ") come from the earlier evaluation in " + ", ".join(f"`{s}`" for s in sources)
            + ", whose actor files were not kept: the same courses" + (
                f", another setting ({', '.join(sorted(differ))}){world}" if differ else "") + ".")


def falls_section(falls: Falls | None, lead: str, command: str = FALLS_COMMAND) -> str:
    """Where each arm's walkers fall on the fixed courses; ``lead`` opens it."""
    head = "## Where each arm fails\n\n"
    if falls is None:
        return (head + "Not evaluated yet. The fall table comes from 100 episodes of each run's "
                f"final and best actors on fixed courses: `{command}` writes "
                "`falls.csv`, `courses.csv`, `falls.json` and the GIFs into this folder, and "
                "this report is then made again.")
    f, meta = falls, falls.meta
    skipped = meta.get("skipped") or []
    intro = (
        f"{lead} Each actor walked "
        f"{meta.get('episodes', '?')} courses, the same for every actor: course k is reset with "
        f"seed `episode_seed({meta.get('course_seed', '?')}, {meta.get('course_stream', '?')}, "
        "k)`, a stream neither training nor its evaluations used (`courses.csv` lists every "
        "course's obstacles). An episode **fell** (the hull touched the ground: -100), was "
        f"**time-limited** ({MAX_STEPS:,} steps) or **finished**; *course reached* is the "
        "hull's final x as a fraction of the way from the start to the finish line. The "
        "obstacle an episode ended at is the first one not yet behind the hull's rear, if it "
        "begins within the walker's reach ahead (`algos/tools/terrain.py`, which rebuilds each "
        "course's obstacles from the env's own terrain draws and checks them against the env's "
        "polygons at every reset); a fall with none there is on open ground. Made with "
        f"`{meta.get('command', 'unknown')}`." + _carried(meta)
    )
    if skipped:
        intro += " Not evaluated: " + "; ".join(skipped) + "."
    caveat = (
        "The intervals (Clopper-Pearson, 95%) treat the episodes, and the obstacles reached, "
        "as independent for these actors on these courses: they say how precisely the courses "
        "measure these actors, not how another training seed would do. An arm's row pools its "
        "runs; the per-run rows below show how far apart its runs are."
    )
    return "\n\n".join([
        head + intro, "### How the episodes ended", _outcome_table(f.outcomes),
        "### Falls per obstacle reached",
        "An obstacle counts as reached when the walker passed it or ended at it; each cell is "
        "falls / reached = rate [95% CI]. Indented rows split each kind by size (stumps 1 or 2 "
        "terrain steps high, stairs up or down, pits 3 or 4 steps wide).",
        _obstacle_table(f), caveat, "### Per run", _by_run_table(f),
        _run_time(meta),
    ])


def gif_section(falls: Falls | None, variants: list[str], folder: Path) -> str:
    gifs = (falls.meta.get("gifs") if falls is not None else None) or []
    if not gifs:
        return ""
    lines = ["## The walkers", "",
             "Per arm, the best actor with the highest mean return over the fall courses, on "
             f"course 0 (the same course for {'both' if len(gifs) == 2 else 'every arm'})."]
    order = {v: i for i, v in enumerate(variants)}
    for g in sorted(gifs, key=lambda g: order.get(g["variant"], len(order))):
        shown = (f"![{g['variant']}]({g['gif']})" if (folder / g["gif"]).is_file()
                 else f"(`{g['gif']}` is not in this folder)")
        lines += ["", f"### {g['variant']}", "", shown, "",
                  f"Seed {g['seed']}'s {g['actor']} actor (`{g.get('policy', 'not saved')}`), "
                  f"course seed {g['course_seed']}: return {float(g['return']):.1f} in "
                  f"{int(g['length']):,} steps, {g['outcome']} at {g['course_fraction']:.2f} of "
                  "the course" + (f" ({g['obstacle']}, {g['obstacle_size']})"
                                  if g.get("obstacle") not in (None, "none") else "") + "."]
    return "\n".join(lines)
