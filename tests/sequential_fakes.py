"""A stand-in for ablations.tune.run in the sequential tests: it "trains" a plan's trials
by writing synthetic runs (each a constant evaluation return drawn from a per-variant
truth, seeded by variant and seed) and exports them as the real runner does, so the
sequential orchestration is tested without training or Ray."""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ablations import export
from ablations.meta import carry_sessions, now, session_meta
from ablations.storage import read_identity, write_identity
from ablations.tune import Outcome
from algos.schema import run_name

MACHINE = {"cpu": "test cpu", "cores": 2, "commit": "test"}


@dataclass
class FakeRunner:
    """``truth``: variant -> (mean, sd) of its runs' return; ``interrupt_at``: the look folder
    names (``looks/<k>``) whose first call stops after one trial (exit 130)."""

    truth: dict[str, tuple[float, float]]
    interrupt_at: set[str] = field(default_factory=set)
    trained: list[str] = field(default_factory=list)  # study:variant/env/sSEED, in order
    calls: list[tuple[str, list[str], list[str]]] = field(default_factory=list)

    def returns(self, variant: str, seed: int) -> float:
        mean, sd = self.truth[variant]
        rng = np.random.default_rng(zlib.crc32(f"{variant}/{seed}".encode()))
        return float(mean + sd * rng.standard_normal())

    def record(self, t, trial_id: str) -> export.TrialRecord:
        level = self.returns(t.variant, t.seed)
        steps = np.arange(0, t.config.steps + 1, t.config.eval_every)
        curve = np.minimum(level, level * (steps + t.config.eval_every) / t.config.steps)
        progress = pd.DataFrame({"step": steps, "episode": np.arange(len(steps)),
                                 "eval_return_mean": curve, "eval_return_std": 1.0})
        episodes = pd.DataFrame({"episode": [1, 2], "step": [10, 20], "return": [level, level],
                                 "length": [10, 10], "fell": [False, False],
                                 "stored": [True, True]})
        return export.TrialRecord(trial_id, t.variant, t.env, t.seed, "finished", "", "fake",
                                  progress, episodes)

    def __call__(self, plan, *, out, storage=None, reused=(), command="", **_):
        out_dir = Path(out) / plan.study.name
        keys = {r.key for r in reused}
        todo = [t for t in plan.trials if run_name(t.variant, t.env, t.seed) not in keys]
        exp = str(out_dir)
        stored = read_identity(exp)
        if stored is None:
            write_identity(exp, plan.without(keys).identity())
        elif stored != plan.without(keys).identity():  # Tune's experiment: the same grid only
            raise AssertionError(f"{exp} holds another experiment")
        done = set()  # a resumed experiment keeps its finished trials
        if stored is not None and (out_dir / "tidy.csv").is_file():
            old = pd.read_csv(out_dir / "tidy.csv")
            done = {run_name(v, e, s) for v, e, s in
                    old[old["status"] == "finished"][["variant", "env", "seed"]].itertuples(
                        index=False)}
        look = f"{Path(out).parent.name}/{Path(out).name}"
        stop = look in self.interrupt_at
        self.interrupt_at.discard(look)
        self.calls.append((look, [run_name(t.variant, t.env, t.seed) for t in todo], sorted(keys)))
        records = [r.record for r in reused]
        for i, t in enumerate(todo):
            if stop and i >= 1 + len(done):
                records.append(export.TrialRecord(f"{plan.study.name}-{t.variant}-{t.seed}",
                                                  t.variant, t.env, t.seed, "unfinished", "",
                                                  "fake", None, None))
                continue
            if run_name(t.variant, t.env, t.seed) not in done:
                self.trained.append(f"{plan.study.name}:{run_name(t.variant, t.env, t.seed)}")
            records.append(self.record(t, f"{plan.study.name}-{t.variant}-{t.seed}"))
        records = export.sort_records(records, plan)
        meta = session_meta(plan, command, now(), 1.0, records, {}, "cpu", 1, 0, exp, MACHINE,
                            list(reused))
        carry_sessions(meta, out_dir / "meta.json", stored is not None)
        export.write_all(out_dir, plan, records, meta)
        return Outcome(out_dir, exp, stored is not None, records, 0, 130 if stop else 0,
                       ["interrupted: run the same command again"] if stop else [])
