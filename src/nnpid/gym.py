"""A Gymnasium environment for learning trajectory-tracking corrections: ``nnpid/Tracking-v0``.

The task of the paper's network (§3, eq. 9), posed for reinforcement learning: at each control
step k the agent sees the robot-frame error e_r of eq. (4) (from the pose the robot measures)
with the feedforward V_d, Ω_d, and chooses a correction a in [−1, 1]², scaled by the PID-TV's
limit u_max ([pid_tv] u_max, default 0.3 m/s and 2 rad/s): (ΔV, ΔΩ) = a ⊙ u_max; the robot is
commanded V = V_d + ΔV, Ω = Ω_d + ΔΩ for one period Δt. The PID-TV's own output is
a = −u_m / u_max (eq. 12), so the teacher is a policy of this environment
(examples/gym_policies.py runs it).

Reward: −δ_{k+1} − c (ΔV² + (L/2 ΔΩ)²), δ the position error of eq. (3) on the true pose after
the step, in m; c = `effort_weight` in s²/m weighs the correction as a wheel-rim speed. An
episode is one reference of the bench (bench/suite.py: `config.laps` laps of a closed path, one
pass of an open one) on one plant of the bench (kinematic with a disturbance of
plants/disturbances.py, or MuJoCo with [plant] kind); it is truncated at the reference's last
sample and terminated when δ exceeds `failure_threshold` (the bench's 0.5 m) or the plant fails.
``reset(seed=...)`` seeds the plant (noise, offset); the same seed gives the same episode.

    import gymnasium, nnpid.gym
    env = gymnasium.make("nnpid/Tracking-v0", path="lemniscate", disturbance="combined")
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from nnpid.bench.suite import reference
from nnpid.config import Config
from nnpid.errors import global_error, to_robot_frame
from nnpid.plants.base import Plant, PlantFailure, true_pose_source
from nnpid.trajectory.paths import path_points

ENV_ID = "nnpid/Tracking-v0"


class TrackingEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One robot tracking a path of the bench (module docstring).

    path: a name of trajectory/paths.py (default "paper", Table 2). disturbance: a scenario of
    the configured plant kind (Config.scenarios()). config: robot, timing, laps and plant kind
    (default: the paper's). effort_weight: c of the reward, s²/m. failure_threshold: δ in m
    that ends an episode.
    Observation (5,): e_r = (e_x, e_y, e_θ) in m, m, rad (e_θ wrapped; e_x, e_y within
    ±(failure_threshold + 1) m, which only a final observation could reach), then V_d in m/s,
    Ω_d in rad/s (within the reference's range).
    Action (2,): (ΔV, ΔΩ) / u_max, within [−1, 1].
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        path: str = "paper",
        disturbance: str = "nominal",
        config: Config | None = None,
        effort_weight: float = 0.1,
        failure_threshold: float = 0.5,
    ) -> None:
        self.config = config or Config()
        if disturbance not in self.config.scenarios():
            raise ValueError(f"disturbance: unknown {disturbance!r} (one of "
                             f"{', '.join(self.config.scenarios())})")  # fmt: skip
        if not (effort_weight >= 0 and failure_threshold > 0):
            raise ValueError("effort_weight must be >= 0 and failure_threshold > 0")
        self.path, self.disturbance = path, disturbance
        self.effort_weight, self.failure_threshold = effort_weight, failure_threshold
        self.reference = reference(self.config, path_points(path), self.config.laps)
        reach = failure_threshold + 1.0  # δ ends the episode before the errors get this far
        ref = self.reference
        self._box = spaces.Box(
            np.array([-reach, -reach, -np.pi, ref.v.min(), ref.omega.min()]),
            np.array([reach, reach, np.pi, ref.v.max(), ref.omega.max()]), dtype=np.float64,
        )  # fmt: skip
        self.observation_space = self._box
        self.scale = np.array(self.config.pid_tv.u_max, dtype=float)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self._plant: Plant | None = None
        self._k = 0

    def _observation(self) -> np.ndarray:
        assert self._plant is not None
        ref, k = self.reference, self._k
        pose = self._plant.pose()[0]
        e_r = to_robot_frame(global_error(ref.pose[k], pose), pose[2])
        obs = np.array([*e_r, ref.v[k], ref.omega[k]], dtype=np.float64)
        return np.clip(obs, self._box.low, self._box.high)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._plant = self.config.make_plant(self.disturbance)
        self._true_pose = true_pose_source(self._plant)
        plant_seed = int(self.np_random.integers(2**63 - 1))
        self._plant.reset(self.reference.pose[:1].copy(), seed=plant_seed)
        self._k = 0
        return self._observation(), {"t_s": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._plant is None:
            raise RuntimeError("call reset() before step()")
        ref, k = self.reference, self._k
        dv, domega = np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.scale
        try:
            with np.errstate(all="ignore"):
                self._plant.step(np.array([ref.v[k] + dv]), np.array([ref.omega[k] + domega]),
                                 ref.dt)  # fmt: skip
            failure = ""
        except PlantFailure as exc:
            failure = str(exc).splitlines()[0]
        self._k = k + 1
        pose = self._true_pose()[0]
        delta = float(np.hypot(*(ref.pose[k + 1, :2] - pose[:2])))
        if failure or not np.isfinite(delta):
            self._k = k  # the observation of the last valid step
            info = {"t_s": float(ref.t[k]), "failure": failure or "non-finite pose"}
            return self._observation(), -self.failure_threshold, True, False, info
        half = self.config.robot.track_width / 2
        reward = -delta - self.effort_weight * (dv**2 + (half * domega) ** 2)
        terminated = delta > self.failure_threshold
        truncated = self._k == ref.n_samples - 1
        info = {"t_s": float(ref.t[k + 1]), "delta_m": delta}
        return self._observation(), float(reward), bool(terminated), bool(truncated), info


gymnasium.register(id=ENV_ID, entry_point="nnpid.gym:TrackingEnv")
