"""A trained actor as a policy: load it, act, and save it as one self-describing file.

```python
from algos import Policy
policy = Policy.load("reports/walker/actor_seed0.pt")
action, _ = policy.predict(obs, deterministic=True)   # as Stable-Baselines3's; or policy(obs)
```

A policy file is a plain dict that ``torch.load(path, weights_only=True)`` reads: the
actor's weights, the run's settings (``config``, every ``TD3Config`` field, so the actor
can be rebuilt), the observation and action sizes and the action bounds::

    {"format": "walkbench-policy", "version": 1, "config": {...}, "obs_dim": 24,
     "act_dim": 4, "action_low": [...], "action_high": [...], "state_dict": {...}}

A policy with memory (the LSTM variants) keeps the episode's recent (observation, action)
pairs itself: call ``reset()`` at every episode start.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from algos.cli import os_error_text, write_atomically
from algos.config import TD3Config
from algos.memory import HistoryWindow
from algos.networks import Actor, build_actor
from algos.rollout import make_env

FORMAT = "walkbench-policy"
VERSION = 1
RUN_ACTORS = {"best": "best_actor.pt", "final": "actor.pt"}  # a run folder's actor files


class PolicyFileError(ValueError):
    """A file or folder that holds no loadable policy; the message is one line."""


class Policy:
    """pi(s) of a trained actor (pi(s, h) with memory, h kept by the policy itself).

    ``predict(obs)`` returns ``(action, None)`` as Stable-Baselines3's ``predict`` does,
    for one observation of shape ``(obs_dim,)`` or a batch ``(n, obs_dim)``; calling the
    policy returns the action alone. Build one with :meth:`load` (a policy file or a run
    folder) or :meth:`of_agent` (a training agent's live actor)."""

    def __init__(self, actor: Actor, config: dict[str, Any], obs_dim: int, act_dim: int,
                 action_low, action_high, device: str | torch.device = "cpu") -> None:
        self.actor = actor
        self.config = dict(config)
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.action_low = np.asarray(action_low, dtype=np.float32)
        self.action_high = np.asarray(action_high, dtype=np.float32)
        self.device = torch.device(device)
        self.uses_memory = actor.uses_memory
        history = int(self.config["history"]) if self.uses_memory else 0
        self.window = HistoryWindow(self.obs_dim, self.act_dim, history)

    # ---- building ---------------------------------------------------------------------------
    @classmethod
    def of_agent(cls, agent) -> Policy:
        """The policy of a ``TD3Agent``; it shares the agent's actor, so it acts with the
        weights as they are at each call (what evaluation during training runs)."""
        lay = agent.layout
        return cls(agent.actor, agent.cfg.to_dict(), lay.obs_dim, lay.act_dim,
                   agent.action_low.cpu().numpy(), agent.action_high.cpu().numpy(),
                   agent.device)

    @classmethod
    def load(cls, path: str | Path, device: str | torch.device = "cpu",
             which: str = "best") -> Policy:
        """A policy from a policy file, or from a run folder of ``algos.train`` (its
        ``best_actor.pt``, or with ``which="final"`` its ``actor.pt``, with its
        ``config.json``). Raises :class:`PolicyFileError` (one line) if there is none."""
        path = Path(path)
        if path.is_dir():
            return cls._from_run_folder(path, device, which)
        if not path.is_file():
            raise PolicyFileError(f"no policy file {path}")
        blob = _read(path)
        if isinstance(blob, dict) and blob.get("format") == FORMAT:
            return cls._from_blob(blob, path, device)
        if not _is_weights(blob):
            raise PolicyFileError(f"{path} is not a policy file: it holds a "
                                  f"{type(blob).__name__}, not a policy file's dict nor an "
                                  "actor's weights")
        if (path.parent / "config.json").is_file() and path.name in RUN_ACTORS.values():
            return cls._from_run_folder(path.parent, device,
                                        "final" if path.name == "actor.pt" else "best")
        raise PolicyFileError(
            f"{path} holds an actor's weights only, without the settings to rebuild it; "
            "load its run folder, or write a policy file with "
            "python -m algos.evaluate RUN_FOLDER --export-actor FILE")

    @classmethod
    def _from_blob(cls, blob: dict, path: Path, device) -> Policy:
        version = blob.get("version")
        if version != VERSION:
            raise PolicyFileError(f"{path} is a policy file of version {version!r}; "
                                  f"this code reads version {VERSION}")
        try:
            config, obs_dim, act_dim = blob["config"], int(blob["obs_dim"]), int(blob["act_dim"])
            actor = build_actor(TD3Config.from_dict(config), obs_dim, act_dim, blob["action_low"],
                                blob["action_high"])
            actor.load_state_dict(blob["state_dict"])
        except (KeyError, RuntimeError, TypeError, ValueError) as exc:
            raise PolicyFileError(f"{path} is not a complete policy file: "
                                  f"{str(exc).splitlines()[0]}") from None
        actor.eval()
        return cls(actor.to(device), config, obs_dim, act_dim, blob["action_low"],
                   blob["action_high"], device)

    @classmethod
    def _from_run_folder(cls, run_dir: Path, device, which: str) -> Policy:
        if which not in RUN_ACTORS:
            raise PolicyFileError(f"unknown actor {which!r}; valid: {', '.join(RUN_ACTORS)}")
        if not (run_dir / "config.json").is_file():
            raise PolicyFileError(f"{run_dir} is not a run folder (no config.json)")
        weights = run_dir / RUN_ACTORS[which]
        if not weights.is_file():
            raise PolicyFileError(f"no {weights.name} in {run_dir}; a run folder holds "
                                  f"{' and '.join(RUN_ACTORS.values())} once it has evaluated")
        try:
            cfg = TD3Config.from_dict(json.loads((run_dir / "config.json").read_text()))
        except (OSError, ValueError, TypeError) as exc:
            reason = os_error_text(exc) if isinstance(exc, OSError) else str(exc).splitlines()[0]
            raise PolicyFileError(f"cannot read {run_dir / 'config.json'}: {reason}") from None
        env = make_env(cfg)
        try:
            space = env.action_space
            obs_dim, act_dim = env.observation_space.shape[0], space.shape[0]
            low, high = space.low, space.high
        finally:
            env.close()
        blob = {"format": FORMAT, "version": VERSION, "config": cfg.to_dict(),
                "obs_dim": obs_dim, "act_dim": act_dim, "action_low": low.tolist(),
                "action_high": high.tolist(), "state_dict": _read(weights)}
        return cls._from_blob(blob, weights, device)

    # ---- saving -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The policy file's content (plain types and CPU tensors only)."""
        return {
            "format": FORMAT, "version": VERSION, "config": dict(self.config),
            "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "action_low": [float(x) for x in self.action_low],
            "action_high": [float(x) for x in self.action_high],
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.actor.state_dict().items()},
        }

    def save(self, path: str | Path) -> None:
        """Write the policy file (see the module docstring)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:  # a failed write is an OSError, not torch's RuntimeError
                torch.save(self.to_dict(), f)

        write_atomically(path, write)  # never a half-written policy file

    # ---- acting -----------------------------------------------------------------------------
    @property
    def env_id(self) -> str:
        """The Gymnasium id the policy was trained on."""
        return str(self.config["env"])

    def reset(self) -> None:
        """Forget the episode's history; call it at every episode start."""
        self.window.reset()

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """``(action, None)``, the call of Stable-Baselines3's ``predict``: the action pi(s)
        (float32, in the action box) for one observation of shape ``(obs_dim,)``, or one
        per row of a batch ``(n, obs_dim)``; the second item is SB3's recurrent state, which
        this policy keeps itself (None).

        Deterministic is the only mode: a TD3 actor is a deterministic policy, and the
        exploration noise of training is not part of it, so ``deterministic=False`` is
        refused (a ValueError) rather than quietly answered with the deterministic action.
        ``state`` must be None. With memory (the LSTM variants) the policy reads, then
        extends, the episode's own history: it takes one observation at a time, and
        ``episode_start`` (SB3's flag, true at an episode's first observation) resets the
        history as :meth:`reset` does."""
        if deterministic is not True:
            raise ValueError(f"predict is deterministic only (deterministic=True): a TD3 "
                             f"actor has no stochastic mode, got deterministic={deterministic!r}")
        if state is not None:
            raise ValueError("predict keeps the policy's recurrent state itself; pass state=None "
                             "(and episode_start=True at an episode's first observation)")
        obs = _finite(observation)
        if obs.shape == (self.obs_dim,):
            if self.uses_memory and episode_start is not None and np.any(episode_start):
                self.reset()
            return self.act(obs), None
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim or len(obs) == 0:
            raise ValueError(f"predict takes an observation of shape ({self.obs_dim},) or a "
                             f"batch of shape (n, {self.obs_dim}), got shape {obs.shape}")
        if self.uses_memory:
            raise ValueError("a memory policy keeps one episode's history: predict one "
                             f"observation of shape ({self.obs_dim},) at a time, got a batch "
                             f"of {len(obs)}")
        with torch.inference_mode():
            actions = self.actor(torch.from_numpy(obs).to(self.device), None)
        return actions.cpu().numpy(), None

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action pi(s) for one observation of shape ``(obs_dim,)``; with memory it
        reads, then extends, the episode's history. ``policy(obs)`` is the same."""
        obs = _finite(obs)  # before the history: a NaN in it would stay until reset()
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"act takes one observation of shape ({self.obs_dim},), "
                             f"got shape {obs.shape}")
        x = torch.from_numpy(obs).to(self.device).unsqueeze(0)
        memory = self.window.as_history(self.device) if self.uses_memory else None
        action = self.actor(x, memory)[0].cpu().numpy()
        self.window.push(obs, action)
        return action

    __call__ = act


def _finite(observation) -> np.ndarray:
    """The observation as float32, refused (ValueError) when a value is NaN or infinite: the
    actor would answer with NaN actions, and a memory policy would keep the NaN in its
    history until reset()."""
    obs = np.asarray(observation, dtype=np.float32)
    if not np.isfinite(obs).all():
        bad = obs[~np.isfinite(obs)]
        raise ValueError(f"the observation is not finite ({bad.size} of its {obs.size} values "
                         f"are NaN or inf, e.g. {bad.flat[0]}); a policy acts on finite "
                         "observations only")
    return obs


def _is_weights(blob) -> bool:
    """Whether ``blob`` is a state dict: names of tensors."""
    return isinstance(blob, dict) and bool(blob) and all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in blob.items())


def _read(path: Path):
    """``torch.load(weights_only=True)`` with a one-line error for a damaged file, or for one
    that is no file of torch's at all (text, a CSV: torch's unpickler then fails in any of
    several ways)."""
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except (RuntimeError, EOFError, OSError, ValueError, KeyError, IndexError, TypeError,
            AttributeError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        first = str(exc).splitlines()[0] if str(exc) else ""
        reason = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
        raise PolicyFileError(f"cannot read {path}: it is not a policy file nor an actor's "
                              f"weights written by torch.save ({reason[:120]})") from None
