"""The parts of Ray that ablations/tune.py uses beyond Ray Tune's public API.

Each of them can change without notice between Ray's minor versions (pyproject.toml bounds
``ray[tune]`` to the versions tested). If one of these tests fails after a Ray upgrade, the
runner would still start but lose a feature silently: resuming would ignore
``--max-concurrent`` (``Tuner._local_tuner._tune_config`` and the trial generator's saved
state, :mod:`ablations.concurrency`), or trials could neither find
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
    assert internal._tune_config.search_alg.max_concurrent == 3  # the resume's limit
    assert internal._tune_config.max_concurrent_trials is None  # not a second, ignored one
    assert internal._run_config.verbose == 0
    _apply_runtime_settings(tuner, max_concurrent=None, verbose=0)
    assert internal._tune_config.search_alg.max_concurrent == 0  # Tune's "no limit"


def test_a_resumed_grid_runs_as_many_trials_at_once_as_the_resuming_command_asks(tmp_path):
    """A grid started with --max-concurrent 1, resumed without it: Tune restores its
    generator's saved state, whose limit would stay 1; ours takes the resuming command's."""
    from ray.tune.experiment import Experiment
    from ray.tune.search.basic_variant import BasicVariantGenerator

    from ablations.concurrency import trial_generator

    first = trial_generator(1)
    first.add_configurations([Experiment("x", _noop, config={"a": tune.grid_search([1, 2, 3])},
                                         storage_path=str(tmp_path))])
    assert first.next_trial() is not None and first.next_trial() is None  # one at a time
    first.save_to_dir(str(tmp_path), "first")

    plain = BasicVariantGenerator()  # what Tune itself would build for no limit ...
    plain.restore_from_dir(str(tmp_path))
    assert plain.max_concurrent == 1  # ... and the saved state brings the old limit back

    resumed = trial_generator(None)
    resumed.restore_from_dir(str(tmp_path))
    trials = [resumed.next_trial() for _ in range(3)]
    assert resumed.max_concurrent == 0
    assert [t is not None for t in trials] == [True, True, False]  # the other two, at once
    assert [t.config["a"] for t in trials[:2]] == [2, 3]  # the grid goes on where it was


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
