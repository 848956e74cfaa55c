"""Kanayama, Kimura, Miyazaki, Noguchi (1990), "A stable tracking control method for an
autonomous mobile robot", ICRA: the Lyapunov-based baseline

    V = V_d cos e_θ + K_x e_x,     Ω = Ω_d + V_d (K_y e_y + K_θ sin e_θ),

with (e_x, e_y, e_θ) the robot-frame error of eq. (4). Defaults are tuned for Δt = 0.1 s.
"""

from __future__ import annotations

import numpy as np
from pydantic.dataclasses import dataclass

from nnpid.errors import robot_frame_error
from nnpid.trajectory.reference import Reference
from nnpid.validation import STRICT, Positive


@dataclass(frozen=True, config=STRICT)
class KanayamaGains:
    """K_x in 1/s, K_y in 1/m², K_θ in 1/m."""

    k_x: Positive = 2.0
    k_y: Positive = 30.0
    k_theta: Positive = 8.0


class Kanayama:
    name = "kanayama"

    def __init__(self, gains: KanayamaGains | None = None) -> None:
        self.gains = gains or KanayamaGains()

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """Stateless: nothing to clear."""

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        e = robot_frame_error(ref.pose[k], pose)
        g, v_d = self.gains, ref.v[k]
        v = v_d * np.cos(e[:, 2]) + g.k_x * e[:, 0]
        omega = ref.omega[k] + v_d * (g.k_y * e[:, 1] + g.k_theta * np.sin(e[:, 2]))
        return v, omega

    def telemetry(self) -> dict[str, np.ndarray]:
        return {}
