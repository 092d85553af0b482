"""Results of other libraries into the tidy schema: Stable-Baselines3's ``evaluations.npz``.

SB3's ``EvalCallback`` (and so RL Zoo, which lays runs out as
``<log folder>/<algo>/<env>_<N>/``) saves ``evaluations.npz`` with ``timesteps`` (the env
steps of the ``n_evals`` evaluations) and ``results`` (their returns, shape
``(n_evals, n_eval_episodes)``). One such file is one run. A ``monitor.csv`` (SB3's
``Monitor``: a ``#{json}`` line, then columns ``r, l, t`` per training episode, RL Zoo's
``0.monitor.csv``) in the same folder adds that run's training episodes.

How a run is named (each can be given instead):

- ``variant``: ``sb3-<algo>`` from the folder above the run folder (RL Zoo's algorithm
  folder, e.g. ``sb3-td3``), so it never clashes with the harness's variants;
- ``env``: RL Zoo's run folder name ``<env>_<N>``, else the monitor file's ``env_id``;
- ``seed``: the run's index 0, 1, ... among the runs of its variant and env, in the order of
  the number that ends the folder name (RL Zoo's experiment id) and then of the name: the
  folders do not record SB3's seeds. ``source_file`` and meta.json's ``runs`` name each
  run's file.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from algos.config import env_time_limit
from algos.schema import RUN_KEYS, meta_text

from .errors import AnalysisError
from .fork_authors import import_results
from .load import validate_tidy

SB3_FILE = "evaluations.npz"
SB3_STUDY = "sb3"
FORMATS = ("auto", "fork-authors", "sb3")
RL_ZOO_RUN = re.compile(r"^(?P<env>.+)_(?P<id>\d+)(?:_[0-9a-f]{8}(?:-[0-9a-f]{4}){3}-[0-9a-f]{12})?$")
TRAILING_NUMBER = re.compile(r"(\d+)(?:_[0-9a-f-]{36})?$")


def detect_format(src: str | Path) -> str:
    """``sb3`` for an ``evaluations.npz`` file or a folder holding one, else ``fork-authors``."""
    src = Path(src)
    if src.is_file():
        return "sb3" if src.suffix == ".npz" else "fork-authors"
    if src.is_dir() and next(src.rglob(SB3_FILE), None) is not None:
        return "sb3"
    return "fork-authors"


def _sort_key(folder: Path) -> tuple:
    match = TRAILING_NUMBER.search(folder.name)
    return (int(match.group(1)) if match else -1, folder.name, str(folder))


def _read_evaluations(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """timesteps, results and (where SB3 saved them) the evaluation episodes' lengths."""
    try:
        with np.load(path) as data:
            missing = [k for k in ("timesteps", "results") if k not in data.files]
            if missing:
                raise AnalysisError(
                    f"{path} has no {' or '.join(missing)} array (it holds "
                    f"{', '.join(data.files) or 'nothing'}); SB3's evaluations.npz has "
                    "timesteps and results"
                )
            timesteps, results = np.asarray(data["timesteps"]), np.asarray(data["results"])
            lengths = np.asarray(data["ep_lengths"]) if "ep_lengths" in data.files else None
    except (OSError, ValueError) as exc:
        raise AnalysisError(f"cannot read {path}: {exc}") from None
    if results.ndim == 1:
        results = results[:, None]
    if timesteps.ndim != 1 or results.ndim != 2 or len(results) != len(timesteps):
        raise AnalysisError(
            f"{path}: timesteps has shape {timesteps.shape} and results {results.shape}; "
            "expected (n_evals,) and (n_evals, n_eval_episodes)"
        )
    if len(timesteps) == 0 or results.shape[1] == 0:
        raise AnalysisError(f"{path} holds no evaluations")
    if not np.all(np.isfinite(timesteps)) or np.any(timesteps != np.round(timesteps)):
        raise AnalysisError(f"{path}: timesteps are not whole env steps")
    if lengths is not None and lengths.size == 0:
        lengths = None
    return timesteps.astype(np.int64), results.astype(float), lengths


def _read_monitor(folder: Path) -> tuple[pd.DataFrame | None, str | None]:
    """The run's training episodes from its monitor file (or None) and the env id in it."""
    files = sorted(folder.glob("*monitor.csv"))
    if not files:
        return None, None
    if len(files) > 1:
        raise AnalysisError(
            f"{folder} holds {len(files)} monitor files ({', '.join(f.name for f in files)}): "
            "runs with several training envs are not supported; remove them to import the "
            "evaluations alone"
        )
    path = files[0]
    with path.open(encoding="utf-8") as f:
        first = f.readline()
    if not first.startswith("#"):
        raise AnalysisError(f"{path} is not an SB3 monitor file: no '#{{...}}' first line")
    try:
        env_id = json.loads(first[1:]).get("env_id")
        raw = pd.read_csv(path, skiprows=1)
    except (ValueError, pd.errors.ParserError) as exc:
        raise AnalysisError(f"cannot read {path}: {exc}") from None
    if not {"r", "l"} <= set(raw.columns):
        raise AnalysisError(f"{path} has no r and l columns (it has {', '.join(raw.columns)})")
    lengths = pd.to_numeric(raw["l"], errors="coerce")
    if lengths.isna().any() or (lengths <= 0).any():
        raise AnalysisError(f"{path}: column l (episode lengths) must be positive integers")
    episodes = pd.DataFrame({
        "episode": np.arange(1, len(raw) + 1),
        "step": lengths.astype(np.int64).cumsum().to_numpy(),
        "return": pd.to_numeric(raw["r"], errors="coerce").to_numpy(dtype=float),
        "length": lengths.astype(np.int64).to_numpy(),
    })
    return episodes, (str(env_id) if env_id else None)


def read_sb3(src: str | Path, *, study: str = SB3_STUDY, variant: str | None = None,
             env: str | None = None) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """The tidy evaluations and (when monitor files are there) the training episodes of
    every ``evaluations.npz`` under ``src`` (a folder, searched recursively, or one file)."""
    src = Path(src)
    if src.is_file():
        files = [src]
    elif src.is_dir():
        files = sorted(src.rglob(SB3_FILE))
    else:
        raise AnalysisError(f"import source {src} does not exist")
    if not files:
        raise AnalysisError(f"no {SB3_FILE} under {src}")
    runs = []
    for path in sorted(files, key=lambda p: _sort_key(p.parent)):
        folder = path.parent
        timesteps, results, eval_lengths = _read_evaluations(path)
        episodes, monitor_env = _read_monitor(folder)
        zoo = RL_ZOO_RUN.match(folder.name)
        run_env = env or (zoo.group("env") if zoo else None) or monitor_env
        if run_env is None:
            raise AnalysisError(
                f"cannot tell the env of {path}: its folder is not named <env>_<N> as in RL "
                "Zoo and has no monitor file; give --env"
            )
        algo = folder.parent.name.strip().lower().replace("_", "-")
        if variant is None and not algo:
            raise AnalysisError(f"cannot tell the algorithm of {path}; give --variant")
        run_variant = variant or f"sb3-{algo}"
        runs.append((run_variant, run_env, path, timesteps, results, episodes, eval_lengths))

    frames, episode_frames, index = [], [], {}
    for run_variant, run_env, path, timesteps, results, episodes, _ in runs:
        seed = index[(run_variant, run_env)] = index.get((run_variant, run_env), -1) + 1
        trial_id = f"{study}/{run_variant}/{run_env}/seed{seed}"
        source = str(path.relative_to(src) if src.is_dir() else path.name)
        ended = None if episodes is None else episodes["step"].to_numpy()
        frames.append(pd.DataFrame({
            "study": study, "variant": run_variant, "env": run_env, "seed": seed,
            "step": timesteps,
            # training episodes finished by each evaluation, when the monitor file says
            "episode": (np.searchsorted(ended, timesteps, side="right").astype(float)
                        if ended is not None else np.nan),
            "eval_return_mean": results.mean(axis=1),
            "eval_return_std": results.std(axis=1),  # over episodes, as the harness's
            "eval_episodes": results.shape[1],
            "trial_id": trial_id,
            "source_file": source,
        }))
        if episodes is not None:
            episode_frames.append(episodes.assign(study=study, variant=run_variant, env=run_env,
                                                  seed=seed, trial_id=trial_id))
    tidy = pd.concat(frames, ignore_index=True)
    tidy.attrs["protocol"] = sb3_protocol(runs)
    episodes_df = None
    if episode_frames:
        episodes_df = pd.concat(episode_frames, ignore_index=True)[
            ["study", "variant", "env", "seed", "trial_id", "episode", "step", "return", "length"]]
        episodes_df = episodes_df.sort_values(RUN_KEYS + ["episode"], kind="mergesort")
    return tidy, episodes_df


def sb3_protocol(runs: list[tuple]) -> dict[str, dict]:
    """env -> what SB3's files tell of how its runs were measured (``algos.protocol``).
    Evaluation episodes: the columns of ``results``. The time limit is not recorded; it is
    inferred from the episode lengths (``ep_lengths``, and the monitor's ``l``) where they
    show it: every evaluation episode ran the same number of steps (none ended before the
    limit), or the longest episode is the env's registered limit (``gym.make``'s, which SB3
    and RL Zoo use) and none is longer; else unknown, with the longest episode seen. The
    reward scale is not recorded: SB3's evaluation sums the Monitor's raw rewards where the
    eval env has one (RL Zoo's has), else whatever the env's wrappers return."""
    out: dict[str, dict] = {}
    for env in dict.fromkeys(r[1] for r in runs):
        mine = [r for r in runs if r[1] == env]
        counts = {int(r[4].shape[1]) for r in mine}
        evals = [r[6] for r in mine if r[6] is not None]
        trains = [r[5]["length"].to_numpy() for r in mine if r[5] is not None]
        lengths = np.concatenate([np.ravel(x) for x in evals + trains]) if evals + trains else None
        protocol = {"max_episode_steps": None, "eval_episodes": counts.pop() if len(counts) == 1
                    else None, "returns": None, "notes": {}}
        if lengths is not None and len(lengths):
            longest = int(lengths.max())
            protocol["longest_episode"] = longest
            eval_lengths = {int(x) for e in evals for x in np.ravel(e)}
            same = eval_lengths == {longest}
            if same or longest == env_time_limit(env):
                protocol["max_episode_steps"] = longest
                protocol["notes"]["max_episode_steps"] = (
                    "inferred: every evaluation episode ran exactly this many steps" if same
                    else "inferred: the longest episode is the env's registered limit")
        protocol["notes"]["returns"] = ("not recorded: SB3 evaluates the Monitor's raw rewards "
                                        "where the eval env has one, else the wrapped env's")
        out[env] = protocol
    return out


def import_sb3(src: str | Path, out: str | Path, *, study: str = SB3_STUDY,
               variant: str | None = None, env: str | None = None,
               command: str | None = None) -> Path:
    """:func:`read_sb3` into ``out/``: tidy.csv, tidy.parquet, episodes.csv (when there are
    monitor files) and meta.json. Returns ``out``."""
    tidy, episodes = read_sb3(src, study=study, variant=variant, env=env)
    protocol = tidy.attrs["protocol"]
    tidy, _ = validate_tidy(tidy, source=str(src))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tidy.to_csv(out / "tidy.csv", index=False, lineterminator="\n")
    tidy.to_parquet(out / "tidy.parquet", index=False)
    if episodes is not None:
        episodes.to_csv(out / "episodes.csv", index=False, lineterminator="\n")
    elif (out / "episodes.csv").is_file():
        (out / "episodes.csv").unlink()  # from an earlier import into the same folder
    first = tidy.drop_duplicates("trial_id")
    meta = {
        "study": study,
        "budget": f"external: Stable-Baselines3 {SB3_FILE} files",
        "seeds": sorted(int(s) for s in tidy["seed"].unique()),
        "steps": int(tidy["step"].max()),
        "episodes": None,
        "envs": list(pd.unique(tidy["env"])),
        "variants": list(pd.unique(tidy["variant"])),
        "factors": [],
        "eval": {"episodes": sorted(int(n) for n in tidy["eval_episodes"].unique())},
        "protocol": protocol,
        "runs": dict(zip(first["trial_id"], first["source_file"], strict=True)),
        "command": command or f"python -m analysis import {src} --out {out}",
        "machine": {"source": f"{SB3_FILE} files under {src}; their machine is not recorded"},
        "started": None,
        "finished": None,
        "wall_time_s": None,
    }
    (out / "meta.json").write_text(meta_text(meta), encoding="utf-8")
    return out


def import_any(src: str | Path, out: str | Path, *, fmt: str = "auto", study: str | None = None,
               variant: str | None = None, env: str | None = None,
               command: str | None = None) -> tuple[Path, str]:
    """``python -m analysis import``: the FORK authors' CSVs or SB3's evaluations.npz
    (``fmt`` ``auto`` tells them apart). Returns the folder written and the format."""
    if fmt not in FORMATS:
        raise AnalysisError(f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    if not Path(src).exists():
        raise AnalysisError(f"import source {src} does not exist")
    fmt = detect_format(src) if fmt == "auto" else fmt
    if fmt == "fork-authors":
        given = [f"--{k}" for k, v in (("study", study), ("variant", variant), ("env", env)) if v]
        if given:
            raise AnalysisError(f"{', '.join(given)} apply to {SB3_FILE} imports only; the "
                                "FORK authors' files name their own runs")
        return import_results(src, out, command=command), fmt
    for name, value in (("study", study), ("variant", variant), ("env", env)):
        if value is not None and not value.strip():
            raise AnalysisError(f"--{name} must not be empty")
    return import_sb3(src, out, study=study or SB3_STUDY, variant=variant, env=env,
                      command=command), fmt
