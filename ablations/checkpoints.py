"""Checkpoints of a trial on Tune's storage: which one to resume from, and pruning old ones.

A checkpoint Tune has finished persisting gets a completion marker; old ones are emptied
(the replay buffer is what costs disk) but keep their folder, so Tune's restored state never
names a missing folder.
"""

from __future__ import annotations

import json
import logging

from ablations.meta import now

KEEP_CHECKPOINTS = 2  # Tune checkpoints kept per trial (each holds the replay buffer)
COMPLETE_FILE = "ablation_complete.json"  # written into a checkpoint once Tune persisted it
PRUNED_FILE = "pruned.json"  # left in an emptied old checkpoint folder

log = logging.getLogger("ablations")


def prune_checkpoints(ctx, keep: int = KEEP_CHECKPOINTS) -> None:
    """Empty all but the newest ``keep`` of this trial's Tune checkpoints.

    Done here rather than with ``CheckpointConfig(num_to_keep)``: after a hard kill of the
    driver, Tune's restored state can name a checkpoint that was pruned since its last
    snapshot, and Tune refuses to restore a trial whose checkpoint folder is gone. So an old
    checkpoint is emptied (the replay buffer is what costs disk) but its folder stays, with
    a ``pruned.json`` note and no completion marker; a trial handed such a folder resumes
    from the newest complete checkpoint left (:func:`resume_checkpoint`)."""
    import pyarrow.fs

    try:
        storage = ctx.get_storage()
        fs, trial_path = storage.storage_filesystem, storage.trial_fs_path
        infos = fs.get_file_info(pyarrow.fs.FileSelector(trial_path, allow_not_found=True))
    except Exception as exc:  # keep training; disk use is the only cost
        log.warning("cannot prune old checkpoints: %s", exc)
        return
    names = sorted(i.path for i in infos if i.type == pyarrow.fs.FileType.Directory
                   and i.base_name.startswith("checkpoint_"))
    # Called right after the newest was marked complete, so the newest `keep` include it.
    for old in names[:-keep]:
        try:
            if fs.get_file_info(f"{old}/{PRUNED_FILE}").type == pyarrow.fs.FileType.File:
                continue
            fs.delete_dir_contents(old)
            with fs.open_output_stream(f"{old}/{PRUNED_FILE}") as f:
                f.write(json.dumps({"pruned": now()}).encode())
        except OSError:
            pass


def mark_complete(checkpoint, step: int | None) -> None:
    """Mark a checkpoint Tune has finished persisting (``tune.get_checkpoint()`` is the
    persisted copy once ``tune.report`` returns): a copy cut off by a kill has no marker."""
    if checkpoint is None:
        return
    with checkpoint.filesystem.open_output_stream(f"{checkpoint.path}/{COMPLETE_FILE}") as f:
        f.write(json.dumps({"step": step, "at": now()}).encode())


def resume_checkpoint(ctx, handed):
    """The checkpoint to resume from: the newest complete one of this trial on the storage.

    Usually that is the one Tune hands back (``handed``); after a hard kill of the driver
    Tune's last experiment snapshot can be seconds older than the newest checkpoint (or
    name one already pruned), and resuming from the newest loses nothing."""
    import pyarrow.fs
    from ray import tune

    try:
        storage = ctx.get_storage()
        fs, trial_path = storage.storage_filesystem, storage.trial_fs_path
        infos = fs.get_file_info(pyarrow.fs.FileSelector(trial_path, allow_not_found=True))
    except Exception as exc:
        log.warning("cannot list this trial's checkpoints (%s); using Tune's", exc)
        return handed
    names = sorted((i.path for i in infos if i.type == pyarrow.fs.FileType.Directory
                    and i.base_name.startswith("checkpoint_")), reverse=True)
    for path in names:
        if fs.get_file_info(f"{path}/{COMPLETE_FILE}").type == pyarrow.fs.FileType.File:
            if handed is not None and path.rstrip("/") != handed.path.rstrip("/"):
                log.warning("resuming from %s rather than Tune's %s", path, handed.path)
            return tune.Checkpoint(path=path, filesystem=fs)
    if handed is not None:
        log.warning("no complete checkpoint in %s; starting over", trial_path)
    return None

