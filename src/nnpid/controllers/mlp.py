"""The perceptron of Table 1 (3-4-4-2), its forward pass (eq. 8) and back-propagation (eq. 10).

Everything is batched over M independent networks: weights W_m have shape (M, s_m, s_{m-1}) and
biases b_m shape (M, s_m), so M robots each learn their own network in lock-step.

Activations (Table 1): f1(n) = (1 - e^-n)/(1 + e^-n) = tanh(n/2) (not MATLAB's tansig, which is
tanh(n)), f2 the logistic function, f3(n) = n.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Activation = tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]


def _bipolar(n: np.ndarray) -> np.ndarray:
    return np.tanh(0.5 * n)


def _logistic(n: np.ndarray) -> np.ndarray:
    """1 / (1 + e^−n), through e^−|n| so that nothing overflows (the kernels' formula)."""
    e = np.exp(-np.abs(n))
    logistic: np.ndarray = np.where(n >= 0, 1.0, e) / (1.0 + e)
    return logistic


# Each entry: (f, f') with f' written in terms of the output a = f(n), as back-propagation uses it.
ACTIVATIONS: dict[str, Activation] = {
    "bipolar": (_bipolar, lambda a: 0.5 * (1.0 - a * a)),
    "logistic": (_logistic, lambda a: a * (1.0 - a)),
    "linear": (lambda n: n, np.ones_like),
    "tanh": (np.tanh, lambda a: 1.0 - a * a),
}


def check_layers(hidden: Sequence[int], activations: Sequence[str]) -> None:
    """A network's hidden layer sizes and its activations, one known name per layer after the
    inputs: ValueError("activations: what is wrong; expected …") otherwise."""
    if len(activations) != len(hidden) + 1:
        raise ValueError(f"activations: got {len(activations)} names; expected {len(hidden) + 1}, "
                         f"one per layer of hidden = {list(hidden)} and the output")  # fmt: skip
    unknown = [name for name in activations if name not in ACTIVATIONS]
    if unknown:
        raise ValueError(f"activations: got {unknown[0]!r}; expected one of "
                         f"{', '.join(sorted(ACTIVATIONS))}")  # fmt: skip


@dataclass(frozen=True)
class Mlp:
    """Layer sizes (inputs first) and one activation name per non-input layer."""

    sizes: tuple[int, ...] = (3, 4, 4, 2)
    activations: tuple[str, ...] = ("bipolar", "logistic", "linear")

    def __post_init__(self) -> None:
        if len(self.sizes) < 2 or any(s < 1 for s in self.sizes):
            raise ValueError(f"network.sizes must be >= 2 positive layer sizes, got {self.sizes}")
        if len(self.activations) != len(self.sizes) - 1:
            raise ValueError(
                f"network.activations needs {len(self.sizes) - 1} names, "
                f"got {len(self.activations)}"
            )
        for name in self.activations:
            if name not in ACTIVATIONS:
                raise ValueError(
                    f"network.activations: unknown {name!r} (one of {sorted(ACTIVATIONS)})"
                )

    def init(self, rng: np.random.Generator, n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Glorot-uniform weights and zero biases for n independent networks."""
        weights, biases = [], []
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            limit = np.sqrt(6.0 / (fan_in + fan_out))
            weights.append(rng.uniform(-limit, limit, size=(n, fan_out, fan_in)))
            biases.append(np.zeros((n, fan_out)))
        return weights, biases

    def forward(
        self, weights: Sequence[np.ndarray], biases: Sequence[np.ndarray], x: np.ndarray
    ) -> list[np.ndarray]:
        """Eq. (8): a_0 = x, a_m = f_m(W_m a_{m-1} + b_m). Returns [a_0, ..., a_N].

        x: (M, s_0), one sample per network, or (M, B, s_0), B samples per network."""
        a = x if x.ndim == 3 else x[:, None, :]
        out = [a]
        for w, b, name in zip(weights, biases, self.activations, strict=True):
            out.append(ACTIVATIONS[name][0](out[-1] @ w.transpose(0, 2, 1) + b[:, None, :]))
        return out if x.ndim == 3 else [a[:, 0] for a in out]

    def backward(
        self, weights: Sequence[np.ndarray], acts: Sequence[np.ndarray], grad_out: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Eq. (10)'s sensitivities per network, from the last layer back, for any loss L.

        grad_out: ∂L/∂a_N (M, s_N), or (M, B, s_N) for B samples per network (summed).
        s_N = F'_N(n_N) grad_out;  s_m = F'_m(n_m) W_{m+1}ᵀ s_{m+1}; returns
        (∂L/∂W_m = Σ s_m a_{m-1}ᵀ, ∂L/∂b_m = Σ s_m) per network. With
        grad_out = -(target - a_N) this is eq. (10) for E = ½‖target - a_N‖² (eq. 11).
        """
        n_layers = len(weights)
        acts = [a if a.ndim == 3 else a[:, None, :] for a in acts]
        s = ACTIVATIONS[self.activations[-1]][1](acts[-1]) * grad_out.reshape(acts[-1].shape)
        grad_w: list[np.ndarray] = [np.empty(0)] * n_layers
        grad_b: list[np.ndarray] = [np.empty(0)] * n_layers
        for m in range(n_layers - 1, -1, -1):
            grad_w[m] = s.transpose(0, 2, 1) @ acts[m]
            grad_b[m] = s.sum(axis=1)
            if m:
                s = ACTIVATIONS[self.activations[m - 1]][1](acts[m]) * (s @ weights[m])
        return grad_w, grad_b

    def gradients(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        x: np.ndarray,
        target: np.ndarray,
    ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        """(∂E/∂W_m, ∂E/∂b_m, E) per network for E = ½‖target - a_N‖² (eq. 11)."""
        acts = self.forward(weights, biases, x)
        grad_w, grad_b = self.backward(weights, acts, acts[-1] - target)
        cost = 0.5 * np.sum((target - acts[-1]) ** 2, axis=-1)
        return grad_w, grad_b, cost

    def forward_shared(
        self, weights: Sequence[np.ndarray], biases: Sequence[np.ndarray], x: np.ndarray
    ) -> list[np.ndarray]:
        """Eq. (8) for ONE network (W_m: (s_m, s_{m-1}), b_m: (s_m,)) on a batch x (B, s_0)."""
        out = [x]
        for w, b, name in zip(weights, biases, self.activations, strict=True):
            out.append(ACTIVATIONS[name][0](out[-1] @ w.T + b))
        return out

    def backward_shared(
        self, weights: Sequence[np.ndarray], acts: Sequence[np.ndarray], grad_out: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Eq. (10)'s sensitivities for one network, summed over a batch (offline training).

        grad_out: ∂L/∂a_N per sample (B, s_N) of any loss L = Σ_samples ℓ(a_N). With
        grad_out = -(target - a_N) this is the sum over the batch of :meth:`gradients`.
        Returns (∂L/∂W_m, ∂L/∂b_m) with the shapes of the weights and biases.
        """
        n_layers = len(weights)
        grad_w: list[np.ndarray] = [np.empty(0)] * n_layers
        grad_b: list[np.ndarray] = [np.empty(0)] * n_layers
        s = ACTIVATIONS[self.activations[-1]][1](acts[-1]) * grad_out
        for m in range(n_layers - 1, -1, -1):
            grad_w[m] = s.T @ acts[m]
            grad_b[m] = s.sum(axis=0)
            if m:
                s = ACTIVATIONS[self.activations[m - 1]][1](acts[m]) * (s @ weights[m])
        return grad_w, grad_b

    def n_parameters(self) -> int:
        return sum(i * o + o for i, o in zip(self.sizes[:-1], self.sizes[1:], strict=True))


def flatten(weights: Sequence[np.ndarray], biases: Sequence[np.ndarray]) -> np.ndarray:
    """All parameters of each network as one row: (M, P), W_1, b_1, W_2, b_2, ..."""
    m = weights[0].shape[0]
    parts: list[np.ndarray] = []
    for w, b in zip(weights, biases, strict=True):
        parts += [w.reshape(m, -1), b]
    return np.concatenate(parts, axis=1)


def parameter_names(sizes: Sequence[int]) -> list[str]:
    """Column names matching :func:`flatten`: W1[i,j] (layer 1, neuron i, input j), b1[i], ..."""
    names: list[str] = []
    for layer, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True), start=1):
        names += [f"W{layer}[{i},{j}]" for i in range(fan_out) for j in range(fan_in)]
        names += [f"b{layer}[{i}]" for i in range(fan_out)]
    return names


def keep_learned_for(weights: Sequence[np.ndarray], n_robots: int) -> bool:
    """Whether a controller's networks learned so far (`weights`, one network per robot) can be
    kept for an episode of `n_robots`: False before the first episode (none learned yet); a
    ValueError for another number of robots."""
    if not weights:
        return False
    if weights[0].shape[0] != n_robots:
        raise ValueError(
            f"keep_learned: the networks are for {weights[0].shape[0]} robots, not {n_robots}"
        )
    return True
