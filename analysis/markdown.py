"""Number formatting and Markdown tables shared by the reports (``report``, ``walker``).

Every report prints numbers the same way (``n/a`` for missing, fixed digits, CSV floats to
6 significant digits) so that regenerated reports compare byte for byte.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd

from . import stats

CSV_FLOAT_FORMAT = "%.6g"
REPO_ROOT = Path(__file__).resolve().parents[1]


def display_path(path: str | Path) -> str:
    """``path`` as the report prints it: relative to the repository root (where the commands
    are run) when it is in or beside the repository, so the text does not depend on the
    machine or the working directory; otherwise absolute."""
    absolute = Path(path).resolve()
    relative = Path(os.path.relpath(absolute, REPO_ROOT)).as_posix()
    return absolute.as_posix() if relative.startswith("../..") else relative


def missing(x) -> bool:
    return x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x))


def num(x, digits: int = 1, sign: bool = False) -> str:
    if missing(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def ci(low, high, digits: int = 1, sign: bool = False) -> str:
    if missing(low) or missing(high):
        return "[n/a]"
    return f"[{num(low, digits, sign)}, {num(high, digits, sign)}]"


def signed_ci(estimate, low, high) -> str:
    return f"{num(estimate, sign=True)} {ci(low, high, sign=True)}"


def p_value(p) -> str:
    if missing(p):
        return "n/a"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def steps(x) -> str:
    return "n/a" if missing(x) else f"{int(x):,}"


def per_env(fmt):
    """A budget value that is one number, or one per env (e.g. 1M steps on BipedalWalker-v3
    and 3M on Hardcore at the paper budget)."""
    def format_value(x) -> str:
        if isinstance(x, dict):
            return "; ".join(f"{env}: {fmt(v)}" for env, v in sorted(x.items())) or "n/a"
        return fmt(x)
    return format_value


def seeds_needed(x) -> str:
    if missing(x):
        return "n/a"
    return f"> {stats.MAX_SEEDS}" if math.isinf(x) else str(int(x))


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def write_csv(df: pd.DataFrame, path: Path) -> None:
    df.to_csv(path, index=False, float_format=CSV_FLOAT_FORMAT, lineterminator="\n")
