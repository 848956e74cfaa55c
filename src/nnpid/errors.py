"""Tracking-error model of the paper's §2.2: eqs. (3)-(6), and angle wrapping."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to [-π, π)."""
    wrapped = (np.asarray(angle, dtype=float) + np.pi) % (2 * np.pi) - np.pi
    return np.where(wrapped >= np.pi, wrapped - 2 * np.pi, wrapped)  # % can round up to 2π


def global_error(pose_d: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Eq. (3): e = q_d - q_f = [e_x, e_y, e_θ] in the global frame, e_θ wrapped."""
    e: np.ndarray = np.asarray(pose_d, dtype=float) - np.asarray(pose, dtype=float)
    e[..., 2] = wrap_angle(e[..., 2])
    return e


def to_robot_frame(e: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Eq. (4): e_r = Rᵀ(θ) e, the error in the robot's own frame (x forward, y left)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack(
        [c * e[..., 0] + s * e[..., 1], -s * e[..., 0] + c * e[..., 1], e[..., 2]], axis=-1
    )


def robot_frame_error(pose_d: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Eqs. (3)-(4) in one call: the error of `pose` to `pose_d`, expressed in the robot frame."""
    pose = np.asarray(pose, dtype=float)
    return to_robot_frame(global_error(pose_d, pose), pose[..., 2])


def error_dynamics(
    e_r: np.ndarray, v_d: np.ndarray, omega_d: np.ndarray, v: np.ndarray, omega: np.ndarray
) -> np.ndarray:
    """Eq. (5)/(6): time derivative of the robot-frame error e_r for commands (V, Ω).

    ė_x = V_d cos e_θ - V + Ω e_y
    ė_y = V_d sin e_θ - Ω e_x
    ė_θ = Ω_d - Ω
    """
    e_r = np.asarray(e_r, dtype=float)
    ex, ey, eth = e_r[..., 0], e_r[..., 1], e_r[..., 2]
    return np.stack(
        [v_d * np.cos(eth) - v + omega * ey, v_d * np.sin(eth) - omega * ex, omega_d - omega],
        axis=-1,
    )
