"""What fall evaluations leave on disk for later ones: a finished evaluation's episodes
(``falls.csv`` with ``falls.json``), read back for ``--reuse`` and ``--carry``, and the
episodes of each actor an evaluation has finished so far (``falls-partial/``), from which an
interrupted one resumes."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

from algos.cli import write_atomically

FALLS_FILE, FALLS_META = "falls.csv", "falls.json"
PARTIAL_DIR = "falls-partial"  # one file per finished actor while an evaluation runs


def carry_problem(folder: Path, courses: dict) -> str:
    """Why the evaluation in ``folder`` cannot be carried into one on ``courses`` (episodes,
    course seed and stream, env); empty when it can."""
    if not (folder / FALLS_FILE).is_file() or not (folder / FALLS_META).is_file():
        return f"no {FALLS_FILE} and {FALLS_META} there (write them with python -m algos.tools.falls)"
    setting = json.loads((folder / FALLS_META).read_text()).get("setting") or {}
    differ = [f"{k} {setting.get(k)!r}, here {v!r}" for k, v in courses.items()
              if setting.get(k) != v]
    return "it ran other courses: " + "; ".join(differ) if differ else ""


def _typed(text: str):
    """A falls.csv cell as the value it was written from: int, float or text (an int's text
    has no point, a float's always has one, so the round trip is exact)."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def actor_key(variant, seed, actor) -> tuple[str, str, str]:
    return str(variant), str(seed), str(actor)


def earlier_episodes(out: Path, setting: dict) -> tuple[dict, str]:
    """The rows of every actor an earlier evaluation in ``out`` ran under the same
    ``setting`` (courses, env, torch, gymnasium), by (variant, seed, actor, file hash), with
    its entry of falls.json's ``evaluated`` (which has the time its episodes took); and why
    nothing can be reused, when nothing can."""
    meta_path, rows_path = out / FALLS_META, out / FALLS_FILE
    if not meta_path.is_file() or not rows_path.is_file():
        return {}, f"no {FALLS_FILE} and {FALLS_META} in {out} yet"
    meta = json.loads(meta_path.read_text())
    if not meta.get("evaluated"):
        return {}, f"{meta_path} records no actor files (an evaluation before --reuse existed)"
    earlier = {k: meta.get("setting", {}).get(k) for k in setting}
    if earlier != setting:
        changed = [f"{k} {earlier[k]!r} -> {setting[k]!r}" for k in setting if earlier[k] != setting[k]]
        return {}, f"the earlier evaluation in {out} differs: {'; '.join(changed)}"
    by_actor = _rows_by_actor(rows_path)
    found = {}
    for e in meta["evaluated"]:
        key = actor_key(e["variant"], e["seed"], e["actor"])
        # Carried episodes ran under their source's setting: never taken as this one's.
        if len(by_actor.get(key, [])) == setting["episodes"] and "carried_from" not in e:
            found[(*key, e["sha256"])] = (by_actor[key], e)
    return found, "" if found else f"no actor of {rows_path} is complete"


def _rows_by_actor(path: Path) -> dict[tuple, list[dict]]:
    by_actor: dict[tuple, list[dict]] = {}
    with path.open() as f:
        for row in csv.DictReader(f):
            typed = {k: (v if k in ("variant", "env", "actor") else _typed(v)) for k, v in row.items()}
            by_actor.setdefault(actor_key(row["variant"], row["seed"], row["actor"]), []).append(typed)
    return by_actor


def carried_episodes(folders: list[Path], runs) -> tuple[list[dict], list[dict]]:
    """The rows of every actor the evaluations in ``folders`` ran for a run not in ``runs``
    (the first folder that has it), and per actor its entry of their falls.json, marked
    with the folder and the setting it ran under."""
    given = {(str(c["variant"]), str(c["seed"])) for _, c in runs}
    rows, entries, taken = [], [], set()
    for folder in folders:
        meta = json.loads((folder / FALLS_META).read_text())
        by_actor = _rows_by_actor(folder / FALLS_FILE)
        recorded = {actor_key(e["variant"], e["seed"], e["actor"]): e
                    for e in meta.get("evaluated") or []}
        for key, got in by_actor.items():
            if key[:2] in given or key in taken:
                continue
            taken.add(key)
            entry = recorded.get(key) or {"variant": got[0]["variant"], "seed": got[0]["seed"],
                                          "actor": key[2], "sha256": None}
            rows += got
            entries.append({**entry, "reused": True,
                            "steps": sum(int(r["length"]) for r in got),
                            **{k: entry.get(k, 0.0) for k in ("seconds", "cpu_seconds")},
                            "carried_from": entry.get("carried_from", str(folder)),
                            "carried_setting": entry.get("carried_setting", meta.get("setting"))})
    return rows, entries


def _partial_file(partial: Path, key: tuple) -> Path:
    # Named by a hash of (variant, seed, actor, file hash): any variant name makes a file name.
    return partial / (hashlib.sha256(json.dumps(list(key)).encode()).hexdigest()[:24] + ".json")


def keep_actor(partial: Path, key: tuple, setting: dict, result: dict) -> None:
    """Write one finished actor's episodes and cost under ``partial``, whole or not at all."""
    partial.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"key": list(key), "setting": setting, **result})
    write_atomically(_partial_file(partial, key), lambda tmp: tmp.write_text(text))


def interrupted_episodes(partial: Path, setting: dict) -> dict:
    """The actors an interrupted evaluation finished under the same ``setting``: their rows
    and cost by (variant, seed, actor, file hash)."""
    found = {}
    # write_atomically's scratch files start with a dot: never a finished actor
    for path in sorted(partial.glob("[!.]*.json")) if partial.is_dir() else []:
        kept = json.loads(path.read_text())
        if kept.get("setting") == setting:
            found[tuple(kept["key"])] = kept
    return found
