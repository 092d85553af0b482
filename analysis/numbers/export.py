"""Per-run scores in rliable's layout: ``{algorithm: scores[runs, tasks]}``.

rliable (Agarwal et al. 2021) takes a dict from algorithm name to an array of shape
``(num_runs, num_tasks)``. Here an algorithm is a variant, a task an env and a run a seed;
the score is one of the per-run scores of ``scores.csv`` (``final_return`` by default), raw
returns, not normalised. ``python -m analysis export RESULTS --rliable --out FILE.npz``
writes

- ``FILE.npz``: one array per variant, rows in seed order per env, columns in env order
  (``np.load`` it and pass ``{k: data[k] for k in data.files}`` to rliable);
- ``FILE.json``: the same scores as lists, with the envs, each row's seed per env, the
  metric and its definition, and the command that wrote them.

rliable needs the same number of runs on every task of an algorithm: a variant with more
seeds on one env than another is refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import AnalysisError
from .load import load_study
from .scores import SCORE_METRICS, score_runs

FORMAT = "rliable score_dict: {algorithm: scores[num_runs, num_tasks]}"


def rliable_scores(scores: pd.DataFrame, metric: str = "final_return"
                   ) -> tuple[dict[str, np.ndarray], list[str], dict[str, dict[str, list[int]]]]:
    """``({variant: array[runs, envs]}, envs, {variant: {env: seeds of the rows}})`` from
    :func:`analysis.score_runs`'s table."""
    if metric not in SCORE_METRICS:
        raise AnalysisError(f"unknown metric {metric!r} for rliable; valid: "
                            f"{', '.join(SCORE_METRICS)} (defined for every run)")
    envs = list(pd.unique(scores["env"]))
    arrays, seeds = {}, {}
    for variant in pd.unique(scores["variant"]):
        of_variant = scores[scores["variant"] == variant]
        columns, seeds[variant] = [], {}
        for env in envs:
            cell = of_variant[of_variant["env"] == env].sort_values("seed")
            seeds[variant][env] = [int(s) for s in cell["seed"]]
            columns.append(cell[metric].to_numpy(dtype=float))
        counts = {env: len(c) for env, c in zip(envs, columns, strict=True)}
        if len(set(counts.values())) != 1 or 0 in counts.values():
            raise AnalysisError(
                f"variant {variant} has {', '.join(f'{n} run(s) on {e}' for e, n in counts.items())}; "
                "rliable needs the same number of runs on every env (use --envs to pick "
                "envs, or run the missing seeds)")
        arrays[str(variant)] = np.stack(columns, axis=1)
    return arrays, envs, seeds


def export_rliable(results: str | Path, out: str | Path, *, metric: str = "final_return",
                   k_final: int = 3, at_step: int | None = None,
                   envs: list[str] | None = None, command: str | None = None,
                   warn: Callable[[str], None] | None = None) -> tuple[Path, Path]:
    """Write ``out`` (.npz) and its .json twin (see the module docstring); returns both.
    ``warn`` hears each warning of loading the study (e.g. NaN returns dropped)."""
    out = Path(out)
    if out.suffix not in ("", ".npz"):
        raise AnalysisError(f"--out must be a .npz file, got {out}")
    npz_path, json_path = out.with_suffix(".npz"), out.with_suffix(".json")
    study = load_study(results)
    for warning in study.warnings if warn is not None else []:
        warn(warning)
    tidy = study.tidy
    if envs:
        unknown = [e for e in envs if e not in set(tidy["env"])]
        if unknown:
            raise AnalysisError(f"no runs on {', '.join(unknown)}; the study's envs: "
                                f"{', '.join(pd.unique(tidy['env']))}")
        tidy = tidy[tidy["env"].isin(envs)]
    scores = score_runs(tidy, k_final=k_final, at_step=at_step, episodes_df=study.episodes)
    arrays, task_names, seeds = rliable_scores(scores, metric)
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(npz_path, **arrays)
    definition = scores.attrs.get("final_definition") if metric == "final_return" else {
        "auc": "mean evaluation return over all evaluations of the run",
        "best_return": "best evaluation of the run"}[metric]
    record = {
        "format": FORMAT,
        "study": str(tidy["study"].iloc[0]),
        "metric": metric,
        "definition": definition,
        "tasks": task_names,
        "algorithms": list(arrays),
        "seeds": seeds,
        "scores": {k: v.tolist() for k, v in arrays.items()},
        "command": command,
    }
    json_path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return npz_path, json_path
