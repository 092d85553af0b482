"""Where trained walkers fail: ``python -m algos.tools.falls RUN_FOLDER ... --out DIR``.

Each run's best and final actors (``best_actor.pt``, ``actor.pt``) walk the same fixed
courses: course k is reset with ``episode_seed(--course-seed, COURSE_STREAM, k)``, a stream
that neither training nor the evaluations during training use, so no actor was trained or
picked on these courses. Every episode is deterministic (no exploration noise), as in the
evaluations during training. For each one ``falls.csv`` records how it ended (fell,
time-limited or finished), where (the hull's x, and the fraction of the way from the start
to the finish line), the obstacle it ended at (``algos.tools.terrain``: the first obstacle not yet
behind the hull, if within the walker's reach; "none" otherwise) and how many obstacles it
had left behind; ``courses.csv`` lists every course's obstacles in order
(kind, size, where). ``falls.json`` records the command, the courses, the machine
and the evaluation's env steps per second (episodes only: no loading, no GIF).

Each actor's episodes are kept in ``falls-partial/`` under ``--out`` as soon as its courses
are done, so an interrupted evaluation loses at most the actors it was running: the same
command again resumes from there (the same actor file, courses, torch and gymnasium), and the
folder is removed once ``falls.json`` is written.

``--gif`` also renders, per variant, the actor with the highest mean return over these
courses among that variant's best actors, on course 0 (the same course for every variant),
as ``<variant>.gif``, and writes that actor as a policy file ``actor_<variant>.pt``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

from algos.cli import OneLineParser
from algos.rollout import episode_seed
from algos.schema import run_dirname, split_trial_dirname
from algos.tools.fall_records import (
    FALLS_FILE,
    FALLS_META,
    PARTIAL_DIR,
    actor_key,
    carried_episodes,
    carry_problem,
    earlier_episodes,
    interrupted_episodes,
    keep_actor,
)

COURSE_STREAM = 2  # besides algos.rollout's TRAIN_STREAM (0) and EVAL_STREAM (1)
ACTORS = ("best", "final")
ACTOR_FILES = {"best": "best_actor.pt", "final": "actor.pt"}
OUTCOMES = ("fell", "time-limited", "finished")
COURSES_FILE = "courses.csv"
COLUMNS = ("variant", "env", "seed", "actor", "actor_step", "course", "course_seed", "return",
           "length", "outcome", "hull_x", "max_hull_x", "course_fraction", "under_hull",
           "obstacle", "obstacle_size", "obstacle_number", "obstacles_passed")
COURSE_COLUMNS = ("course", "course_seed", "number", "kind", "size", "first", "last",
                  "x_start", "x_end")


def course_seeds(base: int, n: int) -> list[int]:
    """The reset seeds of courses 0..n-1."""
    return [episode_seed(base, COURSE_STREAM, k) for k in range(n)]


def outcome_of(terminated: bool, truncated: bool, hull_x: float) -> str:
    """How an episode ended: the env ends it at a fall (the hull touched the ground, or the
    walker left the course backwards: both score -100) or past the finish line; the time
    limit truncates it."""
    from algos.tools.terrain import FINISH_X

    if terminated:
        return "finished" if hull_x > FINISH_X else "fell"
    return "time-limited"


def run_course(policy, env, seed: int, recorder=None) -> dict:
    """One deterministic episode on the course of ``seed``: its return, length, outcome,
    where it ended and the obstacle there (see the module docstring)."""
    from algos.tools.terrain import course_of

    obs, _ = env.reset(seed=seed)
    course = course_of(env, seed)  # refuses a terrain the replay does not match
    if hasattr(policy, "reset"):
        policy.reset()
    total, steps, max_x = 0.0, 0, -float("inf")
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        steps += 1
        max_x = max(max_x, float(env.unwrapped.hull.position.x))
        if recorder is not None:
            recorder.capture(env)
    x = float(env.unwrapped.hull.position.x)
    outcome = outcome_of(terminated, truncated, x)
    at = None if outcome == "finished" else course.ahead(x)
    return {
        "course_seed": seed, "return": total, "length": steps, "outcome": outcome,
        "hull_x": x, "max_hull_x": max_x, "course_fraction": course.fraction(x),
        "under_hull": course.kind_under(x),
        "obstacle": "none" if at is None else at.kind,
        "obstacle_size": "" if at is None else at.size,
        "obstacle_number": "" if at is None else at.number,
        # Obstacles lie in order along the course: those passed are numbers 1..this.
        "obstacles_passed": len(course.passed(x)),
    }


def actor_step(run_dir: Path, actor: str) -> int | None:
    """The env step the actor is from: the run's first best evaluation (``best_actor.pt`` is
    saved at each new best) or its last step (``actor.pt``, written when the run ends)."""
    path = run_dir / "progress.csv"
    if not path.is_file():
        return None
    with path.open() as f:
        rows = [(int(r["step"]), float(r["eval_return_mean"])) for r in csv.DictReader(f)]
    if not rows:
        return None
    if actor == "final":
        return rows[-1][0]
    best = max(value for _, value in rows)
    return next(step for step, value in rows if value == best)


def _parser() -> OneLineParser:
    parser = OneLineParser(prog="python -m algos.tools.falls", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of algos.train (a "
                        "study's <experiment>/runs/*)")
    parser.add_argument("--out", type=Path, required=True,
                        help="folder for falls.csv and falls.json (and the GIFs)")
    parser.add_argument("--episodes", type=int, default=100, help="courses per actor (100)")
    parser.add_argument("--course-seed", type=int, default=0,
                        help="the courses' base seed (0): the same courses for every actor")
    parser.add_argument("--actors", nargs="+", default=list(ACTORS),
                        help="which actors of each run: best, final or both (default both)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="actors evaluated at once, one process and core each (1)")
    parser.add_argument("--reuse", action="store_true",
                        help="take the episodes of actors --out already evaluated (the same "
                             "actor file, courses, torch and gymnasium) instead of running "
                             "them again")
    parser.add_argument("--carry", nargs="+", type=Path, default=[], metavar="DIR",
                        help="take as they are the episodes that an earlier evaluation in DIR "
                             "(its falls.csv and falls.json) ran for runs not given here, e.g. "
                             "runs whose actor files were not kept; the same courses")
    parser.add_argument("--gif", action="store_true",
                        help="render each variant's highest-scoring best actor on course 0")
    parser.add_argument("--gif-every", type=int, default=3, help="keep every Nth frame (3)")
    parser.add_argument("--gif-width", type=int, default=360, help="GIF width in pixels (360)")
    return parser


def check_args(parser: OneLineParser, args) -> list[tuple[Path, dict]]:
    """Refuse bad input in one line before torch loads; each run folder with its config."""
    bad = [a for a in args.actors if a not in ACTORS]
    if bad:
        parser.error(f"unknown actor {bad[0]!r}; valid: {', '.join(ACTORS)}")
    for name in ("episodes", "jobs", "gif_every", "gif_width"):
        if getattr(args, name) <= 0:
            parser.error(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    if args.course_seed < 0:
        parser.error(f"--course-seed must be >= 0, got {args.course_seed}")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} is a file; give a folder")
    runs, seen = [], {}
    for run in args.runs:
        if not (run / "config.json").is_file():
            parser.error(f"{run} is not a run folder (no config.json); give run folders of "
                         "algos.train, e.g. <experiment>/runs/*")
        config = json.loads((run / "config.json").read_text())
        config["variant"] = arm_name(run, config)
        if not str(config.get("env", "")).startswith("BipedalWalker"):
            parser.error(f"{run} ran on {config.get('env')!r}; the courses are BipedalWalker's "
                         "(BipedalWalker-v3, BipedalWalkerHardcore-v3)")
        key = (config.get("variant"), config.get("seed"))
        if key in seen:
            parser.error(f"{run} and {seen[key]} are both {key[0]} seed {key[1]}")
        seen[key] = run
        runs.append((run, config))
    envs = sorted({c["env"] for _, c in runs})
    if len(envs) > 1:
        parser.error(f"the runs are on several envs ({', '.join(envs)}); give runs of one")
    for folder in args.carry:
        problem = carry_problem(folder, {"episodes": args.episodes, "course_seed":
                                         args.course_seed, "course_stream": COURSE_STREAM,
                                         "env": envs[0]})
        if problem:
            parser.error(f"--carry {folder}: {problem}")
    return runs


def arm_name(run: Path, config: dict) -> str:
    """The run's arm as its study names it (``bc_alpha=10``), from the experiment's
    ``ablation.json`` two folders up; the config's preset (``td3-fork-bc``) for a run
    outside a study, or one the study does not list."""
    listing = run.parent.parent / "ablation.json"
    if listing.is_file():
        folder = split_trial_dirname(run.resolve().name)[0]
        for name in json.loads(listing.read_text()).get("configs") or {}:
            variant, env, seed = name.rsplit("/", 2)
            if run_dirname(variant, env, int(seed.lstrip("s"))) == folder:
                return variant
    return str(config.get("variant"))


def evaluate_actor(run: Path, config: dict, actor: str, seeds: list[int]) -> dict:
    """One actor on every course: its rows, env steps, and the wall and CPU seconds of its
    episodes (loading excluded)."""
    import torch

    from algos.evaluate import make_policy_env
    from algos.policy import Policy

    torch.set_num_threads(1)  # one core per actor: the evaluation may share the machine
    policy = Policy.load(run, which=actor)
    env = make_policy_env(policy)
    ident = {"variant": config["variant"], "env": config["env"], "seed": config["seed"],
             "actor": actor, "actor_step": actor_step(run, actor)}
    rows, wall, cpu = [], time.perf_counter(), time.process_time()
    for k, seed in enumerate(seeds):
        rows.append({**ident, "course": k, **run_course(policy, env, seed)})
    env.close()
    return {"rows": rows, "steps": sum(r["length"] for r in rows),
            "seconds": time.perf_counter() - wall, "cpu_seconds": time.process_time() - cpu}


def file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def actor_tasks(runs, actors, seeds) -> tuple[list[tuple], list[str]]:
    """Every present actor of every run, in the runs' and actors' order, and the absent ones."""
    tasks, skipped = [], []
    for run, config in runs:
        for actor in actors:
            if (run / ACTOR_FILES[actor]).is_file():
                tasks.append((run, config, actor, seeds))
            else:
                skipped.append(f"{config['variant']} seed {config['seed']} {actor} (no "
                               f"{ACTOR_FILES[actor]}: the run has not "
                               f"{'finished' if actor == 'final' else 'evaluated'})")
    return tasks, skipped


COST = ("steps", "seconds", "cpu_seconds")  # of an actor's episodes, loading excluded


def evaluate_and_keep(run: Path, config: dict, actor: str, seeds: list[int],
                      key: tuple, setting: dict, partial: Path) -> dict:
    """:func:`evaluate_actor`, kept under ``partial`` as soon as its courses are done."""
    result = evaluate_actor(run, config, actor, seeds)
    keep_actor(partial, key, setting, result)
    return result


def evaluate_runs(runs, actors, seeds, jobs: int, earlier: dict,
                  keep: tuple[Path, dict]) -> tuple[list[dict], list[str], dict, list[dict]]:
    """Every present actor of every run on every course, ``jobs`` actors at a time: (rows in
    the runs' and actors' order, the actors skipped, the totals of steps and seconds of
    their episodes, and per actor its file hash, its steps and seconds, and whether its rows
    were reused from ``earlier`` (:func:`earlier_episodes`) instead of run here). Each actor
    run here is kept in ``keep`` (a folder and the evaluation's setting) as it finishes, and
    the actors an interrupted run of it kept there are resumed, not run."""
    tasks, skipped = actor_tasks(runs, actors, seeds)
    hashes = [file_hash(run / ACTOR_FILES[actor]) for run, _, actor, _ in tasks]
    keys = [(*actor_key(c["variant"], c["seed"], a), h)
            for (_, c, a, _), h in zip(tasks, hashes, strict=True)]
    partial, setting = keep
    resumed = interrupted_episodes(partial, setting)
    todo = [(*task, key, setting, partial) for task, key in zip(tasks, keys, strict=True)
            if key not in earlier and key not in resumed]
    if jobs > 1 and len(todo) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        context = multiprocessing.get_context("spawn")  # no torch state forked into workers
        with ProcessPoolExecutor(min(jobs, len(todo)), mp_context=context) as pool:
            results = list(pool.map(evaluate_and_keep, *zip(*todo, strict=True)))
    else:
        results = [evaluate_and_keep(*task) for task in todo]
    fresh = iter(results)
    rows, evaluated = [], []
    for (_, config, actor, _), key in zip(tasks, keys, strict=True):
        reused = key in earlier
        if reused:
            got, entry = earlier[key]
            cost = {k: entry.get(k, 0.0) for k in COST}
        else:
            result = resumed[key] if key in resumed else next(fresh)
            got, cost = result["rows"], {k: result[k] for k in COST}
        rows += got
        evaluated.append({"variant": config["variant"], "seed": config["seed"], "actor": actor,
                          "sha256": key[3], "reused": reused, **cost,
                          **({"resumed": True} if key in resumed else {})})
    # Over every actor in the rows, reused ones with the time they took when they ran.
    totals = {k: sum(e[k] for e in evaluated) for k in COST}
    return rows, skipped, totals, evaluated


def render_gifs(runs, rows, seeds, args) -> list[dict]:
    """Per variant: its best actor with the highest mean course return, on course 0."""
    from algos.evaluate import make_policy_env
    from algos.gif import GifRecorder
    from algos.policy import Policy

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    folders = {(c["variant"], c["seed"]): run for run, c in runs}
    gifs = []
    for variant in dict.fromkeys([*(c["variant"] for _, c in runs), *(r["variant"] for r in rows)]):
        scored = {}
        for r in rows:
            if r["variant"] == variant and r["actor"] == "best":
                scored.setdefault(r["seed"], []).append(r["return"])
        if not scored:
            continue
        seed = max(sorted(scored), key=lambda s: sum(scored[s]) / len(scored[s]))
        if (variant, seed) not in folders:  # a carried actor: its GIF, if its folder has it
            gifs += carried_gif(args, variant, seed)
            continue
        policy = Policy.load(folders[(variant, seed)], which="best")
        recorder = GifRecorder(every=args.gif_every, width=args.gif_width)
        env = make_policy_env(policy, render_mode="rgb_array")
        episode = run_course(policy, env, seeds[0], recorder=recorder)
        env.close()
        name = f"{variant}.gif"
        recorder.save(args.out / name)
        policy.save(args.out / f"actor_{variant}.pt")
        gifs.append({"variant": variant, "gif": name, "policy": f"actor_{variant}.pt",
                     "seed": seed, "actor": "best", "course": 0,
                     **{k: episode[k] for k in ("course_seed", "return", "length", "outcome",
                                                "course_fraction", "obstacle", "obstacle_size")}})
    return gifs


def carried_gif(args, variant: str, seed) -> list[dict]:
    """The GIF and policy file of ``variant``'s carried best actor of ``seed``, copied from
    the first --carry folder that rendered it (none: a line on stderr says so)."""
    for folder in args.carry:
        meta = json.loads((folder / FALLS_META).read_text())
        for g in meta.get("gifs") or []:
            if g["variant"] == variant and str(g["seed"]) == str(seed) and all(
                    (folder / g[k]).is_file() for k in ("gif", "policy")):
                for k in ("gif", "policy"):
                    if (folder / g[k]).resolve() != (args.out / g[k]).resolve():  # --carry OUT
                        shutil.copyfile(folder / g[k], args.out / g[k])
                return [{**g, "carried_from": g.get("carried_from", str(folder))}]
    print(f"no GIF of {variant}: its best actor, seed {seed}'s, is carried and no --carry "
          "folder has its GIF", file=sys.stderr)
    return []


def course_rows(seeds: list[int], hardcore: bool) -> list[dict]:
    """Every obstacle of every course, in order: what ``obstacles_passed`` counts."""
    from algos.tools.terrain import replay_course

    return [{"course": k, "course_seed": seed, "number": ob.number, "kind": ob.kind,
             "size": ob.size, "first": ob.first, "last": ob.last, "x_start": ob.x_start,
             "x_end": ob.x_end}
            for k, seed in enumerate(seeds) for ob in replay_course(seed, hardcore).obstacles]


def write_rows(rows: list[dict], path: Path, columns) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    runs = check_args(parser, args)

    import gymnasium
    import torch

    from algos.machine import describe_machine

    torch.set_num_threads(1)
    seeds = course_seeds(args.course_seed, args.episodes)
    # box2d_world: each course in a new Box2D world (algos.rollout.FreshBox2DWorld); an
    # earlier evaluation without it ran each actor's courses in one world, one after another
    setting = {"episodes": args.episodes, "course_seed": args.course_seed,
               "course_stream": COURSE_STREAM, "env": runs[0][1]["env"],
               "torch": torch.__version__, "gymnasium": gymnasium.__version__,
               "box2d_world": "new each episode"}
    # Before any file is written: an --out inside this repository would otherwise mark the
    # commit it records as dirty with this evaluation's own output.
    machine = {**describe_machine(), "gymnasium": gymnasium.__version__}
    earlier, why_not = earlier_episodes(args.out, setting) if args.reuse else ({}, "")
    if why_not:
        print(f"reusing nothing: {why_not}", file=sys.stderr)
    partial = args.out / PARTIAL_DIR
    started = time.perf_counter()
    rows, skipped, totals, evaluated = evaluate_runs(runs, args.actors, seeds, args.jobs, earlier,
                                                     keep=(partial, setting))
    wall = time.perf_counter() - started
    carried_rows, carried = carried_episodes(args.carry, runs)
    rows, evaluated = rows + carried_rows, evaluated + carried
    totals = {k: totals[k] + sum(e[k] for e in carried) for k in COST}
    if not rows:
        parser.error("no actor to evaluate: " + "; ".join(skipped))
    args.out.mkdir(parents=True, exist_ok=True)
    write_rows(rows, args.out / FALLS_FILE, COLUMNS)
    hardcore = "Hardcore" in runs[0][1]["env"]
    write_rows(course_rows(seeds, hardcore), args.out / COURSES_FILE, COURSE_COLUMNS)
    steps, cpu = totals["steps"], totals["cpu_seconds"]
    reused = [f"{e['variant']} seed {e['seed']} {e['actor']}" for e in evaluated
              if e["reused"] and "carried_from" not in e]
    resumed = [f"{e['variant']} seed {e['seed']} {e['actor']}" for e in evaluated if e.get("resumed")]
    meta = {
        "command": "python -m algos.tools.falls " + shlex.join(argv),
        "episodes": args.episodes, "course_seed": args.course_seed,
        "course_stream": COURSE_STREAM, "actors": args.actors, "skipped": skipped,
        "setting": setting, "evaluated": evaluated, "reused": reused,
        # kept by an interrupted run of this evaluation (falls-partial/), not run again
        "resumed": resumed,
        "carried": [f"{e['variant']} seed {e['seed']} {e['actor']}" for e in carried],
        "jobs": args.jobs, "env_steps": steps, "wall_time_s": round(wall, 1),
        # Per process: the wall seconds of its episodes (slower when the cores are shared)
        # and the CPU seconds it used; steps per CPU second is the speed of one free core.
        # Over every episode in falls.csv: reused ones count the time they took when run.
        "episode_seconds": round(totals["seconds"], 1), "episode_cpu_seconds": round(cpu, 1),
        "steps_per_sec": round(steps / totals["seconds"], 1) if totals["seconds"] > 0 else None,
        "steps_per_cpu_sec": round(steps / cpu, 1) if cpu > 0 else None,
        "torch_threads": 1,
        "machine": machine,
        "gifs": render_gifs(runs, rows, seeds, args) if args.gif else [],
    }
    (args.out / FALLS_META).write_text(json.dumps(meta, indent=2) + "\n")
    shutil.rmtree(partial, ignore_errors=True)  # everything it kept is in falls.csv now
    print(f"wrote {args.out / FALLS_FILE} ({len(rows)} episodes, {steps:,} env steps at "
          f"{meta['steps_per_sec']} steps/s; {len(reused)} of {len(evaluated)} actors reused"
          + (f", {len(resumed)} resumed" if resumed else "")
          + (f", {len(carried)} carried" if carried else "") + "), "
          f"{COURSES_FILE} and {FALLS_META}"
          + "".join(f"; {g['gif']}" for g in meta["gifs"]))
    for line in skipped:
        print(f"skipped: {line}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
