"""SIGTERM as a preemption: the way Slurm, Kubernetes and Ray ask a job to stop before they
kill it. The first SIGTERM asks the training loop to stop at the end of the episode in
progress, where it writes a checkpoint from which the run resumes exactly
(:mod:`algos.loop`); a second SIGTERM, or a Ctrl-C, stops it at once, as Ctrl-C always
does. Nothing here imports torch."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

EXIT_STATUS = 128 + signal.SIGTERM  # what a shell reports for a job ended by SIGTERM: 143


class Preempted(Exception):
    """The run stopped at an episode's end after a SIGTERM; ``step`` is where its checkpoint is."""

    def __init__(self, step: int) -> None:
        super().__init__(f"stopped by SIGTERM at step {step}")
        self.step = step


class StopRequest:
    """Whether a stop has been asked for: a flag that a signal handler or another thread
    sets, and the training loop reads at each episode's end."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def set(self) -> None:
        self._event.set()

    def __call__(self) -> bool:
        return self._event.is_set()


@contextmanager
def sigterm_stops_at_episode_end(request: StopRequest,
                                 say: Callable[[str], None] | None = None) -> Iterator[None]:
    """While inside, the first SIGTERM sets ``request`` (and ``say``s so); a second raises
    KeyboardInterrupt, so the run ends as on Ctrl-C. Outside the main thread, where Python
    cannot catch signals, nothing is installed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if request():
            raise KeyboardInterrupt
        request.set()
        if say is not None:
            say("SIGTERM: stopping at the end of the episode in progress, with a checkpoint "
                "there (a second SIGTERM or Ctrl-C stops at once)")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def stderr_line(line: str) -> None:
    sys.stderr.write(f"\n{line}\n")
    sys.stderr.flush()
