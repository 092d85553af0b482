"""The skeleton every report shares. A report kind is (analyse, sections, tables, figures):
from those this module writes the folder (README.md with its title, the lines that
regenerate and check it, Warnings, Figures and Files; one CSV per table; the figures; a copy
of the inputs) and checks a committed folder against a fresh regeneration byte for byte: the
same tables and options give the same README.md and CSVs. The README's regenerate line is
the one record of how a report is made: ``python -m analysis regenerate`` reads it back."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from algos.cli import prepare_folder, remove_created

from ..numbers import formats
from ..numbers.errors import AnalysisError
from ..numbers.load import Study
from . import markdown as md

# The check twin of each writing command (python -m analysis COMMAND ...).
CHECK = {"report": "check", "walker": "walker-check", "hardcore": "hardcore-check"}
COMMAND = re.compile(rf"^python -m analysis ({'|'.join(CHECK)}) (.+)$", re.MULTILINE)
# Where a kind's sections place the two parts the skeleton writes.
WARNINGS, FIGURES = "<warnings>", "<figures>"
# Every table a report may write and what it holds, for README.md's Files; the check
# compares each (a table a report does not write must be absent from its folder).
NOTES = {
    "scores.csv": "per run", "aggregates.csv": "per variant and env",
    "comparisons.csv": "against the baseline", "effects.csv": "2x2 effects",
    "claims.csv": "the study's claims, tests and verdicts",
    "arms.csv": "each arm against the baseline on four scores",
    "learning_curves.csv": "IQM and CI per evaluation step",
    "milestones.csv": "one row per run", "progress.csv": "where each planned run stands",
    "evidence.csv": "what a test of the arms would need",
    "fall_outcomes.csv": "how the fall courses ended, per arm and actor",
    "fall_obstacles.csv": "falls per obstacle reached", "falls_by_run.csv": "the falls per run",
    "verdicts.csv": "every test's verdict, one record each",
    "equal_steps.csv": "each arm against the baseline at equal env steps",
    "logged_terms.csv": "what the varied components logged, per arm and third of the runs",
    "headline.csv": "what README.md's headline and the reports' index quote",
}


@dataclass(frozen=True)
class Figure:
    file: str
    title: str
    caption: str
    draw: Callable[[Path], Path] | None  # None: not drawn, the caption says why


@dataclass(frozen=True)
class ReportKind:
    """What makes one kind of report: ``command`` (``python -m analysis COMMAND``), the
    flags that remake it from an analysis, its title, its sections (with :data:`WARNINGS`
    and :data:`FIGURES` where those go), its tables (None: a table it has no data for, so
    its file is removed) and its figures; ``inputs`` the files beside the tidy table it is
    made from."""

    command: str
    flags: Callable[[Any], str]
    title: Callable[[Any], str]
    sections: Callable[[Any, Path], list[str]]
    tables: Callable[[Any, Path], Mapping[str, pd.DataFrame | None]]
    figures: Callable[[Any, Path], list[Figure]]
    inputs: Callable[[Any], list[str]] = field(default=lambda _a: [])
    preface: Callable[[Any], list[str]] = field(default=lambda _a: [])  # under the title


def readme(kind: ReportKind, a, out: str | Path, plan: list[Figure],
           tables: Mapping[str, pd.DataFrame | None], source: str | Path | None = None) -> str:
    """README.md of the report ``a`` in folder ``out``; ``source`` names the tidy table it
    was made from when the folder does not hold a copy (None: it does)."""
    out_text, flags = md.display_path(out), kind.flags(a)
    inputs = ["tidy.csv", *(["episodes.csv"] if a.study.episodes is not None else []),
              *(["meta.json"] if a.study.meta is not None else []), *kind.inputs(a)]
    args = (f"{out_text}/tidy.csv" if source is None else md.display_path(source)) + \
        f" --out {out_text}" + (f" {flags}" if flags else "")
    made = (f"the tables in this folder ({', '.join(f'`{x}`' for x in inputs)})"
            if source is None else f"the tidy table `{md.display_path(source)}`")
    parts = [f"# {kind.title(a)}", *kind.preface(a),
             md.text("regenerate", command=kind.command, made=made, args=args,
                     check=CHECK[kind.command])]
    for section in kind.sections(a, Path(out)):
        if section == WARNINGS:
            section = "## Warnings\n\n" + ("\n".join(f"- {w}" for w in a.warnings) or "None.")
        elif section == FIGURES:
            section = "\n\n".join(["## Figures", *(line for f in plan for line in [
                f"### {f.title}", f.caption,
                *([f"![{f.title}](figures/{f.file})"] if f.draw is not None else [])])])
        parts.append(section)
    written = [f"`{name}` ({NOTES[name]})" for name, t in tables.items() if t is not None]
    parts.append("## Files\n\n" + ", ".join(written) + "; floats to 6 significant digits "
                 "(columns in `analysis/README.md`)"
                 + ("; the inputs named above" if source is None else "") + "; and `figures/`.")
    return "\n\n".join(p for p in parts if p) + "\n"


def write(kind: ReportKind, a, out: str | Path, *, source: str | Path | None = None,
          render_figures: bool = True, write_to: str | Path | None = None,
          say: Callable[[str], None] = lambda _line: None) -> Path:
    """Write the report ``a`` of ``kind`` to ``out``: README.md, one CSV per table (a table
    of None removes its file, stale from an earlier report of another shape), its figures
    (the PNGs not drawn are removed) and, ``source`` None, a copy of its inputs. ``say(line)``
    hears of each figure drawn. Returns the folder written.

    The new files are written to a hidden scratch folder inside ``out`` first and moved in
    once all are written, so a failure on the way (a full disk) leaves ``out`` as it was.
    ``write_to`` writes the files there instead, without the inputs, while README.md still
    describes ``out`` (the check's scratch folder)."""
    plan, tables = kind.figures(a, Path(out)), kind.tables(a, Path(out))
    text = readme(kind, a, out, plan, tables, source)  # bad input fails before writing
    drawn = [f for f in plan if f.draw is not None] if render_figures else []
    say(f"writing {md.display_path(out)}" + (f", {len(drawn)} figures" if drawn else ""))

    def announced(i: int, f: Figure) -> Callable[[Path], Path]:
        def draw(path: Path) -> Path:
            say(f"drawing figure {i} of {len(drawn)}: {f.file}")
            return f.draw(path)
        return draw

    figures = {f.file: announced(i, f) for i, f in enumerate(drawn, 1)} if render_figures else None
    if write_to is not None:
        return _write_files(Path(write_to), text, tables, figures)
    out = Path(out)
    created = prepare_folder(out, "--out")
    try:
        with tempfile.TemporaryDirectory(prefix=".writing-", dir=out) as scratch:
            _move_into(_write_files(Path(scratch), text, tables, figures), out, tables, figures)
    except BaseException:
        remove_created(created)  # a new folder goes again; an old one is as it was
        raise
    if source is None:
        copy_inputs(a.study, out)
    return out


def timed(progress: Callable[[str], None] | None) -> Callable[[str], None]:
    """``progress`` with each stage prefixed by the seconds since the report started."""
    if progress is None:
        return lambda _stage: None
    start = time.perf_counter()
    return lambda stage: progress(f"report: [{time.perf_counter() - start:5.1f} s] {stage}")


def check(out: str | Path, regenerate: Callable[[str], Path]) -> list[str]:
    """Regenerate a report into a scratch folder (``regenerate(folder)`` writes it there
    without figures, its README.md describing ``out``) and compare README.md and the
    tables (:data:`NOTES`) with ``out``'s byte for byte, and that every figure README.md
    shows is in ``out``. One entry per problem; empty when up to date."""
    out = Path(out)
    problems = []
    with tempfile.TemporaryDirectory(prefix="analysis-check-") as tmp:
        fresh = regenerate(tmp)
        for name in ("README.md", *NOTES):
            new_path, old_path = fresh / name, out / name
            if not new_path.is_file() and not old_path.is_file():
                continue
            if not old_path.is_file():
                problems.append(f"{name} missing")
            elif not new_path.is_file():
                problems.append(f"{name} should not exist")
            elif (old := old_path.read_bytes()) != (new := new_path.read_bytes()):
                problems.append(f"{name} differs (first at line {first_difference(old, new)})")
        text = (fresh / "README.md").read_text(encoding="utf-8")
    for figure in re.findall(r"^!\[.*?\]\((figures/.*)\)$", text, re.MULTILINE):
        if not (out / figure).is_file():
            problems.append(f"{figure} missing")
    return problems


def checker(write: Callable[..., Path]) -> Callable[..., list[str]]:
    """The check of a report's ``write(results, out, ...)``: :func:`check` of the report
    that the same arguments write into a scratch folder, without figures."""
    def check_report(results, out, *args, **kwargs) -> list[str]:
        return check(out, lambda scratch: write(results, out, *args, **kwargs,
                                                render_figures=False, write_to=scratch))

    return check_report


def first_difference(old: bytes, new: bytes) -> int:
    old_lines, new_lines = old.splitlines(), new.splitlines()
    return next((i for i, (x, y) in enumerate(zip(old_lines, new_lines), 1) if x != y),
                min(len(old_lines), len(new_lines)) + 1)


def regenerate_args(readme_text: str, check: bool = False) -> list[str] | None:
    """The arguments of ``python -m analysis`` that regenerate (``check``: check) a report,
    from its README's regenerate line; None when it has none."""
    match = COMMAND.search(readme_text)
    if match is None:
        return None
    return [CHECK[match.group(1)] if check else match.group(1), *shlex.split(match.group(2))]


def report_args(folder: str | Path, check: bool = False) -> list[str]:
    """:func:`regenerate_args` of the report in ``folder``, or an AnalysisError saying why
    there is none (no such folder, no README, no regenerate line)."""
    readme = Path(folder) / "README.md"
    if not readme.is_file():
        reports = sorted(p.parent.name for p in Path(folder).parent.glob("*/README.md")
                         if regenerate_args(p.read_text()) is not None)
        raise AnalysisError(f"no report README in {folder}; reports with a regenerate "
                            f"command: {', '.join(reports) or 'none'}")
    args = regenerate_args(readme.read_text(), check)
    if args is None:
        raise AnalysisError(f"{readme} has no 'python -m analysis report|walker|hardcore ...' "
                            "line to regenerate it from")
    return args


def report_root(folder: str | Path, args: list[str]) -> Path | None:
    """The folder the README's command is relative to (its paths are written relative to the
    repository root): ``folder`` (the report, as the user named it, from anywhere) with the
    command's ``--out`` path taken off its end. None when ``--out`` is absolute or does not
    end the folder's path (then the command runs from where it was called)."""
    if "--out" not in args[:-1]:
        return None
    out, here = Path(args[args.index("--out") + 1]), Path(folder).resolve()
    if out.is_absolute() or here.parts[-len(out.parts):] != out.parts:
        return None
    return Path(*here.parts[:-len(out.parts)])


# ---- the folder's files ----------------------------------------------------------------------


def _write_files(target: Path, readme: str, tables: Mapping[str, pd.DataFrame | None],
                 figures: Mapping[str, Callable[[Path], Path]] | None) -> Path:
    target.mkdir(parents=True, exist_ok=True)
    for name, draw in (figures or {}).items():
        draw(target / "figures" / name)
    for name, table in tables.items():
        if table is not None:
            formats.write_csv(table, target / name)
    (target / "README.md").write_text(readme, encoding="utf-8", newline="\n")
    return target


def _move_into(staged: Path, out: Path, tables: Mapping[str, pd.DataFrame | None],
               drawn: Mapping[str, object] | None) -> None:
    """Move the files written in ``staged`` into ``out`` (README.md last) and remove what
    they make stale there: a table of None, and with ``drawn`` the PNGs not drawn."""
    for stale in sorted((out / "figures").glob("*.png")) if drawn is not None else []:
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
