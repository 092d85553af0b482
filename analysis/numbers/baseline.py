"""An imported baseline beside a study: ``python -m analysis report RESULTS --out DIR
--baseline-from IMPORTED``.

The imported runs (a folder written by ``python -m analysis import``, e.g. SB3 TD3 from
RL Zoo's ``evaluations.npz``) join the study's tidy table as extra variants on the envs
the study has; their training episodes join ``episodes.csv`` when they have them. The
joined tables are written into the report folder (``tidy.csv``, ``episodes.csv``,
``meta.json``, which gains an ``external`` entry naming the imported folder and the command
that made it) and the report is made from there, so it regenerates from its own folder like
any other. The first imported variant is the baseline unless ``--baseline`` says otherwise.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from algos.protocol import compare, refusal, study_protocols
from algos.schema import TIDY_OPTIONAL, TIDY_REQUIRED, meta_text

from .errors import AnalysisError
from .formats import display_path, write_csv_exact
from .load import load_study

EPISODE_COLUMNS = ("variant", "env", "seed", "trial_id", "episode", "step", "return", "length")


def join_external(results: str | Path, external: str | Path, out: str | Path,
                  allow_mismatch: bool = False) -> tuple[Path, list[str]]:
    """Write the study at ``results`` joined with the imported runs at ``external`` into
    ``out`` (see the module docstring). Returns the joined tidy table's path and the
    imported variants, in their order. Runs measured differently (``algos.protocol``) are
    refused unless ``allow_mismatch``; the joined meta.json's ``comparability`` then names
    each mismatch, and what neither side records, for the report's verdicts."""
    study, other = load_study(results), load_study(external)
    tidy, theirs = study.tidy, other.tidy
    name = str(tidy["study"].iloc[0])
    clash = sorted(set(theirs["variant"]) & set(tidy["variant"]))
    if clash:
        raise AnalysisError(
            f"imported variant(s) {', '.join(clash)} are also variants of study {name}; "
            "import again with --variant NAME (e.g. sb3-td3)")
    envs = list(pd.unique(tidy["env"]))
    theirs = theirs[theirs["env"].isin(envs)]
    if theirs.empty:
        raise AnalysisError(
            f"the imported runs are on {', '.join(pd.unique(other.tidy['env']))}; study "
            f"{name} is on {', '.join(envs)}: no env in common")
    variants = list(pd.unique(theirs["variant"]))
    shared = [e for e in envs if e in set(theirs["env"])]
    mismatches, unknowns = compare(
        f"study {name}", study_protocols(study.meta, shared),
        ", ".join(variants), study_protocols(other.meta, shared))
    if mismatches and not allow_mismatch:
        raise AnalysisError(refusal(mismatches))
    columns = [c for c in (*TIDY_REQUIRED, *TIDY_OPTIONAL) if c in theirs.columns]
    joined = pd.concat([tidy, theirs[columns].assign(study=name)], ignore_index=True)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv_exact(joined, out / "tidy.csv")
    parts = [] if study.episodes is None else [study.episodes]
    if other.episodes is not None:
        mine = other.episodes[other.episodes["env"].isin(envs)]
        parts.append(mine[[c for c in EPISODE_COLUMNS if c in mine.columns]].assign(study=name))
    if parts:
        write_csv_exact(pd.concat(parts, ignore_index=True), out / "episodes.csv")
    elif (out / "episodes.csv").is_file():
        (out / "episodes.csv").unlink()  # stale: it would be read with the joined table
    meta = dict(study.meta or {"study": name})
    if meta.get("variants"):
        meta["variants"] = list(meta["variants"]) + variants
    source = other.meta or {}
    meta["external"] = [*meta.get("external", []), {
        "variants": variants,
        "envs": list(pd.unique(theirs["env"])),
        "source": display_path(external),
        "budget": source.get("budget"),
        "command": source.get("command"),
    }]
    if mismatches or unknowns:
        meta["comparability"] = {"variants": variants, "mismatches": mismatches,
                                 "unknown": unknowns}
    (out / "meta.json").write_text(meta_text(meta), encoding="utf-8")
    return out / "tidy.csv", variants
