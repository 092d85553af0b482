"""Regenerate (or check) a committed report from the tables in its own folder.

Every report README names the command that made it: ``python -m analysis report TIDY --out
DIR [options]``, or ``python -m analysis walker ...`` (``hardcore ...``) for a walker (Hardcore)
report. Running that line
again rewrites the report; its check twin (``check``, ``walker-check``) with the same
arguments compares a fresh regeneration with the committed files byte for byte. Reading the
line from the README, rather than keeping a second list of options, means a report's own
text is the one record of how it is made.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from ..numbers.errors import AnalysisError

COMMAND = re.compile(r"^python -m analysis (report|walker|hardcore) (.+)$", re.MULTILINE)
# the check command of each kind
CHECK = {"report": "check", "walker": "walker-check", "hardcore": "hardcore-check"}


def regenerate_args(readme_text: str, check: bool = False) -> list[str] | None:
    """The arguments of ``python -m analysis`` that regenerate (``check``: check) a report,
    from its README's regenerate line; None when it has none."""
    match = COMMAND.search(readme_text)
    if match is None:
        return None
    kind = CHECK[match.group(1)] if check else match.group(1)
    return [kind, *shlex.split(match.group(2))]


def report_args(folder: str | Path, check: bool = False) -> list[str]:
    """:func:`regenerate_args` of the report in ``folder``, or an AnalysisError saying why
    there is none (no such folder, no README, no regenerate line)."""
    folder = Path(folder)
    readme = folder / "README.md"
    if not readme.is_file():
        reports = sorted(p.parent.name for p in folder.parent.glob("*/README.md")
                         if regenerate_args(p.read_text()) is not None)
        raise AnalysisError(f"no report README in {folder}; reports with a regenerate "
                            f"command: {', '.join(reports) or 'none'}")
    args = regenerate_args(readme.read_text(), check)
    if args is None:
        raise AnalysisError(f"{readme} has no 'python -m analysis report|walker|hardcore ...' line "
                            "to regenerate it from")
    return args


def report_root(folder: str | Path, args: list[str]) -> Path | None:
    """The folder the README's command is relative to (its paths are written relative to the
    repository root): ``folder`` (the report, as the user named it, from anywhere) with the
    command's ``--out`` path taken off its end. None when ``--out`` is absolute or does not
    end the folder's path (then the command runs from where it was called)."""
    if "--out" not in args or args.index("--out") + 1 >= len(args):
        return None
    out = Path(args[args.index("--out") + 1])
    here = Path(folder).resolve()
    if out.is_absolute() or len(out.parts) > len(here.parts) or here.parts[-len(out.parts):] \
            != out.parts:
        return None
    return Path(*here.parts[:-len(out.parts)])
