"""Settings as text: how each ``TD3Config`` field is written in ``--set KEY=VALUE``, in the
training flags and in stored overrides, read from the field's annotation, and the words
for on, off and none.
"""

from __future__ import annotations

import typing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from algos.config import ConfigError, TD3Config


@dataclass(frozen=True)
class SettingKind:
    """How a setting's value is written as text, read from its annotation."""

    scalar: type  # bool, int, float or str; for sizes, each size's type
    sizes: bool = False  # a tuple of sizes
    nullable: bool = False  # may be None


def _kind(annotation: Any) -> SettingKind:
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple:  # tuple[int, ...]
        return SettingKind(args[0], sizes=True)
    if type(None) in args:  # X | None
        (scalar,) = (a for a in args if a is not type(None))
        return SettingKind(scalar, nullable=True)
    return SettingKind(annotation)


SETTING_KINDS = {name: _kind(t) for name, t in typing.get_type_hints(TD3Config).items()}
NONE_WORDS = ("none", "null")
ON_WORDS = ("1", "true", "on", "yes")
OFF_WORDS = ("0", "false", "off", "no")


class SettingTextError(ConfigError):
    """Text that writes no value of its setting; ``expected`` says in words what does."""

    def __init__(self, name: str, text: str, expected: str):
        super().__init__(f"bad value {text!r} for {name}: expected {expected}")
        self.name, self.text, self.expected = name, text, expected


def parse_setting(name: str, text: str | Sequence[str]) -> Any:
    """The value of setting ``name`` that ``text`` writes, by the field's type: on/off
    (true/false, yes/no, 1/0) for a switch; none (or null) where None is allowed; sizes
    joined by commas or dashes (``400,300``, ``400-300``), or given as separate words
    (``--hidden 400 300``); else the int, float or str itself. Raises SettingTextError."""
    kind = SETTING_KINDS[name]
    if isinstance(text, str) and kind.nullable and text.lower() in NONE_WORDS:
        return None
    if isinstance(text, str) and kind.sizes:
        words = [w for w in text.replace("-", ",").split(",") if w.strip()]
    else:
        words = [text] if isinstance(text, str) else list(text)
    values = []
    for word in words:
        try:
            values.append(_parse_word(kind.scalar, word))
        except ValueError:
            bad = text if isinstance(text, str) else word
            raise SettingTextError(name, bad, expected_text(name)) from None
    return tuple(values) if kind.sizes else values[0]


def _parse_word(scalar: type, word: str) -> Any:
    if scalar is bool:
        if word.lower() in ON_WORDS:
            return True
        if word.lower() in OFF_WORDS:
            return False
        raise ValueError(word)
    return scalar(word)  # int, float or str


def expected_text(name: str) -> str:
    """What setting ``name`` takes as text, in words, with an example."""
    kind = SETTING_KINDS[name]
    f = TD3Config.__dataclass_fields__[name]
    example = f.metadata.get("example", f.default)
    if kind.scalar is bool:
        return f"on or off (also true/false, yes/no, 1/0), e.g. {name}=off"
    if kind.sizes:
        return f"integers joined by commas or dashes, e.g. {name}={','.join(map(str, example))}"
    what = {int: "an integer", float: "a float", str: "text"}[kind.scalar]
    shown = f"{example:g}" if kind.scalar is float else example
    return f"{what}{' or none' if kind.nullable else ''}, e.g. {name}={shown}"


def shown_default(value: Any) -> str:
    """A default as its flag writes it: on/off, 400 300, 0.0003."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple):
        return " ".join(map(str, value))
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
