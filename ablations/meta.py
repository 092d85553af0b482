"""A study run's ``meta.json``: what ran, where, with which command, and for how long.

A resumed experiment's meta covers all its sessions (:func:`carry_sessions`); reused trials
carry their own source, commit and machine under ``reused``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shlex
import socket
import sys
from pathlib import Path

from ablations import export
from ablations.reuse import Reused
from ablations.studies import Plan, column_value
from algos.schema import StudyMeta


def now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def machine_info() -> dict:
    """This machine and the checked-out commit (``algos.machine.describe_machine``), Ray."""
    import ray

    from algos.machine import describe_machine

    return {**describe_machine(), "ray": ray.__version__, "hostname": socket.gethostname()}


SESSION_KEYS = ("command", "started", "finished", "wall_time_s")


def carry_sessions(meta: StudyMeta, previous: Path, resumed: bool) -> None:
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


def session_meta(plan: Plan, command, started, wall, records, resources, device, cpus_per_trial,
                 gpus_per_trial, exp_path, machine: dict,
                 reused: list[Reused] | None = None) -> StudyMeta:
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
        "finished": now(),
        "wall_time_s": None if wall is None else round(wall, 1),
        "trials": len(plan.trials),
        "trial_status": {s: sum(r.status == s for r in records)
                         for s in ("finished", "error", "unfinished")},
        "errored": [f"{r.name}: {r.error_line}" for r in records if r.status == "error"],
        "warmup_note": plan.warmup_note,
        "eval": {"every": plan.trials[0].config.eval_every,
                 "episodes": plan.trials[0].config.eval_episodes,
                 # one value, or one per env where a cap leaves an env its own shorter limit
                 "max_episode_steps": export.one_or_by_env(
                     {env: plan.env_config(env).max_episode_steps for env in plan.envs})},
        "checkpoint_every": plan.trials[0].config.checkpoint_every,
        "overrides": {k: column_value(v) for k, v in plan.overrides.items()},
        "experiment_path": exp_path,
        "trials_run": len(plan.trials) - len(reused),
        "trials_reused": len(reused),
        "reused": [r.provenance() for r in reused],
        **_comparability(reused),
        # a user's study: its definition, so that resume, merge, reuse and the analysis
        # rebuild it without the command or file that defined it
        **({"definition": dict(plan.study.recorded)} if plan.study.recorded else {}),
    }


def _comparability(reused: list[Reused]) -> dict:
    """meta.json's ``comparability`` where trials measured differently were reused (with
    --allow-mismatch): the report's verdicts name each difference."""
    different = [r for r in reused if r.mismatches]
    if not different:
        return {}
    return {"comparability": {
        "variants": list(dict.fromkeys(r.key.split("/")[0] for r in different)),
        "mismatches": list(dict.fromkeys(f"{r.key}: {m}" for r in different for m in r.mismatches)),
        "unknown": []}}
