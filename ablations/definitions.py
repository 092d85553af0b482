"""A study as plain data, and the :class:`Study` it defines.

Every study, built-in (:mod:`ablations.builtin_studies`), written on the command line
(``run --vary KEY=V1,V2``) or in a study file (``run path/to/study.toml``), is one mapping
with these keys, the same ones a study file holds::

    name         the study's name: its folder under --out and its tidy table's study column
    description  what it asks, in a few words
    base         the preset its arms change (default td3-fork-bc)
    factors      [{key, levels}, ...]: TD3Config settings and their levels, the first level
                 of each the baseline's; with several factors, every combination (a full
                 factorial, the first factor's levels outermost)
    columns      further settings recorded as factor columns (the presets' fork and bc)
    arms         [{name?, preset?, set?}, ...]: further arms, each a preset (default: base)
                 with settings changed (``set``); the arm's settings become factor columns
    claims       [{arm, score, direction, says?}, ...]: what the study expects of an arm
                 against the baseline, tested by the report and by ``--until-decided``

:func:`build_study` checks it all and gives one-line :class:`PlanError` messages naming the
bad value and the valid ones; :func:`definition_record` is the mapping as JSON, recorded in a
user study's ``meta.json`` and experiment identity so that resume, merge, reuse and the
analysis rebuild the study without the command line or file that defined it. Nothing here
imports Ray, torch or pandas.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from algos.cli import unknown_name
from algos.config import VARIANTS, ConfigError, TD3Config, field_names, make_config
from algos.settings_text import SETTING_KINDS, SettingTextError, parse_setting

BASE_PRESET = "td3-fork-bc"  # the study's final agent: every one-factor study varies it
# Settings of where a trial runs, not of what it computes: they may change between a run
# and its resume (another machine, more CPUs) and are not part of the experiment's identity.
RUNTIME_FIELDS = ("device", "torch_threads")
BUILT_IN = "built-in"
KEYS = ("name", "description", "base", "factors", "columns", "arms", "claims")
# Settings a study cannot vary, and the flag that sets them: what a run is (its env, seed
# and preset), where it runs, and how long and how it is measured (the budget's, the same
# for every arm so that the arms' scores compare).
NOT_VARIED = {
    "env": "--envs", "seed": "--seeds", "variant": "--base (the preset the arms change)",
    "device": "--device", "torch_threads": "--cpus-per-trial",
    "steps": "--steps or --budget", "episodes": "--budget",
    "eval_every": "--budget or --set", "eval_episodes": "--budget or --set",
    "checkpoint_every": "--budget or --set", "max_episode_steps": "--budget or --set",
}
DIRECTIONS = {"higher": 1, "lower": -1, 1: 1, -1: -1}
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


class PlanError(ValueError):
    """Bad input to the ablation CLI; the message is one line naming the valid choices."""


@dataclass(frozen=True)
class Variant:
    """One arm of a study: a preset plus overrides; ``levels`` are its factor values as they
    appear in the tidy table's factor columns."""

    name: str
    preset: str
    overrides: Mapping[str, Any]
    levels: Mapping[str, Any]

    def nominal_config(self, **extra: Any) -> TD3Config:
        return make_config(self.preset, **{**self.overrides, **extra})


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    factors: tuple[str, ...]  # factor column names (TD3Config field names)
    variants: tuple[Variant, ...]  # the first is the baseline
    member_of: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # only for "all"
    kind: str = BUILT_IN  # or where a user's study came from: a file, --vary, a recording
    definition: Mapping[str, Any] | None = None  # its data, as JSON (definition_record)

    @property
    def variant_names(self) -> list[str]:
        return [v.name for v in self.variants]

    @property
    def recorded(self) -> Mapping[str, Any] | None:
        """What an experiment of this study records of it: a user's study its definition (no
        command or file rebuilds it later); a built-in study nothing, its name says it all."""
        return None if self.kind == BUILT_IN else self.definition

    @property
    def claims(self) -> list[dict]:
        return list((self.definition or {}).get("claims") or [])

    def variant(self, name: str) -> Variant:
        for v in self.variants:
            if v.name == name:
                return v
        raise PlanError(unknown_name("variant", name, self.variant_names)
                        .replace("; valid:", f" for study {self.name!r}; valid:", 1))


def level_label(value: Any) -> str:
    """How a factor value reads in a variant name: on/off, 400-300, 2.5, 10000."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, (tuple, list)):
        return "-".join(str(v) for v in value)
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def column_value(value: Any) -> Any:
    """How a factor value is stored in the tidy table (tuples as '400-300', else as is)."""
    if isinstance(value, (tuple, list)):
        return "-".join(str(v) for v in value)
    return value


# ---- settings and their values ------------------------------------------------------------


def check_key(key: str, where: str) -> str:
    """A setting a study may vary (``-`` read as ``_``); PlanError naming the flag to use
    for one it may not."""
    key = key.strip().replace("-", "_")
    if key in NOT_VARIED:
        kind = "a runtime setting: where a run runs, not what it computes" \
            if key in RUNTIME_FIELDS else "the same for every arm of a study"
        raise PlanError(f"cannot vary {key!r} in {where}: it is {kind}; use {NOT_VARIED[key]}")
    if key not in SETTING_KINDS:
        valid = [f for f in field_names() if f not in NOT_VARIED]
        raise PlanError(unknown_name("setting", key, valid).replace("; valid:", f" in {where}; valid:", 1))
    return key


def parse_value(key: str, value: Any, where: str) -> Any:
    """A setting's value from text (``400-300``, ``on``, ``5e-3``) or from a TOML/JSON value
    (``[400, 300]``, ``true``, ``0.005``), read the one way ``--set`` reads text."""
    if isinstance(value, str):
        text: str | list[str] = value
    elif isinstance(value, (list, tuple)):
        text = [str(v) for v in value]
    elif value is None:
        text = "none"
    elif isinstance(value, (bool, int, float)):
        text = str(value)
    else:
        raise PlanError(f"bad value {value!r} for {key} in {where}: expected a number, text, "
                        "true/false or a list of sizes")
    try:
        return parse_setting(key, text)
    except SettingTextError as e:
        raise PlanError(f"bad value {e.text!r} for {key} in {where}: expected {e.expected}") from None


def _config(preset: str, overrides: Mapping[str, Any], where: str) -> TD3Config:
    try:
        return make_config(preset, **overrides)
    except ConfigError as e:
        raise PlanError(f"{e} (in {where})") from None


# ---- the definition -----------------------------------------------------------------------


def _mapping(data: Any, what: str, allowed: Sequence[str], where: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise PlanError(f"{what} in {where} must be a table of {', '.join(allowed)}, got {data!r}")
    for key in data:
        if key not in allowed:
            raise PlanError(unknown_name(f"key of {what}", key, allowed)
                            .replace("; valid:", f" in {where}; valid:", 1))
    return data


def _list(data: Any, what: str, where: str) -> list:
    if data is None:
        return []
    if not isinstance(data, (list, tuple)):
        raise PlanError(f"{what} in {where} must be a list, got {data!r}")
    return list(data)


def _text(data: Any, what: str, where: str) -> str:
    if not isinstance(data, str) or not data.strip() or "\n" in data:
        raise PlanError(f"{what} in {where} must be one line of text, got {data!r}")
    return data.strip()


def check_name(name: Any, where: str) -> str:
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise PlanError(f"bad study name {name!r} in {where}: expected letters, digits, '.', "
                        "'-' or '_' (it names the study's folder), e.g. tau")
    return name


def _base(data: Mapping[str, Any], where: str) -> str:
    base = data.get("base", BASE_PRESET)
    if base not in VARIANTS:
        raise PlanError(unknown_name("base preset", base, VARIANTS)
                        .replace("; valid:", f" in {where}; valid:", 1))
    return base


def _factors(data: Mapping[str, Any], base: str, where: str) -> list[tuple[str, list[Any]]]:
    """Each factor's key and parsed levels: at least two, none twice (``0.005`` and ``5e-3``
    are one level), each a valid config of ``base``."""
    out: list[tuple[str, list[Any]]] = []
    for raw in _list(data.get("factors"), "factors", where):
        f = _mapping(raw, "a factor", ("key", "levels"), where)
        if "key" not in f:
            raise PlanError(f"a factor in {where} has no key (expected key and levels)")
        key = check_key(str(f["key"]), where)
        if key in (k for k, _ in out):
            raise PlanError(f"factor {key!r} is given twice in {where}; give its levels once")
        given = _list(f.get("levels"), f"{key}'s levels", where)
        levels = [parse_value(key, v, where) for v in given]
        if len(levels) < 2:
            raise PlanError(f"factor {key!r} in {where} has {len(levels)} level(s); a study "
                            f"compares at least two, the first the baseline's, e.g. {key}=A,B")
        for i, level in enumerate(levels):
            if level in levels[:i]:  # after parsing: 0.005 and 5e-3, on and true are one
                first = levels.index(level)
                raise PlanError(f"levels {given[first]!r} and {given[i]!r} of {key!r} in {where} "
                                f"are the same value, {level_label(level)}; give each level once")
            _config(base, {key: level}, where)
        out.append((key, levels))
    return out


def _arms(data: Mapping[str, Any], base: str, where: str) -> list[Variant]:
    """The further arms: a preset (default ``base``) with settings changed."""
    out = []
    for raw in _list(data.get("arms"), "arms", where):
        a = _mapping(raw, "an arm", ("name", "preset", "set"), where)
        preset = a.get("preset", base)
        if preset not in VARIANTS:
            raise PlanError(unknown_name("preset", preset, VARIANTS)
                            .replace("; valid:", f" of an arm in {where}; valid:", 1))
        sets = a.get("set") or {}
        if not isinstance(sets, Mapping):
            raise PlanError(f"an arm's set in {where} must be a table of settings, got {sets!r}")
        keys = [check_key(str(k), where) for k in sets]
        overrides = {k: parse_value(k, v, where) for k, v in zip(keys, sets.values())}
        if "name" in a:
            name = a["name"]
            # a run is named variant/env/sSEED: no '/' in it, nor spaces (one word on the CLI)
            if not isinstance(name, str) or not name or "/" in name or len(name.split()) != 1:
                raise PlanError(f"bad arm name {name!r} in {where}: expected one word without '/', "
                                "e.g. lr=0.001")
        elif overrides:
            name = "+".join(f"{k}={level_label(v)}" for k, v in overrides.items())
        else:
            name = preset
        _config(preset, overrides, where)
        out.append(Variant(name, preset, overrides, {}))
    return out


def _grid(factors: list[tuple[str, list[Any]]], base: str) -> list[Variant]:
    """Every combination of the factors' levels on ``base``, the first levels' first."""
    if not factors:
        return []  # (the product of no factors is one empty combination, not none)
    keys = [k for k, _ in factors]
    out = []
    for combo in itertools.product(*(levels for _, levels in factors)):
        overrides = dict(zip(keys, combo))
        name = "+".join(f"{k}={level_label(v)}" for k, v in overrides.items())
        out.append(Variant(name, base, overrides, {}))
    return out


def build_study(data: Mapping[str, Any], kind: str = BUILT_IN, where: str | None = None) -> Study:
    """The :class:`Study` a definition describes, every value checked (PlanError)."""
    where = where or (f"study {data.get('name')!r}" if isinstance(data, Mapping) else "a study")
    data = _mapping(data, "a study", KEYS, where)
    name = check_name(data.get("name"), where)
    base = _base(data, where)
    factors = _factors(data, base, where)
    variants = _grid(factors, base) + _arms(data, base, where)
    if len(variants) < 2:
        raise PlanError(f"study {name!r} in {where} has {len(variants)} arm(s); give a factor "
                        "with two or more levels, or arms to compare")
    columns = [k for k, _ in factors]
    for key in _list(data.get("columns"), "columns", where):
        if key not in SETTING_KINDS:
            raise PlanError(unknown_name("setting", key, field_names())
                            .replace("; valid:", f" in columns of {where}; valid:", 1))
        columns.append(key)
    for v in variants:
        columns += list(v.overrides)
    columns = list(dict.fromkeys(columns))
    configs: dict[str, str] = {}
    built = []
    for v in variants:
        cfg = v.nominal_config()
        if v.name in configs:
            raise PlanError(f"study {name!r} in {where} has two arms named {v.name!r}")
        twin = next((n for n, c in configs.items() if c == _key(cfg)), None)
        if twin is not None:
            raise PlanError(f"arms {twin!r} and {v.name!r} of {where} are the same config")
        configs[v.name] = _key(cfg)
        built.append(Variant(v.name, v.preset, v.overrides,
                             {f: column_value(getattr(cfg, f)) for f in columns}))
    on_base = bool(factors) or any("preset" not in a for a in _list(data.get("arms"), "", where))
    description = _text(data.get("description") or _default_description(factors, variants),
                        "description", where)
    study = Study(name, f"{description} (on {base})" if on_base else description,
                  tuple(columns), tuple(built), kind=kind)
    claims = check_claims(data.get("claims"), study, where)
    return Study(study.name, study.description, study.factors, study.variants, kind=kind,
                 definition=definition_record(data, factors, built, claims, description))


def _key(cfg: TD3Config) -> str:
    return json.dumps(cfg.to_dict(), sort_keys=True)


def _default_description(factors: list[tuple[str, list[Any]]], variants: list[Variant]) -> str:
    if factors:
        return " x ".join(f"{k} {' vs '.join(level_label(v) for v in levels)}"
                          for k, levels in factors)
    return " vs ".join(v.name for v in variants)


def check_claims(claims: Any, study: Study, where: str) -> list[dict]:
    """Each claim names an arm of the study (not its baseline), a score the analysis
    tests and a direction: higher or lower than the baseline."""
    out = []
    for raw in _list(claims, "claims", where):
        c = _mapping(raw, "a claim", ("arm", "score", "direction", "says"), where)
        missing = [k for k in ("arm", "score", "direction") if k not in c]
        if missing:
            raise PlanError(f"a claim in {where} has no {missing[0]} (expected arm, score, "
                            "direction and optionally says)")
        arms = study.variant_names[1:]
        if c["arm"] not in arms:
            raise PlanError(unknown_name("arm", c["arm"], arms)
                            .replace("; valid:", f" in a claim of {where} (the baseline "
                                     f"{study.variant_names[0]!r} is what arms are compared "
                                     "with); valid:", 1))
        from analysis.numbers.claims import ARM_SCORES  # pandas: only for studies with claims

        if c["score"] not in ARM_SCORES:
            raise PlanError(unknown_name("score", c["score"], ARM_SCORES)
                            .replace("; valid:", f" in a claim of {where}; valid:", 1))
        direction = c["direction"]
        if isinstance(direction, bool) or direction not in DIRECTIONS:
            raise PlanError(f"bad direction {direction!r} in a claim of {where}: expected "
                            "higher or lower (than the baseline)")
        says = _text(c["says"], "a claim's says", where) if "says" in c else None
        out.append({"arm": c["arm"], "score": c["score"], "direction": DIRECTIONS[direction],
                    **({"says": says} if says else {})})
    return out


def definition_record(data: Mapping[str, Any], factors: list[tuple[str, list[Any]]],
                      variants: list[Variant], claims: list[dict], description: str) -> dict:
    """The definition as JSON, each value as the tidy table writes it (``400-300``): what
    :func:`build_study` reads back to the same study."""
    record: dict[str, Any] = {"name": data["name"], "description": description,
                              "base": data.get("base", BASE_PRESET)}
    record["factors"] = [{"key": k, "levels": [column_value(v) for v in levels]}
                         for k, levels in factors]
    if data.get("columns"):
        record["columns"] = list(data["columns"])
    grid = len(variants) - len(_list(data.get("arms"), "", ""))
    arms = []
    for raw, v in zip(_list(data.get("arms"), "", ""), variants[grid:]):
        arm: dict[str, Any] = {"name": v.name}
        if "preset" in raw:
            arm["preset"] = v.preset
        if v.overrides:
            arm["set"] = {k: column_value(x) for k, x in v.overrides.items()}
        arms.append(arm)
    if arms:
        record["arms"] = arms
    if claims:
        record["claims"] = claims
    return record


__all__ = ["BASE_PRESET", "BUILT_IN", "RUNTIME_FIELDS", "PlanError", "Study", "Variant",
           "build_study", "check_key", "column_value", "level_label", "parse_value"]
