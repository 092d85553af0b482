"""Every committed report equals a fresh regeneration from its committed tidy table.

Each report's README names the command that made it (``python -m analysis report TIDY
--out DIR [options]``); ``python -m analysis check`` with the same arguments regenerates it
into a temporary folder and compares README.md and the CSVs byte for byte.
"""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMAND = re.compile(r"^python -m analysis report (.+)$", re.MULTILINE)


def report_commands():
    found = []
    for readme in sorted((ROOT / "reports").glob("*/README.md")):
        match = COMMAND.search(readme.read_text())
        if match:
            found.append(pytest.param(shlex.split(match.group(1)), id=readme.parent.name))
    return found


def test_reports_are_found():
    assert report_commands(), "no report with a regenerate command under reports/"


@pytest.mark.parametrize("args", report_commands())
def test_committed_report_regenerates_identically(args):
    proc = subprocess.run([sys.executable, "-m", "analysis", "check", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
