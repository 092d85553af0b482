"""The commands that installing the project (make venv) puts beside its Python."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

SCRIPTS = {  # each is the same command as python -m <its module>
    "walkbench-train": "algos.train:main",
    "walkbench-evaluate": "algos.evaluate:main",
    "walkbench-ablations": "ablations.__main__:main",
    "walkbench-analysis": "analysis.__main__:main",
}


def test_the_installed_distribution_declares_the_console_scripts():
    declared = {ep.name: ep.value for ep in entry_points(group="console_scripts")
                if ep.name.startswith("walkbench")}
    assert declared == SCRIPTS


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_each_script_is_installed_and_runs(name):
    script = Path(sys.executable).parent / name
    assert script.is_file(), f"{script} missing: reinstall with make venv"
    proc = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: {name} "), proc.stdout[:200]  # the command typed


def test_a_scripts_errors_name_the_command_typed():
    script = Path(sys.executable).parent / "walkbench-ablations"
    proc = subprocess.run([str(script), "run"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().endswith("(see walkbench-ablations run --help)"), proc.stderr
    module = subprocess.run([sys.executable, "-m", "ablations", "run"], capture_output=True,
                            text=True, timeout=60)
    assert module.stderr.strip().endswith("(see python -m ablations run --help)"), module.stderr
