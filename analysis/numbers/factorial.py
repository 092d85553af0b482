"""Main effects and interactions of a full-factorial study, on the cells' IQMs.

A study is factorial on an env when its factor columns (``meta.json``'s ``factors``) that
take two or more values there cross fully: two or more such factors, and exactly one
variant in each combination of their levels. The components study is the 2x2 of FORK x BC;
``run --vary init=xavier,orthogonal --vary hidden=400-300,256-256`` is another 2x2; a
one-factor study, or one with an extra arm (failure-replay's notebook rule), is none.

Each effect is a contrast of the cell IQMs (means below 4 runs), from the cells' own
standard errors (:func:`analysis.numbers.intervals.contrast`): a level's **main effect** is
its gain over the factor's reference level averaged over every level of the other factors;
an **interaction** of levels of two factors is half the difference between the first's gain
at the second's level and at the second's reference, so that on a 2x2 the first's gain is
(main effect + interaction) at the second's level and (main effect - interaction) at its
reference; of k factors, half the difference of the (k-1)-factor interactions. A switch's
reference is off (its effect is turning it on); any other factor's is its first level in
the study's definition (the baseline's), else in the table.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import intervals, stats
from .tables import COMPARED_METRICS, _check_metric, _order, _values

COMPONENT_FACTORS = ("fork", "bc")  # the components study's, where no meta.json names any
SWITCH_NAMES = {"fork": "FORK", "bc": "BC"}  # how the components study names its switches
COLUMNS = ["env", "metric", "effect", "estimate", "ci_low", "ci_high", "p", "p_holm", "cells"]
SWITCH_WORDS = {"true": True, "false": False, "on": True, "off": False}


@dataclass(frozen=True)
class Factor:
    name: str
    levels: tuple  # the reference level first
    switch: bool  # on/off: its reference is off

    def label(self, level) -> str:
        if self.switch:
            return SWITCH_NAMES.get(self.name, self.name)
        shown = int(level) if isinstance(level, float) and level.is_integer() else level
        return f"{self.name}={shown}"


def _switch(values: Sequence) -> list[bool] | None:
    """The values as on/off, or None unless each is a bool (or reads true/false, on/off)."""
    out = []
    for v in values:
        if isinstance(v, (bool, np.bool_)):
            out.append(bool(v))
        elif isinstance(v, str) and v.strip().lower() in SWITCH_WORDS:
            out.append(SWITCH_WORDS[v.strip().lower()])
        else:
            return None
    return out


def _defined_levels(definition: Mapping | None, name: str) -> list:
    for f in (definition or {}).get("factors") or []:
        if f.get("key") == name:
            return list(f.get("levels") or [])
    return []


def design(scores: pd.DataFrame, env: str, factors: Sequence[str],
           definition: Mapping | None = None) -> tuple[list[Factor], dict[tuple, str]] | None:
    """The varied factors on ``env`` and the variant of each cell (a tuple of levels in the
    factors' order), or None when the scores there are not a full factorial of two or more."""
    present = [f for f in factors if f in scores.columns]
    in_env = scores[scores["env"] == env]
    # Variants without the factors (an imported baseline, report --baseline-from) sit outside.
    in_env = in_env[in_env[present].notna().all(axis=1)] if present else in_env.iloc[:0]
    runs = in_env.drop_duplicates("variant")
    columns: dict[str, list] = {}
    varied: list[Factor] = []
    for name in present:
        values = list(runs[name])
        switches = _switch(values)
        columns[name] = switches if switches is not None else values
        distinct = list(dict.fromkeys(columns[name]))
        if len(distinct) < 2:
            continue
        if switches is not None:
            levels = (False, True)
        else:
            defined = _defined_levels(definition, name)
            levels = tuple(sorted(distinct, key=lambda v: (v not in defined,
                                                          defined.index(v) if v in defined else 0)))
        varied.append(Factor(name, levels, switches is not None))
    if len(varied) < 2:
        return None
    cells: dict[tuple, set] = {}
    for i, variant in enumerate(runs["variant"]):
        cells.setdefault(tuple(columns[f.name][i] for f in varied), set()).add(variant)
    if len(cells) != math.prod(len(f.levels) for f in varied) or any(len(v) != 1 for v in cells.values()):
        return None
    return varied, {key: next(iter(v)) for key, v in cells.items()}


def cell_order(varied: Sequence[Factor]) -> list[tuple]:
    """Every cell, the first factor's levels changing fastest: (off, off), (on, off), ..."""
    return [tuple(reversed(c)) for c in itertools.product(*(f.levels for f in reversed(varied)))]


def contrasts(varied: Sequence[Factor]) -> list[tuple[str, list[float]]]:
    """Each main effect, then each interaction by order (pairs, then triples...), as
    (name, weights on :func:`cell_order`'s cells)."""
    keys = cell_order(varied)
    out = []
    for size in range(1, len(varied) + 1):
        for chosen in itertools.combinations(range(len(varied)), size):
            for levels in itertools.product(*(varied[i].levels[1:] for i in chosen)):
                pick = dict(zip(chosen, levels))
                weights = []
                for key in keys:
                    w = 0.5 ** (size - 1)
                    for i, f in enumerate(varied):
                        if i in pick:
                            w *= 1.0 if key[i] == pick[i] else -1.0 if key[i] == f.levels[0] else 0.0
                        else:
                            w *= 1.0 / len(f.levels)
                    weights.append(w)
                labels = " x ".join(varied[i].label(pick[i]) for i in chosen)
                out.append((f"{labels} {'main effect' if size == 1 else 'interaction'}", weights))
    return out


def factorial_effects(scores: pd.DataFrame, metrics: str | Sequence[str] | None = None, *,
                      factors: Sequence[str] = COMPONENT_FACTORS,
                      definition: Mapping | None = None, alpha: float = stats.ALPHA) -> pd.DataFrame:
    """Main effects and interactions (see the module docstring) of each metric (default:
    those of ``final_return`` and ``auc`` the scores have), per env where the ``factors``
    cross fully, with 95% CIs and a two-sided t test of each contrast (Welch-Satterthwaite
    degrees of freedom); ``p_holm``: Holm-Bonferroni over every row of the table. Empty when
    no env is a full factorial. ``attrs["factors"]`` and ``attrs["design"]`` (``2x2``) name it."""
    if metrics is None:
        metrics = [m for m in COMPARED_METRICS if m in scores.columns] or [COMPARED_METRICS[0]]
    elif isinstance(metrics, str):
        metrics = [metrics]
    for metric in metrics:
        _check_metric(scores, metric)
    rows, named = [], {}
    for metric in metrics:
        for env in _order(scores["env"]):
            found = design(scores, env, factors, definition)
            if found is None:
                continue
            varied, cells = found
            named = named or {"factors": [f.name for f in varied],
                              "design": "x".join(str(len(f.levels)) for f in varied)}
            keys = cell_order(varied)
            samples = [_values(scores, metric, cells[k], env) for k in keys]
            if any(len(s) == 0 for s in samples):
                continue
            parts = [intervals.estimate_and_se(s, "iqm") for s in samples]
            described = ", ".join(f"{cells[k]} n={len(s)}" for k, s in zip(keys, samples))
            for name, weights in contrasts(varied):
                used = [(w, p) for w, p in zip(weights, parts) if w != 0]
                estimate, se, df = intervals.contrast([p for _, p in used], [w for w, _ in used])
                low, high = intervals.t_interval(estimate, se, df)
                rows.append({"env": env, "metric": metric, "effect": name,
                             "estimate": float(estimate), "ci_low": float(low),
                             "ci_high": float(high),
                             "p": float(intervals.contrast_p(estimate, se, df)),
                             "cells": described})
    table = pd.DataFrame(rows, columns=[c for c in COLUMNS if c != "p_holm"])
    table["p_holm"] = stats.holm_bonferroni(table["p"].to_numpy(float))
    table = table[COLUMNS]
    table.attrs.update({"alpha": alpha, **named})
    return table
