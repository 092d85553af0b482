"""A user's own study, without editing the harness: ``run --vary KEY=V1,V2 --name NAME`` or a
study file, ``run path/to/study.toml`` (the keys of :mod:`ablations.definitions`).

A study file committed under ``studies/`` runs by its name (``run NAME``, ``make
ablation-NAME``) like a built-in study; and an experiment of a user's study records its
definition in ``OUT/NAME/meta.json``, so that ``run NAME --out OUT`` resumes it with neither
the file nor the ``--vary`` flags. :func:`resolve` decides which study a ``run`` command
means, before anything runs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ablations.definitions import BASE_PRESET, PlanError, Study, build_study, check_key, check_name
from ablations.studies import STUDIES
from algos.cli import unknown_name

try:  # the standard library's from Python 3.11; tomli, its original, before (if installed)
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    try:
        import tomli as tomllib
    except ModuleNotFoundError:
        tomllib = None  # --vary and the built-in studies need no TOML; a study file does

REPO_ROOT = Path(__file__).resolve().parents[1]
STUDY_FOLDER = REPO_ROOT / "studies"  # committed study files: run by name, listed by list
SUFFIX = ".toml"


def shown(path: Path) -> str:
    """A path as a user reads it: relative to the repository where it is inside it."""
    try:
        return Path(os.path.relpath(path.resolve(), REPO_ROOT)).as_posix() \
            if path.resolve().is_relative_to(REPO_ROOT) else str(path)
    except ValueError:  # another drive (Windows)
        return str(path)


# ---- --vary --------------------------------------------------------------------------------


def parse_vary(items: Sequence[str], name: str | None, base: str | None,
               description: str | None = None) -> Study:
    """``--vary KEY=V1,V2[,...]`` (repeatable: a full factorial) on ``--base``, named
    ``--name``; every value read as ``--set`` reads it (``hidden=400-300,256-256``)."""
    if not name:
        raise PlanError("--vary needs --name NAME: the study's name, its folder under --out "
                        "(e.g. --vary tau=0.005,0.02 --name tau)")
    check_new_name(name, "--name")
    factors: list[dict[str, Any]] = []
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise PlanError(f"--vary needs KEY=V1,V2,..., got {item!r} (e.g. --vary tau=0.005,0.02)")
        key = check_key(key, "--vary")
        levels = [part.strip() for part in text.split(",")]
        if any(not part for part in levels):
            raise PlanError(f"--vary {item!r} has an empty level; give its levels joined by "
                            f"commas, e.g. {key}=A,B (sizes joined by dashes: hidden=400-300,256-256)")
        factors.append({"key": key, "levels": levels})
    data = {"name": name, "base": base or BASE_PRESET, "factors": factors,
            **({"description": description} if description else {})}
    return build_study(data, kind="--vary", where="--vary")


def check_new_name(name: str, where: str) -> None:
    """A user's study may not take a built-in study's name, nor a committed file's."""
    check_name(name, where)
    if name in STUDIES:
        raise PlanError(f"{where} {name!r} is a built-in study; choose another name "
                        f"(built-in: {', '.join(STUDIES)})")
    committed = committed_files().get(name)
    if committed is not None and where == "--name":
        raise PlanError(f"{where} {name!r} is the study of {shown(committed)}; run it by name "
                        f"(python -m ablations run {name}) or choose another name")


# ---- study files ----------------------------------------------------------------------------


def committed_files() -> dict[str, Path]:
    """The committed study files by name (their file's stem)."""
    if not STUDY_FOLDER.is_dir():
        return {}
    return {p.stem: p for p in sorted(STUDY_FOLDER.glob(f"*{SUFFIX}"))}


def read_study_file(path: str | Path) -> Study:
    """The study a TOML file defines (PlanError naming the file on any bad value)."""
    path = Path(path)
    where = shown(path)
    if tomllib is None:  # pragma: no cover - Python 3.10 without tomli
        raise PlanError(f"reading study file {where} needs Python 3.11 or later (tomllib), or "
                        "tomli installed (pip install tomli)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PlanError(f"no study file {where}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"cannot read study file {where}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"study file {where} is not valid TOML: {' '.join(str(exc).split())}") from None
    if "name" not in data:
        raise PlanError(f"study file {where} has no name (e.g. name = \"{path.stem}\")")
    check_new_name(data["name"], f"the name in {where}")
    if path.resolve().parent == STUDY_FOLDER.resolve() and data["name"] != path.stem:
        raise PlanError(f"study file {where} names study {data['name']!r}; a file in "
                        f"{shown(STUDY_FOLDER)}/ is run by its name, so name it {path.stem!r}")
    return build_study(data, kind=f"file {where}", where=where)


def is_file_argument(text: str) -> bool:
    return text.endswith(SUFFIX) or os.sep in text or "/" in text


# ---- recorded definitions -------------------------------------------------------------------


def recorded_study(out: str | Path, name: str) -> Study | None:
    """The study an experiment in ``OUT/NAME`` records (its meta.json, or a look's of a
    group-sequential study), or None where none is recorded."""
    folder = Path(out) / name
    for meta_path in [folder / "meta.json", *sorted(folder.glob(f"looks/*/{name}/meta.json"))]:
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        if meta.get("study") == name and meta.get("definition"):
            return build_study(meta["definition"], kind=f"recorded in {shown(meta_path)}",
                               where=f"the study recorded in {shown(meta_path)}")
    return None


def resolve(study: str | None, vary: Sequence[str] | None, name: str | None, base: str | None,
            description: str | None, out: str | Path) -> Study:
    """The study a ``run`` command means: ``--vary``'s, a study file's, a built-in one, a
    committed file's by name, or the one recorded in ``OUT/NAME``; PlanError otherwise."""
    if vary:
        if study is not None:
            raise PlanError(f"give a study ({study!r}) or --vary, not both")
        return parse_vary(vary, name, base, description)
    given = [flag for flag, value in (("--name", name), ("--base", base),
                                      ("--description", description)) if value is not None]
    if given:
        raise PlanError(f"{given[0]} goes with --vary (a study file or a built-in study has its own)")
    if study is None:
        raise PlanError("give a study to run: a built-in one, a study file (path/to/study.toml) "
                        "or --vary KEY=V1,V2 --name NAME")
    if study in STUDIES:
        return STUDIES[study]
    if is_file_argument(study):
        return read_study_file(study)
    committed = committed_files()
    if study in committed:
        return read_study_file(committed[study])
    recorded = recorded_study(out, study)
    if recorded is not None:
        return recorded
    raise PlanError(unknown_name("study", study, [*STUDIES, *committed])
                    + f"; none is recorded in {Path(out) / study}; or give a study file "
                    "(path/to/study.toml) or --vary KEY=V1,V2 --name NAME")
