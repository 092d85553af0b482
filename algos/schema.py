"""The result files' schema, in one place: the columns of a run's ``progress.csv`` and
``episodes.csv``, the columns of a study's tidy tables, the name of a run, and the keys of a
study's ``meta.json``.

``algos`` writes the run files, ``ablations`` the study tables and ``meta.json``, ``analysis``
reads them all; each imports its names from here. Plain Python only (no torch, no pandas),
so the torch-free ``analysis`` can import it.
"""

from __future__ import annotations

import json
from typing import Any, TypedDict

from algos import components

# ---- one run (algos.loop) -----------------------------------------------------------------

# progress.csv: one row per evaluation; the declared components' columns (algos.components,
# e.g. bc_term and bc_lambda) after FORK's term.
PROGRESS_COLUMNS = [
    "step", "episode", "eval_return_mean", "eval_return_std", "train_return_mean_100",
    "critic_loss", "actor_loss", "system_loss", "reward_loss", "td3_term", "fork_term",
    *components.logged_columns(), "fork_weight", "fork_active_frac", "replay_size",
    "episodes_discarded", "steps_per_sec", "wall_time_s",
]
# The columns of progress.csv that measure the machine rather than the run: they differ
# between two otherwise identical runs.
TIMING_COLUMNS = ("steps_per_sec", "wall_time_s")
# episodes.csv: one row per finished training episode.
EPISODE_COLUMNS = ["episode", "step", "return", "length", "fell", "stored"]

# ---- a study's tables (ablations.export, read by analysis.numbers.load) -------------------

RUN_KEYS = ["variant", "env", "seed"]  # one run of a study
ID_COLUMNS = ["study", *RUN_KEYS]  # the first columns of every tidy and episodes row
TIDY_LEADING = ["step", "episode", "eval_return_mean", "eval_return_std"]  # after ID_COLUMNS
TIDY_REQUIRED = (*ID_COLUMNS, "step", "eval_return_mean")
TIDY_OPTIONAL = ("trial_id", "episode", "eval_return_std")
EPISODES_REQUIRED = (*RUN_KEYS, "episode", "return")
# Where each run ran, one value per run in the tidy table: a run repeats exactly only on
# its own CPU model and code, so a comparison names them per run, not per study.
MACHINE_COLUMNS = ("cpu", "torch", "commit")
# The dtypes to read a tidy CSV back with (pandas.read_csv(dtype=...)): the machine columns
# are text even where a short commit hash is all digits (1481522) or reads as a float
# (12e4567), which a table holding both kinds of hash could not be written from.
TIDY_DTYPES = {column: str for column in MACHINE_COLUMNS}


def run_name(variant: str, env: str, seed: int) -> str:
    """A run's name in messages, Tune's trial names, ``configs.json`` and ``meta.json``:
    ``td3/BipedalWalker-v3/s0``."""
    return f"{variant}/{env}/s{seed}"


def run_dirname(variant: str, env: str, seed: int) -> str:
    """The start of a trial's folder name (Tune's trial folder, and the run folder below
    ``runs/``), before Tune's trial id: ``hidden_256-256_BipedalWalker-v3_s0`` for
    ``hidden=256-256``. The study's variant, not the config's preset: two variants of a
    one-factor study share their preset."""
    return "".join(ch if ch.isalnum() or ch in "-." else "_" for ch in f"{variant}_{env}_s{seed}")


def split_trial_dirname(name: str) -> tuple[str, str]:
    """A trial folder's name, ``<run_dirname>_<id>_<index>``, as (its run_dirname, Tune's
    trial id ``<id>_<index>``)."""
    parts = name.rsplit("_", 2)
    return (parts[0] if len(parts) == 3 else name), "_".join(parts[-2:])


# ---- a study's meta.json (ablations.meta, ablations.merge, analysis.numbers.importers) ----

# Version 1: the meta.json below. Files written before the version was recorded have none
# and read as version 1 (the keys are the same).
SCHEMA_VERSION = 1


class StudyMeta(TypedDict, total=False):
    """The keys of a study's ``meta.json`` (a run's, a merge's or an import's); optional ones
    are absent where they do not apply (e.g. ``parts`` outside a merge)."""

    schema_version: int
    study: str
    budget: str
    seeds: list[int]
    steps: int | dict[str, int] | None  # one value, or one per env where they differ
    episodes: int | dict[str, int] | None
    steps_by_env: dict[str, int | None]
    episodes_by_env: dict[str, int | None]
    envs: list[str]
    variants: list[str]
    baseline: str
    factors: list[str]
    command: str
    machine: dict[str, Any]  # algos.machine.describe_machine, with Ray's version
    cluster: dict[str, float]
    ray_address: str
    resources_per_trial: dict[str, Any]
    started: str | None  # ISO 8601
    finished: str | None  # null: the command was stopped before it finished
    wall_time_s: float
    trials: int
    trial_status: dict[str, int]  # finished, error, unfinished
    errored: list[dict[str, Any]]
    warmup_note: str
    eval: dict[str, Any]
    checkpoint_every: int | dict[str, int]
    overrides: dict[str, Any]
    experiment_path: str  # where Tune kept the experiment (its storage)
    sessions: list[dict[str, Any]]  # one per command run of a resumed experiment
    trials_run: int
    trials_reused: int
    reused: list[dict[str, Any]]  # each reused trial's source, trial id, commit and machine
    parts: list[dict[str, Any]]  # a merge: each part's path, commit and runs
    runs: dict[str, str]  # an import: each trial id's source file
    external: list[dict[str, Any]]  # imported runs joined to a study, with their source
    exported: dict[str, Any]  # a snapshot of a running study: when, from where, the command
    sequential: dict[str, Any]  # a group-sequential study: its design, looks and decisions
    definition: dict[str, Any]  # a user's study: its definition (ablations.definitions)
    protocol: dict[str, dict[str, Any]]  # an import: per env, how its returns were measured
    comparability: dict[str, Any]  # runs joined although measured differently (algos.protocol)


def versioned(meta: StudyMeta) -> StudyMeta:
    """``meta`` as written to ``meta.json``: ``schema_version`` first, then its keys."""
    return {"schema_version": SCHEMA_VERSION, **{k: v for k, v in meta.items()
                                                  if k != "schema_version"}}


def meta_text(meta: StudyMeta) -> str:
    """The text of a ``meta.json``: :func:`versioned` ``meta`` as indented JSON."""
    return json.dumps(versioned(meta), indent=2) + "\n"


def schema_version(meta: dict) -> int:
    """The schema version a ``meta.json`` was written with."""
    return int(meta.get("schema_version", 1))


def newer_schema(meta: dict) -> str | None:
    """Why this code cannot read ``meta`` (a newer schema version), or None when it can."""
    version = schema_version(meta)
    if version <= SCHEMA_VERSION:
        return None
    return (f"meta.json has schema_version {version}; this code reads versions up to "
            f"{SCHEMA_VERSION} (update walkbench)")
