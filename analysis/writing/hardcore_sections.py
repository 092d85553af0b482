"""The Hardcore report's own sections, from :class:`analysis.numbers.hardcore_analysis.Hardcore`:
progress, the references, where each arm fails on the fall evaluation (``python -m
algos.tools.falls``), the walkers, what two runs per arm can tell, and the figures."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from ..numbers import verdict_records
from ..numbers.hardcore_analysis import Hardcore
from ..numbers.hardcore_falls import ACTORS, COURSES_FILE, FALLS_FILE, FALLS_META, OUTCOMES, Falls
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
FALL_INPUTS = [FALLS_FILE, COURSES_FILE, FALLS_META]  # what a report reads from its folder
FALL_TABLES = {"fall_outcomes.csv": "outcomes", "fall_obstacles.csv": "obstacles",
               "falls_by_run.csv": "by_run"}


def fall_tables(falls: Falls | None) -> dict[str, pd.DataFrame | None]:
    """The fall evaluation's tables a report writes (None each without one: removed)."""
    return {name: None if falls is None else getattr(falls, part)
            for name, part in FALL_TABLES.items()}


def _of(value, limit) -> str:
    if md.missing(value):
        return "-"
    return md.steps(value) + ("" if md.missing(limit) else f" of {md.steps(limit)}")


def progress_table(h: Hardcore) -> str:
    """Where every planned run stands: steps and episodes against the budget's limits."""
    return md.table_of([
        ("run", lambda r: f"{r['variant']} s{r['seed']}"), ("status", "status"),
        ("env steps", lambda r: _of(r["steps"], r["step_limit"])),
        ("training episodes", lambda r: _of(r["episodes"], r["episode_limit"])),
        ("last evaluation", lambda r: "-" if md.missing(r["last_eval"]) else
         f"{md.num(r['last_eval'])} at step {md.steps(r['last_eval_step'])}")], h.progress)


def progress_section(h: Hardcore) -> str:
    return "## Progress\n\nEvery planned run has finished.\n\n" + progress_table(h)


def references_section(h: Hardcore) -> str:
    rows = [[r.source, r.algorithm, "training, 100-episode mean" if r.measure == "training"
             else "evaluation", md.num(r.value) + ("" if r.spread is None else
                                                  f" ± {md.num(r.spread)}"),
             "-" if r.episode is None else f"{r.episode:,}", f"{r.steps:,}", r.note]
            for r in REFERENCES]
    return (md.text("references", episodes=f"{STUDY_EPISODES:,}") + "\n\n"
            + md.table(["source", "algorithm", "measure", "value", "episode", "steps", "note"],
                       rows) + "\n\n" + "\n".join(f"- `{k}`: {v}." for k, v in SOURCES.items()))


def evidence_section(h: Hardcore) -> str:
    """The plain statement the report owes: two runs per arm are an anecdote."""
    runs = h.milestones.groupby("variant", sort=False)["seed"].nunique()
    per_arm = " and ".join(f"{n} run{'' if n == 1 else 's'} of {v}" for v, n in runs.items())
    text = md.text("evidence", study=STUDY_NAME, runs_per_arm=STUDY_RUNS_PER_ARM,
                   episodes=f"{STUDY_EPISODES:,}", per_arm=per_arm)
    lines = [f"- {sentence(r)}" for r in records(verdict_records.hardcore(h))]
    return "\n\n".join([text, "\n".join(lines), md.text("evidence-caveat")])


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
    marks = md.text("hardcore-marks", episodes=f"{STUDY_EPISODES:,}", thr=f"{h.threshold:g}")
    found = [
        Figure("training.png", "Training episodes",
               md.text("hardcore-training", window=TRAIN_WINDOW) + " " + marks
               + _not_shown("training", train_max),
               lambda p: plot.plot_training(h.study.episodes, p, h.threshold)),
        Figure("evaluations.png", "Evaluations",
               md.text("hardcore-evaluations") + " " + marks + _not_shown("evaluation", eval_max),
               lambda p: plot.plot_evaluations(h.study.tidy, p, h.threshold)),
    ]
    if h.falls is not None:
        found += [
            Figure("distance.png", "Where the fall courses end",
                   md.text("distance-figure"),
                   lambda p: plot.plot_distance(h.falls, p, h.variants)),
            Figure("obstacles.png", "Falls per obstacle reached",
                   md.text("obstacles-figure"),
                   lambda p: plot.plot_obstacles(h.falls, p, h.variants)),
        ]
    return found



def _rate(k, n, low, high) -> str:
    if not n:
        return "-"
    return f"{int(k)}/{int(n)} = {k / n:.2f} {md.ci(low, high, digits=2)}"


def _outcome_table(rows: pd.DataFrame) -> str:
    def rate(outcome: str) -> Callable:
        key = outcome.replace("-", "_")
        return lambda r: _rate(r[key], r["episodes"], r[f"{key}_ci_low"], r[f"{key}_ci_high"])

    return md.table_of([
        ("arm", "variant"), ("actor", "actor"),
        ("episodes", lambda r: f"{r['episodes']} ({r['runs']} run{'s' if r['runs'] != 1 else ''})"),
        *((f"{outcome} [95% CI]", rate(outcome)) for outcome in OUTCOMES),
        ("course reached: median [quartiles]", lambda r: f"{r['distance_median']:.2f} "
         f"[{r['distance_q25']:.2f}, {r['distance_q75']:.2f}]"),
        ("mean return", lambda r: md.num(r["return_mean"]))], rows.to_dict("records"))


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
    return md.table_of([
        ("arm", "variant"), ("seed", "seed"), ("actor", "actor"),
        ("actor from step", lambda r: md.steps(r["actor_step"])), ("episodes", "episodes"),
        *((name, lambda r, rate=f"{key}_rate": f"{r[rate]:.2f}") for name, key in (
            ("fell", "fell"), ("time-limited", "time_limited"), ("finished", "finished"))),
        ("median course reached", lambda r: f"{r['distance_median']:.2f}"),
        ("mean return", lambda r: md.num(r["return_mean"])),
        ("stood still", lambda r: "yes" if (r["variant"], r["seed"], r["actor"]) in still
         else "no")], falls.by_run.to_dict("records")) + (
        "\n\n" + md.text("stood-still", standing=f"{STANDING:.0%}"))


def _run_time(meta: dict) -> str:
    rate, cpu_rate = meta.get("steps_per_sec"), meta.get("steps_per_cpu_sec")
    if not rate or not cpu_rate:
        return "Run time: not recorded."
    machine = meta.get("machine") or {}
    evaluated = meta.get("evaluated") or []
    runs = len({(e["variant"], e["seed"]) for e in evaluated}) or 4
    actors, courses = len(meta.get("actors") or ACTORS), int(meta.get("episodes") or 100)
    worst = runs * actors * courses * MAX_STEPS  # every course time-limited
    return md.text(
        "falls-run-time", env_steps=f"{meta['env_steps']:,}",
        seconds=f"{meta['episode_seconds']:,.0f}", rate=f"{rate:,.0f}", jobs=meta.get("jobs", 1),
        cpu_rate=f"{cpu_rate:,.0f}", last_command=_last_command(meta),
        cpu=machine.get("cpu", "unknown"),
        **{k: machine.get(k, "?") for k in ("cores", "torch", "gymnasium", "commit")},
        runs=runs, actors=actors, courses=courses, max_steps=f"{MAX_STEPS:,}",
        worst=f"{worst:,}", minutes=f"{worst / cpu_rate / 60:,.0f}")


def _last_command(meta: dict) -> str:
    """The wall time of the command that wrote falls.csv, and the actors whose episodes it
    took from an earlier command on the same actor files (``--reuse``), from an interrupted
    run of itself (``falls-partial/``) or carried from an earlier evaluation (``--carry``)."""
    wall = f"{meta.get('wall_time_s', 'n/a')} s"
    evaluated, reused = meta.get("evaluated") or [], len(meta.get("reused") or [])
    resumed = len(meta.get("resumed") or [])
    carried = sum("carried_from" in e for e in evaluated)
    if not reused and not resumed and not carried:
        return f"the whole evaluation {wall}"
    took = ([f"reused the episodes of {reused} from an earlier one on the same actor files"]
            if reused else []) + ([f"resumed those of {resumed} that an interrupted run of "
                                   "it had finished"] if resumed else []) + (
        [f"carried those of {carried} (above)"] if carried else [])
    return md.text("falls-reused", wall=wall, ran=len(evaluated) - reused - resumed - carried,
                   actors=len(evaluated), took=" and ".join(took))


def _carried(meta: dict) -> str:
    """Which actors' episodes an earlier evaluation ran (``--carry``), and under what."""
    carried = [e for e in meta.get("evaluated") or [] if "carried_from" in e]
    if not carried:
        return ""
    here, sentences = meta.get("setting") or {}, []
    # One sentence per folder: each ran under its own setting.
    for source in dict.fromkeys(e["carried_from"] for e in carried):
        group = [e for e in carried if e["carried_from"] == source]
        differ = {k for e in group for k in here
                  if (e.get("carried_setting") or {}).get(k) != here[k]}
        world = ("; it ran each actor's courses in one Box2D world, one after another, where "
                 "the others ran each course in a new world" if "box2d_world" in differ else "")
        sentences.append(md.text(
            "falls-carried", n=f"{len(group)} actor" + ("s" if len(group) > 1 else ""),
            source=f"`{source}`",
            actors=", ".join(f"{e['variant']} seed {e['seed']} {e['actor']}" for e in group),
            setting=f", another setting ({', '.join(sorted(differ))}){world}" if differ else ""))
    return " " + " ".join(sentences)


def falls_section(falls: Falls | None, lead: str, command: str = FALLS_COMMAND) -> str:
    """Where each arm's walkers fall on the fixed courses; ``lead`` opens it."""
    if falls is None:
        return md.text("falls-not-evaluated", command=command)
    f, meta = falls, falls.meta
    skipped = meta.get("skipped") or []
    fields = {k: meta.get(k, "?") for k in ("episodes", "course_seed", "course_stream")}
    intro = md.text("falls-intro", lead=lead, max_steps=f"{MAX_STEPS:,}",
                    command=meta.get("command", "unknown"), **fields) + _carried(meta)
    if skipped:
        intro += " Not evaluated: " + "; ".join(skipped) + "."
    return "\n\n".join([
        intro, "### How the episodes ended", _outcome_table(f.outcomes),
        md.text("falls-obstacles"), _obstacle_table(f), md.text("falls-caveat"), "### Per run",
        _by_run_table(f), _run_time(meta)])


def gif_section(falls: Falls | None, variants: list[str], folder: Path) -> str:
    gifs = (falls.meta.get("gifs") if falls is not None else None) or []
    if not gifs:
        return ""
    lines = [md.text("falls-gifs", which="both" if len(gifs) == 2 else "every arm")]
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
