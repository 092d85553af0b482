"""The Hardcore BC study file: its look 1 takes the committed Hardcore runs of td3-fork and
td3-fork-bc (the same configs), and trains only the two new arms."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_look_1_reuses_the_committed_hardcore_runs_and_trains_the_new_arms(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "ablations", "run", "hardcore-bc", "--budget", "paper",
         "--envs", "BipedalWalkerHardcore-v3", "--seeds", "2", "--until-decided",
         "--max-seeds", "6", "--reuse", "reports", "--out", str(tmp_path / "out"), "--dry-run"],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "look 1: 8 runs; 4 reused, 4 to run" in out.stdout
    for arm in ("td3-fork", "td3-fork-bc"):
        for seed in (0, 1):
            assert f"reuse {arm}/BipedalWalkerHardcore-v3/s{seed} <- reports/hardcore" in out.stdout
    for arm in ("bc_alpha=10", "bc_filter=q"):
        assert f"run   {arm}/BipedalWalkerHardcore-v3/s0" in out.stdout
    assert "over 3 comparisons" in out.stdout
    assert not (tmp_path / "out").exists()
