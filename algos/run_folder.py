"""What a run folder holds, and whether a run may start in it or resume from it.

Nothing here imports torch, so the training CLI refuses a folder at once, before any work,
and a refused command changes nothing in the folder.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from algos.config import ConfigError, TD3Config

RUN_FILES = ("config.json", "progress.csv", "episodes.csv", "best_actor.pt", "actor.pt",
             "checkpoint", "checkpoint.tmp", "checkpoint.old")
# A resumed run may continue to a larger budget; every other setting must be the run's.
BUDGET_FIELDS = ("steps", "episodes")


class RunFolderError(ValueError):
    """A run folder that a command may not use as asked; the message is one line."""


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be read; the message is one line naming the file."""


def run_files(out: Path) -> list[str]:
    """The names of the run files (and checkpoint folders) in ``out``."""
    return [name for name in RUN_FILES if (out / name).exists()]


def find_checkpoint(out: Path) -> Path | None:
    """The checkpoint folder that a resume reads: ``checkpoint/``, or ``checkpoint.old/`` if
    a crash came between the two renames of a save; None if there is none."""
    ckpt = out / "checkpoint"
    if not ckpt.exists() and (out / "checkpoint.old").exists():
        ckpt = out / "checkpoint.old"
    return ckpt if (ckpt / "state.json").exists() else None


def unreadable(path: Path, exc: BaseException) -> CheckpointError:
    text = str(exc).strip()
    reason = text.splitlines()[0].split(". ")[0].rstrip(".") if text else "empty message"
    return CheckpointError(f"cannot resume from {path}: the file is damaged or incomplete "
                           f"({type(exc).__name__}: {reason}); nothing in {path.parents[1]} "
                           "was changed")


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise unreadable(path, exc) from None


def checkpoint_config(ckpt: Path) -> TD3Config:
    """The settings a checkpoint was made with."""
    path = ckpt / "config.json"
    data = read_json(path)
    try:
        return TD3Config.from_dict(data)
    except (ConfigError, TypeError) as exc:
        raise unreadable(path, exc) from None


def checkpoint_step(out: Path) -> int | None:
    """The env step of ``out``'s checkpoint (where a resume continues), None if none."""
    ckpt = find_checkpoint(out)
    if ckpt is None:
        return None
    try:
        return int(json.loads((ckpt / "state.json").read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _show(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value))
    return str(value)


def _grows(old: int | None, new: int | None) -> bool:
    return new is None or (old is not None and new >= old)


def resume_conflicts(saved: TD3Config, asked: TD3Config) -> list[str]:
    """The settings in which ``asked`` differs from the run's ``saved`` ones, as
    ``"name run -> asked"``; a budget (steps, episodes) that grows is no conflict."""
    old, new = saved.to_dict(), asked.to_dict()
    conflicts = []
    for name, value in new.items():
        if old[name] == value or (name in BUDGET_FIELDS and _grows(old[name], value)):
            continue
        note = " (a budget may only grow)" if name in BUDGET_FIELDS else ""
        conflicts.append(f"{name} {_show(old[name])} -> {_show(value)}{note}")
    return conflicts


def check_new_run(out: Path) -> None:
    """Refuse to start a run where one already is (it would overwrite its files)."""
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"--out {out} is a file, not a folder")
    found = run_files(out) if out.is_dir() else []
    if found:
        raise RunFolderError(f"{out} already holds a run ({', '.join(found)}); continue it "
                             "with --resume, or give another --out")


def check_resume(out: Path, asked: TD3Config) -> TD3Config:
    """Refuse a resume that has no checkpoint or that changes the run's settings; return
    the checkpoint's settings."""
    saved = resume_base(out)
    conflicts = resume_conflicts(saved, asked)
    if conflicts:
        raise RunFolderError(f"cannot resume {out}: settings differ from the run's: "
                             f"{', '.join(conflicts)}")
    return saved


def resume_base(out: Path) -> TD3Config:
    """The settings of the checkpoint that ``--resume`` would continue from."""
    ckpt = find_checkpoint(out)
    if ckpt is None:
        if out.is_dir() and run_files(out):
            raise RunFolderError(f"{out} holds a run but no checkpoint to resume from "
                                 f"({', '.join(run_files(out))}); copy one in with "
                                 "algos.checkpoint.restore_checkpoint, or give another --out")
        raise RunFolderError(f"nothing to resume in {out} (no checkpoint); start the run "
                             "without --resume")
    return checkpoint_config(ckpt)


@contextmanager
def reading_checkpoint(path: Path):
    """Turn any failure to read or apply ``path`` into one :class:`CheckpointError` line."""
    import pickle  # here, not at the top: the CLI's checks stay quick to import
    import zipfile

    # What a damaged file raises from torch.load, json, csv or load_state_dict.
    errors = (OSError, EOFError, RuntimeError, ValueError, KeyError, IndexError, TypeError,
              pickle.UnpicklingError, zipfile.BadZipFile)
    try:
        yield
    except errors as exc:
        raise unreadable(path, exc) from None
