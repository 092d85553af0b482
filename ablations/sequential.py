"""``python -m ablations run STUDY ... --until-decided``: a group-sequential study.

The study runs in looks, each an ordinary part (a Tune experiment, exported like any
``run``), and stops each comparison as soon as :mod:`analysis.numbers.sequential` decides it::

    OUT/<study>/                     the looks so far, joined (``merge``), with meta.json's
                                     ``sequential``: the design, each look, each decision
        looks/design.json            the design and grid of this study (checked on resume)
        looks/<k>/<study>/           look k: a part like any ``run --out OUT/<study>/looks/<k>``

Look 1 is the study's runs at ``--seeds`` (the budget's by default), taken from ``--reuse``
where they exist (the committed parts: nothing runs). Each later look runs
``--seeds-per-look`` more seeds of every arm whose comparison is still open, and of the
baseline while any is, up to ``--max-seeds``. Every look first reuses what already exists:
in the ``--reuse`` folders and anywhere below ``OUT``, so studies that share ``OUT`` share
their runs; the td3-fork-bc baseline seeds one study runs, the next one reuses.

Re-running the same command resumes: a finished look is read back, a look in progress
resumes its Tune experiment (a run another study finished since is not taken from it: the
experiment keeps the trials it holds), the looks after it follow from the data.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ablations import export
from ablations.merge import merge
from ablations.reuse import Reused, reuse
from ablations.storage import read_identity, storage_root
from ablations.studies import Plan, PlanError, Study, plan
from algos.schema import TIDY_DTYPES, run_name
from analysis.numbers import sequential_study as study_looks
from analysis.numbers.load import validate_tidy
from analysis.numbers.scores import score_runs
from analysis.numbers.sequential import Design, next_counts

LOOKS = "looks"
DESIGN_FILE = "design.json"
STUDY_FILES = ("meta.json", "tidy.csv", "episodes.csv")


class SequentialError(PlanError):
    """A sequential study that cannot go on; the message is one line."""


class LookStopped(Exception):
    """A look's Tune part ended without finishing every trial (its exit status)."""

    def __init__(self, exit_code: int):
        super().__init__(exit_code)
        self.exit_code = exit_code


@dataclass(frozen=True)
class Request:
    """What the command asks for: the study's grid, the design and where things go."""

    study: str
    budget: str
    envs: tuple[str, ...] | None
    seeds: int | None  # look 1: seeds 0..N-1 (None: the budget's)
    steps: int | None
    variants: tuple[str, ...] | None
    overrides: dict
    design: Design
    out: Path
    reuse: tuple[str, ...] = ()
    storage: str | None = None
    command: str = ""
    runner_options: dict = field(default_factory=dict)  # cpus_per_trial, device, ...
    threshold: float | None = None  # the solved return (None: the envs' registered one)
    allow_mismatch: bool = False  # reuse runs measured differently (see ablations.reuse)
    until_look: int | None = None  # stop this command after that look (the study goes on)
    spec: Study | None = None  # a user's study (--vary, a study file); None: built-in ``study``

    @property
    def study_dir(self) -> Path:
        return self.out / self.study

    def look_out(self, k: int) -> Path:
        return self.study_dir / LOOKS / str(k)

    def part(self, k: int) -> Path:
        return self.look_out(k) / self.study

    def look_storage(self, k: int) -> str | None:
        if self.storage is None:
            return None
        return f"{self.storage.rstrip('/')}/{self.study}/{LOOKS}/{k}"


# ---- the plans of the looks --------------------------------------------------------------------


def first_plan(req: Request) -> Plan:
    """Look 1's plan, validated (PlanError/ConfigError on bad input, before anything runs)."""
    p = plan(req.spec or req.study, req.budget, envs=req.envs, seeds=req.seeds, steps=req.steps,
             variants=req.variants, overrides=req.overrides)
    baseline = p.study.variant_names[0]
    if p.variants[0] != baseline:
        raise SequentialError(f"--until-decided compares every arm with the baseline "
                              f"{baseline!r}: keep it in --variants")
    if len(p.seeds) > req.design.max_seeds:
        raise SequentialError(f"look 1 has {len(p.seeds)} seeds, more than --max-seeds "
                              f"{req.design.max_seeds}")
    if not comparisons(p, baseline):
        raise SequentialError(f"study {p.study.name!r} with variants {', '.join(p.variants)} "
                              "has no arm to compare with its baseline")
    return p


def comparisons(p: Plan, baseline: str) -> list:
    """The comparisons the design decides: the study's claims (a built-in study's, or those
    a user's definition records), else each arm on final return."""
    return study_looks.comparisons(p.study.name, p.variants, p.envs, baseline,
                                   p.study.definition)


def solved_threshold(req: Request, p: Plan) -> float:
    """The return that counts as solved, for steps to it and the fraction after: ``--threshold``,
    else the one Gymnasium registers for the study's envs (300 for the walkers)."""
    if req.threshold is not None:
        return float(req.threshold)
    from analysis.numbers.study_analysis import default_threshold

    found = default_threshold(list(p.envs))
    if found is None:
        raise SequentialError(f"no solved threshold for the threshold scores: Gymnasium "
                              f"registers none common to {', '.join(p.envs)}; give --threshold, "
                              "the return that counts as solved")
    return found


def next_plan(req: Request, seeds: dict[str, list[int]], grow: dict[str, int]) -> Plan:
    """The next look: each variant in ``grow`` gets the seeds after its largest so far,
    up to ``grow[variant]`` seeds in all."""
    new = {v: list(range(max(seeds[v]) + 1, max(seeds[v]) + 1 + n - len(seeds[v])))
           for v, n in grow.items()}
    union = sorted({s for ss in new.values() for s in ss})
    p = plan(req.spec or req.study, req.budget, envs=req.envs, seeds=union, steps=req.steps,
             variants=list(grow), overrides=req.overrides, check_envs=False)
    unwanted = {run_name(t.variant, t.env, t.seed) for t in p.trials if t.seed not in new[t.variant]}
    return p.without(unwanted)


def seeds_in(tidy: pd.DataFrame) -> dict[str, list[int]]:
    """The seeds of each variant with a finished run, on every env of the table."""
    done = tidy[tidy["status"] == "finished"] if "status" in tidy else tidy
    envs = done["env"].nunique()
    per = done.groupby(["variant", "seed"])["env"].nunique()
    out: dict[str, list[int]] = {}
    for (variant, seed), n_envs in per.items():
        if n_envs == envs:
            out.setdefault(str(variant), []).append(int(seed))
    return {v: sorted(s) for v, s in out.items()}


# ---- one look ---------------------------------------------------------------------------------


def _finished(part: Path) -> bool:
    try:
        meta = json.loads((part / "meta.json").read_text())
    except (OSError, ValueError):
        return False
    status = meta.get("trial_status") or {}
    return (meta.get("finished") is not None and (part / "tidy.csv").is_file()
            and status.get("finished") == meta.get("trials"))


def _has_studies(root: Path) -> bool:
    return root.is_dir() and any(all((m.parent / f).is_file() for f in STUDY_FILES)
                                 for m in root.rglob("meta.json"))


def _reused(req: Request, k: int, p: Plan) -> list[Reused]:
    """The look's trials found finished elsewhere: in --reuse and below OUT, never in this
    look's own part. A look whose Tune experiment exists keeps running what it holds."""
    dirs = list(req.reuse) + ([str(req.out)] if _has_studies(req.out) else [])
    found = reuse(p, dirs, exclude=req.part(k), allow_mismatch=req.allow_mismatch) if dirs else []
    root = storage_root(req.look_out(k), req.look_storage(k))
    stored = read_identity(f"{root.rstrip('/')}/{req.study}")
    if stored is None:
        return found
    held = set(stored.get("configs") or {})
    return [r for r in found if r.key not in held]


def _describe(k: int, p: Plan, reused: list[Reused], echo: Callable[[str], None]) -> int:
    by_key = {r.key: r for r in reused}
    names = [run_name(t.variant, t.env, t.seed) for t in p.trials]
    to_run = [n for n in names if n not in by_key]
    echo(f"look {k}: {len(names)} runs; {len(reused)} reused, {len(to_run)} to run")
    for r in reused:
        c = r.candidate
        echo(f"  reuse {r.key} <- {c.source.path} ({c.variant}, trial {c.trial_id})")
    for n in to_run:
        echo(f"  run   {n}")
    return len(to_run)


def run_look(req: Request, k: int, p: Plan, runner: Callable | None, echo: Callable[[str], None],
             dry_run: bool) -> pd.DataFrame | None:
    """Look ``k``'s tidy table: read back if finished, else run (or resume) its part.
    A dry run prints what it would run and returns None at the first look that trains."""
    part = req.part(k)
    if _finished(part):
        echo(f"look {k}: finished ({part})")
        return pd.read_csv(part / "tidy.csv", dtype=TIDY_DTYPES)
    reused = _reused(req, k, p)
    to_run = _describe(k, p, reused, echo)
    if dry_run:
        if to_run:
            echo(f"(dry run: look {k} trains {to_run} run(s); the looks after it follow from "
                 "their results)")
            return None
        return export.tidy_table(p, export.sort_records([r.record for r in reused], p))
    if runner is None:
        from ablations.tune import run as runner  # imports Ray only when runs are due
    sys.stdout.flush()
    outcome = runner(p, out=req.look_out(k), storage=req.look_storage(k), reused=reused,
                     command=req.command, **req.runner_options)
    for message in outcome.messages:
        print(message, file=sys.stderr)
    if outcome.exit_code != 0:
        raise LookStopped(outcome.exit_code)
    return pd.read_csv(part / "tidy.csv", dtype=TIDY_DTYPES)


# ---- the study --------------------------------------------------------------------------------


def design_identity(req: Request, p: Plan) -> dict[str, Any]:
    """What a resumed study must share with the one stored: the grid, the design and the
    family of comparisons (its size sets every boundary)."""
    comps = comparisons(p, p.variants[0])
    return {"study": p.study.name, "budget": p.budget.name, "envs": list(p.envs),
            "steps": p.steps, "first_seeds": list(p.seeds), "variants": list(p.variants),
            "overrides": p.identity()["overrides"], **req.design.to_dict(),
            "comparisons": [c.name for c in comps], "threshold": solved_threshold(req, p)}


def check_design(req: Request, p: Plan, write: bool) -> None:
    """Refuse to resume a study folder that holds another design or grid (one line)."""
    path = req.study_dir / LOOKS / DESIGN_FILE
    wanted = design_identity(req, p)
    if path.is_file():
        stored = json.loads(path.read_text())
        diffs = [f"{key} {json.dumps(stored.get(key))} vs {json.dumps(wanted[key])}"
                 for key in wanted if stored.get(key) != wanted[key]]
        if diffs:
            raise SequentialError(f"{req.study_dir} holds a sequential study of another design "
                                  f"({diffs[0]}: stored vs asked); use another --out, or "
                                  "delete that folder to start over")
    elif write:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(wanted, indent=2) + "\n")


def scores_of(tidies: list[pd.DataFrame], threshold: float) -> pd.DataFrame:
    tidy, _ = validate_tidy(pd.concat(tidies, ignore_index=True), source="the looks' runs")
    return score_runs(tidy, k_final=study_looks.K_FINAL, threshold=threshold)


def write_study(req: Request, k: int, sequential: dict) -> None:
    """Join looks 1..k into OUT/<study> and record the looks in its meta.json."""
    _, meta, _ = merge([req.part(i) for i in range(1, k + 1)], req.study_dir, req.command,
                       allow_mismatch=req.allow_mismatch)
    export.write_meta(req.study_dir, {**meta, "sequential": sequential})


def run_until_decided(req: Request, runner: Callable | None = None,
                      echo: Callable[[str], None] = print, dry_run: bool = False) -> int:
    """Run (or resume, or with ``dry_run`` show) the study look by look until every
    comparison is decided, equivalent or at the cap. Returns the exit status."""
    p = first = first_plan(req)
    threshold = solved_threshold(req, p)
    baseline = p.variants[0]
    comps = comparisons(p, baseline)
    check_design(req, p, write=not dry_run)
    echo(f"group-sequential study {p.study.name}: "
         f"{study_looks.design_words(req.design, len(comps), len(first.seeds))}")
    tidies, looks, k = [], [], 1
    while True:
        try:
            tidy = run_look(req, k, p, runner, echo, dry_run)
        except LookStopped as stop:
            return stop.exit_code
        if tidy is None:
            return 0
        tidies.append(tidy)
        looks.append(seeds_in(pd.concat(tidies, ignore_index=True)))
        state = study_looks.replay(req.design, comps, scores_of(tidies, threshold), looks,
                                   baseline)
        for line in look_lines(state, k):
            echo(line)
        if not dry_run:
            parts = [f"{LOOKS}/{i}/{p.study.name}" for i in range(1, k + 1)]
            write_study(req, k, study_looks.record(req.design, state, looks, baseline,
                                                   len(first.seeds), parts, threshold))
        grow = next_counts(state, {v: len(s) for v, s in looks[-1].items()}, baseline)
        if not grow:
            echo(f"every comparison is closed after look {k}"
                 + ("" if dry_run else f"; the study is in {req.study_dir}"))
            return 0
        if req.until_look is not None and k >= req.until_look:
            echo(f"stopped after look {k}, as --until-look {req.until_look} asks: look {k + 1} "
                 f"would add seeds to {', '.join(grow)}; the same command without "
                 "--until-look goes on from here")
            return 0
        p, k = next_plan(req, looks[-1], grow), k + 1


def look_lines(state, k: int) -> list[str]:
    """One line per comparison tested at look ``k``."""
    lines = []
    for c in state.comparisons:
        x = next((h for h in state.history[c.name] if h.look == k), None)
        if x is None:
            continue
        lines.append(f"  {c.name}: {x.n} vs {x.n_baseline} runs, p={x.p:.4g} "
                     f"(boundary p <= {x.level:.3g}), interval [{x.interval[0]:.4g}, "
                     f"{x.interval[1]:.4g}]: {study_looks.verdict(state, c)}")
    return lines


# ---- the command line ----------------------------------------------------------------------------



def parse_margins(items: list[str] | None) -> dict[str, float]:
    """``--margin 50`` (final return and AUC, in return points) or ``--margin SCORE=VALUE``
    per score, onto the defaults."""
    from analysis.numbers.sequential import DEFAULT_MARGINS

    margins = dict(DEFAULT_MARGINS)
    for item in items or []:
        score, _, text = item.rpartition("=")
        scores = [score] if score else ["final_return", "auc"]
        if score and score not in DEFAULT_MARGINS:
            raise PlanError(f"unknown score {score!r} in --margin; valid: "
                            f"{', '.join(DEFAULT_MARGINS)}")
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not value > 0 or value == float("inf"):
            raise PlanError(f"bad --margin {item!r}: expected a number > 0, e.g. 50 or "
                            "steps_to_threshold=20000")
        margins.update(dict.fromkeys(scores, value))
    return margins


def request_from_args(args, overrides: dict, command: str) -> Request:
    """The Request of ``run ... --until-decided``; PlanError on bad input."""
    if args.seed_list is not None:
        raise PlanError("--until-decided takes --seeds N (the first look's seeds 0..N-1), "
                        "not --seed-list; later looks add seeds by themselves")
    max_seeds = args.max_seeds if args.max_seeds is not None else 10
    alpha = args.alpha if args.alpha is not None else 0.05
    if max_seeds < 2:
        raise PlanError(f"--max-seeds must be >= 2 (two runs per arm for a test), got {max_seeds}")
    if not 0 < alpha < 1:
        raise PlanError(f"--alpha must be in (0, 1), e.g. 0.05, got {alpha:g}")
    design = Design(alpha=alpha, spending=args.spending or "obf", max_seeds=max_seeds,
                    seeds_per_look=args.seeds_per_look or 2, margins=parse_margins(args.margin))
    options = {"cpus_per_trial": args.cpus_per_trial, "gpus_per_trial": args.gpus_per_trial,
               "max_concurrent": args.max_concurrent, "device": args.device,
               "max_failures": args.max_failures, "retry_errored": args.retry_errored}
    if args.until_look is not None and args.until_look < 1:
        raise PlanError(f"--until-look must be >= 1 (look 1 is the first), got {args.until_look}")
    if args.threshold is not None and not math.isfinite(args.threshold):
        raise PlanError(f"--threshold must be a finite return, got {args.threshold:g}")
    return Request(args.study, args.budget, tuple(args.envs) if args.envs else None, args.seeds,
                   args.steps, tuple(args.variants) if args.variants else None, overrides,
                   design, Path(args.out), tuple(args.reuse or ()), args.storage, command,
                   options, args.threshold, args.allow_mismatch, args.until_look,
                   getattr(args, "spec", None))
