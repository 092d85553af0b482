"""The trial generator of ``ablations run``: Tune's grid generator, whose limit on trials at
once is the running command's ``--max-concurrent``, also when it resumes an experiment.

Tune saves its generator's state with the experiment and a resumed experiment restores it,
``max_concurrent`` included: a grid started with ``--max-concurrent 1`` would run one trial
at a time for good, whatever the resuming command asks (and ``TuneConfig``'s
``max_concurrent_trials`` is not consulted again). This generator restores everything but
that limit.
"""

from __future__ import annotations

from ray.tune.search.basic_variant import BasicVariantGenerator


class SessionConcurrency(BasicVariantGenerator):
    """``BasicVariantGenerator(max_concurrent=...)`` that keeps its own limit on restore.
    An experiment's tuner.pkl names this class: moving or renaming it would leave the
    experiments started before unable to resume."""

    def set_state(self, state: dict) -> None:
        super().set_state({**state, "max_concurrent": self.max_concurrent})


def trial_generator(max_concurrent: int | None) -> SessionConcurrency:
    """The generator for a run or a resume: ``None`` is no limit (Tune's 0)."""
    return SessionConcurrency(max_concurrent=max_concurrent or 0)
