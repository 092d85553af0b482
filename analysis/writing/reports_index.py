"""reports/README.md: the index of every committed report, then each report's numbers in
detail (the walker's milestones, where each Hardcore run stands, each study's table of
variants with its claims' verdicts, the benchmark's table), all read from the reports' own
CSVs and JSON files. ``python -m analysis readme`` writes it along with README.md's
headline (:mod:`analysis.writing.readme_block`); its links are relative to ``reports/``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..numbers import machines
from ..numbers.claims import claims_for
from ..numbers.intervals import IQM_MIN_RUNS
from . import sequential_report
from .setup_section import cpu_notes

ROOT = Path(__file__).resolve().parents[2]

def _walker_lines(root: Path) -> list[str]:
    folder = root / "reports" / "walker"
    milestones = folder / "milestones.csv"
    if not milestones.is_file():
        return ["No walker report yet (`walker/`)."]
    rows = pd.read_csv(milestones)
    lines = []
    variant, env = rows["variant"].iloc[0], rows["env"].iloc[0]
    lines.append(f"`{variant}` on {env}, {len(rows)} seeds, each run until the mean return of "
                 f"its last 100 training episodes reached {rows['threshold'].iloc[0]:g} "
                 f"([walker/](walker/README.md)):")
    lines.append("")
    for r in rows.itertuples():
        if bool(r.train_mean_reached):
            mean = (f"100-episode training mean >= {r.threshold:g} after {int(r.episodes_to_train_mean):,}"
                    f" episodes ({int(r.steps_to_train_mean):,} steps)")
        else:
            mean = (f"100-episode training mean never reached {r.threshold:g} "
                    f"({int(r.episodes):,} episodes, {int(r.steps):,} steps)")
        first = ("no evaluation reached it" if pd.isna(r.first_eval_at_threshold_step)
                 else f"first evaluation >= {r.threshold:g} at step {int(r.first_eval_at_threshold_step):,}")
        episode = ("no training episode reached it" if pd.isna(r.first_episode_at_threshold)
                   else f"first training episode >= {r.threshold:g}: episode "
                        f"{int(r.first_episode_at_threshold):,}")
        lines.append(f"- seed {r.seed}: {mean}; {episode}; {first}; best evaluation "
                     f"{r.best_eval:.1f}.")
    lines += ["", "The study reports 300 first reached between training episodes 300 and 400; "
              "the report compares each seed with it and with the FORK authors' TD3-FORK.", "",
              "![evaluation curves](walker/figures/evaluations.png)"]
    return lines


def _hardcore_lines(root: Path) -> list[str]:
    """Where each Hardcore run stands and how it does, from ``reports/hardcore``'s CSVs."""
    folder = root / "reports" / "hardcore"
    if not (folder / "milestones.csv").is_file():
        return []
    progress = pd.read_csv(folder / "progress.csv")
    rows = pd.read_csv(folder / "milestones.csv").set_index(["variant", "seed"])
    running = (progress["status"] != "finished").any()
    arms = " and ".join(f"`{v}`" for v in pd.unique(progress["variant"]))
    lines = [f"Hardcore: does BC help TD3-FORK? {arms} on BipedalWalkerHardcore-v3, "
             f"{progress['seed'].nunique()} seeds each, at the study's 1,800 episodes "
             f"([hardcore/](hardcore/README.md)"
             + ("; **in progress**, as exported" if running else "") + "):", ""]
    for r in progress.itertuples():
        if r.status == "pending":
            lines.append(f"- {r.variant} seed {r.seed}: not started yet.")
            continue
        m = rows.loc[(r.variant, r.seed)]
        mean = ("no 100-episode training mean yet" if pd.isna(m["best_train_mean"])
                else f"best 100-episode training mean {m['best_train_mean']:.1f}")
        lines.append(f"- {r.variant} seed {r.seed} ({r.status}): {int(r.steps):,} steps, "
                     f"{int(r.episodes):,} of {int(r.episode_limit):,} episodes; {mean}; last "
                     f"evaluation {m['last_eval']:.1f}.")
    outcomes = folder / "fall_outcomes.csv"
    if outcomes.is_file():
        for o in pd.read_csv(outcomes).itertuples():
            lines.append(f"- {o.variant}, {o.actor} actors on {o.episodes} fixed courses: "
                         f"finished {o.finished_rate:.2f}, fell {o.fell_rate:.2f}, median "
                         f"{o.distance_median:.2f} of the course reached.")
    lines += ["", "Two runs per arm is an anecdote, as the study's one run per variant; the "
              "report says where each arm's walkers fall (stumps, stairs, pits) and how many "
              "seeds a test would need."]
    return lines


# Studies whose headline the README quotes: report folder -> title. Components is always
# listed (its absence is said); the others appear once their report is committed.
STUDY_HEADLINES = {
    "components": "Components study",
    "failure-replay": "Failure-replay study",
    "schedule": "Update-schedule study",
    "init": "Initialisation study",
    "warmup": "Warm-up study",
    "hidden": "Hidden-sizes study",
    "shaping": "Reward-shaping study",
}


def _study_lines(root: Path, name: str) -> list[str]:
    """A study's headline: per variant, the IQM final return with its CI, how many runs
    reached the threshold and how well they stayed there, and the difference from the
    baseline with its corrected p-value, all read from the report's own CSVs."""
    folder = root / "reports" / name
    if not (folder / "aggregates.csv").is_file():
        return [f"No {name} report yet (`{name}/`)."] if name == "components" else []
    meta = json.loads((folder / "meta.json").read_text()) if (folder / "meta.json").is_file() else {}
    aggregates = pd.read_csv(folder / "aggregates.csv")
    comparisons = pd.read_csv(folder / "comparisons.csv")
    scores = pd.read_csv(folder / "scores.csv")
    seeds, steps = meta.get("seeds") or sorted(scores["seed"].unique()), meta.get("steps")
    steps_text = f"{steps:,} steps" if isinstance(steps, int) else "steps as in the report"
    final = aggregates[aggregates["metric"] == "final_return"]
    # Below 4 runs the IQM trims nothing: it is the mean, and is called so.
    center = "mean" if (final["n"] < IQM_MIN_RUNS).all() else "IQM"
    over = ("mean over seeds (the IQM of fewer than 4 runs is the mean)" if center == "mean"
            else "IQM over seeds")
    seeds_text = sequential_report.seeds_text(meta) or f"{len(seeds)} seeds"
    lines = [f"{STUDY_HEADLINES[name]}, {seeds_text} x {steps_text} per run "
             f"([{name}/]({name}/README.md)); final return = "
             f"mean of the last 3 evaluations, {over} [95% CI]:", ""]
    lines += [f"| env | variant | {center} final return | runs reaching 300 | median fraction of "
              f"later evals >= 300 | vs baseline: {center} difference | Holm-corrected p (Welch) |",
              "|---|---|---|---|---|---|---|"]
    versus = comparisons[comparisons["metric"] == "final_return"].set_index(["env", "variant"])
    for r in final.itertuples():
        runs = scores[(scores["env"] == r.env) & (scores["variant"] == r.variant)]
        reached = f"{int(runs['reached_threshold'].sum())}/{len(runs)}"
        # Over the runs that reached 300 (NaN for the others), as in the report's table.
        stayed = runs["frac_above_after"].median()
        stayed_text = "-" if pd.isna(stayed) else f"{stayed:.2f}"
        if (r.env, r.variant) in versus.index:
            c = versus.loc[(r.env, r.variant)]
            diff = f"{c['diff']:+.1f} [{c['diff_ci_low']:+.1f}, {c['diff_ci_high']:+.1f}]"
            p = "n/a" if pd.isna(c["p_holm"]) else f"{c['p_holm']:.2f}"
        else:
            diff, p = "baseline", "-"
        lines.append(f"| {r.env} | {r.variant} | {r.iqm:.1f} [{r.iqm_ci_low:.1f}, "
                     f"{r.iqm_ci_high:.1f}] | {reached} | {stayed_text} | {diff} | {p} |")
    notes = cpu_notes(scores, str(comparisons["baseline"].iloc[0])) if len(comparisons) else {}
    if notes:
        lines += ["", "The baseline and the arms ran on different CPU models (a run repeats exactly "
                  "only on one): " + "; ".join(
                      f"{variant} on {', '.join(machines.cpu_models(scores, variant, env))}"
                      for variant, env in _sides(scores, notes)) + "."]
    lines += (sequential_report.claim_lines(name, meta) if meta.get("sequential")
              else _claim_lines(folder, meta, scores))
    lines += ["", f"![{name} learning curves]({name}/figures/learning_curves_steps.png)"]
    return lines


def _sides(scores: pd.DataFrame, notes: dict) -> list[tuple[str, str]]:
    """(variant, env) of every run group on a side of a test that crosses CPU models."""
    envs = {env for env, _ in notes}
    return [(v, e) for (e, v), _ in scores.groupby(["env", "variant"], sort=False) if e in envs]


def _claim_lines(folder: Path, meta: dict | None = None,
                 scores: pd.DataFrame | None = None) -> list[str]:
    """The verdict on each of the study's claims (``claims.csv``, :mod:`analysis.numbers.claims`),
    from the report's one family of tests, as the report gives it; with the report's
    ``meta.json`` and ``scores``, it says when the two sides ran on different CPU models."""
    path = folder / "claims.csv"
    if not path.is_file():
        return []
    labels = {"final_return": "final return", "auc": "AUC",
              "steps_to_threshold": "steps to 300",
              "frac_above_after": "fraction of later evals >= 300"}
    # A claim of this harness (not of the study) is labelled as such, as in the report.
    ours = {(c.variant, c.score) for c in claims_for(folder.name) if c.source != "the study"}
    lines = [""]
    table = pd.read_csv(path)
    for r in table.itertuples():
        p = "n/a" if pd.isna(r.p_holm) else f"{r.p_holm:.2f}"
        whose = "This harness's hypothesis" if (r.variant, r.score) in ours else "The study's claim"
        crosses = scores is not None and (r.env, r.variant) in cpu_notes(scores, r.baseline)
        lines.append(f"- {whose} on {r.variant} ({labels.get(r.score, r.score)}): "
                     f"**{r.verdict}** (Holm-corrected p {p}"
                     + ("; its two sides ran on different CPU models" if crosses else "")
                     + "; the report quotes the claim and gives the numbers).")
    return lines


def _bench_lines(root: Path) -> list[str]:
    path = root / "reports" / "bench" / "bench.json"
    if not path.is_file():
        return ["No benchmark yet (`make bench`)."]
    bench = json.loads(path.read_text())
    m = bench["machine"]
    lines = [f"`{bench['command'].strip()}` on {m['cores']} cores ({m['cpu']}, torch {m['torch']}, "
             f"commit {m['commit']}; [bench/](bench/README.md)):", "",
             "| variant | env steps/s | ms per update | floor ms per step | % of floor |",
             "|---|---|---|---|---|"]
    for v in bench["variants"]:
        lines.append(f"| {v['variant']} | {v['steps_per_sec']:.1f} | {v['ms_per_update']:.2f} | "
                     f"{v['floor_ms']:.2f} | {v['pct_of_floor']:.0f}% |")
    c = bench.get("concurrency")
    if c:
        lines += ["", f"{c['n_trials']} concurrent Ray Tune trials of {c['variant']}: "
                  f"{c['concurrent_steps_per_sec']:.1f} env steps/s against {c['alone_steps_per_sec']:.1f}"
                  f" alone ({c['speedup']:.2f}x)."]
    return lines


# The design-card studies' common scope (``make design-card``); each one's verdicts are in
# its report and in the README's results block.
SEQUENTIAL_SCOPE = ("run group-sequentially (`--until-decided`) at 150k steps: from 3 seeds "
                    "per arm, 2 more per look while a comparison is open, at most 10; the "
                    "verdict says whether it was decided, equivalent within the margin or not "
                    "decided at the cap. 150k steps is early in training")

# What a report of each kind can and cannot tell, keyed by the report folder's name.
CONCLUSIONS = {
    "smoke": "A pipeline check: every variant on both envs runs end to end through Ray Tune, "
             "export, statistics and figures. 3,000 steps say nothing about which variant "
             "is better.",
    "fork-authors": "External data (the FORK authors' own runs): how large TD3-FORK's lead over "
                    "TD3 is and how many seeds it takes to tell; not a run of this code.",
    "walker": "Whether and when this code's td3-fork-bc learns to walk, per seed, against the "
              "study's episode numbers and the FORK authors' TD3-FORK. Two seeds show that "
              "it learns, not how its learning times are distributed.",
    "hardcore": "Whether td3-fork-bc's walkers get over BipedalWalkerHardcore-v3's obstacles "
                "(stumps, stairs, pits) more often than td3-fork's, in the study's 1,800 "
                "episodes, seen in the fall table of each run's actors on fixed courses, against "
                "the FORK authors' notebook run and RL Zoo. Two runs per arm is an anecdote, "
                "like the study's one: no test of which arm is better, only the seeds one "
                "would need. A snapshot says it is in progress.",
    "bench": "Throughput of this code on this machine against its compute floor; other "
             "machines differ.",
    "components": "Whether FORK, BC or both move final return, AUC and steps to 300 on "
                  "BipedalWalker-v3 by more than seed noise, at 3 seeds and 150k steps. Three "
                  "seeds detect only large effects (each comparison gives the seeds it would "
                  "need); 150k steps is early in training, so late collapse and the final "
                  "level of a 1M-step run are not measured.",
    "hardcore-check": "A pipeline check: the four components variants run end to end on "
                      "BipedalWalkerHardcore-v3 through Ray Tune, export, statistics and "
                      "figures. Hardcore needs millions of steps; this short budget says "
                      "nothing about which variant is better.",
    "failure-replay": "Whether keeping at most one successful episode per five failed ones "
                      "changes td3-fork-bc's return, time to 300 and stability (fraction of "
                      "later evaluations still at 300, largest drop) on BipedalWalker-v3, at "
                      "3 seeds and 100k steps. Late collapse after a long run is not measured "
                      "at this length; three seeds detect only large effects.",
    "hidden": "Whether FORK's 256-256 hidden sizes instead of TD3's 400-300 change "
              "td3-fork-bc's final return on BipedalWalker-v3, as the study claims 400-300 "
              "converges better, " + SEQUENTIAL_SCOPE + ".",
    "init": "Whether orthogonal init instead of Xavier uniform (bias 0.001) changes how soon "
            "td3-fork-bc reaches 300 and how well it stays there on BipedalWalker-v3, as the "
            "study claims Xavier gives greater stability and faster convergence, "
            + SEQUENTIAL_SCOPE + "; the claim was made on Hardcore, this tests it on the "
            "easier env. PyTorch's default init is reported beside them, with no claim of "
            "its own.",
    "shaping": "Whether td3-fork-bc without reward shaping (rewards x5, a fall's -100 stored "
               "as -5) learns more slowly on BipedalWalker-v3 (this harness's hypothesis for "
               "the recipe's speed, not a claim of the study), " + SEQUENTIAL_SCOPE + "; it "
               "does not tell whether the unshaped agent catches up later.",
    "warmup": "Whether 5,000 or 20,000 random warm-up steps instead of 10,000 change "
              "td3-fork-bc on BipedalWalker-v3 as the study claims (5k less stable, 20k "
              "reaching 300 much later), " + SEQUENTIAL_SCOPE + "; a stability score exists "
              "only for runs that reached 300 before their last evaluation.",
    "schedule": "Whether td3-fork-bc updating once per env step or in a burst at the end of "
                "each episode changes its return, time to 300 and stability on "
                "BipedalWalker-v3, at 3 seeds and 100k steps. Late collapse after a long run "
                "is not measured at this length; three seeds detect only large effects.",
}


def _index_row(folder: Path) -> list[str] | None:
    meta_path = folder / "meta.json"
    if folder.name == "bench":
        meta_path = folder / "bench.json"
    if not meta_path.is_file():
        return None
    meta = json.loads(meta_path.read_text())
    machine = meta.get("machine") or {}
    if "source" in machine:
        where = machine["source"]
    else:
        tidy = pd.read_csv(folder / "tidy.csv") if (folder / "tidy.csv").is_file() else None
        where = "; ".join(
            f"{k} {machines.counted(tidy, k)}" if tidy is not None and k in tidy
            else f"{k} {machine[k]}" for k in ("cpu", "cores", "torch", "commit") if k in machine)
    seeds = meta.get("seeds")
    seeds_text = f"{len(seeds)} ({', '.join(map(str, seeds))})" if seeds else "-"
    wall = meta.get("wall_time_s")
    wall_text = f"{wall:,.0f} s" if isinstance(wall, (int, float)) else "-"
    steps = meta.get("steps")
    steps_text = (f"{steps:,}" if isinstance(steps, int)
                  else (", ".join(f"{k}: {v:,}" for k, v in steps.items()) if isinstance(steps, dict)
                        else "-"))
    return [f"[{folder.name}]({folder.name}/README.md)", f"`{meta.get('command', '-').strip()}`",
            str(meta.get("budget", "-")), steps_text, seeds_text, wall_text, where,
            CONCLUSIONS.get(folder.name, "See the report's verdicts.")]


def render_reports_index(root: Path = ROOT) -> str:
    rows = [r for f in sorted((root / "reports").iterdir()) if f.is_dir()
            for r in [_index_row(f)] if r is not None]
    header = ["report", "command (that made the data)", "budget", "steps per run", "seeds",
              "wall time", "machine", "what it can and cannot tell"]
    lines = ["# Reports", "",
             "Every report below comes from a run of the committed code (or, for fork-authors, "
             "from published external data), with its command, budget, seeds, wall time and "
             "machine, all read from the report's own `meta.json` (`bench.json` for the "
             "benchmark). Each report's README gives the command that regenerates it from the "
             "tables in its folder; `make check-reports` checks that every one is current. "
             "This index is written by `python -m analysis readme`.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", *_results_lines(root), "", *GROWING]
    return "\n".join(lines) + "\n"


def _results_lines(root: Path) -> list[str]:
    """Each report's headline numbers (README.md's table gives the verdicts alone)."""
    studies = []
    for name in STUDY_HEADLINES:
        lines = _study_lines(root, name)
        if lines:
            studies += [*lines, ""]
    hardcore = _hardcore_lines(root)
    return ["## Results", "", *_walker_lines(root), "", *([*hardcore, ""] if hardcore else []),
            *studies, "## Throughput", "", *_bench_lines(root)]


# How a committed study grows by seeds without running anything twice.
GROWING = [
    "## Adding seeds to a study",
    "",
    "The studies here ran seeds 0, 1 and 2. More seeds come as a new part: the same study with "
    "`--seed-list`, taking shared runs from earlier results with `--reuse` (e.g. `td3-fork-bc`'s "
    "seeds from the components study, once they exist there), then merged with the committed "
    "parts and reported again. For seeds 3 and 4 of the init study:",
    "",
    "```",
    "python -m ablations run init --budget quick --envs BipedalWalker-v3 --steps 150000 \\",
    "    --seed-list 3 4 --cpus-per-trial 0.66 --reuse reports --out results/init-seeds-3-4",
    "python -m ablations merge reports/init/parts/baseline reports/init/parts/arms \\",
    "    results/init-seeds-3-4/init --out results/init",
    "python -m analysis report results/init --out reports/init",
    "```",
    "",
    "`merge` refuses parts of other budgets, step counts or overrides, and a run that two parts "
    "both hold; the report's setup lists each part with its command, commit and machine, and "
    "where each run ran.",
    "",
    "Or let the study take the seeds each comparison needs: `--until-decided` runs it in looks "
    "(the committed seeds first, then two more per look for the comparisons still open, at most "
    "10), each look a part of its own, and stops each comparison once it is decided, "
    "equivalent within its margin or at the cap; studies run one after another with one "
    "`--out` share their baseline runs ([ablations/README.md](../ablations/README.md)):",
    "",
    "```",
    "python -m ablations run init --budget quick --envs BipedalWalker-v3 --steps 150000 \\",
    "    --cpus-per-trial 0.66 --until-decided --reuse reports --out results/sequential",
    "python -m analysis report results/sequential/init --out reports/init",
    "```",
]
