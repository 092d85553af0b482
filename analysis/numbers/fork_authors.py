"""The FORK authors' published runs (Wei & Ying, FORK, CDC 2021): their per-seed progress
CSVs read into the tidy schema, imported as a study, and drawn as reference curves."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from algos.config import env_time_limit
from algos.schema import RUN_KEYS, meta_text, run_name

from .errors import AnalysisError
from .load import listed, read_table, validate_tidy

FORK_AUTHORS_COLUMNS = ("Average Return", "Timesteps", "algorithm_name")
FORK_AUTHORS_STUDY = "fork-authors"
# Where the importer and the report look for the FORK authors' curves by default
# (relative to the repository root, which is where the commands are run).
# The FORK authors' published curves, imported into the tidy schema and committed with their
# report, so reports drawn against them regenerate the same on any clone.
DEFAULT_REFERENCE = "reports/fork-authors/tidy.csv"


def _variant_from_algorithm(name: str) -> str:
    # TD3 -> td3, TD3_FORK -> td3-fork: the harness's variant names.
    return name.strip().lower().replace("_", "-")


def _seed_from_filename(path: Path) -> int:
    match = re.search(r"seed[_-]?(\d+)", path.stem, flags=re.IGNORECASE)
    if match is None:
        raise AnalysisError(f"cannot tell the seed of {path}: expected a file name like seed0.csv")
    return int(match.group(1))


def fork_authors_run_path(path: Path) -> tuple[int, Path]:
    """(seed, algorithm folder) of one FORK-authors progress file, in either layout:
    ``<env>/<algorithm>/seedN/progress.csv`` (their repository's ``data/`` folder) or
    ``<env>/<algorithm>/seedN.csv`` (the same files renamed, as committed here)."""
    if path.name == "progress.csv":
        return _seed_from_filename(path.parent), path.parent.parent
    return _seed_from_filename(path), path.parent


def read_fork_authors(src: str | Path) -> pd.DataFrame:
    """Read the FORK authors' progress CSVs (one per seed, columns ``Average Return``,
    ``Timesteps``, ``algorithm_name`` and optionally ``env``) under ``src`` (a folder,
    searched recursively, or one file) into the tidy schema, study ``fork-authors``. Both
    layouts are read (:func:`fork_authors_run_path`): theirs, ``seedN/progress.csv``, and
    the renamed ``seedN.csv``."""
    src = Path(src)
    if src.is_file():
        files = [src]
    elif src.is_dir():
        files = sorted(p for p in src.rglob("*.csv") if p.is_file())
    else:
        raise AnalysisError(f"import source {src} does not exist")
    if not files:
        raise AnalysisError(f"no .csv files under {src}")
    frames = []
    for path in files:
        raw = read_table(path)
        missing = [c for c in FORK_AUTHORS_COLUMNS if c not in raw.columns]
        if missing:
            raise AnalysisError(
                f"{path} is not a FORK-authors progress file: missing column(s) "
                f"{', '.join(missing)}; supported format: columns {', '.join(FORK_AUTHORS_COLUMNS)}"
            )
        if raw.empty:
            raise AnalysisError(f"{path} has no rows")
        algorithms = raw["algorithm_name"].astype(str).unique()
        if len(algorithms) != 1:
            raise AnalysisError(f"{path} mixes algorithms {listed(list(algorithms))}")
        # <env>/<algorithm>/seedN/progress.csv or .../seedN.csv; the env column wins.
        seed, algorithm_folder = fork_authors_run_path(path)
        env = raw["env"].astype(str) if "env" in raw.columns else algorithm_folder.parent.name
        variant = _variant_from_algorithm(algorithms[0])
        frames.append(
            pd.DataFrame(
                {
                    "study": FORK_AUTHORS_STUDY,
                    "variant": variant,
                    "env": env,
                    "seed": seed,
                    "step": raw["Timesteps"],
                    "episode": np.nan,  # they did not log episode counts
                    "eval_return_mean": raw["Average Return"],
                    "eval_return_std": np.nan,
                    "trial_id": f"{FORK_AUTHORS_STUDY}/{variant}/seed{seed}",
                    "fork": "fork" in variant.split("-"),
                    "source_file": str(path.relative_to(src) if src.is_dir() else path.name),
                }
            )
        )
    tidy = pd.concat(frames, ignore_index=True)
    runs = tidy.drop_duplicates("source_file").groupby(RUN_KEYS)["source_file"].apply(list)
    clashes = runs[runs.str.len() > 1]
    if len(clashes):
        raise AnalysisError(
            "several files give the same run: "
            + listed([f"{run_name(*k)} ({', '.join(v)})" for k, v in clashes.items()])
        )
    order = {"td3": 0, "td3-fork": 1}  # baseline first, as in the harness
    tidy["_v"] = tidy["variant"].map(lambda v: order.get(v, len(order)))
    tidy = tidy.sort_values(["_v", "variant", "env", "seed", "step"], kind="mergesort")
    return tidy.drop(columns=["_v"]).reset_index(drop=True)


def import_results(src: str | Path, out: str | Path, command: str | None = None) -> Path:
    """Import external results from ``src`` into the tidy schema and write
    ``out/tidy.csv``, ``out/tidy.parquet`` and ``out/meta.json``. Returns ``out``.

    Supported format: the FORK authors' per-seed progress CSVs (:func:`read_fork_authors`).
    """
    tidy = read_fork_authors(src)
    tidy, _ = validate_tidy(tidy, source=str(src))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tidy.to_csv(out / "tidy.csv", index=False, lineterminator="\n")
    tidy.to_parquet(out / "tidy.parquet", index=False)
    meta = {
        "study": FORK_AUTHORS_STUDY,
        "budget": "external: the FORK authors' published runs",
        "seeds": sorted(int(s) for s in tidy["seed"].unique()),
        "steps": int(tidy["step"].max()),
        "episodes": None,
        "envs": list(pd.unique(tidy["env"])),
        "variants": list(pd.unique(tidy["variant"])),
        "factors": ["fork"],
        "command": command or f"python -m analysis import {src} --out {out}",
        "machine": {
            "source": "Wei & Ying, FORK (CDC 2021), github.com/honghaow/FORK data/, "
            "commit 12e002d24ba7; their machine is not recorded"
        },
        "protocol": {env: fork_authors_protocol(env) for env in pd.unique(tidy["env"])},
        "started": None,
        "finished": None,
        "wall_time_s": None,
    }
    (out / "meta.json").write_text(meta_text(meta), encoding="utf-8")
    return out


def fork_authors_protocol(env: str) -> dict:
    """How the FORK authors' progress files were measured (``algos.protocol``): their
    ``TD3-FORK/main_td3_fork.py`` writes them from ``eval_policy``, 10 episodes of
    ``gym.make(env)`` (the env's registered time limit) summing the env's raw rewards."""
    how = "their main_td3_fork.py: eval_policy, 10 episodes of gym.make(env), raw rewards"
    return {"max_episode_steps": env_time_limit(env), "eval_episodes": 10, "returns": "raw",
            "notes": {f: how for f in ("max_episode_steps", "eval_episodes", "returns")}}


def load_reference_curves(path: str | Path | None, env: str) -> pd.DataFrame:
    """The FORK authors' published evaluation curves for ``env`` as a tidy table (columns
    variant, env, seed, step, eval_return_mean), read from their raw folder or from a tidy
    table of them; empty when ``path`` is None or holds nothing for that env. Used by the
    figures to draw them dashed for reference."""
    columns = ["variant", "env", "seed", "step", "eval_return_mean"]
    if path is None:
        return pd.DataFrame(columns=columns)
    path = Path(path)
    if path.is_file():  # their curves already in the tidy schema (python -m analysis import)
        curves = pd.read_csv(path) if path.suffix == ".csv" else pd.read_parquet(path)
    elif path.is_dir():
        folder = path / env
        if not folder.is_dir():
            return pd.DataFrame(columns=columns)
        curves = read_fork_authors(folder)
    else:
        raise AnalysisError(f"reference {path} does not exist (give a fork-authors folder "
                            "or a tidy table made by python -m analysis import)")
    return curves.loc[curves["env"] == env, columns].reset_index(drop=True)
