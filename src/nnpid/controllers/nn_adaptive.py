"""NN-PID, adaptive mode: a network that learns from the tracking error itself (issue 8 §5).

The applied command is the teacher's (PID-TV, eq. 12) plus the network's correction r:
    u_n = u_m + r,   u = u_m + clip(r, -ε, ε)          (u = q̇_dR - q̇, eq. 9)
so the supervisor bounds u - u_m by ε in each component, whatever the network learns.

The network (Mlp, eq. 8) sees the feedforward and what it will do next: x = (V_d/v_s, Ω_d/ω_s,
(V_d,k+h - V_d,k)/ΔV_s, (Ω_d,k+h - Ω_d,k)/ΔΩ_s for each h in `lookahead`), and, with
`error_inputs`, the robot-frame error e_r/e_s of eq. (4). It learns, one step late, from the
error each command produced ("Jacobian-based direct adaptive control"): at step k, with the
features x_{k-1}, network output r_{k-1} and teacher output u_m,k-1 of the previous step and the
robot-frame error e_k now measured, the loss of that command is
    J = ½ μ ‖u_n,k-1 - u_m,k-1‖² + ½ λ ‖e_k‖²_W,   W = diag(w)
(imitation plus tracking). Its gradient with respect to the command uses the Jacobian of the
discrete error model, e_k ≈ e_{k-1} + Δt f(e_{k-1}, u_{k-1}) (eqs. 5-6, forward Euler):
    ∂e_k/∂u = Δt B,   B = [[1, -e_y], [0, e_x], [0, 1]]   (at e_{k-1}),
so ∂J/∂u = μ r + λ Δt Bᵀ W e_k, where the tracking part passes only through the components the
supervisor did not clip (the derivative of clip). That is chained into the weights by eq. (10)'s
back-propagation and a gradient step of α / (1 + ‖x‖²) (normalised, so the step does not grow
with the inputs). The measured e_k carries what the model does not know (latency, wheel lag,
wrong wheel radius or track width), so the correction learns to anticipate and rescale the
feedforward; the imitation term pulls it back to the teacher where the error says nothing.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated, Literal

import numpy as np
from pydantic.dataclasses import dataclass

from nnpid.controllers.mlp import Mlp, check_layers, flatten, keep_learned_for
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.errors import robot_frame_error
from nnpid.trajectory.reference import Reference
from nnpid.validation import OFF, STRICT, Count, NonNegative, Positive, Positive2, Positive3


@dataclass(frozen=True, config=STRICT)
class NnAdaptiveConfig:
    """Hyper-parameters of the adaptive NN-PID (defaults: docs/adaptive.md).

    hidden, activations: the network between its inputs and its 2 linear outputs
        (hidden = () is one linear layer).
    lookahead: reference steps h whose feedforward change is an input (may be empty).
    error_inputs: also feed e_r / `error_scale` (m, m, rad).
    v_scale, omega_scale, dv_scale, domega_scale: input scales (m/s, rad/s).
    output_scale: r is the network output times this (m/s, rad/s).
    learning_rate: α; imitation: μ; tracking: λ; error_weights: w of ‖·‖_W (1/m², 1/m², 1/rad²).
    robust_scale: c of the tracking term's Cauchy loss (in units of ‖·‖_W): errors well above c
        (an initial offset, a transient) teach the network little.
    trust_region: ε of the supervisor (m/s, rad/s).
    learning_rate_halflife: τ (steps): the k-th update uses α τ / (τ + k); None: α always.
    init: "zero_output" starts the output layer at zero (u = u_m at first) or "glorot".
    teacher_integral: keep the PID-TV's integral term. Off by default: the learnt correction is
        the integral action (scheduled on the feedforward); two integrators on the same error
        fight, and the teacher's integral wound up by a transient then teaches the network a
        bias it has to unlearn.
    """

    hidden: tuple[Count, ...] = ()
    activations: tuple[str, ...] = ("linear",)
    lookahead: tuple[Count, ...] = (1,)
    error_inputs: bool = False
    v_scale: Positive = 0.3
    omega_scale: Positive = 1.0
    dv_scale: Positive = 0.003
    domega_scale: Positive = 0.05
    error_scale: Positive3 = (0.01, 0.01, 0.05)
    output_scale: Positive2 = (0.02, 0.1)
    learning_rate: Positive = 1.0
    learning_rate_halflife: Annotated[Positive | None, OFF] = 100.0
    imitation: NonNegative = 0.01
    tracking: NonNegative = 3.0
    error_weights: tuple[NonNegative, NonNegative, NonNegative] = (1e4, 1e4, 400.0)
    robust_scale: Positive = 1.0
    trust_region: Positive2 = (0.03, 0.3)
    init: Literal["glorot", "zero_output"] = "zero_output"
    teacher_integral: bool = False
    teacher: PidTvGains | None = None  # None: [pid_tv] of the Config (Config.taught), else defaults

    def __post_init__(self) -> None:
        check_layers(self.hidden, self.activations)

    def alpha(self, k: int) -> float:
        """The learning rate of the k-th update (k = 0, 1, …)."""
        tau = self.learning_rate_halflife
        return self.learning_rate if tau is None else self.learning_rate * tau / (tau + k)

    @property
    def teacher_gains(self) -> PidTvGains:
        """The teacher's gains: [pid_tv]'s, without the integral unless `teacher_integral`."""
        teacher = self.teacher or PidTvGains()
        return teacher if self.teacher_integral else replace(teacher, t_i=None)

    @property
    def n_inputs(self) -> int:
        return 2 + 2 * len(self.lookahead) + (3 if self.error_inputs else 0)

    @property
    def network(self) -> Mlp:
        return Mlp((self.n_inputs, *self.hidden, 2), self.activations)


def command_jacobian(e_r: np.ndarray, dt: float) -> np.ndarray:
    """∂e_{k+1}/∂u_k (M, 3, 2) of the forward-Euler step of eqs. (5)-(6) at errors e_r (M, 3).

    With V = V_d - u_1 and Ω = Ω_d - u_2: ∂ė/∂u = [[1, -e_y], [0, e_x], [0, 1]].
    """
    jac = np.zeros((len(e_r), 3, 2))
    jac[:, 0, 0] = 1.0
    jac[:, 0, 1] = -e_r[:, 1]
    jac[:, 1, 1] = e_r[:, 0]
    jac[:, 2, 1] = 1.0
    return dt * jac


def steering(gains: PidTvGains, v_d: float, omega_d: float) -> np.ndarray:
    """T (3, 3) with T e = (e_x, e_y, e_θ + (k_y/k_θ) e_y): the teacher's error coordinates.

    The PID-TV steers with k_y e_y + k_θ e_θ, so in these coordinates the heading error the
    network is asked to remove is the one the teacher also removes (they do not fight: with
    e_θ alone, the network would undo the heading the teacher uses to close e_y).
    """
    k_x, k_y, k_theta = gains.scheduled(np.asarray(v_d), np.asarray(omega_d))
    transform = np.eye(3)
    transform[2, 1] = float(k_y / k_theta)
    return transform


def tracking_error(e: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """The loss's error z = T e (M, 3) of robot-frame errors e (M, 3)."""
    z: np.ndarray = e @ transform.T
    return z


def loss(
    config: NnAdaptiveConfig,
    r: np.ndarray,
    e_prev: np.ndarray,
    e_zero: np.ndarray,
    transform: np.ndarray,
    dt: float,
) -> np.ndarray:
    """J(r) (M,) = ½ μ ‖r‖² + ½ λ c² ln(1 + ‖T ê(r)‖²_W / c²) with ê(r) = e_zero + Δt B r: the
    loss of a
    correction r whose error is predicted by the model Jacobian of eqs. (5)-(6) at e_prev from
    the error e_zero that r = 0 gives. Its gradient is :func:`command_gradient` at the measured
    error ê(r) (what the tests check by finite differences)."""
    moved = e_zero + np.einsum("mij,mj->mi", command_jacobian(e_prev, dt), r)
    z = tracking_error(moved, transform)
    w = np.asarray(config.error_weights)
    imitation = 0.5 * config.imitation * np.sum(r**2, axis=1)
    c2 = config.robust_scale**2
    total: np.ndarray = imitation + 0.5 * config.tracking * c2 * np.log1p(
        np.sum(w * z**2, axis=1) / c2
    )
    return total


def command_gradient(
    config: NnAdaptiveConfig,
    r: np.ndarray,
    free: np.ndarray,
    e_prev: np.ndarray,
    e_next: np.ndarray,
    transform: np.ndarray,
    dt: float,
) -> np.ndarray:
    """∂J/∂r (M, 2): μ r + λ (T Δt B)ᵀ W z / (1 + ‖z‖²_W / c²), z = T e_next: the tracking part
    at the measured error e_next (the observed outcome of the command r, computed at the error
    e_prev), its sensitivity to r from the model Jacobian.

    free: (M, 2) booleans, the components the supervisor did not clip. Where it clipped, the
    tracking part is kept only if a descent step moves r back towards the trust region
    (anti-windup: the clipped part of r did not move the plant).
    """
    jac = np.einsum("ij,mjk->mik", transform, command_jacobian(e_prev, dt))
    z = tracking_error(e_next, transform)
    weighted = np.asarray(config.error_weights) * z
    robust = 1.0 / (1.0 + np.sum(weighted * z, axis=1) / config.robust_scale**2)
    tracking = (config.tracking * robust)[:, None] * np.einsum("mij,mi->mj", jac, weighted)
    inwards = np.sign(tracking) == np.sign(r)  # a descent step shrinks |r|
    return config.imitation * r + np.where(free | inwards, tracking, 0.0)


class NnAdaptive:
    """The adaptive NN-PID. Learned state ends in `_`; reset() clears it unless keep_learned."""

    def __init__(self, config: NnAdaptiveConfig | None = None, name: str = "nn_pid_adaptive"):
        self.config = config or NnAdaptiveConfig()
        self.name = name
        self.network = self.config.network
        self.teacher = PidTv(self.config.teacher_gains)
        self.weights_: list[np.ndarray] = []
        self.biases_: list[np.ndarray] = []
        self.n_updates_ = 0
        self._last: tuple[np.ndarray, ...] | None = None
        self._telemetry: dict[str, np.ndarray] = {}

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """A fresh teacher and fresh seeded weights (output layer zero by default); with
        `keep_learned`, the weights and update count learned so far (fresh before the first
        episode)."""
        self.teacher.reset(n_robots)
        self._last = None
        self._telemetry = {}
        if keep_learned and keep_learned_for(self.weights_, n_robots):
            return
        self.weights_, self.biases_ = self.network.init(np.random.default_rng(seed), n_robots)
        if self.config.init == "zero_output":
            self.weights_[-1][:] = 0.0
        self.n_updates_ = 0

    def features(self, k: int, ref: Reference, e_r: np.ndarray) -> np.ndarray:
        """The network's input (M, n_inputs) at sample k."""
        c = self.config
        last = ref.n_samples - 1
        row = [ref.v[k] / c.v_scale, ref.omega[k] / c.omega_scale]
        for h in c.lookahead:
            j = min(k + h, last)
            row += [
                (ref.v[j] - ref.v[k]) / c.dv_scale,
                (ref.omega[j] - ref.omega[k]) / c.domega_scale,
            ]
        x = np.broadcast_to(np.array(row), (len(e_r), len(row)))
        if c.error_inputs:
            x = np.concatenate([x, e_r / np.asarray(c.error_scale)], axis=1)
        return x

    def weight_gradients(
        self, x: np.ndarray, grad_r: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """∂J/∂W_m, ∂J/∂b_m per network by eq. (10)'s back-propagation of ∂J/∂r (M, 2) at x."""
        acts = self.network.forward(self.weights_, self.biases_, x)
        grad_out = grad_r * np.asarray(self.config.output_scale)  # r = output_scale ⊙ a_N
        return self.network.backward(self.weights_, acts, grad_out)

    def _learn(self, e_now: np.ndarray, dt: float) -> None:
        """One gradient step on the previous command's loss, now that its error is measured."""
        if self._last is None:
            return
        x, r, free, e_prev, transform = self._last
        grad_r = command_gradient(self.config, r, free, e_prev, e_now, transform, dt)
        grad_w, grad_b = self.weight_gradients(x, grad_r)
        step = self.config.alpha(self.n_updates_) / (1.0 + np.sum(x**2, axis=1))
        for w, b, gw, gb in zip(self.weights_, self.biases_, grad_w, grad_b, strict=True):
            w -= step[:, None, None] * gw
            b -= step[:, None] * gb
        self.n_updates_ += 1

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        e_r = robot_frame_error(ref.pose[k], pose)
        self._learn(e_r, ref.dt)
        x = self.features(k, ref, e_r)
        u_m = self.teacher.sample(e_r, ref.v[k], ref.omega[k], ref.dt)
        out = self.network.forward(self.weights_, self.biases_, x)[-1]
        r = out * np.asarray(c.output_scale)
        eps = np.asarray(c.trust_region)
        finite = np.isfinite(r)
        free = finite & (np.abs(r) <= eps)
        u = u_m + np.where(finite, np.clip(r, -eps, eps), 0.0)
        transform = steering(c.teacher_gains, ref.v[k], ref.omega[k])
        self._last = (x.copy(), np.where(finite, r, 0.0), free, e_r, transform)
        self._telemetry = {
            "u_m": u_m,
            "u_n": u_m + r,
            "u": u,
            "clipped": ~np.all(free, axis=1),
            "params": flatten(self.weights_, self.biases_),
        }
        return ref.v[k] - u[:, 0], ref.omega[k] - u[:, 1]

    def telemetry(self) -> dict[str, np.ndarray]:
        return self._telemetry
