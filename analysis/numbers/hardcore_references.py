"""What the Hardcore report compares with, and where each number comes from: the study's
claim, the FORK authors' Hardcore notebook and RL Zoo's benchmark. The only typed-in numbers
of the Hardcore report are here."""

from __future__ import annotations

from dataclasses import dataclass

ENV = "BipedalWalkerHardcore-v3"
STUDY_NAME = "Learning to walk with TD3-FORK+BC"
STUDY_EPISODES = 1800  # the study's Hardcore runs (its Figures 2 and 3: one run per variant)
STUDY_CLAIM = (
    "adding BC to TD3-FORK \"provided significant performance improvement in the hardcore "
    "environment, allowing the agent to consistently crawl over the bigger obstacles\""
)
STUDY_RUNS_PER_ARM = 1

NOTEBOOK = "fork-notebook"
RL_ZOO = "rl-zoo"
SOURCES = {
    NOTEBOOK: "the FORK authors' Hardcore notebook, one run of their TD3-FORK variant "
              "(github.com/honghaow/FORK, `BipedalWalkerHardcore/"
              "TD3_FORK_BipedalWalkerHardcore_Colab.ipynb` at commit 12e002d, the training "
              "cell's printed log; 4 hours on a Colab GPU)",
    RL_ZOO: "RL Zoo's benchmark of trained agents, one run per algorithm "
            "(github.com/DLR-RM/rl-baselines3-zoo, `benchmark.md` at commit 0088472; the "
            "mean and std over its evaluation episodes)",
}


@dataclass(frozen=True)
class Reference:
    """One published number on Hardcore. ``episode`` is numbered from 1, as here (the
    notebook's log numbers from 0: its ``Ep. 1800`` is episode 1801)."""

    source: str  # a key of SOURCES
    algorithm: str
    measure: str  # "training" (mean of the last 100 training episodes) or "evaluation"
    value: float
    steps: int
    episode: int | None = None
    spread: float | None = None  # the std over evaluation episodes, where given
    note: str = ""

    @property
    def label(self) -> str:
        what = "100-episode training mean" if self.measure == "training" else "evaluation"
        spread = f" ± {self.spread:.0f}" if self.spread is not None else ""
        return f"{self.algorithm} {what} {self.value:.0f}{spread}"


REFERENCES = (
    Reference(NOTEBOOK, "TD3-FORK", "training", 226.07, 749_683, 1801,
              note="log line Ep. 1800: the study's 1800 episodes"),
    Reference(NOTEBOOK, "TD3-FORK", "training", 260.15, 1_000_207, 2103,
              note="log line Ep. 2102, the first past 1M steps"),
    Reference(NOTEBOOK, "TD3-FORK", "training", 286.53, 2_000_233, 3233,
              note="log line Ep. 3232, the first past 2M steps"),
    Reference(NOTEBOOK, "TD3-FORK", "evaluation", 301.18, 2_329_341, 3594,
              note="solved: 100 evaluation episodes after episode Ep. 3593 (training mean "
                   "309.75 then); the notebook stops there"),
    Reference(RL_ZOO, "TQC", "evaluation", 235.23, 2_000_000, spread=110.57,
              note="131 evaluation episodes"),
    Reference(RL_ZOO, "TD3", "evaluation", -98.12, 10_000_000, spread=16.09,
              note="75 evaluation episodes"),
)
