import math

import pytest
import torch

from algos.networks import MLP, Actor, init_weights


def test_xavier_bounds_and_bias():
    torch.manual_seed(0)
    net = MLP(30, (50, 20), 4)
    init_weights(net, "xavier")
    for layer in net.layers:
        fan_out, fan_in = layer.weight.shape
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        w = layer.weight.detach()
        assert w.abs().max().item() <= bound
        assert w.abs().max().item() > 0.9 * bound  # uniform over the whole range
        assert w.mean().abs().item() < 0.1 * bound
        assert torch.all(layer.bias == 0.001)


def test_orthogonal_rows_are_orthogonal_with_stated_gain():
    torch.manual_seed(0)
    net = MLP(30, (20, 40), 3)
    init_weights(net, "orthogonal")
    gains = [math.sqrt(2.0), math.sqrt(2.0), 1.0]
    for layer, gain in zip(net.layers, gains):
        w = layer.weight.detach().double()
        rows, cols = w.shape
        gram = w @ w.T if rows <= cols else w.T @ w
        eye = torch.eye(min(rows, cols), dtype=torch.float64)
        assert torch.allclose(gram, gain**2 * eye, atol=1e-5)
        assert torch.all(layer.bias == 0)


def test_default_init_leaves_pytorch_init():
    torch.manual_seed(1)
    a = MLP(5, (7,), 2)
    torch.manual_seed(1)
    b = MLP(5, (7,), 2)
    init_weights(b, "default")
    for pa, pb in zip(a.parameters(), b.parameters()):
        assert torch.equal(pa, pb)


def test_unknown_init_is_rejected():
    with pytest.raises(ValueError, match="orthogonal"):
        init_weights(MLP(2, (2,), 1), "he")


def test_actor_maps_into_action_box():
    actor = Actor(3, 2, (8,), torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 1.0]))
    with torch.no_grad():
        for layer in actor.net.layers:
            layer.weight.fill_(10.0)
    out = actor(torch.ones(4, 3) * 5)
    assert torch.allclose(out, torch.tensor([2.0, 1.0]).expand(4, 2))
    out = actor(torch.zeros(1, 3))  # tanh(bias path) stays inside
    assert torch.all(out >= torch.tensor([-2.0, 0.0])) and torch.all(out <= torch.tensor([2.0, 1.0]))
