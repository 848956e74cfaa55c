"""Tests for nnpid.plants.disturbances: each wrapper's physical effect, seeding, composition.

Expected values come from closed forms (first-order lag 1 − e^(−t/τ), eq. (1) with the true
r and L, the offset geometry) or from the bare KinematicPlant driven with the same commands;
statistical checks use thousands of draws and tolerances of a few standard errors.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from conftest import physical, rate
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import truncnorm

from nnpid.controllers.pid_tv import PidTv
from nnpid.plants.base import Plant, true_pose_of
from nnpid.plants.disturbances import (
    COMBINED_ORDER,
    DISTURBANCES,
    InitialOffset,
    Jitter,
    Latency,
    OdometryNoise,
    ParameterMismatch,
    WheelDynamics,
    WheeledPlant,
    WheelSlip,
    make_plant,
)
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot, unicycle_path, unicycle_step
from nnpid.sim import simulate
from nnpid.trajectory.reference import Reference

ROBOT = Robot()
R, L = ROBOT.wheel_radius, ROBOT.track_width


def start(m: int) -> np.ndarray:
    """M robots at distinct poses."""
    k = np.arange(m)
    return np.column_stack([0.5 * k, -0.2 * k, 0.1 * k])


def drive(
    plant: Plant, v: float, omega: float, dt: float, n: int, m: int = 1, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Reset at start(m), hold (v, omega) for n steps: poses (n+1, M, 3) and wheels (n, M, 2)."""
    plant.reset(start(m), seed=seed)
    poses, wheels = [plant.pose()], []
    for _ in range(n):
        plant.step(np.full(m, v), np.full(m, omega), dt)
        poses.append(plant.pose())
        wheels.append(plant.wheel_speeds())
    return np.array(poses), np.array(wheels)


def distance(poses: np.ndarray) -> np.ndarray:
    """Length of each step's chord, (n, M)."""
    return np.hypot(*np.moveaxis(np.diff(poses[..., :2], axis=0), -1, 0))


def wheel_step(wheel_speed: float) -> tuple[float, float]:
    """(V, Ω) that asks both wheels for `wheel_speed` rad/s."""
    return R * wheel_speed, 0.0


# --------------------------------------------------------------------------- factory


def test_disturbance_names_in_order_and_each_builds_a_fresh_plant():
    assert DISTURBANCES == (
        "nominal",
        "offset",
        "odometry_noise",
        "mismatch",
        "wheel_dynamics",
        "latency",
        "slip",
        "jitter",
        "combined",
    )
    robot = Robot(wheel_radius=0.05, track_width=0.4)
    for name in DISTURBANCES:
        plant = make_plant(name, robot)
        assert isinstance(plant, Plant)
        assert plant.robot == robot
        assert make_plant(name, robot) is not plant
    assert type(make_plant("nominal")) is KinematicPlant
    assert type(make_plant("slip")) is WheelSlip


def test_combined_nests_every_wrapper_in_the_documented_order():
    layers = []
    plant = make_plant("combined")
    while not isinstance(plant, KinematicPlant):
        layers.append(type(plant))
        plant = plant.inner
    assert layers == [
        OdometryNoise,
        InitialOffset,
        Latency,
        Jitter,
        WheelDynamics,
        WheelSlip,
        ParameterMismatch,
    ]
    assert set(COMBINED_ORDER) == set(DISTURBANCES) - {"nominal", "combined"}


def test_unknown_disturbance_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown disturbance 'wind'") as info:
        make_plant("wind")
    for name in DISTURBANCES:
        assert name in str(info.value)


# --------------------------------------------------------------------------- initial offset


def test_initial_offset_places_the_robot_left_of_its_heading_and_turned():
    pose = np.array([[1.0, 2.0, 0.5], [-1.0, 0.0, -2.0]])
    plant = InitialOffset(KinematicPlant())
    plant.reset(pose, seed=0)
    moved = plant.pose()
    shift = moved[:, :2] - pose[:, :2]
    left = np.column_stack([-np.sin(pose[:, 2]), np.cos(pose[:, 2])])
    forward = np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    np.testing.assert_allclose(np.sum(shift * left, axis=1), 0.2, atol=1e-12)
    np.testing.assert_allclose(np.sum(shift * forward, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(moved[:, 2] - pose[:, 2], 0.3, atol=1e-12)
    np.testing.assert_array_equal(plant.true_pose(), moved)


def test_initial_offset_random_sign_mirrors_robots_independently_and_reproducibly():
    def offsets(m: int, seed: int) -> np.ndarray:
        plant = InitialOffset(KinematicPlant(), random_sign=True)
        plant.reset(np.zeros((m, 3)), seed=seed)
        return plant.pose()

    batch = offsets(64, seed=5)
    np.testing.assert_allclose(np.abs(batch[:, 1:]), [[0.2, 0.3]] * 64, atol=1e-12)
    assert np.all(np.sign(batch[:, 1]) == np.sign(batch[:, 2]))  # mirrored as a whole
    assert 10 < np.sum(batch[:, 2] > 0) < 54
    np.testing.assert_array_equal(offsets(64, seed=5), batch)
    np.testing.assert_array_equal(offsets(7, seed=5), batch[:7])  # robot i ignores M
    assert not np.array_equal(offsets(64, seed=6), batch)


# --------------------------------------------------------------------------- odometry noise


def test_odometry_noise_has_the_stated_std_zero_mean_and_a_noise_free_true_pose():
    m, n = 100, 200
    plant = OdometryNoise(KinematicPlant())
    measured, _ = drive(plant, 0.3, 0.2, 0.1, n, m=m)
    clean, _ = drive(KinematicPlant(), 0.3, 0.2, 0.1, n, m=m)
    np.testing.assert_allclose(plant.true_pose(), clean[-1], atol=1e-12)
    error = (measured - clean).reshape(-1, 3)  # 20 100 draws per component
    sigma = np.array([0.005, 0.005, 0.01])
    np.testing.assert_allclose(error.std(axis=0), sigma, rtol=0.03)
    assert np.all(np.abs(error.mean(axis=0)) < 4 * sigma / math.sqrt(len(error)))
    assert abs(np.corrcoef(error[:, 0], error[:, 1])[0, 1]) < 0.03
    np.testing.assert_array_equal(plant.pose(), plant.pose())  # one draw per step
    lag1 = np.corrcoef(error[:-m, 0], error[m:, 0])[0, 1]  # consecutive steps
    assert abs(lag1) < 0.03


def test_nested_noise_wrappers_draw_independent_streams():
    inner = OdometryNoise(KinematicPlant())
    outer = OdometryNoise(inner)
    outer.reset(np.zeros((2000, 3)), seed=1)
    inner_noise = inner.pose() - inner.true_pose()
    outer_noise = outer.pose() - inner.pose()
    np.testing.assert_array_equal(outer.true_pose(), np.zeros((2000, 3)))
    assert abs(np.corrcoef(inner_noise[:, 0], outer_noise[:, 0])[0, 1]) < 0.08
    total = outer.pose() - outer.true_pose()
    assert total[:, 0].std() == pytest.approx(math.sqrt(2) * 0.005, rel=0.05)


# --------------------------------------------------------------------------- mismatch


def test_mismatch_larger_wheels_drive_five_percent_further():
    plant = ParameterMismatch(KinematicPlant(), wheel_radius_scale=1.05, track_width_scale=1.0)
    poses, wheels = drive(plant, 0.3, 0.0, 0.1, 50, m=2)
    np.testing.assert_allclose(distance(poses).sum(axis=0), 1.05 * 0.3 * 5.0, rtol=1e-12)
    # the wheels turn at the nominal speeds for the command: V / r
    np.testing.assert_allclose(wheels, 0.3 / R, rtol=1e-12)


@pytest.mark.parametrize(("radius_scale", "track_scale"), [(1.0, 0.95), (1.05, 0.95), (0.97, 1.04)])
def test_mismatch_track_width_gives_the_predicted_heading_rate(radius_scale, track_scale):
    plant = ParameterMismatch(KinematicPlant(), radius_scale, track_scale)
    poses, wheels = drive(plant, 0.2, 0.5, 0.1, 30)
    rate = (poses[-1, 0, 2] - poses[0, 0, 2]) / 3.0
    # Ω_true = r_true (ω_R − ω_L) / L_true with the nominal wheels (ω_R − ω_L) = Ω L_nom / r_nom
    assert rate == pytest.approx(0.5 * radius_scale / track_scale, rel=1e-12)
    np.testing.assert_allclose(wheels[-1, 0], ROBOT.wheel_speeds(0.2, 0.5), rtol=1e-12)


def test_mismatch_random_scales_spread_per_robot_and_ignore_batch_size():
    def scales(m: int) -> np.ndarray:
        plant = ParameterMismatch(KinematicPlant(), random=True)
        plant.reset(np.zeros((m, 3)), seed=3)
        return plant.scales

    batch = scales(500)
    assert np.all((batch >= 0.95) & (batch <= 1.05))
    assert batch.min() < 0.951 and batch.max() > 1.049
    assert np.std(batch, axis=0) == pytest.approx([0.1 / math.sqrt(12)] * 2, rel=0.1)
    assert abs(np.corrcoef(batch[:, 0], batch[:, 1])[0, 1]) < 0.1
    np.testing.assert_array_equal(scales(4), batch[:4])
    plant = ParameterMismatch(KinematicPlant(), random=True)
    poses, _ = drive(plant, 0.3, 0.0, 0.1, 10, m=3, seed=3)
    np.testing.assert_allclose(distance(poses).sum(axis=0), 0.3 * batch[:3, 0], rtol=1e-12)


# --------------------------------------------------------------------------- wheel dynamics


def test_wheel_dynamics_reaches_63_percent_of_a_step_after_tau():
    dt = 0.001  # short control steps: each step's mean wheel speed is the instantaneous one
    _, wheels = drive(WheelDynamics(KinematicPlant()), *wheel_step(1.0), dt, 300)
    at = {t: wheels[round(t / dt) - 1, 0] for t in (0.1, 0.2, 0.3)}
    for t, value in at.items():
        np.testing.assert_allclose(value, 1 - math.exp(-t / 0.1), rtol=0.01)
    assert at[0.1] == pytest.approx(0.632, abs=0.005)


def test_wheel_dynamics_mean_over_a_period_and_the_motion_agree_with_the_lag():
    poses, wheels = drive(WheelDynamics(KinematicPlant()), *wheel_step(2.0), 0.1, 3)
    t0, t1 = np.arange(3) * 0.1, np.arange(1, 4) * 0.1
    mean = 2.0 * (1 - (np.exp(-t0 / 0.1) - np.exp(-t1 / 0.1)) / 1.0)  # (1/dt)∫ over each step
    np.testing.assert_allclose(wheels[:, 0, 0], mean, rtol=2e-3)
    np.testing.assert_allclose(distance(poses)[:, 0], R * wheels[:, 0, 0] * 0.1, rtol=1e-12)


def test_wheel_dynamics_saturates_each_wheel_at_max_speed():
    _, wheels = drive(WheelDynamics(KinematicPlant()), 1.5, 4.0, 0.1, 40)
    # asked: left (1.5 − 0.6)/r ≈ 18.9 rad/s, right (1.5 + 0.6)/r ≈ 44 rad/s; both capped
    assert np.all(np.abs(wheels) <= 10.0 + 1e-12)
    np.testing.assert_allclose(wheels[-1, 0], [10.0, 10.0], rtol=1e-6)


def test_wheel_dynamics_limits_the_acceleration():
    dt = 0.01
    _, wheels = drive(WheelDynamics(KinematicPlant()), 0.0, -8.0 * 2 * R / L, dt, 100)
    # left wheel asked +8 rad/s, right −8: the lag alone would start at 80 rad/s²
    rate = np.diff(wheels[:, 0], axis=0) / dt
    assert np.all(np.abs(rate) <= 30.0 + 1e-9)
    np.testing.assert_allclose(rate[:5], [[30.0, -30.0]] * 5, rtol=1e-9)  # limit binding
    np.testing.assert_allclose(wheels[-1, 0], [8.0, -8.0], rtol=1e-3)


@settings(max_examples=30)
@given(
    st.lists(st.tuples(rate(-1.0, 1.0), rate(-8.0, 8.0)), min_size=2, max_size=15),
    physical(0.02, 0.2),
)
def test_wheel_dynamics_never_exceeds_its_limits(commands, dt):
    plant = WheelDynamics(KinematicPlant(), tau=0.05, max_speed=6.0, max_accel=20.0)
    plant.reset(np.zeros((1, 3)))
    previous = np.zeros(2)
    for v, omega in commands:
        plant.step(np.array([v]), np.array([omega]), dt)
        wheels = plant.wheel_speeds()[0]
        assert np.all(np.abs(wheels) <= 6.0 + 1e-12)
        assert np.all(np.abs(wheels - previous) <= 20.0 * dt + 1e-9)
        previous = wheels


# --------------------------------------------------------------------------- latency


@pytest.mark.parametrize("steps", [0, 1, 3])
def test_latency_delays_the_response_by_exactly_its_steps(steps):
    v = np.r_[np.zeros(4), np.full(8, 0.3)]  # command step at k = 4
    omega = np.r_[np.zeros(4), np.full(8, 0.5)]
    delayed, ideal = Latency(KinematicPlant(), steps=steps), KinematicPlant()
    delayed.reset(start(2), seed=0)
    ideal.reset(start(2))
    moved_at, reference = [], []
    for k in range(len(v)):
        delayed.step(np.full(2, v[k]), np.full(2, omega[k]), 0.1)
        ideal.step(np.full(2, v[k]), np.full(2, omega[k]), 0.1)
        moved_at.append(delayed.wheel_speeds())
        reference.append(ideal.wheel_speeds())
    moved, expected = np.array(moved_at), np.array(reference)
    np.testing.assert_array_equal(moved[steps:], expected[: len(v) - steps])
    np.testing.assert_array_equal(moved[: 4 + steps], 0.0)  # at rest until the step arrives
    assert np.all(moved[4 + steps] != 0.0)


# --------------------------------------------------------------------------- slip


def test_slip_loses_half_max_slip_of_the_distance_on_average_and_never_speeds_up():
    m, n, v = 200, 50, 0.3
    poses, wheels = drive(WheelSlip(KinematicPlant()), v, 0.0, 0.1, n, m=m)
    ratio = distance(poses) / (v * 0.1)  # 10 000 steps
    # mean of 1 − (s_L + s_R)/2 with s ~ U[0, 0.1]: 0.95, standard error 0.1/sqrt(24 N) ≈ 2e-4
    assert ratio.mean() == pytest.approx(0.95, abs=1e-3)
    assert np.all(ratio <= 1.0 + 1e-12) and np.all(ratio >= 0.9 - 1e-12)
    commanded = v / R
    assert np.all(wheels <= commanded) and np.all(wheels >= 0.9 * commanded)
    assert np.mean(wheels / commanded) == pytest.approx(0.95, abs=1e-3)
    per_wheel = wheels.reshape(-1, 2)
    assert abs(np.corrcoef(per_wheel[:, 0], per_wheel[:, 1])[0, 1]) < 0.05


# --------------------------------------------------------------------------- jitter


def test_jitter_periods_have_the_stated_sigma_and_are_shared_by_the_batch():
    n = 3000
    poses, _ = drive(Jitter(KinematicPlant()), 1.0, 0.0, 0.1, n, m=3)
    period = distance(poses)  # at 1 m/s straight ahead the chord is the period in seconds
    np.testing.assert_allclose(period, period[:, :1] * np.ones(3), rtol=1e-12)
    assert period[:, 0].std() == pytest.approx(0.01, rel=0.05)
    assert abs(period[:, 0].mean() - 0.1) < 4 * 0.01 / math.sqrt(n)
    assert abs(np.corrcoef(period[:-1, 0], period[1:, 0])[0, 1]) < 0.06


def test_jitter_truncates_to_positive_periods():
    poses, _ = drive(Jitter(KinematicPlant(), sigma=0.2), 1.0, 0.0, 0.1, 2000)
    period = np.diff(poses[:, 0, 0])
    assert np.all(period > 0)
    # N(0.1, 0.2²) cut at 0 (= −σ/2 from the mean): the truncated mean ≈ 0.202 s
    truncated = truncnorm(-0.5, np.inf, loc=0.1, scale=0.2)
    assert period.mean() == pytest.approx(
        truncated.mean(), abs=4 * truncated.std() / math.sqrt(2000)
    )


# --------------------------------------------------------------------------- seeds and batches


def closed_loop(ref: Reference, m: int, seed: int) -> np.ndarray:
    run = simulate(PidTv(), make_plant("combined"), ref, n_robots=m, seed=seed)
    return run.pose


def test_same_seed_gives_identical_trajectories_and_another_seed_does_not(circle):
    first = closed_loop(circle, 2, seed=7)
    np.testing.assert_array_equal(closed_loop(circle, 2, seed=7), first)
    assert np.max(np.abs(closed_loop(circle, 2, seed=8) - first)) > 1e-3


def test_the_seed_reaches_every_random_layer_of_the_chain():
    def truth(seed: int) -> np.ndarray:
        plant = make_plant("combined")
        drive(plant, 0.3, 0.2, 0.1, 20, m=2, seed=seed)
        return true_pose_of(plant)  # slip and jitter act beneath the (outer) noise

    np.testing.assert_array_equal(truth(1), truth(1))
    assert np.max(np.abs(truth(2) - truth(1))) > 1e-4


def test_robots_of_a_batch_get_their_own_draws_independent_of_the_batch_size(circle):
    small, large = closed_loop(circle, 2, seed=4), closed_loop(circle, 5, seed=4)
    np.testing.assert_allclose(large[:2], small, atol=1e-9)
    for i in range(1, 5):
        assert np.max(np.abs(large[i] - large[0])) > 1e-3


def test_composition_with_m_robots_keeps_the_plant_contract():
    m = 5
    plant = make_plant("combined")
    plant.reset(start(m), seed=2)
    for _ in range(20):
        plant.step(np.full(m, 0.3), np.linspace(-0.5, 0.5, m), 0.1)
    assert plant.pose().shape == (m, 3)
    assert plant.wheel_speeds().shape == (m, 2)
    truth = true_pose_of(plant)
    assert truth.shape == (m, 3)
    assert np.all(np.abs(plant.pose() - truth) > 0)  # measured ≠ true
    innermost = plant
    while not isinstance(innermost, KinematicPlant):
        innermost = innermost.inner
    np.testing.assert_array_equal(truth, innermost.pose())


def test_true_pose_of_a_bare_plant_is_its_pose():
    plant = KinematicPlant()
    plant.reset(start(3))
    np.testing.assert_array_equal(true_pose_of(plant), start(3))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda p: InitialOffset(p, lateral=math.nan), "offset.lateral"),
        (lambda p: InitialOffset(p, heading=math.inf), "offset.heading"),
        (
            lambda p: OdometryNoise(p, sigma_xy=-1),
            "odometry_noise.sigma_xy must be finite and >= 0, got -1",
        ),
        (lambda p: OdometryNoise(p, sigma_theta=math.nan), "odometry_noise.sigma_theta"),
        (lambda p: ParameterMismatch(p, wheel_radius_scale=0.0), "mismatch.wheel_radius_scale"),
        (lambda p: ParameterMismatch(p, track_width_scale=2.5), "mismatch.track_width_scale"),
        (lambda p: WheelDynamics(p, tau=0.0), "wheel_dynamics.tau"),
        (lambda p: WheelDynamics(p, max_speed=-1.0), "wheel_dynamics.max_speed"),
        (lambda p: WheelDynamics(p, max_accel=math.nan), "wheel_dynamics.max_accel"),
        (lambda p: WheelDynamics(p, substeps=0), "wheel_dynamics.substeps"),
        (lambda p: Latency(p, steps=-1), "latency.steps"),
        (lambda p: Latency(p, steps=1.5), "latency.steps"),  # type: ignore[arg-type]
        (lambda p: WheelSlip(p, max_slip=1.2), "slip.max_slip"),
        (lambda p: Jitter(p, sigma=-0.01), "jitter.sigma"),
    ],
)
def test_bad_parameters_raise_naming_the_field(build, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        build(KinematicPlant())


# --------------------------------------------------------------------------- closed loop


def test_combined_disturbance_does_not_make_pid_tv_fail_on_a_circle(circle):
    plant = make_plant("combined")
    run = simulate(PidTv(), plant, circle, n_robots=4, seed=0)
    error = np.hypot(run.e[..., 0], run.e[..., 1])  # measured (noisy) position error
    assert error[:, 0].min() > 0.15  # it did start displaced
    settled = circle.t >= 10.0
    assert error[:, settled].max() < 0.1
    final = np.hypot(*(true_pose_of(plant)[:, :2] - circle.pose[-1, :2]).T)
    assert np.all(final < 0.05)  # and the true pose is on the path too


class _Unfused:
    """`plant` without ``step_substeps``: WheelDynamics then makes one step call per sub-step."""

    def __init__(self, plant: WheeledPlant) -> None:
        self.plant, self.robot = plant, plant.robot

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        self.plant.reset(pose, seed=seed)

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self.plant.step(v, omega, dt)

    def pose(self) -> np.ndarray:
        return self.plant.pose()

    def wheel_speeds(self) -> np.ndarray:
        return self.plant.wheel_speeds()


def test_fused_substeps_equal_one_call_per_substep_bit_for_bit() -> None:
    """WheelDynamics hands its sub-steps inwards in one vectorised call (slip, mismatch and the
    kinematic plant take them at once); the result is exactly the plain loop's."""
    robot = Robot(max_wheel_speed=6.5)  # the limit binds for some commands
    rng = np.random.default_rng(2)
    commands = rng.uniform([-0.1, -2.0], [0.5, 2.0], (300, 5, 2))
    start = rng.normal(0, 1, (5, 3))
    plants = [
        WheelDynamics(wrap(WheelSlip(ParameterMismatch(KinematicPlant(robot), random=True))))
        for wrap in (lambda p: p, _Unfused)
    ]
    for plant in plants:
        plant.reset(start, seed=4)
    for v, omega in commands.transpose(0, 2, 1):
        for plant in plants:
            plant.step(v, omega, 0.1)
        fused, loop = plants
        assert np.array_equal(fused.pose(), loop.pose())
        assert np.array_equal(fused.wheel_speeds(), loop.wheel_speeds())


@settings(max_examples=50)
@given(st.integers(1, 12), st.integers(1, 4), st.integers(0, 2**32 - 1))
def test_unicycle_path_is_repeated_unicycle_steps(steps: int, robots: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose = rng.normal(0, 2, (robots, 3))
    v, omega = rng.uniform(-1, 1, (steps, robots)), rng.uniform(-3, 3, (steps, robots))
    omega[rng.random((steps, robots)) < 0.2] = 0.0  # straight segments too
    path = unicycle_path(pose, v, omega, 0.01)
    for k in range(steps):
        pose = unicycle_step(pose, v[k], omega[k], 0.01)
        assert np.array_equal(path[k], pose)
