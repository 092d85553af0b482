"""Markdown tables and the number formats of the reports' text (``report``, ``walker``,
``hardcore``), on top of :mod:`analysis.numbers.formats` (whose names it hands on, so a
section writes ``md.num`` and ``md.table`` alike).
"""

from __future__ import annotations

import math

from ..numbers import stats
from ..numbers.formats import (  # noqa: F401  (handed on: md.num, md.missing, ...)
    display_path,
    missing,
    num,
    steps,
)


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

