"""Two rows of a report's Setup that say what a meta.json leaves implicit: the episode budget
where there is none (a study run on steps alone), and the replay settings the runs had,
which were made for the walkers and apply on every env (:mod:`algos.env_settings`)."""

from __future__ import annotations

from algos.env_settings import REPLAY_SETTINGS, replay_defaults, replay_text, walker_note

from . import markdown as md

IMPORTED = "external:"  # how an importer's meta.json begins its budget


def episodes_cell(meta: dict) -> str:
    """The Episodes row: the budget, or "none" when the study ran on a step budget alone
    (meta.json records episodes null), "unknown" only when meta.json does not say."""
    if "episodes" not in meta or meta.get("episodes") == "":
        return "unknown"
    if meta["episodes"] is None:
        return "none: the runs had a step budget alone"
    return md.per_env(md.steps)(meta["episodes"])


def replay_row(meta: dict, envs: list[str]) -> list[list[str]]:
    """The replay settings the study's runs had: the defaults, with its --set overrides, and
    the factors among them named as set by arm; on an env that is no walker, whose settings
    they are. None for imported runs (not this harness's replay)."""
    if not meta or str(meta.get("budget", "")).startswith(IMPORTED):
        return []
    settings = {**replay_defaults(), **{k: v for k, v in (meta.get("overrides") or {}).items()
                                       if k in REPLAY_SETTINGS}}
    varying = [k for k in REPLAY_SETTINGS if k in (meta.get("factors") or [])]
    notes = [note for env in envs
             if (note := walker_note(env, {**settings, **dict.fromkeys(varying, True)}))]
    return [["Replay", replay_text(settings, varying) + "".join(f". {n}" for n in notes)]]
