"""The study's tidy tables, built from each trial's final logs.

- ``tidy.csv`` / ``tidy.parquet``: one row per evaluation per trial: ``study, variant, env,
  seed, step, episode, eval_return_mean, eval_return_std``, every factor of the study as its
  own column, ``warmup_steps`` (the warm-up that actually ran), ``trial_id``, ``status``
  (finished / error / unfinished), then the other ``progress.csv`` columns (and, for the
  ``all`` study, ``studies``: the studies a variant belongs to, ';'-separated);
- ``episodes.csv``: every training episode, with the same identifying columns;
- ``trials.csv``: one line per trial: status, last step, attempts, error, folder;
- ``meta.json``: the study, budget, grid, command line, machine and timings.

A trial's rows come from its run folder (``runs/<trial>/progress.csv``, written by
``algos.loop.train``, which restores it from the checkpoint on resume, so a restored trial
has neither lost nor duplicated rows) or, where that folder is not reachable (remote
storage), from the copies inside its latest Tune checkpoint. Rows are deduplicated by
(trial_id, step) keeping the last, as a safeguard.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ablations.studies import RUNTIME_FIELDS, Plan
from algos.schema import (
    EPISODE_COLUMNS,
    ID_COLUMNS,
    MACHINE_COLUMNS,
    TIDY_LEADING,
    StudyMeta,
    run_name,
    split_trial_dirname,
    versioned,
)

CONFIGS_FILE = "configs.json"  # each trial's resolved config (what run reuse compares)


@dataclass
class TrialRecord:
    """One trial as Tune left it, and its logs."""

    trial_id: str
    variant: str
    env: str
    seed: int
    status: str  # finished | error | unfinished
    error_line: str
    path: str  # the trial folder on the storage filesystem
    progress: pd.DataFrame | None
    episodes: pd.DataFrame | None
    attempts: int | None = None  # how often the trainable started (local storage only)
    restored_from: list | None = None  # the step each restart resumed from
    machine: dict | None = None  # where it ran, when not where this session runs (reused)

    @property
    def name(self) -> str:
        return run_name(self.variant, self.env, self.seed)

    @property
    def last_step(self) -> int | None:
        if self.progress is None or self.progress.empty:
            return None
        return int(self.progress["step"].max())


def error_line(error: BaseException | None) -> str:
    """The one line that says why a trial failed (not Ray's whole traceback)."""
    if error is None:
        return ""
    cause = getattr(error, "cause", None) or error
    text = str(cause).strip()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    name = type(cause).__name__
    if name in ("RayTaskError", "TuneError") and lines:
        # Ray's text ends with the original "ExceptionType: message" line.
        tail = [ln for ln in lines if ":" in ln and not ln.startswith(("File ", "Traceback"))]
        return tail[-1] if tail else lines[-1]
    first = lines[0] if lines else ""
    if name == "TrialDiverged":
        return first
    return f"{name}: {first}" if first else name


def _read_csv(fs, path: str) -> pd.DataFrame | None:
    import pyarrow.fs

    if fs.get_file_info(path).type != pyarrow.fs.FileType.File:
        return None
    with fs.open_input_stream(path) as f:
        data = f.read()
    if not data.strip():
        return None
    return pd.read_csv(io.BytesIO(data))


def _read_text(fs, path: str) -> str | None:
    import pyarrow.fs

    if fs.get_file_info(path).type != pyarrow.fs.FileType.File:
        return None
    with fs.open_input_stream(path) as f:
        return f.read().decode()


def records_from_grid(grid, plan: Plan, runs_root: str | None) -> list[TrialRecord]:
    """A :class:`TrialRecord` per trial of a Ray Tune ``ResultGrid``, in the plan's order.

    ``runs_root``: the local folder holding the trials' run folders (None: read the CSV
    copies in each trial's latest checkpoint)."""
    import pyarrow.fs

    local = pyarrow.fs.LocalFileSystem()
    analysis = getattr(grid, "_experiment_analysis", None)  # Tune's own trial statuses
    tune_status = {t.trial_id: t.status for t in getattr(analysis, "trials", None) or []}
    records = []
    for result in grid:
        cfg = (result.config or {}).get("run") or {}
        metrics = result.metrics or {}
        path = result.path
        trial_id = metrics.get("trial_id") or split_trial_dirname(Path(path).name)[1]
        state = tune_status.get(str(trial_id))
        run_dir = f"{runs_root}/{Path(path).name}" if runs_root else None
        # The run folder's actor.pt is written when the run ends: a trial finished before a
        # resume has it, while its restored last result (result.json) never says done.
        ended = run_dir is not None and Path(f"{run_dir}/actor.pt").is_file()
        if result.error is not None or state == "ERROR":
            status = "error"
        elif (metrics.get("done") or ended) and state in ("TERMINATED", None):
            # not TERMINATED alone: Tune also marks the trials it stopped on Ctrl-C so
            status = "finished"
        else:
            status = "unfinished"
        progress = episodes = attempts_text = None
        if run_dir is not None:
            progress = _read_csv(local, f"{run_dir}/progress.csv")
            episodes = _read_csv(local, f"{run_dir}/episodes.csv")
            attempts_text = _read_text(local, f"{run_dir}/attempts.jsonl")
        if progress is None and result.checkpoint is not None:
            ck = result.checkpoint
            progress = _read_csv(ck.filesystem, f"{ck.path}/progress.csv")
            episodes = _read_csv(ck.filesystem, f"{ck.path}/episodes.csv")
        attempts = restored = None
        if attempts_text is not None:
            lines = [json.loads(ln) for ln in attempts_text.splitlines() if ln.strip()]
            attempts = len(lines)
            restored = [ln.get("resumed_from_step") for ln in lines[1:]]
        records.append(TrialRecord(
            trial_id=str(trial_id), variant=str(cfg.get("variant")), env=str(cfg.get("env")),
            seed=int(cfg.get("seed", -1)), status=status, error_line=error_line(result.error),
            path=path, progress=progress, episodes=episodes, attempts=attempts,
            restored_from=restored))
    return sort_records(records, plan)


def plan_configs(plan: Plan) -> dict[str, dict]:
    """Each trial's config (runtime fields left out) by run name (:func:`algos.schema.run_name`)."""
    return {run_name(t.variant, t.env, t.seed):
            {k: v for k, v in t.config.to_dict().items() if k not in RUNTIME_FIELDS}
            for t in plan.trials}


def sort_records(records: list[TrialRecord], plan: Plan) -> list[TrialRecord]:
    v_order = {v: i for i, v in enumerate(plan.variants)}
    e_order = {e: i for i, e in enumerate(plan.envs)}
    return sorted(records, key=lambda r: (v_order.get(r.variant, len(v_order)),
                                          e_order.get(r.env, len(e_order)), r.seed))


def _identity(plan: Plan, r: TrialRecord) -> dict[str, Any]:
    levels = next((t.levels for t in plan.trials if (t.variant, t.env, t.seed)
                   == (r.variant, r.env, r.seed)), {})
    cols: dict[str, Any] = {"study": plan.study.name, "variant": r.variant, "env": r.env,
                            "seed": r.seed}
    for factor in plan.study.factors:
        cols[factor] = levels.get(factor)
    try:
        cols["warmup_steps"] = plan.trial_config(r.variant, r.env, r.seed).warmup
    except KeyError:
        cols["warmup_steps"] = None
    cols["trial_id"] = r.trial_id
    cols["status"] = r.status
    if plan.study.member_of:
        cols["studies"] = ";".join(plan.study.member_of.get(r.variant, ()))
    return cols


def tidy_table(plan: Plan, records: list[TrialRecord], machine: dict | None = None) -> pd.DataFrame:
    """One row per evaluation of every record; each run's machine (:data:`MACHINE_COLUMNS`)
    last: the record's own rows carry it (a reused run), else its ``machine``, else
    ``machine`` (this session's)."""
    frames = []
    for r in records:
        if r.progress is None or r.progress.empty:
            continue
        df = r.progress.drop_duplicates("step", keep="last").sort_values("step", kind="stable")
        where = r.machine or machine or {}
        df = df.assign(**{k: where.get(k) for k in MACHINE_COLUMNS if k not in df})
        ident = _identity(plan, r)
        head = {k: ident[k] for k in ID_COLUMNS}
        rest = {k: v for k, v in ident.items() if k not in ID_COLUMNS}
        lead = [c for c in TIDY_LEADING if c in df.columns]
        other = [c for c in df.columns if c not in lead]
        block = pd.DataFrame({k: [v] * len(df) for k, v in head.items()}, index=df.index)
        block = pd.concat([block, df[lead],
                           pd.DataFrame({k: [v] * len(df) for k, v in rest.items()},
                                        index=df.index),
                           df[other]], axis=1)
        frames.append(block)
    if not frames:
        return pd.DataFrame(columns=ID_COLUMNS + TIDY_LEADING + list(plan.study.factors)
                            + ["trial_id"])
    tidy = pd.concat(frames, ignore_index=True)
    tidy = tidy.drop_duplicates(["trial_id", "step"], keep="last").reset_index(drop=True)
    for col in ("seed", "step", "episode"):
        if col in tidy.columns:
            tidy[col] = tidy[col].astype("int64")
    return tidy


def episodes_table(plan: Plan, records: list[TrialRecord]) -> pd.DataFrame:
    frames = []
    for r in records:
        if r.episodes is None or r.episodes.empty:
            continue
        df = r.episodes.drop_duplicates("episode", keep="last")
        ident = _identity(plan, r)
        ident.pop("status", None)
        block = pd.DataFrame({k: [v] * len(df) for k, v in ident.items()}, index=df.index)
        frames.append(pd.concat([block, df], axis=1))
    if not frames:
        return pd.DataFrame(columns=ID_COLUMNS + EPISODE_COLUMNS)
    return pd.concat(frames, ignore_index=True)


def trials_table(records: list[TrialRecord]) -> pd.DataFrame:
    return pd.DataFrame([{
        "trial_id": r.trial_id, "variant": r.variant, "env": r.env, "seed": r.seed,
        "status": r.status, "last_step": r.last_step,
        "evaluations": 0 if r.progress is None else int(r.progress["step"].nunique()),
        "attempts": r.attempts,
        "restored_from_steps": "" if not r.restored_from else
        ";".join("start" if s is None else str(s) for s in r.restored_from),
        "error": r.error_line, "path": r.path,
    } for r in records])


def one_or_by_env(by_env: dict) -> Any:
    """One value if every env has it (null: no limit), else the {env: value} map."""
    values = set(by_env.values())
    return values.pop() if len(values) == 1 else by_env


def common_or_each(labelled: list[tuple[str, Any]]) -> Any:
    """The value every source shares, else one line naming each source's value, e.g.
    ``"a1b2c3d (session 1, session 2); e4f5a6b (session 3)"`` (None reads ``unknown``)."""
    distinct: list[tuple[Any, list[str]]] = []
    for label, value in labelled:
        same = next((labels for v, labels in distinct if v == value), None)
        if same is None:
            distinct.append((value, [label]))
        else:
            same.append(label)
    if len(distinct) <= 1:
        return distinct[0][0] if distinct else None
    return "; ".join(f"{'unknown' if v is None else v} ({', '.join(labels)})"
                     for v, labels in distinct)


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_all(out_dir: Path, plan: Plan, records: list[TrialRecord], meta: dict) -> int:
    """Write tidy.csv/.parquet, episodes.csv, trials.csv and meta.json; return the number
    of tidy rows. Files are written to a temporary name and renamed (never half-written)."""
    tidy = tidy_table(plan, records, meta.get("machine"))
    write_tables(out_dir, tidy, episodes_table(plan, records), trials_table(records), meta,
                 plan_configs(plan))
    return len(tidy)


def write_tables(out_dir: Path, tidy: pd.DataFrame, episodes: pd.DataFrame,
                 trials: pd.DataFrame, meta: dict, configs: dict[str, dict] | None = None) -> None:
    """Write a study folder's tables, its trials' configs (``configs.json``, when known) and
    meta.json (each to a temporary name, then renamed)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if configs:
        text = json.dumps(configs, indent=1, sort_keys=True) + "\n"
        _atomic(out_dir / CONFIGS_FILE, lambda p: Path(p).write_text(text))
    _atomic(out_dir / "tidy.csv", lambda p: tidy.to_csv(p, index=False))
    _atomic(out_dir / "tidy.parquet", lambda p: tidy.to_parquet(p, index=False))
    _atomic(out_dir / "episodes.csv", lambda p: episodes.to_csv(p, index=False))
    _atomic(out_dir / "trials.csv", lambda p: trials.to_csv(p, index=False))
    write_meta(out_dir, meta)


def write_meta(out_dir: Path, meta: StudyMeta) -> None:
    """``out_dir/meta.json``, with the schema version it follows."""
    out_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps({k: _jsonable(v) for k, v in versioned(meta).items()}, indent=2) + "\n"
    _atomic(out_dir / "meta.json", lambda p: Path(p).write_text(text))


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    tmp.replace(path)
