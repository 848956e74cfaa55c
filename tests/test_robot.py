"""Tests for nnpid.robot: the wheel <-> body maps of eq. (1), the exact step of eq. (2), limits.

Reference values come from hand-worked numbers, the closed-form circular arc of eq. (2) and
scipy's solve_ivp; never from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import physical, rate
from hypothesis import given, settings
from scipy.integrate import solve_ivp

from nnpid.robot import Robot, unicycle_step


def arc_closed_form(pose: np.ndarray, v: float, omega: float, t: np.ndarray) -> np.ndarray:
    """Eq. (2) integrated by hand for constant (V, Ω): a circular arc, shape (len(t), 3)."""
    x0, y0, th0 = pose
    th = th0 + omega * t
    x = x0 + (v / omega) * (np.sin(th) - np.sin(th0))
    y = y0 - (v / omega) * (np.cos(th) - np.cos(th0))
    return np.column_stack([x, y, th])


def iterate_steps(pose: np.ndarray, v: float, omega: float, dt: float, n: int) -> np.ndarray:
    """Poses after 0..n exact steps of unicycle_step, shape (n+1, 3)."""
    out = [np.asarray(pose, dtype=float)]
    for _ in range(n):
        out.append(unicycle_step(out[-1], v, omega, dt))
    return np.array(out)


def eq2_rhs(_t: float, q: np.ndarray, v: float, omega: float) -> list[float]:
    return [v * math.cos(q[2]), v * math.sin(q[2]), omega]


# --------------------------------------------------------------------------- eq. (1)


def test_robot_defaults_are_the_papers_dimensions():
    robot = Robot()
    assert robot.wheel_radius == 0.0475
    assert robot.track_width == 0.3
    assert robot.max_wheel_speed is None


def test_eq1_body_velocity_hand_example_faster_right_wheel_turns_left():
    # r = 0.05, L = 0.4, ω_left = 2, ω_right = 4:  V = r(ω2+ω1)/2 = 0.15, Ω = r(ω2-ω1)/L = 0.25.
    robot = Robot(wheel_radius=0.05, track_width=0.4)
    v, omega = robot.body_velocity(np.array([2.0, 4.0]))
    assert v == pytest.approx(0.15, abs=1e-15)
    assert omega == pytest.approx(0.25, abs=1e-15)
    assert omega > 0  # REP-103: counter-clockwise positive


def test_eq1_faster_left_wheel_turns_clockwise():
    v, omega = Robot().body_velocity(np.array([5.0, 3.0]))
    assert v > 0
    assert omega < 0


def test_eq1_wheel_speeds_hand_example():
    # V = 0.3, Ω = 1, r = 0.05, L = 0.4: left = (0.3 - 0.2)/0.05 = 2, right = (0.3 + 0.2)/0.05 = 10.
    robot = Robot(wheel_radius=0.05, track_width=0.4)
    wheels = robot.wheel_speeds(0.3, 1.0)
    assert wheels.shape == (2,)
    np.testing.assert_allclose(wheels, [2.0, 10.0], rtol=0, atol=1e-13)


def test_eq1_pure_rotation_and_pure_translation():
    robot = Robot()
    np.testing.assert_allclose(robot.wheel_speeds(0.2, 0.0), [0.2 / 0.0475] * 2, rtol=1e-15)
    left, right = robot.wheel_speeds(0.0, 1.0)
    assert left == pytest.approx(-right, rel=1e-15)
    assert right == pytest.approx(0.5 * 0.3 / 0.0475, rel=1e-15)


@settings(max_examples=60)
@given(
    v=rate(-2, 2),
    omega=rate(-5, 5),
    r=physical(0.01, 0.5),
    track=physical(0.05, 1.0),
)
def test_eq1_round_trip_body_wheels_body(v, omega, r, track):
    robot = Robot(wheel_radius=r, track_width=track)
    v2, omega2 = robot.body_velocity(robot.wheel_speeds(v, omega))
    assert v2 == pytest.approx(v, abs=1e-12)
    assert omega2 == pytest.approx(omega, abs=1e-12)


@settings(max_examples=60)
@given(
    left=rate(-50, 50),
    right=rate(-50, 50),
    r=physical(0.01, 0.5),
    track=physical(0.05, 1.0),
)
def test_eq1_round_trip_wheels_body_wheels(left, right, r, track):
    robot = Robot(wheel_radius=r, track_width=track)
    wheels = robot.wheel_speeds(*robot.body_velocity(np.array([left, right])))
    np.testing.assert_allclose(wheels, [left, right], rtol=0, atol=1e-11)
    # and the right-wheel-faster convention: sign(Ω) == sign(ω_right - ω_left)
    _, omega = robot.body_velocity(np.array([left, right]))
    assert np.sign(omega) == np.sign(right - left)


def test_eq1_maps_are_batched():
    robot = Robot()
    rng = np.random.default_rng(1)
    v, omega = rng.normal(size=(4, 5)), rng.normal(size=(4, 5))
    wheels = robot.wheel_speeds(v, omega)
    assert wheels.shape == (4, 5, 2)
    v2, omega2 = robot.body_velocity(wheels)
    assert v2.shape == omega2.shape == (4, 5)
    np.testing.assert_allclose(v2, v, atol=1e-13)
    np.testing.assert_allclose(omega2, omega, atol=1e-13)


# --------------------------------------------------------------------------- Robot validation


@pytest.mark.parametrize("field", ["wheel_radius", "track_width"])
@pytest.mark.parametrize("value", [0.0, -0.1, math.nan, math.inf, -math.inf])
def test_robot_rejects_non_positive_or_non_finite_geometry(field, value):
    with pytest.raises(ValueError, match=field):
        Robot(**{field: value})


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_robot_rejects_bad_max_wheel_speed(value):
    with pytest.raises(ValueError, match="max_wheel_speed"):
        Robot(max_wheel_speed=value)


# --------------------------------------------------------------------------- eq. (2)


@pytest.mark.parametrize("theta0", [0.0, 0.7, -2.5, math.pi])
def test_eq2_exact_step_straight_line(theta0):
    pose0 = np.array([0.3, -1.2, theta0])
    v, dt, n = 0.25, 0.1, 400
    poses = iterate_steps(pose0, v, 0.0, dt, n)
    t = np.arange(n + 1) * dt
    np.testing.assert_allclose(poses[:, 0], 0.3 + v * t * math.cos(theta0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses[:, 1], -1.2 + v * t * math.sin(theta0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(poses[:, 2], theta0)


@pytest.mark.parametrize(
    ("v", "omega", "theta0"),
    [(0.3, 0.7, 0.0), (0.3, -0.7, 1.1), (-0.2, 1.3, -2.0), (0.5, 3.0, 2.9)],
)
def test_eq2_exact_step_matches_closed_form_circle(v, omega, theta0):
    pose0 = np.array([1.0, -0.5, theta0])
    dt, n = 0.1, 500  # 50 s: several full turns
    poses = iterate_steps(pose0, v, omega, dt, n)
    expected = arc_closed_form(pose0, v, omega, np.arange(n + 1) * dt)
    np.testing.assert_allclose(poses, expected, rtol=0, atol=1e-12)


def test_eq2_single_large_step_matches_closed_form_circle():
    # One step covering more than a half turn: the sinc form must still be exact.
    pose0 = np.array([0.2, 0.1, 0.4])
    out = unicycle_step(pose0, 0.4, 2.0, 2.0)  # Ω Δt = 4 rad
    np.testing.assert_allclose(
        out, arc_closed_form(pose0, 0.4, 2.0, np.array([2.0]))[0], atol=1e-14
    )


@pytest.mark.parametrize("omega", [1e-12, -1e-12, 1e-300, 0.0])
def test_eq2_small_omega_is_continuous_with_straight_line(omega):
    pose0 = np.array([0.5, 0.25, 0.9])
    v, dt, n = 0.3, 0.1, 100
    poses = iterate_steps(pose0, v, omega, dt, n)
    t = np.arange(n + 1) * dt
    line = np.column_stack(
        [0.5 + v * t * math.cos(0.9), 0.25 + v * t * math.sin(0.9), 0.9 + omega * t]
    )
    # deviation of the arc from the line is ~ V Ω t^2 / 2 <= 1.5e-11 m
    np.testing.assert_allclose(poses, line, rtol=0, atol=1e-10)
    assert np.all(np.isfinite(poses))


def test_eq2_step_is_continuous_in_omega_across_zero():
    pose0 = np.array([0.0, 0.0, 0.3])
    steps = [unicycle_step(pose0, 0.3, w, 0.1) for w in (-1e-9, -1e-15, 0.0, 1e-15, 1e-9)]
    for s in steps:
        np.testing.assert_allclose(s[:2], steps[2][:2], rtol=0, atol=1e-11)


@settings(max_examples=30)
@given(
    v=rate(-1, 1),
    omega=rate(-3, 3),
    theta=physical(-math.pi, math.pi),
    dt=physical(0.01, 1.0),
)
def test_eq2_exact_step_matches_solve_ivp(v, omega, theta, dt):
    pose0 = np.array([0.4, -0.3, theta])
    sol = solve_ivp(
        eq2_rhs, (0.0, dt), pose0, args=(v, omega), method="DOP853", rtol=1e-10, atol=1e-12
    )
    np.testing.assert_allclose(unicycle_step(pose0, v, omega, dt), sol.y[:, -1], atol=1e-9)


def test_eq2_batched_shapes_match_single_steps():
    rng = np.random.default_rng(7)
    poses = rng.normal(size=(5, 3))
    v = rng.uniform(-0.5, 0.5, size=5)
    omega = rng.uniform(-2, 2, size=5)
    omega[2] = 0.0
    out = unicycle_step(poses, v, omega, 0.1)
    assert out.shape == (5, 3)
    for i in range(5):
        np.testing.assert_array_equal(out[i], unicycle_step(poses[i], v[i], omega[i], 0.1))
        expected = (
            arc_closed_form(poses[i], v[i], omega[i], np.array([0.1]))[0]
            if omega[i] != 0
            else poses[i]
            + [0.1 * v[i] * math.cos(poses[i, 2]), 0.1 * v[i] * math.sin(poses[i, 2]), 0]
        )
        np.testing.assert_allclose(out[i], expected, atol=1e-14)


def test_eq2_scalar_command_broadcasts_over_batch_and_leading_axes():
    rng = np.random.default_rng(8)
    poses = rng.normal(size=(2, 4, 3))
    out = unicycle_step(poses, 0.2, 0.5, 0.1)
    assert out.shape == (2, 4, 3)
    np.testing.assert_array_equal(out[1, 3], unicycle_step(poses[1, 3], 0.2, 0.5, 0.1))


def test_eq2_does_not_modify_its_input():
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    before = pose.copy()
    unicycle_step(pose, np.array([0.1, 0.2]), np.array([0.3, 0.0]), 0.1)
    np.testing.assert_array_equal(pose, before)


# --------------------------------------------------------------------------- saturation


def test_saturate_hand_example_caps_peak_wheel_and_keeps_curvature():
    robot = Robot(max_wheel_speed=5.0)
    # V = 0.5, Ω = 2: wheels (0.5 ∓ 0.3)/0.0475 = 4.21, 16.84 -> scale 5/16.84
    v, omega = robot.saturate(np.array(0.5), np.array(2.0))
    scale = 5.0 / ((0.5 + 0.3) / 0.0475)
    assert float(v) == pytest.approx(0.5 * scale, rel=1e-14)
    assert float(omega) == pytest.approx(2.0 * scale, rel=1e-14)
    assert np.max(np.abs(robot.wheel_speeds(v, omega))) == pytest.approx(5.0, rel=1e-14)


def test_saturate_leaves_feasible_commands_alone():
    robot = Robot(max_wheel_speed=10.0)
    v, omega = robot.saturate(np.array([0.1, -0.2]), np.array([0.5, -0.3]))
    np.testing.assert_array_equal(v, [0.1, -0.2])
    np.testing.assert_array_equal(omega, [0.5, -0.3])


def test_saturate_without_limit_is_identity():
    v, omega = Robot().saturate(np.array([3.0, -4.0]), np.array([50.0, 0.0]))
    np.testing.assert_array_equal(v, [3.0, -4.0])
    np.testing.assert_array_equal(omega, [50.0, 0.0])


@settings(max_examples=60)
@given(
    v=rate(-3, 3),
    omega=rate(-20, 20),
    limit=physical(0.5, 30),
)
def test_saturate_caps_wheels_and_keeps_curvature_property(v, omega, limit):
    robot = Robot(max_wheel_speed=limit)
    vs, ws = robot.saturate(np.array([v]), np.array([omega]))
    peak_in = np.max(np.abs(robot.wheel_speeds(v, omega)))
    peak_out = np.max(np.abs(robot.wheel_speeds(vs, ws)))
    assert peak_out <= limit * (1 + 1e-12)
    if peak_in > limit:
        assert peak_out == pytest.approx(limit, rel=1e-12)
    else:
        assert vs[0] == v and ws[0] == omega
    # same direction of travel and the same curvature Ω/V: Ω_s V = Ω V_s, scale in [0, 1]
    assert ws[0] * v == pytest.approx(omega * vs[0], abs=1e-12)
    assert abs(vs[0]) <= abs(v) and abs(ws[0]) <= abs(omega)
    assert np.sign(vs[0]) in (0, np.sign(v))
    assert np.sign(ws[0]) in (0, np.sign(omega))


def test_saturate_is_batched_per_robot():
    robot = Robot(max_wheel_speed=5.0)
    v = np.array([0.1, 0.5, -0.5])
    omega = np.array([0.1, 2.0, 0.0])
    vs, ws = robot.saturate(v, omega)
    assert vs.shape == ws.shape == (3,)
    assert vs[0] == 0.1 and ws[0] == 0.1  # feasible robot untouched by its neighbours
    peaks = np.max(np.abs(robot.wheel_speeds(vs, ws)), axis=-1)
    np.testing.assert_allclose(peaks[1:], 5.0, rtol=1e-13)
