"""``python -m ablations list``, ``python -m ablations run STUDY --budget B ...`` (STUDY: a
built-in study, a study file, or none with ``--vary KEY=V1,V2 --name NAME``),
``python -m ablations merge PART_DIR ... --out DIR`` (one study from parts run separately) and
``python -m ablations export EXPERIMENT --out DIR`` (the tables of a study still running) and
``python -m ablations keep RUNS --out DIR`` (finished runs no report holds yet, kept in the
repository).

Every input is validated (studies, budgets, envs, variants, settings: each config through
``TD3Config`` and each env through ``check_env``) before Ray is imported, so a mistake fails
in about a second with one line and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from ablations.budgets import BUDGETS
from ablations.run_lock import hold_study_lock
from ablations.studies import (
    PAPER_ENVS,
    STUDIES,
    ConfigError,
    PlanError,
    column_value,
    parse_set,
    plan,
    run_counts,
)
from algos.cli import (
    OneLineParser,
    UnwritableError,
    command_name,
    fail,
    os_error_text,
    prepare_folder,
    remove_created,
)
from algos.config import check_device
from algos.schema import run_name

EPILOG = """\
examples:
  python -m ablations list
  python -m ablations run components --budget smoke
  python -m ablations run init --budget quick --envs BipedalWalker-v3 --seeds 2
  python -m ablations run --vary tau=0.005,0.02 --name tau --budget smoke --envs Pendulum-v1
  python -m ablations run --vary init=xavier,orthogonal --vary hidden=400-300,256-256 --name ih
  python -m ablations run studies/init-hidden.toml     (a committed file also by name: init-hidden)
  RAY_ADDRESS=head-node:6379 python -m ablations run all --budget paper --storage /shared/results
  python -m ablations merge results/part1/components results/part2/components --out results/components
  python -m ablations export results/components --out results/components-so-far
  python -m ablations keep ../runs/sequential --out reports/pending-runs

Re-running the same command resumes an interrupted experiment (finished trials are kept).
Exit status: 0 all trials finished, 1 some trial errored (tables still written) or an OS
error (a full disk), 2 bad input (an unwritable --out, --device cuda without CUDA included),
130 interrupted (re-run to resume).
"""


class _Parser(OneLineParser):
    """A usage mistake is one line that points to the (sub)command's --help."""

    def error(self, message: str):  # type: ignore[override]
        super().error(f"{message} (see {self.prog} --help)")


def _int_at_least(minimum: int, what: str):
    """An argparse type: an integer >= ``minimum``, else a one-line error naming ``what``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value
    return parse


_seed = _int_at_least(0, "a seed >= 0")
_positive_int = _int_at_least(1, "a positive integer")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=command_name("ablations"), description="TD3-FORK+BC ablation grids on Ray Tune.",
                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="{list,run,merge,export,keep}", parser_class=_Parser)

    ls = sub.add_parser("list", help="studies, their factors and run counts per budget")
    ls.add_argument("--envs", nargs="+", metavar="ENV",
                    help="count runs for these envs (default: the paper's two)")

    r = sub.add_parser("run", help="run (or resume) a study's grid", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("study", nargs="?",
                   help=f"a built-in study ({', '.join(STUDIES)}), a committed study file's name "
                        "(studies/NAME.toml), a study file's path, or none with --vary")
    r.add_argument("--vary", action="append", metavar="KEY=V1,V2",
                   help="a study of your own: a TD3Config setting and its levels, the first the "
                        "baseline's (repeatable: every combination), e.g. --vary tau=0.005,0.02")
    r.add_argument("--name", help="with --vary: the study's name (its folder under --out)")
    r.add_argument("--base", metavar="PRESET",
                   help="with --vary: the preset its arms change (default td3-fork-bc)")
    r.add_argument("--description", metavar="TEXT", help="with --vary: what it asks, one line")
    r.add_argument("--budget", default="smoke",
                   help=f"one of: {', '.join(BUDGETS)} (default smoke)")
    r.add_argument("--envs", nargs="+", metavar="ENV",
                   help="Gymnasium ids, space- or comma-separated "
                        f"(default: {' '.join(PAPER_ENVS)})")
    which_seeds = r.add_mutually_exclusive_group()
    which_seeds.add_argument("--seeds", type=_positive_int, metavar="N",
                             help="seeds 0..N-1 (default: the budget's)")
    which_seeds.add_argument("--seed-list", type=_seed, nargs="+", metavar="S",
                             help="exactly these seeds, e.g. --seed-list 3 4 to add seeds to a "
                                  "study run before (join the parts with merge)")
    r.add_argument("--steps", type=_positive_int, metavar="N",
                   help="env steps per run (default: the budget's; episode limits still apply)")
    r.add_argument("--variants", nargs="+", metavar="NAME",
                   help="run only these variants of the study (default: all)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", dest="settings",
                   help="override a TD3Config setting in every run, e.g. --set lr=1e-3 "
                        "(repeatable; not a factor of the study)")
    r.add_argument("--reuse", nargs="+", metavar="DIR",
                   help="take finished trials of the same config (and at least this budget) from "
                        "these exported study folders or the folders below them (e.g. "
                        "reports/components/parts) instead of running them again")
    r.add_argument("--out", default="results",
                   help="tables go to OUT/<study>/ (default results)")
    r.add_argument("--storage", metavar="URI",
                   help="where Tune keeps the experiment and checkpoints (default: --out); any "
                        "storage_path Tune accepts: a shared folder, s3://..., gs://...")
    r.add_argument("--cpus-per-trial", type=_positive_float, default=1, metavar="N",
                   help="CPUs reserved per trial; torch uses as many threads (default 1)")
    r.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    r.add_argument("--gpus-per-trial", type=_positive_float, metavar="F",
                   help="GPU fraction per trial with --device cuda (default: the cluster's "
                        "GPUs spread over as many trials as its CPUs run)")
    r.add_argument("--max-concurrent", type=_positive_int, metavar="N",
                   help="at most N trials at once (default: as many as resources allow)")
    r.add_argument("--max-failures", type=int, default=2, metavar="N",
                   help="retries of a trial whose worker died, from its checkpoint (default 2)")
    r.add_argument("--retry-errored", action="store_true",
                   help="on resume, retry errored trials from their checkpoints (a diverged "
                        "trial fails again at once: it would diverge again)")
    r.add_argument("--allow-mismatch", action="store_true",
                   help="with --reuse: reuse a trial whose source measured it differently "
                        "(episode time limit, evaluation episodes, reward scale) anyway; "
                        "meta.json and the report's verdicts then say how")
    r.add_argument("--dry-run", action="store_true",
                   help="validate and print the grid; run nothing")
    _sequential_arguments(r)

    _table_commands(sub)
    p.set_defaults(run_parser=r)
    return p


def _table_commands(sub) -> None:
    """merge, export and keep: study tables from parts, from a running experiment, and the
    finished runs no report holds yet."""
    m = sub.add_parser("merge", help="one study folder from parts of a study run separately")
    m.add_argument("parts", nargs="+", metavar="PART_DIR",
                   help="exported study folders (OUT/<study>/ of each part's run)")
    m.add_argument("--out", required=True, metavar="DIR",
                   help="the merged study folder (tidy.csv, tidy.parquet, episodes.csv, "
                        "trials.csv, meta.json)")
    m.add_argument("--allow-mismatch", action="store_true",
                   help="merge parts that measured an env's runs differently (episode time "
                        "limit, evaluation episodes, reward scale); the report's verdicts "
                        "then say how")

    e = sub.add_parser("export", help="the tables of an experiment as it stands, finished or "
                                      "still running (no Ray; the experiment is not changed)")
    e.add_argument("experiment", metavar="EXPERIMENT",
                   help="a run's experiment folder, OUT/<study>/ (it holds ablation.json)")
    e.add_argument("--out", required=True, metavar="DIR",
                   help="where tidy.csv, tidy.parquet, episodes.csv, trials.csv and meta.json go")

    k = sub.add_parser("keep", help="export every experiment below RUNS that has a finished run "
                                    "no report holds yet (no Ray; nothing in RUNS is changed)")
    k.add_argument("runs", metavar="RUNS", help="a folder of experiments (the --out of runs)")
    k.add_argument("--out", required=True, metavar="DIR",
                   help="where the exports go, one folder per experiment, with a README.md")
    k.add_argument("--reports", default="reports", metavar="DIR",
                   help="the committed reports: a run in a tidy.csv below it is not kept "
                        "(default: reports)")


def _sequential_arguments(r) -> None:
    g = r.add_argument_group(
        "group-sequential (--until-decided)",
        "look after each batch of seeds and stop each comparison once it is decided, "
        "equivalent within its margin, or at --max-seeds (see ablations/README.md)")
    g.add_argument("--until-decided", action="store_true",
                   help="run the study in looks: --seeds (reused where they exist) first, "
                        "then --seeds-per-look more for the arms still open")
    g.add_argument("--max-seeds", type=_positive_int, metavar="N",
                   help="at most N seeds per arm (default 10)")
    g.add_argument("--seeds-per-look", type=_positive_int, metavar="K",
                   help="seeds added per look to each open arm (default 2)")
    g.add_argument("--margin", nargs="+", metavar="[SCORE=]M",
                   help="the difference that does not matter: M return points for final return "
                        "and AUC (default 50), or per score, e.g. steps_to_threshold=20000, "
                        "frac_above_after=0.2 (the defaults)")
    g.add_argument("--alpha", type=_positive_float, metavar="A",
                   help="family-wise two-sided error over every look and comparison (default 0.05)")
    g.add_argument("--spending", choices=("obf", "pocock"),
                   help="Lan-DeMets spending: O'Brien-Fleming (obf, default) or Pocock")
    g.add_argument("--until-look", type=int, metavar="K",
                   help="stop this command once look K is finished (its study and meta.json "
                        "written); the same command without it goes on from there")
    g.add_argument("--threshold", type=float, metavar="R",
                   help="the return that counts as solved, for steps to it and the fraction "
                        "after (default: the one the envs register, 300 for the walkers; needed "
                        "where none is, e.g. Pendulum-v1)")


def _list(args) -> int:
    n_envs = len(PAPER_ENVS)
    if args.envs:
        from ablations.studies import check_env, parse_envs

        envs = parse_envs(args.envs)
        for env in envs:
            check_env(env)
        n_envs = len(envs)
    budgets = list(BUDGETS)
    head = f"{'study':<16} {'factors':<26} " + " ".join(f"{b:>6}" for b in budgets) + "  variants"
    print(f"runs per budget on {n_envs} env(s) "
          f"({', '.join(f'{b.name}: {b.seeds} seeds' for b in BUDGETS.values())})")
    print(head)
    for st in STUDIES.values():
        print(_list_line(st, n_envs))
    from ablations.user_studies import STUDY_FOLDER, committed_files, read_study_file, shown

    files = committed_files()
    print(f"\nstudy files in {shown(STUDY_FOLDER)}/ (run by name; any other: run PATH.toml; "
          "your own: run --vary KEY=V1,V2 --name NAME):")
    for name, path in files.items():
        try:
            print(_list_line(read_study_file(path), n_envs))
        except PlanError as exc:  # one bad file is named, the others still listed
            print(f"{name:<16} error: {exc}")
    if not files:
        print("  (none)")
    print("\nbudgets:")
    for b in BUDGETS.values():
        print(f"  {b.name:<6} {b.description}")
    return 0


def _list_line(st, n_envs: int) -> str:
    counts = run_counts(st, n_envs)
    factors = ", ".join(st.factors)
    if len(factors) > 26:
        factors = factors[:23] + "..."
    return (f"{st.name:<16} {factors:<26} " + " ".join(f"{counts[b]:>6}" for b in BUDGETS)
            + "  " + ", ".join(st.variant_names))


def _header(p) -> list[str]:
    limits = []
    for env in p.envs:
        cfg = p.env_config(env)
        limit = " or ".join(x for x in (f"{cfg.steps:,} steps" if cfg.steps else "",
                                        f"{cfg.episodes:,} episodes" if cfg.episodes else "")
                            if x)
        limits.append(f"{env} {limit}")
    cfg = p.trials[0].config
    cap = _cap_note(p)
    return [
        f"study {p.study.name} ({p.study.description}), budget {p.budget.name}: "
        f"{len(p.trials)} trials = {len(p.variants)} variant(s) x {len(p.envs)} env(s) x "
        f"{len(p.seeds)} seed(s)",
        f"variants (first = baseline): {', '.join(p.variants)}",
        f"runs: {'; '.join(limits)}; evaluation every {cfg.eval_every:,} steps over "
        f"{cfg.eval_episodes} episode(s); checkpoint every {cfg.checkpoint_every:,} steps{cap}",
        p.warmup_note,
    ] + ([f"overrides: {', '.join(f'{k}={column_value(v)}' for k, v in p.overrides.items())}"]
         if p.overrides else [])


def _cap_note(p) -> str:
    """What the plan's episode time limits are, where a budget cap or an override sets them:
    each env's own limit and the one its runs get (a cap never lengthens an episode)."""
    from algos.config import env_time_limit

    override = "max_episode_steps" in p.overrides
    if p.budget.max_episode_steps is None and not override:
        return ""
    used = {env: p.env_config(env).max_episode_steps for env in p.envs}
    if override:
        limit = used[p.envs[0]]
        return ("; episodes at each env's own time limit (override)" if limit is None
                else f"; episodes limited to {limit:,} steps (train and eval, override)")
    own = {env: env_time_limit(env) for env in p.envs}
    capped = [f"{env} {own[env]:,} -> {used[env]:,}" if own[env] else f"{env} -> {used[env]:,}"
              for env in p.envs if used[env] is not None]
    kept = [f"{env} keeps its own {own[env]:,}" for env in p.envs if used[env] is None]
    return (f"; episodes capped at {p.budget.max_episode_steps} steps (train and eval) to keep "
            f"it fast: {', '.join(capped + kept)}")


def _run(args) -> int:
    from ablations.user_studies import resolve

    args.spec = resolve(args.study, args.vary, args.name, args.base, args.description, args.out)
    args.study = args.spec.name
    if args.device not in ("cpu", "cuda"):
        raise PlanError(f"unknown device {args.device!r}; valid: cpu, cuda")
    if args.gpus_per_trial and args.device != "cuda":
        raise PlanError("--gpus-per-trial needs --device cuda")
    if args.max_failures < -1:
        raise PlanError("--max-failures must be >= -1 (-1: retry forever), "
                        f"got {args.max_failures}")
    if args.until_decided:
        return _run_sequential(args)
    given = [f"--{name.replace('_', '-')}" for name in ("max_seeds", "seeds_per_look", "margin",
                                                       "alpha", "spending", "threshold",
                                                       "until_look")
             if getattr(args, name) is not None]
    if given:
        raise PlanError(f"{given[0]} needs --until-decided")
    seeds = args.seed_list if args.seed_list is not None else args.seeds
    p = plan(args.spec, args.budget, envs=args.envs, seeds=seeds, steps=args.steps,
             variants=args.variants, overrides=parse_set(args.settings))
    if args.device == "cuda" and not os.environ.get("RAY_ADDRESS"):
        check_device("cuda")  # local Ray: this machine's GPUs (a cluster's: Ray's resources)
    _check_folders(args)
    from ablations.reuse import reuse

    reused = reuse(p, args.reuse, exclude=Path(args.out) / p.study.name,
                   allow_mismatch=args.allow_mismatch)
    for line in _header(p):
        print(line)
    if args.reuse:
        print(f"reuse: {len(reused)} of {len(p.trials)} trials from earlier results, "
              f"{len(p.trials) - len(reused)} to run")
    by_key = {r.key: r for r in reused}
    for r in reused:
        c = r.candidate
        used = f", its first {r.needed_steps:,} steps" if r.needed_steps is not None else ""
        differs = f"; measured differently: {'; '.join(r.mismatches)}" if r.mismatches else ""
        print(f"  reused {r.key} <- {c.source.path} ({c.variant}, trial {c.trial_id}, "
              f"{c.last_step:,} steps{used}{differs})")
    if args.dry_run:
        for t in p.trials:
            if run_name(t.variant, t.env, t.seed) not in by_key:
                print(f"  {run_name(t.variant, t.env, t.seed)}: steps={t.config.steps} "
                      f"episodes={t.config.episodes} warmup={t.config.warmup}")
        return 0
    sys.stdout.flush()

    from ablations.tune import run  # imports Ray: only once the input is known to be good

    command = " ".join(shlex.quote(a) for a in ["python", "-m", "ablations", *sys.argv[1:]])
    outcome = run(p, out=args.out, storage=args.storage, cpus_per_trial=args.cpus_per_trial,
                  gpus_per_trial=args.gpus_per_trial, max_concurrent=args.max_concurrent,
                  device=args.device, max_failures=args.max_failures,
                  retry_errored=args.retry_errored, command=command, reused=reused)
    finished = sum(r.status == "finished" for r in outcome.trials)
    print(f"\n{finished} of {len(outcome.trials)} trials finished; {outcome.tidy_rows} tidy rows "
          f"-> {outcome.out_dir}/tidy.csv (and tidy.parquet, episodes.csv, trials.csv, "
          f"meta.json)")
    for message in outcome.messages:
        print(message, file=sys.stderr)
    return outcome.exit_code


def _check_folders(args) -> None:
    """--out and a local --storage must be writable, checked before Ray starts; a dry run
    creates neither. A real run then holds its study's lock in --out (one run per study
    folder at a time)."""
    from ablations.storage import is_uri

    created = prepare_folder(Path(args.out), "--out", create=not args.dry_run)
    try:
        if args.storage and not is_uri(args.storage):
            prepare_folder(Path(args.storage).expanduser(), "--storage", create=not args.dry_run)
        if not args.dry_run:  # a dry run writes nothing, so it may look beside a running one
            hold_study_lock(Path(args.out), args.study)
    except BaseException:
        remove_created(created)
        raise


def _run_sequential(args) -> int:
    from ablations.sequential import first_plan, request_from_args, run_until_decided, solved_threshold

    command = " ".join(shlex.quote(a) for a in ["python", "-m", "ablations", *sys.argv[1:]])
    request = request_from_args(args, parse_set(args.settings), command)
    solved_threshold(request, first_plan(request))  # bad input fails before any folder or Ray
    if args.device == "cuda" and not os.environ.get("RAY_ADDRESS"):
        check_device("cuda")
    _check_folders(args)
    return run_until_decided(request, dry_run=args.dry_run)


def _merge(args, argv: list[str]) -> int:
    from ablations.merge import merge

    command = " ".join(shlex.quote(a) for a in ["python", "-m", "ablations", *argv])
    created = prepare_folder(Path(args.out), "--out")
    try:
        out, meta, rows = merge(args.parts, args.out, command,
                                allow_mismatch=args.allow_mismatch)
    except BaseException:
        remove_created(created)  # a refused or failed merge leaves no new folder
        raise
    print(f"merged {len(args.parts)} part(s) of study {meta['study']}: {meta['trials']} trials "
          f"({', '.join(meta['variants'])} on {', '.join(meta['envs'])}, seeds "
          f"{', '.join(map(str, meta['seeds']))}); {rows} tidy rows -> {out}/tidy.csv (and "
          "tidy.parquet, episodes.csv, trials.csv, meta.json)")
    return 0


def _export(args, argv: list[str]) -> int:
    from ablations.snapshot import export_experiment

    command = " ".join(shlex.quote(a) for a in ["python", "-m", "ablations", *argv])
    out, meta = export_experiment(args.experiment, args.out, command)
    status = ", ".join(f"{n} {s}" for s, n in meta["trial_status"].items() if n)
    print(f"exported {meta['study']} ({status or 'no trials'}) -> {out}/tidy.csv (and "
          "tidy.parquet, episodes.csv, trials.csv, meta.json)")
    return 0


def _keep(args, argv: list[str]) -> int:
    from ablations.keep import check_folders, keep

    command = " ".join(shlex.quote(a) for a in ["python", "-m", "ablations", *argv])
    check_folders(Path(args.runs), Path(args.reports))
    prepare_folder(Path(args.out), "--out")
    kept = keep(Path(args.runs), Path(args.out), Path(args.reports), command, echo=print)
    runs = sum(len(k.unreported) for k in kept)
    print(f"kept {runs} finished run(s) not yet in a report, in {len(kept)} folder(s) of "
          f"{args.out} (listed in {Path(args.out) / 'README.md'})")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    if args.command is None:
        _parser().print_help()
        return 2
    if args.command == "run" and args.study is None and not args.vary:
        args.run_parser.error("the following arguments are required: study (or --vary "
                              "KEY=V1,V2 --name NAME)")
    try:
        if args.command == "list":
            return _list(args)
        if args.command == "merge":
            return _merge(args, argv)
        if args.command == "export":
            return _export(args, argv)
        if args.command == "keep":
            return _keep(args, argv)
        return _run(args)
    except (PlanError, ConfigError, UnwritableError) as exc:
        return fail(str(exc), 2)
    except OSError as exc:  # e.g. a full disk while writing the tables
        return fail(f"cannot write or read a file: {os_error_text(exc)}", 1)


if __name__ == "__main__":
    sys.exit(main())
