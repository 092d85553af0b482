"""The parts of Ray that ablations/tune.py uses beyond Ray Tune's public API.

Each of them can change without notice between Ray's minor versions (pyproject.toml bounds
``ray[tune]`` to the versions tested). If one of these tests fails after a Ray upgrade, the
runner would still start but lose a feature silently: resuming would ignore
``--max-concurrent`` (``Tuner._local_tuner._tune_config``), or trials could neither find
their newest complete checkpoint nor prune old ones (``TuneContext.get_storage()``).
Fix ablations/tune.py for the new Ray, or keep Ray within the bound.
"""

from __future__ import annotations

from ray import tune


def _noop(config):  # a trainable that is never run: the Tuner is only constructed
    pass


def test_the_tuner_keeps_its_configs_where_the_resume_sets_them(tmp_path):
    from ablations.tune import _apply_runtime_settings

    tuner = tune.Tuner(_noop, run_config=tune.RunConfig(storage_path=str(tmp_path), name="x"))
    internal = getattr(tuner, "_local_tuner", None)
    assert internal is not None, "ray.tune.Tuner has no _local_tuner any more"
    for name in ("_tune_config", "_run_config"):
        assert hasattr(internal, name), f"Tuner._local_tuner has no {name} any more"
    _apply_runtime_settings(tuner, max_concurrent=3, verbose=0)
    assert internal._tune_config.max_concurrent_trials == 3
    assert internal._run_config.verbose == 0


def test_a_trial_context_reaches_the_storage_of_its_checkpoints(tmp_path):
    import pyarrow.fs
    from ray.train._internal.storage import StorageContext
    from ray.tune.context import TuneContext

    for method in ("get_storage", "get_trial_resources", "get_trial_dir"):
        assert callable(getattr(TuneContext, method, None)), f"TuneContext.{method} is gone"
    storage = StorageContext(storage_path=str(tmp_path), experiment_dir_name="exp",
                             trial_dir_name="trial")
    assert isinstance(storage.storage_filesystem, pyarrow.fs.FileSystem)
    assert storage.trial_fs_path == str(tmp_path / "exp" / "trial")
