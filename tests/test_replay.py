import numpy as np
import pytest
import torch

from algos.replay import (
    EpisodeStager,
    FailureReplay,
    Layout,
    ReplayBuffer,
    episode_failed,
    shape_reward,
)


def test_shaping():
    assert shape_reward(-100.0) == -5.0
    assert shape_reward(0.3) == pytest.approx(1.5)
    assert shape_reward(-0.2) == pytest.approx(-1.0)
    assert shape_reward(-100.0, fall_reward=-50.0) == -500.0  # only the fall penalty maps to -5


def test_failure_definition():
    assert episode_failed(fell=True, raw_return=310.0)
    assert episode_failed(fell=False, raw_return=249.9)
    assert not episode_failed(fell=False, raw_return=250.0)


def test_failure_replay_keeps_one_success_per_five_failures():
    fr = FailureReplay(ratio=5)
    # 5 failures earn room for exactly one success; the next success is dropped
    admitted = [fr.admit(failed) for failed in [True] * 5 + [False, False]]
    assert admitted == [True] * 5 + [True, False]
    admitted = [fr.admit(failed) for failed in [True] * 4 + [False] + [True] + [False]]
    assert admitted == [True] * 4 + [False, True, True]
    assert (fr.failures_kept, fr.successes_kept, fr.successes_dropped) == (10, 2, 2)


@pytest.mark.parametrize("ratio", [1, 3, 5])
def test_failure_replay_ratio_holds_at_every_point(ratio):
    rng = np.random.default_rng(ratio)
    fr = FailureReplay(ratio=ratio)
    for failed in rng.random(2000) < 0.3:  # mostly successes: the ratio binds
        fr.admit(bool(failed))
        assert fr.successes_kept <= fr.failures_kept // ratio
    # and it is tight: no success was dropped while room was available
    assert fr.successes_kept == fr.failures_kept // ratio or fr.successes_dropped == 0


class ScriptedCoin:
    """A generator whose uniform draws are given; it fails if drawn more often."""

    def __init__(self, *draws):
        self.draws = list(draws)

    def random(self):
        return self.draws.pop(0)


def test_notebook_rule_only_falls_earn_and_a_success_costs_ten():
    coin = ScriptedCoin(0.9, 0.2, 0.7)
    fr = FailureReplay(rule="notebook", rng=coin)
    #            (failed, fell)                                credits after
    assert not fr.admit(False, False)  # success, no credit: dropped, no coin       0
    assert fr.admit(True, False)       # low return, no fall: stored, earns nothing 0
    assert not fr.admit(False, False)  # so this success is dropped too, no coin    0
    assert fr.admit(True, True)        # a fall: stored, one credit                 1
    assert fr.admit(False, False)      # coin 0.9 > 0.5: stored, costs 10          -9
    assert not fr.admit(False, False)  # in debt: dropped, no coin                 -9
    assert all(fr.admit(True, True) for _ in range(10))  # ten falls                1
    assert not fr.admit(False, False)  # coin 0.2: dropped, the credit stays        1
    assert fr.admit(False, False)      # coin 0.7: stored                          -9
    assert coin.draws == [] and fr.credits == -9
    assert (fr.failures_kept, fr.successes_kept, fr.successes_dropped) == (12, 2, 4)
    # the bank rule on the same episodes: every failure earns, a success spends 5, no coin
    bank = FailureReplay(ratio=5)
    kept = [bank.admit(f) for f in [False, True, False, True, False, False] + [True] * 10
            + [False, False]]
    assert kept == [False, True, False, True, False, False] + [True] * 10 + [True, True]


def test_notebook_coin_is_the_seeded_generator_and_keeps_about_half():
    def decisions(seed):
        fr = FailureReplay(rule="notebook", rng=np.random.default_rng(seed))
        out = []
        for _ in range(2000):  # credits never run out: 20 falls before every success
            out += [fr.admit(True, True) for _ in range(20)]
            out.append(fr.admit(False, False))
        return out[20::21], fr

    kept, fr = decisions(7)
    assert kept == decisions(7)[0]  # the same seed decides the same
    assert kept != decisions(8)[0]
    # each success used exactly one draw of that generator: stored iff the draw > 0.5
    assert kept == list(np.random.default_rng(7).random(2000) > 0.5)
    assert 0.45 < np.mean(kept) < 0.55 and fr.credits == 2000 * 20 - 10 * sum(kept)


def test_notebook_rule_needs_a_generator_and_a_known_rule():
    with pytest.raises(ValueError, match="seeded generator"):
        FailureReplay(rule="notebook")
    with pytest.raises(ValueError, match="unknown failure rule 'coin'; valid: bank, notebook"):
        FailureReplay(rule="coin")


def test_failure_replay_state_round_trip():
    a = FailureReplay(rule="notebook", rng=ScriptedCoin(0.9))
    for failed, fell in [(True, True), (False, False), (True, False)]:
        a.admit(failed, fell)
    b = FailureReplay(rule="notebook", rng=ScriptedCoin())
    b.load_state_dict(a.state_dict())
    assert b.state_dict() == a.state_dict() == {"credits": -9, "failures_kept": 2,
                                                "successes_kept": 1, "successes_dropped": 0}
    old = {"ratio": 5, "credits": 3, "failures_kept": 3, "successes_kept": 0,
           "successes_dropped": 0}  # a checkpoint written before the notebook rule
    c = FailureReplay(ratio=5)
    c.load_state_dict(old)
    assert c.credits == 3 and c.ratio == 5


def test_buffer_rows_and_layout():
    lay = Layout(obs_dim=2, act_dim=1)
    buf = ReplayBuffer(lay, capacity=3)
    buf.add(np.array([1.0, 2.0]), np.array([0.5]), 7.0, np.array([3.0, 4.0]), terminated=True)
    buf.add(np.array([5.0, 6.0]), np.array([-0.5]), 8.0, np.array([7.0, 8.0]), terminated=False)
    rows = buf.rows[:2]
    assert rows[0].tolist() == [1.0, 2.0, 0.5, 3.0, 4.0, 7.0, 0.0]
    assert rows[1, lay.not_done].item() == 1.0
    assert rows[:, lay.obs_action].shape == (2, 3)
    assert rows[1, lay.obs_action_next_obs].tolist() == [5.0, 6.0, -0.5, 7.0, 8.0]


def test_buffer_wraps_and_block_add():
    lay = Layout(1, 1)
    buf = ReplayBuffer(lay, capacity=4)
    block = np.arange(6 * lay.width, dtype=np.float32).reshape(6, lay.width)
    buf.add_rows(block[:3])
    buf.add_rows(block[3:])  # wraps: rows 3, 4, 5 overwrite positions 3, 0, 1
    assert len(buf) == 4 and buf.position == 2
    assert buf.rows[:, 0].tolist() == [block[4, 0], block[5, 0], block[2, 0], block[3, 0]]


def test_sample_is_uniform_over_filled_rows():
    lay = Layout(1, 1)
    buf = ReplayBuffer(lay, capacity=100)
    rows = np.zeros((10, lay.width), np.float32)
    rows[:, 0] = np.arange(10)
    buf.add_rows(rows)
    g = torch.Generator().manual_seed(0)
    draws = torch.cat([buf.sample(100, g)[:, 0] for _ in range(50)])
    counts = torch.bincount(draws.long(), minlength=10)
    assert counts.sum() == 5000 and counts.min() > 400 and draws.max() <= 9


def test_stager_returns_episode_block():
    lay = Layout(1, 1)
    st = EpisodeStager(lay)
    st.add(np.array([1.0]), np.array([0.1]), 2.0, np.array([3.0]), False)
    st.add(np.array([3.0]), np.array([0.2]), -5.0, np.array([4.0]), True)
    block = st.take()
    assert block.shape == (2, lay.width) and block[1, -1] == 0.0 and len(st) == 0


def test_buffer_state_round_trip():
    lay = Layout(1, 1)
    a = ReplayBuffer(lay, capacity=5)
    a.add_rows(np.ones((3, lay.width), np.float32))
    b = ReplayBuffer(lay, capacity=5)
    b.load_state_dict(a.state_dict())
    assert len(b) == 3 and b.position == 3 and torch.equal(a.rows, b.rows)
