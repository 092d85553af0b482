"""Load the harness's results (and external results) into one validated tidy table.

The tidy table has one row per evaluation per run; see ``analysis/README.md`` for its
columns. Problems that make the analysis wrong raise :class:`AnalysisError`; problems the
analysis can carry on with (a variant with a single seed, a run that stopped early, NaN
returns) become plain-sentence warnings that the report prints. Nothing is dropped
without a warning.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from algos.schema import EPISODES_REQUIRED, RUN_KEYS, TIDY_DTYPES, TIDY_REQUIRED, newer_schema, run_name

from .errors import AnalysisError

MAX_LISTED = 8  # how many offending items a warning or error names before "and N more"


@dataclass
class Study:
    """One study as loaded: its tidy evaluations, training episodes and metadata."""

    tidy: pd.DataFrame
    episodes: pd.DataFrame | None
    meta: dict | None
    source: Path
    warnings: list[str] = field(default_factory=list)


def listed(items: list) -> str:
    items = [str(i) for i in items]
    head = ", ".join(items[:MAX_LISTED])
    return head if len(items) <= MAX_LISTED else f"{head} and {len(items) - MAX_LISTED} more"


def find_tidy_file(path: str | Path) -> Path:
    """The tidy file behind ``path``: the path itself if it is a .csv/.parquet file, else
    the folder's ``tidy.parquet`` (preferred: exact dtypes) or ``tidy.csv``."""
    path = Path(path)
    if path.is_file():
        if path.suffix not in (".csv", ".parquet"):
            raise AnalysisError(f"{path} is not a .csv or .parquet file")
        return path
    if path.is_dir():
        for name in ("tidy.parquet", "tidy.csv"):
            if (path / name).is_file():
                return path / name
        raise AnalysisError(f"no results in {path}: expected tidy.parquet or tidy.csv there")
    raise AnalysisError(f"results path {path} does not exist")


def read_table(path: Path) -> pd.DataFrame:
    try:
        if path.suffix == ".parquet":
            return pd.read_parquet(path)
        # pandas' default float parser round-trips to_csv output exactly, so a CSV copy gives
        # the same floats (and the same report bytes) as the parquet file.
        return pd.read_csv(path, dtype=TIDY_DTYPES)
    except (OSError, ValueError) as exc:  # pandas parser errors are ValueErrors
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise AnalysisError(f"cannot read {path}: {first_line}") from None


def read_meta(folder: str | Path, name: str = "meta.json") -> dict | None:
    """The JSON object ``name`` (default ``meta.json``) in ``folder``, or None when absent."""
    path = Path(folder) / name
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise AnalysisError(f"{path} is not valid JSON: {exc.msg} at line {exc.lineno}") from None
    if not isinstance(meta, dict):
        raise AnalysisError(f"{path} must hold a JSON object, not {type(meta).__name__}")
    if problem := newer_schema(meta):
        raise AnalysisError(f"{path}: {problem}")
    return meta


def _integer_column(df: pd.DataFrame, column: str, source: str) -> pd.Series:
    values = pd.to_numeric(df[column], errors="coerce")
    bad = values.isna() | ~np.isfinite(values.fillna(0)) | (values != values.round())
    if bad.any():
        rows = list(df.index[bad.to_numpy()] + 2)  # +2: header line and 1-based lines
        examples = listed(sorted({repr(v) for v in df.loc[bad, column].tolist()}))
        raise AnalysisError(
            f"column {column!r} in {source} must hold integers; bad values {examples} "
            f"(lines {listed(rows)})"
        )
    return values.astype("int64")


def _ordered(values: pd.Series, preferred: list | None) -> list:
    """Distinct values: those named in ``preferred`` first (in that order), then the rest
    in order of first appearance."""
    seen = list(pd.unique(values))
    first = [v for v in (preferred or []) if v in seen]
    return first + [v for v in seen if v not in first]


def validate_tidy(
    df: pd.DataFrame, source: str = "tidy table", meta: dict | None = None
) -> tuple[pd.DataFrame, list[str]]:
    """Check and normalise a tidy evaluation table; return it with a list of warnings.

    Rows come back sorted by variant (meta.json order, else order of appearance), env,
    seed and step, so that every later table and figure has a stable order.
    """
    if not isinstance(df, pd.DataFrame):
        raise AnalysisError(f"expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in TIDY_REQUIRED if c not in df.columns]
    if missing:
        raise AnalysisError(
            f"{source} is missing column(s) {', '.join(missing)}; "
            f"required: {', '.join(TIDY_REQUIRED)}"
        )
    if df.empty:
        raise AnalysisError(f"{source} has no rows")
    df = _identity_columns(df.reset_index(drop=True).copy(), source)
    warnings = _one_study(df, source, meta)
    df, dropped = _returns(df, source)
    warnings += dropped
    df = _optional_columns(df)
    _check_one_trial_per_run(df)

    variants = _ordered(df["variant"], (meta or {}).get("variants"))
    envs = _ordered(df["env"], (meta or {}).get("envs"))
    df["_v"] = df["variant"].map({v: i for i, v in enumerate(variants)})
    df["_e"] = df["env"].map({e: i for i, e in enumerate(envs)})
    df = df.sort_values(["_v", "_e", "seed", "step"], kind="mergesort")
    df = df.drop(columns=["_v", "_e"]).reset_index(drop=True)

    warnings += _design_warnings(df, meta, variants, envs)
    return df, warnings


def _identity_columns(df: pd.DataFrame, source: str) -> pd.DataFrame:
    """study, variant and env as non-empty text; seed and step as integers, step >= 0."""
    for column in ("study", "variant", "env"):
        blank = df[column].isna() | (df[column].astype(str).str.strip() == "")
        if blank.any():
            raise AnalysisError(
                f"column {column!r} in {source} is empty on lines "
                f"{listed(list(df.index[blank.to_numpy()] + 2))}"
            )
        df[column] = df[column].astype(str)
    df["seed"] = _integer_column(df, "seed", source)
    df["step"] = _integer_column(df, "step", source)
    if (df["step"] < 0).any():
        raise AnalysisError(f"column 'step' in {source} has negative values")
    return df


def _one_study(df: pd.DataFrame, source: str, meta: dict | None) -> list[str]:
    """Refuse a table of several studies; warn when meta.json names another."""
    studies = list(pd.unique(df["study"]))
    if len(studies) > 1:
        raise AnalysisError(
            f"{source} holds several studies ({listed(studies)}); analyse one study at a time"
        )
    if meta and meta.get("study") not in (None, studies[0]):
        return [f"meta.json names study {meta.get('study')!r} but the tidy table holds {studies[0]!r}"]
    return []


def _returns(df: pd.DataFrame, source: str) -> tuple[pd.DataFrame, list[str]]:
    """eval_return_mean as floats: text or an infinity is refused, a NaN row dropped with a
    warning."""
    returns = pd.to_numeric(df["eval_return_mean"], errors="coerce")
    not_numeric = returns.isna() & df["eval_return_mean"].notna()
    if not_numeric.any():
        raise AnalysisError(
            f"column 'eval_return_mean' in {source} has non-numeric values "
            f"{listed(sorted({repr(v) for v in df.loc[not_numeric, 'eval_return_mean']}))}"
        )
    df["eval_return_mean"] = returns.astype(float)
    infinite = np.isinf(df["eval_return_mean"])
    if infinite.any():
        runs = sorted({run_name(*r) for r in df.loc[infinite, RUN_KEYS].itertuples(index=False)})
        raise AnalysisError(f"eval_return_mean is infinite in run(s) {listed(runs)}")
    nan_rows = df["eval_return_mean"].isna()
    if not nan_rows.any():
        return df, []
    # A NaN return usually means a diverged agent; the evaluation is dropped but said so.
    bad = df.loc[nan_rows, RUN_KEYS + ["step"]]
    per_run = [
        f"{run_name(v, e, s)} (steps {listed(sorted(g['step'].tolist()))})"
        for (v, e, s), g in bad.groupby(RUN_KEYS, sort=True)
    ]
    warning = (f"dropped {int(nan_rows.sum())} evaluation(s) with NaN eval_return_mean: "
               f"{listed(per_run)}")
    df = df.loc[~nan_rows].reset_index(drop=True)
    if df.empty:
        raise AnalysisError(f"every eval_return_mean in {source} is NaN")
    return df, [warning]


def _optional_columns(df: pd.DataFrame) -> pd.DataFrame:
    """episode and eval_return_std as floats (NaN where absent); a trial_id per run where
    the table has none."""
    for column in ("episode", "eval_return_std"):
        if column not in df.columns:
            df[column] = np.nan
        df[column] = pd.to_numeric(df[column], errors="coerce").astype(float)
    if "trial_id" not in df.columns:
        df["trial_id"] = [
            f"{s}/{v}/{e}/seed{d}"
            for s, v, e, d in zip(df["study"], df["variant"], df["env"], df["seed"], strict=True)
        ]
    df["trial_id"] = df["trial_id"].astype(str)
    return df


def _check_one_trial_per_run(df: pd.DataFrame) -> None:
    """Each (variant, env, seed) is one trial, with one evaluation per step."""
    trials_per_run = df.groupby(RUN_KEYS, sort=True)["trial_id"].nunique()
    shared = trials_per_run[trials_per_run > 1]
    if len(shared):
        runs = [run_name(*key) for key in shared.index]
        raise AnalysisError(
            f"run(s) {listed(runs)} appear under several trial_ids; "
            "each (variant, env, seed) must be one trial"
        )
    duplicated = df.duplicated(RUN_KEYS + ["step"], keep=False)
    if duplicated.any():
        bad = df.loc[duplicated, RUN_KEYS + ["step"]].drop_duplicates()
        items = [f"{run_name(v, e, s)} step {t}" for v, e, s, t in bad.itertuples(index=False)]
        raise AnalysisError(f"duplicate evaluations (same run and step): {listed(items)}")


def _design_warnings(df: pd.DataFrame, meta: dict | None, variants: list, envs: list) -> list:
    """Warnings about the shape of the experiment: what is missing, thin or cut short."""
    warnings = []
    meta = meta or {}
    for key, present in (("variants", variants), ("envs", envs)):
        absent = [x for x in meta.get(key) or [] if x not in present]
        if absent:
            warnings.append(
                f"meta.json lists {key} with no rows in the tidy table: {listed(absent)}"
            )
    for factor in meta.get("factors") or []:
        if factor not in df.columns:
            warnings.append(
                f"meta.json lists factor {factor!r} but the tidy table has no such column"
            )

    runs = df[RUN_KEYS].drop_duplicates()
    seeds_by_cell = runs.groupby(["variant", "env"], sort=False)["seed"].apply(set)
    for env in envs:
        expected = set(meta.get("seeds") or runs.loc[runs["env"] == env, "seed"])
        for variant in variants:
            have = seeds_by_cell.get((variant, env))
            if have is None:
                warnings.append(f"{variant} has no runs on {env} (an empty group): no scores there")
                continue
            lacking = sorted(expected - have)
            if lacking:
                warnings.append(
                    f"{variant} on {env} has no run for seed(s) {listed(lacking)} "
                    f"({len(have)} of {len(expected | have)} seeds)"
                )
            if len(have) == 1:
                warnings.append(
                    f"{variant} on {env} has a single seed: its confidence intervals and "
                    "tests are undefined (shown as n/a)"
                )

    last_step = df.groupby(RUN_KEYS, sort=False)["step"].max()
    for env in envs:
        in_env = last_step[last_step.index.get_level_values("env") == env]
        longest = in_env.max()
        short = in_env[in_env < longest]
        if len(short):
            items = [f"{run_name(v, e, s)} at step {t:,}" for (v, e, s), t in short.items()]
            warnings.append(
                f"on {env}, {len(short)} run(s) stop before step {longest:,} reached by others: "
                f"{listed(items)}; their final scores come from fewer steps"
            )
    return warnings


def validate_episodes(
    df: pd.DataFrame, tidy: pd.DataFrame, source: str = "episodes table"
) -> tuple[pd.DataFrame | None, list[str]]:
    """Check a training-episode table against the tidy table. Problems here only cost the
    episode-based scores and figure, so they are warnings, and the table may come back
    None."""
    missing = [c for c in EPISODES_REQUIRED if c not in df.columns]
    if missing:
        return None, [
            f"{source} is missing column(s) {', '.join(missing)}: training-episode scores "
            "and figure skipped"
        ]
    warnings = []
    df = df.reset_index(drop=True).copy()
    df["variant"] = df["variant"].astype(str)
    df["env"] = df["env"].astype(str)
    df["seed"] = _integer_column(df, "seed", source)
    df["episode"] = _integer_column(df, "episode", source)
    df["return"] = pd.to_numeric(df["return"], errors="coerce").astype(float)
    nan_rows = ~np.isfinite(df["return"])
    if nan_rows.any():
        runs = sorted({run_name(*r) for r in df.loc[nan_rows, RUN_KEYS].itertuples(index=False)})
        warnings.append(
            f"dropped {int(nan_rows.sum())} training episode(s) with a missing or infinite "
            f"return in {source}: {listed(runs)}"
        )
        df = df.loc[~nan_rows]
    ours = set(tidy[RUN_KEYS].drop_duplicates().itertuples(index=False, name=None))
    theirs = set(df[RUN_KEYS].drop_duplicates().itertuples(index=False, name=None))
    if theirs - ours:
        warnings.append(
            f"{source} has runs that are not in the tidy table (ignored): "
            f"{listed(sorted(run_name(*r) for r in theirs - ours))}"
        )
        df = df[[r in ours for r in df[RUN_KEYS].itertuples(index=False, name=None)]]
    if ours - theirs:
        warnings.append(
            f"{source} has no training episodes for run(s) "
            f"{listed(sorted(run_name(*r) for r in ours - theirs))}"
        )
    order_v = {v: i for i, v in enumerate(pd.unique(tidy["variant"]))}
    order_e = {e: i for i, e in enumerate(pd.unique(tidy["env"]))}
    df = df.assign(_v=df["variant"].map(order_v), _e=df["env"].map(order_e))
    df = df.sort_values(["_v", "_e", "seed", "episode"], kind="mergesort")
    return df.drop(columns=["_v", "_e"]).reset_index(drop=True), warnings


def load_study(path: str | Path) -> Study:
    """Load a results folder (``tidy.parquet``/``tidy.csv``, optional ``episodes.csv`` and
    ``meta.json`` beside it) or a tidy .csv/.parquet file, validated.

    Raises :class:`AnalysisError` for input the analysis cannot use."""
    tidy_path = find_tidy_file(path)
    folder = tidy_path.parent
    meta = read_meta(folder)
    tidy, warnings = validate_tidy(read_table(tidy_path), source=str(tidy_path), meta=meta)
    episodes = None
    for name in ("episodes.parquet", "episodes.csv"):
        if (folder / name).is_file():
            # named by its file name alone: a report's warnings must not depend on where
            # the study was read from (a joined study is read from a scratch folder)
            episodes, more = validate_episodes(read_table(folder / name), tidy, source=name)
            warnings += more
            break
    return Study(tidy=tidy, episodes=episodes, meta=meta, source=tidy_path, warnings=warnings)


def load_results(path: str | Path) -> pd.DataFrame:
    """The validated tidy table of a results folder or tidy file (see :func:`load_study`).

    Load warnings are in ``df.attrs["warnings"]`` and meta.json (or None) in
    ``df.attrs["meta"]``."""
    study = load_study(path)
    tidy = study.tidy
    tidy.attrs["warnings"] = list(study.warnings)
    tidy.attrs["meta"] = study.meta
    return tidy


def load_episodes(path: str | Path) -> pd.DataFrame | None:
    """The validated training-episode table next to a results folder's tidy table, or None."""
    return load_study(path).episodes
