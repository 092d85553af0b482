"""How a study's returns were measured, and whether two studies' runs may be compared.

Two runs' returns are comparable only on the same task measured the same way: the same env
id, the same episode time limit (a 500-step Pendulum-v1 episode scores about 2.5 times a
200-step one), the same number of evaluation episodes per evaluation, and the same reward
scale (the harness trains on shaped rewards but logs and evaluates the env's raw ones; an
external run could log shaped ones). Joining or comparing runs (``ablations merge``, run
reuse, ``analysis report --baseline-from``) checks these and refuses a mismatch unless the
user insists, in which case the report says so beside its verdicts.

A study's protocol is read from its ``meta.json``: a ``protocol`` entry (per env, written
by the importers, with None where the source does not record a field and ``notes`` saying
how each known one was found), else, for the harness's own studies, their ``eval``
settings. Plain Python (Gymnasium only to look up an env's registered time limit), so every
package can import it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from algos.config import TD3Config, env_time_limit

FIELDS = ("max_episode_steps", "eval_episodes", "returns")
WORDS = {"max_episode_steps": "episode time limit", "eval_episodes": "evaluation episodes",
         "returns": "reward scale"}
RAW = "raw"  # the env's own rewards; the harness's logs and evaluations are always raw

Protocol = dict[str, Any]  # field -> value, None where unknown; "notes": field -> how known


def run_protocol(cfg: TD3Config) -> Protocol:
    """The protocol of one of the harness's runs, from its settings."""
    limit = cfg.max_episode_steps or env_time_limit(cfg.env)
    return {"max_episode_steps": limit, "eval_episodes": cfg.eval_episodes, "returns": RAW}


def study_protocols(meta: Mapping | None, envs: Iterable[str]) -> dict[str, Protocol]:
    """env -> the protocol of a study's runs on it, from its ``meta.json`` (see the module
    docstring); every field None (unknown) where the meta records nothing."""
    meta = meta or {}
    recorded = meta.get("protocol") if isinstance(meta.get("protocol"), Mapping) else {}
    evaluation = meta.get("eval") if isinstance(meta.get("eval"), Mapping) else {}
    harness = "every" in evaluation  # written by ablations.meta: the harness's own runs
    out = {}
    for env in envs:
        if env in recorded:
            out[env] = {**{f: None for f in FIELDS}, **recorded[env]}
            continue
        protocol: Protocol = {f: None for f in FIELDS}
        protocol["eval_episodes"] = _single(evaluation.get("episodes"))
        if harness:
            limit = evaluation.get("max_episode_steps")
            limit = limit.get(env) if isinstance(limit, Mapping) else limit
            protocol["max_episode_steps"] = limit or env_time_limit(env)
            protocol["returns"] = RAW
        out[env] = protocol
    return out


def _single(value: Any) -> int | None:
    """An episode count, from a number or a one-element list (an import's ``eval.episodes``)."""
    if isinstance(value, list):
        return int(value[0]) if len(value) == 1 else None
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else None


def _show(field: str, value: Any) -> str:
    if field == "max_episode_steps":
        return f"{value:,} steps"
    return f"{value} episodes" if field == "eval_episodes" else str(value)


def compare(label_a: str, a: Mapping[str, Protocol], label_b: str,
            b: Mapping[str, Protocol]) -> tuple[list[str], list[str]]:
    """(mismatches, unknowns) between two studies' protocols on the envs both have, each a
    phrase naming the field, the env and both sides, e.g. ``episode time limit on
    Pendulum-v1: components 500 steps, sb3-td3 200 steps``. A field one side does not
    record is no mismatch but an unknown, unless what it did record contradicts the
    other (an episode longer than the other's time limit)."""
    mismatches, unknowns = [], []
    for env in [e for e in a if e in b]:
        for field in FIELDS:
            x, y = a[env].get(field), b[env].get(field)
            what = f"{WORDS[field]} on {env}"
            if x is not None and y is not None:
                if x != y:
                    mismatches.append(f"{what}: {label_a} {_show(field, x)}, "
                                      f"{label_b} {_show(field, y)}")
                continue
            if x is None and y is None:
                unknowns.append(f"{what}: recorded by neither {label_a} nor {label_b}")
                continue
            if y is None:  # one side records the field: ``known`` says ``limit``
                known, limit, blind, theirs = label_a, x, label_b, b[env]
            else:
                known, limit, blind, theirs = label_b, y, label_a, a[env]
            longest = theirs.get("longest_episode")
            if field == "max_episode_steps" and longest and longest > limit:
                mismatches.append(f"{what}: {known} {_show(field, limit)}, {blind} ran "
                                  f"episodes of {longest:,} steps")
                continue
            seen = f" (its longest episode: {longest:,} steps)" if field == "max_episode_steps" \
                and longest else ""
            unknowns.append(f"{what}: {known} {_show(field, limit)}, not recorded for "
                            f"{blind}{seen}")
    return mismatches, unknowns


def refusal(mismatches: list[str], flag: str = "--allow-mismatch") -> str:
    """The one line that refuses a comparison of runs measured differently."""
    return (f"runs measured differently are not compared: {'; '.join(mismatches)} "
            f"({flag} compares them anyway, and the report's verdicts say so)")
