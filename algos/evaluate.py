"""Evaluate a trained actor: ``python -m algos.evaluate SOURCE --episodes N [--gif out.gif]``,
where SOURCE is a run folder of ``algos.train`` or a policy file (``algos.policy``); the
episodes are those of the evaluations during training (``algos.rollout.evaluate_policy``).
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from pathlib import Path

from algos.cli import (
    OneLineParser,
    UnwritableError,
    command_name,
    fail,
    os_error_text,
    prepare_folder,
    remove_created,
    write_atomically,
)
from algos.config import ConfigError, TD3Config, check_env
from algos.rollout import evaluate_policy, make_env


def make_policy_env(policy, render_mode: str | None = None):
    """The env a policy was trained on (its id and time limit)."""
    return make_env(TD3Config.from_dict(policy.config), render_mode=render_mode)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog=command_name("algos.evaluate"), description=__doc__)
    parser.add_argument("source", type=Path, help="a run folder or a policy file")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--actor", choices=("best", "final"), default=None,
                        help="a run folder's best_actor.pt (best, the default) or actor.pt")
    parser.add_argument("--gif", type=Path, default=None,
                        help="write the first episode as an animated GIF, with gif.json (its "
                             "return, length and this command) beside it")
    parser.add_argument("--gif-every", type=int, default=2, help="keep every Nth frame (2)")
    parser.add_argument("--gif-width", type=int, default=None,
                        help="scale the GIF down to this width in pixels (default: full size)")
    parser.add_argument("--export-actor", type=Path, default=None,
                        help="also write the evaluated actor as a policy file (weights, "
                             "settings, sizes; algos.Policy.load reads it)")
    parser.add_argument("--seed", type=int, default=None,
                        help="evaluation seed (default: the run's seed)")
    args = parser.parse_args(argv)
    source = args.source
    if source.is_dir() and not (source / "config.json").exists():
        parser.error(f"{source} is not a run folder (no config.json) nor a policy file")
    if not source.exists():
        parser.error(f"{source} does not exist; give a run folder or a policy file")
    if source.is_file() and args.actor is not None:
        parser.error(f"--actor picks a run folder's actor; {source} is a file")
    if args.episodes <= 0:
        parser.error(f"--episodes must be positive, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if args.gif_every <= 0 or (args.gif_width is not None and args.gif_width <= 0):
        parser.error(f"--gif-every and --gif-width must be positive, got {args.gif_every} "
                     f"and {args.gif_width}")

    created: list[Path] = []
    try:  # the folders of the files it writes, made (and checked) before any work
        for flag, path in (("--gif", args.gif), ("--export-actor", args.export_actor)):
            if path is not None:
                created += prepare_folder(path.parent, flag=f"{flag} {path}: its folder")
    except UnwritableError as exc:
        remove_created(created)
        parser.error(str(exc))
    try:
        return _evaluate(args, parser, argv)
    except OSError as exc:  # e.g. a full disk: no half-written file is left (write_atomically)
        remove_created(created)
        return fail(f"cannot write or read a file: {os_error_text(exc)}", 1)


def _evaluate(args, parser, argv: list[str] | None) -> int:
    from algos.policy import Policy, PolicyFileError  # torch: only once the arguments are valid

    source = args.source
    which = args.actor or "best"
    try:
        policy = Policy.load(source, which=which)
        check_env(policy.env_id)
    except (PolicyFileError, ConfigError) as exc:
        parser.error(str(exc))
    seed = int(policy.config["seed"]) if args.seed is None else args.seed
    env = make_policy_env(policy)

    if args.export_actor is not None:
        policy.save(args.export_actor)
    if args.gif is not None:
        _write_gif(policy, args, seed, source, which, argv)
    mean, std = evaluate_policy(policy, env, args.episodes, seed)
    env.close()
    print(json.dumps({"env": policy.env_id, "variant": policy.config["variant"],
                      "actor": which if source.is_dir() else str(source),
                      "episodes": args.episodes, "return_mean": round(mean, 3),
                      "return_std": round(std, 3)}))
    return 0


def _write_gif(policy, args, seed: int, source: Path, which: str, argv) -> None:
    """The first evaluation episode as a GIF, and gif.json beside it."""
    from algos.gif import GifRecorder

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    recorder = GifRecorder(every=args.gif_every, width=args.gif_width)
    render_env = make_policy_env(policy, render_mode="rgb_array")
    ret, _ = evaluate_policy(policy, render_env, 1, seed, recorder=recorder)
    render_env.close()
    write_atomically(args.gif, recorder.save)
    if args.export_actor is not None:
        actor_name = os.path.relpath(args.export_actor, args.gif.parent)
    elif source.is_file():
        actor_name = os.path.relpath(source, args.gif.parent)
    else:
        actor_name = f"{which} actor of {source}"
    text = json.dumps({
        "gif": args.gif.name, "seed": int(policy.config["seed"]), "evaluation_seed": seed,
        "return": round(ret, 1), "length": recorder.steps, "actor": actor_name,
        "command": "python -m algos.evaluate " + shlex.join(sys.argv[1:] if argv is None else argv),
    }, indent=2) + "\n"
    write_atomically(args.gif.parent / "gif.json", lambda p: p.write_text(text))
    print(f"wrote {args.gif} ({recorder.steps} steps, {len(recorder.frames)} frames, "
          f"return {ret:.1f}) and gif.json")


if __name__ == "__main__":
    sys.exit(main())
