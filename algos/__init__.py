"""The TD3 family (TD3, FORK, TD3+BC, LSTM-TD3) as one agent with a switch per component.

``from algos import Policy`` loads a trained actor (``Policy.load(path).predict(obs)``, as
Stable-Baselines3's ``predict``: ``(action, None)``).
The import is lazy, so ``algos.config`` and the CLIs validate settings before torch loads.
"""


def __getattr__(name: str):
    if name == "Policy":
        from algos.policy import Policy

        return Policy
    raise AttributeError(f"module 'algos' has no attribute {name!r}")


__all__ = ["Policy"]
