"""Run a study's grid with Ray Tune: one trial per (variant, env, seed).

``run(plan, out=...)`` starts (or joins, with ``RAY_ADDRESS``) Ray, runs every trial of the
plan through ``algos.loop.train`` with fault tolerance, and writes the tidy tables
(:mod:`ablations.export`). Layout, with the default ``--out results``::

    results/<study>/                  the Tune experiment (tuner.pkl, experiment state) and
        ablation.json                 the identity of the grid it holds (checked on resume)
        <variant>_<env>_s<seed>_<id>/ one trial as Tune keeps it: its 2 newest checkpoints
                                      (checkpoint_NNNNNN/: agent, replay buffer, CSVs) and
                                      Tune's logs (result.json, progress.csv, TensorBoard)
        runs/<same trial folder>/     train()'s out_dir: config.json, progress.csv,
                                      episodes.csv, actor.pt, best_actor.pt, attempts.jsonl
        tidy.csv, tidy.parquet, episodes.csv, trials.csv, meta.json

With ``--storage URI`` the experiment (and so the checkpoints) lives at ``URI/<study>``
while the tidy tables still go to ``--out/<study>``.

Fault tolerance:

- a trial whose worker dies is retried from its last checkpoint (``max_failures``);
- re-running the same command resumes the stored experiment: finished trials are kept,
  unfinished ones continue from their checkpoints, errored ones stay errored unless
  ``retry_errored``; a stored experiment of another grid is refused, never mixed;
- a diverging trial (``algos.loop.DivergenceError``) reports a last checkpoint holding its
  logs and a ``diverged.json`` marker and ends in ERROR; its retries find the marker and fail
  at once, so a divergence is never re-trained (it would diverge again: runs are seeded).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import shlex
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ablations import export
from ablations.reuse import Reused
from ablations.studies import RUNTIME_FIELDS, Plan, PlanError, column_value

IDENTITY_FILE = "ablation.json"
KEEP_CHECKPOINTS = 2  # Tune checkpoints kept per trial (each holds the replay buffer)
COMPLETE_FILE = "ablation_complete.json"  # written into a checkpoint once Tune persisted it
DIVERGED_FILE = "diverged.json"
PRUNED_FILE = "pruned.json"  # left in an emptied old checkpoint folder
ATTEMPTS_FILE = "attempts.jsonl"
RUN_SUBDIR = "run"  # a trial's run folder inside its working dir (remote storage)
RUNS_SUBDIR = "runs"  # <experiment>/runs/<trial folder>/: the run folders (local storage)
# Console: the trial table shows these (in this order) next to variant/env/seed.
CONSOLE_METRICS = {"step": "step", "eval_return_mean": "eval return",
                   "steps_per_sec": "steps/s", "episode": "episode"}
# Test-only hook (see tests/test_ablations_tune.py): "PATH" or "PATH@variant/env/sSEED". The
# first (or the named) trial to write a checkpoint after step 0 creates PATH and kills its
# own worker with os._exit(1); PATH existing, it never happens again.
CRASH_ONCE_ENV = "WALKBENCH_ABLATIONS_TEST_CRASH_ONCE"

log = logging.getLogger("ablations")


class TrialDiverged(RuntimeError):
    """A trial's losses became NaN/inf; it ends in ERROR and is not re-trained."""


class ExperimentMismatch(PlanError):
    """The storage location holds another experiment than the one asked for."""


@dataclass(frozen=True)
class Runtime:
    """How trials run (may differ between a run and its resume); passed to every trial."""

    device: str = "cpu"
    # Where train() writes each trial's run folder (<runs_root>/<trial folder name>/) when the
    # storage is a local or shared path; None (remote storage): the trial's working dir.
    runs_root: str | None = None
    crash_once: str | None = None


@dataclass
class Outcome:
    """What :func:`run` did; ``exit_code`` is 0 (all finished), 1 (some errored) or 130
    (interrupted, re-run to resume)."""

    out_dir: Path
    experiment_path: str
    resumed: bool
    trials: list[export.TrialRecord] = field(default_factory=list)
    tidy_rows: int = 0
    exit_code: int = 0
    messages: list[str] = field(default_factory=list)


# ---- the trainable (runs in a Ray worker) ------------------------------------------------


def trial_key(variant: str, env: str, seed: int) -> str:
    return f"{variant}/{env}/s{seed}"


def _trainable(config: dict, runtime: Runtime, configs: dict[str, dict]) -> None:
    """One trial: ``configs`` maps :func:`trial_key` to the run's TD3Config (as a dict)."""
    import ray
    from ray import tune

    logging.getLogger("ray.train").setLevel(logging.WARNING)  # no line per checkpoint
    ctx = tune.get_context()
    run = config["run"]
    variant, env, seed = run["variant"], run["env"], int(run["seed"])
    name = trial_key(variant, env, seed)
    checkpoint = _resume_checkpoint(ctx, tune.get_checkpoint())
    if checkpoint is not None:
        with checkpoint.as_directory() as d:
            marker = Path(d) / DIVERGED_FILE
            if marker.exists():  # a retry of a diverged trial: fail again without training
                raise TrialDiverged(json.loads(marker.read_text())["message"])

    from algos.config import TD3Config
    from algos.loop import DivergenceError, restore_checkpoint, train
    from algos.machine import git_commit

    cpus = ctx.get_trial_resources().required_resources.get("CPU", 1)
    cfg = TD3Config.from_dict({**configs[name], "torch_threads": max(1, int(cpus)),
                               "device": runtime.device})

    # Not get_trial_dir(): that is Tune's driver staging folder, which Tune copies to the
    # storage wholesale at every experiment snapshot.
    if runtime.runs_root:
        run_dir = Path(runtime.runs_root) / Path(ctx.get_trial_dir()).name
    else:
        run_dir = Path.cwd() / RUN_SUBDIR
    run_dir.mkdir(parents=True, exist_ok=True)
    resumed_from = None
    if checkpoint is not None:
        with checkpoint.as_directory() as d:
            restore_checkpoint(d, run_dir)
            resumed_from = json.loads((Path(d) / "state.json").read_text())["step"]
    else:  # a fresh start: nothing of an earlier attempt may be picked up
        for folder in ("checkpoint", "checkpoint.tmp", "checkpoint.old"):
            shutil.rmtree(run_dir / folder, ignore_errors=True)
    with (run_dir / ATTEMPTS_FILE).open("a") as f:  # one line per start of this trial
        f.write(json.dumps({"started": _now(), "pid": os.getpid(), "host": socket.gethostname(),
                            "ray_gcs": ray.get_runtime_context().gcs_address,
                            # the code this worker imported (may differ from the driver's
                            # if someone commits while a grid runs)
                            "commit": git_commit(), "resumed_from_step": resumed_from}) + "\n")

    meta = {"variant": variant, "env": env, "seed": seed}
    crash_path, crash_trial = _crash_hook(runtime.crash_once)
    # Tune's x-axis keys: its TensorBoard, W&B and MLflow callbacks plot every result
    # against timesteps_total (env steps here) instead of the report count.
    counts = {"timesteps_total": 0, "episodes_total": 0}

    def on_evaluation(row: dict, checkpoint_dir: Path | None) -> None:
        counts.update(timesteps_total=int(row["step"]), episodes_total=int(row["episode"]))
        metrics = {k: row[k] for k in CONSOLE_METRICS if k in row}
        metrics.update({k: v for k, v in row.items() if k not in metrics})
        metrics.update(meta)
        metrics.update(counts)
        if checkpoint_dir is None:
            tune.report(metrics)
            return
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(checkpoint_dir)))
        _mark_complete(tune.get_checkpoint(), row["step"])
        # Tune holds a copy now; train() only ever writes a new one, so the run folder's
        # copy (replay buffer included) would just double the disk used per trial.
        shutil.rmtree(checkpoint_dir, ignore_errors=True)
        _prune_checkpoints(ctx)
        if (crash_path and row["step"] > 0 and crash_trial in (None, name)
                and not os.path.exists(crash_path)):
            Path(crash_path).write_text(f"{name} {row['step']}\n")
            os._exit(1)  # test hook: the worker dies as if killed

    try:
        train(cfg, run_dir, resume=checkpoint is not None, on_evaluation=on_evaluation,
              show_progress=False)
    except DivergenceError as exc:
        message = f"diverged: {exc}"
        with tempfile.TemporaryDirectory() as tmp:
            for log_name in ("progress.csv", "episodes.csv", "config.json"):
                if (run_dir / log_name).exists():
                    shutil.copy2(run_dir / log_name, Path(tmp) / log_name)
            (Path(tmp) / DIVERGED_FILE).write_text(json.dumps({"message": message}) + "\n")
            tune.report({**meta, **counts, "diverged": True},  # counts: the last evaluation's
                        checkpoint=tune.Checkpoint.from_directory(tmp))
        _mark_complete(tune.get_checkpoint(), None)
        _prune_checkpoints(ctx)
        raise TrialDiverged(message) from None


def _prune_checkpoints(ctx, keep: int = KEEP_CHECKPOINTS) -> None:
    """Empty all but the newest ``keep`` of this trial's Tune checkpoints.

    Done here rather than with ``CheckpointConfig(num_to_keep)``: after a hard kill of the
    driver, Tune's restored state can name a checkpoint that was pruned since its last
    snapshot, and Tune refuses to restore a trial whose checkpoint folder is gone. So an old
    checkpoint is emptied (the replay buffer is what costs disk) but its folder stays, with
    a ``pruned.json`` note and no completion marker; a trial handed such a folder resumes
    from the newest complete checkpoint left (:func:`_resume_checkpoint`)."""
    import pyarrow.fs

    try:
        storage = ctx.get_storage()
        fs, trial_path = storage.storage_filesystem, storage.trial_fs_path
        infos = fs.get_file_info(pyarrow.fs.FileSelector(trial_path, allow_not_found=True))
    except Exception as exc:  # keep training; disk use is the only cost
        log.warning("cannot prune old checkpoints: %s", exc)
        return
    names = sorted(i.path for i in infos if i.type == pyarrow.fs.FileType.Directory
                   and i.base_name.startswith("checkpoint_"))
    # Called right after the newest was marked complete, so the newest `keep` include it.
    for old in names[:-keep]:
        try:
            if fs.get_file_info(f"{old}/{PRUNED_FILE}").type == pyarrow.fs.FileType.File:
                continue
            fs.delete_dir_contents(old)
            with fs.open_output_stream(f"{old}/{PRUNED_FILE}") as f:
                f.write(json.dumps({"pruned": _now()}).encode())
        except OSError:
            pass


def _crash_hook(spec: str | None) -> tuple[str | None, str | None]:
    """``PATH`` or ``PATH@variant/env/sSEED`` (see CRASH_ONCE_ENV)."""
    if not spec:
        return None, None
    path, _, trial = spec.partition("@")
    return path, (trial or None)


def _mark_complete(checkpoint, step: int | None) -> None:
    """Mark a checkpoint Tune has finished persisting (``tune.get_checkpoint()`` is the
    persisted copy once ``tune.report`` returns): a copy cut off by a kill has no marker."""
    if checkpoint is None:
        return
    with checkpoint.filesystem.open_output_stream(f"{checkpoint.path}/{COMPLETE_FILE}") as f:
        f.write(json.dumps({"step": step, "at": _now()}).encode())


def _resume_checkpoint(ctx, handed):
    """The checkpoint to resume from: the newest complete one of this trial on the storage.

    Usually that is the one Tune hands back (``handed``); after a hard kill of the driver
    Tune's last experiment snapshot can be seconds older than the newest checkpoint (or
    name one already pruned), and resuming from the newest loses nothing."""
    import pyarrow.fs
    from ray import tune

    try:
        storage = ctx.get_storage()
        fs, trial_path = storage.storage_filesystem, storage.trial_fs_path
        infos = fs.get_file_info(pyarrow.fs.FileSelector(trial_path, allow_not_found=True))
    except Exception as exc:
        log.warning("cannot list this trial's checkpoints (%s); using Tune's", exc)
        return handed
    names = sorted((i.path for i in infos if i.type == pyarrow.fs.FileType.Directory
                    and i.base_name.startswith("checkpoint_")), reverse=True)
    for path in names:
        if fs.get_file_info(f"{path}/{COMPLETE_FILE}").type == pyarrow.fs.FileType.File:
            if handed is not None and path.rstrip("/") != handed.path.rstrip("/"):
                log.warning("resuming from %s rather than Tune's %s", path, handed.path)
            return tune.Checkpoint(path=path, filesystem=fs)
    if handed is not None:
        log.warning("no complete checkpoint in %s; starting over", trial_path)
    return None


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


# ---- names shown by Tune ------------------------------------------------------------------


def trial_name(trial) -> str:
    c = trial.config["run"]
    return trial_key(c["variant"], c["env"], c["seed"])


def trial_dirname(trial) -> str:
    c = trial.config["run"]
    safe = "".join(ch if ch.isalnum() or ch in "-." else "_"
                   for ch in f"{c['variant']}_{c['env']}_s{c['seed']}")
    return f"{safe}_{trial.trial_id}"


# ---- Ray ----------------------------------------------------------------------------------


def _init_ray(num_cpus: int | None = None) -> bool:
    """Start a local Ray instance, or join ``RAY_ADDRESS``'s cluster; True if we started it.

    Without ``RAY_ADDRESS`` a fresh local instance is started (``address="local"``), never
    a cluster that happens to run on this machine."""
    import ray

    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_CHDIR_TO_TRIAL_DIR", "1")
    address = os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address, log_to_driver=True, logging_level=logging.WARNING)
    else:
        ray.init(address="local", include_dashboard=False, log_to_driver=True,
                 num_cpus=num_cpus, logging_level=logging.WARNING)
    return True


def _cluster_resources() -> dict[str, float]:
    import ray

    return dict(ray.cluster_resources())


# ---- storage ------------------------------------------------------------------------------


def _is_uri(path: str) -> bool:
    return "://" in path and not path.startswith("file://")


def _storage_root(out: Path, storage: str | None) -> str:
    if storage is None:
        return str(out.resolve())
    if storage.startswith("file://"):
        return str(Path(storage[len("file://"):]).resolve())
    return storage if _is_uri(storage) else str(Path(storage).expanduser().resolve())


def _fs(path: str):
    import pyarrow.fs

    if _is_uri(path):
        return pyarrow.fs.FileSystem.from_uri(path)
    return pyarrow.fs.LocalFileSystem(), path


def _read_identity(exp_path: str) -> dict | None:
    import pyarrow.fs

    fs, p = _fs(exp_path)
    info = fs.get_file_info(f"{p}/{IDENTITY_FILE}")
    if info.type != pyarrow.fs.FileType.File:
        return None
    with fs.open_input_stream(f"{p}/{IDENTITY_FILE}") as f:
        return json.loads(f.read().decode())


def _write_identity(exp_path: str, identity: dict) -> None:
    fs, p = _fs(exp_path)
    fs.create_dir(p, recursive=True)
    with fs.open_output_stream(f"{p}/{IDENTITY_FILE}") as f:
        f.write((json.dumps(identity, indent=2, sort_keys=True) + "\n").encode())


def check_identity(stored: dict, wanted: dict, exp_path: str) -> None:
    """Refuse to resume ``exp_path`` with another grid than it holds (one line)."""
    diffs = [f"{k} {_short(stored.get(k))} vs {_short(wanted.get(k))}"
             for k in ("study", "budget", "envs", "seeds", "variants", "steps", "overrides")
             if stored.get(k) != wanted.get(k)]
    if not diffs and stored.get("configs_sha256") != wanted.get("configs_sha256"):
        diffs = [_config_diff(stored.get("configs") or {}, wanted.get("configs") or {})]
    if diffs:
        raise ExperimentMismatch(
            f"{exp_path} holds another experiment ({'; '.join(diffs[:3])}: stored vs asked); "
            "use another --out/--storage, or delete that folder to start over")


def _config_diff(stored: dict, wanted: dict) -> str:
    """The first settings that differ between two {trial: config} maps."""
    for trial in wanted:
        a, b = stored.get(trial), wanted[trial]
        if a is None:
            return f"trial {trial} not in the stored grid"
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        if keys:
            shown = ", ".join(f"{k} {_short(a.get(k))} vs {_short(b.get(k))}" for k in keys[:3])
            return f"settings of {trial} differ: {shown}"
    return "the trials' settings differ"


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 40 else text[:37] + "..."


# ---- the driver ---------------------------------------------------------------------------


def run(plan: Plan, *, out: str | os.PathLike = "results", storage: str | None = None,
        cpus_per_trial: float = 1, gpus_per_trial: float | None = None,
        max_concurrent: int | None = None, device: str = "cpu", max_failures: int = 2,
        retry_errored: bool = False, command: str | None = None, verbose: int = 1,
        num_cpus: int | None = None, crash_once: str | None = None,
        reused: list[Reused] | None = None, echo: Callable[[str], None] = print) -> Outcome:
    """Run (or resume) ``plan``'s grid and export its tidy tables; see the module docstring.

    ``reused``: trials of the plan taken from earlier results (:func:`ablations.reuse.reuse`);
    Tune runs only the others, and none at all (Ray is not started) when every trial is
    reused. Uses the running Ray instance if ``ray.init`` was already called (tests share
    one), else starts/joins one and shuts it down at the end."""
    if cpus_per_trial <= 0:
        raise PlanError(f"--cpus-per-trial must be > 0, got {cpus_per_trial}")
    if max_concurrent is not None and max_concurrent < 1:
        raise PlanError(f"--max-concurrent must be >= 1, got {max_concurrent}")
    if gpus_per_trial is not None and gpus_per_trial < 0:
        raise PlanError(f"--gpus-per-trial must be >= 0, got {gpus_per_trial}")
    out_dir = Path(out).expanduser().resolve() / plan.study.name
    root = _storage_root(Path(out).expanduser(), storage)
    exp_path = f"{root.rstrip('/')}/{plan.study.name}"
    reused = list(reused or [])
    to_run = plan.without({r.key for r in reused})
    if not to_run.trials:
        return _only_reused(plan, reused, out_dir, command, cpus_per_trial, device)
    identity = to_run.identity()
    stored = _read_identity(exp_path)
    if stored is not None:
        check_identity(stored, identity, exp_path)  # before Ray starts: fail fast
    crash_once = crash_once or os.environ.get(CRASH_ONCE_ENV) or None

    # The legacy console reporter: one compact table of trials (variant, env, seed, step,
    # eval return, steps/s) every 30 s instead of a box per trial start and end.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    import ray
    from ray import tune

    started_at = time.time()
    started = _now()
    machine = machine_info()  # once: the code that runs is the code checked out now
    we_started_ray = _init_ray(num_cpus)
    try:
        resources = _cluster_resources()
        if device == "cuda":
            gpus = resources.get("GPU", 0)
            if gpus <= 0:
                raise PlanError("--device cuda but the Ray cluster has no GPU")
            if gpus_per_trial is None:  # spread the GPUs over as many trials as CPUs allow
                slots = max(1, int(resources.get("CPU", 1) // cpus_per_trial))
                gpus_per_trial = min(1.0, gpus / slots)
        gpus_per_trial = gpus_per_trial or 0
        if device != "cuda" and gpus_per_trial:
            raise PlanError("--gpus-per-trial needs --device cuda")
        if cpus_per_trial > resources.get("CPU", 0):
            raise PlanError(f"--cpus-per-trial {cpus_per_trial} is more than the Ray cluster's "
                            f"{resources.get('CPU', 0):g} CPUs")

        runs_root = None if _is_uri(root) else f"{exp_path}/{RUNS_SUBDIR}"
        runtime = Runtime(device=device, runs_root=runs_root, crash_once=crash_once)
        trainable = tune.with_resources(
            tune.with_parameters(_trainable, runtime=runtime, configs=_configs(to_run)),
            {"cpu": cpus_per_trial, "gpu": gpus_per_trial},
        )
        resumed = tune.Tuner.can_restore(exp_path)
        if resumed:
            tuner = tune.Tuner.restore(exp_path, trainable=trainable, resume_unfinished=True,
                                       resume_errored=retry_errored)
            _apply_runtime_settings(tuner, max_concurrent, verbose)
            echo(f"resuming {exp_path}: finished trials are kept, unfinished ones continue "
                 f"from their checkpoints" + ("" if retry_errored else
                                               ", errored ones stay errored (--retry-errored)"))
        else:
            _write_identity(exp_path, identity)
            tuner = tune.Tuner(
                trainable,
                param_space=_param_space(to_run),
                tune_config=tune.TuneConfig(
                    max_concurrent_trials=max_concurrent, reuse_actors=False,
                    trial_name_creator=trial_name, trial_dirname_creator=trial_dirname),
                run_config=tune.RunConfig(
                    name=plan.study.name, storage_path=root, verbose=verbose,
                    progress_reporter=_reporter(plan),
                    failure_config=tune.FailureConfig(max_failures=max_failures),
                    # num_to_keep=None: the trials prune their own (see _prune_checkpoints)
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=None)),
            )
        # A provisional meta.json ("finished": null) so that even a session that gets killed
        # is listed in the final one's "sessions".
        meta = _meta(plan, command, started, None, [], resources, device, cpus_per_trial,
                     gpus_per_trial, exp_path, machine, reused)
        meta["finished"] = None
        _carry_sessions(meta, out_dir / "meta.json", resumed)
        export.write_meta(out_dir, meta)
        grid = tuner.fit()
        records = export.sort_records(
            export.records_from_grid(grid, to_run, runs_root) + [r.record for r in reused], plan)
        outcome = Outcome(out_dir=out_dir, experiment_path=exp_path, resumed=resumed,
                          trials=records)
        finished_at = time.time()
        meta = _meta(plan, command, started, finished_at - started_at, records, resources,
                     device, cpus_per_trial, gpus_per_trial, exp_path, machine, reused)
        _carry_sessions(meta, out_dir / "meta.json", resumed)
        outcome.tidy_rows = export.write_all(out_dir, plan, records, meta)
    finally:
        if we_started_ray:
            ray.shutdown()

    errored = [r for r in records if r.status == "error"]
    unfinished = [r for r in records if r.status == "unfinished"]
    for r in errored:
        outcome.messages.append(f"error: trial {r.name}: {r.error_line}")
    if unfinished:
        outcome.messages.append(
            f"interrupted: {len(unfinished)} of {len(records)} trials unfinished; run the same "
            "command again to resume them from their checkpoints")
    outcome.exit_code = 1 if errored else (130 if unfinished else 0)
    return outcome


def _param_space(plan: Plan) -> dict:
    from ray import tune

    # One grid dimension over the runs, in this order: every variant and env of seed 0
    # first, so a run cut short has all of them. Only the names: each trial's full config
    # comes from _configs (passed by reference, so it does not fill Tune's result logs).
    planned = {(t.variant, t.env, t.seed) for t in plan.trials}
    runs = [{"variant": v, "env": e, "seed": s}
            for s in plan.seeds for e in plan.envs for v in plan.variants
            if (v, e, s) in planned]
    return {"study": plan.study.name, "budget": plan.budget.name,
            "run": tune.grid_search(runs)}


def _configs(plan: Plan) -> dict[str, dict]:
    return {trial_key(t.variant, t.env, t.seed):
            {k: v for k, v in t.config.to_dict().items() if k not in RUNTIME_FIELDS}
            for t in plan.trials}


def _reporter(plan: Plan):
    from ray import tune

    return tune.CLIReporter(
        metric_columns=CONSOLE_METRICS,
        parameter_columns={"run/variant": "variant", "run/env": "env", "run/seed": "seed"},
        max_report_frequency=30, max_progress_rows=40, max_column_length=24,
        print_intermediate_tables=True)


def _apply_runtime_settings(tuner, max_concurrent, verbose) -> None:
    """On restore Tune reuses the stored Tune/Run configs; carry over the settings that
    may change between a run and its resume (internal attributes, hence guarded, and
    pinned by tests/test_ray_internals.py). Restored trials keep the max_failures they were
    created with."""
    internal = getattr(tuner, "_local_tuner", None)
    tune_config = getattr(internal, "_tune_config", None)
    run_config = getattr(internal, "_run_config", None)
    if tune_config is None or run_config is None:
        log.warning("this Ray version hides the restored Tuner's configs: --max-concurrent and "
                    "the console verbosity of the first session apply to this resume")
    if tune_config is not None:
        tune_config.max_concurrent_trials = max_concurrent
    if run_config is not None:
        run_config.verbose = verbose


def machine_info() -> dict:
    """This machine and the checked-out commit (``algos.machine.describe_machine``), Ray."""
    import ray

    from algos.machine import describe_machine

    return {**describe_machine(), "ray": ray.__version__, "hostname": socket.gethostname()}


SESSION_KEYS = ("command", "started", "finished", "wall_time_s")


def _carry_sessions(meta: dict, previous: Path, resumed: bool) -> None:
    """A resumed experiment's meta.json covers all its sessions: ``started`` is the first
    session's start, ``wall_time_s`` their sum (of those that finished), ``sessions`` one
    entry per command run (``finished`` null: that session was killed) with the commit it
    ran, and ``machine.commit`` the sessions' commit: one value if they share it, else e.g.
    ``"a1b2c3d (session 1); e4f5a6b (session 2, session 3)"``."""
    session = {**{k: meta[k] for k in SESSION_KEYS}, "commit": meta["machine"].get("commit")}
    sessions = []
    if previous.exists():
        try:
            old = json.loads(previous.read_text())
        except (OSError, ValueError):
            old = {}
        same = all(old.get(k) == meta.get(k) for k in ("study", "budget", "envs", "seeds",
                                                        "variants"))
        if same:
            sessions = old.get("sessions") or [
                {**{k: old.get(k) for k in SESSION_KEYS},
                 "commit": (old.get("machine") or {}).get("commit")}]
        if not resumed:  # a new experiment: only this session's provisional entry counts
            sessions = [x for x in sessions if x.get("started") == session["started"]]
    sessions = [x for x in sessions if x.get("started") != session["started"]] + [session]
    meta["sessions"] = sessions
    meta["started"] = sessions[0]["started"]
    meta["wall_time_s"] = round(sum(x.get("wall_time_s") or 0 for x in sessions), 1)
    meta["machine"] = {**meta["machine"], "commit": export.common_or_each(
        [(f"session {i}", x.get("commit")) for i, x in enumerate(sessions, 1)])}


def _only_reused(plan: Plan, reused: list[Reused], out_dir: Path, command, cpus_per_trial,
                 device) -> Outcome:
    """Every trial of the plan is reused: write the tables without starting Ray."""
    from algos.machine import describe_machine

    started = _now()
    records = export.sort_records([r.record for r in reused], plan)
    meta = _meta(plan, command, started, 0.0, records, {}, device, cpus_per_trial, 0, None,
                 {**describe_machine(), "hostname": socket.gethostname()}, reused)
    _carry_sessions(meta, out_dir / "meta.json", resumed=False)
    # No trial ran here: the machine is where the reused runs ran (this command's own commit
    # stays in "sessions").
    sources = {}
    for r in reused:
        p = r.provenance()
        sources.setdefault(f"reused from {p['source']}", {**p["machine"], "commit": p["commit"]})
    keys = list(dict.fromkeys(k for m in sources.values() for k in m))
    meta["machine"] = {k: export.common_or_each([(label, m.get(k)) for label, m in sources.items()])
                       for k in keys}
    outcome = Outcome(out_dir=out_dir, experiment_path="", resumed=False, trials=records)
    outcome.tidy_rows = export.write_all(out_dir, plan, records, meta)
    return outcome


def _meta(plan: Plan, command, started, wall, records, resources, device, cpus_per_trial,
          gpus_per_trial, exp_path, machine: dict, reused: list[Reused] | None = None) -> dict:
    """meta.json of one session; ``machine``: :func:`machine_info` taken when it started.
    ``machine`` and ``cluster`` are where this session's trials ran; each reused trial's
    source, commit and machine are under ``reused``."""
    reused = reused or []
    return {
        "study": plan.study.name,
        "budget": plan.budget.name,
        "seeds": list(plan.seeds),
        "steps": export.one_or_by_env({env: plan.env_config(env).steps for env in plan.envs}),
        "episodes": export.one_or_by_env({env: plan.env_config(env).episodes for env in plan.envs}),
        "steps_by_env": {env: plan.env_config(env).steps for env in plan.envs},
        "episodes_by_env": {env: plan.env_config(env).episodes for env in plan.envs},
        "envs": list(plan.envs),
        "variants": list(plan.variants),
        "baseline": plan.variants[0],
        "factors": list(plan.study.factors),
        "command": command or " ".join(shlex.quote(a) for a in sys.argv),
        "machine": dict(machine),
        "cluster": {k: resources.get(k, 0) for k in ("CPU", "GPU")},
        "ray_address": os.environ.get("RAY_ADDRESS") or "local",
        "resources_per_trial": {"cpu": cpus_per_trial, "gpu": gpus_per_trial, "device": device},
        "started": started,
        "finished": _now(),
        "wall_time_s": None if wall is None else round(wall, 1),
        "trials": len(plan.trials),
        "trial_status": {s: sum(r.status == s for r in records)
                         for s in ("finished", "error", "unfinished")},
        "errored": [f"{r.name}: {r.error_line}" for r in records if r.status == "error"],
        "warmup_note": plan.warmup_note,
        "eval": {"every": plan.trials[0].config.eval_every,
                 "episodes": plan.trials[0].config.eval_episodes,
                 "max_episode_steps": plan.trials[0].config.max_episode_steps},
        "checkpoint_every": plan.trials[0].config.checkpoint_every,
        "overrides": {k: column_value(v) for k, v in plan.overrides.items()},
        "experiment_path": exp_path,
        "trials_run": len(plan.trials) - len(reused),
        "trials_reused": len(reused),
        "reused": [r.provenance() for r in reused],
    }
