"""A run's ``checkpoint/`` folder: written whole or not at all, read back whole before
anything in the run folder changes.

It holds ``agent.pt`` (networks, optimizers, torch's RNG), ``replay.pt`` (the replay
buffer), ``state.json`` (the loop's counters and generators, from the trainer) and copies
of the run's logs and best actor as of that moment. Which folder a resume reads and
whether its settings allow it is :mod:`algos.run_folder`'s business.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path

import torch

from algos.config import TD3Config
from algos.run_folder import (
    RunFolderError,
    checkpoint_config,
    find_checkpoint,
    reading_checkpoint,
    resume_conflicts,
)

LOGS = ("progress.csv", "episodes.csv", "config.json")
BEST_ACTOR = "best_actor.pt"


def save_torch(obj, path: Path) -> None:
    """``torch.save`` through a Python file, so that a failed write (a full disk) is an
    OSError naming the file rather than torch's RuntimeError about a zip position."""
    try:
        with open(path, "wb") as f:
            torch.save(obj, f)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def restore_checkpoint(src_dir: str | Path, out_dir: str | Path) -> None:
    """Copy a checkpoint folder (e.g. one handed back by Ray Tune) to where ``train(...,
    resume=True)`` looks for it."""
    dest = Path(out_dir) / "checkpoint"
    if Path(src_dir).resolve() == dest.resolve():
        return
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(src_dir, dest)


def save(out: Path, agent, buffer, state: dict) -> None:
    """Write the full state to ``checkpoint.tmp/`` and swap it in, so a crash while saving
    never leaves a half-written checkpoint behind. ``state``: the trainer's, as JSON."""
    final, tmp, old = (out / n for n in ("checkpoint", "checkpoint.tmp", "checkpoint.old"))
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        save_torch({"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()},
                  tmp / "agent.pt")
        save_torch(buffer.state_dict(), tmp / "replay.pt")
        (tmp / "state.json").write_text(json.dumps(state))
        for name in LOGS:
            shutil.copy2(out / name, tmp / name)
        if (out / BEST_ACTOR).exists():
            shutil.copy2(out / BEST_ACTOR, tmp / BEST_ACTOR)
    except BaseException:  # a full disk, Ctrl-C: no half-written checkpoint stays
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def load(out: Path, cfg: TD3Config, agent, buffer,
         restore_state: Callable[[dict], None]) -> dict | None:
    """Resume from ``out``'s checkpoint: restore ``agent``, ``buffer`` and torch's RNG, hand
    ``state.json`` to ``restore_state``, put the logs back as of the checkpoint and return
    its last progress row (None: no checkpoint). Every file is read and applied before
    anything in ``out`` is replaced, so a damaged one (CheckpointError) leaves it as it was."""
    ckpt = find_checkpoint(out)
    if ckpt is None:
        return None
    saved_cfg = checkpoint_config(ckpt)
    conflicts = resume_conflicts(saved_cfg, cfg)
    if conflicts:
        raise RunFolderError(f"cannot resume {out}: settings differ from the run's: "
                             f"{', '.join(conflicts)}")
    with reading_checkpoint(ckpt / "agent.pt"):
        blob = torch.load(ckpt / "agent.pt", weights_only=True)
        agent.load_state_dict(blob["agent"])
        torch.set_rng_state(blob["torch_rng"])
    with reading_checkpoint(ckpt / "replay.pt"):
        buffer.load_state_dict(torch.load(ckpt / "replay.pt", weights_only=True))
    with reading_checkpoint(ckpt / "state.json"):
        restore_state(json.loads((ckpt / "state.json").read_text()))
    with reading_checkpoint(ckpt / "progress.csv"):
        with (ckpt / "progress.csv").open() as f:
            rows = list(csv.DictReader(f))
        last_row = {k: float(v) if v != "" else math.nan for k, v in rows[-1].items()}
    # The logs as of the checkpoint: rows written after it would be duplicated.
    for name in LOGS:
        shutil.copy2(ckpt / name, out / name)
    if (ckpt / BEST_ACTOR).exists():
        shutil.copy2(ckpt / BEST_ACTOR, out / BEST_ACTOR)
    if saved_cfg != cfg:  # a larger budget (resume_conflicts allows only that)
        (out / "config.json").write_text(cfg.to_json() + "\n")
    return last_row
