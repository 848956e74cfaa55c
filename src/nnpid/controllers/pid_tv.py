"""PID controller with time-varying parameters: the paper's sample controller (§3, ref. [7]).

Linearising eq. (5) around the desired motion (e_r -> 0, V -> V_d, Ω -> Ω_d) with the input
u = q̇_dR - q̇ = (V_d - V, Ω_d - Ω) gives the linear time-varying error equation
    ė_x =  Ω_d e_y + u_1,    ė_y = -Ω_d e_x + V_d e_θ,    ė_θ = u_2.
The proportional part is the classic time-varying-gain law (De Luca, Oriolo, Vendittelli;
Klančar et al.):  u_1 = -k_x e_x,  u_2 = -(k_y e_y + k_θ e_θ) with
    k_x = k_θ = 2ζ a(t),   k_y = g V_d(t),   a(t) = sqrt(Ω_d(t)^2 + g V_d(t)^2),
which places the poles of the frozen-time linear system at -2ζa and -ζa ± a sqrt(ζ^2 - 1).
Integral (with clamping and conditional-integration anti-windup) and filtered derivative terms
act on the same channels, scaled by the same scheduled gains. The output is the paper's sample
signal u_m = q̇_dR - q̇_m of eq. (12). docs/pid_tv.md gives the derivation and defaults.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic.dataclasses import dataclass

from nnpid.errors import robot_frame_error
from nnpid.trajectory.reference import Reference
from nnpid.validation import OFF, STRICT, NonNegative, Positive, Positive2


@dataclass(frozen=True, config=STRICT)
class PidTvGains:
    """Parameters of the time-varying PID (defaults in docs/pid_tv.md).

    zeta: damping ζ of the scheduled poles.  g: lateral gain g in 1/m² (k_y = g V_d).
    a_min: floor on a(t) in 1/s so that a robot at rest still corrects its error.
    t_i: integral time in s (None: no integral).  t_d: derivative time in s (0: none).
    tau_d: time constant in s of the derivative's first-order filter.
    u_max: limits on |u_1| (m/s) and |u_2| (rad/s); integration stops while they clip.
    i_max: clamp on each integrated error (m, m, rad).
    """

    zeta: Positive = 0.9
    g: Positive = 30.0
    a_min: Positive = 0.2
    t_i: Annotated[Positive | None, OFF] = 10.0
    t_d: NonNegative = 0.02
    tau_d: Positive = 0.2
    u_max: Positive2 = (0.3, 2.0)
    i_max: Positive = 0.05

    def scheduled(self, v_d: np.ndarray, omega_d: np.ndarray) -> tuple[np.ndarray, ...]:
        """(k_x, k_y, k_θ) at the desired velocities (V_d, Ω_d)."""
        a = np.maximum(np.sqrt(omega_d**2 + self.g * v_d**2), self.a_min)
        k = 2 * self.zeta * a
        return k, self.g * v_d, k


class PidStates:
    """The PID-TV's internal signals of the robot-frame error, for M robots.

    integral: the clamped integral of e_r (m·s, m·s, rad·s), grown only while the command is
    free (conditional-integration anti-windup). derivative: the first-order-filtered rate of e_r.
    The teacher and the networks that imitate it (controllers/nn_frozen.py) share this law.
    """

    def __init__(self, gains: PidTvGains, n_robots: int = 1) -> None:
        self.gains = gains
        self.integral = np.zeros((n_robots, 3))
        self.derivative = np.zeros((n_robots, 3))
        self._previous: np.ndarray | None = None

    def advance(self, e_r: np.ndarray, dt: float) -> None:
        """Update the filtered rate with this step's error (before the law uses it)."""
        rate = np.zeros_like(e_r) if self._previous is None else (e_r - self._previous) / dt
        self._previous = e_r.copy()
        self.derivative += dt / (self.gains.tau_d + dt) * (rate - self.derivative)

    def integrate(self, e_r: np.ndarray, dt: float, free: np.ndarray) -> None:
        """Grow the integral of robots whose command did not clip (free: (M, 1) booleans)."""
        gains = self.gains
        if gains.t_i is not None:
            grown = np.clip(self.integral + e_r * dt, -gains.i_max, gains.i_max)
            self.integral = np.where(free, grown, self.integral)


def pid_law(
    gains: PidTvGains,
    e_r: np.ndarray,
    derivative: np.ndarray,
    integral: np.ndarray,
    v_d: np.ndarray | float,
    omega_d: np.ndarray | float,
) -> np.ndarray:
    """The unclipped PID-TV output u (M, 2) for errors, filtered rates and integrals (M, 3)."""
    kx, ky, kth = gains.scheduled(np.asarray(v_d), np.asarray(omega_d))
    blend = e_r + gains.t_d * derivative
    if gains.t_i is not None:
        blend = blend + integral / gains.t_i
    return -np.stack([kx * blend[:, 0], ky * blend[:, 1] + kth * blend[:, 2]], axis=1)


class PidTv:
    """Time-varying PID tracking controller; also the NN-PID's teacher (:meth:`sample`)."""

    name = "pid_tv"

    def __init__(self, gains: PidTvGains | None = None) -> None:
        self.gains = gains or PidTvGains()
        self.reset()

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        self.states = PidStates(self.gains, n_robots)
        self._last_u = np.zeros((n_robots, 2))

    def sample(self, e_r: np.ndarray, v_d: float, omega_d: float, dt: float) -> np.ndarray:
        """u_m of eq. (12) for robot-frame errors e_r (M, 3); advances the I and D states."""
        states = self.states
        states.advance(e_r, dt)
        u = pid_law(self.gains, e_r, states.derivative, states.integral, v_d, omega_d)
        u_max = np.asarray(self.gains.u_max)
        clipped: np.ndarray = np.clip(u, -u_max, u_max)
        states.integrate(e_r, dt, np.all(clipped == u, axis=1, keepdims=True))
        self._last_u = clipped
        return clipped

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        u = self.sample(robot_frame_error(ref.pose[k], pose), ref.v[k], ref.omega[k], ref.dt)
        return ref.v[k] - u[:, 0], ref.omega[k] - u[:, 1]

    def telemetry(self) -> dict[str, np.ndarray]:
        return {"u_m": self._last_u}
