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

import logging
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ablations import export
from ablations.meta import carry_sessions, machine_info, now, session_meta
from ablations.reuse import Reused
from ablations.storage import check_identity, is_uri, read_identity, storage_root, write_identity
from ablations.studies import Plan, PlanError
from ablations.trainable import CONSOLE_METRICS, CRASH_ONCE_ENV, Runtime, _trainable
from algos.schema import run_dirname, run_name

RUNS_SUBDIR = "runs"  # <experiment>/runs/<trial folder>/: the run folders (local storage)

log = logging.getLogger("ablations")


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




# ---- names shown by Tune ------------------------------------------------------------------


def trial_name(trial) -> str:
    c = trial.config["run"]
    return run_name(c["variant"], c["env"], c["seed"])


def trial_dirname(trial) -> str:
    c = trial.config["run"]
    return f"{run_dirname(c['variant'], c['env'], c['seed'])}_{trial.trial_id}"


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
    _check_options(cpus_per_trial, gpus_per_trial, max_concurrent)
    out_dir = Path(out).expanduser().resolve() / plan.study.name
    root = storage_root(Path(out).expanduser(), storage)
    exp_path = f"{root.rstrip('/')}/{plan.study.name}"
    reused = list(reused or [])
    to_run = plan.without({r.key for r in reused})
    if not to_run.trials:
        return _only_reused(plan, reused, out_dir, command, cpus_per_trial, device)
    identity = to_run.identity()
    stored = read_identity(exp_path)
    if stored is not None:
        check_identity(stored, identity, exp_path)  # before Ray starts: fail fast
    crash_once = crash_once or os.environ.get(CRASH_ONCE_ENV) or None

    # The legacy console reporter: one compact table of trials (variant, env, seed, step,
    # eval return, steps/s) every 30 s instead of a box per trial start and end.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    import ray
    from ray import tune

    from ablations import preempt

    started_at = time.time()
    started = now()
    machine = machine_info()  # once: the code that runs is the code checked out now
    we_started_ray = _init_ray(num_cpus)
    try:
        resources = _cluster_resources()
        gpus_per_trial = _trial_gpus(resources, device, cpus_per_trial, gpus_per_trial)
        runs_root = None if is_uri(root) else f"{exp_path}/{RUNS_SUBDIR}"
        runtime = Runtime(device=device, runs_root=runs_root, crash_once=crash_once)
        trainable = tune.with_resources(
            tune.with_parameters(_trainable, runtime=runtime, configs=export.plan_configs(to_run)),
            {"cpu": cpus_per_trial, "gpu": gpus_per_trial},
        )
        echo(_ray_line(we_started_ray, resources))
        resumed = tune.Tuner.can_restore(exp_path)
        if resumed:
            tuner = _restored_tuner(trainable, exp_path, max_concurrent, verbose, retry_errored)
            echo(f"resuming {exp_path}: finished trials are kept, unfinished ones continue "
                 f"from their checkpoints" + ("" if retry_errored else
                                               ", errored ones stay errored (--retry-errored)"))
        else:
            write_identity(exp_path, identity)
            tuner = _new_tuner(trainable, to_run, plan, root, max_concurrent, max_failures, verbose)
        # A provisional meta.json ("finished": null) so that even a session that gets killed
        # is listed in the final one's "sessions".
        meta = session_meta(plan, command, started, None, [], resources, device, cpus_per_trial,
                     gpus_per_trial, exp_path, machine, reused)
        meta["finished"] = None
        carry_sessions(meta, out_dir / "meta.json", resumed)
        export.write_meta(out_dir, meta)
        with preempt.sigterm_preempts(exp_path, echo) as preemption:
            grid = tuner.fit()
        records = export.sort_records(
            export.records_from_grid(grid, to_run, runs_root) + [r.record for r in reused], plan)
        outcome = Outcome(out_dir=out_dir, experiment_path=exp_path, resumed=resumed,
                          trials=records)
        finished_at = time.time()
        meta = session_meta(plan, command, started, finished_at - started_at, records, resources,
                     device, cpus_per_trial, gpus_per_trial, exp_path, machine, reused)
        carry_sessions(meta, out_dir / "meta.json", resumed)
        outcome.tidy_rows = export.write_all(out_dir, plan, records, meta)
    finally:
        if we_started_ray:
            ray.shutdown()

    return _with_exit_status(outcome, records, preemption)


def _ray_line(started_here: bool, resources: dict[str, float]) -> str:
    import ray

    nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
    return cluster_line(ray.get_runtime_context().gcs_address, started_here, resources, nodes)


def cluster_line(address: str, started_here: bool, resources: dict[str, float],
                 nodes: int) -> str:
    """Which Ray the trials run on, in one line: its address, nodes, CPUs and GPUs."""
    joined = os.environ.get("RAY_ADDRESS")
    where = (f"joined the cluster at {joined} (RAY_ADDRESS; its GCS at {address})" if joined
             else f"started a local instance at {address}" if started_here
             else f"the instance this process already runs, at {address}")
    gpus = resources.get("GPU", 0)
    return (f"Ray: {where}: {nodes} node{'s' if nodes != 1 else ''}, "
            f"{resources.get('CPU', 0):g} CPUs" + (f", {gpus:g} GPUs" if gpus else ""))


def _restored_tuner(trainable, exp_path: str, max_concurrent: int | None, verbose: int,
                    retry_errored: bool):
    from ray import tune

    from ablations import preempt

    tuner = tune.Tuner.restore(exp_path, trainable=trainable, resume_unfinished=True,
                               resume_errored=retry_errored)
    _apply_runtime_settings(tuner, max_concurrent, verbose, [preempt.StopOncePreempted()])
    return tuner


def _check_options(cpus_per_trial: float, gpus_per_trial: float | None,
                   max_concurrent: int | None) -> None:
    if cpus_per_trial <= 0:
        raise PlanError(f"--cpus-per-trial must be > 0, got {cpus_per_trial}")
    if max_concurrent is not None and max_concurrent < 1:
        raise PlanError(f"--max-concurrent must be >= 1, got {max_concurrent}")
    if gpus_per_trial is not None and gpus_per_trial < 0:
        raise PlanError(f"--gpus-per-trial must be >= 0, got {gpus_per_trial}")


def _trial_gpus(resources: dict[str, float], device: str, cpus_per_trial: float,
                gpus_per_trial: float | None) -> float:
    """Each trial's GPUs (by default the cluster's spread over as many trials as its CPUs
    allow), checked against the cluster (PlanError)."""
    if device == "cuda":
        gpus = resources.get("GPU", 0)
        if gpus <= 0:
            raise PlanError("--device cuda but the Ray cluster has no GPU")
        if gpus_per_trial is None:
            slots = max(1, int(resources.get("CPU", 1) // cpus_per_trial))
            gpus_per_trial = min(1.0, gpus / slots)
    gpus_per_trial = gpus_per_trial or 0
    if device != "cuda" and gpus_per_trial:
        raise PlanError("--gpus-per-trial needs --device cuda")
    if cpus_per_trial > resources.get("CPU", 0):
        raise PlanError(f"--cpus-per-trial {cpus_per_trial} is more than the Ray cluster's "
                        f"{resources.get('CPU', 0):g} CPUs")
    return gpus_per_trial


def _new_tuner(trainable, to_run: Plan, plan: Plan, root: str, max_concurrent: int | None,
               max_failures: int, verbose: int):
    from ray import tune

    from ablations import preempt
    from ablations.concurrency import trial_generator

    return tune.Tuner(
        trainable,
        param_space=_param_space(to_run),
        tune_config=tune.TuneConfig(
            search_alg=trial_generator(max_concurrent), reuse_actors=False,
            trial_name_creator=trial_name, trial_dirname_creator=trial_dirname),
        run_config=tune.RunConfig(
            name=plan.study.name, storage_path=root, verbose=verbose,
            progress_reporter=_reporter(plan),
            failure_config=tune.FailureConfig(max_failures=max_failures),
            # num_to_keep=None: the trials prune their own (see _prune_checkpoints)
            checkpoint_config=tune.CheckpointConfig(num_to_keep=None),
            callbacks=[preempt.StopOncePreempted()]),
    )


def _with_exit_status(outcome: Outcome, records: list, preemption=None) -> Outcome:
    """The outcome's messages and exit status: 1 if a trial errored, 130 if some are
    unfinished (an interrupted or preempted run), else 0."""
    if preemption is not None and preemption.requested:  # before the line saying how to resume
        outcome.messages.append(f"preempted by SIGTERM: {len(preemption.preempted)} running "
                                "trial(s) stopped at the end of an episode, with a checkpoint "
                                "there")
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


def _reporter(plan: Plan):
    from ray import tune

    return tune.CLIReporter(
        metric_columns=CONSOLE_METRICS,
        parameter_columns={"run/variant": "variant", "run/env": "env", "run/seed": "seed"},
        max_report_frequency=30, max_progress_rows=40, max_column_length=24,
        print_intermediate_tables=True)


def _apply_runtime_settings(tuner, max_concurrent, verbose, callbacks=None) -> None:
    """On restore Tune reuses the stored Tune/Run configs; carry over the settings that
    may change between a run and its resume (internal attributes, hence guarded, and
    pinned by tests/test_ray_internals.py). The trial limit lives in the trial generator,
    whose restored state would otherwise bring back the first session's
    (:mod:`ablations.concurrency`). Restored trials keep the max_failures they were
    created with."""
    from ablations.concurrency import trial_generator

    internal = getattr(tuner, "_local_tuner", None)
    tune_config = getattr(internal, "_tune_config", None)
    run_config = getattr(internal, "_run_config", None)
    if tune_config is None or run_config is None:
        log.warning("this Ray version hides the restored Tuner's configs: --max-concurrent and "
                    "the console verbosity of the first session apply to this resume")
    if tune_config is not None:
        tune_config.search_alg = trial_generator(max_concurrent)
        tune_config.max_concurrent_trials = None  # the generator's limit is the one used
    if run_config is not None:
        run_config.verbose = verbose
        if callbacks is not None:  # this session's (the stored ones were the first session's)
            run_config.callbacks = callbacks


def _only_reused(plan: Plan, reused: list[Reused], out_dir: Path, command, cpus_per_trial,
                 device) -> Outcome:
    """Every trial of the plan is reused: write the tables without starting Ray."""
    from algos.machine import describe_machine

    started = now()
    records = export.sort_records([r.record for r in reused], plan)
    meta = session_meta(plan, command, started, 0.0, records, {}, device, cpus_per_trial, 0, None,
                 {**describe_machine(), "hostname": socket.gethostname()}, reused)
    carry_sessions(meta, out_dir / "meta.json", resumed=False)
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

