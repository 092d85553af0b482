"""Train one run: ``python -m algos.train --env BipedalWalker-v3 --variant td3-fork-bc
--seed 0 --steps 300000 --out runs/demo``.

Every field of ``algos.config.TD3Config`` is a flag (``--warmup 5000``, ``--no-fork``,
``--hidden 256 256``, ...) overriding the variant's preset. Settings are validated before
torch is imported, so a bad value fails at once with one line.

Nothing is lost: a folder that holds a run is refused without ``--resume``. With
``--resume`` the run's own settings apply unless given; a given one that differs is refused
(naming it), except a larger ``--steps``/``--episodes``, which continues the run to it.
Ctrl-C ends with one line (the step reached and the command that resumes), exit 130. SIGTERM
(a preemption: Slurm, Kubernetes and Ray send it first) ends the run at the end of the
episode in progress, with a checkpoint there from which it resumes exactly, and the same
line, exit 143; a second SIGTERM stops at once, as Ctrl-C does.
An --out that cannot be written and --device cuda without CUDA are refused before any work;
an OS error during the run (a full disk) ends it with one line, keeping the last complete
checkpoint for a resume (a run without one leaves nothing behind).
Exit status: 0 done, 1 a damaged checkpoint or an OS error during the run, 2 bad input or a
refused folder, 130 Ctrl-C, 143 SIGTERM.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

from algos.cli import (
    OneLineParser,
    UnwritableError,
    command_name,
    fail,
    os_error_text,
    prepare_folder,
    remove_created,
    unknown_name,
)
from algos.config import VARIANTS, ConfigError, TD3Config, check_device, check_env, make_config
from algos.env_settings import run_line
from algos.preemption import (
    EXIT_STATUS,
    Preempted,
    StopRequest,
    sigterm_stops_at_episode_end,
    stderr_line,
)
from algos.run_folder import (
    BUDGET_FIELDS,
    RUN_FILES,
    CheckpointError,
    RunFolderError,
    check_new_run,
    check_resume,
    checkpoint_config,
    checkpoint_step,
    find_checkpoint,
    resume_base,
    run_files,
)
from algos.settings_text import SETTING_KINDS, SettingTextError, parse_setting, shown_default
from algos.tensorboard import TENSORBOARD_DIR


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=command_name("algos.train"), description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="run folder")
    parser.add_argument("--resume", action="store_true",
                        help="continue from the run folder's checkpoint")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--tensorboard", action=argparse.BooleanOptionalAction, default=True,
                        help="write TensorBoard scalars to OUT/tensorboard/ (default on; "
                             "they mirror progress.csv and episodes.csv)")
    for f in dataclasses.fields(TD3Config):
        flag = "--" + f.name.replace("_", "-")
        kind = SETTING_KINDS[f.name]
        if kind.scalar is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                                help=flag_help(f))
        else:
            parser.add_argument(flag, action=SettingFlag, nargs="+" if kind.sizes else None,
                                default=None, help=flag_help(f))
    return parser


def flag_help(f: dataclasses.Field) -> str:
    """A setting's help, from its field: what it means, then its default."""
    if "default_text" in f.metadata:
        return f"{f.metadata['help']} (default: {f.metadata['default_text']})"
    return f"{f.metadata['help']} (default {shown_default(f.default)})"


class SettingFlag(argparse.Action):
    """A setting's flag, its words read by :func:`algos.settings_text.parse_setting`; a bad one is
    refused as argparse refuses a value of the wrong type."""

    def __call__(self, parser, namespace, values, option_string=None):
        try:
            value = parse_setting(self.dest, values)
        except SettingTextError as e:
            raise self._wrong_type(e.text) from None
        if value is None:  # none: here None means a flag not given, so it cannot be set
            raise self._wrong_type(values)
        setattr(namespace, self.dest, value)

    def _wrong_type(self, text: str) -> argparse.ArgumentError:
        """argparse's own words for a value of the wrong type: invalid int value: 'x'."""
        kind = SETTING_KINDS[self.dest].scalar.__name__
        return argparse.ArgumentError(self, f"invalid {kind} value: {text!r}")


def given_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The TD3Config fields given on the command line (the variant aside)."""
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(TD3Config)
            if getattr(args, f.name) is not None and f.name != "variant"}


def config_from_args(args: argparse.Namespace, base: TD3Config | None = None) -> TD3Config:
    """The run's settings: the variant's preset with the given flags on top, or with
    ``base`` (a resumed run's settings) the given flags (and variant) on top of it."""
    if base is None:
        return make_config(args.variant or "td3-fork-bc", **given_settings(args))
    settings = base.to_dict()
    if args.variant is not None:
        if args.variant not in VARIANTS:
            raise ConfigError(unknown_name("variant", args.variant, VARIANTS))
        settings.update(variant=args.variant, **VARIANTS[args.variant])
    settings.update(given_settings(args))
    return TD3Config.from_dict(settings)


def resume_command(out: Path, cfg: TD3Config, saved: TD3Config | None) -> str:
    """The command that continues ``out``: its checkpoint holds every other setting."""
    parts = [command_name("algos.train"), "--out", shlex.quote(str(out)), "--resume"]
    for name in BUDGET_FIELDS:  # a raised budget reaches the checkpoint only when it saves
        value = getattr(cfg, name)
        if saved is not None and value != getattr(saved, name) and value is not None:
            parts += ["--" + name, str(value)]
    return " ".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    out: Path = args.out
    try:
        if args.resume:  # unless given, every setting is the run's own
            cfg = config_from_args(args, base=resume_base(out))
            check_resume(out, cfg)
        else:
            cfg = config_from_args(args)
            check_new_run(out)
        check_env(cfg.env)
        check_device(cfg.device)
        created = prepare_folder(out)  # last: a refused command creates nothing
    except (ConfigError, RunFolderError, UnwritableError) as e:
        parser.error(str(e))
    except CheckpointError as e:
        return fail(str(e), 1)
    lead = "" if args.no_progress else "\n"  # after a progress bar, a line of its own
    print(run_line(cfg), flush=True)  # the walkers' replay settings apply on every env
    request = StopRequest()
    try:
        with sigterm_stops_at_episode_end(request, say=stderr_line):
            summary = _run(cfg, out, args, request)
    except (CheckpointError, RunFolderError) as e:
        return fail(str(e), 1)
    except OSError as e:
        return _write_failed(out, cfg, e, created, args.resume)
    except Preempted as e:
        return _interrupted(out, cfg, f"stopped by SIGTERM at step {e.step}, the end of an "
                            "episode", lead, EXIT_STATUS)
    except KeyboardInterrupt as e:
        remove_created(created)  # the folders this command made, if it wrote nothing in them
        step = getattr(e, "step", None)
        return _interrupted(out, cfg, f"interrupted at step {step}" if step is not None
                            else "interrupted", lead, 130)
    print(f"done: {cfg.variant} on {cfg.env}, seed {cfg.seed}: {summary['step']} steps, "
          f"{summary['episode']} episodes, final eval {summary['final_eval']:.1f}, "
          f"best {summary['best_eval']:.1f}; results in {out}")
    return 0


def _run(cfg: TD3Config, out: Path, args: argparse.Namespace, request: StopRequest) -> dict:
    from algos.loop import train  # torch is imported only once the settings are valid

    tensorboard = None
    if args.tensorboard:
        from algos.tensorboard import TensorBoardLog

        tensorboard = TensorBoardLog(out)
    try:
        return train(cfg, out, resume=args.resume, on_evaluation=tensorboard,
                     show_progress=not args.no_progress, stop_requested=request)
    finally:
        if tensorboard is not None:
            tensorboard.close()


def _write_failed(out: Path, cfg: TD3Config, exc: OSError, created: list[Path],
                  resumed: bool) -> int:
    """An OS error while the run wrote its folder (a full disk, a folder made read-only):
    one line, exit 1. The last complete checkpoint stays, for a resume once the cause is
    fixed; a new run with none leaves nothing behind."""
    shutil.rmtree(out / "checkpoint.tmp", ignore_errors=True)
    what = f"cannot write the run folder {out}: {os_error_text(exc)}"
    step = checkpoint_step(out)
    if step is None and not resumed:
        for name in (*RUN_FILES, TENSORBOARD_DIR):
            shutil.rmtree(out / name, ignore_errors=True)
            (out / name).unlink(missing_ok=True)
        remove_created(created)
        return fail(f"{what}; the run is removed, nothing of it is left in {out}", 1)
    if step is None:
        return fail(what, 1)
    try:
        saved = checkpoint_config(find_checkpoint(out))
    except CheckpointError:
        saved = None
    return fail(f"{what}; it keeps its checkpoint at step {step}: once that is fixed, resume "
                f"with: {resume_command(out, cfg, saved)}", 1)


def _interrupted(out: Path, cfg: TD3Config, reached: str, lead: str, status: int) -> int:
    """Ctrl-C or SIGTERM: one line with where it stopped (``reached``) and the command that
    resumes; exit ``status``."""
    ckpt = find_checkpoint(out)
    resumes_at = checkpoint_step(out)
    if ckpt is None or resumes_at is None:
        if not (out.is_dir() and run_files(out)):
            line = f"{reached} before the run started; nothing was written to {out}"
        else:
            line = (f"{reached}, before the first checkpoint: nothing to resume; delete {out} "
                    "to start again")
    else:
        try:
            saved = checkpoint_config(ckpt)
        except CheckpointError:
            saved = None
        line = (f"{reached}; resume from its checkpoint at step {resumes_at} with: "
                f"{resume_command(out, cfg, saved)}")
    sys.stderr.write(f"{lead}{line}\n")
    return status


if __name__ == "__main__":
    sys.exit(main())
