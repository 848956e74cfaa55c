"""The Table 1 perceptron: activations, eq. (8) forward pass and eq. (10) back-propagation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_gradients_match_central_differences

from nnpid.controllers.mlp import ACTIVATIONS, Mlp, flatten, keep_learned_for, parameter_names


def test_table1_f1_is_bipolar_sigmoid_not_tansig() -> None:
    n = np.linspace(-6, 6, 101)
    f1 = ACTIVATIONS["bipolar"][0]
    np.testing.assert_allclose(f1(n), (1 - np.exp(-n)) / (1 + np.exp(-n)), rtol=1e-13, atol=1e-15)
    assert not np.allclose(f1(n), np.tanh(n))


def test_table1_f2_logistic_and_f3_linear() -> None:
    n = np.linspace(-30, 30, 61)
    np.testing.assert_allclose(ACTIVATIONS["logistic"][0](n), 1 / (1 + np.exp(-n)), rtol=1e-13)
    np.testing.assert_array_equal(ACTIVATIONS["linear"][0](n), n)


@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_activation_derivatives_against_central_differences(name: str) -> None:
    f, df = ACTIVATIONS[name]
    n = np.linspace(-4, 4, 41)
    h = 1e-6
    np.testing.assert_allclose(df(f(n)), (f(n + h) - f(n - h)) / (2 * h), rtol=1e-7, atol=1e-9)


def test_eq8_forward_pass_by_hand() -> None:
    net = Mlp()
    rng = np.random.default_rng(3)
    weights, biases = net.init(rng, 1)
    biases = [rng.normal(size=b.shape) for b in biases]
    x = rng.normal(size=(1, 3))
    a1 = np.tanh(0.5 * (weights[0][0] @ x[0] + biases[0][0]))
    a2 = 1 / (1 + np.exp(-(weights[1][0] @ a1 + biases[1][0])))
    u = weights[2][0] @ a2 + biases[2][0]
    np.testing.assert_allclose(net.forward(weights, biases, x)[-1][0], u, rtol=1e-13)


def _cost(net: Mlp, weights, biases, x, target) -> float:
    return float(0.5 * np.sum((target - net.forward(weights, biases, x)[-1]) ** 2))


@pytest.mark.parametrize("sizes", [(3, 4, 4, 2), (5, 4, 4, 2)])
def test_eq10_gradients_match_central_finite_differences(sizes: tuple[int, ...]) -> None:
    net = Mlp(sizes)
    rng = np.random.default_rng(7)
    weights, biases = net.init(rng, 1)
    biases = [rng.normal(scale=0.5, size=b.shape) for b in biases]
    x = rng.normal(size=(1, sizes[0]))
    target = rng.normal(size=(1, 2))
    grad_w, grad_b, cost = net.gradients(weights, biases, x, target)
    assert cost[0] == pytest.approx(_cost(net, weights, biases, x, target), rel=1e-14)
    assert_gradients_match_central_differences(
        [*weights, *biases], [*grad_w, *grad_b],
        lambda idx: _cost(net, weights, biases, x, target), rtol=1e-6, atol=1e-10,
    )  # fmt: skip


def test_batched_networks_are_independent() -> None:
    net = Mlp()
    weights, biases = net.init(np.random.default_rng(0), 4)
    x = np.random.default_rng(1).normal(size=(4, 3))
    target = np.ones((4, 2))
    batch = net.gradients(weights, biases, x, target)
    for i in range(4):
        single = net.gradients([w[i : i + 1] for w in weights], [b[i : i + 1] for b in biases],
                               x[i : i + 1], target[i : i + 1])  # fmt: skip
        for gb, gs in zip(batch[0], single[0], strict=True):
            np.testing.assert_allclose(gb[i : i + 1], gs, rtol=1e-14)


def test_several_samples_per_network_sum_their_eq10_gradients() -> None:
    """B samples per network (M, B, s_0): the gradient is the sum of the per-sample ones."""
    net = Mlp((4, 5, 3, 2), ("tanh", "tanh", "linear"))
    rng = np.random.default_rng(2)
    weights, biases = net.init(rng, 3)
    x, target = rng.normal(size=(3, 6, 4)), rng.normal(size=(3, 6, 2))
    acts = net.forward(weights, biases, x)
    grad_w, grad_b = net.backward(weights, acts, acts[-1] - target)
    for j in range(6):
        single = net.gradients(weights, biases, x[:, j], target[:, j])
        np.testing.assert_allclose(acts[-1][:, j], net.forward(weights, biases, x[:, j])[-1],
                                   rtol=1e-14)  # fmt: skip
        if j == 0:
            total_w, total_b = single[0], single[1]
        else:
            total_w = [a + b for a, b in zip(total_w, single[0], strict=True)]
            total_b = [a + b for a, b in zip(total_b, single[1], strict=True)]
    for a, b in zip(grad_w + grad_b, total_w + total_b, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def test_seeded_init_is_reproducible_and_seed_dependent() -> None:
    net = Mlp()
    a = flatten(*net.init(np.random.default_rng(5), 2))
    b = flatten(*net.init(np.random.default_rng(5), 2))
    c = flatten(*net.init(np.random.default_rng(6), 2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (2, net.n_parameters()) == (2, 3 * 4 + 4 + 4 * 4 + 4 + 4 * 2 + 2)
    assert len(parameter_names(net.sizes)) == net.n_parameters()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sizes": (3,)}, "sizes"),
        ({"sizes": (3, 0, 2), "activations": ("bipolar", "linear")}, "sizes"),
        ({"activations": ("bipolar", "linear")}, "activations"),
        ({"activations": ("bipolar", "relu6", "linear")}, "unknown"),
    ],
)
def test_bad_network_shapes_are_rejected(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Mlp(**kwargs)


def test_keep_learned_for_needs_learned_networks_for_as_many_robots() -> None:
    weights, _ = Mlp().init(np.random.default_rng(0), 2)
    assert not keep_learned_for([], 2)  # before the first episode: nothing to keep
    assert keep_learned_for(weights, 2)
    with pytest.raises(ValueError, match="for 2 robots, not 3"):
        keep_learned_for(weights, 3)
