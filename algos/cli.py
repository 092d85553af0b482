"""What every command line of the project shares: one-line errors and did-you-mean hints.

Nothing here imports torch, Ray or another module of the project, so a command can reject bad
input with these before anything heavy loads.
"""

from __future__ import annotations

import argparse
import difflib
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

SCRIPT_PREFIX = "walkbench-"  # the console scripts pyproject.toml installs


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr (no usage block), exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"error: {message}\n")
        raise SystemExit(2)


def fail(message: str, code: int) -> int:
    """Say ``message`` as a one-line error on stderr; return ``code``, the exit status."""
    sys.stderr.write(f"error: {message}\n")
    return code


def similar_names(name: str, valid: Iterable, n: int = 3) -> list[str]:
    """The valid names closest to a mistyped one (difflib, ignoring case), best first."""
    by_lower = {str(v).lower(): str(v) for v in valid}
    return [by_lower[m] for m in difflib.get_close_matches(str(name).lower(), by_lower, n=n)]


def unknown_name(what: str, name, valid: Iterable) -> str:
    """``unknown study 'compnents'; valid: components, init, ... (did you mean
    components?)``: the one line for a name that is not one of ``valid``."""
    valid = [str(v) for v in valid]
    close = similar_names(name, valid)
    hint = f" (did you mean {one_of(close)}?)" if close else ""
    return f"unknown {what} {name!r}; valid: {', '.join(valid)}{hint}"


def one_of(names: list[str]) -> str:
    """``a``, ``a or b``, ``a, b or c``: the names a did-you-mean hint offers."""
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def command_name(module: str) -> str:
    """The command as it was typed, for usage lines and the commands a message suggests:
    ``walkbench-train`` when it runs as its installed console script, else
    ``python -m algos.train`` (``module``)."""
    script = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    return script if script.startswith(SCRIPT_PREFIX) else f"python -m {module}"


# ---- the folders and files a command writes ------------------------------------------------


class UnwritableError(ValueError):
    """A folder a command was asked to write that it cannot; the message is one line."""


def os_error_text(exc: OSError) -> str:
    """An OS error in words, its reason and then its file: ``No space left on device
    (runs/demo/checkpoint.tmp/replay.pt)``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{reason} ({exc.filename})" if exc.filename else reason


def prepare_folder(path: Path, flag: str = "--out", create: bool = True) -> list[Path]:
    """Check, before any work, that files can be written in folder ``path``: create it (and
    its missing parents) and write and remove a probe file there. Returns the folders it
    created, for :func:`remove_created` when the command ends leaving nothing in them.
    ``create=False`` (a dry run) removes them again at once: the check, and nothing left.
    Raises UnwritableError naming the path and the OS's reason."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UnwritableError(f"{flag} {path} is a file, not a folder")
    missing = [p for p in (path, *path.parents) if not p.exists()]
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.append(folder)
        probe = path / ".walkbench-write-check"
        probe.write_bytes(b"0")
        probe.unlink()
    except OSError as exc:
        remove_created(created)
        raise UnwritableError(f"cannot write to {flag} {path}: {os_error_text(exc)}") from None
    if not create:
        remove_created(created)
        return []
    return created


def remove_created(created: list[Path]) -> None:
    """Remove the folders :func:`prepare_folder` created, deepest first, where empty."""
    for folder in reversed(created):
        try:
            folder.rmdir()
        except OSError:
            return  # not empty (or gone): it and its parents stay


def write_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(temporary path)`` beside ``path``, then rename it to ``path``: a failure
    (a full disk, Ctrl-C) leaves no half-written file, only the old one if there was one."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")  # the suffix names the format
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_generated(path: Path, rewrite: Callable[[str], str], what: str, command: str,
                    check: bool) -> int:
    """Rewrite the generated part of the text file ``path`` (``rewrite(text)``), or with
    ``check`` exit 1 with one line when it is out of date; ``what`` names the part, e.g.
    "algos/README.md's flags table", and ``command`` what writes it."""
    text = path.read_text(encoding="utf-8")
    new = rewrite(text)
    if check:
        if new != text:
            return fail(f"{what} is out of date; run {command}", 1)
        print(f"{what} is up to date")
        return 0
    path.write_text(new, encoding="utf-8")
    print(f"wrote {what}")
    return 0
