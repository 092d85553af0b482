"""The project's Markdown holds what its generators print: the tables of the group-sequential
design in analysis/README.md have the rows the simulation prints, and no document keeps a
placeholder that was meant to be replaced by a measured number or a generated table."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from analysis.numbers import sequential_sim
from analysis.numbers.sequential import Design

ROOT = Path(__file__).resolve().parents[1]
NUMBER = re.compile(r"^[-+]?[\d.,]+( \([\d.]+\))?$")


def _labels(table: str) -> list[list[str]]:
    """Each row's cells up to its first number: what the row is about, not what it measured."""
    rows = []
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        first_number = next(i for i, c in enumerate(cells) if NUMBER.match(c))
        # The effects table's rows are labelled by their true effect (a number) too.
        rows.append(cells[:first_number + (1 if "true effect" in table.splitlines()[0] else 0)])
    return rows


@pytest.mark.parametrize("make", [
    lambda d: sequential_sim.null_table(d, 2),
    lambda d: sequential_sim.effects_table(d, 2),
    lambda d: sequential_sim.spending_table(d, 2),
], ids=["null", "effects", "spending"])
def test_the_readme_has_each_simulated_table_with_its_rows(make):
    readme = (ROOT / "analysis" / "README.md").read_text()
    table = make(Design())
    header = table.splitlines()[0]
    assert header in readme, f"analysis/README.md lacks the table headed {header[:60]}..."
    block = readme.split(header, 1)[1].split("\n\n", 1)[0]
    assert _labels(header + block) == _labels(table)


def _markdown_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "*.md"], cwd=ROOT, capture_output=True, text=True)
    files = [ROOT / f for f in out.stdout.split()] if out.returncode == 0 else []
    return files or sorted(ROOT.glob("**/*.md"))


PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9]*(_[A-Z0-9]+)+$|\b[A-Z]+_(TABLE|MINUTES|SECONDS|HOURS)\b")


def test_no_document_keeps_a_placeholder():
    found = [f"{path.relative_to(ROOT)}:{i}: {line.strip()}"
             for path in _markdown_files() if ".venv" not in path.parts
             for i, line in enumerate(path.read_text().splitlines(), 1)
             if PLACEHOLDER.search(line.strip())]
    assert not found, "placeholders left in the documents:\n" + "\n".join(found)


def test_the_placeholder_check_finds_both_kinds():
    assert PLACEHOLDER.search("EFFECTS_TABLE") and PLACEHOLDER.search("(sim; SIM_MINUTES on 2")
    assert not PLACEHOLDER.search("make hardcore-falls HARDCORE_RUNS=../runs/hardcore")
    assert not PLACEHOLDER.search("`$(TORCH_SPEC)`, default `torch==2.13.0`")


def test_the_simulation_command_prints_the_three_tables(capsys):
    from analysis.__main__ import main

    assert main(["sequential-sim", "--studies", "2"]) == 0
    out = capsys.readouterr().out
    for make in (sequential_sim.null_table, sequential_sim.effects_table,
                 sequential_sim.spending_table):
        assert make(Design(), 2).splitlines()[0] in out
    assert main(["sequential-sim", "--studies", "1"]) == 2
    assert capsys.readouterr().err == ("error: --studies must be >= 2 (simulated studies per "
                                       "row), got 1\n")


def _python_block(path: Path, heading: str) -> str:
    """The first ```python block after ``heading`` in ``path``."""
    text = path.read_text().split(heading, 1)[1]
    return text.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.mark.parametrize("path, heading", [
    (ROOT / "README.md", "## Use a trained actor"),
    (ROOT / "algos" / "README.md", "## Using a trained actor"),
])
def test_the_policy_snippet_runs_as_pasted(path, heading, monkeypatch):
    monkeypatch.chdir(ROOT)  # its paths are the repository's, as the README is read
    namespace: dict = {}
    exec(compile(_python_block(path, heading), str(path), "exec"), namespace)
    assert namespace["action"].shape == namespace["env"].action_space.shape


def _readme_table(header_start: str) -> list[list[str]]:
    """The rows (cells) of analysis/README.md's table whose header begins so."""
    readme = (ROOT / "analysis" / "README.md").read_text()
    block = readme[readme.index(header_start):].split("\n\n", 1)[0].splitlines()
    return [[c.strip() for c in line.strip().strip("|").split(" | ")] for line in block[2:]]


def test_the_null_rows_are_precise_and_the_tables_agree_where_they_show_one_design():
    null = {tuple(r[:3]): r for r in _readme_table("| scores | test | comparisons | family-wise")}
    for row in null.values():
        error, se = re.match(r"([\d.]+) \(([\d.]+)\)", row[3]).groups()
        assert float(se) <= 0.001, row
    effects = _readme_table("| scores | test | comparisons | true effect")
    for row in effects:  # effect 0, one comparison: the null design plus an equivalence stop
        if row[3] == "0" and row[2] == "1":
            null_error = float(null[tuple(row[:3])][3].split()[0])
            assert float(row[5]) <= round(null_error, 3), (row, null_error)
    spending = {r[0]: r for r in _readme_table("| true effect (baseline sd) | O'Brien-Fleming")}
    for row in effects:
        if tuple(row[:3]) == ("normal N(0, 1)", "Welch's t", "1") and row[3] in spending:
            assert spending[row[3]][1:3] == [row[4], row[8]], (row, spending[row[3]])


@pytest.mark.slow  # the whole simulation: about a minute
def test_the_readme_holds_the_tables_the_simulation_prints():
    out = subprocess.run([sys.executable, "-m", "analysis", "sequential-sim"], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    readme = (ROOT / "analysis" / "README.md").read_text()
    for table in out.stdout.split("\n\n")[1:]:
        assert table.strip() in readme, table.strip().splitlines()[0]
