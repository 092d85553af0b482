"""What enters the replay buffer: storage, reward shaping, and failure replay.

Storage is one preallocated float32 matrix, one row per transition laid out as
``[s | a | s' | r | not_done]``. A batch is a single ``index_select`` with one random
index draw, and the leading columns already are the concatenated network inputs:
``row[:, :obs+act]`` is (s, a) for Q and F, ``row[:, :2*obs+act]`` is (s, a, s') for R.

Beside each row the buffer keeps its step within its episode, so that memory agents can
sample the history of every transition (:meth:`ReplayBuffer.sample_with_history`): the
rows of one episode are always stored one after another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from algos.memory import History

SHAPED_FALL_REWARD = -5.0
SHAPING_SCALE = 5.0


def shape_reward(reward: float, fall_reward: float = -100.0) -> float:
    """The study's reward shaping (from the FORK authors' Hardcore notebook): the fall
    penalty -100 is stored as -5, every other reward as 5r. Logged returns stay raw."""
    return SHAPED_FALL_REWARD if reward == fall_reward else SHAPING_SCALE * reward


@dataclass(frozen=True)
class Layout:
    """Column slices of a transition row."""

    obs_dim: int
    act_dim: int

    @property
    def width(self) -> int:
        return 2 * self.obs_dim + self.act_dim + 2

    @property
    def obs(self) -> slice:
        return slice(0, self.obs_dim)

    @property
    def action(self) -> slice:
        return slice(self.obs_dim, self.obs_dim + self.act_dim)

    @property
    def obs_action(self) -> slice:
        return slice(0, self.obs_dim + self.act_dim)

    @property
    def next_obs(self) -> slice:
        start = self.obs_dim + self.act_dim
        return slice(start, start + self.obs_dim)

    @property
    def obs_action_next_obs(self) -> slice:
        return slice(0, 2 * self.obs_dim + self.act_dim)

    @property
    def reward(self) -> slice:
        w = self.width
        return slice(w - 2, w - 1)

    @property
    def not_done(self) -> slice:
        w = self.width
        return slice(w - 1, w)


def transition_row(layout: Layout, obs: np.ndarray, action: np.ndarray, reward: float,
                   next_obs: np.ndarray, terminated: bool) -> np.ndarray:
    row = np.empty(layout.width, dtype=np.float32)
    row[layout.obs] = obs
    row[layout.action] = action
    row[layout.next_obs] = next_obs
    row[layout.reward] = reward
    row[layout.not_done] = 0.0 if terminated else 1.0
    return row


class ReplayBuffer:
    """A ring buffer of transition rows (oldest overwritten first once full)."""

    def __init__(self, layout: Layout, capacity: int) -> None:
        self.layout = layout
        self.capacity = capacity
        self.rows = torch.zeros((capacity, layout.width), dtype=torch.float32)
        self._rows_np = self.rows.numpy()  # shares memory: numpy writes are cheap per step
        self.episode_step = torch.zeros(capacity, dtype=torch.int64)  # t of each row's s_t
        self._episode_step_np = self.episode_step.numpy()
        self.position = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
            terminated: bool, episode_step: int = 0) -> None:
        """One transition; ``episode_step`` is t of its s_t (0 at the episode's start)."""
        self._rows_np[self.position] = transition_row(self.layout, obs, action, reward,
                                                      next_obs, terminated)
        self._episode_step_np[self.position] = episode_step
        self._advance(1)

    def add_rows(self, rows: np.ndarray) -> None:
        """Append a whole episode's rows, from its first step, in at most two copies."""
        n = len(rows)
        steps = np.arange(n, dtype=np.int64)
        if n >= self.capacity:
            rows, steps, n = rows[-self.capacity:], steps[-self.capacity:], self.capacity
        first = min(n, self.capacity - self.position)
        self._rows_np[self.position:self.position + first] = rows[:first]
        self._rows_np[:n - first] = rows[first:]
        self._episode_step_np[self.position:self.position + first] = steps[:first]
        self._episode_step_np[:n - first] = steps[first:]
        self._advance(n)

    def _advance(self, n: int) -> None:
        self.position = (self.position + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """A (batch_size, width) batch drawn uniformly with replacement, as in TD3."""
        index = torch.randint(0, self.size, (batch_size,), generator=generator)
        return self.rows.index_select(0, index)

    def sample_with_history(self, batch_size: int, length: int,
                            generator: torch.Generator | None = None
                            ) -> tuple[torch.Tensor, History, History]:
        """A batch as :meth:`sample`, with the history of each row's s_t and of its s_{t+1}.

        Row i holds step t of its episode. The history of s_t is rows i-n .. i-1 with
        n = min(length, t, rows older than i still stored), so it never reaches into another
        episode or into rows the ring has overwritten; that of s_{t+1} is rows i-n'+1 .. i,
        with n' = min(length, t + 1, ...), i.e. it ends with (s_t, a_t) itself."""
        index = torch.randint(0, self.size, (batch_size,), generator=generator)
        rows = self.rows.index_select(0, index)
        oldest = self.position if self.size == self.capacity else 0
        older = (index - oldest) % self.capacity  # rows before i that are still stored
        t = self.episode_step.index_select(0, index)
        n_now = torch.minimum(torch.clamp(t, max=length), older)
        n_next = torch.minimum(torch.clamp(t + 1, max=length), older + 1)
        return (rows, self._window(index - n_now, n_now, length),
                self._window(index + 1 - n_next, n_next, length))

    def _window(self, start: torch.Tensor, n: torch.Tensor, length: int) -> History:
        """Left-aligned, zero-padded windows of ``n`` rows' (s, a) from row ``start``."""
        offsets = torch.arange(length).unsqueeze(0)
        index = (start.unsqueeze(1) + offsets) % self.capacity  # (B, L)
        steps = self.rows[:, self.layout.obs_action][index]  # (B, L, obs+act)
        steps = steps * (offsets < n.unsqueeze(1)).unsqueeze(2)
        return History(steps, n)

    def state_dict(self) -> dict:
        return {"rows": self.rows[: self.size].clone(), "position": self.position,
                "size": self.size, "episode_step": self.episode_step[: self.size].clone()}

    def load_state_dict(self, state: dict) -> None:
        size = int(state["size"])
        self.rows[:size] = state["rows"]
        if "episode_step" in state:  # absent from checkpoints made before memory agents
            self.episode_step[:size] = state["episode_step"]
        self.position, self.size = int(state["position"]), size


class EpisodeStager:
    """Holds the current episode's transitions until the episode ends (failure replay
    decides whether they enter the buffer only once the episode's outcome is known)."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._rows: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
            terminated: bool) -> None:
        self._rows.append(transition_row(self.layout, obs, action, reward, next_obs, terminated))

    def take(self) -> np.ndarray:
        """The staged rows as one array; the stager is empty afterwards."""
        rows = np.stack(self._rows) if self._rows else np.empty((0, self.layout.width),
                                                                   dtype=np.float32)
        self._rows = []
        return rows


# The FORK authors' Hardcore notebook (honghaow/FORK,
# BipedalWalkerHardcore/TD3_FORK_BipedalWalkerHardcore_Colab.ipynb, training cell):
#     if reward == -100: ... expcount += 1                      # every fall earns a credit
#     if done:
#         if add_reward == -1 or episodic_reward < 250:          # failed: always stored
#             ...
#         elif expcount > 0 and np.random.rand() > 0.5:          # success: a coin flip
#             expcount -= 10                                     # while credits remain
#             ...
NOTEBOOK_SUCCESS_COST = 10
NOTEBOOK_COIN_THRESHOLD = 0.5  # stored when the uniform draw is above it: p = 1/2


class FailureReplay:
    """Which finished episodes enter the replay buffer (the study's failure replay).

    An episode *fails* if the walker fell (a terminal reward equal to the fall penalty,
    -100 in BipedalWalker) or if its raw return is below ``success_return`` (250); every
    other episode *succeeds*. A failed episode always enters. Two rules decide on a success:

    ``bank`` (the default; the study's "5:1"):
      every failed episode, fallen or not, earns one credit; a success enters only if at
      least ``ratio`` credits are available and then spends ``ratio`` of them. No coin:
      credits never go negative, and at every point ``successes_kept <= failures_kept //
      ratio``. Nothing is dropped until successes outrun the failures.

    ``notebook`` (the FORK authors' Hardcore notebook, quoted above):
      only a fall earns a credit (a low-return episode without a fall enters but earns
      nothing); a success enters while credits remain (> 0) on a coin flip, p = 1/2,
      drawn from ``rng``, and then costs 10 credits, so the balance can go negative and
      must be earned back by falls. The coin is drawn only while credits remain, as the
      notebook's ``and`` does. ``ratio`` plays no part.

    ``successes_dropped`` counts the discarded episodes (only successes are ever dropped).
    """

    COUNTERS = ("credits", "failures_kept", "successes_kept", "successes_dropped")

    def __init__(self, ratio: int = 5, rule: str = "bank",
                 rng: np.random.Generator | None = None) -> None:
        if rule not in ("bank", "notebook"):
            raise ValueError(f"unknown failure rule {rule!r}; valid: bank, notebook")
        if rule == "notebook" and rng is None:
            raise ValueError("the notebook rule needs the run's seeded generator for its coin")
        self.ratio, self.rule, self.rng = ratio, rule, rng
        self.credits = 0
        self.failures_kept = 0
        self.successes_kept = 0
        self.successes_dropped = 0

    def admit(self, failed: bool, fell: bool = False) -> bool:
        """Whether the finished episode enters replay; ``fell`` matters to the notebook rule."""
        if self.rule == "notebook":
            return self._admit_notebook(failed, fell)
        if failed:
            self.credits += 1
            self.failures_kept += 1
            return True
        if self.credits >= self.ratio:
            self.credits -= self.ratio
            self.successes_kept += 1
            return True
        self.successes_dropped += 1
        return False

    def _admit_notebook(self, failed: bool, fell: bool) -> bool:
        if fell:
            self.credits += 1
        if failed:
            self.failures_kept += 1
            return True
        if self.credits > 0 and self.rng.random() > NOTEBOOK_COIN_THRESHOLD:
            self.credits -= NOTEBOOK_SUCCESS_COST
            self.successes_kept += 1
            return True
        self.successes_dropped += 1
        return False

    def state_dict(self) -> dict:
        """The counters (the coin's generator is the run's, checkpointed with the run)."""
        return {k: getattr(self, k) for k in self.COUNTERS}

    def load_state_dict(self, state: dict) -> None:
        for key in self.COUNTERS:
            setattr(self, key, int(state[key]))


def episode_failed(fell: bool, raw_return: float, success_return: float = 250.0) -> bool:
    return fell or raw_return < success_return
