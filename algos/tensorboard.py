"""TensorBoard scalars of a run folder, mirrored from its ``progress.csv`` and ``episodes.csv``.

``algos.train`` hands :class:`TensorBoardLog` to the loop as its ``on_evaluation``
callback. It never touches the agent, the envs or a random generator: after each
evaluation it reads the rows appended to the two CSVs since its last call and writes them
to ``<run>/tensorboard/`` with tensorboardX (a dependency of Ray Tune), every scalar
against the env step:

- ``progress.csv`` (one row per evaluation): ``eval/return_mean``, ``eval/return_std``,
  ``train/return_mean_100``, ``train/episodes``, ``loss/critic``, ``loss/actor``,
  ``loss/system``, ``loss/reward``, ``agent/fork_weight``, ``agent/fork_active_frac``,
  ``agent/replay_size``, ``time/steps_per_sec``, ``time/wall_time_s``, and each declared
  component's columns under the tag it declares (``loss/bc_term``, ``agent/bc_lambda``, ...;
  ``algos.components``) (empty values, e.g. losses before the first update, are skipped);
- ``episodes.csv`` (one row per training episode, at the step it ended):
  ``train/episode_return``, ``train/episode_length``.

A resumed run restores the CSVs of its checkpoint, so the first call of each session
writes both files from their first row into a new event file that starts with a purge
marker at step 0 (TensorBoard then drops what earlier sessions wrote) and deletes the
earlier event files: the TensorBoard log always equals the CSVs.
"""

from __future__ import annotations

import csv
import io
import math
import time
from pathlib import Path

from algos import components

TENSORBOARD_DIR = "tensorboard"
PROGRESS_TAGS = {
    "eval_return_mean": "eval/return_mean",
    "eval_return_std": "eval/return_std",
    "train_return_mean_100": "train/return_mean_100",
    "episode": "train/episodes",
    "critic_loss": "loss/critic",
    "actor_loss": "loss/actor",
    "system_loss": "loss/system",
    "reward_loss": "loss/reward",
    "fork_weight": "agent/fork_weight",
    "fork_active_frac": "agent/fork_active_frac",
    "replay_size": "agent/replay_size",
    "steps_per_sec": "time/steps_per_sec",
    "wall_time_s": "time/wall_time_s",
    **components.tensorboard_tags(),  # each declared component's columns (algos.components)
}
EPISODE_TAGS = {"return": "train/episode_return", "length": "train/episode_length"}


class _CsvTail:
    """The complete rows appended to a CSV since the last call."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset, self.header = path, 0, None

    def new_rows(self) -> list[dict]:
        if not self.path.exists():
            return []
        with self.path.open("rb") as f:
            f.seek(self.offset)
            data = f.read()
        complete = data[: data.rfind(b"\n") + 1]  # a row still being written waits
        self.offset += len(complete)
        lines = complete.decode().splitlines()
        if self.header is None and lines:
            self.header, lines = next(csv.reader([lines[0]])), lines[1:]
        return list(csv.DictReader(io.StringIO("\n".join(lines)), fieldnames=self.header))


def _number(text: str | None) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


class TensorBoardLog:
    """Writes a run folder's CSV rows as TensorBoard scalars (see the module docstring)."""

    def __init__(self, run_dir: str | Path) -> None:
        import tensorboardX  # noqa: F401  (fail here, before training, if it is missing)

        self.run_dir = Path(run_dir)
        self.log_dir = self.run_dir / TENSORBOARD_DIR
        self._writer = None
        self._progress = _CsvTail(self.run_dir / "progress.csv")
        self._episodes = _CsvTail(self.run_dir / "episodes.csv")

    def __call__(self, row: dict | None = None, checkpoint_dir: Path | None = None) -> None:
        """The loop's ``on_evaluation`` callback: write what the CSVs gained since the last
        call (the arguments are not used: the CSVs are the record)."""
        if self._writer is None:
            self._open()
        for log, tags in ((self._progress, PROGRESS_TAGS), (self._episodes, EPISODE_TAGS)):
            for r in log.new_rows():
                step = int(float(r["step"]))
                for column, tag in tags.items():
                    value = _number(r.get(column))
                    if value is not None:
                        self._writer.add_scalar(tag, value, global_step=step)
        self._writer.flush()

    def _open(self) -> None:
        from tensorboardX import SummaryWriter

        earlier = sorted(self.log_dir.glob("events.out.tfevents.*"))
        # The suffix keeps this session's file apart from one opened in the same second.
        self._writer = SummaryWriter(logdir=str(self.log_dir), purge_step=0,
                                     filename_suffix=f".{time.time_ns()}")
        self._writer.flush()
        for path in earlier:
            path.unlink(missing_ok=True)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
