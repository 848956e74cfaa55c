"""The controller contract: one tiny protocol every tracking controller implements.

Controllers are vectorised over robots: `pose` has shape (M, 3) and the command is a pair of
(M,) arrays. They know nothing of plants; the simulator calls them once per control period.

`reset(n_robots, seed=, keep_learned=)` starts a new episode for `n_robots` robots: every
internal state returns to its configured start: path index, integrators, filters, last
command, plans, solver warm starts, telemetry. A learning controller's network starts as
configured too (fresh weights drawn from `seed`, or its warm start), unless `keep_learned`:
then its learned state (weights, update count, random generator) carries over from the last
episode, as the laps of one training do; controllers that learn nothing ignore it. After
`reset`, the same commands for the same poses give the same episode, however many ran before
(`nnpid.check_controller` checks this).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from nnpid.trajectory.reference import Reference


@runtime_checkable
class Controller(Protocol):
    """`reset` starts a new episode (module docstring); `command` returns (V, Ω) for sample k."""

    name: str

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None: ...

    def command(
        self, k: int, pose: np.ndarray, ref: Reference
    ) -> tuple[np.ndarray, np.ndarray]: ...

    def telemetry(self) -> dict[str, np.ndarray]:
        """Internal signals of the last `command` call, each of shape (M, ...); may be empty."""
        ...
