"""NN-PID: the paper's perceptron that learns online to imitate the PID-TV (§3.1-3.2).

At every control step k, in this order:
1. the network predicts u_n (eq. 8) from the current state — it has not seen sample k yet;
2. that prediction drives the robot, q̇_n = q̇_dR - u_n (eq. 9) (through the supervisor, if any);
3. the sample controller (PID-TV) computes u_m (eq. 12) on the same state, and the weights take
   one back-propagation step (eq. 10) on E = ½‖u_m - u_n‖² (eq. 11, read as the two components
   of u: the third term of the paper's sum would be the lateral velocity, zero for this robot).
So the command of step k never contains the teacher's answer for step k: what drives the robot
is what the network predicted (test_controllers pins this down).

Modes: "online" (the paper's: the network drives and learns), "teacher" (the PID-TV drives, the
network learns), "frozen" (the network drives, no updates; the teacher only keeps the error
rate and integral that are the "model" inputs).

Supervisor (optional, `trust_region`): u = u_m + clip(u_n - u_m, -ε, ε). It truly bounds the
applied command to within ε of the teacher's for the same state; telemetry reports on which
steps it changed the command (|u_n - u_m| > ε in either component).

Warm start: `NnPid(config, initial=(weights, biases))` starts every reset from the given weights
(one network's, shapes (s_m, s_{m-1}) and (s_m,), copied to every robot; or one per robot with a
leading (M,) axis) instead of fresh seeded ones. `NnPid(warm_config(config, model), model=model)`
starts from a network of `nnpid train` (learning/model.py): its 11 inputs, architecture,
normalisation and anchored output, and keeps learning online.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Annotated, Literal

import numpy as np
from pydantic import Field
from pydantic.dataclasses import dataclass

from nnpid.controllers.mlp import Mlp, check_layers, flatten, keep_learned_for
from nnpid.controllers.pid_tv import PidTv, PidTvGains, pid_law
from nnpid.errors import global_error, to_robot_frame
from nnpid.learning.model import INPUTS, N_ERROR_INPUTS, Model, anchor, features
from nnpid.trajectory.reference import Reference
from nnpid.validation import OFF, STRICT, Count, NonNegativeInt, Positive, Positive2, Positive3

Inputs = Literal["paper", "robot", "robot_ff", "model"]
Mode = Literal["online", "teacher", "frozen"]
Init = Literal["glorot", "zero_output"]
N_INPUTS: dict[str, int] = {"paper": 3, "robot": 3, "robot_ff": 5, "model": len(INPUTS)}
Weights = tuple[Sequence[np.ndarray], Sequence[np.ndarray]]


@dataclass(frozen=True, config=STRICT)
class NnPidConfig:
    """Hyper-parameters of the NN-PID (defaults: docs/nn_pid.md).

    inputs: "paper" feeds the global-frame error e of eq. (3) unscaled, as the paper does;
        "robot" feeds the robot-frame error e_r of eq. (4) divided by `input_scale`;
        "robot_ff" also feeds V_d/`v_scale` and Ω_d/`omega_scale` (5 inputs), so that the
        teacher's gain schedule (gains depend on V_d, Ω_d) is a function of the inputs;
        "model" feeds the 11 inputs of learning/model.py (e_r, the teacher's filtered error rate
        and clamped integral, V_d, Ω_d) divided by `feature_scale` (or a trained model's
        normalisation), and the output is anchored: u_n = s_u (N(x) - N(x₀)), x₀ the same
        feedforward with zero error, rate and integral, clipped to the teacher's u_max.
    output_scale: u_n is the network output times this (m/s, rad/s) (s_u); 1 for the paper
        variant.
    learning_rate: α of eq. (10); with `learning_rate_halflife` τ (steps) the k-th update uses
        α τ / (τ + k) (a decaying schedule), else α every step.
    trust_region: ε of the supervisor (m/s, rad/s), or None for no supervisor.
    init: "glorot" (every layer Glorot-uniform, biases zero) or "zero_output" (the same, but
        the output layer starts at zero, so a fresh network commands the feedforward alone).
    teacher: the PID-TV gains it imitates; None: [pid_tv] in a Config (`Config.taught`), the
        default gains standalone.
    excitation_samples: K, for "model" inputs (ignored by the others): each update also fits
        K states drawn around the visited one (its nine error/rate/integral inputs plus
        `excitation_spread` × their scale × N(0, 1), integrals clamped), labelled by the
        teacher's law (eq. 12) at those states, so that the network learns the teacher's map
        around the path, not only along the visited line (persistent excitation without moving
        the robot). The step of eq. (10) is on the mean of E over the K + 1 samples.
    """

    inputs: Inputs = "robot"
    mode: Mode = "online"
    learning_rate: Positive = 0.5
    learning_rate_halflife: Annotated[Positive | None, OFF] = None
    input_scale: Positive3 = (0.01, 0.01, 0.05)
    v_scale: Positive = 0.3
    omega_scale: Positive = 1.0
    output_scale: Positive2 = (0.02, 0.1)
    feature_scale: Annotated[tuple[Positive, ...], Field(min_length=len(INPUTS),
                                                         max_length=len(INPUTS))] = (
        0.05, 0.05, 0.1, 0.1, 0.1, 0.3, 0.05, 0.05, 0.05, 0.3, 1.0,
    )  # fmt: skip
    trust_region: Annotated[Positive2 | None, OFF] = (0.02, 0.1)
    hidden: Annotated[tuple[Count, ...], Field(min_length=1)] = (4, 4)
    activations: tuple[str, ...] = ("bipolar", "logistic", "linear")
    init: Init = "glorot"
    excitation_samples: NonNegativeInt = 0
    excitation_spread: Positive = 1.0
    teacher: PidTvGains | None = None  # None: [pid_tv] of the Config (Config.taught), else defaults

    def __post_init__(self) -> None:
        check_layers(self.hidden, self.activations)

    @property
    def teacher_gains(self) -> PidTvGains:
        """The teacher's gains: `teacher`, or the default ones."""
        return self.teacher or PidTvGains()

    @property
    def network(self) -> Mlp:
        return Mlp((N_INPUTS[self.inputs], *self.hidden, 2), self.activations)

    def alpha(self, k: int) -> float:
        """The learning rate of the k-th update (k = 0, 1, …)."""
        tau = self.learning_rate_halflife
        return self.learning_rate if tau is None else self.learning_rate * tau / (tau + k)


def paper_variant(**overrides: object) -> NnPidConfig:
    """The paper as written: raw global-frame error e in (eq. 3), raw u out, 3-4-4-2 (Table 1),
    eq. (10) with a constant α, no supervisor."""
    base = NnPidConfig(
        inputs="paper", input_scale=(1.0, 1.0, 1.0), output_scale=(1.0, 1.0), learning_rate=0.5,
        trust_region=None,
    )  # fmt: skip
    return replace(base, **overrides)  # type: ignore[arg-type]


def online_variant(**overrides: object) -> NnPidConfig:
    """The default `nn_pid` (docs/nn_pid.md, measured by benchmarks/nn_pid_targets.py): the 11
    inputs of learning/model.py (the teacher's I and D states make its law a function of the
    inputs), an anchored 11-16-16-2 tanh network starting at zero output (a fresh network
    commands the feedforward), u_n in units of the teacher's u_max, α = 0.3, and 8 excited states
    per update, so that what it learns online lasts when it is frozen."""
    base = NnPidConfig(
        inputs="model", hidden=(16, 16), activations=("tanh", "tanh", "linear"),
        output_scale=(0.3, 2.0), learning_rate=0.3, init="zero_output", excitation_samples=8,
        excitation_spread=0.5,
    )  # fmt: skip
    return replace(base, **overrides)  # type: ignore[arg-type]


def warm_config(config: NnPidConfig, model: Model) -> NnPidConfig:
    """`config` with the inputs, architecture and output scale of a trained model (warm start)."""
    return replace(
        config, inputs="model", hidden=model.network.sizes[1:-1],
        activations=model.network.activations,
        output_scale=(float(model.output_scale[0]), float(model.output_scale[1])),
    )  # fmt: skip


def seeded_weights(network: Mlp, seeds: Sequence[int], init: Init = "glorot") -> Weights:
    """One network per seed, stacked (M = len(seeds)): robot i starts as a run with seed i."""
    parts = [initial_weights(network, np.random.default_rng(s), 1, init) for s in seeds]
    weights = [np.concatenate([p[0][m] for p in parts]) for m in range(len(parts[0][0]))]
    biases = [np.concatenate([p[1][m] for p in parts]) for m in range(len(parts[0][1]))]
    return weights, biases


def initial_weights(
    network: Mlp, rng: np.random.Generator, n: int, init: Init = "glorot"
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Fresh weights of n networks (:meth:`Mlp.init`), the output layer zeroed for "zero_output"."""
    weights, biases = network.init(rng, n)
    if init == "zero_output":
        weights[-1][:] = 0.0
    return weights, biases


class NnPid:
    """Online-trained NN-PID controller. Learned state ends in `_`; reset() clears it (unless
    keep_learned)."""

    def __init__(
        self,
        config: NnPidConfig | None = None,
        name: str = "nn_pid",
        initial: Weights | None = None,
        model: Model | None = None,
    ) -> None:
        self.config = config or NnPidConfig()
        self.name = name
        self.network = self.config.network
        self.teacher = PidTv(self.config.teacher_gains)
        self.model = model
        if model is not None:
            if self.config != warm_config(self.config, model):
                raise ValueError("a warm start from a model needs warm_config(config, model)")
            initial = (model.weights, model.biases) if initial is None else initial
        self.initial = None if initial is None else self._checked(initial)
        n = len(INPUTS)
        self.input_offset = np.zeros(n) if model is None else model.input_offset
        self.input_scale = np.asarray(self.config.feature_scale if model is None
                                      else model.input_scale)  # fmt: skip
        self.weights_: list[np.ndarray] = []
        self.biases_: list[np.ndarray] = []
        self.n_updates_ = 0
        self._telemetry: dict[str, np.ndarray] = {}

    def _checked(self, initial: Weights) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The warm-start weights as float arrays, refused (ValueError) if their shapes differ."""
        sizes = self.network.sizes
        weights = [np.array(w, dtype=float) for w in initial[0]]
        biases = [np.array(b, dtype=float) for b in initial[1]]
        if len(weights) != len(sizes) - 1 or len(biases) != len(sizes) - 1:
            raise ValueError(f"initial weights need {len(sizes) - 1} layers for sizes {sizes}")
        for m, (w, b) in enumerate(zip(weights, biases, strict=True)):
            shape = (sizes[m + 1], sizes[m])
            if w.shape[-2:] != shape or b.shape[-1:] != shape[:1] or w.ndim != b.ndim + 1:
                raise ValueError(
                    f"initial weights of layer {m + 1}: W {w.shape}, b {b.shape} do not fit "
                    f"a {shape[1]}-input, {shape[0]}-neuron layer"
                )
        return weights, biases

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """A fresh teacher and fresh seeded weights (or the warm start) for each of `n_robots`
        networks; with `keep_learned`, the weights, update count and generator learned so far
        (fresh ones before the first episode)."""
        self.teacher.reset(n_robots)
        self._telemetry = {}
        if keep_learned and keep_learned_for(self.weights_, n_robots):
            return
        if self.initial is None:
            rng = np.random.default_rng(seed)
            self.weights_, self.biases_ = initial_weights(
                self.network, rng, n_robots, self.config.init
            )
        else:
            self.weights_ = [_per_robot(w, n_robots, 2) for w in self.initial[0]]
            self.biases_ = [_per_robot(b, n_robots, 1) for b in self.initial[1]]
        self.n_updates_ = 0
        self.rng_ = np.random.default_rng(seed)

    def with_config(self, **changes: object) -> NnPid:
        """A copy sharing nothing mutable, with the learned weights and a changed config."""
        config = replace(self.config, **changes)  # type: ignore[arg-type]
        other = NnPid(config, self.name, model=self.model)
        other.weights_ = [w.copy() for w in self.weights_]
        other.biases_ = [b.copy() for b in self.biases_]
        other.n_updates_ = self.n_updates_
        other.rng_ = self.rng_
        other.teacher.reset(self.weights_[0].shape[0])
        return other

    def features(self, e: np.ndarray, e_r: np.ndarray, v_d: float, omega_d: float) -> np.ndarray:
        """The input (M, n_inputs) of the error-only inputs ("paper", "robot", "robot_ff") for
        global and robot-frame errors e, e_r (M, 3); "model" inputs are learning/model.py's
        `features` of the teacher's states (see :meth:`command`)."""
        c = self.config
        scale = np.asarray(c.input_scale)
        if c.inputs == "paper":
            scaled: np.ndarray = e / scale
            return scaled
        x: np.ndarray = e_r / scale
        if c.inputs == "robot_ff":
            ff = np.broadcast_to([v_d / c.v_scale, omega_d / c.omega_scale], (len(x), 2))
            x = np.concatenate([x, ff], axis=1)
        return x

    def _normalised(self, x: np.ndarray) -> list[np.ndarray]:
        """The network's inputs: [x] or, for "model" inputs (raw), [x, x₀] normalised. Samples
        (M, B, 11) of one step share V_d, Ω_d, hence one anchor x₀ (M, 1, 11)."""
        if self.config.inputs != "model":
            return [x]
        x0 = anchor(x if x.ndim == 2 else x[:, :1])
        return [(raw - self.input_offset) / self.input_scale for raw in (x, x0)]

    def _outputs(self, xs: list[np.ndarray]) -> tuple[np.ndarray, list[list[np.ndarray]]]:
        """The network output (anchored for "model" inputs) and each input's activations."""
        acts = [self.network.forward(self.weights_, self.biases_, x) for x in xs]
        out = acts[0][-1] if len(acts) == 1 else acts[0][-1] - acts[1][-1]
        return out, acts

    def gradients(
        self, x: np.ndarray, target: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        """(∂E/∂W_m, ∂E/∂b_m, E) per network of E = ½‖target - output‖² (eq. 11), by eq. (10)
        through both terms N(x) - N(x₀) of an anchored output."""
        out, acts = self._outputs(self._normalised(x))
        residual = out - target
        grad_w, grad_b = self.network.backward(self.weights_, acts[0], residual)
        if len(acts) == 2:
            back = -residual if x.ndim == 2 else -residual.sum(axis=1, keepdims=True)
            anchor_w, anchor_b = self.network.backward(self.weights_, acts[1], back)
            grad_w = [g + a for g, a in zip(grad_w, anchor_w, strict=True)]
            grad_b = [g + a for g, a in zip(grad_b, anchor_b, strict=True)]
        return grad_w, grad_b, 0.5 * np.sum(residual**2, axis=-1)

    def excited(self, x: np.ndarray, v_d: float, omega_d: float) -> tuple[np.ndarray, np.ndarray]:
        """K states (M, K, 11) around the visited raw inputs x (M, 11) and the teacher's clipped
        law (eq. 12) at each (M, K, 2) (see NnPidConfig.excitation_samples)."""
        c, gains = self.config, self.config.teacher_gains
        m, k, n = len(x), c.excitation_samples, N_ERROR_INPUTS
        xs = np.repeat(x[:, None, :], k, axis=1)
        kick = self.rng_.normal(size=(m, k, n)) * c.excitation_spread * self.input_scale[:n]
        xs[..., :n] += kick
        xs[..., 6:9] = np.clip(xs[..., 6:9], -gains.i_max, gains.i_max)
        flat = xs.reshape(m * k, -1)
        u = pid_law(gains, flat[:, 0:3], flat[:, 3:6], flat[:, 6:9], v_d, omega_d)
        u_max = np.asarray(gains.u_max)
        return xs, np.clip(u, -u_max, u_max).reshape(m, k, 2)

    def _update(self, x: np.ndarray, target: np.ndarray) -> None:
        """One step of eq. (10) for every network on the mean of E over its samples."""
        grad_w, grad_b, _ = self.gradients(x, target)
        scale = self.config.alpha(self.n_updates_) / (x.shape[1] if x.ndim == 3 else 1)
        for w, b, gw, gb in zip(self.weights_, self.biases_, grad_w, grad_b, strict=True):
            w -= scale * gw
            b -= scale * gb
        self.n_updates_ += 1

    def predict(self, x: np.ndarray) -> np.ndarray:
        """u_n of eq. (8)-(9) in physical units (m/s, rad/s) for inputs x (M, n_inputs) (raw for
        "model" inputs, then anchored and clipped to the teacher's u_max)."""
        u_n: np.ndarray = self._outputs(self._normalised(x))[0] * np.asarray(
            self.config.output_scale
        )
        if self.config.inputs == "model":
            u_max = np.asarray(self.config.teacher_gains.u_max)
            u_n = np.clip(u_n, -u_max, u_max)
        return u_n

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        v_d, omega_d = ref.v[k], ref.omega[k]
        e = global_error(ref.pose[k], pose)
        e_r = to_robot_frame(e, pose[:, 2])
        integral = self.teacher.states.integral  # before this step's integration
        u_m = self.teacher.sample(e_r, v_d, omega_d, ref.dt)
        if c.inputs == "model":
            x = features(e_r, self.teacher.states.derivative, integral, v_d, omega_d)
        else:
            x = self.features(e, e_r, v_d, omega_d)
        u_n = self.predict(x)  # made before the network sees sample k
        clipped = np.zeros(len(x), dtype=bool)
        if c.mode == "teacher":
            u = u_m
        elif c.mode == "online" and c.trust_region is not None:
            eps = np.asarray(c.trust_region)
            deviation = u_n - u_m  # a diverged (non-finite) network falls back to the teacher
            finite = np.isfinite(deviation)
            clipped = np.any(~finite | (np.abs(deviation) > eps), axis=1)
            u = u_m + np.where(finite, np.clip(deviation, -eps, eps), 0.0)
        else:
            u = u_n
        if c.mode != "frozen":
            samples, labels = x, u_m
            if c.excitation_samples and c.inputs == "model":
                xs, us = self.excited(x, v_d, omega_d)
                samples = np.concatenate([x[:, None], xs], axis=1)
                labels = np.concatenate([u_m[:, None], us], axis=1)
            self._update(samples, labels / np.asarray(c.output_scale))
        self._telemetry = {
            "cost": 0.5 * np.sum((u_m - u_n) ** 2, axis=1),
            "x": x,
            "u_m": u_m,
            "u_n": u_n,
            "u": u,
            "clipped": clipped,
            "params": flatten(self.weights_, self.biases_),
        }
        return v_d - u[:, 0], omega_d - u[:, 1]

    def telemetry(self) -> dict[str, np.ndarray]:
        return self._telemetry


def _per_robot(array: np.ndarray, n_robots: int, ndim: int) -> np.ndarray:
    """One copy per robot of a single network's array, or a per-robot array checked for M."""
    if array.ndim == ndim:
        return np.repeat(array[None], n_robots, axis=0)
    if array.shape[0] != n_robots:
        raise ValueError(f"initial weights are for {array.shape[0]} robots, not {n_robots}")
    return array.copy()
