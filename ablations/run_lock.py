"""One ``python -m ablations run`` per study folder at a time.

Two runs of the same study into the same ``--out`` (the same command typed twice, or two
chains that both reach one study) would resume one Tune experiment from two drivers and
write one set of tables twice over. The second is refused in one line instead, naming the
first. The lock is an ``flock`` on ``OUT/.<study>.lock``: the OS drops it when the holding
process ends, however it ends, so no stale lock outlives a crash. Different studies in one
``--out`` (the design card's studies side by side) do not block each other.
"""

from __future__ import annotations

import errno
import fcntl
import os
import sys
from pathlib import Path

from ablations.studies import PlanError

_held: dict[Path, int] = {}  # lock files this process holds, open until it exits
# What a file system without locks (some network mounts) answers: run unguarded, and say so.
NO_LOCKS = {errno.ENOLCK, errno.ENOSYS, errno.EOPNOTSUPP, errno.EINVAL}


def lock_path(out: Path, study: str) -> Path:
    return Path(out) / f".{study}.lock"


def hold_study_lock(out: Path, study: str) -> Path:
    """Take the lock of ``study`` in ``out`` for the rest of this process, or raise
    PlanError naming the process that holds it. Taking a lock this process holds is a no-op."""
    path = lock_path(out, study)
    if path in _held:
        return path
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)  # not inherited by Ray's processes
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise PlanError(f"{Path(out) / study} is being written by another `python -m ablations "
                        f"run` (pid {holder}); wait for it to end, or stop it (kill -INT "
                        f"{holder}) and run this again") from None
    except OSError as exc:
        os.close(fd)
        if exc.errno not in NO_LOCKS:
            raise
        print(f"warning: {path.parent} cannot be locked ({exc.strerror}); nothing stops a "
              f"second run of {study} there", file=sys.stderr)
        return path
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    _held[path] = fd
    return path


def release_study_lock(out: Path, study: str) -> None:
    """Give the lock back before the process ends (tests that run several studies in one
    process); the file stays, empty of meaning once unlocked."""
    fd = _held.pop(lock_path(out, study), None)
    if fd is not None:
        os.close(fd)
