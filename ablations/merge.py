"""One study folder from parts of a study run separately (``python -m ablations merge``).

A study on a small machine takes longer than one working session, so it can be run in
parts (by variant, env or seed, each with its own ``--out``) whose small exported folders
(tidy.csv, episodes.csv, trials.csv, meta.json) get committed. :func:`merge` checks that
the parts are of one experiment (same study, budget, overrides and run length per env, no
run twice, only the study's variants), then writes one study folder the analysis reads as
one study: the rows of every part in the study's order, and a meta.json whose ``parts``
say where each part came from (command, machine and commit, timings).
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ablations import export
from ablations.studies import PAPER_ENVS, PlanError, Study, study_of
from algos.protocol import compare, refusal, study_protocols
from algos.schema import RUN_KEYS, TIDY_DTYPES, StudyMeta, newer_schema, run_name

FILES = ("meta.json", "tidy.csv", "episodes.csv", "trials.csv")
META_KEYS = ("study", "budget", "envs", "variants", "seeds", "steps_by_env", "episodes_by_env")
PART_KEYS = ("command", "machine", "started", "finished", "wall_time_s", "trials",
             "trials_reused", "trial_status", "cluster", "resources_per_trial")


class MergeError(PlanError):
    """Parts that do not make one study; the message is one line naming the bad value."""


@dataclass
class Part:
    path: Path
    label: str  # the path as given, naming the part in messages and in meta.json
    meta: dict
    tidy: pd.DataFrame
    episodes: pd.DataFrame  # read as text: copied exactly
    trials: pd.DataFrame  # read as text: copied exactly
    configs: dict  # configs.json (each trial's config); {} for folders exported before it


def read_part(path: str | Path) -> Part:
    path = Path(path)
    label = str(path)
    if not path.is_dir():
        raise MergeError(f"part {label} does not exist (expected an exported study folder)")
    missing = [name for name in FILES if not (path / name).is_file()]
    if missing:
        inner = [d.name for d in sorted(path.iterdir()) if (d / "meta.json").is_file()]
        hint = f"; did you mean {path / inner[0]}?" if inner else ""
        raise MergeError(f"part {label} is not an exported study folder: no {missing[0]} "
                         f"(expected {', '.join(FILES)}){hint}")
    try:
        meta = json.loads((path / "meta.json").read_text())
    except ValueError as exc:
        raise MergeError(f"part {label}: meta.json is not valid JSON ({exc})") from None
    if problem := newer_schema(meta):
        raise MergeError(f"part {label}: {problem}")
    absent = [k for k in META_KEYS if k not in meta]
    if absent:
        raise MergeError(f"part {label}: meta.json has no {absent[0]!r} "
                         "(expected the meta.json of python -m ablations run)")
    text = {"dtype": str, "keep_default_na": False}
    configs_path = path / export.CONFIGS_FILE
    configs = json.loads(configs_path.read_text()) if configs_path.is_file() else {}
    return Part(path, label, meta, pd.read_csv(path / "tidy.csv", dtype=TIDY_DTYPES),
                pd.read_csv(path / "episodes.csv", **text), pd.read_csv(path / "trials.csv", **text),
                configs)


def check_parts(parts: list[Part]) -> None:
    """Raise :class:`MergeError` unless ``parts`` are parts of one experiment."""
    first = parts[0]
    try:
        study = study_of(first.meta)
    except PlanError as exc:
        raise MergeError(f"part {first.label}: {exc}") from None
    for p in parts:
        if p.meta.get("finished") is None:
            raise MergeError(f"part {p.label} did not finish (meta.json 'finished' is null: its "
                             "last session was killed); run its command again, then merge")
        for key in ("study", "budget", "overrides", "definition"):
            if p.meta.get(key) != first.meta.get(key):
                raise MergeError(f"part {p.label} has {key} {_show(p.meta.get(key))}, expected "
                                 f"{_show(first.meta.get(key))} (as part {first.label})")
        variants = [*p.meta["variants"], *p.trials.get("variant", []), *p.tidy.get("variant", [])]
        for variant in dict.fromkeys(variants):
            if variant not in study.variant_names:
                raise MergeError(f"part {p.label} has variant {variant!r}, not a variant of study "
                                 f"{study.name!r}; valid: {', '.join(study.variant_names)}")
    limits: dict[tuple[str, str], tuple[Any, Part]] = {}  # (env, key) -> (value, first part)
    for p in parts:
        for key, noun in (("steps_by_env", "steps"), ("episodes_by_env", "episodes")):
            for env, value in p.meta[key].items():
                seen, where = limits.setdefault((env, key), (value, p))
                if value != seen:
                    raise MergeError(f"part {p.label} runs {env} for {_show(value)} {noun}, "
                                     f"expected {_show(seen)} (as part {where.label}); the "
                                     "runs of one env must have the same length")
    owner: dict[tuple[str, str, str], Part] = {}
    for p in parts:
        for run in p.trials[["variant", "env", "seed"]].itertuples(index=False, name=None):
            other = owner.setdefault(run, p)
            if other is not p:
                raise MergeError(f"run {run_name(*run)} is in part {other.label} and "
                                 f"in part {p.label}; each (variant, env, seed) must come from "
                                 "one part")


def check_measured_alike(parts: list[Part], allow_mismatch: bool) -> list[str]:
    """The ways the parts measured the same env's runs differently (episode time limit,
    evaluation episodes, reward scale: ``algos.protocol``), each part against the first
    with that env; a MergeError naming both parts unless ``allow_mismatch``."""
    mismatches: list[str] = []
    first: dict[str, tuple[Part, dict]] = {}
    for p in parts:
        mine = study_protocols(p.meta, p.meta["envs"])
        for env, protocol in mine.items():
            other, theirs = first.setdefault(env, (p, protocol))
            if other is not p:
                found, _ = compare(f"part {other.label}", {env: theirs}, f"part {p.label}",
                                   {env: protocol})
                mismatches += found
    if mismatches and not allow_mismatch:
        raise MergeError(refusal(mismatches).replace("compares them", "merges them"))
    return mismatches


def add_missing_factors(part: Part, study: Study) -> None:
    """A part exported before its study gained a factor (e.g. ``failure_rule`` when
    failure-replay gained its notebook arm) gets that column from the study's definition,
    next to the factors before it, as a fresh export would have it."""
    for i, factor in enumerate(study.factors):
        levels = {v.name: v.levels[factor] for v in study.variants}
        as_text = {name: str(level) for name, level in levels.items()}  # episodes: read as text
        earlier = study.factors[:i]
        for df, values_of in ((part.tidy, levels), (part.episodes, as_text)):
            if factor in df.columns or "variant" not in df.columns:
                continue
            values = df["variant"].map(values_of)
            at = max((df.columns.get_loc(f) + 1 for f in earlier if f in df.columns),
                     default=len(df.columns))
            df.insert(at, factor, values)


def merge(paths: list[str | Path], out: str | Path, command: str,
          allow_mismatch: bool = False) -> tuple[Path, dict, int]:
    """Check the parts, then write their merged study folder to ``out``; return it, its
    meta.json and its number of tidy rows. Nothing is written when a check fails. Parts
    that measured an env's runs differently are refused unless ``allow_mismatch``; the
    merged meta.json's ``comparability`` then names each difference."""
    out = Path(out)
    parts = [read_part(p) for p in paths]
    for p in parts:
        if p.path.resolve() == out.resolve():
            raise MergeError(f"--out {out} is part {p.label}; merge into another folder")
    check_parts(parts)
    mismatches = check_measured_alike(parts, allow_mismatch)
    study = study_of(parts[0].meta)
    for p in parts:
        add_missing_factors(p, study)
    variants = [v for v in study.variant_names if any(v in p.meta["variants"] for p in parts)]
    seen_envs = list(dict.fromkeys(e for p in parts for e in p.meta["envs"]))
    envs = [e for e in PAPER_ENVS if e in seen_envs] + [e for e in seen_envs if e not in PAPER_ENVS]

    def ordered(frames: list[pd.DataFrame], last: list[str]) -> pd.DataFrame:
        df = pd.concat(frames, ignore_index=True)
        keys = pd.DataFrame({"v": df["variant"].map({v: i for i, v in enumerate(variants)}),
                             "e": df["env"].map({e: i for i, e in enumerate(envs)}),
                             **{c: pd.to_numeric(df[c]) for c in ["seed", *last]}})
        order = keys.sort_values(list(keys.columns), kind="mergesort").index
        return df.loc[order].reset_index(drop=True)

    tidy = ordered([p.tidy for p in parts], ["step"])
    episodes = ordered([p.episodes for p in parts], ["episode"])
    trials = ordered([p.trials for p in parts], [])
    meta = merged_meta(parts, variants, envs, command)
    if mismatches:
        meta["comparability"] = {"variants": variants, "mismatches": mismatches, "unknown": []}
    configs = {k: v for p in parts for k, v in p.configs.items()}
    export.write_tables(out, tidy, episodes, trials, meta, configs)
    return out, meta, len(tidy)


def merged_meta(parts: list[Part], variants: list[str], envs: list[str],
                command: str) -> StudyMeta:
    first = parts[0].meta
    steps = {e: next(p.meta["steps_by_env"][e] for p in parts if e in p.meta["steps_by_env"])
             for e in envs}
    episodes = {e: next(p.meta["episodes_by_env"][e] for p in parts
                        if e in p.meta["episodes_by_env"]) for e in envs}
    times = {k: [p.meta[k] for p in parts if p.meta.get(k)] for k in ("started", "finished")}
    machines = run_machines(parts)
    keys = list(dict.fromkeys(k for _, m in machines for k in m))

    def each(key: str) -> Any:
        return export.common_or_each([(p.label, p.meta.get(key)) for p in parts])

    return {
        "study": first["study"],
        "budget": first["budget"],
        "seeds": sorted({int(s) for p in parts for s in p.meta["seeds"]}),
        "steps": export.one_or_by_env(steps),
        "episodes": export.one_or_by_env(episodes),
        "steps_by_env": steps,
        "episodes_by_env": episodes,
        "envs": envs,
        "variants": variants,
        "baseline": variants[0],
        "factors": list(study_of(first).factors),
        "command": command,
        # per key: the value every part shares, else each part's, e.g. for the commit
        "machine": {k: export.common_or_each([(label, m.get(k)) for label, m in machines])
                    for k in keys},
        "started": min(times["started"], key=_dt.datetime.fromisoformat, default=None),
        "finished": max(times["finished"], key=_dt.datetime.fromisoformat, default=None),
        "wall_time_s": round(sum(p.meta.get("wall_time_s") or 0 for p in parts), 1),
        "trials": sum(p.meta.get("trials") or 0 for p in parts),
        "trial_status": {s: sum((p.meta.get("trial_status") or {}).get(s, 0) for p in parts)
                         for s in ("finished", "error", "unfinished")},
        "errored": [e for p in parts for e in p.meta.get("errored") or []],
        "warmup_note": each("warmup_note"),
        "eval": each("eval"),
        "checkpoint_every": each("checkpoint_every"),
        "overrides": first.get("overrides") or {},
        "trials_run": sum((p.meta.get("trials") or 0) - (p.meta.get("trials_reused") or 0)
                          for p in parts),
        "trials_reused": sum(p.meta.get("trials_reused") or 0 for p in parts),
        # each trial a part took from earlier results, with its source, commit and machine
        "reused": [{**r, "part": p.label} for p in parts for r in p.meta.get("reused") or []],
        "parts": [{"path": p.label, **{k: p.meta.get(k) for k in PART_KEYS},
                   # the commit(s) the part's command ran at; for a part that only reused
                   # runs, its machine names the commits of those runs instead
                   "command_commit": export.common_or_each(
                       [(f"session {i}", x.get("commit"))
                        for i, x in enumerate(p.meta.get("sessions") or [], 1)])
                   or (p.meta.get("machine") or {}).get("commit"),
                   "runs": [run_name(*r) for r in p.trials[RUN_KEYS].itertuples(index=False)]}
                  for p in parts],
        **({"definition": first["definition"]} if first.get("definition") else {}),
    }


def run_machines(parts: list[Part]) -> list[tuple[str, dict]]:
    """Where the runs ran: each part that ran trials (its machine and commit) and each source
    its parts reused trials from (the source's machine and commit), labelled so."""
    out: dict[str, dict] = {}
    for p in parts:
        ran = (p.meta.get("trials") or 0) - (p.meta.get("trials_reused") or 0)
        if ran > 0 or not p.meta.get("reused"):
            out.setdefault(p.label, p.meta.get("machine") or {})
        for r in p.meta.get("reused") or []:
            out.setdefault(f"reused from {r['source']}",
                           {**(r.get("machine") or {}), "commit": r.get("commit")})
    return list(out.items())


def _show(value: Any) -> str:
    return repr(value) if isinstance(value, str) else json.dumps(value)
