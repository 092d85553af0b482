"""Train one run: ``python -m algos.train --env BipedalWalker-v3 --variant td3-fork-bc
--seed 0 --steps 300000 --out runs/demo``.

Every field of ``algos.config.TD3Config`` is a flag (``--warmup 5000``, ``--no-fork``,
``--hidden 256 256``, ...) overriding the variant's preset. Settings are validated before
torch is imported, so a bad value fails at once with one line.

Nothing is lost: a folder that holds a run is refused without ``--resume``. With
``--resume`` the run's own settings apply unless given; a given one that differs is refused
(naming it), except a larger ``--steps``/``--episodes``, which continues the run to it.
Ctrl-C ends with one line (the step reached and the command that resumes), exit 130.
Exit status: 0 done, 1 a damaged checkpoint, 2 bad input or a refused folder, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from pathlib import Path
from typing import Any

from algos.config import VARIANTS, ConfigError, TD3Config, check_env, make_config
from algos.run_folder import (
    BUDGET_FIELDS,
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

HELP = {
    "env": "any Gymnasium id with a Box action space (default BipedalWalker-v3)",
    "variant": f"preset of --fork/--bc/--memory: {', '.join(VARIANTS)} (default td3-fork-bc); "
               "a flag that contradicts it is refused",
    "seed": "seeds torch, numpy, env resets and the action space (default 0)",
    "steps": "stop after this many env steps (default 1000000)",
    "episodes": "stop after this many episodes (whichever of steps/episodes comes first)",
    "max_episode_steps": "time limit per episode (default: the env's)",
    "eval_every": "env steps between evaluations (default 5000)",
    "eval_episodes": "deterministic episodes per evaluation (default 10)",
    "checkpoint_every": "env steps between checkpoints, a multiple of --eval-every (default 5000)",
    "target_return": "stop once the mean raw return of the last --target-window training "
                     "episodes reaches this (default: never; the study's criterion is 300)",
    "target_window": "training episodes averaged for --target-return (100)",
    "gamma": "discount (default 0.99)",
    "tau": "Polyak rate of the target networks (default 0.005)",
    "lr": "Adam learning rate of every network (default 3e-4)",
    "batch_size": "replay batch size (default 100)",
    "buffer_size": "replay capacity (default 1000000)",
    "exploration_noise": "std of the Gaussian exploration noise / action half-range (0.1)",
    "policy_noise": "std of the target smoothing noise / action half-range (0.2)",
    "noise_clip": "clip of the target smoothing noise / action half-range (0.5)",
    "policy_delay": "critic updates per actor and target update (2)",
    "hidden": "actor and critic hidden sizes (default 400 300; FORK used 256 256)",
    "init": "weight init: xavier (bias 0.001), orthogonal (gain sqrt 2), default (PyTorch)",
    "warmup": "uniform-random steps before the policy acts and updates start (10000)",
    "update_schedule": "step: one update per env step; episode: after each episode as many "
                       "as it had steps, or 100 critic-only ones if it was discarded (step)",
    "fork": "FORK's system and reward networks and forward-looking actor loss (eq. 8)",
    "system_hidden": "system network hidden sizes (400 300)",
    "reward_hidden": "reward network hidden sizes (256 256)",
    "fork_threshold": "FORK terms apply while the system loss is below this (0.010)",
    "fork_weight": "w0, the FORK weight (0.6)",
    "adaptive_weight": "eq. 7: w = w0 (1 - clip(mean return of last 100 episodes / r0, 0, 1))",
    "adaptive_target": "r0 of eq. 7 (300; the FORK authors' BipedalWalker script used 320)",
    "bc": "behaviour-cloning term of TD3+BC (eq. 9)",
    "bc_alpha": "alpha of TD3+BC's lambda = alpha / mean|Q| (2.5)",
    "bc_normalise": "q: lambda scales the Q term alone (TD3+BC); all: every Q and reward "
                    "term, FORK's included (q)",
    "memory": "none, or lstm: an LSTM branch over the recent history in actor and critics",
    "history": "past (observation, action) pairs the memory branch reads (5; 0: no branch)",
    "memory_hidden": "width of the memory branch's Linear and LSTM (128)",
    "reward_shaping": "store 5r, and -100 as -5 (logged returns stay raw)",
    "failure_replay": "stage each episode and let --failure-rule decide whether it is stored",
    "failure_ratio": "failed episodes per kept successful one, bank rule (5)",
    "failure_rule": "bank: each failure earns a credit, a success spends --failure-ratio; "
                    "notebook: the FORK authors' (falls earn credits, a success enters on a "
                    "coin flip and costs 10) (bank)",
    "success_return": "an episode with a raw return below this failed (250)",
    "fall_reward": "the env's fall penalty; a terminal step with it means the walker fell",
    "device": "cpu or cuda (default cpu)",
    "torch_threads": "torch intra-op threads (default 1)",
}


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr (no usage block), exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"error: {message}\n")
        raise SystemExit(2)


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="python -m algos.train", description=__doc__,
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
        kind = f.type if isinstance(f.type, str) else str(f.type)
        if kind == "bool":
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                                help=HELP[f.name])
        elif kind.startswith("tuple"):
            parser.add_argument(flag, type=int, nargs="+", default=None, help=HELP[f.name])
        else:
            conv = {"int": int, "float": float, "str": str, "int | None": int,
                    "float | None": float}[kind]
            parser.add_argument(flag, type=conv, default=None, help=HELP[f.name])
    return parser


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
            raise ConfigError(f"unknown variant {args.variant!r}; valid: {', '.join(VARIANTS)}")
        settings.update(variant=args.variant, **VARIANTS[args.variant])
    settings.update(given_settings(args))
    return TD3Config.from_dict(settings)


def resume_command(out: Path, cfg: TD3Config, saved: TD3Config | None) -> str:
    """The command that continues ``out``: its checkpoint holds every other setting."""
    parts = ["python -m algos.train", "--out", shlex.quote(str(out)), "--resume"]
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
    except (ConfigError, RunFolderError) as e:
        parser.error(str(e))
    except CheckpointError as e:
        return _fail(str(e), 1)
    try:
        from algos.loop import train  # torch is imported only once the settings are valid

        tensorboard = None
        if args.tensorboard:
            from algos.tensorboard import TensorBoardLog

            tensorboard = TensorBoardLog(out)
        try:
            summary = train(cfg, out, resume=args.resume, on_evaluation=tensorboard,
                            show_progress=not args.no_progress)
        finally:
            if tensorboard is not None:
                tensorboard.close()
    except (CheckpointError, RunFolderError) as e:
        return _fail(str(e), 1)
    except KeyboardInterrupt as e:
        # after a progress bar, start a line of its own
        return _interrupted(out, cfg, getattr(e, "step", None), "" if args.no_progress else "\n")
    print(f"done: {cfg.variant} on {cfg.env}, seed {cfg.seed}: {summary['step']} steps, "
          f"{summary['episode']} episodes, final eval {summary['final_eval']:.1f}, "
          f"best {summary['best_eval']:.1f}; results in {out}")
    return 0


def _fail(message: str, code: int) -> int:
    sys.stderr.write(f"error: {message}\n")
    return code


def _interrupted(out: Path, cfg: TD3Config, step: int | None, lead: str) -> int:
    """Ctrl-C: one line with the step reached and the command that resumes; exit 130."""
    reached = f"interrupted at step {step}" if step is not None else "interrupted"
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
    return 130


if __name__ == "__main__":
    sys.exit(main())
