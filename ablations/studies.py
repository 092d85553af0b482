"""The ablation studies and the plans they make.

A study is the base agent (a preset of ``algos.config``) plus the factor(s) it varies, as
plain data (:mod:`ablations.definitions`): the built-in ones are the table in
:mod:`ablations.builtin_studies`, a user's come from ``run --vary`` or a study file
(:mod:`ablations.user_studies`). A budget (:mod:`ablations.budgets`) says how long each run
is and how many seeds there are.
:func:`plan` turns (study, budget, envs, seeds, ...) into the validated list of runs that
the Ray Tune runner (:mod:`ablations.tune`) executes. Nothing here imports Ray or torch,
so ``python -m ablations list`` and every input error are fast.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ablations.budgets import BUDGETS, Budget, scaled_warmup
from ablations.builtin_studies import BUILT_IN, one_factor
from ablations.definitions import (
    BASE_PRESET,
    RUNTIME_FIELDS,
    PlanError,
    Study,
    Variant,
    build_study,
    column_value,
    level_label,
)
from algos import components
from algos.cli import unknown_name
from algos.config import SIZE_SETTINGS, ConfigError, TD3Config, check_env, field_names, make_config
from algos.schema import run_name
from algos.settings_text import SETTING_KINDS, SettingTextError, parse_setting

PAPER_ENVS = ("BipedalWalker-v3", "BipedalWalkerHardcore-v3")
# Settings added after experiments had been stored: while at these defaults they are left out
# of an experiment's identity, so an experiment stored before they existed still resumes. A
# component's own (algos.components) say so in their declaration.
LATER_DEFAULTS = {"failure_rule": "bank", **components.later_defaults()}


# ---- studies -----------------------------------------------------------------------------


def _config_key(cfg: TD3Config) -> str:
    return json.dumps(cfg.to_dict(), sort_keys=True)


def _union(studies: Sequence[Study]) -> Study:
    """Every distinct config of ``studies`` once; the base agent (td3-fork-bc with its
    defaults) first and named by its preset, the rest by their first study's name."""
    factors: list[str] = []
    for s in studies:
        factors += [f for f in s.factors if f not in factors]
    base = make_config(BASE_PRESET)
    base_key = _config_key(base)
    by_key: dict[str, Variant] = {}
    member_of: dict[str, list[str]] = {}
    for s in studies:
        for v in s.variants:
            key = _config_key(v.nominal_config())
            if key not in by_key:
                name = BASE_PRESET if key == base_key else v.name
                by_key[key] = Variant(name, v.preset, dict(v.overrides), {})
            member_of.setdefault(by_key[key].name, [])
            if s.name not in member_of[by_key[key].name]:
                member_of[by_key[key].name].append(s.name)
    ordered = sorted(by_key.values(), key=lambda v: v.name != BASE_PRESET)  # stable: base first
    variants = []
    for v in ordered:
        cfg = v.nominal_config()
        variants.append(Variant(v.name, v.preset, v.overrides,
                                {f: column_value(getattr(cfg, f)) for f in factors}))
    names = [v.name for v in variants]
    assert len(set(names)) == len(names), f"variant names of 'all' collide: {names}"
    return Study("all", "the union of every study, each distinct config run once",
                 tuple(factors), tuple(variants),
                 {k: tuple(v) for k, v in member_of.items()})


def _build_studies() -> dict[str, Study]:
    studies = {entry["name"]: build_study(entry, where=f"built-in study {entry['name']!r}")
               for entry in BUILT_IN}
    studies["all"] = _union(list(studies.values()))
    return studies


STUDIES: dict[str, Study] = _build_studies()
# The one-factor studies: name -> (TD3Config field, levels, description), from the table.
ONE_FACTOR: dict[str, tuple[str, tuple[Any, ...], str]] = {}


def _one_factor_index() -> None:
    ONE_FACTOR.clear()
    for entry in BUILT_IN:
        if len(entry.get("factors") or []) == 1:
            (factor,) = entry["factors"]
            levels = STUDIES[entry["name"]].definition["factors"][0]["levels"]
            ONE_FACTOR[entry["name"]] = (factor["key"], tuple(levels), entry["description"])


_one_factor_index()


def register_one_factor(name: str, field: str, levels: Sequence[Any], description: str) -> Study:
    """Add a built-in one-factor study of ``field`` on the base agent: ``levels`` as a study
    file writes them (``True``, ``"q"``, ``"400-300"``), the first the base agent's default
    (so that its baseline is the td3-fork-bc run every one-factor study shares). It joins
    ``ablations list``, ``all`` (after the arms ``all`` had), ``make ablation-NAME`` and
    every command that takes a study name. PlanError on a name taken or bad levels."""
    if name in STUDIES:
        raise PlanError(f"study {name!r} already exists; choose another name")
    entry = one_factor(name, field, levels, description)
    study = build_study(entry, where=f"built-in study {name!r}")
    base = make_config(BASE_PRESET)
    if study.variants[0].nominal_config() != base:
        first = study.definition["factors"][0]["levels"][0]
        raise PlanError(f"study {name!r}: its first level {first!r} must be {BASE_PRESET}'s "
                        f"default {column_value(getattr(base, study.factors[0]))!r}, the "
                        "baseline every one-factor study shares")
    BUILT_IN.append(entry)
    STUDIES.clear()
    STUDIES.update(_build_studies())
    _one_factor_index()
    return STUDIES[name]


def get_study(name: str) -> Study:
    if name not in STUDIES:
        raise PlanError(unknown_name("study", name, STUDIES))
    return STUDIES[name]


def study_of(meta: Mapping[str, Any]) -> Study:
    """The study a ``meta.json`` or experiment identity was made by: a user's study from
    the definition it records, a built-in one from its name."""
    definition = meta.get("definition")
    if definition:
        return build_study(definition, kind="recorded", where=f"the recorded study {meta.get('study')!r}")
    return get_study(meta["study"])


def get_budget(name: str) -> Budget:
    if name not in BUDGETS:
        raise PlanError(unknown_name("budget", name, BUDGETS))
    return BUDGETS[name]


# ---- plans -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trial:
    """One run of the grid."""

    variant: str
    env: str
    seed: int
    config: TD3Config  # as it will run (budget applied); device/torch_threads set at run time
    levels: Mapping[str, Any]  # factor column -> value (nominal: warm-up before scaling)


@dataclass(frozen=True)
class Plan:
    study: Study
    budget: Budget
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    variants: tuple[str, ...]
    steps: int | None  # --steps override (None: the budget's)
    overrides: Mapping[str, Any]  # applied to every run (tests, --set)
    trials: tuple[Trial, ...]
    warmup_note: str

    def trial_config(self, variant: str, env: str, seed: int) -> TD3Config:
        for t in self.trials:
            if (t.variant, t.env, t.seed) == (variant, env, seed):
                return t.config
        raise KeyError((variant, env, seed))

    def identity(self) -> dict[str, Any]:
        """What must match for a stored experiment to be resumed by this plan."""
        configs = sorted(json.dumps(_identity_settings(t.config), sort_keys=True)
                         for t in self.trials)
        digest = hashlib.sha256("\n".join(configs).encode()).hexdigest()[:16]
        by_trial = {run_name(t.variant, t.env, t.seed): _identity_settings(t.config)
                    for t in self.trials}
        # A user's study records its definition, so that the experiment can be read back
        # (export, resume by name) without the command or file that defined it.
        recorded = {"definition": dict(self.study.recorded)} if self.study.recorded else {}
        return {
            "study": self.study.name, "budget": self.budget.name, "envs": list(self.envs),
            "seeds": list(self.seeds), "variants": list(self.variants), "steps": self.steps,
            "overrides": {k: column_value(v) for k, v in sorted(self.overrides.items())},
            "trials": len(self.trials), "configs_sha256": digest, "configs": by_trial,
            **recorded,
        }

    def without(self, keys: set[str]) -> Plan:
        """This plan less the trials named ``variant/env/sSEED`` in ``keys`` (run reuse)."""
        kept = tuple(t for t in self.trials if run_name(t.variant, t.env, t.seed) not in keys)
        return dataclasses.replace(self, trials=kept)

    def env_config(self, env: str) -> TD3Config:
        """The config of the plan's first trial on ``env`` (limits and cadence are shared)."""
        return next(t.config for t in self.trials if t.env == env)


def _identity_settings(cfg: TD3Config) -> dict[str, Any]:
    return {k: v for k, v in cfg.to_dict().items()
            if k not in RUNTIME_FIELDS and not (k in LATER_DEFAULTS and v == LATER_DEFAULTS[k])}


def _limits(budget: Budget, env: str, steps: int | None) -> tuple[int | None, int | None]:
    budget_steps, episodes = budget.env_limits(env)
    return (steps if steps is not None else budget_steps), episodes


def parse_envs(values: Sequence[str] | None) -> tuple[str, ...]:
    """``--envs A B`` or ``--envs A,B``; None: the paper's two envs."""
    if not values:
        return PAPER_ENVS
    envs: list[str] = []
    for value in values:
        envs += [e for e in (part.strip() for part in value.split(",")) if e]
    if not envs:
        raise PlanError("--envs needs at least one Gymnasium id, e.g. BipedalWalker-v3")
    return tuple(dict.fromkeys(envs))


def parse_set(items: Sequence[str] | None) -> dict[str, Any]:
    """``--set key=value`` pairs into TD3Config overrides, each value read by
    :func:`algos.settings_text.parse_setting` (``hidden=64,64``, ``fork=off``, ``steps=none``)."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise PlanError(f"--set needs KEY=VALUE, got {item!r}")
        key, raw = (s.strip() for s in item.split("=", 1))
        key = key.replace("-", "_")
        if key not in SETTING_KINDS:
            raise PlanError(unknown_name("setting", key, field_names())
                            .replace("; valid:", " in --set; valid:", 1))
        try:
            out[key] = parse_setting(key, raw)
        except SettingTextError as e:
            raise PlanError(f"bad value {raw!r} for {key} in --set: expected {e.expected}") from None
    return out


def plan(study: str | Study, budget: str = "smoke", *, envs: Sequence[str] | None = None,
         seeds: int | Sequence[int] | None = None, steps: int | None = None,
         variants: Sequence[str] | None = None, overrides: Mapping[str, Any] | None = None,
         check_envs: bool = True) -> Plan:
    """Validate everything and build the grid. ``seeds``: a count N (seeds 0..N-1) or the
    seeds themselves, e.g. ``[3, 4]`` to add two seeds to a study run earlier with 3.
    Raises :class:`PlanError` or :class:`algos.config.ConfigError` (both one-line
    ValueErrors) on bad input. ``study``: a built-in study's name, or any :class:`Study`
    (a user's, :mod:`ablations.user_studies`)."""
    st = study if isinstance(study, Study) else get_study(study)
    bd = get_budget(budget)
    env_ids = parse_envs(envs)
    seed_ids = _seed_ids(seeds, bd)
    if steps is not None and (not isinstance(steps, int) or isinstance(steps, bool) or steps < 1):
        raise PlanError(f"--steps must be a positive integer, got {steps!r}")
    overrides = _decode_overrides(dict(overrides or {}))
    unknown = sorted(set(overrides) - set(field_names()))
    if unknown:
        raise PlanError(unknown_name("setting", unknown[0], field_names()))
    for key, flag in (("env", "--envs"), ("seed", "--seeds"), ("variant", "--variants"),
                      ("device", "--device"), ("torch_threads", "--cpus-per-trial")):
        if key in overrides:
            raise PlanError(f"cannot override {key!r} with --set: use {flag}")
    clash = [f for f in st.factors if f in overrides]
    if clash:
        raise PlanError(f"cannot override {clash[0]!r}: it is a factor of study {st.name!r}")
    chosen = st.variant_names if not variants else list(dict.fromkeys(variants))
    for name in chosen:
        st.variant(name)  # raises on an unknown name
    chosen = [n for n in st.variant_names if n in chosen]  # the study's order: baseline first

    if check_envs:
        for env in env_ids:
            check_env(env)

    trials = []
    notes: dict[str, list[str]] = {}
    for env in env_ids:
        for name in chosen:
            v = st.variant(name)
            for seed in seed_ids:
                cfg, note = _trial_config(st, bd, v, env, seed, steps, overrides)
                trials.append(Trial(name, env, seed, cfg, dict(v.levels)))
                if note and note not in notes.setdefault(env, []):
                    notes[env].append(note)
    if bd.scale_warmup and "warmup" not in overrides:
        per_env = "; ".join(f"{env}: {', '.join(n)}" for env, n in notes.items())
        warmup_note = (f"{bd.name} budget: warm-up scaled to its share of the paper budget "
                       f"(warm-up x steps / paper steps), {per_env}")
    elif "warmup" in overrides:
        warmup_note = f"warm-up set to {overrides['warmup']} for every run (override)"
    else:
        warmup_note = "warm-up as configured (not scaled)"
    return Plan(st, bd, env_ids, seed_ids, tuple(chosen), steps, overrides,
                tuple(trials), warmup_note)


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _seed_ids(seeds: int | Sequence[int] | None, bd: Budget) -> tuple[int, ...]:
    """The seeds to run: the budget's count, a count N (0..N-1), or a list of seeds."""
    if seeds is None:
        return tuple(range(bd.seeds))
    if _is_int(seeds):
        if seeds < 1:
            raise PlanError(f"--seeds must be a positive integer, got {seeds!r}")
        return tuple(range(seeds))
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence):
        raise PlanError(f"--seeds must be a positive integer, got {seeds!r}")
    bad = [s for s in seeds if not _is_int(s) or s < 0]
    if bad or not seeds:
        raise PlanError(f"--seed-list takes seeds >= 0, got {list(seeds)!r}")
    if len(set(seeds)) != len(seeds):
        raise PlanError(f"--seed-list names a seed twice: {list(seeds)!r}")
    return tuple(sorted(seeds))


def _trial_config(st: Study, bd: Budget, v: Variant, env: str, seed: int, steps: int | None,
                  overrides: Mapping[str, Any]) -> tuple[TD3Config, str | None]:
    """One run's config: the variant's preset and overrides, the budget, then ``overrides``;
    in a warm-up-scaling budget the warm-up is scaled unless overridden."""
    env_steps, env_episodes = _limits(bd, env, steps)
    settings: dict[str, Any] = {
        "env": env, "seed": seed, "steps": env_steps, "episodes": env_episodes,
        "eval_every": bd.eval_every, "eval_episodes": bd.eval_episodes,
        "checkpoint_every": bd.checkpoint_every, "max_episode_steps": bd.episode_cap(env),
    }
    settings.update(v.overrides)
    settings.update(overrides)
    note = None
    steps_run = settings["steps"]
    if bd.scale_warmup and "warmup" not in overrides and steps_run is not None:
        # scaled before the config is built: the unscaled warm-up may exceed the budget
        warmup = settings.get("warmup", TD3Config.warmup)
        settings["warmup"] = scaled_warmup(warmup, steps_run, env)
        note = f"{warmup} -> {settings['warmup']}"
    return make_config(v.preset, **settings), note


def _decode_overrides(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Overrides as they come back from JSON/Ray Tune (lists, '64-64' strings for sizes)."""
    out = {}
    for key, value in overrides.items():
        if key in SIZE_SETTINGS and isinstance(value, str):
            value = parse_setting(key, value)
        elif isinstance(value, list):
            value = tuple(value)
        out[key] = value
    return out


def run_counts(study: Study, n_envs: int = len(PAPER_ENVS)) -> dict[str, int]:
    """Runs per budget with the default envs and seeds."""
    return {b.name: len(study.variants) * n_envs * b.seeds for b in BUDGETS.values()}


__all__ = [
    "BASE_PRESET", "LATER_DEFAULTS", "ONE_FACTOR", "PAPER_ENVS", "RUNTIME_FIELDS", "STUDIES",
    "ConfigError", "Plan", "PlanError", "Study", "Trial", "Variant", "column_value",
    "get_budget", "get_study", "level_label", "parse_envs", "parse_set", "plan",
    "register_one_factor", "study_of",
]
