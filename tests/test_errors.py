"""Tests for nnpid.errors: angle wrapping and the tracking-error model of eqs. (3)-(6).

The error dynamics are checked against a finite difference of the *true* robot-frame error of
two robots moving on their exact arcs, computed here with an independent closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import physical, rate
from hypothesis import example, given, settings
from hypothesis import strategies as st

from nnpid.errors import (
    error_dynamics,
    global_error,
    robot_frame_error,
    to_robot_frame,
    wrap_angle,
)

BELOW_MINUS_PI = float(np.nextafter(-np.pi, -np.inf))


def arc(pose: np.ndarray, v: float, omega: float, t: float) -> np.ndarray:
    """Closed-form pose after time t on eq. (2) with constant (V, Ω)."""
    x, y, th = pose
    if abs(omega * t) < 1e-6:
        # the closed form cancels badly here; the chord at the mean heading is exact to
        # O(V t (Ω t)^2 / 24) < 1e-17 m for the step sizes used below
        mid = th + 0.5 * omega * t
        return np.array([x + v * t * math.cos(mid), y + v * t * math.sin(mid), th + omega * t])
    th1 = th + omega * t
    return np.array(
        [
            x + v / omega * (math.sin(th1) - math.sin(th)),
            y - v / omega * (math.cos(th1) - math.cos(th)),
            th1,
        ]
    )


def true_robot_frame_error(pose_d: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """e_r = R(θ)^T (q_d - q) written out by hand (eqs. 3-4), heading error unwrapped."""
    dx, dy, dth = pose_d - pose
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, dth])


# --------------------------------------------------------------------------- wrap_angle


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (1.5 * math.pi, -0.5 * math.pi),
        (-1.5 * math.pi, 0.5 * math.pi),
        (2 * math.pi + 0.25, 0.25),
        (-4 * math.pi - 0.25, -0.25),
    ],
)
def test_wrap_angle_hand_values(angle, expected):
    assert float(wrap_angle(angle)) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    "angle",
    [
        BELOW_MINUS_PI,  # the float just below -π
        float(np.nextafter(np.pi, np.inf)),
        float(np.nextafter(np.pi, 0.0)),
        float(np.nextafter(-3 * np.pi, -np.inf)),
        -1e-17,
    ],
)
def test_wrap_angle_stays_in_half_open_interval_at_the_boundary(angle):
    w = float(wrap_angle(angle))
    assert -math.pi <= w < math.pi, f"wrap_angle({angle!r}) = {w!r} is outside [-π, π)"


@settings(max_examples=200)
@given(angle=physical(-1e3, 1e3))
@example(angle=BELOW_MINUS_PI)
def test_wrap_angle_in_interval_and_equal_modulo_two_pi(angle):
    w = float(wrap_angle(angle))
    assert -math.pi <= w < math.pi
    turns = (angle - w) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-12 * max(1.0, abs(angle)))


def test_wrap_angle_is_elementwise_on_arrays():
    a = np.array([[0.0, 7.0], [-7.0, 100.0]])
    w = wrap_angle(a)
    assert w.shape == (2, 2)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


# --------------------------------------------------------------------------- eqs. (3)-(4)


def test_eq3_global_error_is_desired_minus_actual_with_wrapped_heading():
    e = global_error(np.array([1.0, 2.0, 3.1]), np.array([0.5, 2.5, -3.1]))
    np.testing.assert_allclose(e, [0.5, -0.5, 6.2 - 2 * math.pi], atol=1e-15)


def test_eq3_global_error_does_not_modify_inputs():
    pose_d = np.array([[0.0, 0.0, 10.0]])
    pose = np.array([[0.0, 0.0, 0.0]])
    global_error(pose_d, pose)
    assert pose_d[0, 2] == 10.0 and pose[0, 2] == 0.0


def test_eq4_hand_worked_example():
    # θ = π/6, e = (1, 2, 0.3):  e_xr = cos θ + 2 sin θ = √3/2 + 1,  e_yr = -sin θ + 2 cos θ.
    e_r = to_robot_frame(np.array([1.0, 2.0, 0.3]), math.pi / 6)
    np.testing.assert_allclose(
        e_r, [math.sqrt(3) / 2 + 1, -0.5 + math.sqrt(3), 0.3], rtol=0, atol=1e-15
    )


def test_eq4_target_on_global_x_is_to_the_right_of_a_robot_facing_y():
    # Robot at the origin facing +y (θ = π/2); target at (1, 0): 1 m to its right, i.e. e_yr = -1.
    e_r = robot_frame_error(np.array([1.0, 0.0, math.pi / 2]), np.array([0.0, 0.0, math.pi / 2]))
    np.testing.assert_allclose(e_r, [0.0, -1.0, 0.0], atol=1e-15)


def test_eq4_target_ahead_is_positive_e_x():
    pose = np.array([1.0, 1.0, 0.8])
    target = pose + [2.0 * math.cos(0.8), 2.0 * math.sin(0.8), 0.0]
    np.testing.assert_allclose(robot_frame_error(target, pose), [2.0, 0.0, 0.0], atol=1e-15)


@settings(max_examples=60)
@given(
    ex=physical(-10, 10),
    ey=physical(-10, 10),
    eth=physical(-3, 3),
    theta=physical(-20, 20),
)
def test_eq4_rotation_preserves_norm_and_heading_error(ex, ey, eth, theta):
    e_r = to_robot_frame(np.array([ex, ey, eth]), theta)
    assert math.hypot(e_r[0], e_r[1]) == pytest.approx(math.hypot(ex, ey), rel=1e-12, abs=1e-12)
    assert e_r[2] == eth
    # R e_r gives e back (R orthogonal)
    c, s = math.cos(theta), math.sin(theta)
    back = [c * e_r[0] - s * e_r[1], s * e_r[0] + c * e_r[1]]
    np.testing.assert_allclose(back, [ex, ey], atol=1e-12)


def test_eq4_batched_over_robots():
    rng = np.random.default_rng(3)
    pose_d = rng.normal(size=(6, 3))
    pose = rng.normal(size=(6, 3))
    e_r = robot_frame_error(pose_d, pose)
    assert e_r.shape == (6, 3)
    for i in range(6):
        expected = true_robot_frame_error(pose_d[i], pose[i])
        expected[2] = (expected[2] + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(e_r[i], expected, atol=1e-14)


def test_eq4_single_desired_pose_broadcasts_over_robots():
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi]])
    e_r = robot_frame_error(np.array([2.0, 0.0, 0.0]), pose)
    np.testing.assert_allclose(e_r, [[2.0, 0.0, 0.0], [-1.0, 0.0, -math.pi]], atol=1e-15)


# --------------------------------------------------------------------------- eqs. (5)-(6)


def test_eq5_hand_example():
    # e_r = (0.1, -0.2, 0.3), V_d = 0.3, Ω_d = 0.5, V = 0.25, Ω = 0.4
    de = error_dynamics(np.array([0.1, -0.2, 0.3]), 0.3, 0.5, 0.25, 0.4)
    expected = [
        0.3 * math.cos(0.3) - 0.25 + 0.4 * (-0.2),
        0.3 * math.sin(0.3) - 0.4 * 0.1,
        0.5 - 0.4,
    ]
    np.testing.assert_allclose(de, expected, atol=1e-15)


def test_eq5_zero_error_and_matching_commands_is_an_equilibrium():
    de = error_dynamics(np.zeros(3), 0.3, -0.7, 0.3, -0.7)
    np.testing.assert_array_equal(de, np.zeros(3))


@settings(max_examples=60)
@given(
    pose_d=st.tuples(physical(-3, 3), physical(-3, 3), physical(-math.pi, math.pi)),
    offset=st.tuples(physical(-0.5, 0.5), physical(-0.5, 0.5), physical(-1.5, 1.5)),
    v_d=rate(-0.5, 0.5),
    omega_d=rate(-2, 2),
    v=rate(-0.5, 0.5),
    omega=rate(-2, 2),
)
def test_eq5_error_dynamics_equals_finite_difference_of_true_error(
    pose_d, offset, v_d, omega_d, v, omega
):
    q_d = np.array(pose_d)
    q = q_d + np.array(offset)
    e_r = true_robot_frame_error(q_d, q)
    h = 1e-5

    def e_at(t: float) -> np.ndarray:
        return true_robot_frame_error(arc(q_d, v_d, omega_d, t), arc(q, v, omega, t))

    fd = (e_at(h) - e_at(-h)) / (2 * h)
    np.testing.assert_allclose(error_dynamics(e_r, v_d, omega_d, v, omega), fd, atol=1e-6)


def test_eq6_matrix_form_equals_eq5():
    rng = np.random.default_rng(5)
    for _ in range(20):
        e_r = rng.normal(size=3)
        v_d, omega_d, v, omega = rng.normal(size=4)
        a = np.array([[0, omega, 0], [-omega, 0, 0], [0, 0, 0]])
        b = np.array([[math.cos(e_r[2]), 0], [math.sin(e_r[2]), 0], [0, 1]])
        c = np.array([[-1, 0], [0, 0], [0, -1]])
        eq6 = a @ e_r + b @ [v_d, omega_d] + c @ [v, omega]
        np.testing.assert_allclose(error_dynamics(e_r, v_d, omega_d, v, omega), eq6, atol=1e-14)


def test_eq5_batched_over_robots():
    rng = np.random.default_rng(6)
    e_r = rng.normal(size=(4, 3))
    v, omega = rng.normal(size=4), rng.normal(size=4)
    de = error_dynamics(e_r, 0.3, 0.2, v, omega)
    assert de.shape == (4, 3)
    for i in range(4):
        np.testing.assert_array_equal(de[i], error_dynamics(e_r[i], 0.3, 0.2, v[i], omega[i]))
