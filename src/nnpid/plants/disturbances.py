"""Composable disturbances: Plant wrappers that make the ideal kinematic plant less ideal.

Each wrapper is a Plant around an inner plant and changes one thing: where the robot starts, what
the controller measures, how commands become wheel speeds, how wheels move the body, when and for
how long a command acts. They nest, e.g. ``OdometryNoise(Latency(KinematicPlant(robot)))``, and
:func:`make_plant` builds the benchmark's standard ones by name (docs/disturbances.md).

Conventions shared by every wrapper:

- ``robot`` is the inner plant's nominal :class:`~nnpid.robot.Robot`, whose eq. (1) turns a body
  command (V, Ω) into wheel speeds. Above :class:`ParameterMismatch` a (V, Ω) handed inwards is a
  pair of wheel speeds written through that robot, so wheel-level wrappers (:class:`WheelDynamics`,
  :class:`WheelSlip`) convert both ways exactly; :class:`ParameterMismatch` is the map from wheel
  speeds to the true body motion.
- ``true_pose()`` is the pose (M, 3) without measurement noise (:func:`true_pose_of`).
- Randomness: a random wrapper splits the seed given to ``reset`` into its own
  :class:`numpy.random.SeedSequence` and an independent integer seed for its inner plant
  (:func:`split_seed`), so nested wrappers — even two of the same kind — draw independent
  streams and the same seed reproduces a run. Robot i reads child i of the wrapper's sequence,
  so its draws do not depend on the batch size M. :class:`Jitter` is the exception: the batch
  shares one clock (``Plant.step`` takes one dt), so it draws one period per step for all robots.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np

from nnpid.names import DISTURBANCES
from nnpid.plants.base import Plant, true_pose_source
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot

_BLOCK = 256  # rows drawn at once from each robot's generator


class WheeledPlant(Plant, Protocol):
    """A Plant that carries the nominal Robot whose eq. (1) maps its (V, Ω) to wheel speeds."""

    @property
    def robot(self) -> Robot: ...


def split_seed(seed: int | None) -> tuple[np.random.SeedSequence, int]:
    """A wrapper's own SeedSequence and an independent integer seed for its inner plant."""
    own, inner = np.random.SeedSequence(seed).spawn(2)
    return own, int(inner.generate_state(1, np.uint64)[0])


class _RobotStreams:
    """Independent draws per robot: robot i reads child i of `seed`, whatever the batch size.

    Each call of :meth:`next` returns one row (M, width) of standard normal (``normal``) or
    uniform [0, 1) numbers. Every robot's generator is read in blocks of _BLOCK rows, so the
    Python loop over robots runs once per block, not once per step.
    """

    def __init__(
        self, seed: np.random.SeedSequence, n_robots: int, width: int, *, normal: bool
    ) -> None:
        self._rngs = [np.random.default_rng(child) for child in seed.spawn(n_robots)]
        self._shape = (_BLOCK, width)
        self._normal = normal
        self._block = np.empty((n_robots, 0, width))
        self._row = 0

    def next(self) -> np.ndarray:
        if self._row == self._block.shape[1]:
            if self._normal:
                rows = [rng.standard_normal(self._shape) for rng in self._rngs]
            else:
                rows = [rng.random(self._shape) for rng in self._rngs]
            self._block = np.stack(rows)
            self._row = 0
        self._row += 1
        return self._block[:, self._row - 1]

    def take(self, n: int) -> np.ndarray:
        """The next n rows (M, n, width) at once: the same numbers as n calls of :meth:`next`."""
        left = self._block[:, self._row :]
        if left.shape[1] >= n:
            self._row += n
            return left[:, :n]
        shape = (-(-(n - left.shape[1]) // _BLOCK) * _BLOCK, self._shape[1])
        if self._normal:
            rows = [rng.standard_normal(shape) for rng in self._rngs]
        else:
            rows = [rng.random(shape) for rng in self._rngs]
        self._block = np.concatenate([left, np.stack(rows)], axis=1)
        self._row = n
        return self._block[:, :n]


def _check(ok: bool, field: str, rule: str, value: object) -> None:
    if not ok:
        raise ValueError(f"{field} must be {rule}, got {value!r}")


def _check_count(value: int, field: str, minimum: int) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= minimum
    _check(ok, field, f"an integer >= {minimum}", value)


def step_substeps(plant: WheeledPlant, v: np.ndarray, omega: np.ndarray, h: float) -> None:
    """Step `plant` with each row of v, omega (S, M) in turn for h s: in one vectorised call if
    it has ``step_substeps`` (the kinematic plant and the wheel-level wrappers), else S calls."""
    fused = getattr(plant, "step_substeps", None)
    if fused is not None:
        fused(v, omega, h)
        return
    for row_v, row_omega in zip(v, omega, strict=True):
        plant.step(row_v, row_omega, h)


def _poses(pose: np.ndarray) -> np.ndarray:
    return np.array(pose, dtype=float).reshape(-1, 3)


# --------------------------------------------------------------------------- pure maths


def offset_pose(pose: np.ndarray, lateral: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """`pose` (M, 3) shifted `lateral` m to its left (robot-frame +y) and turned `heading` rad."""
    x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
    return np.column_stack(
        [x - lateral * np.sin(theta), y + lateral * np.cos(theta), theta + heading]
    )


def mismatched_velocity(
    v: np.ndarray, omega: np.ndarray, radius_scale: np.ndarray, track_scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Body motion of the true robot whose wheels turn at the nominal eq. (1) speeds for (V, Ω).

    With r_true = s_r r and L_true = s_L L the wheels (V ∓ L Ω / 2) / r give
    V_true = s_r V and Ω_true = (s_r / s_L) Ω. Inverse: the same map with 1/s_r and 1/s_L.
    """
    return radius_scale * v, radius_scale / track_scale * omega


def lag_substep(
    wheels: np.ndarray, target: np.ndarray, h: float, tau: float, max_accel: float
) -> np.ndarray:
    """Wheel speeds after h s of a first-order lag (time constant τ) towards `target`.

    The exact change (target − ω)(1 − e^(−h/τ)) is clipped to ±max_accel·h, i.e. the mean
    acceleration over the sub-step never exceeds max_accel (rad/s²).
    """
    change = (target - wheels) * -np.expm1(-h / tau)
    limit = max_accel * h
    # np.minimum(np.maximum(...)): np.clip, but 3× faster
    lagged: np.ndarray = wheels + np.minimum(np.maximum(change, -limit), limit)
    return lagged


def jittered_period(dt: float, sigma: float, rng: np.random.Generator) -> float:
    """dt + ε s with ε ~ N(0, σ²) truncated to a positive period (redrawn until dt + ε > 0)."""
    if dt <= 0:
        raise ValueError(f"jitter: the control period dt must be positive, got {dt!r}")
    while True:
        period = dt + sigma * float(rng.standard_normal())
        if period > 0:
            return period


def jittered_periods(dt: float, sigma: float, rng: np.random.Generator, n: int) -> np.ndarray:
    """n periods of :func:`jittered_period` in turn (the same numbers), drawn at once."""
    before = rng.bit_generator.state
    periods = dt + sigma * rng.standard_normal(n)
    if n and periods.min() <= 0:  # a redraw shifts the stream: draw one at a time instead
        rng.bit_generator.state = before
        periods = np.array([jittered_period(dt, sigma, rng) for _ in range(n)])
    return periods


# --------------------------------------------------------------------------- wrappers


class _Wrapper:
    """Delegates stepping and observing to `inner`; subclasses override what they disturb."""

    def __init__(self, inner: WheeledPlant) -> None:
        self.inner = inner
        self.robot: Robot = inner.robot
        self._inner_true_pose = true_pose_source(inner)

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self.inner.step(v, omega, dt)

    def pose(self) -> np.ndarray:
        return self.inner.pose()

    def wheel_speeds(self) -> np.ndarray:
        return self.inner.wheel_speeds()

    def true_pose(self) -> np.ndarray:
        return self._inner_true_pose()


class InitialOffset(_Wrapper):
    """The robot starts displaced from the pose it is reset to (a placement error).

    lateral: shift in m to the left of the start heading (robot-frame +y; negative: right).
    heading: rotation in rad, counter-clockwise positive.
    random_sign: if True, each robot's offset is mirrored (both signs flipped: right and
        clockwise) with probability 1/2, independently per robot from the seed; by default every
        robot starts at (+lateral, +heading), the benchmark's fixed case.
    """

    def __init__(
        self,
        inner: WheeledPlant,
        lateral: float = 0.2,
        heading: float = 0.3,
        *,
        random_sign: bool = False,
    ) -> None:
        super().__init__(inner)
        _check(math.isfinite(lateral), "offset.lateral", "a finite number of metres", lateral)
        _check(math.isfinite(heading), "offset.heading", "a finite number of radians", heading)
        self.lateral = lateral
        self.heading = heading
        self.random_sign = random_sign

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        own, inner_seed = split_seed(seed)
        start = _poses(pose)
        sign = np.ones(len(start))
        if self.random_sign:
            flip = _RobotStreams(own, len(start), 1, normal=False).next()[:, 0] < 0.5
            sign = np.where(flip, -1.0, 1.0)
        placed = offset_pose(start, sign * self.lateral, sign * self.heading)
        self.inner.reset(placed, seed=inner_seed)


class OdometryNoise(_Wrapper):
    """The measured pose is the true pose plus white Gaussian noise (localisation error).

    sigma_xy: standard deviation in m of the error of x and of y (each independent).
    sigma_theta: standard deviation in rad of the heading error.
    One draw per robot per control step (made in reset() and step()): pose() returns the same
    measurement until the next step; true_pose() is noise-free.
    """

    def __init__(
        self, inner: WheeledPlant, sigma_xy: float = 0.005, sigma_theta: float = 0.01
    ) -> None:
        super().__init__(inner)
        for field, value in (("sigma_xy", sigma_xy), ("sigma_theta", sigma_theta)):
            ok = math.isfinite(value) and value >= 0
            _check(ok, f"odometry_noise.{field}", "finite and >= 0", value)
        self.sigma_xy = sigma_xy
        self.sigma_theta = sigma_theta

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        own, inner_seed = split_seed(seed)
        self.inner.reset(pose, seed=inner_seed)
        self._streams = _RobotStreams(own, len(_poses(pose)), 3, normal=True)
        self._draw()

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self.inner.step(v, omega, dt)
        self._draw()

    def _draw(self) -> None:
        scale = np.array([self.sigma_xy, self.sigma_xy, self.sigma_theta])
        self._noise = scale * self._streams.next()

    def pose(self) -> np.ndarray:
        noisy: np.ndarray = self.inner.pose() + self._noise
        return noisy


class ParameterMismatch(_Wrapper):
    """The real wheel radius and track width differ from the nominal ones the controller uses.

    wheel_radius_scale: r_true / r_nominal, dimensionless (1.05: wheels 5 % larger, so the robot
        covers 5 % more distance per wheel turn).
    track_width_scale: L_true / L_nominal, dimensionless (0.95: wheels 5 % closer together, so
        the robot turns 1/0.95 times faster for the same wheel-speed difference).
    random: if True, each robot draws its scales uniformly in 1 ± |scale − 1| (independently per
        robot and per parameter, from the seed); by default every robot has the given scales.
    Commands are turned into wheel speeds with the nominal robot (eq. 1) and back into body motion
    with the true r and L (:func:`mismatched_velocity`); wheel_speeds() are the wheels' speeds.
    After reset, ``scales`` (M, 2) holds each robot's (wheel_radius_scale, track_width_scale).
    """

    def __init__(
        self,
        inner: WheeledPlant,
        wheel_radius_scale: float = 1.05,
        track_width_scale: float = 0.95,
        *,
        random: bool = False,
    ) -> None:
        super().__init__(inner)
        for field, value in (
            ("wheel_radius_scale", wheel_radius_scale),
            ("track_width_scale", track_width_scale),
        ):
            _check(0 < value < 2, f"mismatch.{field}", "in (0, 2)", value)
        self.wheel_radius_scale = wheel_radius_scale
        self.track_width_scale = track_width_scale
        self.random = random

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        own, inner_seed = split_seed(seed)
        self.inner.reset(pose, seed=inner_seed)
        scales = np.array([self.wheel_radius_scale, self.track_width_scale])
        n_robots = len(_poses(pose))
        if self.random:
            u = _RobotStreams(own, n_robots, 2, normal=False).next()
            self.scales = 1 + np.abs(scales - 1) * (2 * u - 1)
        else:
            self.scales = np.tile(scales, (n_robots, 1))

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self.inner.step(*mismatched_velocity(v, omega, self.scales[:, 0], self.scales[:, 1]), dt)

    def step_substeps(self, v: np.ndarray, omega: np.ndarray, h: float) -> None:
        true = mismatched_velocity(v, omega, self.scales[:, 0], self.scales[:, 1])
        step_substeps(self.inner, *true, h)

    def wheel_speeds(self) -> np.ndarray:
        v, omega = self.robot.body_velocity(self.inner.wheel_speeds())
        nominal = mismatched_velocity(v, omega, 1 / self.scales[:, 0], 1 / self.scales[:, 1])
        return self.robot.wheel_speeds(*nominal)


class WheelDynamics(_Wrapper):
    """The motors do not follow their set-points instantly.

    tau: time constant in s of each wheel's first-order lag towards its commanded speed.
    max_speed: saturation in rad/s of each wheel's speed (each wheel clipped on its own).
    max_accel: limit in rad/s² on each wheel's acceleration (30 rad/s² ≈ 1.4 m/s² of wheel
        rim for r = 0.0475 m: a small DC gear motor; inf: none).
    substeps: integration sub-steps per control period.
    The wheels start at rest. Each sub-step of h = dt/substeps moves the inner plant (a kinematic
    one, possibly behind WheelSlip/ParameterMismatch) for h s with the sub-step's mean wheel
    speeds (trapezoid); wheel_speeds() is their mean over the whole step (what encoders report).
    """

    def __init__(
        self,
        inner: WheeledPlant,
        tau: float = 0.1,
        max_speed: float = 10.0,
        max_accel: float = 30.0,
        *,
        substeps: int = 10,
    ) -> None:
        super().__init__(inner)
        _check(math.isfinite(tau) and tau > 0, "wheel_dynamics.tau", "finite and > 0", tau)
        _check(max_speed > 0, "wheel_dynamics.max_speed", "> 0", max_speed)
        _check(max_accel > 0, "wheel_dynamics.max_accel", "> 0", max_accel)
        _check_count(substeps, "wheel_dynamics.substeps", 1)
        self.tau = tau
        self.max_speed = max_speed
        self.max_accel = max_accel
        self.substeps = substeps

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        self.inner.reset(pose, seed=seed)
        self._wheels = np.zeros((len(_poses(pose)), 2))
        self._mean = self._wheels.copy()

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        target = np.clip(self.robot.wheel_speeds(v, omega), -self.max_speed, self.max_speed)
        h = dt / self.substeps
        total = np.zeros_like(self._wheels)
        means = np.empty((self.substeps, *self._wheels.shape))
        for i in range(self.substeps):  # the lag does not depend on the pose: wheels first
            after = lag_substep(self._wheels, target, h, self.tau, self.max_accel)
            means[i] = 0.5 * (self._wheels + after)
            total += means[i]
            self._wheels = after
        step_substeps(self.inner, *self.robot.body_velocity(means), h)
        self._mean = total / self.substeps

    def wheel_speeds(self) -> np.ndarray:
        return self._mean.copy()


class Latency(_Wrapper):
    """Each command reaches the motors `steps` control periods late (a FIFO).

    steps: delay in control periods (0: none). Until the first command arrives the motors get
    (V, Ω) = (0, 0): the robot was at rest before the run.
    """

    def __init__(self, inner: WheeledPlant, steps: int = 1) -> None:
        super().__init__(inner)
        _check_count(steps, "latency.steps", 0)
        self.steps = steps

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        self.inner.reset(pose, seed=seed)
        rest = np.zeros(len(_poses(pose)))
        self._queue = deque([(rest, rest)] * self.steps)

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self._queue.append((np.array(v, dtype=float), np.array(omega, dtype=float)))
        self.inner.step(*self._queue.popleft(), dt)


class WheelSlip(_Wrapper):
    """Each wheel rolls slower than it turns: its speed is reduced by a random slip fraction.

    max_slip: dimensionless; the fraction s is uniform in [0, max_slip], drawn independently per
    robot, per wheel and per step (0.10: up to 10 %, on average 5 % of the speed lost).
    wheel_speeds() are the effective (rolling) wheel speeds ω(1 − s).
    """

    def __init__(self, inner: WheeledPlant, max_slip: float = 0.10) -> None:
        super().__init__(inner)
        _check(0 <= max_slip <= 1, "slip.max_slip", "in [0, 1]", max_slip)
        self.max_slip = max_slip

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        own, inner_seed = split_seed(seed)
        self.inner.reset(pose, seed=inner_seed)
        self._streams = _RobotStreams(own, len(_poses(pose)), 2, normal=False)

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        slip = self.max_slip * self._streams.next()
        wheels = self.robot.wheel_speeds(v, omega) * (1 - slip)
        self.inner.step(*self.robot.body_velocity(wheels), dt)

    def step_substeps(self, v: np.ndarray, omega: np.ndarray, h: float) -> None:
        slip = self.max_slip * np.stack([self._streams.next() for _ in range(len(v))])
        wheels = self.robot.wheel_speeds(v, omega) * (1 - slip)
        step_substeps(self.inner, *self.robot.body_velocity(wheels), h)


class Jitter(_Wrapper):
    """The control period actually applied varies: each command is held for dt + ε seconds.

    sigma: standard deviation in s of ε ~ N(0, σ²), truncated so that dt + ε > 0
    (:func:`jittered_period`). One ε per step for the whole batch (it shares one clock); the
    periods are independent, so the plant's clock drifts from the reference's as a random walk.
    """

    def __init__(self, inner: WheeledPlant, sigma: float = 0.01) -> None:
        super().__init__(inner)
        _check(math.isfinite(sigma) and sigma >= 0, "jitter.sigma", "finite and >= 0", sigma)
        self.sigma = sigma

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        own, inner_seed = split_seed(seed)
        self.inner.reset(pose, seed=inner_seed)
        self._rng = np.random.default_rng(own)

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self.inner.step(v, omega, jittered_period(dt, self.sigma, self._rng))


# --------------------------------------------------------------------------- the benchmark's set

_WRAPPERS: dict[str, Callable[[WheeledPlant], WheeledPlant]] = {
    "offset": InitialOffset,
    "odometry_noise": OdometryNoise,
    "mismatch": ParameterMismatch,
    "wheel_dynamics": WheelDynamics,
    "latency": Latency,
    "slip": WheelSlip,
    "jitter": Jitter,
}

COMBINED_ORDER: tuple[str, ...] = (
    "mismatch",
    "slip",
    "wheel_dynamics",
    "jitter",
    "latency",
    "offset",
    "odometry_noise",
)
"""The layers of ``combined``, innermost first (the causal chain read from the robot outwards)."""


def make_plant(
    name: str, robot: Robot | None = None, offset: tuple[float, float] | None = None
) -> WheeledPlant:
    """A fresh plant with the benchmark's disturbance `name` (one of DISTURBANCES) at defaults.

    ``nominal`` is the bare KinematicPlant(robot); ``combined`` wraps it in every disturbance in
    COMBINED_ORDER. offset: (lateral m, heading rad) of the ``offset`` layer instead of its
    defaults. Raises ValueError for an unknown name.
    """
    if name not in DISTURBANCES:
        raise ValueError(f"unknown disturbance {name!r}; valid: {', '.join(DISTURBANCES)}")
    layers = {"nominal": (), "combined": COMBINED_ORDER}.get(name, (name,))
    plant: WheeledPlant = KinematicPlant(robot)
    for layer in layers:
        if layer == "offset" and offset is not None:
            plant = InitialOffset(plant, *offset)
        else:
            plant = _WRAPPERS[layer](plant)
    return plant
