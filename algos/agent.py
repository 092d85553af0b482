"""The TD3 family's agent: acting, and one update that sums the enabled loss terms.

One code path for every variant: FORK and BC each add their term (``algos.losses``) when
their flag is on and nothing when it is off. With memory (LSTM-TD3) the actor and critics
also read a history (``algos.memory``); every call passes it, ``None`` without memory.

This is the fast path: its speed comes from ``algos.fast_update`` (fused Adam, one optimizer
step for the critics and FORK's models, no weight gradients for the critic in the actor step,
stacked calls). ``algos.reference`` is the same update written as the papers' reference code
reads; the tests check that both agree.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from algos import components, losses
from algos.config import TD3Config
from algos.fast_update import NoWeightGrad, fused_adam, in_one_call, minimise, parameters_of
from algos.memory import History, HistoryWindow
from algos.networks import MLP, build_actor, init_weights, make_mlp, memory_branch
from algos.policy import Policy
from algos.replay import Layout

LOGGED_COLUMNS = components.logged_columns()


@dataclass
class UpdateStats:
    """The last update's losses, kept as tensors so the hot path never syncs for logging.

    The actor's terms are logged apart, each before its weight or lambda: ``td3_term``
    -mean Q1(s, pi(s)), ``fork_term`` eq. 8's look-ahead (None when FORK's terms did not
    apply in the last actor step), and ``declared``, each declared component's logged
    columns (``algos.components``: ``bc_term`` ||pi(s) - a||^2, ``bc_lambda``, ...)."""

    critic_loss: torch.Tensor | None = None
    actor_loss: torch.Tensor | None = None
    system_loss: torch.Tensor | None = None
    reward_loss: torch.Tensor | None = None
    td3_term: torch.Tensor | None = None
    fork_term: torch.Tensor | None = None
    declared: dict[str, torch.Tensor] = field(default_factory=dict)

    def record_actor_step(self, terms: losses.ActorTerms, loss: torch.Tensor) -> None:
        self.actor_loss, self.td3_term = loss.detach(), terms.td3.detach()
        self.fork_term = None if terms.fork is None else terms.fork.detach()
        for value in terms.declared.values():
            self.declared.update(value.logged)

    def recorded(self, name: str) -> bool:
        """Whether ``name`` holds a value of this run (not just a column it never fills)."""
        value = self.declared.get(name) if name in LOGGED_COLUMNS else getattr(self, name)
        return value is not None

    def as_floats(self) -> dict[str, float]:
        """Every logged value by its progress column; NaN where none was recorded."""
        values = {k: v for k, v in vars(self).items() if k != "declared"}
        values.update({c: self.declared.get(c) for c in LOGGED_COLUMNS})
        return {k: (float("nan") if v is None else float(v)) for k, v in values.items()}


class TD3Agent:
    """Actor, twin critics, their targets and (with FORK) the system and reward networks."""

    def __init__(self, cfg: TD3Config, obs_dim: int, act_dim: int, action_low: np.ndarray,
                 action_high: np.ndarray, device: str | torch.device = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self.layout = Layout(obs_dim, act_dim)
        dev = self.device
        low = torch.as_tensor(action_low, dtype=torch.float32, device=dev)
        high = torch.as_tensor(action_high, dtype=torch.float32, device=dev)
        self.action_low, self.action_high = low, high
        half_range = (high - low) / 2
        # Noise scales are relative to the action half-range (1 for BipedalWalker), as in the
        # TD3 and FORK reference code (policy_noise * max_action).
        self.policy_noise = cfg.policy_noise * half_range
        self.noise_clip = cfg.noise_clip * half_range
        self._action_low_np = np.asarray(action_low, dtype=np.float32)
        self._action_high_np = np.asarray(action_high, dtype=np.float32)
        self.exploration_std = cfg.exploration_noise * (self._action_high_np - self._action_low_np) / 2

        memory = memory_branch(cfg, obs_dim, act_dim)
        self.uses_memory = memory is not None
        self.actor = build_actor(cfg, obs_dim, act_dim, action_low, action_high).to(dev)
        self.q1 = make_mlp(obs_dim + act_dim, cfg.hidden, 1, memory).to(dev)
        self.q2 = make_mlp(obs_dim + act_dim, cfg.hidden, 1, memory).to(dev)
        nets = [self.actor, self.q1, self.q2]
        if cfg.fork:
            self.system_model = MLP(obs_dim + act_dim, cfg.system_hidden, obs_dim).to(dev)
            self.reward_model = MLP(2 * obs_dim + act_dim, cfg.reward_hidden, 1).to(dev)
            nets += [self.system_model, self.reward_model]
        for net in nets:
            init_weights(net, cfg.init)
        self.actor_target = copy.deepcopy(self.actor)
        self.q1_target = copy.deepcopy(self.q1)
        self.q2_target = copy.deepcopy(self.q2)
        for net in (self.actor_target, self.q1_target, self.q2_target):
            net.requires_grad_(False)

        # The critics and FORK's models are fitted on the same batch every update, each on
        # its own loss, by one optimizer (see algos.fast_update.minimise).
        self.actor_opt = fused_adam(self.actor.parameters(), cfg.lr, dev)
        fork_models = (self.system_model, self.reward_model) if cfg.fork else ()
        self.model_opt = fused_adam(parameters_of(self.q1, self.q2, *fork_models), cfg.lr, dev)
        # Polyak pairs: the targets of (critics, actor), and of the critics alone.
        self._online_params = parameters_of(self.q1, self.q2, self.actor)
        self._target_params = parameters_of(self.q1_target, self.q2_target, self.actor_target)
        self._critic_params = parameters_of(self.q1, self.q2)
        self._critic_target_params = parameters_of(self.q1_target, self.q2_target)
        self._frozen_in_actor_step = NoWeightGrad(self.q1, *fork_models)

        # FORK clips predicted states to the observation bounds seen so far (per dimension).
        self.obs_low = torch.full((obs_dim,), float("inf"), device=dev)
        self.obs_high = torch.full((obs_dim,), float("-inf"), device=dev)
        self._obs_low_np = np.full(obs_dim, np.inf, dtype=np.float32)
        self._obs_high_np = np.full(obs_dim, -np.inf, dtype=np.float32)

        self.fork_weight = cfg.fork_weight
        self.updates = 0
        self.actor_updates = 0
        self.fork_actor_updates = 0
        self.stats = UpdateStats()

    # ---- acting -------------------------------------------------------------------------
    @torch.inference_mode()
    def act(self, obs: np.ndarray, window: HistoryWindow | None = None) -> np.ndarray:
        """The deterministic policy pi(s) (with memory, pi(s, h) of the episode's window)."""
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32)).to(self.device).unsqueeze(0)
        memory = window.as_history(self.device) if self.uses_memory else None
        return self.actor(x, memory)[0].cpu().numpy()

    def explore(self, obs: np.ndarray, rng: np.random.Generator,
                window: HistoryWindow | None = None) -> np.ndarray:
        """pi(s) + N(0, 0.1 x half-range), clipped to the action box."""
        action = self.act(obs, window) + rng.normal(0.0, self.exploration_std)
        return np.clip(action, self._action_low_np, self._action_high_np)

    def new_window(self) -> HistoryWindow:
        """An empty history of this agent's length (0 without memory)."""
        lay = self.layout
        return HistoryWindow(lay.obs_dim, lay.act_dim, self.cfg.history if self.uses_memory else 0)

    def policy(self) -> Policy:
        """The deterministic policy, sharing this agent's actor and keeping its own episode
        history (``reset()`` at each episode start): what evaluation runs."""
        return Policy.of_agent(self)

    def observe_bounds(self, obs: np.ndarray) -> None:
        np.minimum(self._obs_low_np, obs, out=self._obs_low_np)
        np.maximum(self._obs_high_np, obs, out=self._obs_high_np)

    def _sync_bounds(self) -> None:
        self.obs_low.copy_(torch.from_numpy(self._obs_low_np))
        self.obs_high.copy_(torch.from_numpy(self._obs_high_np))

    def predict_next_obs(self, obs_action: torch.Tensor) -> torch.Tensor:
        """s~' = F(s, a), clipped to the observation bounds seen so far."""
        return self.system_model(obs_action).clamp(self.obs_low, self.obs_high)

    # ---- learning -----------------------------------------------------------------------
    def update(self, batch: torch.Tensor, memory: History | None = None,
               next_memory: History | None = None, critic_only: bool = False) -> None:
        """One TD3 update on a replay batch of rows ``[s | a | s' | r | not_done]``:
        the critics every call, FORK's models every call, the actor and the targets every
        ``policy_delay`` calls (delayed policy updates). A memory agent also takes the
        histories of s and of s' (``ReplayBuffer.sample_with_history``).

        ``critic_only``: the critics, FORK's models and, on the delayed calls, the critics'
        targets, but neither the actor nor its target (the FORK authors' Hardcore notebook
        after an episode it did not store). The call still counts towards the delay."""
        batch, memory, next_memory = self._on_device(batch, memory, next_memory)
        cfg, lay = self.cfg, self.layout
        self.updates += 1
        obs, action, next_obs = batch[:, lay.obs], batch[:, lay.action], batch[:, lay.next_obs]
        reward, not_done, obs_action = batch[:, lay.reward], batch[:, lay.not_done], batch[:, lay.obs_action]

        # The critics regress onto the clipped double-Q target of eq. 2, with target policy
        # smoothing a' = clip(pi'(s') + clip(eps, -c, c)).
        with torch.no_grad():
            noise = torch.randn_like(action) * self.policy_noise
            next_action = losses.smoothed_target_action(
                self.actor_target(next_obs, next_memory), noise, self.noise_clip,
                self.action_low, self.action_high)
            next_sa = torch.cat([next_obs, next_action], 1)
            target = losses.clipped_double_q_target(
                reward, not_done, self.q1_target(next_sa, next_memory),
                self.q2_target(next_sa, next_memory), cfg.gamma)
        critic_loss = losses.critic_loss(self.q1(obs_action, memory), self.q2(obs_action, memory),
                                         target)
        self.stats.critic_loss = critic_loss.detach()
        # FORK's system and reward networks learn on the same batch (eqs. 4-6), in the same
        # optimizer step as the critics.
        model_loss, fork_ready = critic_loss, False
        if cfg.fork:
            sys_loss, rew_loss = self._fork_model_losses(batch)
            model_loss = model_loss + sys_loss + rew_loss
            # FORK's actor terms apply only while the system model is accurate enough
            # (the authors' sys_threshold); one host read per update, cheap on CPU.
            fork_ready = sys_loss.item() < cfg.fork_threshold
        minimise(self.model_opt, model_loss)

        # Delayed policy updates: the actor and every target each policy_delay-th call.
        if self.updates % cfg.policy_delay == 0:
            if critic_only:
                losses.polyak_update(self._critic_target_params, self._critic_params, cfg.tau)
            else:
                self._actor_step(obs, action, fork_ready, memory)
                losses.polyak_update(self._target_params, self._online_params, cfg.tau)

    def _on_device(self, batch: torch.Tensor, memory: History | None,
                   next_memory: History | None) -> tuple[torch.Tensor, History | None, History | None]:
        """The batch and its histories on the agent's device (a no-op on the CPU)."""
        if self.uses_memory != (memory is not None):
            raise ValueError("a memory agent's update needs the batch's histories, and only it")
        if batch.device != self.device:
            batch = batch.to(self.device, non_blocking=True)
            if memory is not None:
                memory, next_memory = (History(h.steps.to(self.device), h.length.to(self.device))
                                       for h in (memory, next_memory))
        return batch, memory, next_memory

    def _fork_model_losses(self, batch: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """FORK's system loss (eq. 4) and reward loss (eqs. 5-6) on a replay batch."""
        lay = self.layout
        self._sync_bounds()
        sys_loss = losses.system_loss(self.predict_next_obs(batch[:, lay.obs_action]),
                                      batch[:, lay.next_obs])
        rew_loss = losses.reward_loss(self.reward_model(batch[:, lay.obs_action_next_obs]),
                                      batch[:, lay.reward])
        self.stats.system_loss, self.stats.reward_loss = sys_loss.detach(), rew_loss.detach()
        return sys_loss, rew_loss

    def actor_objective(self, obs: torch.Tensor, action: torch.Tensor, fork_ready: bool,
                        memory: History | None = None) -> losses.ActorTerms:
        """The actor's loss term by term; ``.total()`` sums them:

            td3  = -mean Q1(s, pi(s))
            fork = eq. 8's look-ahead along pi, while the system model is accurate enough
            each enabled declared component's term (``algos.components``), e.g. eq. 9's
            bc = ||pi(s) - a||^2 with lambda = alpha / mean|Q1(s, pi(s))|
        """
        cfg = self.cfg
        pi = self.actor(obs, memory)
        if cfg.fork and fork_ready:
            q_pi, fork = self._q_and_fork_term(obs, pi, memory)
        else:
            q_pi, fork = self.q1(torch.cat([obs, pi], 1), memory), None
        batch = components.ActorBatch(obs, action, pi, q_pi,
                                      lambda o, a: self.q1(torch.cat([o, a], 1), memory), cfg)
        return losses.ActorTerms(losses.td3_actor_term(q_pi), fork, self.fork_weight,
                                 components.actor_terms(batch))

    def _q_and_fork_term(self, obs: torch.Tensor, pi: torch.Tensor,
                         memory: History | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Q1(s, pi(s)) and eq. 8's two-step look-ahead from s along pi, before the weight w
        (Q1(s, pi(s)) runs in one call with Q1(s~'', pi(s~''))).

        The predicted states s~' = F(s, pi(s)), s~'' = F(s~', pi(s~')) are constants for the
        actor's gradient (the FORK authors' code detaches them before every use); the
        gradient reaches the actor through its actions pi(s), pi(s~'), pi(s~''). With memory,
        s~' reads the history of s advanced by (s, pi(s)) and s~'' that of s~' advanced by
        (s~', pi(s~')) (:meth:`History.advance`); the system and reward networks stay
        feed-forward on the current step.
        """
        obs_pi = torch.cat([obs, pi], 1)
        with torch.no_grad():
            s1 = self.predict_next_obs(obs_pi)
        memory1 = memory.advance(obs, pi) if memory is not None else None
        pi1 = self.actor(s1, memory1)
        s1_pi1 = torch.cat([s1, pi1], 1)
        with torch.no_grad():
            s2 = self.predict_next_obs(s1_pi1)
        memory2 = memory1.advance(s1, pi1) if memory1 is not None else None
        pi2 = self.actor(s2, memory2)
        q_pi, q_two_ahead = in_one_call(self.q1, (obs_pi, memory), (torch.cat([s2, pi2], 1), memory2))
        reward_now, reward_next = in_one_call(self.reward_model, (torch.cat([obs_pi, s1], 1), None),
                                              (torch.cat([s1_pi1, s2], 1), None))
        return q_pi, losses.fork_actor_term(reward_now, reward_next, q_two_ahead, self.cfg.gamma)

    def _actor_step(self, obs: torch.Tensor, action: torch.Tensor, fork_ready: bool,
                    memory: History | None = None) -> None:
        with self._frozen_in_actor_step:
            terms = self.actor_objective(obs, action, fork_ready, memory)
            loss = terms.total()
            self.actor_opt.zero_grad(set_to_none=True)
            loss.backward()
        self.actor_opt.step()
        self.stats.record_actor_step(terms, loss)
        self.actor_updates += 1
        self.fork_actor_updates += int(fork_ready)

    def set_fork_weight_from_returns(self, recent_raw_returns) -> None:
        """Eq. 7 when ``adaptive_weight`` is on; the fixed w0 otherwise."""
        cfg = self.cfg
        if cfg.adaptive_weight:
            self.fork_weight = losses.adaptive_fork_weight(
                recent_raw_returns, cfg.fork_weight, cfg.adaptive_target)
        else:
            self.fork_weight = cfg.fork_weight

    # ---- persistence --------------------------------------------------------------------
    def _modules(self) -> dict[str, nn.Module]:
        mods = {"actor": self.actor, "actor_target": self.actor_target, "q1": self.q1,
                "q2": self.q2, "q1_target": self.q1_target, "q2_target": self.q2_target}
        if self.cfg.fork:
            mods.update(system_model=self.system_model, reward_model=self.reward_model)
        return mods

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor_opt": self.actor_opt, "model_opt": self.model_opt}

    def state_dict(self) -> dict:
        state = {k: m.state_dict() for k, m in self._modules().items()}
        state.update({k: o.state_dict() for k, o in self._optimizers().items()})
        state["obs_low"] = torch.from_numpy(self._obs_low_np.copy())
        state["obs_high"] = torch.from_numpy(self._obs_high_np.copy())
        state["counters"] = {"updates": self.updates, "actor_updates": self.actor_updates,
                             "fork_actor_updates": self.fork_actor_updates,
                             "fork_weight": self.fork_weight}
        return state

    def load_state_dict(self, state: dict) -> None:
        for k, m in self._modules().items():
            m.load_state_dict(state[k])
        for k, o in self._optimizers().items():
            o.load_state_dict(state[k])
        self._obs_low_np[:] = state["obs_low"].numpy()
        self._obs_high_np[:] = state["obs_high"].numpy()
        c = state["counters"]
        self.updates, self.actor_updates = int(c["updates"]), int(c["actor_updates"])
        self.fork_actor_updates, self.fork_weight = int(c["fork_actor_updates"]), float(c["fork_weight"])
