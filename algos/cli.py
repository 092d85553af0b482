"""What every command line of the project shares: one-line errors and did-you-mean hints.

Nothing here imports torch, Ray or another module of the project, so a command can reject bad
input with these before anything heavy loads.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Iterable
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


def one_of(names: list[str]) -> str:
    """``a``, ``a or b``, ``a, b or c``: the names a did-you-mean hint offers."""
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def command_name(module: str) -> str:
    """The command as it was typed, for usage lines and the commands a message suggests:
    ``walkbench-train`` when it runs as its installed console script, else
    ``python -m algos.train`` (``module``)."""
    script = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    return script if script.startswith(SCRIPT_PREFIX) else f"python -m {module}"
