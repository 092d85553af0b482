"""The generated tables of ``algos/README.md``: ``python -m algos.tools.flags`` (``make flags``).

The flags table: one row per flag of ``python -m algos.train``, every ``TD3Config`` field
(its help text and default from the field's metadata, as ``--help`` shows them), then the
flags of the run itself (``--out``, ``--resume``, ...). The components table: one row per
declared actor-loss component (``algos.components``), its formula, settings, logged columns
and code. Each table sits between its two markers below; ``--check`` exits 1 when one is
out of date, and ``tests/test_flags.py`` runs that check, so neither can drift from the code.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from algos import components
from algos.cli import OneLineParser, write_generated
from algos.config import TD3Config
from algos.settings_text import SETTING_KINDS, shown_default

README = Path(__file__).resolve().parents[1] / "README.md"
BEGIN = "<!-- begin generated: python -m algos.tools.flags -->"
END = "<!-- end generated -->"
COMPONENTS_BEGIN = "<!-- begin generated components: python -m algos.tools.flags -->"
COMPONENTS_END = "<!-- end generated components -->"


def config_rows() -> list[tuple[str, str, str]]:
    """(flag, default, meaning) of every TD3Config field, in the dataclass's order."""
    rows = []
    for f in dataclasses.fields(TD3Config):
        flag = "--" + f.name.replace("_", "-")
        if SETTING_KINDS[f.name].scalar is bool:
            flag = f"`{flag}` / `--no-{flag[2:]}`"
        else:
            flag = f"`{flag}`"
        default = f.metadata.get("default_text") or f"`{shown_default(f.default)}`"
        rows.append((flag, default, f.metadata["help"]))
    return rows


def run_rows() -> list[tuple[str, str, str]]:
    """(flag, default, meaning) of the training CLI's flags that are not settings."""
    from algos.train import build_parser

    settings = {f.name for f in dataclasses.fields(TD3Config)}
    rows = []
    for action in build_parser()._actions:
        if action.dest in settings or not action.option_strings or action.dest == "help":
            continue
        if isinstance(action, argparse.BooleanOptionalAction):
            flags = " / ".join(f"`{s}`" for s in action.option_strings)
        else:
            flags = f"`{action.option_strings[0]}`"
        default = "required" if action.required else f"`{shown_default(bool(action.default))}`"
        rows.append((flags, default, action.help))
    return rows


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_table() -> str:
    lines = ["| flag | default | meaning |", "|---|---|---|"]
    lines += [f"| {flag} | {_cell(default)} | {_cell(meaning)} |"
              for flag, default, meaning in config_rows() + run_rows()]
    return "\n".join([BEGIN, *lines, END])


def render_components() -> str:
    """One row per declared component: what it adds, its formula, flags, logged columns."""
    lines = ["| component | formula | flags | logged (`progress.csv`) | code |",
             "|---|---|---|---|---|"]
    for c in components.COMPONENTS:
        flag_names = ", ".join(f"`--{s.name.replace('_', '-')}`" for s in c.settings)
        logged = ", ".join(f"`{col.column}`" for col in c.logged)
        lines.append(f"| {_cell(c.summary)} | `{_cell(c.formula)}` | {flag_names} | {logged} "
                     f"| `{c.code}` |")
    return "\n".join([COMPONENTS_BEGIN, *lines, COMPONENTS_END])


def _between(text: str, begin: str, end: str, block: str, what: str) -> str:
    if begin not in text or end not in text:
        raise ValueError(f"no {what} markers in the README; add {begin!r} and {end!r}")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + block + tail


def with_table(text: str) -> str:
    """``text`` (a README) with the generated flags and components tables between their
    markers."""
    text = _between(text, BEGIN, END, render_table(), "flags table")
    return _between(text, COMPONENTS_BEGIN, COMPONENTS_END, render_components(),
                    "components table")


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m algos.tools.flags", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if algos/README.md's flags table is out of date")
    args = parser.parse_args(argv)
    return write_generated(README, with_table, "algos/README.md's flags table",
                           "python -m algos.tools.flags", args.check)


if __name__ == "__main__":
    sys.exit(main())
