"""Command line: ``python -m analysis {import,report,check,export,walker,walker-check,hardcore,
hardcore-check,readme,regenerate,coverage,sequential-sim} ...``
(see analysis/README.md).

Bad input prints one line, ``error: <message>``, to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
import tempfile
from pathlib import Path

from algos.cli import OneLineParser, UnwritableError, command_name, os_error_text, prepare_folder

from .numbers.errors import AnalysisError


def _command_parser(commands, name: str, help: str) -> argparse.ArgumentParser:
    """A subcommand whose --help opens with the line ``python -m analysis --help`` lists it by."""
    description = help.replace("%%", "%")  # a description is not %-formatted, a help is
    return commands.add_parser(name, help=help,
                               description=description[0].upper() + description[1:] + ".")


def _reference(value: str) -> str | None:
    return None if value.lower() == "none" else value


def _add_results(parser: argparse.ArgumentParser, out_help: str, episodes: bool = False) -> None:
    """The study to read and where to write: every command that reads a results folder."""
    parser.add_argument(
        "results",
        help=f"results folder (tidy.parquet/tidy.csv{', episodes.csv' if episodes else ''}) "
        "or tidy .csv/.parquet",
    )
    parser.add_argument("--out", required=True, help=out_help)


def _add_final_return(parser: argparse.ArgumentParser) -> None:
    """How a run's final return is taken: report, check and export."""
    parser.add_argument(
        "--k-final",
        type=int,
        default=3,
        help="final return = mean of the last K evaluations (default 3)",
    )
    parser.add_argument(
        "--at-step",
        type=int,
        default=None,
        help="final return = the evaluation at exactly this step instead",
    )


def _add_threshold_and_reference(parser: argparse.ArgumentParser, walker: bool = False) -> None:
    """The return a run must reach and the FORK authors' runs to compare with: both
    reports and their checks."""
    if walker:
        parser.add_argument("--threshold", type=float, default=300.0,
                            help="return that counts as walking (default 300)")
    else:
        parser.add_argument(
            "--threshold", type=float, default=None,
            help="return that counts as solved (default: the one Gymnasium registers for the "
            "study's envs, 300 for both walkers; required where an env registers none, e.g. "
            "Pendulum-v1)")
    parser.add_argument(
        "--reference",
        type=_reference,
        default="auto",
        help="FORK-authors folder or tidy table to compare with (the study report draws it "
        "dashed in the learning curves), or 'none' "
        "(default: the committed reports/fork-authors/tidy.csv)",
    )


def _add_report_options(parser: argparse.ArgumentParser) -> None:
    _add_results(parser, "report folder, e.g. reports/<study>")
    parser.add_argument(
        "--baseline", help="variant to compare against (default: the study's first)"
    )
    _add_final_return(parser)
    _add_threshold_and_reference(parser)
    parser.add_argument(
        "--note",
        default=None,
        help="one line printed under the report's title, e.g. what the study is for "
        "(a pipeline check, not a result)",
    )
    parser.add_argument(
        "--pipeline-check",
        action="store_true",
        help="title and introduce the report as a pipeline check, not a result",
    )


def _add_walker_options(parser: argparse.ArgumentParser) -> None:
    _add_results(parser, "report folder, e.g. reports/walker", episodes=True)
    _add_threshold_and_reference(parser, walker=True)
    parser.add_argument(
        "--same-config",
        default=None,
        help="a study (results or report folder, or tidy table) with runs of the same variant "
        "and config, e.g. reports/components: its seeds are compared and its collapses named",
    )


def _up_to_date(out: str, problems: list[str]) -> int:
    """What ``check`` and ``walker-check`` print, and their exit status."""
    if problems:
        print(f"{out} is out of date: {'; '.join(problems)}", file=sys.stderr)
        return 1
    print(f"{out} is up to date")
    return 0


def _walker(args: argparse.Namespace) -> int:
    from .writing.long_run import check_walker_report, write_walker_report

    if args.command == "walker":
        out = write_walker_report(
            args.results, args.out, args.threshold, args.reference, same_config=args.same_config
        )
        print(f"wrote {out}/README.md")
        return 0
    problems = check_walker_report(
        args.results, args.out, args.threshold, args.reference, same_config=args.same_config
    )
    return _up_to_date(args.out, problems)


def _add_hardcore_options(parser: argparse.ArgumentParser) -> None:
    _add_results(parser, "report folder, e.g. reports/hardcore (its falls.csv, courses.csv "
                 "and falls.json, from python -m algos.tools.falls, are read from there)", episodes=True)
    parser.add_argument(
        "--threshold", type=float, default=300.0, help="return that counts as solved (default 300)"
    )


def _hardcore(args: argparse.Namespace) -> int:
    from .writing.long_run import check_hardcore_report, write_hardcore_report

    if args.command == "hardcore":
        out = write_hardcore_report(args.results, args.out, args.threshold)
        print(f"wrote {out}/README.md")
        return 0
    return _up_to_date(args.out, check_hardcore_report(args.results, args.out, args.threshold))


def _add_import_command(commands) -> None:
    importer = _command_parser(commands, "import", "turn external results into the tidy schema")
    importer.add_argument(
        "src",
        help="folder of FORK-authors progress CSVs (one per seed), or of Stable-Baselines3 / "
        "RL Zoo evaluations.npz files (one per run), or one such file",
    )
    importer.add_argument("--out", required=True, help="results folder to write tidy.csv etc. into")
    importer.add_argument(
        "--format", default="auto", choices=("auto", "fork-authors", "sb3"),
        help="auto (default): sb3 when SRC holds evaluations.npz files, else fork-authors",
    )
    importer.add_argument("--study", help="sb3: the study name (default sb3)")
    importer.add_argument(
        "--variant", help="sb3: the variant of every run (default sb3-<algorithm folder>)"
    )
    importer.add_argument(
        "--env", help="sb3: the env of every run (default: from RL Zoo's <env>_<N> folders)"
    )


def _add_report_command(commands) -> None:
    report = _command_parser(commands, "report", "write README.md, CSVs and figures")
    _add_report_options(report)
    report.add_argument(
        "--baseline-from",
        metavar="IMPORTED",
        help="a folder written by 'import' (e.g. SB3 TD3): its runs join the study as extra "
        "variants, the first of them the baseline unless --baseline; the joined tables are "
        "written into --out. Runs measured differently (episode time limit, evaluation "
        "episodes, reward scale) are refused",
    )
    report.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="with --baseline-from: join runs measured differently anyway; the report's "
        "verdicts then say how they differ",
    )


def _add_export_command(commands) -> None:
    export = _command_parser(
        commands, "export", "per-run scores in rliable's {algorithm: scores[runs, tasks]} layout")
    _add_results(export, "the .npz file; OUT.json is written beside it")
    export.add_argument(
        "--rliable", action="store_true",
        help="rliable's layout, the only one written (so the default; the flag is accepted): "
        "OUT.npz (one runs x envs array per variant) and OUT.json",
    )
    export.add_argument(
        "--metric", default="final_return", choices=("final_return", "auc", "best_return"),
        help="the per-run score (default final_return)",
    )
    _add_final_return(export)
    export.add_argument("--envs", nargs="+", metavar="ENV", help="only these envs (tasks)")


def _add_check_and_walker_commands(commands) -> None:
    _add_report_options(_command_parser(
        commands, "check", "exit 1 when a report folder differs from a fresh regeneration"))
    _add_walker_options(_command_parser(
        commands, "walker", "report of long learn-to-walk runs: milestones per seed, figures"))
    _add_walker_options(_command_parser(
        commands, "walker-check", "exit 1 when a walker report differs from a fresh regeneration"))
    _add_hardcore_options(_command_parser(
        commands, "hardcore", "report of the Hardcore runs: progress, milestones, falls, GIFs"))
    _add_hardcore_options(_command_parser(
        commands, "hardcore-check",
        "exit 1 when a hardcore report differs from a fresh regeneration"))


def _add_repository_commands(commands) -> None:
    """readme, regenerate and the simulations: what the repository's documents print."""
    readme = _command_parser(
        commands, "readme",
        "rewrite README.md's generated headline and reports/README.md from the reports")
    readme.add_argument("--check", action="store_true", help="exit 1 if the block is out of date")
    regenerate = _command_parser(
        commands, "regenerate",
        "rerun the command a committed report's README names (reports/<name>)")
    regenerate.add_argument("report", help="a report folder, e.g. reports/components (a relative "
                            "one not found from here: this repository's)")
    regenerate.add_argument("--check", action="store_true",
                            help="only check that the folder equals a fresh regeneration")
    _command_parser(commands, "coverage",
                    "print the simulated coverage of the report's 95%% intervals (a minute)")
    sim = _command_parser(commands, "sequential-sim",
                          "print the simulated tables of the group-sequential design")
    from .numbers.sequential_sim import add_arguments

    add_arguments(sim)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=command_name("analysis"), description="Analyse walkbench results.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    _add_import_command(commands)
    _add_report_command(commands)
    _add_export_command(commands)
    _add_check_and_walker_commands(commands)
    _add_repository_commands(commands)
    return parser


def _stderr(line: str) -> None:
    """Progress and warnings: on stderr, so that stdout keeps only what was written."""
    print(line, file=sys.stderr, flush=True)


def _report_folder(text: str) -> str:
    """The report folder ``regenerate`` was given or, where a relative one is not found from
    here, the folder of that name in this repository: the documents name reports as
    ``reports/<study>``, relative to the repository root, so the command they print runs
    from anywhere."""
    from .numbers.formats import REPO_ROOT

    path = Path(text)
    if path.is_absolute() or (path / "README.md").is_file():
        return text
    in_repository = REPO_ROOT / path
    return str(in_repository) if (in_repository / "README.md").is_file() else text


def _check_out(args: argparse.Namespace) -> None:
    """The folder a writing command writes into must be writable, checked before any work
    (a refused command leaves no folder behind)."""
    if args.command in ("import", "report", "walker"):
        prepare_folder(Path(args.out), "--out", create=False)
    elif args.command == "export":
        prepare_folder(Path(args.out).parent, f"--out {args.out}: its folder", create=False)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    try:
        return _command(args, argv)
    except (AnalysisError, UnwritableError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a file it may not read: one line, exit 1
        print(f"error: cannot write or read a file: {os_error_text(exc)}", file=sys.stderr)
        return 1


def _command(args: argparse.Namespace, argv: list[str]) -> int:
    _check_out(args)
    if args.command == "import":
        from .numbers.importers import import_any

        out, fmt = import_any(
            args.src, args.out, fmt=args.format, study=args.study, variant=args.variant,
            env=args.env, command="python -m analysis " + shlex.join(argv),
        )
        extra = ", episodes.csv" if fmt == "sb3" and (out / "episodes.csv").is_file() else ""
        print(f"wrote {out}/tidy.csv, tidy.parquet{extra} and meta.json ({fmt})")
        return 0
    if args.command == "export":
        from .numbers.export import export_rliable

        npz, js = export_rliable(
            args.results, args.out, metric=args.metric, k_final=args.k_final,
            at_step=args.at_step, envs=args.envs,
            command="python -m analysis " + shlex.join(argv),
            warn=lambda warning: _stderr(f"warning: {warning}"),
        )
        print(f"wrote {npz} and {js}")
        return 0
    if args.command == "regenerate":
        from .writing.report_kind import report_args, report_root

        folder = _report_folder(args.report)
        rerun = report_args(folder, check=args.check)
        print("python -m analysis " + shlex.join(rerun))
        root = report_root(folder, rerun)
        here = os.getcwd()
        os.chdir(root or here)  # the README's paths are relative to that root, not to here
        try:
            return main(rerun)
        finally:
            os.chdir(here)
    if args.command in ("walker", "walker-check"):
        return _walker(args)
    if args.command in ("hardcore", "hardcore-check"):
        return _hardcore(args)
    if args.command == "coverage":
        from .numbers.coverage import main as coverage_main

        return coverage_main()
    if args.command == "sequential-sim":
        from .numbers.sequential_sim import main as sequential_sim_main

        if args.studies < 2:
            raise AnalysisError(f"--studies must be >= 2 (simulated studies per row), got "
                                f"{args.studies}")
        return sequential_sim_main(["--studies", str(args.studies), "--spending", args.spending])
    if args.command == "readme":
        from .writing.headline import update_all

        stale = update_all(check=args.check)
        if not args.check:
            print("wrote README.md's generated block and reports/README.md")
            return 0
        if not stale:
            print("README.md and reports/README.md are up to date")
            return 0
        print(f"{' and '.join(stale)} out of date: run python -m analysis readme",
              file=sys.stderr)
        return 1
    return _report(args)


def _report(args: argparse.Namespace) -> int:
    """``report`` and ``check``."""
    from .writing.report import ReportOptions, check_report, write_report

    options = ReportOptions(
        baseline=args.baseline,
        k_final=args.k_final,
        at_step=args.at_step,
        threshold=args.threshold,
        reference=args.reference,
        note=args.note,
        pipeline_check=args.pipeline_check,
    )
    if args.command == "report" and args.allow_mismatch and args.baseline_from is None:
        raise AnalysisError("--allow-mismatch applies to --baseline-from only")
    if args.command == "report" and args.baseline_from is not None:
        from .numbers.baseline import join_external
        from .numbers.load import read_meta
        from .writing.verdicts import comparability_lines

        # Joined in a scratch folder: the report checks everything before it writes, and
        # copies the joined tables into --out, where its regenerate command finds them.
        with tempfile.TemporaryDirectory(prefix="analysis-joined-") as tmp:
            joined, imported = join_external(args.results, args.baseline_from, tmp,
                                             allow_mismatch=args.allow_mismatch)
            for line in comparability_lines(read_meta(tmp)):
                print(f"note: {line.replace('**', '')}", file=sys.stderr)
            if options.baseline is None:
                options = dataclasses.replace(options, baseline=imported[0])
            out = write_report(joined, args.out, options, progress=_stderr)
        print(f"wrote {out}/README.md")
        return 0
    if args.command == "report":
        out = write_report(args.results, args.out, options, progress=_stderr)
        print(f"wrote {out}/README.md")
        return 0
    return _up_to_date(args.out, check_report(args.results, args.out, options))


if __name__ == "__main__":
    raise SystemExit(main())
