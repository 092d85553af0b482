"""What entered replay: the training episodes failure replay discarded, per arm.

The harness logs, per training episode, whether it was stored in the replay buffer
(``episodes.csv`` column ``stored``; failure replay keeps at most one successful episode per
``failure_ratio`` failed ones and discards the rest). A study whose factor is meant to change
what is stored, but whose runs never discarded an episode, compared arms that kept the same
episodes: its report must say so.
"""

from __future__ import annotations

import pandas as pd

from .load import Study

# Factors that act on what is stored; a study varying one of them is about storage.
STORAGE_FACTORS = ("failure_replay", "failure_ratio", "success_return")


def discards(study: Study) -> pd.DataFrame | None:
    """Per run: episodes, episodes stored and discarded; None without a ``stored`` column."""
    episodes = study.episodes
    if episodes is None or "stored" not in episodes.columns:
        return None
    stored = pd.to_numeric(episodes["stored"], errors="coerce")
    table = (
        episodes.assign(_stored=stored.fillna(1).astype(bool))
        .groupby(["env", "variant", "seed"], sort=False)["_stored"]
        .agg(episodes="size", stored="sum")
        .reset_index()
    )
    table["discarded"] = table["episodes"] - table["stored"]
    return table


def _storage_factors(study: Study) -> list[str]:
    factors = list((study.meta or {}).get("factors") or [])
    return [f for f in factors if f in STORAGE_FACTORS]


def warnings(study: Study) -> list[str]:
    """A warning per storage factor the study varies when no run discarded an episode."""
    table = discards(study)
    if table is None:
        return []
    found = []
    for factor in _storage_factors(study):
        if int(table["discarded"].sum()) == 0:
            found.append(
                f"the study varies {factor}, but no run discarded a single training episode "
                f"(0 of {int(table['episodes'].sum()):,}; episodes.csv column `stored`): every "
                "episode entered replay in every arm, so the arms saw the same data as far as "
                f"{factor} is concerned and differ only in how transitions were staged; this "
                "study does not measure the effect of discarding episodes"
            )
    return found
