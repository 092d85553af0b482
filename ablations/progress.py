"""Where each run of long experiments stands, on one Markdown page, without Ray:
``python -m ablations.progress EXPERIMENT [EXPERIMENT ...] --out FILE.md``.

For a study that takes days: its runs so far (read from the run folders as ``ablations
export`` reads them, so nothing in the experiments changes), one row per planned run with its
status, steps, episodes and returns so far, and the commands that resume each experiment.
Committed beside a study's report while it runs, it keeps a record of where the runs were.
"""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

from ablations.meta import now
from ablations.snapshot import _read_json, experiment_plan, experiment_records
from ablations.studies import PlanError
from algos.cli import OneLineParser, fail
from algos.schema import run_name
from analysis.numbers.errors import AnalysisError

COLUMNS = ("run", "status", "env steps", "episodes", "last eval return", "best eval return",
           "mean of the last 100 episodes")


def _number(value: float) -> str:
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.1f}"


def run_rows(experiment: Path) -> list[tuple[str, ...]]:
    """One row per planned run of ``experiment``, in its plan's order (pending: no folder)."""
    p = experiment_plan(experiment)
    records, pending = experiment_records(experiment, p)
    by_name = {r.name: r for r in records}
    reused = _reused(experiment)
    rows = []
    for t in p.trials:
        name = run_name(t.variant, t.env, t.seed)
        r = by_name.get(name)
        if r is None:
            rows.append((name, reused.get(name, "pending"), "", "", "", "", ""))
            continue
        evals = r.progress["eval_return_mean"] if r.progress is not None else None
        returns = r.episodes["return"] if r.episodes is not None else None
        rows.append((name, r.status, f"{r.last_step or 0:,}",
                     f"{0 if returns is None else len(returns):,}",
                     _number(None if evals is None or evals.empty else float(evals.iloc[-1])),
                     _number(None if evals is None or evals.empty else float(evals.max())),
                     _number(None if returns is None or returns.empty
                             else float(returns.tail(100).mean()))))
    return rows


def _reused(experiment: Path) -> dict[str, str]:
    """The planned runs the experiment takes from earlier results (``--reuse``), by name,
    with where from: they have no run folder of their own, and are not pending."""
    meta = experiment / "meta.json"
    entries = (json.loads(meta.read_text()).get("reused") or []) if meta.is_file() else []
    return {e["trial"]: f"reused from {e['source']} (trial {e['trial_id']})" for e in entries}


def plan_block(run_args: str) -> list[str]:
    """What ``python -m ablations run RUN_ARGS --dry-run`` prints: a study's plan as it stands
    (for ``--until-decided``: its looks so far, what the next one reuses and runs)."""
    command = [sys.executable, "-m", "ablations", "run", *shlex.split(run_args), "--dry-run"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise PlanError(f"the plan's dry run failed: {done.stderr.strip() or done.stdout.strip()}")
    return ["## The study's plan", "", f"`python -m ablations run {run_args} --dry-run`:", "",
            "```", *done.stdout.rstrip().splitlines(), "```", ""]


def falls_block(folder: Path) -> list[str]:
    """How the finished runs' actors did on the fall courses so far (``python -m
    algos.tools.falls`` in ``folder``): per arm and actor, the share of courses finished."""
    from analysis.numbers.hardcore_falls import load_falls

    falls = load_falls(folder)  # the arms in the order they were evaluated
    if falls is None:
        raise PlanError(f"--falls {folder}: no falls.csv there (write it with python -m "
                        "algos.tools.falls)")
    rows = [f"| {r.variant} | {r.actor} | {r.runs} | {r.episodes} | {r.finished} "
            f"({r.finished_rate:.2f}) | {r.fell} ({r.fell_rate:.2f}) |"
            for r in falls.outcomes.itertuples()]
    return ["## The fall evaluation so far", "",
            f"The finished runs' actors on {falls.meta.get('episodes', '?')} fixed courses each, "
            f"from `{folder}` (`{falls.meta.get('command', 'unknown')}`; its files there).", "",
            "| arm | actor | runs | episodes | finished | fell |", "|---|---|---|---|---|---|",
            *rows, ""]


def page(experiments: list[Path], title: str, run_args: str | None = None,
         command: str = "python -m ablations.progress", falls: Path | None = None) -> str:
    lines = [f"# {title}", "", f"In progress: the runs as they stood at {now()}, read from "
             f"their run folders by `{command}`. Nothing here is a result yet.", ""]
    if run_args:
        lines += plan_block(run_args)
    for experiment in experiments:
        meta = _read_json(experiment / "meta.json", "the experiment's meta.json")
        machine = meta.get("machine") or {}
        lines += [f"## {meta.get('study')} ({experiment.name})", "",
                  f"- experiment: `{meta.get('experiment_path') or experiment}`",
                  f"- command (re-run it from where it ran to resume): `{meta.get('command')}`",
                  f"- budget {meta.get('budget')}, seeds {meta.get('seeds')}, started "
                  f"{meta.get('started')}",
                  f"- machine: {machine.get('cpu')}, {machine.get('cores')} cores, torch "
                  f"{machine.get('torch')}, commit {machine.get('commit')}", "",
                  "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
        lines += ["| " + " | ".join(row) + " |" for row in run_rows(experiment)]
        lines.append("")
    if falls is not None:
        lines += falls_block(falls)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m ablations.progress",
                           description="where each run of long experiments stands, as Markdown")
    parser.add_argument("experiments", nargs="+", metavar="EXPERIMENT",
                        help="experiment folders, OUT/<study>/ (each holds ablation.json)")
    parser.add_argument("--out", required=True, metavar="FILE", help="the Markdown page")
    parser.add_argument("--title", default="Runs in progress", help="the page's title")
    parser.add_argument("--plan", metavar="RUN_ARGS",
                        help="also show the dry run of `python -m ablations run RUN_ARGS`, "
                             "e.g. the study these runs belong to, as one quoted string")
    parser.add_argument("--falls", metavar="DIR", type=Path,
                        help="also show the fall evaluation in DIR (python -m algos.tools.falls)")
    args = parser.parse_args(argv)
    try:
        given = sys.argv[1:] if argv is None else argv
        command = "python -m ablations.progress " + shlex.join(given)
        text = page([Path(e).resolve() for e in args.experiments], args.title, args.plan, command,
                    args.falls)
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n", encoding="utf-8")
    except (PlanError, AnalysisError, json.JSONDecodeError) as exc:
        return fail(str(exc), 2)
    except OSError as exc:
        return fail(f"cannot write or read a file: {exc}", 1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
