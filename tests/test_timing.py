"""Tests for the time parametrisations (paper §4, eqs. 13-15) and the sampled Reference.

Covers nnpid.trajectory.timing (paper_timing, profile_timing, speed_limit) and
nnpid.trajectory.reference (Reference, from_samples, consistent_feedforward, laps). Reference
values are recomputed here from the curve or from closed-form circles.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import physical, rate
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.config import Config, PathConfig
from nnpid.robot import Robot, unicycle_step
from nnpid.trajectory.nurbs import Nurbs, interpolate
from nnpid.trajectory.points import PAPER_POINTS
from nnpid.trajectory.reference import Reference, consistent_feedforward, from_samples
from nnpid.trajectory.timing import paper_timing, profile_timing, recorded_timing, speed_limit

DT, V_MAX = 0.1, 0.3  # paper §4


@pytest.fixture(scope="module")
def paper_curve() -> Nurbs:
    return interpolate(PAPER_POINTS, 3)


@pytest.fixture(scope="module")
def paper_ref(paper_curve: Nurbs) -> Reference:
    return paper_timing(paper_curve, DT, V_MAX)


@pytest.fixture(scope="module")
def open_curve() -> Nurbs:
    return interpolate(PAPER_POINTS[:7], 3)  # A1..A7: an open S-shaped path


def nurbs_circle(radius: float) -> Nurbs:
    """The NURBS Book's nine-point rational quadratic circle (Fig. 7.16), counter-clockwise."""
    square = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0)]
    weights = np.array([1.0, math.sqrt(0.5)] * 4 + [1.0])
    knots = np.array([0, 0, 0, 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1, 1, 1], dtype=float)
    return Nurbs(2, radius * np.array(square, dtype=float), weights, knots)


def circle_samples(radius: float, steps: int, dt: float, sign: float = 1.0, laps: int = 1):
    """Closed-form uniform samples of a circle about (0.3, -0.2): xy, θ, κ, s, and (V, Ω)."""
    omega = sign * 2 * math.pi / (steps * dt)
    k = np.arange(steps * laps + 1)
    phi = 0.4 + omega * dt * k
    xy = np.column_stack([0.3 + radius * np.cos(phi), -0.2 + radius * np.sin(phi)])
    theta = phi + sign * math.pi / 2
    kappa = np.full(len(k), sign / radius)
    s = radius * abs(omega) * dt * k
    return xy, theta, kappa, s, radius * abs(omega), omega


def tangent_angle(curve: Nurbs, u: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Tangent direction by second-order finite differences of curve.point (one-sided at ends)."""
    a, b = curve.domain
    u = np.asarray(u, dtype=float)
    lo, hi = np.clip(u - h, a, b), np.clip(u + h, a, b)
    d = (curve.point(hi) - curve.point(lo)) / (hi - lo)[:, None]
    start, end = u - a < h, b - u < h
    if np.any(start):
        us = u[start]
        d[start] = (-3 * curve.point(us) + 4 * curve.point(us + h) - curve.point(us + 2 * h)) / (
            2 * h
        )
    if np.any(end):
        ue = u[end]
        d[end] = (3 * curve.point(ue) - 4 * curve.point(ue - h) + curve.point(ue - 2 * h)) / (2 * h)
    return np.arctan2(d[:, 1], d[:, 0])


def wrapped(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a)))


def max_chord_speed(curve: Nurbs, steps: int, dt: float) -> float:
    a, b = curve.domain
    xy = curve.point(np.linspace(a, b, steps + 1))
    return float(np.max(np.hypot(*np.diff(xy, axis=0).T)) / dt)


# --------------------------------------------------------------------------- paper_timing


def test_eq13_paper_timing_speed_bound_on_table2_curve(paper_ref):
    assert paper_ref.v.max() <= V_MAX * (1 + 1e-9)
    chord = np.hypot(*np.diff(paper_ref.pose[:, :2], axis=0).T)
    assert chord.max() / DT <= V_MAX * (1 + 1e-12)
    assert np.all(paper_ref.v > 0)


def test_eq13_paper_timing_step_count_is_minimal(paper_curve, paper_ref):
    steps = paper_ref.n_samples - 1
    assert max_chord_speed(paper_curve, steps, DT) <= V_MAX * (1 + 1e-12)
    # every smaller count in a window below N violates V_dmax with some chord (recomputed here)
    for fewer in range(steps - 15, steps):
        assert max_chord_speed(paper_curve, fewer, DT) > V_MAX, f"{fewer} steps would suffice"


@pytest.mark.parametrize(("dt", "v_max"), [(0.1, 1.0), (0.5, 0.3), (0.05, 0.2)])
def test_eq13_paper_timing_minimal_for_other_settings(paper_curve, dt, v_max):
    ref = paper_timing(paper_curve, dt, v_max)
    steps = ref.n_samples - 1
    assert max_chord_speed(paper_curve, steps, dt) <= v_max * (1 + 1e-12)
    assert max_chord_speed(paper_curve, steps - 1, dt) > v_max
    assert ref.dt == dt


def test_eq13_paper_timing_feedforward_speed_bound_on_tight_circle():
    # A 0.1 m circle at V_dmax = 0.3 m/s turns Δθ ≈ 0.3 rad per step: the arc-length feedforward
    # V_d = chord / (Δt sinc(Δθ/2)) is then ~0.4 % above the chord speed paper_timing bounds.
    ref = paper_timing(nurbs_circle(0.1), DT, V_MAX)
    assert ref.v.max() <= V_MAX * (1 + 1e-9), (
        f"V_d reaches {ref.v.max():.6f} m/s > V_dmax = {V_MAX}"
    )


def test_paper_timing_samples_lie_on_curve_at_equal_parameter_steps(paper_curve, paper_ref):
    a, b = paper_curve.domain
    steps = paper_ref.n_samples - 1
    u = np.linspace(a, b, steps + 1)
    np.testing.assert_allclose(paper_ref.pose[:, :2], paper_curve.point(u), rtol=0, atol=1e-12)
    np.testing.assert_allclose(paper_ref.t, DT * np.arange(steps + 1), rtol=0, atol=1e-9)
    assert paper_ref.closed
    np.testing.assert_allclose(paper_ref.pose[-1, :2], PAPER_POINTS[0], atol=1e-12)
    np.testing.assert_allclose(paper_ref.pose[0, :2], PAPER_POINTS[0], atol=1e-12)


def test_paper_timing_interpolates_every_table2_point(paper_curve, paper_ref):
    xy = paper_ref.pose[:, :2]
    dist = np.min(np.linalg.norm(xy[None, :, :] - PAPER_POINTS[:, None, :], axis=-1), axis=1)
    # each via point lies within half a sample spacing (<= V_dmax Δt / 2) of some sample
    assert dist.max() <= 0.5 * V_MAX * DT + 1e-12


def test_paper_timing_heading_is_tangent_angle(paper_curve, paper_ref):
    a, b = paper_curve.domain
    u = np.linspace(a, b, paper_ref.n_samples)
    err = wrapped(paper_ref.pose[:, 2] - tangent_angle(paper_curve, u))
    assert np.abs(err).max() < 1e-6
    # θ_d is unwrapped: no jumps anywhere
    assert np.abs(np.diff(paper_ref.pose[:, 2])).max() < 1.0


def test_paper_timing_arc_length_is_cumulative(paper_curve, paper_ref):
    assert paper_ref.s[0] == 0.0
    assert np.all(np.diff(paper_ref.s) > 0)
    assert paper_ref.length == pytest.approx(paper_curve.arc_length(), rel=1e-12)
    chord = np.hypot(*np.diff(paper_ref.pose[:, :2], axis=0).T)
    assert np.all(np.diff(paper_ref.s) >= chord - 1e-15)  # arc >= chord


def test_eq14_eq15_omega_d_is_heading_change_of_curvature_integral(paper_curve, paper_ref):
    # Ω_d Δt = Δθ = ∫ κ ds over the step (eqs. 14-15 integrated): composite Simpson in the
    # parameter with 32 panels per step (κ' jumps at the knots, so convergence is slow: ~2e-7).
    a, b = paper_curve.domain
    steps, panels = paper_ref.n_samples - 1, 32
    uu = np.linspace(a, b, steps * panels + 1)
    f = paper_curve.curvature(uu) * paper_curve.speed(uu)
    weights = np.ones(panels + 1)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    per_step = np.column_stack([f[:-1].reshape(steps, panels), f[panels::panels]])
    dtheta = (uu[1] - uu[0]) / 3 * (per_step @ weights)
    np.testing.assert_allclose(paper_ref.omega[:-1] * DT, dtheta, rtol=0, atol=1e-6)
    u = np.linspace(a, b, steps + 1)
    np.testing.assert_allclose(paper_ref.kappa, paper_curve.curvature(u), rtol=1e-12)


def test_eq14_on_uniform_circle_omega_is_v_over_rho():
    xy, theta, kappa, s, v, omega = circle_samples(0.8, 120, DT)
    ref = from_samples(xy, theta, kappa, s, DT, closed=True)
    np.testing.assert_allclose(ref.v, v, rtol=1e-12)
    np.testing.assert_allclose(ref.omega, omega, rtol=1e-12)
    np.testing.assert_allclose(ref.omega, ref.v * ref.kappa, rtol=1e-12)


@pytest.mark.parametrize(
    ("name", "value"), [("dt", 0.0), ("dt", -0.1), ("dt", math.nan), ("v_max", 0.0),
                        ("v_max", -1.0), ("v_max", math.inf)]
)  # fmt: skip
def test_paper_timing_rejects_bad_dt_and_v_max(open_curve, name, value):
    with pytest.raises(ValueError, match=name):
        paper_timing(open_curve, **{name: value})


def test_paper_timing_open_curve_is_not_closed(open_curve):
    ref = paper_timing(open_curve)
    assert not ref.closed
    with pytest.raises(ValueError, match="closed"):
        ref.laps(2)


# --------------------------------------------------------------------------- direction changes


def sign_flips(kappa: np.ndarray) -> list[int]:
    """Indices k where sign(κ_k) differs from the last non-zero sign before k (zeros skipped)."""
    flips, last = [], 0
    for k, value in enumerate(kappa):
        sign = (float(value) > 0) - (float(value) < 0)
        if sign == 0:
            continue
        if last != 0 and sign != last:
            flips.append(k)
        last = sign
    return flips


def test_direction_changes_on_table2_curve_are_the_curvature_sign_flips(paper_ref):
    changes = paper_ref.direction_changes()
    assert changes.tolist() == sign_flips(paper_ref.kappa)
    assert len(changes) >= 2  # the path turns both clockwise and counter-clockwise
    for k in changes:
        assert paper_ref.kappa[k] * paper_ref.kappa[k - 1] <= 0


def test_direction_changes_hand_example_with_zero_curvature():
    kappa = np.array([1.0, 0.0, -1.0, -1.0, 0.0, 0.0, 2.0, 3.0, -1.0, 0.0])
    n = len(kappa)
    xy = np.column_stack([np.arange(n) * 0.01, np.zeros(n)])
    ref = from_samples(xy, np.zeros(n), kappa, xy[:, 0], DT, closed=False)
    assert ref.direction_changes().tolist() == [2, 6, 8] == sign_flips(kappa)


@settings(max_examples=40)
@given(st.lists(st.sampled_from([-2.0, -0.5, 0.0, 0.5, 2.0]), min_size=2, max_size=30))
def test_direction_changes_property(kappa):
    kappa = np.array(kappa)
    n = len(kappa)
    xy = np.column_stack([np.arange(n) * 0.01, np.zeros(n)])
    ref = from_samples(xy, np.zeros(n), kappa, xy[:, 0], DT, closed=False)
    assert ref.direction_changes().tolist() == sign_flips(kappa)


# --------------------------------------------------------------------------- feedforward


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_consistent_feedforward_carries_robot_along_exact_circle_for_a_lap(sign):
    xy, theta, kappa, s, _, _ = circle_samples(0.5, 157, DT, sign)
    ref = from_samples(xy, theta, kappa, s, DT, closed=True)
    pose = ref.pose[0].copy()
    for k in range(ref.n_samples - 1):
        pose = unicycle_step(pose, ref.v[k], ref.omega[k], DT)
        np.testing.assert_allclose(pose, ref.pose[k + 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose[:2], ref.pose[0, :2], atol=1e-12)  # back at the start
    assert pose[2] == pytest.approx(ref.pose[0, 2] + sign * 2 * math.pi, abs=1e-12)


def test_consistent_feedforward_one_step_residual_on_paper_path(paper_ref):
    ref = paper_ref
    nxt = unicycle_step(ref.pose[:-1], ref.v[:-1], ref.omega[:-1], ref.dt)
    pos = np.linalg.norm(nxt[:, :2] - ref.pose[1:, :2], axis=1)
    assert pos.max() < 1e-5
    np.testing.assert_allclose(nxt[:, 2], ref.pose[1:, 2], rtol=0, atol=1e-12)


@settings(max_examples=40)
@given(
    v=st.lists(physical(0.01, 1.0), min_size=2, max_size=6),
    omega=st.lists(rate(-3.0, 3.0), min_size=6, max_size=6),
    theta0=physical(-math.pi, math.pi),
)
def test_consistent_feedforward_recovers_arc_commands(v, omega, theta0):
    # Samples produced by chaining closed-form arcs: the feedforward must give back (V, Ω).
    omega = omega[: len(v)]
    pts = [np.array([0.1, 0.2, theta0])]
    for vk, wk in zip(v, omega, strict=True):
        x, y, th = pts[-1]
        th1 = th + wk * DT
        if abs(wk * DT) < 1e-4:  # the closed form cancels badly: chord at the mean heading
            mid, chord = th + 0.5 * wk * DT, vk * DT * (1 - (wk * DT) ** 2 / 24)
            step = [chord * math.cos(mid), chord * math.sin(mid)]
        else:
            r = vk / wk
            step = [r * (math.sin(th1) - math.sin(th)), -r * (math.cos(th1) - math.cos(th))]
        pts.append(np.array([x + step[0], y + step[1], th1]))
    pts = np.array(pts)
    v_ff, omega_ff = consistent_feedforward(pts[:, :2], pts[:, 2], DT)
    assert len(v_ff) == len(omega_ff) == len(pts)
    np.testing.assert_allclose(v_ff[:-1], v, rtol=1e-7)
    np.testing.assert_allclose(omega_ff[:-1], omega, rtol=1e-9, atol=1e-9)
    assert v_ff[-1] == v_ff[-2] and omega_ff[-1] == omega_ff[-2]  # last sample holds


def test_reference_rejects_inconsistent_lengths():
    xy, theta, kappa, s, _, _ = circle_samples(1.0, 20, DT)
    with pytest.raises(ValueError, match="kappa"):
        from_samples(xy, theta, kappa[:-1], s, DT, closed=True)
    with pytest.raises(ValueError, match="s has"):
        from_samples(xy, theta, kappa, s[:-2], DT, closed=True)


def test_from_samples_rejects_a_single_sample_with_value_error():
    xy, theta, kappa, s, _, _ = circle_samples(1.0, 20, DT)
    with pytest.raises(ValueError, match="two samples"):
        from_samples(xy[:1], theta[:1], kappa[:1], s[:1], DT, closed=True)


# --------------------------------------------------------------------------- laps


def check_two_laps(ref: Reference) -> None:
    two = ref.laps(2)
    per = ref.n_samples - 1
    assert two.n_samples == 2 * per + 1
    # time: uniform Δt across the seam
    np.testing.assert_allclose(np.diff(two.t), ref.dt, rtol=0, atol=1e-9)
    assert two.duration == pytest.approx(2 * ref.duration, rel=1e-12)
    # lap indices
    np.testing.assert_array_equal(two.lap[:per], 0)
    np.testing.assert_array_equal(two.lap[per:], 1)
    # poses: lap 1 repeats lap 0 shifted by the lap's total turn; θ continuous at the seam
    turn = ref.pose[-1, 2] - ref.pose[0, 2]
    np.testing.assert_allclose(two.pose[: per + 1], ref.pose, atol=1e-12)
    np.testing.assert_allclose(two.pose[per:, :2], ref.pose[:, :2], atol=1e-12)
    np.testing.assert_allclose(two.pose[per:, 2], ref.pose[:, 2] + turn, atol=1e-12)
    step = np.abs(np.diff(ref.pose[:, 2])).max()
    assert np.abs(np.diff(two.pose[:, 2])).max() <= step + 1e-12
    # arc length: continuous and doubled
    np.testing.assert_allclose(two.s[per:], ref.s + ref.length, atol=1e-12)
    assert np.all(np.diff(two.s) > 0)
    assert two.length == pytest.approx(2 * ref.length, rel=1e-12)
    # feedforward repeats, and still carries the robot across the seam
    np.testing.assert_array_equal(two.v[per:-1], ref.v[:-1])
    np.testing.assert_array_equal(two.omega[per:-1], ref.omega[:-1])
    nxt = unicycle_step(two.pose[:-1], two.v[:-1], two.omega[:-1], ref.dt)
    assert np.linalg.norm(nxt[:, :2] - two.pose[1:, :2], axis=1).max() < 1e-5
    np.testing.assert_allclose(nxt[:, 2], two.pose[1:, 2], atol=1e-12)


def test_laps_two_on_paper_path(paper_ref):
    check_two_laps(paper_ref)


def test_laps_two_on_circle_adds_a_full_turn():
    xy, theta, kappa, s, _, _ = circle_samples(0.5, 60, DT, -1.0)
    ref = from_samples(xy, theta, kappa, s, DT, closed=True)
    check_two_laps(ref)
    two = ref.laps(2)
    assert two.pose[-1, 2] - two.pose[0, 2] == pytest.approx(-4 * math.pi, abs=1e-12)
    # identical to sampling two laps of the circle directly
    xy2, theta2, kappa2, s2, _, _ = circle_samples(0.5, 60, DT, -1.0, laps=2)
    direct = from_samples(xy2, theta2, kappa2, s2, DT, closed=True)
    np.testing.assert_allclose(two.pose, direct.pose, atol=1e-12)
    np.testing.assert_allclose(two.v, direct.v, rtol=1e-12)
    np.testing.assert_allclose(two.t, direct.t, atol=1e-12)
    np.testing.assert_allclose(two.s, direct.s, atol=1e-12)


def test_laps_one_is_the_same_reference_and_bad_counts_raise(paper_ref):
    one = paper_ref.laps(1)
    np.testing.assert_array_equal(one.pose, paper_ref.pose)
    np.testing.assert_array_equal(one.t, paper_ref.t)
    with pytest.raises(ValueError, match="laps"):
        paper_ref.laps(0)


# --------------------------------------------------------------------------- profile_timing
# Discretisation tolerance: V_d and Ω_d are step averages of a profile built on a 1 mm arc-length
# grid, so they may exceed a limit by at most 0.5 %; accelerations by at most 2 %.

LIMIT_TOL, ACC_TOL = 5e-3, 2e-2

PROFILES = [
    ("closed", {"omega_max": 0.5}),
    ("closed", {"robot": Robot(max_wheel_speed=5.0)}),
    ("closed", {"v_max": 0.4, "a_max": 0.2, "omega_max": 0.8, "robot": Robot(max_wheel_speed=5.5)}),
    ("open", {}),
    ("open", {"a_max": 0.1}),
    ("open", {"a_max": 0.2, "omega_max": 0.3, "robot": Robot(max_wheel_speed=5.5)}),
]
PROFILE_IDS = [
    f"{kind}-"
    + ("-".join(f"{k}={getattr(v, 'max_wheel_speed', v)}" for k, v in kw.items()) or "defaults")
    for kind, kw in PROFILES
]


@pytest.fixture(scope="module")
def profiles(paper_curve, open_curve):
    curves = {"closed": paper_curve, "open": open_curve}
    return [profile_timing(curves[kind], **kw) for kind, kw in PROFILES]


@pytest.mark.parametrize("case", range(len(PROFILES)), ids=PROFILE_IDS)
def test_profile_timing_respects_speed_turn_rate_and_wheel_limits(profiles, case):
    kind, kw = PROFILES[case]
    ref = profiles[case]
    v_max = kw.get("v_max", 0.3)
    assert ref.dt == 0.1
    assert ref.v.max() <= v_max * (1 + LIMIT_TOL)
    assert np.all(ref.v[:-1] > 0)
    if "omega_max" in kw:
        assert np.abs(ref.omega).max() <= kw["omega_max"] * (1 + LIMIT_TOL)
    if "robot" in kw:
        robot = kw["robot"]
        wheels = np.abs(robot.wheel_speeds(ref.v, ref.omega))
        assert wheels.max() <= robot.max_wheel_speed * (1 + LIMIT_TOL)


@pytest.mark.parametrize("case", range(len(PROFILES)), ids=PROFILE_IDS)
def test_profile_timing_respects_acceleration_limit(profiles, case):
    _, kw = PROFILES[case]
    ref = profiles[case]
    a_max = kw.get("a_max", 0.5)
    acc = np.abs(np.diff(ref.v)) / ref.dt
    assert acc.max() <= a_max * (1 + ACC_TOL), f"|ΔV_d|/Δt reaches {acc.max():.4f} > {a_max}"


@pytest.mark.parametrize("case", range(len(PROFILES)), ids=PROFILE_IDS)
def test_profile_timing_samples_follow_the_curve(profiles, paper_curve, open_curve, case):
    kind, _ = PROFILES[case]
    curve = paper_curve if kind == "closed" else open_curve
    ref = profiles[case]
    assert ref.closed == (kind == "closed")
    np.testing.assert_allclose(ref.t, ref.dt * np.arange(ref.n_samples), atol=1e-9)
    a, b = curve.domain
    np.testing.assert_allclose(ref.pose[0, :2], curve.point(a), atol=1e-12)
    np.testing.assert_allclose(ref.pose[-1, :2], curve.point(b), atol=1e-12)
    assert ref.length == pytest.approx(curve.arc_length(), rel=1e-9)
    # the feedforward is the consistent one: exact steps carry the robot from sample to sample
    # (the residual is third order in the step and the curvature's rate of change: < 50 µm)
    nxt = unicycle_step(ref.pose[:-1], ref.v[:-1], ref.omega[:-1], ref.dt)
    assert np.linalg.norm(nxt[:, :2] - ref.pose[1:, :2], axis=1).max() < 5e-5
    np.testing.assert_allclose(nxt[:, 2], ref.pose[1:, 2], atol=1e-12)


@pytest.mark.parametrize("a_max", [0.5, 0.1])
def test_profile_timing_open_path_starts_and_ends_at_rest(open_curve, a_max):
    ref = profile_timing(open_curve, a_max=a_max)
    # from rest, at most ½ a_max Δt² is covered in the first period: V_d,0 <= a_max Δt / 2
    bound = 0.5 * a_max * ref.dt * (1 + ACC_TOL)
    assert ref.v[0] <= bound, f"V_d,0 = {ref.v[0]:.5f} > {bound:.5f}"
    assert ref.v[-2] <= bound, f"V_d,N-1 = {ref.v[-2]:.5f} > {bound:.5f}"


def test_profile_timing_closed_path_does_not_stop_at_the_seam(profiles):
    ref = profiles[0]
    assert ref.v[0] > 0.2
    assert abs(ref.v[0] - ref.v[-2]) <= 0.5 * ref.dt  # within one period of a_max = 0.5


def test_profile_timing_without_limits_runs_at_v_max(paper_curve):
    ref = profile_timing(paper_curve, v_max=0.25)
    np.testing.assert_allclose(ref.v, 0.25, rtol=LIMIT_TOL)
    assert ref.duration == pytest.approx(paper_curve.arc_length() / 0.25, abs=ref.dt)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("dt", 0.0),
        ("dt", -0.1),
        ("dt", math.nan),
        ("v_max", 0.0),
        ("v_max", -0.3),
        ("v_max", math.inf),
        ("a_max", 0.0),
        ("omega_max", -1.0),
        ("resolution", 0.0),
    ],
)
def test_profile_timing_rejects_bad_parameters(open_curve, name, value):
    with pytest.raises(ValueError, match=name):
        profile_timing(open_curve, **{name: value})


def test_speed_limit_closed_form():
    robot = Robot(max_wheel_speed=6.0)
    kappa = np.array([0.0, 0.5, -1.0, 3.0, -10.0])
    got = speed_limit(kappa, 0.3, omega_max=0.8, robot=robot)
    expected = [
        min(0.3, 0.8 / abs(k) if k else math.inf, 6.0 * 0.0475 / (1 + 0.15 * abs(k))) for k in kappa
    ]
    np.testing.assert_allclose(got, expected, rtol=1e-14)
    np.testing.assert_array_equal(speed_limit(kappa, 0.3), 0.3)


def _line_with_a_stop() -> tuple[np.ndarray, np.ndarray]:
    """0 -> 1.5 m at 0.25 m/s (0-6 s), 2 s standing at 1.5 m (a repeated point), 1.5 -> 3 m at
    0.5 m/s (8-11 s): the recording of a robot on the x axis."""
    x = np.array([0.0, 0.5, 1.0, 1.5, 1.5, 2.0, 2.5, 3.0])
    t = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 11.0])
    return np.column_stack([x, np.zeros_like(x)]), t


def test_recorded_timing_passes_each_point_at_its_time_and_stands_still_at_a_stop() -> None:
    points, t = _line_with_a_stop()
    curve = interpolate(np.unique(points, axis=0), 3)
    ref = recorded_timing(curve, points, t, DT)
    tk = np.arange(111) * DT  # 11 s is a whole number of periods: no stretching
    np.testing.assert_allclose(ref.t, tk, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.pose[:, 0], np.interp(tk, t, points[:, 0]), atol=1e-6)
    np.testing.assert_allclose(ref.pose[:, 1:], 0, atol=1e-9)
    expected_v = np.interp(tk + DT / 2, [0, 6, 6, 8, 8, 11], [0.25, 0.25, 0, 0, 0.5, 0.5])
    np.testing.assert_allclose(ref.v[:-1], expected_v[:-1], atol=1e-5)  # V_d from the times
    np.testing.assert_allclose(ref.omega, 0, atol=1e-9)


def test_recorded_timing_stretches_the_duration_to_whole_periods() -> None:
    points, t = _line_with_a_stop()
    curve = interpolate(np.unique(points, axis=0), 3)
    ref = recorded_timing(curve, points, t * 0.1 + 0.3, DT)  # 1.1 s -> 11 steps, from t = 0.3
    assert ref.n_samples == 12
    ref = recorded_timing(curve, points, t * 0.105, DT)  # 1.155 s -> 12 steps of 0.09625 s
    recorded = np.arange(13) * 1.155 / 12
    np.testing.assert_allclose(ref.pose[:, 0], np.interp(recorded, t * 0.105, points[:, 0]),
                               atol=1e-6)  # fmt: skip
    with pytest.raises(ValueError, match="less than one"):
        recorded_timing(curve, points, t * 1e-3, DT)


def test_a_timed_circle_gives_its_recorded_speed_and_drives_laps() -> None:
    """A lap of the unit circle recorded at 0.2 m/s every 0.1 s, interpolated (an approximation
    to 1 cm RMS would let the curvature itself vary by 5 %)."""
    phi = np.linspace(0, 2 * np.pi, 315)
    points = np.column_stack([np.cos(phi), np.sin(phi)])
    points[-1] = points[0]
    times = phi / 0.2
    config = Config(path=PathConfig(points=tuple(map(tuple, points.tolist())),
                                    times=tuple(times.tolist()), fit="interpolate"))  # fmt: skip
    ref = config.reference(config.curve())
    assert ref.closed and abs(ref.duration - 10 * np.pi) < DT
    np.testing.assert_allclose(ref.v, 0.2, atol=2e-3)
    np.testing.assert_allclose(ref.omega, 0.2, atol=3e-3)
    assert ref.laps(2).n_samples == 2 * ref.n_samples - 1


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"times": (0.0, 1.0)}, r"times: got 2 times; expected one per point \(no points\)"),
        (
            {"points": ((0, 0), (1, 0), (2, 1), (3, 0)), "times": (0.0, 1.0)},
            r"per point \(4 points",
        ),
        ({"points": ((0, 0), (1, 0), (2, 1), (3, 0)), "times": (0.0, 1.0, 1.0, 2.0)}, "strictly"),
    ],
)
def test_bad_path_times_name_the_field(changes, match) -> None:
    with pytest.raises(ValueError, match=match):
        PathConfig(**changes)
