"""Finished runs that no committed report holds yet, kept beside the reports:
``python -m ablations keep RUNS --out reports/pending-runs``.

A study that takes days reaches a report in steps: the design card's looks, and the
baseline seeds trained ahead of them. Until its look ends, a finished run exists only in its
run folder, outside the repository, and a lost machine loses it. This exports (as
``python -m ablations export`` does) each experiment below RUNS that has a finished run whose
trial is in no tidy table under REPORTS, into ``OUT/<its path below RUNS>/<experiment id>``,
and writes ``OUT/README.md`` listing them. ``--reuse reports`` then finds those runs, so a
new machine trains only what never finished. A kept folder whose finished runs are all in
a report (its look has been reported) is removed; one whose experiment is gone from RUNS
stays while any of its runs is unreported. A kept folder is rewritten only when its
experiment has finished another run: the rows of runs still training are those of the
export that wrote it.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ablations.snapshot import export_experiment
from ablations.storage import IDENTITY_FILE
from ablations.studies import PlanError

README = "README.md"
# A run, as every table that holds it names it: a reused run keeps its trial id, env and
# seed, while its variant takes the reusing study's name.
RUN_KEY = ["trial_id", "env", "seed"]


@dataclass(frozen=True)
class Kept:
    folder: Path  # below OUT
    study: str
    unreported: tuple[str, ...]  # run names (variant/env/seed) of the finished, unreported runs
    source: str  # the experiment it was exported from


def experiments(runs: Path) -> list[Path]:
    """The experiment folders of ``python -m ablations run`` below ``runs``."""
    return sorted(p.parent for p in runs.rglob(IDENTITY_FILE))


def reported_runs(reports: Path, exclude: Path) -> set[tuple]:
    """(trial id, env, seed) of every run in a tidy table under ``reports``, outside
    ``exclude``."""
    found: set[tuple] = set()
    for path in reports.rglob("tidy.csv"):
        if path.resolve().is_relative_to(exclude.resolve()):
            continue
        tidy = pd.read_csv(path)
        if set(RUN_KEY) <= set(tidy.columns):
            found.update(_keys(tidy))
    return found


def _keys(tidy: pd.DataFrame) -> set[tuple]:
    return {(str(t), str(e), int(s)) for t, e, s in tidy[RUN_KEY].drop_duplicates().itertuples(
        index=False)}


def unreported(folder: Path, reported: set[tuple]) -> tuple[str, ...]:
    """The finished runs of an exported folder that no report holds, by run name."""
    tidy = pd.read_csv(folder / "tidy.csv")
    if tidy.empty or "status" not in tidy.columns:
        return ()
    finished = tidy[tidy["status"] == "finished"]
    names = {f"{v}/{e}/s{int(s)}" for t, v, e, s in finished[
        ["trial_id", "variant", "env", "seed"]].drop_duplicates().itertuples(index=False)
        if (str(t), str(e), int(s)) not in reported}
    return tuple(sorted(names))


def experiment_id(folder: Path) -> str:
    """The id Tune gave the experiment's trials (``dfadd`` of ``dfadd_00000``), which tells
    a resumed experiment (the same id) from a new one in the same place."""
    ids = pd.read_csv(folder / "tidy.csv", usecols=["trial_id"])["trial_id"].astype(str)
    return sorted(ids)[0].rsplit("_", 1)[0]


def check_folders(runs: Path, reports: Path) -> None:
    """Refuse, before anything is written, folders that cannot be what they name."""
    if not runs.is_dir():
        raise PlanError(f"RUNS {runs} is not a folder (give the --out of python -m ablations "
                        "run, e.g. ../runs/sequential)")
    if not experiments(runs):
        raise PlanError(f"RUNS {runs} holds no experiment of python -m ablations run (no "
                        f"{IDENTITY_FILE} below it)")
    if not reports.is_dir():
        raise PlanError(f"--reports {reports} is not a folder (the committed reports: reports)")


def keep(runs: Path, out: Path, reports: Path, command: str,
         echo: Callable[[str], None] = lambda line: None) -> list[Kept]:
    """Bring OUT up to date with RUNS (see the module docstring); return what OUT keeps.
    ``echo`` gets a line for each experiment that cannot be exported, and why."""
    check_folders(runs, reports)
    reported = reported_runs(reports, exclude=out)
    out.mkdir(parents=True, exist_ok=True)
    for experiment in experiments(runs):
        with tempfile.TemporaryDirectory() as tmp:
            try:
                export_experiment(experiment, tmp, command)
            except PlanError as exc:  # e.g. not past its first session yet: nothing finished
                echo(f"skipped {experiment}: {exc}")
                continue
            if not unreported(Path(tmp), reported):
                continue
            target = out / experiment.relative_to(runs) / experiment_id(Path(tmp))
            (Path(tmp) / "tidy.parquet").unlink(missing_ok=True)  # the CSV is the record
            if _same_runs(target, Path(tmp)):
                continue  # nothing new: keep the folder as it is (and its export's time)
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(tmp, target)
    kept = []
    for meta_path in sorted(out.rglob("meta.json")):
        folder = meta_path.parent
        names = unreported(folder, reported)
        if not names:  # every run of it is in a report now
            shutil.rmtree(folder)
            continue
        meta = json.loads(meta_path.read_text())
        exported = meta.get("exported") or {}
        kept.append(Kept(folder.relative_to(out), str(meta["study"]), names,
                         str(exported.get("from", ""))))
    _remove_empty_folders(out)
    (out / README).write_text(readme_text(kept, command))
    return kept


def _same_runs(kept: Path, exported: Path) -> bool:
    """Whether a kept folder already holds the finished runs of a new export of its
    experiment, row for row. Runs still training are left out of the comparison: their rows
    grow at every evaluation, and rewriting the folder for them would churn a committed copy
    whose only use is its finished runs."""
    if not all((kept / name).is_file() for name in ("tidy.csv", "episodes.csv", "trials.csv")):
        return False
    return all(_finished_rows(kept, name).equals(_finished_rows(exported, name))
               for name in ("tidy.csv", "episodes.csv"))


def _finished_rows(folder: Path, name: str) -> pd.DataFrame:
    """The rows of ``folder/name`` that belong to its finished runs, as written (text)."""
    tidy = pd.read_csv(folder / "tidy.csv", dtype=str, keep_default_na=False)
    finished = set(tidy.loc[tidy["status"] == "finished", "trial_id"])
    table = tidy if name == "tidy.csv" else pd.read_csv(folder / name, dtype=str,
                                                        keep_default_na=False)
    return table[table["trial_id"].isin(finished)].reset_index(drop=True)


def _remove_empty_folders(out: Path) -> None:
    for folder in sorted((p for p in out.rglob("*") if p.is_dir()), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()


def readme_text(kept: list[Kept], command: str) -> str:
    lines = [
        "# Finished runs not yet in a report",
        "",
        "Each folder below is the exported tables (`tidy.csv`, `episodes.csv`, `trials.csv`, "
        "`configs.json`, `meta.json`) of an experiment still running or waiting for its look, "
        "with at least one finished run that no report under `reports/` holds yet. "
        "`python -m ablations run ... --reuse reports` takes those runs, so they are not "
        "trained again on another machine. Written by:",
        "",
        f"```\n{command}\n```",
        "",
    ]
    if not kept:
        return "\n".join(lines + ["Every finished run is in a report.", ""])
    lines += ["| folder | study | finished runs not in a report | exported from |",
              "|---|---|---|---|"]
    lines += [f"| `{k.folder}` | {k.study} | {', '.join(k.unreported)} | `{k.source}` |"
              for k in kept]
    return "\n".join(lines + [""])
