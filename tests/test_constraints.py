"""constraints.txt, the exact versions make venv installs: well formed, and in step with the
dependency ranges of pyproject.toml."""

from __future__ import annotations

from importlib.metadata import requires
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
TORCH_ONLY = {"torch", "jinja2", "markupsafe", "mpmath", "networkx", "sympy"}  # as the Makefile


def _pins() -> dict[str, Requirement]:
    lines = (ROOT / "constraints.txt").read_text().splitlines()
    pins = [Requirement(line) for line in lines if line.strip() and not line.startswith("#")]
    names = [canonicalize_name(r.name) for r in pins]
    assert len(names) == len(set(names)), "a package is pinned twice"
    return dict(zip(names, pins, strict=True))


def test_every_line_pins_one_exact_version_for_one_python():
    for name, req in _pins().items():
        (spec,) = req.specifier
        assert spec.operator == "==" and "*" not in spec.version, f"{name}: {req}"
        assert req.marker is not None and "python_version" in str(req.marker), f"{name}: {req}"
    assert not TORCH_ONLY & set(_pins()) and "walkbench" not in _pins()


def test_each_direct_dependency_is_pinned_inside_its_range():
    pins = _pins()
    for line in requires("walkbench"):
        req = Requirement(line)
        name = canonicalize_name(req.name)
        if name == "torch":
            continue  # TORCH_SPEC installs it
        assert name in pins, f"{name} ({req}) is not in constraints.txt: run make constraints"
        (spec,) = pins[name].specifier
        assert req.specifier.contains(spec.version), (
            f"constraints.txt pins {name}=={spec.version}, outside pyproject's {req.specifier}")
