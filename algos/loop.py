"""The training loop: env -> replay -> update -> metrics, with checkpoints and resume.

``train(cfg, out_dir)`` writes into ``out_dir``:

- ``config.json``: every setting of the run;
- ``progress.csv``: one row per evaluation, the first at step 0 (the untrained policy);
- ``episodes.csv``: one row per training episode (raw return, length, fell, stored);
- ``checkpoint/``: the complete state (networks, optimizers, replay buffer, counters, RNGs,
  and copies of the CSVs as of that moment) that ``resume=True`` continues from;
- ``best_actor.pt`` (the actor of the best evaluation so far) and ``actor.pt`` (the last).

A checkpoint falls due every ``checkpoint_every`` steps and is written at the first
episode end at or after that step (with the run's evaluation rows up to then), so that no
episode is ever cut: a run resumed from its last checkpoint, whatever stopped it (Ctrl-C,
SIGTERM, kill -9, a Ray worker lost), goes on exactly as the uninterrupted run, row for
row. ``on_evaluation`` hears of the rows in order: those after a due checkpoint wait for it.
A checkpoint written by older code, at its step inside an episode, still resumes: that
episode then starts again (same number and reset seed), and every row written before the
checkpoint is kept exactly once. The one checkpoint not at an episode end is the last, where
the step budget cuts the episode in progress.

A resume may raise the budget (``steps``, ``episodes``) and so continue a finished run; no
other setting may change (``algos.run_folder``). A damaged checkpoint file raises
``CheckpointError`` before anything in the run folder changes; Ctrl-C raises
:class:`Interrupted` with the step reached; ``stop_requested`` (a SIGTERM:
:mod:`algos.preemption`) ends the run at the next episode end with a checkpoint there,
raising :class:`~algos.preemption.Preempted`.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from algos import checkpoint
from algos.agent import TD3Agent
from algos.config import TD3Config
from algos.preemption import Preempted
from algos.replay import EpisodeStager, FailureReplay, ReplayBuffer, episode_failed, shape_reward
from algos.rollout import TRAIN_STREAM, episode_seed, evaluate_policy, make_env
from algos.schema import EPISODE_COLUMNS, PROGRESS_COLUMNS

# The FORK authors' Hardcore notebook: after an episode it did not store, 100 updates of the
# critics (and the system model) with no actor or actor-target update.
EPISODE_UPDATES_IF_DISCARDED = 100


class DivergenceError(RuntimeError):
    """A loss became NaN or infinite; the run cannot continue meaningfully."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`train`; ``step`` is the env step it had reached."""

    def __init__(self, step: int) -> None:
        super().__init__(f"interrupted at step {step}")
        self.step = step


class _CsvLog:
    """An append-only CSV that is flushed after every row (an interrupted run keeps them)."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        new = not path.exists() or path.stat().st_size == 0
        if not new:  # a resumed run keeps the columns its file began with
            with path.open(newline="") as f:
                columns = next(csv.reader(f), None) or columns
        self.path, self.columns = path, columns
        self._file = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=columns, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict) -> None:
        try:
            self._writer.writerow({k: _fmt(row.get(k)) for k in self.columns})
            self._file.flush()
        except OSError as exc:  # name the file: a write error alone does not
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None

    def close(self) -> None:
        self._file.close()


class _NoLog:
    """Where rows go before :meth:`Trainer.run` opens the run's CSVs."""

    def write(self, row: dict) -> None:
        pass

    def close(self) -> None:
        pass


def _fmt(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    return value


class Trainer:
    """One run's state and its loop; ``train()`` is the entry point."""

    def __init__(self, cfg: TD3Config, out_dir: Path,
                 on_evaluation: Callable[[dict, Path | None], None] | None = None,
                 show_progress: bool = True,
                 stop_requested: Callable[[], bool] | None = None) -> None:
        self.cfg, self.out = cfg, out_dir
        self.on_evaluation = on_evaluation
        self.show_progress = show_progress
        self.stop_requested = stop_requested or (lambda: False)
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.env = make_env(cfg)
        self.eval_env = make_env(cfg)
        self.env.action_space.seed(cfg.seed)
        obs_dim = self.env.observation_space.shape[0]
        space = self.env.action_space
        self.agent = TD3Agent(cfg, obs_dim, space.shape[0], space.low, space.high, cfg.device)
        self.buffer = ReplayBuffer(self.agent.layout, cfg.buffer_size)
        self.stager = EpisodeStager(self.agent.layout)
        # The notebook rule's coin comes from the run's seeded generator (checkpointed).
        self.failure_replay = FailureReplay(cfg.failure_ratio, cfg.failure_rule, self.rng)
        self.window = self.agent.new_window()  # the training episode's recent (obs, action)
        self.eval_policy = self.agent.policy()
        self.step = 0
        self.episode = 0
        self.returns: list[float] = []
        self.best_eval = -math.inf
        self.wall_time = 0.0  # training + evaluation seconds, summed over resumed segments
        self._interval_seconds = 0.0
        self._last_fork_count = (0, 0)
        self._last_logged_step = -1
        self._last_row: dict = {}
        self._pending: list[dict] = []  # rows written, not yet handed to on_evaluation
        self._checkpoint_due = False  # a checkpoint step passed; it waits for the episode's end
        self._checkpoint_step = -1  # the step of the checkpoint in the run folder
        self.progress = self.episodes_log = _NoLog()

    # ---- the loop -----------------------------------------------------------------------
    def run(self, resume: bool) -> dict:
        self.out.mkdir(parents=True, exist_ok=True)
        resumed = resume and self._load_checkpoint()
        if not resumed:
            for name in ("progress.csv", "episodes.csv"):
                (self.out / name).unlink(missing_ok=True)
            (self.out / "config.json").write_text(self.cfg.to_json() + "\n")
        self.progress = _CsvLog(self.out / "progress.csv", PROGRESS_COLUMNS)
        self.episodes_log = _CsvLog(self.out / "episodes.csv", EPISODE_COLUMNS)
        bar = self._progress_bar()
        try:
            if not resumed:
                self._evaluate_and_log()
                self._at_episode_boundary()  # step 0: no episode is in progress yet
            while not self._finished():
                if self.stop_requested():  # here, between episodes: resumable exactly
                    self._preempt()
                self._run_episode(bar)
            if self._last_logged_step != self.step:
                self._evaluate_and_log()
            # The last checkpoint, with what came after the last one (and, if the last
            # evaluation fell on the last step and was handed on, that row again).
            self._checkpoint_and_report()
            checkpoint.save_torch(self.agent.actor.state_dict(), self.out / "actor.pt")
        finally:
            self.progress.close()
            self.episodes_log.close()
            if bar is not None:
                bar.close()
        return {"step": self.step, "episode": self.episode, "best_eval": self.best_eval,
                "final_eval": self._last_row["eval_return_mean"], "wall_time_s": self.wall_time}

    def run_steps(self, n: int) -> None:
        """``n`` more env steps of the loop as :meth:`run` takes them (acting, replay and
        updates; an episode still running at the last step is cut off like a run's last,
        and the next call starts a new one), or fewer if the run's budget ends first.
        Before :meth:`run` no rows are written: the benchmark times the loop this way."""
        stop_step = self.step + n
        while not self._finished(stop_step):
            self._run_episode(None, stop_step)

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()

    def _finished(self, stop_step: int | None = None) -> bool:
        cfg = self.cfg
        return ((cfg.steps is not None and self.step >= cfg.steps)
                or (stop_step is not None and self.step >= stop_step)
                or (cfg.episodes is not None and self.episode >= cfg.episodes)
                or self.reached_target())

    def reached_target(self) -> bool:
        """The mean raw return of the last ``target_window`` training episodes (a full
        window only) is at least ``target_return``."""
        cfg = self.cfg
        if cfg.target_return is None or len(self.returns) < cfg.target_window:
            return False
        return float(np.mean(self.returns[-cfg.target_window:])) >= cfg.target_return

    def _run_episode(self, bar, stop_step: int | None = None) -> None:
        cfg, agent = self.cfg, self.agent
        obs, _ = self.env.reset(seed=episode_seed(cfg.seed, TRAIN_STREAM, self.episode))
        agent.observe_bounds(obs)
        staged = cfg.failure_replay
        raw_return, length, fell = 0.0, 0, False
        self.window.reset()
        t0 = time.perf_counter()
        while True:
            if self.step < cfg.warmup:
                action = self.env.action_space.sample()
            else:
                action = agent.explore(obs, self.rng, self.window)
            next_obs, reward, terminated, truncated, _ = self.env.step(action)
            reward = float(reward)
            agent.observe_bounds(next_obs)
            raw_return += reward
            fell = terminated and reward == cfg.fall_reward
            stored_reward = shape_reward(reward, cfg.fall_reward) if cfg.reward_shaping else reward
            if staged:
                self.stager.add(obs, action, stored_reward, next_obs, terminated)
            else:
                self.buffer.add(obs, action, stored_reward, next_obs, terminated, length)
            self.window.push(obs, action)  # the history of next_obs ends with (obs, action)
            length += 1
            obs = next_obs
            self.step += 1
            if (cfg.update_schedule == "step" and self.step > cfg.warmup
                    and len(self.buffer) >= cfg.batch_size):
                self.update()
            if bar is not None and self.step % 200 == 0:
                bar.update(200 if cfg.steps else 0)
            if self.step % cfg.eval_every == 0:
                self._add_interval(time.perf_counter() - t0)
                self._evaluate_and_log()
                if not (terminated or truncated):  # else the episode's end reports it
                    self._report()
                t0 = time.perf_counter()
            if terminated or truncated:
                break
            if self._finished(stop_step):  # cut off by the budget: not an episode, not logged
                self._add_interval(time.perf_counter() - t0)
                self.stager.take()
                return
        self._end_episode(raw_return, length, fell, t0)
        if bar is not None and cfg.steps is None:
            bar.update(1)

    def _end_episode(self, raw_return: float, length: int, fell: bool, t0: float) -> None:
        """What enters replay, the episode schedule's updates, the weight, the episode's row;
        then a checkpoint that fell due during the episode."""
        cfg, agent = self.cfg, self.agent
        staged = cfg.failure_replay
        stored = True
        if staged:
            rows = self.stager.take()
            stored = self.failure_replay.admit(
                episode_failed(fell, raw_return, cfg.success_return), fell)
            if stored:
                self.buffer.add_rows(rows)
        if (cfg.update_schedule == "episode" and self.step >= cfg.warmup
                and len(self.buffer) >= cfg.batch_size):
            for _ in range(length if stored else EPISODE_UPDATES_IF_DISCARDED):
                self.update(critic_only=not stored)
        self.returns.append(raw_return)
        self.episode += 1
        agent.set_fork_weight_from_returns(self.returns)
        self.episodes_log.write({"episode": self.episode, "step": self.step,
                                 "return": raw_return, "length": length, "fell": fell,
                                 "stored": stored})
        self._add_interval(time.perf_counter() - t0)
        self._at_episode_boundary()

    def update(self, critic_only: bool = False) -> None:
        """One update of the agent on a replay batch (with memory, and its histories)."""
        if self.agent.uses_memory:
            self.agent.update(*self.buffer.sample_with_history(self.cfg.batch_size, self.cfg.history),
                              critic_only=critic_only)
        else:
            self.agent.update(self.buffer.sample(self.cfg.batch_size), critic_only=critic_only)

    def _add_interval(self, seconds: float) -> None:
        self._interval_seconds += seconds
        self.wall_time += seconds

    # ---- evaluation and logging -----------------------------------------------------------
    def _evaluate_and_log(self) -> None:
        """Evaluate, write the progress row and keep the best actor; on a checkpoint step the
        checkpoint falls due. The row is handed to ``on_evaluation`` by :meth:`_report` or
        with the checkpoint."""
        stats = self._finite_stats()  # first: a diverged actor's NaN actions make NaN states,
        mean, std = self._evaluate()  # which the evaluation's policy refuses
        row = self._progress_row(mean, std, stats)
        self.progress.write(row)
        self._last_row, self._last_logged_step = row, self.step
        if mean > self.best_eval:
            self.best_eval = mean
            checkpoint.save_torch(self.agent.actor.state_dict(), self.out / "best_actor.pt")
        self._pending.append(row)
        if self.step % self.cfg.checkpoint_every == 0:
            self._checkpoint_due = True

    def _evaluate(self) -> tuple[float, float]:
        """The policy's mean and std return over the evaluation episodes (timed as run time)."""
        t0 = time.perf_counter()
        result = evaluate_policy(self.eval_policy, self.eval_env, self.cfg.eval_episodes,
                                 self.cfg.seed)
        self.wall_time += time.perf_counter() - t0
        return result

    def _finite_stats(self) -> dict[str, float]:
        """The agent's latest losses and gauges; DivergenceError if one is NaN or infinite."""
        cfg, agent = self.cfg, self.agent
        stats = agent.stats.as_floats()
        for name, value in stats.items():
            if not math.isfinite(value) and agent.stats.recorded(name):
                raise DivergenceError(
                    f"{name} became {value} at step {self.step} ({cfg.variant} on {cfg.env}, "
                    f"seed {cfg.seed}); lower lr or check the reward scale")
        return stats

    def _progress_row(self, mean: float, std: float, stats: dict[str, float]) -> dict:
        """This evaluation's progress row; starts the next interval's counts (FORK's share
        of actor updates, steps per second)."""
        cfg, agent = self.cfg, self.agent
        actor_updates = agent.actor_updates - self._last_fork_count[0]
        fork_updates = agent.fork_actor_updates - self._last_fork_count[1]
        self._last_fork_count = (agent.actor_updates, agent.fork_actor_updates)
        steps_done = self.step - max(self._last_logged_step, 0)
        row = {
            "step": self.step, "episode": self.episode, "eval_return_mean": mean,
            "eval_return_std": std,
            "train_return_mean_100": float(np.mean(self.returns[-100:])) if self.returns else math.nan,
            **stats,
            "fork_weight": agent.fork_weight if cfg.fork else math.nan,
            "fork_active_frac": (fork_updates / actor_updates) if (cfg.fork and actor_updates) else math.nan,
            "replay_size": len(self.buffer),
            "episodes_discarded": self.failure_replay.successes_dropped,
            "steps_per_sec": steps_done / self._interval_seconds if self._interval_seconds > 0 else math.nan,
            "wall_time_s": self.wall_time,
        }
        self._interval_seconds = 0.0
        return row

    def _report(self) -> None:
        """Hand the rows written so far to ``on_evaluation``, unless a checkpoint is due:
        then they wait for it, so that every row reaches it in order."""
        if self._checkpoint_due:
            return
        rows, self._pending = self._pending, []
        for row in rows:
            self._hand_on(row, None)

    def _at_episode_boundary(self) -> None:
        """No episode in progress: the checkpoint if one is due, else the rows alone."""
        if self._checkpoint_due:
            self._checkpoint_and_report()
        else:
            self._report()

    def _checkpoint_and_report(self) -> None:
        """Write the checkpoint, then hand on the rows that waited, the last with it (with
        none waiting, the last row again: the caller of ``on_evaluation`` gets the
        checkpoint)."""
        self._save_checkpoint()
        rows, self._pending = self._pending or [self._last_row], []
        self._checkpoint_due = False
        for row in rows[:-1]:
            self._hand_on(row, None)
        self._hand_on(rows[-1], self.out / "checkpoint")

    def _hand_on(self, row: dict, checkpoint_dir: Path | None) -> None:
        if self.on_evaluation is not None:
            self.on_evaluation(row, checkpoint_dir)

    def _preempt(self) -> None:
        """A stop was asked for: a checkpoint here, between two episodes (unless the last
        one is already here), then :class:`Preempted`."""
        if self._checkpoint_step != self.step or self._pending:
            self._checkpoint_and_report()
        raise Preempted(self.step)

    def _progress_bar(self):
        if not self.show_progress:
            return None
        from tqdm import tqdm

        total = self.cfg.steps if self.cfg.steps else self.cfg.episodes
        return tqdm(total=total, initial=self.step if self.cfg.steps else self.episode,
                    unit="step" if self.cfg.steps else "ep", dynamic_ncols=True,
                    desc=f"{self.cfg.variant} {self.cfg.env} s{self.cfg.seed}")

    # ---- checkpoints (written and read by algos.checkpoint) ---------------------------------
    def _save_checkpoint(self) -> None:
        checkpoint.save(self.out, self.agent, self.buffer, self.state_dict())
        self._checkpoint_step = self.step

    def _load_checkpoint(self) -> bool:
        last_row = checkpoint.load(self.out, self.cfg, self.agent, self.buffer,
                                   self.load_state_dict)
        if last_row is None:
            return False
        self._last_row, self._checkpoint_step = last_row, self.step
        return True

    def state_dict(self) -> dict:
        """The loop's counters and generators (the checkpoint's ``state.json``)."""
        return {
            "step": self.step, "episode": self.episode, "returns": self.returns,
            "best_eval": self.best_eval, "wall_time": self.wall_time,
            "last_logged_step": self._last_logged_step, "last_fork_count": self._last_fork_count,
            "failure_replay": self.failure_replay.state_dict(),
            "numpy_rng": self.rng.bit_generator.state,
            "action_space_rng": self.env.action_space.np_random.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        self.step, self.episode = state["step"], state["episode"]
        self.returns, self.best_eval = state["returns"], state["best_eval"]
        self.wall_time = state["wall_time"]
        self._last_logged_step = state["last_logged_step"]
        self._last_fork_count = tuple(state["last_fork_count"])
        self.failure_replay.load_state_dict(state["failure_replay"])
        self.rng.bit_generator.state = state["numpy_rng"]
        self.env.action_space.np_random.bit_generator.state = state["action_space_rng"]


def train(cfg: TD3Config, out_dir: str | Path, *, resume: bool = False,
          on_evaluation: Callable[[dict, Path | None], None] | None = None,
          show_progress: bool = True, stop_requested: Callable[[], bool] | None = None) -> dict:
    """Run one training run of ``cfg`` into ``out_dir`` (see the module docstring).

    ``on_evaluation(row, checkpoint_dir)`` is called with each evaluation row once it is
    written (and, while a checkpoint is due, once that is); ``checkpoint_dir`` is
    ``out_dir/checkpoint`` when a checkpoint was written with it. ``stop_requested()``,
    asked between episodes: True ends the run there (:class:`~algos.preemption.Preempted`).
    """
    trainer = Trainer(cfg, Path(out_dir), on_evaluation, show_progress, stop_requested)
    try:
        return trainer.run(resume)
    except KeyboardInterrupt:
        raise Interrupted(trainer.step) from None
    finally:
        trainer.close()
