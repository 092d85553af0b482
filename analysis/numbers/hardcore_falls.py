"""Where each arm fails on Hardcore: the episodes of ``python -m algos.tools.falls`` (``falls.csv``,
``courses.csv`` and ``falls.json`` in the report folder) summed up per arm and actor.

- ``outcomes``: per variant and actor, how the episodes ended (fell, time-limited,
  finished) with Clopper-Pearson 95% intervals, and how far along the course they got;
- ``obstacles``: per variant, actor and obstacle kind (and, in ``detail`` rows, kind and
  size): the obstacles reached (passed, or where the episode ended), the falls there and
  the falls per obstacle reached, with its interval; ``none`` counts the falls on open
  ground;
- ``by_run``: the same outcomes per run and actor.

Every interval treats the episodes (or obstacles) as independent draws for these actors on
these courses: it says how well the courses measure these two or four actors, not how
another training seed would do.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from algos.schema import run_name

from .errors import AnalysisError
from .intervals import fraction_ci
from .load import listed, read_meta, read_table

FALLS_FILE, COURSES_FILE, FALLS_META = "falls.csv", "courses.csv", "falls.json"
OUTCOMES = ("fell", "time-limited", "finished")
ACTORS = ("best", "final")
KINDS = ("stump", "stairs", "pit")
FALL_COLUMNS = ("variant", "seed", "actor", "actor_step", "course", "course_seed", "return",
                "length", "outcome", "course_fraction", "obstacle", "obstacle_size",
                "obstacles_passed")


@dataclass
class Falls:
    """The fall evaluation of a report folder, summed up."""

    episodes: pd.DataFrame
    courses: pd.DataFrame
    meta: dict
    outcomes: pd.DataFrame
    obstacles: pd.DataFrame
    by_run: pd.DataFrame


def coverage_warnings(falls: Falls, runs: pd.DataFrame) -> list[str]:
    """What the fall tables leave out or take in beside the study's ``runs`` (its variant,
    env and seed columns): its runs on the envs the evaluation covers that have no episodes
    of an actor the evaluation walked (``falls.json``'s ``actors``; the tables pool the runs
    they have), and evaluated runs it does not have."""
    ep, actors = falls.episodes, tuple(falls.meta.get("actors") or ACTORS)
    keys = ["variant", "env", "seed"] if "env" in ep else ["variant", "seed"]
    study = runs[keys].drop_duplicates()
    if "env" in ep:
        study = study[study["env"].isin(set(ep["env"]))]
    done = set(ep[keys + ["actor"]].drop_duplicates().itertuples(index=False, name=None))

    def name(key: tuple) -> str:
        return run_name(key[0], key[1], key[2]) if len(key) == 3 else f"{key[0]}/s{key[1]}"

    lacking = []
    for key in study.itertuples(index=False, name=None):
        gone = [a for a in actors if (*key, a) not in done]
        if gone:
            one = "" if len(gone) == len(actors) else f" (its {gone[0]} actor)"
            lacking.append(name(key) + one)
    evaluated = {k[:-1] for k in done}
    extra = sorted(evaluated - set(study.itertuples(index=False, name=None)), key=str)
    out = []
    if lacking:
        out.append(f"the fall evaluation ({FALLS_FILE}) has no episodes of {len(lacking)} of "
                   f"{len(study)} runs: {listed(lacking)}; its tables pool the runs it has "
                   "(python -m algos.tools.falls with --reuse adds the others)")
    if extra:
        out.append(f"the fall evaluation ({FALLS_FILE}) has {len(extra)} run(s) this study does "
                   f"not: {listed([name(k) for k in extra])}; its tables count them in the "
                   "arm of the same name")
    return out


def _fraction(k: int, n: int) -> dict:
    low, high = fraction_ci(k, n) if n else (np.nan, np.nan)
    return {"fraction": k / n if n else np.nan, "ci_low": float(low), "ci_high": float(high)}


def _outcome_row(group: pd.DataFrame) -> dict:
    row = {"episodes": len(group), "runs": group["seed"].nunique()}
    for outcome in OUTCOMES:
        k = int((group["outcome"] == outcome).sum())
        f = _fraction(k, len(group))
        key = outcome.replace("-", "_")
        row.update({key: k, f"{key}_rate": f["fraction"], f"{key}_ci_low": f["ci_low"],
                    f"{key}_ci_high": f["ci_high"]})
    distance = group["course_fraction"]
    row.update({"distance_mean": distance.mean(), "distance_q25": distance.quantile(0.25),
                "distance_median": distance.median(), "distance_q75": distance.quantile(0.75),
                "return_mean": group["return"].mean()})
    return row


def _grouped(df: pd.DataFrame, keys: list[str], row) -> pd.DataFrame:
    rows = [{**dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True)), **row(g)}
            for key, g in df.groupby(keys, sort=False)]
    return pd.DataFrame(rows)


def reached_obstacles(episodes: pd.DataFrame, courses: pd.DataFrame) -> pd.DataFrame:
    """One row per obstacle each episode reached: those it passed, and the one it fell or
    stopped at (``ended_here``, ``fell_here``)."""
    merged = episodes.reset_index(names="episode_row").merge(
        courses[["course", "number", "kind", "size"]], on="course", how="left")
    at = pd.to_numeric(merged["obstacle_number"], errors="coerce")
    ended_here = merged["number"] == at
    reached = (merged["number"] <= merged["obstacles_passed"]) | ended_here
    out = merged[reached].assign(ended_here=ended_here[reached])
    out["fell_here"] = out["ended_here"] & (out["outcome"] == "fell")
    return out


def _obstacle_rows(episodes: pd.DataFrame, courses: pd.DataFrame) -> pd.DataFrame:
    reached = reached_obstacles(episodes, courses)
    rows = []
    for (variant, actor), group in episodes.groupby(["variant", "actor"], sort=False):
        mine = reached[(reached["variant"] == variant) & (reached["actor"] == actor)]
        falls = int((group["outcome"] == "fell").sum())
        strata = [(kind, "", mine["kind"] == kind) for kind in KINDS]
        strata += [(kind, size, (mine["kind"] == kind) & (mine["size"] == size))
                   for kind in KINDS for size in sorted(courses.loc[courses["kind"] == kind,
                                                                      "size"].unique())]
        for kind, size, chosen in strata:
            n, k = int(chosen.sum()), int(mine.loc[chosen, "fell_here"].sum())
            f = _fraction(k, n)
            rows.append({"variant": variant, "actor": actor, "kind": kind, "size": size,
                         "reached": n, "falls": k, "falls_per_reached": f["fraction"],
                         "ci_low": f["ci_low"], "ci_high": f["ci_high"],
                         "share_of_falls": k / falls if falls else np.nan})
        open_ground = int(((group["outcome"] == "fell") & (group["obstacle"] == "none")).sum())
        rows.append({"variant": variant, "actor": actor, "kind": "none", "size": "",
                     "reached": np.nan, "falls": open_ground, "falls_per_reached": np.nan,
                     "ci_low": np.nan, "ci_high": np.nan,
                     "share_of_falls": open_ground / falls if falls else np.nan})
    return pd.DataFrame(rows)


def _read(folder: Path, name: str) -> pd.DataFrame:
    table = read_table(folder / name)
    missing = [c for c in (FALL_COLUMNS if name == FALLS_FILE else ("course", "number", "kind",
                                                                      "size")) if c not in table]
    if missing:
        raise AnalysisError(f"{folder / name} lacks column(s) {', '.join(missing)}; write it "
                            "with python -m algos.tools.falls")
    return table


def load_falls(folder: str | Path, variants: list[str] | None = None) -> Falls | None:
    """The fall evaluation in ``folder`` (None when it has no ``falls.csv``), its arms in
    the order of ``variants`` (None: the order falls.csv has them in)."""
    folder = Path(folder)
    if not (folder / FALLS_FILE).is_file():
        return None
    episodes = _read(folder, FALLS_FILE)
    if not (folder / COURSES_FILE).is_file():
        raise AnalysisError(f"{folder / FALLS_FILE} has no {COURSES_FILE} beside it; write "
                            "both with python -m algos.tools.falls")
    courses = _read(folder, COURSES_FILE)
    bad = sorted(set(episodes["outcome"]) - set(OUTCOMES))
    if bad:
        raise AnalysisError(f"{folder / FALLS_FILE}: unknown outcome {bad[0]!r}; valid: "
                            f"{', '.join(OUTCOMES)}")
    episodes["obstacle_size"] = episodes["obstacle_size"].astype(object).fillna("").astype(str)
    courses["size"] = courses["size"].astype(object).fillna("").astype(str)
    order = {v: i for i, v in enumerate(variants or dict.fromkeys(episodes["variant"]))}
    episodes = episodes.assign(_v=episodes["variant"].map(order).fillna(len(order)),
                               _a=episodes["actor"].map({a: i for i, a in enumerate(ACTORS)}))
    episodes = episodes.sort_values(["_v", "_a", "seed", "course"], kind="mergesort")
    episodes = episodes.drop(columns=["_v", "_a"]).reset_index(drop=True)
    return Falls(
        episodes=episodes, courses=courses, meta=read_meta(folder, FALLS_META) or {},
        outcomes=_grouped(episodes, ["variant", "actor"], _outcome_row),
        obstacles=_obstacle_rows(episodes, courses),
        by_run=_grouped(episodes, ["variant", "seed", "actor"],
                        lambda g: {"actor_step": g["actor_step"].iloc[0], **_outcome_row(g)}),
    )
