"""No function over 80 lines, and no module over 500, in the project's packages.

A function is measured from its ``def`` (decorators aside) to its last line, docstring and
comments included, as ``ast`` reports them; nested functions count on their own too. A
module is measured in lines of its file, all of them.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("algos", "ablations", "analysis", "bench")
MAX_LINES = 80
MAX_MODULE_LINES = 500


def long_functions() -> dict[str, int]:
    """``"package/module.py: name"`` (``Class.name`` for a method) -> its length in lines."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node, qualname in _functions(tree):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_LINES:
                    found[f"{path.relative_to(ROOT).as_posix()}: {qualname}"] = length
    return found


def module_lengths() -> dict[str, int]:
    """``"package/module.py"`` -> its length in lines, for every module of the packages."""
    return {path.relative_to(ROOT).as_posix(): len(path.read_text(encoding="utf-8").splitlines())
            for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def _functions(tree: ast.AST, prefix: str = ""):
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node, prefix + node.name
            yield from _functions(node, f"{prefix}{node.name}.")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, f"{prefix}{node.name}.")
        else:
            yield from _functions(node, prefix)


def test_no_function_over_80_lines():
    found = long_functions()
    assert not found, "functions over 80 lines; split them: " + ", ".join(
        f"{name} ({n} lines)" for name, n in sorted(found.items()))


def test_no_module_over_500_lines():
    found = sorted(((n, name) for name, n in module_lengths().items() if n > MAX_MODULE_LINES),
                   reverse=True)
    assert not found, (f"modules over {MAX_MODULE_LINES} lines, the largest first; split them: "
                       + ", ".join(f"{name} ({n} lines)" for n, name in found))


def test_the_module_measure_reads_every_package():
    lengths = module_lengths()
    assert {name.split("/")[0] for name in lengths} == set(PACKAGES)
    assert lengths["algos/config.py"] == len((ROOT / "algos/config.py").read_text().splitlines())


def test_the_measure_counts_methods_and_nested_functions():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    source = f"class A:\n    def long(self):\n    {body.replace(chr(10), chr(10) + '    ')}\n"
    source += f"def outer():\n    def inner():\n    {body.replace(chr(10), chr(10) + '    ')}\n"
    tree = ast.parse(source)
    lengths = {name: node.end_lineno - node.lineno + 1 for node, name in _functions(tree)}
    assert lengths["A.long"] == MAX_LINES + 1
    assert lengths["outer.inner"] == MAX_LINES + 1
    assert lengths["outer"] == MAX_LINES + 2
