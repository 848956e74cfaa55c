"""NN-PID: the paper's perceptron that learns online to imitate the PID-TV (§3.1-3.2).

At every control step the sample controller (PID-TV) computes u_m (eq. 12) on the robot's
current state; the network computes u_n (eq. 8); the weights take one back-propagation step
(eq. 10) on E = ½‖u_m - u_n‖² (eq. 11, read as the two components of u: the third term of the
paper's sum would be the lateral velocity, which is zero for a non-holonomic robot). The robot is
driven by the network, q̇_n = q̇_dR - u_n (eq. 9).

Modes: "online" (the paper's: the network drives and learns), "teacher" (the PID-TV drives, the
network learns), "frozen" (the network drives, no updates, no teacher).

Safe hand-over: in online mode a supervisor keeps the applied command within a trust region
around the teacher's, u = u_m + clip(u_n - u_m, -ε, ε). The network really drives (the states it
visits are the ones its own commands create, so it sees and learns the error states the teacher
alone would never show it), yet an untrained network cannot take the robot further than the
bounded perturbation ε allows. Telemetry reports how often the supervisor clipped (docs/nn_pid.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from nnpid.controllers.mlp import Mlp, flatten
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.errors import global_error, to_robot_frame
from nnpid.trajectory.reference import Reference

Inputs = Literal["paper", "robot", "robot_ff"]
Mode = Literal["online", "teacher", "frozen"]
N_INPUTS: dict[str, int] = {"paper": 3, "robot": 3, "robot_ff": 5}


@dataclass(frozen=True)
class NnPidConfig:
    """Hyper-parameters of the NN-PID (defaults: docs/nn_pid.md).

    inputs: "paper" feeds the global-frame error e of eq. (3) unscaled, as the paper does;
        "robot" feeds the robot-frame error e_r of eq. (4) divided by `input_scale`;
        "robot_ff" also feeds V_d/`v_scale` and Ω_d/`omega_scale` (a 5-4-4-2 network).
    output_scale: u_n is the network output times this (m/s, rad/s); 1 for the paper variant.
    learning_rate: α of eq. (10).
    trust_region: ε of the hand-over supervisor (m/s, rad/s), or None for no supervisor.
    update_before_act: take the step's update before computing the applied u_n (online
        learning on the current sample) rather than after.
    """

    inputs: Inputs = "robot"
    mode: Mode = "online"
    learning_rate: float = 0.5
    input_scale: tuple[float, float, float] = (0.01, 0.01, 0.05)
    v_scale: float = 0.3
    omega_scale: float = 1.0
    output_scale: tuple[float, float] = (0.02, 0.1)
    trust_region: tuple[float, float] | None = (0.02, 0.1)
    update_before_act: bool = True
    hidden: tuple[int, ...] = (4, 4)
    activations: tuple[str, ...] = ("bipolar", "logistic", "linear")
    teacher: PidTvGains = field(default_factory=PidTvGains)

    def __post_init__(self) -> None:
        if self.inputs not in N_INPUTS:
            raise ValueError(
                f"nn_pid.inputs must be one of {sorted(N_INPUTS)}, got {self.inputs!r}"
            )
        if self.mode not in ("online", "teacher", "frozen"):
            raise ValueError(f"nn_pid.mode must be online, teacher or frozen, got {self.mode!r}")
        positives = {
            "learning_rate": [self.learning_rate],
            "input_scale": list(self.input_scale),
            "output_scale": list(self.output_scale),
            "v_scale": [self.v_scale],
            "omega_scale": [self.omega_scale],
            "trust_region": list(self.trust_region or ()),
        }
        for name, values in positives.items():
            if not all(math.isfinite(x) and x > 0 for x in values):
                raise ValueError(f"nn_pid.{name} must be positive, got {values}")
        _ = self.network  # builds the Mlp, which validates sizes and activations

    @property
    def network(self) -> Mlp:
        return Mlp((N_INPUTS[self.inputs], *self.hidden, 2), self.activations)


def paper_variant(**overrides: object) -> NnPidConfig:
    """The paper-faithful NN-PID: raw global-frame error in, raw u out (Table 1, eqs. 8-10)."""
    base = NnPidConfig(
        inputs="paper", input_scale=(1.0, 1.0, 1.0), output_scale=(1.0, 1.0), learning_rate=0.5
    )
    return replace(base, **overrides)  # type: ignore[arg-type]


class NnPid:
    """Online-trained NN-PID controller. Learned state ends in `_` and is cleared by reset()."""

    def __init__(self, config: NnPidConfig | None = None, name: str = "nn_pid") -> None:
        self.config = config or NnPidConfig()
        self.name = name
        self.network = self.config.network
        self.teacher = PidTv(self.config.teacher)
        self.weights_: list[np.ndarray] = []
        self.biases_: list[np.ndarray] = []
        self.n_updates_ = 0
        self._telemetry: dict[str, np.ndarray] = {}

    def reset(self, n_robots: int = 1, *, seed: int | None = None) -> None:
        """Fresh, seeded weights for each of `n_robots` networks and a fresh teacher."""
        self.teacher.reset(n_robots)
        self.weights_, self.biases_ = self.network.init(np.random.default_rng(seed), n_robots)
        self.n_updates_ = 0
        self._telemetry = {}

    def restart(self, n_robots: int = 1) -> None:
        """Keep the learned weights, clear the teacher's integral/derivative state."""
        self.teacher.reset(n_robots)

    def with_config(self, **changes: object) -> NnPid:
        """A copy sharing nothing mutable, with the learned weights and a changed config."""
        other = NnPid(replace(self.config, **changes), self.name)  # type: ignore[arg-type]
        other.weights_ = [w.copy() for w in self.weights_]
        other.biases_ = [b.copy() for b in self.biases_]
        other.n_updates_ = self.n_updates_
        other.teacher.reset(self.weights_[0].shape[0])
        return other

    def _features(self, e: np.ndarray, e_r: np.ndarray, v_d: float, omega_d: float) -> np.ndarray:
        c = self.config
        if c.inputs == "paper":
            return e / np.asarray(c.input_scale)
        x = e_r / np.asarray(c.input_scale)
        if c.inputs == "robot_ff":
            ff = np.broadcast_to([v_d / c.v_scale, omega_d / c.omega_scale], (len(x), 2))
            x = np.concatenate([x, ff], axis=1)
        return x

    def _update(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        """One step of eq. (10) for every network; returns each network's E before the step."""
        grad_w, grad_b, cost = self.network.gradients(self.weights_, self.biases_, x, target)
        alpha = self.config.learning_rate
        for w, b, gw, gb in zip(self.weights_, self.biases_, grad_w, grad_b, strict=True):
            w -= alpha * gw
            b -= alpha * gb
        self.n_updates_ += 1
        return cost

    def predict(self, x: np.ndarray) -> np.ndarray:
        """u_n of eq. (8)-(9) in physical units (m/s, rad/s) for features x (M, n_inputs)."""
        out = self.network.forward(self.weights_, self.biases_, x)[-1]
        return out * np.asarray(self.config.output_scale)

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        v_d, omega_d = ref.v[k], ref.omega[k]
        e = global_error(ref.pose[k], pose)
        e_r = to_robot_frame(e, pose[:, 2])
        u_m = self.teacher.sample(e_r, v_d, omega_d, ref.dt)
        x = self._features(e, e_r, v_d, omega_d)
        scale = np.asarray(c.output_scale)
        before = self.predict(x)
        cost = 0.5 * np.sum((u_m - before) ** 2, axis=1)
        learn = c.mode != "frozen"
        if learn and c.update_before_act:
            self._update(x, u_m / scale)
        u_n = self.predict(x) if learn and c.update_before_act else before
        if learn and not c.update_before_act:
            self._update(x, u_m / scale)
        if c.mode == "teacher":
            u = u_m
        elif c.mode == "online" and c.trust_region is not None:
            eps = np.asarray(c.trust_region)
            deviation = u_n - u_m  # a diverged (non-finite) network falls back to the teacher
            u = u_m + np.where(np.isfinite(deviation), np.clip(deviation, -eps, eps), 0.0)
        else:
            u = u_n
        self._telemetry = {
            "cost": cost,
            "u_m": u_m,
            "u_n": u_n,
            "supervised": np.any(u != u_n, axis=1),
            "params": flatten(self.weights_, self.biases_),
        }
        return v_d - u[:, 0], omega_d - u[:, 1]

    def telemetry(self) -> dict[str, np.ndarray]:
        return self._telemetry
