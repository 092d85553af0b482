"""What the command lines say about themselves: every analysis subcommand's --help opens with
what it does, every option has a help text, export runs without knowing its one layout's
flag, a settings error from ablations names the way ablations sets it, and a committed
report regenerates from outside the repository."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from analysis.__main__ import build_parser

ROOT = Path(__file__).resolve().parents[1]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize("name", list(_subparsers(build_parser())))
def test_each_analysis_subcommand_says_what_it_does_and_each_option_has_help(name):
    sub = _subparsers(build_parser())[name]
    assert sub.description and "\n" not in sub.description.strip(), name
    bare = [a.dest for a in sub._actions if not a.help and a.dest != "help"]
    assert not bare, f"{name}: options without help: {bare}"


def test_export_needs_no_flag_for_its_one_layout(tmp_path):
    args = build_parser().parse_args(["export", "results/x", "--out", str(tmp_path / "s.npz")])
    assert args.command == "export" and args.metric == "final_return"


def _ablations(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ablations", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("budget", [["--set", "steps=100"], ["--steps", "100"]])
def test_ablations_names_its_own_way_to_set_what_a_setting_error_asks_for(tmp_path, budget):
    proc = _ablations("run", "components", "--envs", "Pendulum-v1", *budget, "--dry-run",
                      "--out", str(tmp_path))
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert len(line.splitlines()) == 1 and "eval_every 1000 is above the step budget 100" in line
    assert "--eval-every" not in line and "--set eval_every=" in line, line


def test_regenerate_check_runs_from_outside_the_repository(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "analysis", "regenerate", "reports/smoke",
                           "--check"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "reports/smoke is up to date" in proc.stdout
