"""How numbers and paths are printed wherever they are written down: in a table's text cells
(``n/a`` for missing, fixed digits), in the CSVs (floats to 6 significant digits, input data
in full) and as paths relative to the repository, so that regenerated reports compare byte
for byte. The report's Markdown builds on these (:mod:`analysis.writing.markdown`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd

CSV_FLOAT_FORMAT = "%.6g"
REPO_ROOT = Path(__file__).resolve().parents[2]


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


def steps(x) -> str:
    return "n/a" if missing(x) else f"{int(x):,}"


def write_csv(df: pd.DataFrame, path: Path) -> None:
    df.to_csv(path, index=False, float_format=CSV_FLOAT_FORMAT, lineterminator="\n")


def write_csv_exact(df: pd.DataFrame, path: Path) -> None:
    df.to_csv(path, index=False, lineterminator="\n")  # full precision: this is input data
