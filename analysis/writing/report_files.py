"""The files of a report folder, for the study report and the walker report alike: writing
the folder (README.md, CSVs, figures and the inputs copied in, so that it regenerates from
itself) and the byte comparison of ``check`` and ``walker-check``."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import pandas as pd

from algos.cli import prepare_folder, remove_created

from ..numbers import formats
from ..numbers.load import Study


def write_folder(
    out: str | Path,
    readme: str,
    tables: Mapping[str, pd.DataFrame | None],
    *,
    inputs: Study | None = None,
    figures: Mapping[str, Callable[[Path], Path]] | None = None,
    prune_figures: bool = False,
    write_to: str | Path | None = None,
) -> Path:
    """Write a report folder: README.md, one CSV per table (a table of None removes its
    file, stale from an earlier report of another shape), ``figures/<name>`` drawn by each
    of ``figures`` (None: none drawn) and, when ``inputs`` is given, a copy of that study's
    tables. ``prune_figures`` removes the PNGs in ``figures/`` that are not drawn.

    The new files are written to a hidden scratch folder inside ``out`` first and moved
    in once all are written, so a failure on the way (a full disk) leaves ``out`` as it
    was. ``write_to`` writes elsewhere (``check``'s scratch folder), without the inputs.
    Returns the folder written."""
    if write_to is not None:
        return _write_files(Path(write_to), readme, tables, figures, prune_figures)
    out = Path(out)
    created = prepare_folder(out, "--out")
    try:
        with tempfile.TemporaryDirectory(prefix=".writing-", dir=out) as scratch:
            staged = _write_files(Path(scratch), readme, tables, figures, prune_figures=False)
            _move_into(staged, out, tables, figures if prune_figures else None)
    except BaseException:
        remove_created(created)  # a new folder goes again; an old one is as it was
        raise
    if inputs is not None:
        copy_inputs(inputs, out)
    return out


def _write_files(target: Path, readme: str, tables: Mapping[str, pd.DataFrame | None],
                 figures: Mapping[str, Callable[[Path], Path]] | None,
                 prune_figures: bool) -> Path:
    target.mkdir(parents=True, exist_ok=True)
    if figures is not None:
        if prune_figures:
            for stale in sorted((target / "figures").glob("*.png")):
                if stale.name not in figures:
                    stale.unlink()
        for name, draw in figures.items():
            draw(target / "figures" / name)
    for name, table in tables.items():
        if table is not None:
            formats.write_csv(table, target / name)
        elif (target / name).is_file():
            (target / name).unlink()
    (target / "README.md").write_text(readme, encoding="utf-8", newline="\n")
    return target


def _move_into(staged: Path, out: Path, tables: Mapping[str, pd.DataFrame | None],
               drawn: Mapping[str, object] | None) -> None:
    """Move the files written in ``staged`` into ``out`` (README.md last) and remove what
    they make stale there: a table of None, and with ``drawn`` the PNGs not drawn."""
    if drawn is not None:
        for stale in sorted((out / "figures").glob("*.png")):
            if stale.name not in drawn:
                stale.unlink()
    for name, table in tables.items():
        if table is None:
            (out / name).unlink(missing_ok=True)
    files = sorted((p for p in staged.rglob("*") if p.is_file()),
                   key=lambda p: p.name == "README.md")
    for path in files:
        dest = out / path.relative_to(staged)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(path, dest)


def check_folder(
    out: str | Path, names: Iterable[str], regenerate: Callable[[str], Path]
) -> list[str]:
    """Regenerate a report into a scratch folder (``regenerate(folder)`` writes it there
    without figures, its README.md describing ``out``) and compare the files ``names`` with
    ``out``'s byte for byte, and that every figure README.md shows is in ``out``. One entry
    per problem; empty when up to date."""
    out = Path(out)
    problems = []
    with tempfile.TemporaryDirectory(prefix="analysis-check-") as tmp:
        fresh = regenerate(tmp)
        for name in names:
            new_path, old_path = fresh / name, out / name
            if not new_path.is_file() and not old_path.is_file():
                continue
            if not old_path.is_file():
                problems.append(f"{name} missing")
            elif not new_path.is_file():
                problems.append(f"{name} should not exist")
            else:
                old, new = old_path.read_bytes(), new_path.read_bytes()
                if old != new:
                    problems.append(f"{name} differs (first at line {first_difference(old, new)})")
        readme = (fresh / "README.md").read_text(encoding="utf-8")
    for line in readme.splitlines():
        if line.startswith("![") and "](figures/" in line:
            figure = line.split("](", 1)[1].rstrip(")")
            if not (out / figure).is_file():
                problems.append(f"{figure} missing")
    return problems


def copy_inputs(study: Study, out: Path) -> None:
    """Put the tidy table (and meta.json, episodes.csv) in the report folder, so the report
    regenerates from committed files."""
    target = out / "tidy.csv"
    if study.source.resolve() != target.resolve():
        if study.source.suffix == ".csv":
            shutil.copyfile(study.source, target)
        else:
            formats.write_csv_exact(study.tidy, target)
    folder = study.source.parent
    if folder.resolve() == out.resolve():
        return
    for name in ("meta.json", "episodes.csv"):
        if (folder / name).is_file():
            shutil.copyfile(folder / name, out / name)
        elif (out / name).is_file():
            (out / name).unlink()  # stale, from another study: it would be read on regeneration
    if study.episodes is not None and not (folder / "episodes.csv").is_file():
        formats.write_csv_exact(study.episodes, out / "episodes.csv")


def first_difference(old: bytes, new: bytes) -> int:
    old_lines, new_lines = old.splitlines(), new.splitlines()
    for i, (x, y) in enumerate(zip(old_lines, new_lines, strict=False), start=1):
        if x != y:
            return i
    return min(len(old_lines), len(new_lines)) + 1
