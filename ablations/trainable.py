"""The trainable: one trial of a study, run in a Ray worker through ``algos.loop.train``.

Each evaluation is reported to Tune, with a checkpoint when the loop wrote one; a diverged
trial leaves a marker so that its retries fail at once instead of training again; a
preempted experiment (:mod:`ablations.preempt`) stops each trial at an episode's end.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ablations.checkpoints import mark_complete, prune_checkpoints, resume_checkpoint
from ablations.meta import now
from algos.schema import run_name

DIVERGED_FILE = "diverged.json"
ATTEMPTS_FILE = "attempts.jsonl"
RUN_SUBDIR = "run"  # a trial's run folder inside its working dir (remote storage)
# Console: the trial table shows these (in this order) next to variant/env/seed.
CONSOLE_METRICS = {"step": "step", "eval_return_mean": "eval return",
                   "steps_per_sec": "steps/s", "episode": "episode"}
# Test-only hook (see tests/test_ablations_tune.py): "PATH" or "PATH@variant/env/sSEED". The
# first (or the named) trial to write a checkpoint after step 0 creates PATH and kills its
# own worker with os._exit(1); PATH existing, it never happens again.
CRASH_ONCE_ENV = "WALKBENCH_ABLATIONS_TEST_CRASH_ONCE"


class TrialDiverged(RuntimeError):
    """A trial's losses became NaN/inf; it ends in ERROR and is not re-trained."""


@dataclass(frozen=True)
class Runtime:
    """How trials run (may differ between a run and its resume); passed to every trial."""

    device: str = "cpu"
    # Where train() writes each trial's run folder (<runs_root>/<trial folder name>/) when the
    # storage is a local or shared path; None (remote storage): the trial's working dir.
    runs_root: str | None = None
    crash_once: str | None = None


# Tune knows the trainable by this name: a restored experiment must be given the same one.
def _trainable(config: dict, runtime: Runtime, configs: dict[str, dict]) -> None:
    """One trial: ``configs`` maps :func:`algos.schema.run_name` to the run's TD3Config (as a dict)."""
    from ray import tune

    logging.getLogger("ray.train").setLevel(logging.WARNING)  # no line per checkpoint
    ctx = tune.get_context()
    run = config["run"]
    variant, env, seed = run["variant"], run["env"], int(run["seed"])
    name = run_name(variant, env, seed)
    checkpoint = resume_checkpoint(ctx, tune.get_checkpoint())
    if checkpoint is not None:
        with checkpoint.as_directory() as d:
            marker = Path(d) / DIVERGED_FILE
            if marker.exists():  # a retry of a diverged trial: fail again without training
                raise TrialDiverged(json.loads(marker.read_text())["message"])

    from ablations import preempt
    from algos.config import TD3Config
    from algos.loop import DivergenceError, train
    from algos.preemption import Preempted

    cpus = ctx.get_trial_resources().required_resources.get("CPU", 1)
    cfg = TD3Config.from_dict({**configs[name], "torch_threads": max(1, int(cpus)),
                               "device": runtime.device})

    run_dir = _run_dir(ctx, runtime)
    _start_attempt(run_dir, checkpoint)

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
        mark_complete(tune.get_checkpoint(), row["step"])
        # Tune holds a copy now; train() only ever writes a new one, so the run folder's
        # copy (replay buffer included) would just double the disk used per trial.
        shutil.rmtree(checkpoint_dir, ignore_errors=True)
        prune_checkpoints(ctx)
        if (crash_path and row["step"] > 0 and crash_trial in (None, name)
                and not os.path.exists(crash_path)):
            Path(crash_path).write_text(f"{name} {row['step']}\n")
            os._exit(1)  # test hook: the worker dies as if killed

    stop = preempt.TrialStop(ctx)  # a SIGTERM to the driver: stop at an episode's end
    try:
        if stop():  # started after it: nothing to save
            raise Preempted(counts["timesteps_total"])
        train(cfg, run_dir, resume=checkpoint is not None, on_evaluation=on_evaluation,
              show_progress=False, stop_requested=stop)
    except DivergenceError as exc:
        message = f"diverged: {exc}"
        _report_divergence(ctx, run_dir, message, {**meta, **counts})
        raise TrialDiverged(message) from None
    except Preempted:  # its checkpoint went to Tune with its last evaluation
        tune.report({**meta, **counts, preempt.PREEMPTED: True})
        preempt.wait_to_be_stopped()


def _run_dir(ctx, runtime: Runtime) -> Path:
    """The trial's run folder, created. Not get_trial_dir(): that is Tune's driver staging
    folder, which Tune copies to the storage wholesale at every experiment snapshot."""
    if runtime.runs_root:
        run_dir = Path(runtime.runs_root) / Path(ctx.get_trial_dir()).name
    else:
        run_dir = Path.cwd() / RUN_SUBDIR
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def _start_attempt(run_dir: Path, checkpoint) -> None:
    """Restore the run folder from Tune's checkpoint (or clear an earlier attempt's), and
    log this start of the trial in attempts.jsonl."""
    import ray

    from algos.checkpoint import restore_checkpoint
    from algos.machine import git_commit

    resumed_from = None
    if checkpoint is not None:
        with checkpoint.as_directory() as d:
            restore_checkpoint(d, run_dir)
            resumed_from = json.loads((Path(d) / "state.json").read_text())["step"]
    else:  # a fresh start: nothing of an earlier attempt may be picked up
        for folder in ("checkpoint", "checkpoint.tmp", "checkpoint.old"):
            shutil.rmtree(run_dir / folder, ignore_errors=True)
    with (run_dir / ATTEMPTS_FILE).open("a") as f:  # one line per start of this trial
        f.write(json.dumps({"started": now(), "pid": os.getpid(), "host": socket.gethostname(),
                            "ray_gcs": ray.get_runtime_context().gcs_address,
                            # the code this worker imported (may differ from the driver's
                            # if someone commits while a grid runs)
                            "commit": git_commit(), "resumed_from_step": resumed_from}) + "\n")


def _report_divergence(ctx, run_dir: Path, message: str, last: dict) -> None:
    """Report the diverged trial with a checkpoint holding its logs and the marker that
    makes its retries fail at once (``last``: its identity and last evaluation's counts)."""
    from ray import tune

    with tempfile.TemporaryDirectory() as tmp:
        for log_name in ("progress.csv", "episodes.csv", "config.json"):
            if (run_dir / log_name).exists():
                shutil.copy2(run_dir / log_name, Path(tmp) / log_name)
        (Path(tmp) / DIVERGED_FILE).write_text(json.dumps({"message": message}) + "\n")
        tune.report({**last, "diverged": True}, checkpoint=tune.Checkpoint.from_directory(tmp))
    mark_complete(tune.get_checkpoint(), None)
    prune_checkpoints(ctx)


def _crash_hook(spec: str | None) -> tuple[str | None, str | None]:
    """``PATH`` or ``PATH@variant/env/sSEED`` (see CRASH_ONCE_ENV)."""
    if not spec:
        return None, None
    path, _, trial = spec.partition("@")
    return path, (trial or None)

