"""The tables of a study's experiment as it stands, finished or still running, without Ray:
``python -m ablations export EXPERIMENT --out DIR``.

``run`` writes ``tidy.csv``, ``episodes.csv``, ``trials.csv`` and ``meta.json`` when its
trials end; a study that takes hours has none until then. This reads the same run folders
that ``run``'s export reads (``EXPERIMENT/runs/<trial folder>/``: ``progress.csv``,
``episodes.csv``, ``attempts.jsonl``, which training appends to as it goes) and writes the
same tables with :mod:`ablations.export`, so a report can be made of the runs so far (and
made again, by the same code, when they end). Nothing in the experiment is changed.

A run's status comes from its folders: ``error`` when its trial left a ``diverged.json``
marker, ``finished`` when it wrote ``actor.pt`` (training writes it once, at the end),
else ``unfinished``; a planned trial without a run folder yet is ``pending`` in
``trials.csv``. ``meta.json`` is the experiment's own (``finished`` and ``wall_time_s`` stay null while
its command runs) with the statuses counted and an ``exported`` entry: when and from where.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pandas as pd

from ablations import export
from ablations.meta import now
from ablations.storage import IDENTITY_FILE
from ablations.studies import Plan, PlanError, Trial, plan, study_of
from ablations.trainable import ATTEMPTS_FILE, DIVERGED_FILE
from algos.schema import run_dirname, run_name, split_trial_dirname

RUNS_SUBDIR = "runs"  # as ablations.tune.RUNS_SUBDIR (not imported: that module is slow)


def _read_json(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise PlanError(f"cannot read {what} {path}: {exc}") from None
    if not isinstance(data, dict):
        raise PlanError(f"{what} {path} must hold a JSON object")
    return data


def experiment_plan(experiment: Path) -> Plan:
    """The grid an experiment holds, rebuilt from its ``ablation.json`` (what ``run``
    checks on resume) with today's study definitions, or the one it records (a user's)."""
    if not experiment.is_dir():
        raise PlanError(f"no experiment folder {experiment}")
    path = experiment / IDENTITY_FILE
    if not path.is_file():
        raise PlanError(f"{experiment} is not an experiment of python -m ablations run (no "
                        f"{IDENTITY_FILE}); give OUT/<study> of a run")
    identity = _read_json(path, "the experiment's identity")
    missing = [k for k in ("study", "budget", "envs", "seeds", "variants") if k not in identity]
    if missing:
        raise PlanError(f"{path} lacks {', '.join(missing)}: not an identity that python -m "
                        "ablations run wrote")
    return plan(study_of(identity), identity["budget"], envs=identity["envs"],
                seeds=identity["seeds"], steps=identity.get("steps"),
                variants=identity["variants"], overrides=identity.get("overrides") or {},
                check_envs=False)


def _csv(path: Path) -> pd.DataFrame | None:
    """A log that training may be appending to: its complete lines only."""
    if not path.is_file():
        return None
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]
    if complete.count("\n") < 2:  # a header alone, or not even that: no rows yet
        return None
    return pd.read_csv(io.StringIO(complete))


def _status(run_dir: Path, trial_dir: Path) -> str:
    if any(trial_dir.glob(f"checkpoint_*/{DIVERGED_FILE}")):
        return "error"
    return "finished" if (run_dir / "actor.pt").is_file() else "unfinished"


def _record(run_dir: Path, trial: Trial, experiment: Path) -> export.TrialRecord:
    """A run folder as :mod:`ablations.export` takes it (trial id: the folder's last two
    ``_`` fields, as ``run``'s export reads it)."""
    attempts_path = run_dir / ATTEMPTS_FILE
    lines = ([json.loads(x) for x in attempts_path.read_text().splitlines() if x.strip()]
             if attempts_path.is_file() else [])
    status = _status(run_dir, experiment / run_dir.name)
    return export.TrialRecord(
        trial_id=split_trial_dirname(run_dir.name)[1], variant=trial.variant,
        env=trial.env, seed=trial.seed, status=status,
        error_line="diverged (see the trial's diverged.json)" if status == "error" else "",
        path=str(experiment / run_dir.name), progress=_csv(run_dir / "progress.csv"),
        episodes=_csv(run_dir / "episodes.csv"), attempts=len(lines) or None,
        restored_from=[x.get("resumed_from_step") for x in lines[1:]])


def experiment_records(experiment: Path, p: Plan) -> tuple[list[export.TrialRecord], list[str]]:
    """The plan's trials that have a run folder, in the plan's order, and the names of
    those that have none yet. A run folder is the plan trial whose folder name it starts
    with (``algos.schema.run_dirname``: the study's variant, which the run's config.json,
    holding only the preset, does not name)."""
    by_dirname = {run_dirname(t.variant, t.env, t.seed): t for t in p.trials}
    found: dict[str, tuple[Path, Trial]] = {}
    for config_path in sorted((experiment / RUNS_SUBDIR).glob("*/config.json")):
        trial = by_dirname.get(split_trial_dirname(config_path.parent.name)[0])
        if trial is None:
            raise PlanError(f"run folder {config_path.parent.name} is no trial of the "
                            f"experiment's grid ({experiment / IDENTITY_FILE})")
        key = run_name(trial.variant, trial.env, trial.seed)
        if key in found:
            raise PlanError(f"two run folders hold {key}: {found[key][0].name} and "
                            f"{config_path.parent.name}")
        found[key] = (config_path.parent, trial)
    planned = [run_name(t.variant, t.env, t.seed) for t in p.trials]
    records = [_record(*found[k], experiment) for k in planned if k in found]
    return export.sort_records(records, p), [k for k in planned if k not in found]


def export_experiment(experiment: str | Path, out: str | Path, command: str) -> tuple[Path, dict]:
    """Write ``out``'s tidy.csv/.parquet, episodes.csv, trials.csv, configs.json and
    meta.json from ``experiment``'s run folders; return the folder and its meta."""
    given = str(experiment)  # as the command named it (meta.json records it so)
    experiment, out = Path(experiment).resolve(), Path(out)
    p = experiment_plan(experiment)
    meta_path = experiment / "meta.json"
    if not meta_path.is_file():
        raise PlanError(f"no meta.json in {experiment}: the run has not started its first "
                        "session")
    if out.resolve() == experiment:
        raise PlanError(f"--out {out} is the experiment itself; export into another folder")
    records, pending = experiment_records(experiment, p)
    meta = _read_json(meta_path, "the experiment's meta.json")
    meta["trial_status"] = {s: sum(r.status == s for r in records)
                            for s in ("finished", "error", "unfinished")}
    meta["trial_status"]["pending"] = len(pending)
    meta["exported"] = {"at": now(), "from": given, "command": command}
    if meta.get("finished") is None:  # the running session's time is known when it ends
        meta["wall_time_s"] = None
    tidy = export.tidy_table(p, records, meta.get("machine"))
    trials = export.trials_table(records)
    if pending:
        trials = pd.concat([trials, pd.DataFrame([{"variant": k.split("/")[0],
                                                   "env": k.split("/")[1],
                                                   "seed": int(k.split("/")[2][1:]),
                                                   "status": "pending"} for k in pending])],
                           ignore_index=True)
        for column in ("last_step", "evaluations", "attempts"):
            if column in trials:  # absent when no trial has a run folder yet
                trials[column] = trials[column].astype("Int64")  # whole numbers, empty if pending
    export.write_tables(out, tidy, export.episodes_table(p, records), trials, meta,
                        export.plan_configs(p))
    return out, meta
