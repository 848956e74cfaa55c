"""Time parametrisations of a NURBS path (paper §4, eqs. 13-15) -> :class:`Reference`.

Two laws are offered:

* :func:`paper_timing` — the paper's: the curve is sampled at N+1 equally spaced parameter values
  u_k, one per control period Δt, so V_d = ΔS/Δt (eq. 13) varies with the parametric speed; N is
  the smallest count for which every V_d <= V_dmax. Ω_d = V_d/ρ (eqs. 14-15).
* :func:`profile_timing` — an arc-length velocity profile: the speed limit at each point is the
  least of V_max, Ω_max/|κ| and the wheel-speed limit r ω_max/(1 + |κ| L/2); a forward and a
  backward pass bound the acceleration; the curve is then sampled every Δt along that profile.
"""

from __future__ import annotations

import math

import numpy as np

from nnpid.robot import Robot
from nnpid.trajectory.nurbs import Nurbs
from nnpid.trajectory.reference import Reference, from_samples

MAX_TURN = math.pi / 2  # rad in one control period: more is a cusp (the path reverses on itself)
_MAX_GRID = 1 << 18  # profile grid cells at most (a path longer than 262 m gets cells > 1 mm)


class TooLong(ValueError):
    """A lap needs more control periods than the caller allows (its work budget, budget.py)."""

    def __init__(self, steps: float, dt: float) -> None:
        super().__init__(f"a lap needs {steps + 1:.4g} samples ({steps * dt:.4g} s)")
        self.samples, self.duration = steps + 1, steps * dt


def _check_length(steps: float, dt: float, max_samples: int | None) -> None:
    """`steps` control periods (a float: it may be huge or infinite) against max_samples."""
    if max_samples is not None and not steps + 1 <= max_samples:
        raise TooLong(steps, dt)


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def sample_curve(curve: Nurbs, u: np.ndarray, dt: float) -> Reference:
    """Sample `curve` at parameters u_k taken Δt apart in time; headings are tangent angles.

    A cusp, where the path reverses on itself (its tangent flips, e.g. a closed path through
    collinear points), is refused: the heading would turn by more than MAX_TURN in one step and
    the curvature is undefined there (C' = 0)."""
    d = curve.derivatives(u, order=1)
    theta = np.unwrap(np.arctan2(d[1][:, 1], d[1][:, 0]))
    with np.errstate(invalid="ignore", divide="ignore"):  # C' = 0: refused just below
        kappa = curve.curvature(u)
    turn = np.abs(np.diff(theta, append=theta[-1]))
    bad = np.flatnonzero((turn > MAX_TURN) | ~np.isfinite(kappa))
    if len(bad):
        k = bad[0]
        x, y = d[0][k]
        why = "the curve stops there (C' = 0, no heading)"
        if np.isfinite(kappa[k]):
            why = f"the heading turns {np.degrees(turn[k]):.0f}° in one step"
        raise ValueError(
            f"the path reverses on itself (a cusp) at ({x:.4g}, {y:.4g}) m, t = "
            f"{k * dt:.4g} s: {why} (move the way-points there apart)"
        )
    s = curve.arc_length_table(u)
    return from_samples(d[0], theta, kappa, s, dt, curve.closed)


def paper_timing(
    curve: Nurbs, dt: float = 0.1, v_max: float = 0.3, max_samples: int | None = None
) -> Reference:
    """Eq. (13): equal parameter steps, one per Δt; the fewest steps that keep V_d <= V_dmax.

    V_d is the consistent feedforward of the reference (the arc of each step, not its chord).
    More than `max_samples` samples (the count the peak parametric speed sets) raise TooLong
    before they are made.
    """
    _check_positive(dt=dt, v_max=v_max)
    a, b = curve.domain
    n = max(2, math.ceil(curve.arc_length() / (v_max * dt)))
    peak = float(np.max(curve.speed(np.linspace(a, b, 4097)))) * (b - a) / (v_max * dt)
    _check_length(max(n, peak), dt, max_samples)
    while True:
        _check_length(n, dt, max_samples)
        ref = sample_curve(curve, np.linspace(a, b, n + 1), dt)
        worst = float(ref.v.max())
        if worst <= v_max * (1 + 1e-12):
            return ref
        n = max(n + 1, math.ceil(n * worst / v_max))


def speed_limit(
    kappa: np.ndarray,
    v_max: float,
    omega_max: float | None = None,
    robot: Robot | None = None,
) -> np.ndarray:
    """Pointwise speed bound from V_max, Ω_max = V|κ| and the wheel-speed limit of the robot."""
    limit = np.full_like(kappa, v_max, dtype=float)
    ak = np.abs(kappa)
    if omega_max is not None:
        limit = np.minimum(limit, omega_max / np.maximum(ak, 1e-300))
    if robot is not None and robot.max_wheel_speed is not None:
        wheel = robot.max_wheel_speed * robot.wheel_radius / (1 + 0.5 * robot.track_width * ak)
        limit = np.minimum(limit, wheel)
    return limit


def _bound_acceleration(
    limit: np.ndarray, ds: np.ndarray, a_max: float, periodic: bool
) -> np.ndarray:
    """Forward/backward passes: v_{i+1}^2 <= v_i^2 + 2 a_max ds (both directions)."""
    v = limit.copy()
    rounds = 2 if periodic else 1
    n = len(v)
    for _ in range(rounds):
        for i in range(n - 1):
            v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2 * a_max * ds[i]))
        if periodic:
            v[0] = min(v[0], v[-1])
    for _ in range(rounds):
        for i in range(n - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * a_max * ds[i]))
        if periodic:
            v[-1] = min(v[-1], v[0])
    return v


def profile_timing(
    curve: Nurbs,
    dt: float = 0.1,
    v_max: float = 0.3,
    a_max: float = 0.5,
    omega_max: float | None = None,
    robot: Robot | None = None,
    v_start: float | None = None,
    v_end: float | None = None,
    resolution: float = 1e-3,
    max_samples: int | None = None,
) -> Reference:
    """Arc-length velocity profile with speed, acceleration, Ω and wheel-speed limits.

    A closed curve is driven periodically (no stop at the seam) unless v_start/v_end are given;
    an open one starts and ends at rest by default. The duration is rounded up to a whole number
    of control periods by slowing the whole profile uniformly, and slowed further (uniformly)
    until no step's feedforward exceeds V_max, Ω_max or the wheel limit (:func:`_excess`).
    The grid has cells of `resolution` metres (at most _MAX_GRID cells). More than
    `max_samples` samples raise TooLong before they are made.
    """
    _check_positive(dt=dt, v_max=v_max, a_max=a_max, resolution=resolution)
    if omega_max is not None:
        _check_positive(omega_max=omega_max)
    a, b = curve.domain
    length = curve.arc_length()
    _check_length(length / (v_max * dt), dt, max_samples)  # no lap is shorter
    m = min(max(64, math.ceil(length / resolution)), _MAX_GRID)
    u = np.linspace(a, b, m + 1)
    s = curve.arc_length_table(u)
    limit = speed_limit(curve.curvature(u), v_max, omega_max, robot)
    periodic = curve.closed and v_start is None and v_end is None
    if not periodic:
        limit[0] = min(limit[0], 0.0 if v_start is None else v_start)
        limit[-1] = min(limit[-1], 0.0 if v_end is None else v_end)
    v = _bound_acceleration(limit, np.diff(s), a_max, periodic)
    mean_v = 0.5 * (v[1:] + v[:-1])
    if np.any(mean_v <= 0):
        raise ValueError("the velocity profile stalls: a speed limit is zero somewhere on the path")
    ds = np.diff(s)
    t = np.concatenate([[0.0], np.cumsum(ds / mean_v)])
    _check_length(float(t[-1]) / dt, dt, max_samples)
    n = max(2, math.ceil(t[-1] / dt - 1e-9))
    while True:
        _check_length(n, dt, max_samples)
        tk = np.linspace(0.0, t[-1], n + 1)
        # constant acceleration within each grid cell: s = s_i + v_i τ + a_i τ²/2
        i = np.clip(np.searchsorted(t, tk, side="right") - 1, 0, len(ds) - 1)
        tau = tk - t[i]
        accel = (v[i + 1] ** 2 - v[i] ** 2) / (2 * ds[i])
        sk = np.minimum(s[i] + v[i] * tau + 0.5 * accel * tau**2, s[i + 1])
        ref = sample_curve(curve, np.interp(sk, s, u), dt)
        worst = _excess(ref, v_max, omega_max, robot)
        if worst <= 1 + 1e-12:
            return ref
        n = max(n + 1, math.ceil(n * worst))


def _excess(ref: Reference, v_max: float, omega_max: float | None, robot: Robot | None) -> float:
    """The largest ratio of the reference's feedforward to a limit (V_d, Ω_d, wheel speed).

    The profile bounds the speed along the curve; the feedforward of a step (chord over
    sinc(Δθ/2), eq. 13 with the arc) exceeds it where the curvature varies within the step, so
    profile_timing slows the whole lap until this is <= 1."""
    worst = float(np.max(ref.v)) / v_max
    if omega_max is not None:
        worst = max(worst, float(np.max(np.abs(ref.omega))) / omega_max)
    if robot is not None and robot.max_wheel_speed is not None:
        wheels = robot.wheel_speeds(ref.v, ref.omega)
        worst = max(worst, float(np.max(np.abs(wheels))) / robot.max_wheel_speed)
    return worst


def recorded_timing(
    curve: Nurbs,
    points: np.ndarray,
    times: np.ndarray,
    dt: float = 0.1,
    max_samples: int | None = None,
) -> Reference:
    """A timed path (a recording's own times): the reference is where the points were, when.

    Progress along the curve at the recorded time t_i is the share d_i / d_N of its arc length,
    d_i the distance along the recorded points up to point i (so a repeated point, a stop,
    holds the reference still), and linear in time between recorded points. The duration
    T = t_N − t_0 is stretched to the whole number n = ⌈T/Δt⌉ of control periods (by less than
    one Δt), so that the last sample is the last point. V_d and Ω_d are the consistent
    feedforward of these samples (eqs. 13–14 with the arc, trajectory/reference.py): the
    recorded speed, not a limit of [timing]. More than `max_samples` samples raise TooLong.
    """
    _check_positive(dt=dt)
    duration = float(times[-1] - times[0])
    steps = math.ceil(duration / dt - 1e-9)
    if duration < dt:
        raise ValueError(f"the path's times span {duration:.4g} s, less than one Δt = {dt:g} s")
    _check_length(steps, dt, max_samples)
    d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    a, b = curve.domain
    length = curve.arc_length()
    u = np.linspace(a, b, min(max(64, math.ceil(length / 1e-3)), _MAX_GRID) + 1)
    s = curve.arc_length_table(u)
    recorded = np.linspace(0.0, duration, steps + 1)  # the recorded time of sample k
    sk = np.interp(recorded, times - times[0], d / d[-1] * s[-1])
    return sample_curve(curve, np.interp(sk, s, u), dt)
