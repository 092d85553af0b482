"""Run reuse: a study takes a finished trial from earlier results instead of running it again.

``python -m ablations run STUDY ... --reuse DIR ...`` looks in exported study folders (what
``run`` or ``merge`` wrote: ``meta.json``, ``tidy.csv``, ``episodes.csv``; a committed report
folder or one of its ``parts/`` qualifies; a folder holding such folders is searched below)
for a finished trial that is the same run as one the plan needs:

- the same resolved config: every ``TD3Config`` field (env and seed included) except the
  step and episode budget and the runtime fields (device, torch threads). A field the source
  does not record (added to the config after it ran) counts as its default: defaults never
  change behaviour, which the reproducibility test over the committed studies guards.
- a budget at least as long: the same steps and episodes, or, for a plan trial limited by
  steps alone and evaluated on those steps, a longer run. A longer run contributes its
  evaluations and episodes up to the needed step: the loop is seeded and nothing in it reads
  the budget before it ends, so that prefix is the shorter run.

The source's configs are read from its ``configs.json`` (written by every export since run
reuse exists) or, for older folders, rebuilt from its ``meta.json`` (study, budget, steps,
overrides) with today's study definitions.

A reused trial keeps its source's trial id and its rows: in the new tables only the columns
that name the study, variant and factors change. ``meta.json`` lists every reused trial with
its source folder, trial id, steps, commit and machine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ablations import export
from ablations.studies import RUNTIME_FIELDS, Plan, PlanError, Trial, plan, study_of
from algos.config import ConfigError, TD3Config
from algos.protocol import compare, refusal, run_protocol, study_protocols
from algos.schema import ID_COLUMNS, TIDY_DTYPES, newer_schema, run_name, split_trial_dirname

CONFIGS_FILE = export.CONFIGS_FILE
BUDGET_FIELDS = ("steps", "episodes")
# Columns of a tidy or episodes table that name a trial rather than measure it.
NAMING_COLUMNS = (*ID_COLUMNS, "warmup_steps", "trial_id", "status", "studies")


class ReuseError(PlanError):
    """A --reuse folder that cannot be read; the message is one line naming it."""


@dataclass
class Source:
    """One exported study folder."""

    path: Path
    meta: dict
    tidy: pd.DataFrame
    episodes: pd.DataFrame
    configs: dict[str, dict]  # trial key (variant/env/sSEED) -> its config, as recorded

    @property
    def is_merged(self) -> bool:
        return bool(self.meta.get("parts"))


@dataclass
class Candidate:
    """A finished trial of a source folder."""

    source: Source
    trial_id: str
    variant: str
    env: str
    seed: int
    config: dict  # normalised: every field, budget and runtime fields removed
    steps: int | None
    episodes: int | None
    last_step: int


@dataclass
class Reused:
    """A plan trial filled from a source trial."""

    key: str  # the plan's variant/env/sSEED
    candidate: Candidate
    needed_steps: int | None
    record: export.TrialRecord
    mismatches: list[str] = field(default_factory=list)  # reused with --allow-mismatch

    def provenance(self) -> dict[str, Any]:
        c = self.candidate
        machine = run_machine(c.source.meta, c.trial_id, run_name(c.variant, c.env, c.seed))
        extra = {"measured_differently": self.mismatches} if self.mismatches else {}
        first = origin(c.source.path, c.source.meta, c.trial_id,
                       run_name(c.variant, c.env, c.seed))
        if first is not None:
            extra["origin"] = first
        return {**extra,
            "trial": self.key,
            "source": str(c.source.path),
            "source_study": c.source.meta.get("study"),
            "source_variant": c.variant,
            "trial_id": c.trial_id,
            "source_steps": c.steps,
            "steps_used": self.needed_steps if self.needed_steps is not None else c.steps,
            "commit": machine.get("commit"),
            "machine": {k: v for k, v in machine.items() if k != "commit"},
        }


def run_machine(meta: dict, trial_id: str, run: str) -> dict:
    """The machine (with its commit) that trained one run of a study folder: the run's own
    entry where the folder reused it, else the part that trained it, else the folder's own.
    A folder joined from parts, or one that only reused, records its ``machine`` as one text
    per key over every source (``MODEL (sources); ...``), which names no single run's."""
    entry = _reuse_entry(meta, trial_id)
    if entry is not None:
        return {**(entry.get("machine") or {}), "commit": entry.get("commit")}
    part = _training_part(meta, run)
    if part is not None and part.get("machine"):
        return part["machine"]
    return meta.get("machine") or {}


def _reuse_entry(meta: dict, trial_id: str) -> dict | None:
    """The folder's ``reused`` entry of one trial: where it reused that run, if it did."""
    return next((r for r in meta.get("reused") or [] if str(r.get("trial_id")) == trial_id),
                None)


def _training_part(meta: dict, run: str) -> dict | None:
    """The part of a joined folder that trained ``run`` (a part that only reused trains none)."""
    return next((p for p in meta.get("parts") or []
                 if (p.get("trials") or 0) > (p.get("trials_reused") or 0)
                 and run in (p.get("runs") or [])), None)


def origin(path: str | Path, meta: dict, trial_id: str, run: str,
           seen: frozenset[Path] = frozenset()) -> dict | None:
    """Where the study folder at ``path`` had one of its runs from, when its own command did
    not train it: the ``origin`` its reuse entry records; else that entry's source, followed
    on while the folder is still there (a chain of reuse names the folder that trained the
    run, and the part of it that did); else the part of the folder that trained it. None for
    a run the folder's own command trained: the folder itself is where it came from.
    ``seen``: the folders already followed (a report rewritten from its own runs names
    itself as their source)."""
    entry = _reuse_entry(meta, trial_id)
    if entry is not None:
        if entry.get("origin"):
            return entry["origin"]
        source = {"source": entry.get("source"), "study": entry.get("source_study"),
                  "variant": entry.get("source_variant")}
        deeper = _origin_below(entry.get("source"), trial_id, run, entry.get("source_variant"),
                               seen | {Path(path).resolve()})
        return deeper or source
    part = _training_part(meta, run)
    if part is None:
        return None
    return {"source": str(path), "study": meta.get("study"), "variant": run.split("/")[0],
            "part": part.get("path"), "command": part.get("command"), "started": part.get("started")}


def _origin_below(path: str | None, trial_id: str, run: str, variant: str | None,
                  seen: frozenset[Path]) -> dict | None:
    """:func:`origin` in the folder a reuse entry names, when it can still be read."""
    folder = Path(path) if path else None
    if folder is not None and folder.resolve() in seen:
        return None
    try:
        meta = json.loads((folder / "meta.json").read_text()) if folder else None
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict):
        return None
    there = "/".join([variant or run.split("/")[0], *run.split("/")[1:]])
    return origin(folder, meta, trial_id, there, seen) or {
        "source": str(folder), "study": meta.get("study"), "variant": variant,
        "command": meta.get("command"), "started": meta.get("started")}


def normalise(config: dict) -> dict:
    """A config as compared for reuse: every TD3Config field (missing ones at their default),
    JSON-shaped, without the budget and runtime fields."""
    full = {**TD3Config().to_dict(), **config}
    try:
        cfg = TD3Config.from_dict(full).to_dict()
    except ConfigError:
        return {}  # a field unknown today: not provably the same run
    dropped = set(BUDGET_FIELDS) | set(RUNTIME_FIELDS)
    return json.loads(json.dumps({k: v for k, v in cfg.items() if k not in dropped},
                                 sort_keys=True))


# ---- reading sources ---------------------------------------------------------------------


def find_sources(dirs: list[str | Path]) -> list[Source]:
    """Every exported study folder in or below ``dirs``, each once, in the order given."""
    found: dict[Path, Source] = {}
    for d in dirs:
        path = Path(d)
        if not path.is_dir():
            raise ReuseError(f"--reuse folder {d} does not exist")
        candidates = [path] if _is_study_folder(path) else sorted(
            m.parent for m in path.rglob("meta.json") if _is_study_folder(m.parent))
        if not candidates:
            raise ReuseError(f"--reuse folder {d} holds no exported study folder (meta.json, "
                             "tidy.csv and episodes.csv)")
        for folder in candidates:
            if folder.resolve() not in found:
                found[folder.resolve()] = read_source(folder)
    return list(found.values())


def _is_study_folder(path: Path) -> bool:
    return all((path / name).is_file() for name in ("meta.json", "tidy.csv", "episodes.csv"))


def read_source(path: Path) -> Source:
    try:
        meta = json.loads((path / "meta.json").read_text())
    except ValueError as exc:
        raise ReuseError(f"--reuse folder {path}: meta.json is not valid JSON ({exc})") from None
    if problem := newer_schema(meta):
        raise ReuseError(f"--reuse folder {path}: {problem}")
    if "study" not in meta:
        raise ReuseError(f"--reuse folder {path}: meta.json has no 'study' (expected the "
                         "meta.json of python -m ablations run or merge)")
    configs_path = path / CONFIGS_FILE
    configs = json.loads(configs_path.read_text()) if configs_path.is_file() else {}
    return Source(path, meta, pd.read_csv(path / "tidy.csv", dtype=TIDY_DTYPES),
                  pd.read_csv(path / "episodes.csv"), configs)


def rebuilt_config(meta: dict, variant: str, env: str, seed: int) -> dict | None:
    """A trial's config from its folder's meta.json and today's study definitions, or the
    one it records (for folders exported before configs.json); None if they cannot rebuild it."""
    steps = (meta.get("steps_by_env") or {}).get(env, meta.get("steps"))
    if isinstance(steps, dict):
        steps = steps.get(env)
    try:
        p = plan(study_of(meta), meta["budget"], envs=[env], seeds=[int(seed)],
                 steps=steps, variants=[variant], overrides=meta.get("overrides") or {},
                 check_envs=False)
    except (PlanError, ConfigError, KeyError, TypeError):
        return None
    cfg = p.trial_config(variant, env, int(seed))
    if cfg.episodes != (meta.get("episodes_by_env") or {}).get(env, cfg.episodes):
        return None  # the folder's episode limit is not what its budget gives today
    return {k: v for k, v in cfg.to_dict().items() if k not in RUNTIME_FIELDS}


def candidates(sources: list[Source]) -> list[Candidate]:
    """The finished trials of ``sources`` whose config is known, each trial id once, from
    the folder that best knows where it ran: one that trained it before one that reused
    it (whose machine may be a text joined over its sources), then a part before a merged
    folder (the part names its commit)."""
    out: dict[str, Candidate] = {}
    rank: dict[str, tuple[bool, bool]] = {}
    for src in sources:
        if src.tidy.empty or "trial_id" not in src.tidy.columns:
            continue
        reused_here = {str(r.get("trial_id")) for r in src.meta.get("reused") or []}
        for trial_id, rows in src.tidy.groupby("trial_id", sort=False):
            trial_id = str(trial_id)
            here = (trial_id in reused_here, src.is_merged)
            if trial_id in rank and rank[trial_id] <= here:
                continue
            if "status" not in rows or set(rows["status"]) != {"finished"}:
                continue
            variant, env, seed = (rows[c].iloc[0] for c in ("variant", "env", "seed"))
            key = run_name(variant, env, int(seed))
            recorded = src.configs.get(key)
            config = recorded if recorded is not None else rebuilt_config(
                src.meta, variant, env, int(seed))
            if config is None:
                continue
            compared = normalise(config)
            if not compared:
                continue
            out[trial_id] = Candidate(src, trial_id, str(variant), str(env), int(seed), compared,
                                      config.get("steps"), config.get("episodes"),
                                      int(rows["step"].max()))
            rank[trial_id] = here
    return list(out.values())


# ---- matching -------------------------------------------------------------------------------


def covers(c: Candidate, needed: TD3Config) -> bool:
    """Whether candidate ``c`` (same config) ran at least ``needed``'s budget."""
    if (c.steps, c.episodes) == (needed.steps, needed.episodes):
        return c.last_step >= 0
    # A prefix of a longer run: only a step-limited plan trial whose last evaluation falls
    # on its last step (else the shorter run ends with an evaluation the longer one lacks).
    if needed.steps is None or needed.episodes is not None or needed.target_return is not None:
        return False
    if needed.steps % needed.eval_every != 0:
        return False
    return c.last_step >= needed.steps


def own_trial_ids(experiment: Path) -> set[str]:
    """The trial ids of an experiment's run folders (``runs/<name>_<id>_<index>``; none
    before it starts)."""
    runs = experiment / "runs"  # ablations.tune.RUNS_SUBDIR (not imported: a slow module)
    if not runs.is_dir():
        return set()
    return {split_trial_dirname(d.name)[1] for d in runs.iterdir() if d.is_dir()}


def match(p: Plan, sources: list[Source], skip: set[str] = frozenset()) -> dict[str, Candidate]:
    """Plan trial key -> the source trial it reuses: the same config; the exact budget
    first, then a trial of the plan's own study, then the shortest longer run. Trial ids in
    ``skip`` are never reused."""
    pool = [c for c in candidates(sources) if c.trial_id not in skip]
    chosen: dict[str, Candidate] = {}
    for t in p.trials:
        wanted = normalise(t.config.to_dict())
        fits = [c for c in pool if c.config == wanted and covers(c, t.config)]
        if fits:
            budget = (t.config.steps, t.config.episodes)
            chosen[run_name(t.variant, t.env, t.seed)] = min(fits, key=lambda c: (
                (c.steps, c.episodes) != budget, c.source.meta.get("study") != p.study.name,
                c.last_step))
    return chosen


def measured_differently(c: Candidate, trial: Trial) -> list[str]:
    """How the source's meta.json says its runs on the trial's env were measured, where
    that differs from the trial's settings (``algos.protocol``). Empty for a configs.json
    config; a config rebuilt from meta.json with today's budgets can differ: e.g. a smoke
    run on Pendulum-v1 from before the cap stopped lengthening its episodes ran 500 steps."""
    theirs = study_protocols(c.source.meta, [trial.env])
    found, _ = compare(f"{c.source.path}", theirs, "this plan", {trial.env: run_protocol(trial.config)})
    return found


def reuse(p: Plan, dirs: list[str | Path] | None, exclude: str | Path | None = None,
          allow_mismatch: bool = False) -> list[Reused]:
    """The plan's trials found finished in ``dirs``, with their rows as this plan's.
    ``exclude``: the run's own study folder, never a source (a resumed run would else
    take its own finished trials for earlier results), nor are its trials anywhere else
    (a copy kept by ``python -m ablations keep``): the resumed experiment has them. A trial
    measured differently from the plan's (:func:`measured_differently`) is refused in one
    line unless ``allow_mismatch``; then it is reused and meta.json says so."""
    if not dirs:
        return []
    sources = find_sources(list(dirs))
    own: set[str] = set()
    if exclude is not None:
        sources = [s for s in sources if s.path.resolve() != Path(exclude).resolve()]
        own = own_trial_ids(Path(exclude))
    chosen = match(p, sources, skip=own)
    out = []
    for t in p.trials:
        key = run_name(t.variant, t.env, t.seed)
        c = chosen.get(key)
        if c is None:
            continue
        mismatches = measured_differently(c, t)
        if mismatches and not allow_mismatch:
            raise ReuseError(f"cannot reuse {key} from {c.source.path}: "
                             + refusal(mismatches).replace("compares them", "reuses it"))
        exact = (c.steps, c.episodes) == (t.config.steps, t.config.episodes)
        limit = None if exact else t.config.steps
        out.append(Reused(key, c, limit, _record(c, t.variant, limit), mismatches))
    return out


def _record(c: Candidate, variant: str, limit: int | None) -> export.TrialRecord:
    """The candidate's rows (up to ``limit`` steps) as a trial of the new plan."""
    naming = set(NAMING_COLUMNS) | set(c.source.meta.get("factors") or [])

    def rows(table: pd.DataFrame) -> pd.DataFrame:
        df = table[table["trial_id"].astype(str) == c.trial_id]
        if limit is not None:
            df = df[df["step"] <= limit]
        return df[[col for col in df.columns if col not in naming]].reset_index(drop=True)

    return export.TrialRecord(
        trial_id=c.trial_id, variant=variant, env=c.env, seed=c.seed, status="finished",
        error_line="", path=f"reused from {c.source.path}", progress=rows(c.source.tidy),
        episodes=rows(c.source.episodes),
        machine=run_machine(c.source.meta, c.trial_id, run_name(c.variant, c.env, c.seed)))
