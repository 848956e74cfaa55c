"""Regulated Pure Pursuit (Macenski, Singh, Martín, Ginés 2023, "Regulated Pure Pursuit for Robot
Path Tracking", Autonomous Robots; the Nav2 `nav2_regulated_pure_pursuit_controller`), adapted to
track a time-parametrised reference.

Per robot and step, as in Nav2:

1. the path sample closest to the robot, searched in a window ahead of the last one (Nav2 prunes
   the plan up to the closest pose within `max_robot_pose_search_dist`);
2. the speed-scaled lookahead ℓ = clamp(|V| t_ℓ, ℓ_min, ℓ_max) with V the last command (or the
   fixed `lookahead_dist`, as Nav2 without `use_velocity_scaled_lookahead_dist`);
3. the carrot: the first path point ahead of the closest sample at distance ℓ from the robot
   (interpolated on the segment that crosses the circle; the window's last sample if none);
4. the curvature κ = 2 y_c / ℓ² of the arc through the carrot (x_c, y_c) in the robot frame;
5. the curvature heuristic: the speed is scaled by r / r_min where the arc's radius r is below
   r_min, never below the regulated minimum speed; the linear acceleration is limited,
   |V_k - V_k-1| <= a_max Δt; and Ω = V κ.

Added for trajectory tracking (Nav2 follows a path at a constant desired speed): the raw speed
is the reference's V_d,k plus an along-track correction k_s e_s, with e_s = s_d,k - s the arc
length from the robot's projection on the path to the time-indexed desired point, so the robot
keeps the trajectory's timing; the curvature heuristic then scales this raw speed. Ω is clipped to
±ω_max (Nav2 leaves that to its velocity smoother). Nav2's obstacle-cost and collision heuristics
(no costmap here), rotate-to-heading (it would stop the clock), approach-to-goal slow-down (V_d
already ends the motion) and reversing are left out.

Pure pursuit needs ℓ above the robot's distance to the path: if no path point lies on the
lookahead circle the carrot is the closest sample, the arc bends the robot perpendicular onto the
path and it overshoots. ℓ_min = 0.25 m therefore exceeds the benchmark's 0.2 m initial offset.

Never raises: a robot whose measured pose is not finite keeps its last command (telemetry
``pose_invalid``) and its path index. Telemetry, each with leading axis M: ``index`` (closest
sample), ``lookahead`` (ℓ, m), ``curvature`` (κ, 1/m), ``along_track_error`` (e_s, m), ``carrot``
((M, 2), m), ``pose_invalid`` (bool). docs/baselines.md gives the defaults and measurements.
"""

from __future__ import annotations

from typing import Annotated, ClassVar

import numpy as np
from pydantic import Field
from pydantic.dataclasses import dataclass

from nnpid.errors import to_robot_frame
from nnpid.trajectory.reference import Reference
from nnpid.validation import STRICT, NonNegative, Positive

# Nav2 RPP parameters (parameter_handler.cpp) this RPP does not have: no costmap, no
# rotate-to-heading, no approach slow-down, no reversing (module docstring, docs/baselines.md).
NAV2_LEFT_OUT = (
    "transform_tolerance", "rotate_to_heading_angular_vel", "min_approach_linear_velocity",
    "approach_velocity_scaling_dist", "max_allowed_time_to_collision_up_to_carrot",
    "min_distance_to_obstacle", "use_cost_regulated_linear_velocity_scaling",
    "cost_scaling_dist", "cost_scaling_gain", "inflation_cost_scaling_factor",
    "use_fixed_curvature_lookahead", "curvature_lookahead_dist", "use_rotate_to_heading",
    "rotate_to_heading_min_angle", "max_angular_accel", "use_cancel_deceleration",
    "cancel_deceleration", "allow_reversing", "max_robot_pose_search_dist",
    "interpolate_curvature_after_goal", "use_collision_detection", "stateful",
)  # fmt: skip
# The names before they were Nav2's (configuration files written for nnpid 0.1 use them).
RENAMED = {
    "v_max": "desired_linear_vel", "min_lookahead": "min_lookahead_dist",
    "max_lookahead": "max_lookahead_dist", "min_radius": "regulated_linear_scaling_min_radius",
    "min_speed": "regulated_linear_scaling_min_speed", "omega_max": "max_angular_vel",
    "accel_max": "max_linear_accel",
}  # fmt: skip


@dataclass(frozen=True, config=STRICT)
class RppParams:
    """Parameters of :class:`RegulatedPurePursuit`, named as Nav2's (defaults, Nav2's defaults
    and reasons: docs/baselines.md).

    Nav2's: desired_linear_vel: the bound on the raw speed in m/s (Nav2 drives at it; here V_d
    plus the along-track term, clipped to it).  lookahead_dist: ℓ in m when
    use_velocity_scaled_lookahead_dist is false; else ℓ = clamp(|V| lookahead_time,
    min_lookahead_dist, max_lookahead_dist) (s, m, m).  use_regulated_linear_velocity_scaling:
    the curvature heuristic on or off; regulated_linear_scaling_min_radius r_min (m) and
    regulated_linear_scaling_min_speed (m/s, the regulated speed's floor).
    nnpid's own (Nav2 leaves them to its velocity smoother or has none): along_track_gain k_s in
    1/s (0 gives Nav2's speed law on V_d alone), max_angular_vel: bound on |Ω| in rad/s,
    max_linear_accel: a_max in m/s² (Nav2 Foxy's name), search_window: path samples searched
    ahead of the last closest sample, for the closest sample and for the carrot (must span ℓ;
    Nav2: max_robot_pose_search_dist in m).
    """

    desired_linear_vel: Positive = 0.5
    lookahead_dist: Positive = 0.6
    min_lookahead_dist: Positive = 0.25
    max_lookahead_dist: Positive = 0.9
    lookahead_time: Positive = 0.6
    use_velocity_scaled_lookahead_dist: bool = True
    use_regulated_linear_velocity_scaling: bool = True
    regulated_linear_scaling_min_radius: Positive = 0.3
    regulated_linear_scaling_min_speed: NonNegative = 0.05
    along_track_gain: NonNegative = 2.0
    max_angular_vel: Positive = 2.0
    max_linear_accel: Positive = 1.0
    search_window: Annotated[int, Field(ge=2)] = 80
    # what an unknown key of [rpp] is (validation.describe): an old name or a Nav2 one left out
    UNKNOWN_KEYS: ClassVar[dict[str, str]] = {
        **{
            old: f"renamed {new!r} (Nav2's name, docs/baselines.md)" for old, new in RENAMED.items()
        },
        **dict.fromkeys(
            NAV2_LEFT_OUT, "a Nav2 parameter this RPP does not have (docs/baselines.md)"
        ),
    }

    def __post_init__(self) -> None:
        if self.max_lookahead_dist < self.min_lookahead_dist:
            raise ValueError(f"max_lookahead_dist: got {self.max_lookahead_dist!r}; expected >= "
                             f"min_lookahead_dist = {self.min_lookahead_dist!r}")  # fmt: skip

    def lookahead(self, speed: np.ndarray) -> np.ndarray:
        """ℓ for the measured speeds |V| (Nav2's getLookAheadDistance)."""
        if not self.use_velocity_scaled_lookahead_dist:
            return np.full(np.shape(speed), self.lookahead_dist)
        scaled = np.abs(speed) * self.lookahead_time
        lookahead: np.ndarray = np.clip(scaled, self.min_lookahead_dist, self.max_lookahead_dist)
        return lookahead


def regulated_speed(
    raw: np.ndarray, curvature: np.ndarray, min_radius: float, min_speed: float
) -> np.ndarray:
    """Nav2's curvature heuristic: raw (1 - |r - r_min| / r_min) where r = 1/|κ| < r_min, floored
    at min_speed and never above raw."""
    radius = 1.0 / np.maximum(np.abs(curvature), 1e-12)
    scaled = np.where(radius < min_radius, raw * radius / min_radius, raw)
    speed: np.ndarray = np.minimum(np.maximum(scaled, min_speed), raw)
    return speed


def arc_curvature(carrot_robot: np.ndarray) -> np.ndarray:
    """κ = 2 y_c / (x_c² + y_c²) of the arc from the robot through the carrot (robot frame)."""
    dist2 = np.sum(carrot_robot**2, axis=-1)
    return np.where(dist2 > 1e-3, 2 * carrot_robot[..., 1] / np.maximum(dist2, 1e-3), 0.0)


def circle_exit(start: np.ndarray, direction: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Largest t >= 0 with |start + t direction| = radius (the line leaving a circle at 0)."""
    a = np.maximum(np.sum(direction**2, axis=-1), 1e-300)
    b = np.sum(start * direction, axis=-1)
    c = np.sum(start**2, axis=-1) - radius**2
    t: np.ndarray = np.maximum((-b + np.sqrt(np.maximum(b**2 - a * c, 0.0))) / a, 0.0)
    return t


class RegulatedPurePursuit:
    """Nav2's Regulated Pure Pursuit with a time-keeping speed law, vectorised over M robots."""

    name = "rpp"

    def __init__(self, params: RppParams | None = None) -> None:
        self.params = params or RppParams()
        self.reset()

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """Start the path search at sample 0; the last command is set on the first call."""
        self._index = np.zeros(n_robots, dtype=int)
        self._last_v: np.ndarray | None = None
        self._last_omega = np.zeros(n_robots)
        self._telemetry: dict[str, np.ndarray] = {}

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        pose = np.asarray(pose, dtype=float)
        if self._last_v is None:  # before its first command the robot drives the feedforward
            self._last_v = np.full(len(pose), min(max(float(ref.v[k]), 0.0),
                                                  p.desired_linear_vel))  # fmt: skip
            self._last_omega = np.zeros(len(pose))
        valid = np.all(np.isfinite(pose), axis=1)
        pose = np.where(valid[:, None], pose, ref.pose[self._index])  # any finite stand-in
        self._index = np.where(valid, self._closest(pose, ref), self._index)
        lookahead = p.lookahead(self._last_v)
        carrot = self._carrot(pose, ref, lookahead)
        rel = np.column_stack([carrot - pose[:, :2], np.zeros(len(pose))])
        curvature = arc_curvature(to_robot_frame(rel, pose[:, 2])[:, :2])
        along = self._along_track_error(k, pose, ref)
        raw = np.clip(ref.v[k] + p.along_track_gain * along, 0.0, p.desired_linear_vel)
        v = raw
        if p.use_regulated_linear_velocity_scaling:
            v = regulated_speed(raw, curvature, p.regulated_linear_scaling_min_radius,
                                p.regulated_linear_scaling_min_speed)  # fmt: skip
        step = p.max_linear_accel * ref.dt
        v = np.clip(v, self._last_v - step, self._last_v + step)
        omega = np.clip(v * curvature, -p.max_angular_vel, p.max_angular_vel)
        v = np.where(valid, v, self._last_v)  # a non-finite measurement: hold the last command
        omega = np.where(valid, omega, self._last_omega)
        self._last_v, self._last_omega = v, omega
        self._telemetry = {"index": self._index.copy(), "lookahead": lookahead,
                           "curvature": curvature, "along_track_error": along,
                           "carrot": carrot, "pose_invalid": ~valid}  # fmt: skip
        return v.copy(), omega.copy()

    def telemetry(self) -> dict[str, np.ndarray]:
        return self._telemetry

    def _window(self, start: np.ndarray, ref: Reference) -> np.ndarray:
        """(M, W) sample indices from each robot's start, held at the last sample."""
        return np.minimum(start[:, None] + np.arange(self.params.search_window), ref.n_samples - 1)

    def _closest(self, pose: np.ndarray, ref: Reference) -> np.ndarray:
        """Closest path sample to each robot, searched forward from the last one."""
        window = self._window(self._index, ref)
        d2 = np.sum((ref.pose[window, :2] - pose[:, None, :2]) ** 2, axis=-1)
        closest: np.ndarray = window[np.arange(len(pose)), np.argmin(d2, axis=1)]
        return closest

    def _carrot(self, pose: np.ndarray, ref: Reference, lookahead: np.ndarray) -> np.ndarray:
        """The first point at distance ℓ from the robot on the path ahead of its closest sample.

        Interpolated on the segment that leaves the circle of radius ℓ; the closest sample itself
        if it is already outside; past the window's last sample (the path's end) the path is
        extended along that sample's heading, as Nav2's `interpolate_curvature_after_goal` does.
        """
        window = self._window(self._index, ref)
        pts, rows = ref.pose[window, :2], np.arange(len(pose))
        beyond = np.linalg.norm(pts - pose[:, None, :2], axis=-1) >= lookahead[:, None]
        found = beyond.any(axis=1)
        first = np.argmax(beyond, axis=1)
        inside = pts[rows, np.maximum(first - 1, 0)]
        segment = pts[rows, first] - inside
        heading = ref.pose[window[:, -1], 2]
        ray = np.column_stack([np.cos(heading), np.sin(heading)])
        start = np.where(found[:, None], inside, pts[:, -1])
        direction = np.where(found[:, None], segment, ray)
        t = circle_exit(start - pose[:, :2], direction, lookahead)
        t = np.where(found, np.where(first > 0, np.minimum(t, 1.0), 1.0), t)
        carrot: np.ndarray = start + t[:, None] * direction
        return carrot

    def _along_track_error(self, k: int, pose: np.ndarray, ref: Reference) -> np.ndarray:
        """e_s = s_d,k - s: arc length from the robot's projection to the desired point at k."""
        near = ref.pose[self._index]
        tangent = np.column_stack([np.cos(near[:, 2]), np.sin(near[:, 2])])
        s_robot = ref.s[self._index] + np.sum((pose[:, :2] - near[:, :2]) * tangent, axis=1)
        along: np.ndarray = ref.s[k] - s_robot
        return along
