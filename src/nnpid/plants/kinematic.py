"""The ideal plant: eq. (2) integrated exactly, with optional wheel-speed saturation."""

from __future__ import annotations

import numpy as np

from nnpid.robot import Robot, unicycle_path, unicycle_step


class KinematicPlant:
    """No slip, instant motors; wheel speeds are clipped to the robot's limit, if it has one."""

    def __init__(self, robot: Robot | None = None) -> None:
        self.robot = robot or Robot()
        self._pose = np.zeros((1, 3))
        self._wheels = np.zeros((1, 2))

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        self._pose = np.array(pose, dtype=float).reshape(-1, 3)
        self._wheels = np.zeros((len(self._pose), 2))

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        v, omega = self.robot.saturate(v, omega)
        self._wheels = self.robot.wheel_speeds(v, omega)
        self._pose = unicycle_step(self._pose, v, omega, dt)

    def step_substeps(self, v: np.ndarray, omega: np.ndarray, h: float) -> None:
        """:meth:`step` for each row of v, omega (S, M) in turn, h s each, in one call."""
        v, omega = self.robot.saturate(v, omega)
        self._wheels = self.robot.wheel_speeds(v[-1], omega[-1])
        self._pose = unicycle_path(self._pose, v, omega, h)[-1]

    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def wheel_speeds(self) -> np.ndarray:
        return self._wheels.copy()
