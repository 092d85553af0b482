"""``python -m tests.signal_at_step STEPS SIGNAL ARGS...``: ``python -m algos.train ARGS...``
that sends itself SIGNAL (TERM, INT or KILL) during each env step of STEPS (one, or several
joined by commas) of its training env, the first env the run makes: a kill point the tests
choose, inside an episode or at its end, without timing a signal from outside."""

from __future__ import annotations

import os
import signal
import sys

import gymnasium as gym


class SignalAt(gym.Wrapper):
    def __init__(self, env, steps: set[int], signum: int) -> None:
        super().__init__(env)
        self.at, self.signum, self.steps = steps, signum, 0

    def step(self, action):
        self.steps += 1
        if self.steps in self.at:
            os.kill(os.getpid(), self.signum)
        return self.env.step(action)


def main() -> int:
    steps, name, argv = {int(s) for s in sys.argv[1].split(",")}, sys.argv[2], sys.argv[3:]
    import algos.loop as loop
    from algos.train import main as train_main

    original, made = loop.make_env, []

    def make_env(cfg, render_mode=None):
        env = original(cfg, render_mode)
        if not made:  # the training env (the evaluation env comes second)
            env = SignalAt(env, steps, getattr(signal, f"SIG{name}"))
        made.append(env)
        return env

    loop.make_env = make_env
    return train_main(argv)


if __name__ == "__main__":
    sys.exit(main())
