"""The reports' fixed prose in analysis/writing/report_text.md: every block the code asks
for is there, every block there is asked for, and a block renders only with its fields."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from analysis.writing import markdown as md

WRITING = Path(md.__file__).parent


def _asked() -> dict[str, list[str]]:
    """Each block name a ``text(...)`` call in analysis/writing names -> where; a call whose
    name is not written out as literals is listed under ``None``."""
    found: dict[str, list[str]] = {}
    for path in sorted(WRITING.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            func = getattr(node, "func", None)
            if not isinstance(node, ast.Call) or getattr(func, "attr", None) != "text":
                continue
            names = [c.value for c in ast.walk(node.args[0]) if isinstance(c, ast.Constant)]
            where = f"{path.name}:{node.lineno}"
            if not names or not all(isinstance(n, str) for n in names):
                names = [None]
            for name in names:
                found.setdefault(name, []).append(where)
    return found


def test_every_block_the_code_asks_for_is_in_the_template():
    asked = _asked()
    assert None not in asked, f"block names not written out: {asked[None]}"
    missing = {name: where for name, where in asked.items() if name not in md.blocks()}
    assert not missing, f"asked for, not in {md.TEXT.name}: {missing}"


def test_every_block_in_the_template_is_used():
    unused = sorted(set(md.blocks()) - set(_asked()))
    assert not unused, f"blocks in {md.TEXT.name} no code asks for: {unused}"


def test_the_template_names_each_block_once():
    names = md.BLOCK.findall(md.TEXT.read_text(encoding="utf-8"))
    assert len(names) == len(set(names)) == len(md.blocks())


def test_a_block_renders_with_its_fields_and_unwraps_its_lines():
    text = md.text("no-test", why="one seed")
    assert text.startswith("## No test\n\nThis report tests nothing: one seed. It shows")
    assert "\n" not in text.split("\n\n", 1)[1]
    scoring = md.text("scoring", final="f", auc="a", thr="300", all_means=".")
    assert scoring.count("\n- ") == 4  # one list item a line


def test_a_field_left_unfilled_or_unknown_raises():
    with pytest.raises(ValueError, match="'no-test'.*why"):
        md.text("no-test")
    with pytest.raises(ValueError, match="'no-test'"):
        md.text("no-test", why="x", extra="y")


def test_a_missing_block_raises_naming_it():
    with pytest.raises(LookupError, match="no block 'no-such-block'"):
        md.text("no-such-block")


def test_the_template_is_read_once():
    assert md.blocks() is md.blocks()
