"""`nn_pid_frozen`: a network trained by `nnpid train` driving alone (eq. 9), no teacher.

At each step the controller updates its own filtered error rate and clamped integral with the
PID-TV's state law (`PidStates`, conditional integration on its own clipping), feeds them with
e_r (eq. 4) and V_d, Ω_d to the network, clips u_n to the teacher's u_max and applies
V = V_d - u_n1, Ω = Ω_d - u_n2. The weights never change.
"""

from __future__ import annotations

import numpy as np

from nnpid.controllers.pid_tv import PidStates
from nnpid.errors import robot_frame_error
from nnpid.learning.model import Model, features
from nnpid.trajectory.reference import Reference


class NnFrozen:
    """The trained network as a controller (the Controller protocol of controllers/base.py)."""

    def __init__(self, model: Model, name: str = "nn_pid_frozen") -> None:
        self.model = model
        self.name = name
        self.reset()

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        self.states = PidStates(self.model.teacher, n_robots)
        self._u = np.zeros((n_robots, 2))

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        e_r = robot_frame_error(ref.pose[k], pose)
        states = self.states
        states.advance(e_r, ref.dt)
        raw = features(e_r, states.derivative, states.integral, ref.v[k], ref.omega[k])
        u_n = self.model.predict(raw)
        u_max = np.asarray(self.model.teacher.u_max)
        u = np.clip(u_n, -u_max, u_max)
        states.integrate(e_r, ref.dt, np.all(u == u_n, axis=1, keepdims=True))
        self._u = u
        return ref.v[k] - u[:, 0], ref.omega[k] - u[:, 1]

    def telemetry(self) -> dict[str, np.ndarray]:
        return {"u_n": self._u}
