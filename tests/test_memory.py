"""LSTM memory: history windows, masking, the past-only rule, and history 0 = feed-forward."""

import numpy as np
import pandas as pd
import pytest
import torch

from algos.agent import TD3Agent
from algos.config import ConfigError, make_config
from algos.loop import Trainer
from algos.memory import History, HistoryWindow, MemoryEncoder
from algos.replay import Layout, ReplayBuffer

TINY = dict(hidden=(8,), system_hidden=(8,), reward_hidden=(8,), memory_hidden=4,
            batch_size=4, eval_every=8, checkpoint_every=8, eval_episodes=1)


def _history(rows, lengths, width=2):
    """Left-aligned histories from lists of real steps (each a list of `width` numbers)."""
    big = max(len(r) for r in rows) if rows else 0
    big = max(big, max(lengths))
    steps = torch.zeros(len(rows), big, width)
    for b, r in enumerate(rows):
        if r:
            steps[b, : len(r)] = torch.tensor(r, dtype=torch.float32)
    return History(steps, torch.tensor(lengths))


# ---- History.advance and HistoryWindow ----------------------------------------------------


def test_advance_appends_then_drops_the_oldest_once_full():
    h = History(torch.tensor([[[1.0, 1], [0, 0], [0, 0]],     # length 1
                              [[1.0, 1], [2, 2], [3, 3]],     # full
                              [[0.0, 0], [0, 0], [0, 0]]]),   # empty (episode start)
                torch.tensor([1, 3, 0]))
    obs = torch.tensor([[7.0], [8.0], [9.0]])
    act = torch.tensor([[-7.0], [-8.0], [-9.0]], requires_grad=True)
    nxt = h.advance(obs, act)
    assert nxt.length.tolist() == [2, 3, 1]
    assert nxt.steps.tolist() == [[[1, 1], [7, -7], [0, 0]],
                                  [[2, 2], [3, 3], [8, -8]],
                                  [[9, -9], [0, 0], [0, 0]]]
    assert not nxt.steps.requires_grad  # the appended pair is a constant


def test_history_window_keeps_the_last_pairs_of_the_episode():
    w = HistoryWindow(obs_dim=1, act_dim=1, length=2)
    assert w.as_history(torch.device("cpu")).length.tolist() == [0]
    for t in range(3):
        w.push(np.array([t]), np.array([10 + t]))
    h = w.as_history(torch.device("cpu"))
    assert h.length.tolist() == [2] and h.steps[0].tolist() == [[1, 11], [2, 12]]
    w.reset()
    h = w.as_history(torch.device("cpu"))
    assert h.length.tolist() == [0] and h.steps.abs().sum() == 0


# ---- the memory branch -------------------------------------------------------------------


def test_encoder_ignores_padding_and_gives_zeros_for_an_empty_history():
    torch.manual_seed(0)
    enc = MemoryEncoder(step_dim=2, hidden=3)
    h = _history([[[1, 2], [3, 4]], [[5, 6]], []], [2, 1, 0], width=2)
    h = History(torch.cat([h.steps, torch.zeros(3, 2, 2)], 1), h.length)  # L = 4
    out = enc(h)
    garbage = h.steps.clone()
    garbage[0, 2:] = 99.0
    garbage[1, 1:] = -50.0
    garbage[2, :] = 7.0
    assert torch.equal(enc(History(garbage, h.length)), out)  # padding never read
    assert torch.equal(out[2], torch.zeros(3))
    # A window of length n gives the LSTM's state after exactly those n steps.
    alone = enc(History(h.steps[1:2, :1], torch.tensor([1])))
    assert torch.allclose(out[1], alone[0], atol=1e-6)


# ---- replay windows ----------------------------------------------------------------------


def _buffer_of_episodes(lengths, capacity, staged=False):
    """Rows whose obs is (episode id, step): every window can be checked by value."""
    lay = Layout(obs_dim=2, act_dim=1)
    buf = ReplayBuffer(lay, capacity)
    for ep, n in enumerate(lengths):
        rows = []
        for t in range(n):
            obs, nxt = np.array([ep, t]), np.array([ep, t + 1])
            if staged:
                from algos.replay import transition_row

                rows.append(transition_row(lay, obs, np.array([t]), 0.0, nxt, t == n - 1))
            else:
                buf.add(obs, np.array([t]), 0.0, nxt, t == n - 1, episode_step=t)
        if staged:
            buf.add_rows(np.stack(rows))
    return buf


@pytest.mark.parametrize("staged", [False, True])
@pytest.mark.parametrize("capacity", [100, 23])  # 23: the ring has overwritten old rows
def test_sampled_histories_hold_only_earlier_steps_of_the_same_episode(staged, capacity):
    L = 4
    buf = _buffer_of_episodes([3, 7, 1, 6, 9], capacity, staged)
    stored = {tuple(r[:2].tolist()) for r in buf.rows[: len(buf)].numpy()}
    gen = torch.Generator().manual_seed(0)
    rows, now, nxt = buf.sample_with_history(200, L, generator=gen)
    for b in range(200):
        ep, t = rows[b, 0].item(), int(rows[b, 1].item())
        for hist, last in ((now, t - 1), (nxt, t)):  # s_t's history ends at t-1, s_t+1's at t
            n = int(hist.length[b])
            expected = [(ep, k, k) for k in range(last - n + 1, last + 1)]
            got = [tuple(x) for x in hist.steps[b, :n].tolist()]
            assert got == expected
            assert hist.steps[b, n:].abs().sum() == 0  # zero padding after the real steps
            # As long as the episode and the ring allow: never shorter than it must be.
            available = sum(1 for k in range(0, last + 1) if (ep, k) in stored)
            assert n == min(L, available)


def test_history_of_the_first_step_is_empty():
    buf = _buffer_of_episodes([1, 1, 1], 10)
    _, now, nxt = buf.sample_with_history(20, 3, generator=torch.Generator().manual_seed(1))
    assert now.length.tolist() == [0] * 20 and nxt.length.tolist() == [1] * 20


def test_replay_state_round_trips_episode_steps():
    buf = _buffer_of_episodes([3, 4], 10)
    other = ReplayBuffer(buf.layout, 10)
    other.load_state_dict(buf.state_dict())
    assert torch.equal(other.episode_step[: len(other)], buf.episode_step[: len(buf)])


# ---- the agent and the loop --------------------------------------------------------------


def test_history_zero_is_the_feed_forward_agent(tmp_path):
    from tests.test_loop import TINY as LOOP_TINY

    runs = {}
    for variant, extra in (("td3-fork-bc", {}), ("lstm-td3-fork-bc", {"history": 0})):
        cfg = make_config(variant, **{**LOOP_TINY, "steps": 40, "warmup": 10, **extra})
        trainer = Trainer(cfg, tmp_path / variant, show_progress=False)
        trainer.run(resume=False)
        runs[variant] = trainer
    a, b = runs["td3-fork-bc"].agent, runs["lstm-td3-fork-bc"].agent
    assert not b.uses_memory
    for name, module in a._modules().items():
        for (ka, pa), (kb, pb) in zip(module.state_dict().items(),
                                      b._modules()[name].state_dict().items(), strict=True):
            assert ka == kb and torch.equal(pa, pb), f"{name}.{ka}"
    pa = pd.read_csv(tmp_path / "td3-fork-bc" / "progress.csv")["eval_return_mean"]
    pb = pd.read_csv(tmp_path / "lstm-td3-fork-bc" / "progress.csv")["eval_return_mean"]
    assert pa.tolist() == pb.tolist()


def test_acting_sees_only_the_past_of_its_episode(tmp_path, monkeypatch):
    from tests.test_loop import TINY as LOOP_TINY

    cfg = make_config("lstm-td3", **{**LOOP_TINY, "steps": 16, "warmup": 0, "history": 2,
                                     "memory_hidden": 4, "eval_every": 16,
                                     "checkpoint_every": 16})
    trainer = Trainer(cfg, tmp_path, show_progress=False)
    seen = []
    real_act = trainer.agent.act

    def recording_act(obs, window=None):
        h = window.as_history(torch.device("cpu"))
        seen.append((obs.copy(), h.steps[0, : int(h.length[0]), :2].numpy().copy()))
        return real_act(obs, window)

    monkeypatch.setattr(trainer.agent, "act", recording_act)
    trainer.run(resume=False)
    # FallOrWalk's obs is (step within the episode, parity): the history of obs at step t
    # holds the obs of steps t-2, t-1 of the same episode, never step t or another episode.
    for obs, past in seen:
        t = int(obs[0])
        assert [int(x) for x in past[:, 0]] == list(range(max(0, t - 2), t))
        assert (past[:, 1] == obs[1]).all()


@pytest.mark.parametrize("variant", ["lstm-td3", "lstm-td3-fork", "lstm-td3-fork-bc"])
def test_memory_agents_train_their_lstms(variant):
    torch.manual_seed(0)
    cfg = make_config(variant, **TINY, fork_threshold=float("inf"), history=3)
    agent = TD3Agent(cfg, 2, 1, np.array([-1.0]), np.array([1.0]))
    buf = _buffer_of_episodes([5, 6, 4], 50)
    agent.observe_bounds(np.array([-10.0, -10.0]))
    agent.observe_bounds(np.array([10.0, 10.0]))
    lstms = {"actor": agent.actor.net.memory.lstm, "q1": agent.q1.memory.lstm,
             "q2": agent.q2.memory.lstm}
    before = {k: [p.detach().clone() for p in m.parameters()] for k, m in lstms.items()}
    gen = torch.Generator().manual_seed(0)
    for _ in range(2):  # policy_delay 2: the second update also steps the actor
        agent.update(*buf.sample_with_history(4, 3, generator=gen))
    for name, module in lstms.items():
        changed = [not torch.equal(a, b) for a, b in zip(before[name], module.parameters(), strict=True)]
        assert all(changed), f"{name}'s LSTM did not learn"
    with pytest.raises(ValueError, match="histories"):
        agent.update(buf.sample(4))


def test_bad_memory_settings_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown memory 'gru'; valid: none, lstm"):
        make_config("td3", memory="gru")
    with pytest.raises(ConfigError, match="history must be an integer >= 0, got -1"):
        make_config("lstm-td3", history=-1)
