"""Where a study's Tune experiment is stored, and the identity that guards its resume.

The experiment lives at ``--out/<study>`` or ``--storage URI/<study>`` (any pyarrow
filesystem); ``ablation.json`` beside Tune's state records the grid it holds, so a resume
with another grid is refused before Ray starts.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ablations.studies import PlanError

IDENTITY_FILE = "ablation.json"


class ExperimentMismatch(PlanError):
    """The storage location holds another experiment than the one asked for."""


def is_uri(path: str) -> bool:
    return "://" in path and not path.startswith("file://")


def storage_root(out: Path, storage: str | None) -> str:
    if storage is None:
        return str(out.resolve())
    if storage.startswith("file://"):
        return str(Path(storage[len("file://"):]).resolve())
    return storage if is_uri(storage) else str(Path(storage).expanduser().resolve())


def filesystem(path: str):
    import pyarrow.fs

    if is_uri(path):
        return pyarrow.fs.FileSystem.from_uri(path)
    return pyarrow.fs.LocalFileSystem(), path


def read_identity(exp_path: str) -> dict | None:
    import pyarrow.fs

    fs, p = filesystem(exp_path)
    info = fs.get_file_info(f"{p}/{IDENTITY_FILE}")
    if info.type != pyarrow.fs.FileType.File:
        return None
    with fs.open_input_stream(f"{p}/{IDENTITY_FILE}") as f:
        return json.loads(f.read().decode())


def write_identity(exp_path: str, identity: dict) -> None:
    fs, p = filesystem(exp_path)
    fs.create_dir(p, recursive=True)
    with fs.open_output_stream(f"{p}/{IDENTITY_FILE}") as f:
        f.write((json.dumps(identity, indent=2, sort_keys=True) + "\n").encode())


def check_identity(stored: dict, wanted: dict, exp_path: str) -> None:
    """Refuse to resume ``exp_path`` with another grid than it holds (one line)."""
    diffs = [f"{k} {_short(stored.get(k))} vs {_short(wanted.get(k))}"
             for k in ("study", "budget", "envs", "seeds", "variants", "steps", "overrides")
             if stored.get(k) != wanted.get(k)]
    if not diffs and stored.get("configs_sha256") != wanted.get("configs_sha256"):
        diffs = [_config_diff(stored.get("configs") or {}, wanted.get("configs") or {})]
    if diffs:
        raise ExperimentMismatch(
            f"{exp_path} holds another experiment ({'; '.join(diffs[:3])}: stored vs asked); "
            "use another --out/--storage, or delete that folder to start over")


def _config_diff(stored: dict, wanted: dict) -> str:
    """The first settings that differ between two {trial: config} maps."""
    for trial in wanted:
        a, b = stored.get(trial), wanted[trial]
        if a is None:
            return f"trial {trial} not in the stored grid"
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        if keys:
            shown = ", ".join(f"{k} {_short(a.get(k))} vs {_short(b.get(k))}" for k in keys[:3])
            return f"settings of {trial} differ: {shown}"
    return "the trials' settings differ"


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 40 else text[:37] + "..."


# ---- the driver ---------------------------------------------------------------------------
