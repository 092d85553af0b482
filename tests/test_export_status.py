"""A trial's status at the end of ``ablations run``: a trial that finished before a resume is
finished, though its restored last result never says done; one that Ctrl-C stopped is not."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

from ablations.export import records_from_grid
from ablations.studies import plan


@dataclass
class FakeResult:  # the fields of a Ray Tune Result that records_from_grid reads
    config: dict
    metrics: dict
    path: str
    error: Exception | None = None
    checkpoint: None = None


class FakeGrid(list):
    def __init__(self, results, statuses):
        super().__init__(results)
        self._experiment_analysis = SimpleNamespace(
            trials=[SimpleNamespace(trial_id=t, status=s) for t, s in statuses.items()])


def _result(root: Path, seed: int, done: bool, ended: bool) -> FakeResult:
    name = f"td3_Pendulum-v1_s{seed}_abcde_0000{seed}"
    run = root / "runs" / name
    run.mkdir(parents=True)
    (run / "progress.csv").write_text("step,eval_return_mean\n0,-1200\n")
    if ended:
        (run / "actor.pt").write_bytes(b"")  # written when a run ends
    return FakeResult({"run": {"variant": "td3", "env": "Pendulum-v1", "seed": seed}},
                      {"trial_id": f"abcde_0000{seed}", "done": done}, str(root / name))


def test_finished_before_a_resume_is_finished_and_stopped_is_not(tmp_path):
    p = plan("components", "smoke", envs=["Pendulum-v1"], seeds=4, variants=["td3"])
    results = [_result(tmp_path, 0, done=True, ended=True),    # finished in this command
               _result(tmp_path, 1, done=False, ended=True),   # finished before a resume
               _result(tmp_path, 2, done=False, ended=False),  # stopped by Ctrl-C
               _result(tmp_path, 3, done=False, ended=True)]   # ended, but Tune says ERROR
    grid = FakeGrid(results, {"abcde_00000": "TERMINATED", "abcde_00001": "TERMINATED",
                              "abcde_00002": "TERMINATED", "abcde_00003": "ERROR"})
    records = records_from_grid(grid, p, str(tmp_path / "runs"))
    assert [r.status for r in records] == ["finished", "finished", "unfinished", "error"]
    # Without local run folders only the last result can say so.
    assert [r.status for r in records_from_grid(grid, p, None)] == [
        "finished", "unfinished", "unfinished", "error"]
