"""The controller contract: one tiny protocol every tracking controller implements.

Controllers are vectorised over robots: `pose` has shape (M, 3) and the command is a pair of
(M,) arrays. They know nothing of plants; the simulator calls them once per control period.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from nnpid.trajectory.reference import Reference


@runtime_checkable
class Controller(Protocol):
    """`reset` clears all internal and learned state; `command` returns (V, Ω) for sample k."""

    name: str

    def reset(self, n_robots: int = 1, *, seed: int | None = None) -> None: ...

    def command(
        self, k: int, pose: np.ndarray, ref: Reference
    ) -> tuple[np.ndarray, np.ndarray]: ...

    def telemetry(self) -> dict[str, np.ndarray]:
        """Internal signals of the last `command` call, each of shape (M, ...); may be empty."""
        ...
