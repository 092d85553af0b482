"""SIGTERM to ``ablations run``: a preemption, passed on to the trials.

A cluster that preempts a job (Slurm, Kubernetes, Ray's autoscaler) sends SIGTERM first.
The driver then writes ``preempt.json`` into the experiment folder (on its storage, which
every trial reaches); each running trial finds it at the end of its episode in progress,
writes a checkpoint there (:mod:`algos.preemption`), reports it to Tune and waits. Once
every running trial has (or after ``WAIT_S``), the driver stops Tune as Ctrl-C does: Tune
saves the experiment and the command ends as after Ctrl-C, every unfinished trial to be
resumed by the same command, exactly, from its checkpoint. A second SIGTERM stops Tune at
once; the trials then resume from their last checkpoints, which are exact too.

Imports Ray: only the runner and its trials import it.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from ray.tune import Callback

from ablations.meta import now
from ablations.storage import filesystem

PREEMPT_FILE = "preempt.json"  # in the experiment folder while a preemption goes on
WAIT_S = 300.0  # at most this long for the running trials to reach an episode's end
CHECK_EVERY_S = 2.0  # how often a trial looks for the file (at episode ends, at most)
PREEMPTED = "preempted"  # the metric a trial reports once it has stopped at an episode end


def request(exp_path: str) -> None:
    """Ask every trial of the experiment at ``exp_path`` to stop at its episode's end."""
    fs, path = filesystem(exp_path)
    with fs.open_output_stream(f"{path}/{PREEMPT_FILE}") as f:
        f.write(json.dumps({"requested": now()}).encode())


def clear(exp_path: str) -> None:
    """Remove the request (after the session, and before one: a killed driver's stays)."""
    import pyarrow.fs

    fs, path = filesystem(exp_path)
    if fs.get_file_info(f"{path}/{PREEMPT_FILE}").type == pyarrow.fs.FileType.File:
        fs.delete_file(f"{path}/{PREEMPT_FILE}")


class TrialStop:
    """A trial's ``stop_requested``: whether ``preempt.json`` is in its experiment folder,
    looked up on Tune's storage at most every CHECK_EVERY_S seconds."""

    def __init__(self, ctx) -> None:
        self._fs = self._path = None
        try:
            storage = ctx.get_storage()
            self._fs = storage.storage_filesystem
            self._path = f"{storage.experiment_fs_path}/{PREEMPT_FILE}"
        except Exception:  # noqa: BLE001 (no storage: the trial cannot be preempted gently)
            pass
        self._asked, self._last = False, -float("inf")

    def __call__(self) -> bool:
        if self._asked or self._fs is None or time.monotonic() - self._last < CHECK_EVERY_S:
            return self._asked
        import pyarrow.fs

        self._last = time.monotonic()
        try:
            self._asked = self._fs.get_file_info(self._path).type == pyarrow.fs.FileType.File
        except OSError:
            pass
        return self._asked


def wait_to_be_stopped() -> None:
    """A preempted trial holds its resources, so that Tune starts no other trial in its
    place, until the driver stops Tune (which ends this worker)."""
    while True:
        time.sleep(1.0)


class _Driver:
    """The driver's side while Tune runs: the SIGTERM handler's state."""

    def __init__(self, exp_path: str, echo: Callable[[str], None]) -> None:
        self.exp_path, self.echo = exp_path, echo
        self.requested = self.interrupted = False
        self.deadline = float("inf")
        self.preempted: set[str] = set()
        self.lock = threading.Lock()

    def on_sigterm(self, signum, frame) -> None:
        if self.requested:  # a second SIGTERM: stop Tune now
            self.interrupt()
            return
        self.requested, self.deadline = True, time.monotonic() + WAIT_S
        request(self.exp_path)
        self.echo("SIGTERM: each running trial stops at the end of its episode in progress, "
                  "with a checkpoint there; then the experiment stops as on Ctrl-C (a second "
                  "SIGTERM stops it at once)")

    def interrupt(self) -> None:
        with self.lock:
            if self.interrupted:
                return
            self.interrupted = True
        os.kill(os.getpid(), signal.SIGINT)  # Tune's own graceful stop


_ACTIVE: _Driver | None = None  # the driver of this process's Tune session, if any


class StopOncePreempted(Callback):
    """Stops the experiment once the preempted trials have all stopped at an episode's end.
    It keeps no state of its own (Tune pickles its callbacks with the experiment): the
    session's driver is the module's ``_ACTIVE``."""

    def on_trial_result(self, iteration, trials, trial, result, **info):
        if _ACTIVE is not None and result.get(PREEMPTED):
            _ACTIVE.preempted.add(trial.trial_id)

    def on_step_end(self, iteration, trials, **info):
        driver = _ACTIVE
        if driver is None or not driver.requested or driver.interrupted:
            return
        running = {t.trial_id for t in trials if t.status == "RUNNING"}
        if running <= driver.preempted or time.monotonic() > driver.deadline:
            driver.interrupt()


@contextmanager
def sigterm_preempts(exp_path: str, echo: Callable[[str], None]) -> Iterator[_Driver]:
    """While Tune runs: SIGTERM preempts the experiment (the module docstring). The driver
    object says afterwards whether it did (``requested``) and which trials stopped so."""
    global _ACTIVE
    driver = _Driver(exp_path, echo)
    clear(exp_path)
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, driver.on_sigterm) if main else None
    _ACTIVE = driver
    try:
        yield driver
    finally:
        _ACTIVE = None
        if main:
            signal.signal(signal.SIGTERM, previous)
        clear(exp_path)
