"""The files of a report folder: the inputs copied in so that it regenerates from itself,
and the byte comparison ``check`` uses."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd

from .load import Study


def copy_inputs(study: Study, out: Path) -> None:
    """Put the tidy table (and meta.json, episodes.csv) in the report folder, so the report
    regenerates from committed files."""
    target = out / "tidy.csv"
    if study.source.resolve() != target.resolve():
        if study.source.suffix == ".csv":
            shutil.copyfile(study.source, target)
        else:
            write_csv_exact(study.tidy, target)
    folder = study.source.parent
    if folder.resolve() == out.resolve():
        return
    for name in ("meta.json", "episodes.csv"):
        if (folder / name).is_file():
            shutil.copyfile(folder / name, out / name)
        elif (out / name).is_file():
            (out / name).unlink()  # stale, from another study: it would be read on regeneration
    if study.episodes is not None and not (folder / "episodes.csv").is_file():
        write_csv_exact(study.episodes, out / "episodes.csv")


def write_csv_exact(df: pd.DataFrame, path: Path) -> None:
    df.to_csv(path, index=False, lineterminator="\n")  # full precision: this is input data


def first_difference(old: bytes, new: bytes) -> int:
    old_lines, new_lines = old.splitlines(), new.splitlines()
    for i, (x, y) in enumerate(zip(old_lines, new_lines, strict=False), start=1):
        if x != y:
            return i
    return min(len(old_lines), len(new_lines)) + 1
