"""DDMR parameters, the wheel <-> body velocity maps of eq. (1) and the exact step of eq. (2).

Frames and units follow REP-103: x forward, y left, yaw counter-clockwise positive, SI units.
Wheels are ordered (left, right); in the paper's eq. (1) wheel 1 is the left and wheel 2 the right
wheel, so that a faster right wheel turns the robot counter-clockwise.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic.dataclasses import dataclass

from nnpid.validation import OFF, STRICT, Positive


@dataclass(frozen=True, config=STRICT)
class Robot:
    """Geometry of a differential-drive robot (paper §4: r = 0.0475 m, L = 0.3 m).

    Attributes:
        wheel_radius: r in metres.
        track_width: L, the distance between the two driven wheels, in metres.
        max_wheel_speed: optional limit on |ω_left|, |ω_right| in rad/s (None: unlimited).
    """

    wheel_radius: Positive = 0.0475
    track_width: Positive = 0.3
    max_wheel_speed: Annotated[Positive | None, OFF] = None

    def wheel_speeds(self, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Inverse of eq. (1): body (V, Ω) -> wheel angular speeds (..., 2) as (left, right)."""
        v = np.asarray(v, dtype=float)
        omega = np.asarray(omega, dtype=float)
        half = 0.5 * self.track_width * omega
        return np.stack([(v - half), (v + half)], axis=-1) / self.wheel_radius

    def body_velocity(self, wheels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (1): wheel speeds (..., 2) as (left, right) -> (V, Ω)."""
        wheels = np.asarray(wheels, dtype=float)
        r = self.wheel_radius
        v = 0.5 * r * (wheels[..., 1] + wheels[..., 0])
        omega = r * (wheels[..., 1] - wheels[..., 0]) / self.track_width
        return v, omega

    def saturate(self, v: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scale (V, Ω) down so that no wheel exceeds max_wheel_speed, keeping the curvature."""
        if self.max_wheel_speed is None:
            return np.asarray(v, dtype=float), np.asarray(omega, dtype=float)
        peak = np.max(np.abs(self.wheel_speeds(v, omega)), axis=-1)
        scale = np.minimum(1.0, self.max_wheel_speed / np.maximum(peak, 1e-300))
        return v * scale, omega * scale


def unicycle_step(pose: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Integrate eq. (2) exactly over dt for (V, Ω) held constant (zero-order hold).

    The robot moves on a circular arc of curvature Ω/V (a straight line when Ω = 0):
        x+ = x + V dt sinc(Ω dt / 2) cos(θ + Ω dt / 2)
        y+ = y + V dt sinc(Ω dt / 2) sin(θ + Ω dt / 2)
        θ+ = θ + Ω dt
    with sinc(a) = sin(a)/a, which is smooth through Ω -> 0. Works on any leading shape (..., 3).
    """
    pose = np.asarray(pose, dtype=float)
    half = 0.5 * np.asarray(omega, dtype=float) * dt
    chord = np.asarray(v, dtype=float) * dt * np.sinc(half / np.pi)
    mid = pose[..., 2] + half
    return np.stack(
        [
            pose[..., 0] + chord * np.cos(mid),
            pose[..., 1] + chord * np.sin(mid),
            pose[..., 2] + 2 * half,
        ],
        axis=-1,
    )


def unicycle_path(pose: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """:func:`unicycle_step` applied S times in turn, for commands v, omega (S, M) from poses
    (M, 3): the poses (S, M, 3) after each step. The same operations in the same order as the
    loop (cumulative sums are sequential), so the result is bit-for-bit the loop's."""
    pose = np.asarray(pose, dtype=float)
    half = 0.5 * np.asarray(omega, dtype=float) * dt
    chord = np.asarray(v, dtype=float) * dt * np.sinc(half / np.pi)
    theta = np.cumsum(np.concatenate([pose[None, :, 2], 2 * half]), axis=0)
    mid = theta[:-1] + half
    x = np.cumsum(np.concatenate([pose[None, :, 0], chord * np.cos(mid)]), axis=0)
    y = np.cumsum(np.concatenate([pose[None, :, 1], chord * np.sin(mid)]), axis=0)
    return np.stack([x[1:], y[1:], theta[1:]], axis=-1)
