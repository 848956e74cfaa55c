"""Feedforward alone: V = V_d, Ω = Ω_d, no feedback at all — the trivial baseline.

Any tracking controller's claim is measured against it: where feedforward alone already tracks
to within a small factor of a controller, the scenario says nothing about that controller.
"""

from __future__ import annotations

import numpy as np

from nnpid.trajectory.reference import Reference


class Feedforward:
    """Commands the reference's (V_d, Ω_d) to every robot, whatever its pose."""

    name = "feedforward"

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """Nothing to clear: the controller has no state."""

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        n = len(pose)
        return np.full(n, ref.v[k]), np.full(n, ref.omega[k])

    def telemetry(self) -> dict[str, np.ndarray]:
        return {}
