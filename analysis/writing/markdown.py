"""Markdown tables, the number formats of the reports' text, on top of
:mod:`analysis.numbers.formats` (whose names it hands on: a section writes ``md.num`` and
``md.table`` alike), and the reports' fixed prose, read from ``report_text.md``."""

from __future__ import annotations

import math
import re
import string
from collections.abc import Callable, Iterable
from functools import cache
from pathlib import Path

import pandas as pd

from ..numbers import stats
from ..numbers.formats import (  # noqa: F401  (handed on: md.num, md.missing, ...)
    display_path,
    missing,
    num,
    steps,
)

TEXT = Path(__file__).with_name("report_text.md")
BLOCK = re.compile(r"^<!-- block: ([\w-]+) -->$", re.MULTILINE)


@cache
def blocks() -> dict[str, str]:
    """The blocks of ``report_text.md`` by name, read once. A block's lines are joined into
    one line per paragraph, with a space, except that a line beginning ``- `` (a list item)
    starts a new one and a fenced code block keeps its lines; a blank line parts paragraphs."""
    parts = BLOCK.split(TEXT.read_text(encoding="utf-8"))
    return {name: "\n\n".join(_unwrap(p) for p in re.split(r"\n\s*\n", body.strip()))
            for name, body in zip(parts[1::2], parts[2::2], strict=True)}


def _unwrap(paragraph: str) -> str:
    if paragraph.startswith("```"):
        return paragraph
    lines = [line.strip() for line in paragraph.splitlines()]
    return "".join(("\n" if line.startswith("- ") else " ") + line for line in lines)[1:]


def text(name: str, **fields) -> str:
    """The block ``name`` of ``report_text.md`` with each ``{field}`` filled by ``fields``,
    as ``str.format`` fills it (numbers come formatted: a field has no format spec)."""
    if name not in blocks():
        raise LookupError(f"{TEXT.name} has no block {name!r}")
    block = blocks()[name]
    wanted = {f for _, f, _, _ in string.Formatter().parse(block) if f is not None}
    if wanted != set(fields):
        raise ValueError(f"{TEXT.name}'s block {name!r} takes the fields {sorted(wanted)}, "
                         f"not {sorted(fields)}")
    return block.format(**fields)


def ci(low, high, digits: int = 1, sign: bool = False) -> str:
    if missing(low) or missing(high):
        return "[n/a]"
    return f"[{num(low, digits, sign)}, {num(high, digits, sign)}]"


def p_value(p) -> str:
    if missing(p):
        return "n/a"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def p2(p) -> str:
    """A p in a headline: two digits."""
    return "n/a" if missing(p) else f"{p:.2f}"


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


def at_step(step) -> str:
    """`` (step 12,345)`` after a milestone, nothing for a missing step."""
    return "" if missing(step) else f" (step {steps(step)})"


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def table_of(columns: list[tuple[str, Callable | str]], rows: Iterable | pd.DataFrame) -> str:
    """A table with a column per (header, cell) of ``columns`` and a row per item of ``rows``
    (of a DataFrame: per row): ``cell(row)``, or ``row[cell]`` where ``cell`` is a name."""
    if isinstance(rows, pd.DataFrame):
        rows = (r for _, r in rows.iterrows())
    return table([header for header, _ in columns],
                 [[cell(r) if callable(cell) else r[cell] for _, cell in columns] for r in rows])


def with_ci(r, name: str, digits: int = 1, sign: bool = False) -> str:
    """``r[name]`` with its interval ``r[name_ci_low]``-``r[name_ci_high]``: ``1.2 [0.5, 3.4]``."""
    return (f"{num(r[name], digits, sign)} "
            f"{ci(r[f'{name}_ci_low'], r[f'{name}_ci_high'], digits, sign)}")


# The one name of each per-run score, in every report, table cell and sentence.
SCORE_LABELS = {"final_return": "final return", "auc": "AUC", "best_return": "best return",
                "steps_to_threshold": "steps to {threshold}",
                "frac_above_after": "fraction of later evals >= {threshold}",
                "first_episode": "first training episode >= {threshold}",
                "streak": "first of 100 consecutive training episodes >= {threshold}"}


def score_label(score: str, threshold: float | None = None, final_definition: str = "") -> str:
    """``steps to 300`` (``to the threshold`` without one); the final return taken at a
    step (``--at-step``) is ``return at step N``."""
    if score == "final_return" and final_definition.startswith("evaluation at step"):
        return "return at step " + final_definition.removeprefix("evaluation at step ")
    shown = "the threshold" if threshold is None or missing(threshold) else f"{threshold:g}"
    return SCORE_LABELS.get(score, score).format(threshold=shown)


def diff_value(x, score: str) -> str:
    """A difference in the score's units: steps whole, fractions to 2 digits, returns to 1."""
    if missing(x):
        return "n/a"
    if math.isinf(x):
        return "+inf" if x > 0 else "-inf"
    if score == "steps_to_threshold":
        return f"{x:+,.0f}"
    fraction = score == "frac_above_after" or str(score).startswith("fraction")
    return num(x, 2 if fraction else 1, sign=True)
