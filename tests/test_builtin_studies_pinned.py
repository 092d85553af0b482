"""Every built-in study's arms and plan identities are pinned: a stored experiment resumes
only while its plan's identity is unchanged, and ``--reuse`` finds a run only by its config.
``tests/data/builtin_studies.json`` was written from the study definitions as they stood when
the studies became data; a change to a built-in study's variants, their order, levels or
configs fails here first.

Regenerate it only for a deliberate change to a study (and say so in its commit):
stored experiments of that study then no longer resume."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ablations.budgets import BUDGETS
from ablations.studies import STUDIES, column_value, plan

PINNED = json.loads((Path(__file__).parent / "data" / "builtin_studies.json").read_text())
ENVS = {"paper": None, "Pendulum-v1": ["Pendulum-v1"]}


def describe(name: str) -> dict:
    st = STUDIES[name]
    return {"description": st.description, "factors": list(st.factors),
            "variants": [{"name": v.name, "preset": v.preset,
                          "overrides": {k: column_value(x) for k, x in v.overrides.items()},
                          "levels": {k: column_value(x) for k, x in v.levels.items()}}
                         for v in st.variants],
            "member_of": {k: list(x) for k, x in st.member_of.items()}}


def in_order(old: list, now: list) -> bool:
    """Whether ``now`` holds every item of ``old``, in its order (others may come between)."""
    kept = [x for x in now if x in old]
    return kept == old


def test_the_built_in_studies_keep_their_order():
    """Studies added later (a declared component's) may come between; 'all' comes last."""
    assert in_order(PINNED["order"], list(STUDIES)) and list(STUDIES)[-1] == "all"


@pytest.mark.parametrize("name", [n for n in PINNED["order"] if n != "all"])
def test_a_built_in_study_keeps_its_arms_and_identities(name):
    pinned = PINNED["studies"][name]
    assert describe(name) == {k: v for k, v in pinned.items() if k != "identities"}
    for budget in BUDGETS:
        for label, envs in ENVS.items():
            got = plan(name, budget, envs=envs).identity()["configs_sha256"]
            assert got == pinned["identities"][f"{budget}/{label}"], (budget, label)


def test_the_union_keeps_the_arms_it_had():
    """Studies added later add arms to 'all'; the arms it had keep their names, order,
    configs and memberships, so that 'all' with those variants plans what it planned."""
    pinned = PINNED["studies"]["all"]
    old = [v["name"] for v in pinned["variants"]]
    now = describe("all")
    assert in_order(old, [v["name"] for v in now["variants"]])
    assert in_order(pinned["factors"], now["factors"])
    kept = {v["name"]: v for v in now["variants"]}
    for v in pinned["variants"]:
        assert {k: kept[v["name"]][k] for k in ("preset", "overrides")} == \
            {k: v[k] for k in ("preset", "overrides")}
        assert {f: kept[v["name"]]["levels"][f] for f in pinned["factors"]} == v["levels"]
        assert in_order(pinned["member_of"][v["name"]], now["member_of"][v["name"]])
    for budget in BUDGETS:
        for label, envs in ENVS.items():
            got = plan("all", budget, envs=envs, variants=old).identity()["configs_sha256"]
            assert got == pinned["identities"][f"{budget}/{label}"], (budget, label)
