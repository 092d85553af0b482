"""The Setup section of every report: what made the data (meta.json's command, budget,
machine and timings) and what the data hold, with what a meta.json leaves implicit (the
episode budget of a study run on steps alone; the replay settings, made for the walkers,
that apply on every env: :mod:`algos.env_settings`). A study merged from parts adds a table
of its parts and, when it reused earlier runs, where each run ran."""

from __future__ import annotations

import json
import re
from collections.abc import Callable

import pandas as pd

from algos.env_settings import REPLAY_SETTINGS, replay_defaults, replay_text, walker_note
from algos.schema import RUN_KEYS, run_name

from ..numbers import machines
from ..numbers.load import Study
from ..numbers.scores import TRAIN_WINDOW, run_times
from . import markdown as md

IMPORTED = "external:"  # how an importer's meta.json begins its budget


def _meta_field(meta: dict, key: str, render: Callable = str) -> str:
    """meta.json's ``key`` rendered, or "unknown" when it is absent or empty."""
    value = meta.get(key)
    return "unknown" if value is None or value == "" else render(value)


def _seed_list(seeds: list) -> str:
    return ", ".join(map(str, seeds)) + f" ({len(seeds)})"


def _episodes_cell(meta: dict) -> str:
    """The Episodes row: the budget, or "none" when the study ran on a step budget alone
    (meta.json records episodes null), "unknown" only when meta.json does not say."""
    if "episodes" not in meta or meta.get("episodes") == "":
        return "unknown"
    if meta["episodes"] is None:
        return "none: the runs had a step budget alone"
    return md.per_env(md.steps)(meta["episodes"])


def _replay_rows(meta: dict, envs: list[str]) -> list[list[str]]:
    """The replay settings the study's runs had: the defaults, with its --set overrides, and
    the factors among them named as set by arm; on an env that is no walker, whose settings
    they are. None for imported runs (not this harness's replay)."""
    if not meta or str(meta.get("budget", "")).startswith(IMPORTED):
        return []
    settings = {**replay_defaults(), **{k: v for k, v in (meta.get("overrides") or {}).items()
                                       if k in REPLAY_SETTINGS}}
    varying = [k for k in REPLAY_SETTINGS if k in (meta.get("factors") or [])]
    notes = [note for env in envs
             if (note := walker_note(env, {**settings, **dict.fromkeys(varying, True)}))]
    return [["Replay", replay_text(settings, varying) + "".join(f". {n}" for n in notes)]]


def setup_section(study: Study, baseline: str) -> str:
    """Every report's Setup: its variants, envs and seeds, the budget and command that made
    them, the target that stops a run and the evaluations (where meta.json has them), the
    machine, the timings, the data and the parts it was run in."""
    meta = study.meta or {}
    tidy = study.tidy
    overrides = meta.get("overrides") or {}
    evaluation = meta.get("eval") if isinstance(meta.get("eval"), dict) else {}
    target = overrides.get("target_return")
    variants = [f"{v} (baseline)" if v == baseline and tidy["variant"].nunique() > 1 else v
                for v in pd.unique(tidy["variant"])]
    episodes = ("none (no episodes.csv)" if study.episodes is None
                else f"{len(study.episodes):,}")
    rows = [
        ["Study", f"`{tidy['study'].iloc[0]}`"],
        ["Budget", _meta_field(meta, "budget")],
        ["Seeds (meta.json)", _meta_field(meta, "seeds", _seed_list)],
        ["Seeds (in the data)", _seed_list(sorted(int(s) for s in tidy["seed"].unique()))],
        ["Steps", _meta_field(meta, "steps", md.per_env(md.steps))],
        ["Episodes", _episodes_cell(meta)],
        *_time_limit_rows(meta, list(pd.unique(tidy["env"]))),
        *_replay_rows(meta, list(pd.unique(tidy["env"]))),
        ["Envs", ", ".join(pd.unique(tidy["env"]))],
        ["Variants", ", ".join(variants)],
        ["Factors", _meta_field(meta, "factors", lambda f: ", ".join(f) if f else "none")],
        *([["Target return (stops a run)", f"{float(target):g}, the mean of the last "
            f"{int(overrides.get('target_window') or TRAIN_WINDOW)} training episodes"]]
          if target is not None else []),
        *([["Overrides", ", ".join(f"{k}={v}" for k, v in overrides.items())]]
          if overrides else []),
        *([["Evaluation", f"every {int(evaluation['every']):,} steps" + (
            f", {int(evaluation['episodes'])} episodes each" if evaluation.get("episodes")
            else "")]] if evaluation.get("every") else []),
        ["Machine", machine_text(meta, tidy)],
        ["Command (that made the data)", _meta_field(meta, "command", lambda c: f"`{c}`")],
        ["Started", _meta_field(meta, "started")],
        ["Finished", _meta_field(meta, "finished")],
        ["Wall time" + (" (sum over the parts)" if meta.get("parts") else ""),
         _meta_field(meta, "wall_time_s", lambda s: f"{float(s):,.0f} s")],
        *_run_time_rows(study),
        ["Data", f"{tidy.groupby(['variant', 'env', 'seed']).ngroups} runs, {len(tidy):,} "
         f"evaluations, steps {tidy['step'].min():,} to {tidy['step'].max():,}; training "
         f"episodes: {episodes}"],
    ]
    for entry in meta.get("external") or []:  # python -m analysis report --baseline-from
        made = "; ".join(f"`{x}`" if x == entry.get("command") else str(x)
                         for x in (entry.get("budget"), entry.get("command")) if x)
        rows.append(["Imported runs", f"{', '.join(entry['variants'])} on "
                     f"{', '.join(entry['envs'])}, from `{entry['source']}`"
                     + (f" ({made})" if made else "")])
    if study.meta is None:
        rows = [["meta.json", "absent: setup fields are unknown"], *rows]
    return "## Setup\n\n" + md.table(["field", "value"], rows) + _parts_table(meta, tidy)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:,.0f} s"
    return f"{seconds / 60:,.0f} min" if seconds < 3600 else f"{seconds / 3600:,.1f} h"


def _runs(n: int) -> str:
    return f"{n} run" + ("" if n == 1 else "s")


def _run_time_rows(study: Study) -> list[list[str]]:
    """Each run's own training and evaluation time (its last ``wall_time_s``), summed: the
    compute behind the data, which the wall time of the parts misses for reused runs (a
    look or part that only reused runs took 0 s). Split into the runs this study trained
    (its parts, or an earlier run of it whose runs it reused), those reused from earlier
    results and those imported, where it has either."""
    meta = study.meta or {}
    per_run = run_times(study.tidy)
    known = {run_name(v, e, int(s)): t for (v, e, s), t in per_run.items() if not md.missing(t)}
    if not known:
        return []
    reused = {r["trial"] for r in meta.get("reused") or [] if not _trained_here(r, meta)}
    imported = {run for run in known for entry in meta.get("external") or []
                if run.split("/")[0] in entry.get("variants", [])
                and run.split("/")[1] in entry.get("envs", [])}
    groups = {name: [] for name in ("trained by this study", "reused from earlier results",
                                    "imported")}
    for run, t in known.items():
        groups["reused from earlier results" if run in reused else "imported" if run in imported
               else "trained by this study"].append(t)
    total = sum(known.values())
    text = (f"{_duration(total)} over {_runs(len(known))} ({_duration(total / len(known))} per "
            "run; each run's own training and evaluation time, `wall_time_s`)")
    if len([g for g in groups.values() if g]) > 1 or not groups["trained by this study"]:
        text += "; " + "; ".join(f"{name}: {_runs(len(times))}, {_duration(sum(times))}"
                                 for name, times in groups.items() if times)
    unknown = len(per_run) - len(known)
    if unknown:
        text += f"; unknown for {_runs(unknown)}"
    return [["Run time (summed over runs)", text]]


def _time_limit_rows(meta: dict, envs: list[str]) -> list[list[str]]:
    """The episodes' time limit where the budget (or an override) set one, next to each
    env's own: what a cap shortened, and what a limit lengthened. None where every env ran
    with its own limit (meta.json's ``eval.max_episode_steps`` null)."""
    from algos.config import env_time_limit

    evaluation = meta.get("eval") if isinstance(meta.get("eval"), dict) else {}
    limit = evaluation.get("max_episode_steps")
    if limit is None:
        return []
    by_env = limit if isinstance(limit, dict) else {env: limit for env in envs}
    parts = []
    for env in envs:
        used, own = by_env.get(env), env_time_limit(env)
        if used is None:
            parts.append(f"{env}: its own" + ("" if own is None else f", {own:,} steps"))
        elif own is None or used == own:
            parts.append(f"{env}: {used:,} steps" + (" (its own)" if used == own else ""))
        else:
            how = "capped from" if used < own else "longer than"
            parts.append(f"{env}: {used:,} steps ({how} its own {own:,})")
    return [["Episode time limit (training and evaluation)", "; ".join(parts)]]


def machine_text(meta: dict, tidy: pd.DataFrame) -> str:
    """Where the runs ran: each per-run machine column, its values counted over the runs,
    then meta.json's other machine fields that hold one value (a folder joined from parts
    records some as ``VALUE (sources); ...``: those are left to meta.json)."""
    machine = meta.get("machine") if isinstance(meta.get("machine"), dict) else {}
    own = machines.recorded(tidy)
    fields = [f"{k}: {machines.counted(tidy, k)}" for k in own]
    fields += [f"{k}: {v}" for k, v in machine.items() if k not in own
               and not re.search(r" \([^()]*\)(;|$)", str(v))]
    return "; ".join(fields) or "unknown"


def _parts_table(meta: dict, tidy: pd.DataFrame) -> str:
    """A study merged from parts (``python -m ablations merge``): the command, commit and
    timings of each part, so every run can be traced to the command that made it."""
    parts = meta.get("parts") or []
    if not parts:
        return ""
    def trials(p: dict) -> str:
        n = p.get("trials", "unknown")
        return f"{n} ({p['trials_reused']} reused)" if p.get("trials_reused") else str(n)

    def command(p: dict) -> str:  # a look of a sequential study repeats the study's command
        return "the command above" if p.get("command") == meta.get("command") else f"`{p.get('command')}`"

    rows = [[f"`{p.get('path')}`", command(p),
             p.get("command_commit") or (p.get("machine") or {}).get("commit", "unknown"),
             p.get("started") or "unknown",
             "unknown" if p.get("wall_time_s") is None else f"{float(p['wall_time_s']):,.0f} s",
             trials(p)] for p in parts]
    return ("\n\nThe data were run in parts and joined by the command above; each part:\n\n"
            + md.table(["part", "command", "commit", "started", "wall time", "trials"], rows)
            + _where_runs_ran(meta, tidy))


def _where_runs_ran(meta: dict, tidy: pd.DataFrame) -> str:
    """For a study that reused earlier runs (``ablations run --reuse``): which runs its
    parts ran and which came from earlier results, with the commit and CPU of each. Runs
    repeat exactly on one machine, not across CPU models."""
    reused = meta.get("reused") or []
    if not reused:
        return ""
    taken = {r["trial"] for r in reused}
    rows = []
    for p in meta.get("parts") or []:
        ran = [t for t in p.get("runs") or [] if t not in taken]
        if ran:
            rows.append([_run_list(ran), f"run by part `{p.get('path')}`",
                         *_ran_on(tidy, ran)])
    groups: dict[tuple, list[dict]] = {}
    for r in reused:
        # runs an earlier run of this study trained: one row per part that trained them,
        # like the parts' own rows; others one per source variant
        variant = None if _trained_here(r, meta) else r.get("source_variant")
        where = {k: v for k, v in (r.get("origin") or {}).items() if k != "variant"}
        key = (r.get("source"), r.get("source_study"), variant,
               json.dumps(where, sort_keys=True), *_ran_on(tidy, [r["trial"]]))
        groups.setdefault(key, []).append(r)
    for (source, study, variant, *_), items in groups.items():
        ids = ", ".join(r["trial_id"] for r in items)
        steps = {r.get("source_steps") for r in items} - {None}
        used = {r.get("steps_used") for r in items} - {None}
        prefix = (f"; its first {md.steps(min(used))} steps" if used and steps
                  and min(used) < min(steps) else "")
        first = items[0].get("origin")
        how = (f"trained by this study's part `{first['part']}`{_of(first, source)}"
               f"{_made(first)}, reused from `{source}` (trials {ids}{prefix})"
               if variant is None else
               f"reused from `{source}` (study {study}, variant {variant}, trials "
               f"{ids}{prefix})" + _origin_words(first, source))
        rows.append([_run_list([r["trial"] for r in items]), how,
                     *_ran_on(tidy, [r["trial"] for r in items])])
    return ("\n\n" + md.text("where-runs-ran") + "\n\n"
            + md.table(["runs", "how", "commit", "CPU"], rows))


def _trained_here(entry: dict, meta: dict) -> bool:
    """A reused run that a part of this same study trained (an earlier run of its command,
    whose runs it took back from the report that holds them)."""
    first = entry.get("origin") or {}
    return bool(first.get("part")) and first.get("study") == meta.get("study")


def _of(first: dict, source: str) -> str:
    """`` of `FOLDER` `` where an origin's part is recorded in another folder than the source."""
    return "" if first.get("source") == source else f" of `{first.get('source')}`"


def _made(first: dict) -> str:
    """`` (started ..., command `...`)`` of an origin, as far as it records them."""
    made = [f"started {first['started']}" if first.get("started") else "",
            f"command `{first['command']}`" if first.get("command") else ""]
    return f" ({', '.join(x for x in made if x)})" if any(made) else ""


def _origin_words(first: dict | None, source: str) -> str:
    """Where a reused run's source had it from (meta.json ``reused[].origin``): another
    study's part that trained it, or the folder it was reused from before; empty when the
    source trained it itself."""
    if not first:
        return ""
    if first.get("part"):
        return (f"; trained by study {first.get('study')}'s part `{first['part']}`"
                f"{_of(first, source)}{_made(first)}")
    made = _made(first)
    return (f"; it had them from `{first.get('source')}` (study {first.get('study')}, variant "
            f"{first.get('variant')})" + (f", trained there{made}" if made else ""))


def _ran_on(tidy: pd.DataFrame, runs: list[str]) -> tuple[str, str]:
    """The commits and CPU models of ``runs`` (run names), from the tidy table's columns."""
    names = tidy[RUN_KEYS].apply(lambda r: run_name(r["variant"], r["env"], int(r["seed"])),
                                 axis=1)
    mine = tidy[names.isin(runs)]
    return tuple(", ".join(dict.fromkeys(machines.per_run(mine, k))) or "unknown"
                 for k in ("commit", "cpu"))


def _run_list(keys: list[str]) -> str:
    """``a/E/s0, a/E/s1, b/E/s0`` -> ``a s0, s1; b s0`` (one env) or with the env."""
    by: dict[str, list[str]] = {}
    envs = {k.split("/")[1] for k in keys if k.count("/") >= 2}
    for k in keys:
        variant, env, seed = k.rsplit("/", 2)
        label = variant if len(envs) <= 1 else f"{variant} on {env}"
        by.setdefault(label, []).append(seed)
    return "; ".join(f"{label} {', '.join(seeds)}" for label, seeds in by.items())
