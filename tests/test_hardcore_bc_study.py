"""The Hardcore BC study file: run again from the repository, its finished looks take every
run from the committed reports (look 1's td3-fork and td3-fork-bc from reports/hardcore, the
same configs; every other run from the study's own report), so that only later looks train."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_finished_looks_reuse_the_committed_runs_and_only_later_looks_train(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "ablations", "run", "hardcore-bc", "--budget", "paper",
         "--envs", "BipedalWalkerHardcore-v3", "--seeds", "2", "--until-decided",
         "--max-seeds", "6", "--reuse", "reports", "--out", str(tmp_path / "out"), "--dry-run"],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "look 1: 8 runs; 8 reused, 0 to run" in out.stdout
    for arm, source in (("td3-fork", "hardcore"), ("td3-fork-bc", "hardcore"),
                        ("bc_alpha=10", "hardcore-bc"), ("bc_filter=q", "hardcore-bc")):
        for seed in (0, 1):
            assert f"reuse {arm}/BipedalWalkerHardcore-v3/s{seed} <- reports/{source} (" in out.stdout
    # Look 2's runs are all in the study's own report: a later look reuses them too.
    assert "look 2: 8 runs; 8 reused, 0 to run" in out.stdout
    for arm in ("td3-fork", "td3-fork-bc", "bc_alpha=10", "bc_filter=q"):
        for seed in (2, 3):
            assert f"reuse {arm}/BipedalWalkerHardcore-v3/s{seed} <- reports/hardcore-bc (" in out.stdout
    assert "over 3 comparisons" in out.stdout
    assert "(dry run: look " in out.stdout  # the next look the committed ones leave open
    assert not (tmp_path / "out").exists()
