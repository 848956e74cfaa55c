"""The plant contract: M robots that take (V, Ω) for one control period and report their pose."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from nnpid.robot import Robot


class PlantFailure(RuntimeError):
    """The plant cannot go on (NaN state, unstable physics step): the run has failed."""


@runtime_checkable
class Plant(Protocol):
    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        """Place M robots at `pose` (M, 3) and clear all internal state."""
        ...

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        """Apply the commands (M,) for dt seconds (zero-order hold)."""
        ...

    def pose(self) -> np.ndarray:
        """The pose (M, 3) the controller is given: true or measured, θ unwrapped."""
        ...

    def wheel_speeds(self) -> np.ndarray:
        """The wheel speeds (M, 2) as (left, right) in rad/s realised during the last step."""
        ...


@runtime_checkable
class FailingPlant(Plant, Protocol):
    """A batch plant that can stop single robots and go on with the others (the MuJoCo plant):
    ``failures`` maps each stopped robot's index to why, cleared by ``reset``; it raises
    PlantFailure only when no robot is left."""

    failures: dict[int, str]


def failures_of(plant: Plant) -> dict[int, str]:
    """A copy of `plant`'s ``failures`` (a FailingPlant), else none: every robot went on."""
    return dict(plant.failures) if isinstance(plant, FailingPlant) else {}


@runtime_checkable
class _Embodied(Protocol):
    robot: Robot


def robot_of(plant: Plant) -> Robot:
    """The robot `plant` turns commands into wheel speeds with (eq. 1): its ``robot`` (for a
    disturbed plant the nominal one, which a mismatch's true r and L differ from), else the
    paper's ``Robot()``."""
    return plant.robot if isinstance(plant, _Embodied) else Robot()


@runtime_checkable
class _Observed(Protocol):
    def true_pose(self) -> np.ndarray: ...


def true_pose_source(plant: Plant) -> Callable[[], np.ndarray]:
    """The method giving `plant`'s noise-free pose: ``true_pose`` if it has one, else ``pose``.

    Resolved once (a runtime protocol check is slow), then called every step.
    """
    return plant.true_pose if isinstance(plant, _Observed) else plant.pose


def true_pose_of(plant: Plant) -> np.ndarray:
    """The noise-free pose (M, 3) of `plant`: its ``true_pose()`` if it has one, else ``pose()``.

    Controllers see ``pose()`` (what the robot measures); errors are scored on the true pose.
    """
    return true_pose_source(plant)()
