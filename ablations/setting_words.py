"""A settings error in the words of ``ablations run``: algos.config names a setting by its
training flag (``give a smaller --eval-every``), which ``python -m algos.train`` has and
``ablations run`` mostly does not; there every setting is ``--set KEY=VALUE``."""

from __future__ import annotations

import re
from collections.abc import Collection

from algos.config import field_names

FLAG = re.compile(r"--([a-z][a-z0-9]*(?:-[a-z0-9]+)*)")


def in_set_words(message: str, own_flags: Collection[str]) -> str:
    """``message`` with each training flag that ``ablations run`` lacks (``own_flags``: the
    ones it has, e.g. ``--steps``) written as the --set that sets it."""
    settings = set(field_names())

    def replace(match: re.Match) -> str:
        flag, name = match.group(0), match.group(1).replace("-", "_")
        if flag in own_flags or name not in settings:
            return flag
        return f"{name} (--set {name}=VALUE)"

    return FLAG.sub(replace, message)
