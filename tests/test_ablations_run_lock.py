"""One ``python -m ablations run`` per study folder: a second run of the same study into the
same --out is refused in one line naming the first, before Ray; other studies in that --out,
dry runs, and a run after the first has ended (however it ended) are not blocked."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ablations.run_lock import hold_study_lock, lock_path, release_study_lock
from ablations.studies import PlanError

REPO = Path(__file__).resolve().parents[1]
HOLD = ("import sys; from pathlib import Path; from ablations.run_lock import hold_study_lock; "
        "hold_study_lock(Path(sys.argv[1]), sys.argv[2]); print('held', flush=True); "
        "sys.stdin.read()")


def _holder(out: Path, study: str) -> subprocess.Popen:
    """Another process that holds ``study``'s lock in ``out`` until its stdin closes."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out), study], cwd=REPO,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ablations", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_a_second_run_of_the_same_study_is_refused_naming_the_first(tmp_path):
    holder = _holder(tmp_path, "hidden")
    try:
        res = _cli("run", "hidden", "--budget", "smoke", "--envs", "Pendulum-v1",
                   "--out", str(tmp_path))
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert lines == [f"error: {tmp_path / 'hidden'} is being written by another `python -m "
                         f"ablations run` (pid {holder.pid}); wait for it to end, or stop it "
                         f"(kill -INT {holder.pid}) and run this again"]
        assert "Ray" not in res.stdout and not (tmp_path / "hidden").exists()
        # the sequential runner takes the same lock
        res = _cli("run", "hidden", "--budget", "smoke", "--envs", "Pendulum-v1",
                   "--until-decided", "--threshold", "-200", "--out", str(tmp_path))
        assert res.returncode == 2 and f"(pid {holder.pid})" in res.stderr
        # a dry run writes nothing and may look beside it
        res = _cli("run", "hidden", "--budget", "smoke", "--envs", "Pendulum-v1", "--dry-run",
                   "--out", str(tmp_path))
        assert res.returncode == 0, res.stderr
    finally:
        holder.communicate("")


def test_other_studies_and_other_folders_are_not_blocked(tmp_path):
    holder = _holder(tmp_path, "hidden")
    try:
        for out, study in ((tmp_path, "warmup"), (tmp_path / "elsewhere", "hidden")):
            out.mkdir(exist_ok=True)
            assert hold_study_lock(out, study) == lock_path(out, study)
            release_study_lock(out, study)
        with pytest.raises(PlanError, match=f"pid {holder.pid}"):
            hold_study_lock(tmp_path, "hidden")
    finally:
        holder.communicate("")


def test_the_lock_ends_with_its_process_however_it_ends(tmp_path):
    holder = _holder(tmp_path, "init")
    holder.kill()  # no clean-up ran: the OS drops the lock
    holder.wait()
    hold_study_lock(tmp_path, "init")
    assert lock_path(tmp_path, "init").read_text() == str(os.getpid())
    assert hold_study_lock(tmp_path, "init") == lock_path(tmp_path, "init")  # held: a no-op
    release_study_lock(tmp_path, "init")
    holder = _holder(tmp_path, "init")  # given back: another process takes it
    holder.communicate("")


def test_a_file_system_without_locks_runs_unguarded_and_says_so(tmp_path, monkeypatch, capsys):
    import errno
    import fcntl

    def no_locks(fd, operation):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    assert hold_study_lock(tmp_path, "shaping") == lock_path(tmp_path, "shaping")
    assert capsys.readouterr().err == (f"warning: {tmp_path} cannot be locked (No locks "
                                       "available); nothing stops a second run of shaping there\n")

    def broken(fd, operation):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(fcntl, "flock", broken)
    with pytest.raises(OSError, match="Input/output error"):
        hold_study_lock(tmp_path, "hidden")  # any other error is the command's one-line error
