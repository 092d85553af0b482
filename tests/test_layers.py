"""The tree's layers, read from its imports with ``ast``: algos (the agent's core) <
algos.tools (the tools around it) < analysis.numbers < ablations < analysis.writing <
analysis (the package's face and command line) < bench. The runner reads the numbers (a
group-sequential study scores its looks to decide whether to go on); the writing may read
the runner's studies; the numbers read neither. A module may import its own layer and those
below, never one above; and no modules import each other in a circle. Imports inside
functions count as well as those at the top."""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Lowest first; a module's layer is the longest of these its name starts with.
LAYERS = ("algos", "algos.tools", "analysis.numbers", "ablations", "analysis.writing", "analysis",
          "bench")


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(root: Path) -> dict[str, Path]:
    """Every module of the layered packages under ``root``, by dotted name."""
    found = {}
    for package in sorted({layer.split(".")[0] for layer in LAYERS}):
        for path in sorted((root / package).rglob("*.py")):
            found[module_name(path, root)] = path
    return found


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports (``from pkg import mod`` counts as ``pkg.mod``
    when that is a module, else as ``pkg``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
    return {m for m in found if m in known and m != name}


@cache  # parsed once per session
def graph(root: Path) -> dict[str, set[str]]:
    found = modules(root)
    return {name: imports(name, path, set(found)) for name, path in found.items()}


def layer(name: str) -> int:
    matches = [i for i, prefix in enumerate(LAYERS) if name == prefix or name.startswith(prefix + ".")]
    return max(matches, key=lambda i: len(LAYERS[i]))


def upward(edges: dict[str, set[str]]) -> list[str]:
    """``a -> b`` for every import of a higher layer."""
    return sorted(f"{a} ({LAYERS[layer(a)]}) -> {b} ({LAYERS[layer(b)]})"
                  for a, targets in edges.items() for b in targets if layer(b) > layer(a))


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The modules of each import circle (strongly connected components of more than one
    module, or a module importing itself), by Tarjan's algorithm."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in edges.get(v, ()):
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_no_module_imports_a_higher_layer():
    found = upward(graph(ROOT))
    assert not found, "imports of a higher layer:\n" + "\n".join(found)


def test_no_import_circle():
    assert not circles(graph(ROOT))


def test_the_graph_reads_the_tree_s_real_imports():
    edges = graph(ROOT)
    assert "analysis.numbers.scores" in edges["analysis"]
    assert "analysis.numbers.stats" in edges["analysis.numbers.family"]  # from . import stats
    assert "analysis.numbers.claims" in edges["analysis.numbers.verdict_records"]  # from .claims
    assert "algos.config" in edges["analysis.writing.setup_section"]  # in a function
    assert "algos.cli" in edges["analysis.writing.report_kind"]
    assert "algos.evaluate" in edges["algos.tools.falls"]  # in a function
    assert "algos.tensorboard" in edges["algos.train"]  # in a function
    assert {layer(m) for m in edges} == set(range(len(LAYERS)))


# ---- the checks catch what they are for, on a small tree of their own ----------------------


def _tree(tmp_path: Path, files: dict[str, str]) -> dict[str, set[str]]:
    for package in ("algos", "algos/tools", "ablations", "analysis", "analysis/numbers",
                    "analysis/writing", "bench"):
        (tmp_path / package).mkdir(parents=True, exist_ok=True)
        (tmp_path / package / "__init__.py").touch()
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return graph(tmp_path)


def test_a_numbers_module_importing_writing_is_caught(tmp_path):
    edges = _tree(tmp_path, {"analysis/numbers/scores.py": "from ..writing import markdown\n",
                             "analysis/writing/markdown.py": "from ..numbers import scores\n"})
    assert upward(edges) == ["analysis.numbers.scores (analysis.numbers) -> "
                             "analysis.writing.markdown (analysis.writing)"]
    assert circles(edges) == [["analysis.numbers.scores", "analysis.writing.markdown"]]


def test_an_import_of_a_higher_package_is_caught_inside_a_function_too(tmp_path):
    edges = _tree(tmp_path, {
        "algos/loop.py": "def f():\n    import ablations.studies\n",
        "ablations/studies.py": "from algos import loop\n",
        "analysis/writing/report.py": "from analysis import numbers\nfrom .. import __main__\n",
        "analysis/__main__.py": "from .writing import report\n",
        "bench/run.py": "import analysis.writing.report\n",
    })
    assert upward(edges) == [
        "algos.loop (algos) -> ablations.studies (ablations)",
        "analysis.writing.report (analysis.writing) -> analysis.__main__ (analysis)",
    ]
    assert circles(edges) == [["ablations.studies", "algos.loop"],
                              ["analysis.__main__", "analysis.writing.report"]]


def test_imports_in_order_pass(tmp_path):
    edges = _tree(tmp_path, {
        "analysis/numbers/stats.py": "import math\n",
        "analysis/numbers/family.py": "from . import stats\nfrom .stats import x\n",
        "analysis/writing/report.py": "from ..numbers import family\nimport algos\n",
        "bench/run.py": "from analysis.writing.report import write\nimport ablations\n",
    })
    assert upward(edges) == [] and circles(edges) == []
    assert edges["analysis.numbers.family"] == {"analysis.numbers.stats"}
    assert edges["bench.run"] == {"analysis.writing.report", "ablations"}


def test_the_core_importing_a_tool_is_caught_even_from_a_command_line(tmp_path):
    edges = _tree(tmp_path, {
        "algos/loop.py": "from algos.tools import falls\n",
        "algos/train.py": "def f():\n    from algos.tools.falls import main\n",
        "algos/tools/falls.py": "from algos import components\n",
        "algos/components.py": "",
        "algos/tools/flags.py": "from algos.train import f\n",
    })
    assert upward(edges) == ["algos.loop (algos) -> algos.tools.falls (algos.tools)",
                             "algos.train (algos) -> algos.tools.falls (algos.tools)"]
    assert circles(edges) == []
