"""Actor-loss components, each declared once.

A component is one module of this package with a module-level ``COMPONENT``: its settings
(the ``TD3Config`` fields it owns, with their limits and help), its term function, the
columns it logs and, optionally, the one-factor study that ablates it. Everything else
follows from the declaration:

- ``algos.config`` builds ``TD3Config``'s fields and validates them from ``settings``;
- ``algos.agent`` and ``algos.reference`` call ``term`` on the actor's batch and sum what
  it returns (:class:`TermValue`), so the equivalence test of the two updates covers it;
- ``algos.schema``'s progress columns, the TensorBoard tags, ``analysis``'s per-evaluation
  columns, the flags table and ``algos/README.md``'s formula map read ``logged`` and
  ``formula``;
- ``ablations.studies`` adds each declared study, and leaves a ``later`` setting at its
  default out of an experiment's identity, so a new component never stops an old
  experiment from resuming.

A new term: a module here with its ``COMPONENT``, and its name in :data:`MODULES` (the
order is the order of the columns and of the terms in the loss). Nothing here imports torch
(a term imports it inside its function), so the config and the analysis stay torch-free.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

MODULES = ("bc",)


@dataclass(frozen=True)
class Setting:
    """A ``TD3Config`` field a component owns. ``kind``: bool, int, float or str;
    ``choices``: a text setting's valid values; ``low``: a number's lowest valid value."""

    name: str
    kind: type
    default: Any
    help: str
    choices: tuple[str, ...] | None = None
    low: float | None = None
    default_text: str | None = None  # where the default is no plain value ("the variant's")
    # Added after experiments were stored: at its default it is left out of an experiment's
    # identity, so those experiments still resume and their runs are still reused.
    later: bool = False


@dataclass(frozen=True)
class Logged:
    """A column of ``progress.csv`` a term fills on each actor step (empty when it did not
    apply), and its TensorBoard tag."""

    column: str
    tag: str
    help: str


@dataclass(frozen=True)
class ActorBatch:
    """What a term reads in the actor step: the replay batch's ``obs`` and ``action``, the
    policy's ``pi`` = pi(s) (carrying the actor's gradient), ``q_pi`` = Q1(s, pi(s)),
    ``q1(obs, action)``, the first critic on any pair (its weights frozen for the actor's
    gradient), and the run's config."""

    obs: Any
    action: Any
    pi: Any
    q_pi: Any
    q1: Callable[[Any, Any], Any]
    cfg: Any


@dataclass
class TermValue:
    """What one term adds to the actor's loss: ``loss`` is added to it; ``q_scale``
    multiplies the Q term (or, with ``scale_all``, every Q and reward term: TD3+BC's
    lambda); ``logged`` holds the values of the component's logged columns."""

    loss: Any = None
    q_scale: Any = None
    scale_all: bool = False
    logged: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    """A one-factor study of the component: ``levels`` of ``setting`` on the study's base
    agent, the first its default (the baseline)."""

    name: str
    setting: str
    levels: tuple[Any, ...]
    description: str


@dataclass(frozen=True)
class Component:
    name: str
    summary: str  # what it adds to the loss, one line
    formula: str  # the formula as the README's map prints it
    code: str  # where the formula lives, as the map prints it
    settings: tuple[Setting, ...]
    logged: tuple[Logged, ...]
    enabled: Callable[[Any], bool]  # on for this config?
    term: Callable[[ActorBatch], TermValue]
    # Settings that are each valid but cannot work together: a one-line reason, or None.
    check: Callable[[Any], str | None] = lambda cfg: None
    studies: tuple[Study, ...] = ()


def _load() -> tuple[Component, ...]:
    found = []
    for name in MODULES:
        component = importlib.import_module(f"{__name__}.{name}").COMPONENT
        if not isinstance(component, Component):
            raise TypeError(f"{__name__}.{name}.COMPONENT is not a Component")
        found.append(component)
    return tuple(found)


COMPONENTS: tuple[Component, ...] = _load()


def settings() -> tuple[Setting, ...]:
    return tuple(s for c in COMPONENTS for s in c.settings)


def logged_columns() -> tuple[str, ...]:
    return tuple(col.column for c in COMPONENTS for col in c.logged)


def tensorboard_tags() -> dict[str, str]:
    return {col.column: col.tag for c in COMPONENTS for col in c.logged}


def later_defaults() -> dict[str, Any]:
    return {s.name: s.default for s in settings() if s.later}


def enabled(cfg: Any) -> tuple[Component, ...]:
    """The components whose term this config's actor loss sums, in :data:`MODULES` order."""
    return tuple(c for c in COMPONENTS if c.enabled(cfg))


def studies() -> tuple[Study, ...]:
    return tuple(s for c in COMPONENTS for s in c.studies)


def actor_terms(batch: ActorBatch) -> dict[str, TermValue]:
    """Each enabled component's term on ``batch``, by component name."""
    return {c.name: c.term(batch) for c in enabled(batch.cfg)}
