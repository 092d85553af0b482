"""The benchmark's compute floor counts exactly the matrix products an update runs."""

import numpy as np
import pytest
from torch.utils.flop_counter import FlopCounterMode

from algos.agent import TD3Agent
from algos.config import make_config
from algos.replay import ReplayBuffer
from bench.floor import flops, memory_gemms, update_gemms


@pytest.mark.parametrize("variant", ["td3", "td3-fork", "td3-bc", "td3-fork-bc"])
def test_floor_flops_equal_pytorchs_count_of_an_update(variant):
    # FORK's terms forced on, so that the actor step runs every product the floor counts.
    cfg = make_config(variant, hidden=(16, 8), system_hidden=(8,), reward_hidden=(8,),
                      batch_size=6, fork_threshold=float("inf"))
    agent = TD3Agent(cfg, 3, 2, -np.ones(2), np.ones(2))
    buf = ReplayBuffer(agent.layout, 100)
    rng = np.random.default_rng(0)
    for _ in range(50):
        buf.add(rng.normal(size=3), rng.normal(size=2), 1.0, rng.normal(size=3), False)
    agent.observe_bounds(np.full(3, -9.0))
    agent.observe_bounds(np.full(3, 9.0))
    counted = []
    for _ in range(2):  # policy_delay 2: critics only, then critics + actor
        with FlopCounterMode(display=False) as counter:
            agent.update(buf.sample(6))
        counted.append(counter.get_total_flops())
    every, actor_step = update_gemms(cfg, 3, 2)
    assert counted == [flops(every), flops(every) + flops(actor_step)]


def test_memory_branch_products():
    # batch 2, 3 steps, (s, a) of width 4, LSTM width 5: the step Linear, the input-to-gates
    # product over all steps, and one recurrent product per step.
    assert memory_gemms(2, 3, 4, 5) == [(6, 4, 5), (6, 5, 20)] + 3 * [(2, 5, 20)]
    backward = memory_gemms(2, 3, 4, 5, backward=True)
    assert flops(backward) == 3 * flops(memory_gemms(2, 3, 4, 5)) - 2 * 6 * 4 * 5  # no dL/dhistory
