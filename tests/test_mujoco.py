"""Tests for the MuJoCo plant (nnpid.plants.mujoco) and its MJCF (nnpid.plants.mjcf).

Reference values: the kinematic plant (eqs. 1-2) for rolling without slip; Newton's law for a
torque-limited rolling robot, α = 2 τ_max / (m r² + 2 I_wheel) with I_wheel = ½ m_wheel r²;
the compiled MuJoCo model for where bodies are and what they weigh.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from nnpid.config import Config
from nnpid.controllers.registry import make_controller
from nnpid.errors import wrap_angle
from nnpid.metrics import summarize
from nnpid.parallel import available_cores, run_tasks
from nnpid.plants.base import Plant, PlantFailure, true_pose_of
from nnpid.plants.kinematic import KinematicPlant
from nnpid.plants.mjcf import CHASSIS, ROOT_JOINT, WHEELS, PhysicsParams, build_mjcf
from nnpid.plants.mujoco import (
    FORCE_LIMIT_SCALE,
    LOW_FRICTION,
    PHYSICS_SCENARIOS,
    SETTLE_TIME,
    MujocoPlant,
    make_mujoco_plant,
    scenario_params,
    validate_against_kinematics,
    wheel_slip,
)
from nnpid.robot import Robot, unicycle_step
from nnpid.sim import simulate
from nnpid.validation import describe

DT = 0.1


def drive(plant: MujocoPlant, commands: list[tuple[float, float]], start=None) -> np.ndarray:
    """Reset one robot at `start` (default the origin), apply the (V, Ω) commands in turn;
    true poses (K + 1, 3)."""
    plant.reset(np.zeros((1, 3)) if start is None else np.atleast_2d(start))
    poses = [plant.true_pose()[0]]
    for v, omega in commands:
        plant.step(np.array([v]), np.array([omega]), DT)
        poses.append(plant.true_pose()[0])
    return np.array(poses)


def body_id(model: mujoco.MjModel, name: str) -> int:
    return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))


# --------------------------------------------------------------------------- agreement with eq. (2)


def test_straight_and_turn_in_place_agree_with_kinematics_within_one_percent():
    """Target (1): 0.3 m/s and 1 rad/s for 5 s, measured after the 0.5 s servo transient."""
    out = validate_against_kinematics()
    assert abs(out["straight_speed_error_pct"]) < 1.0
    assert abs(out["turn_rate_error_pct"]) < 1.0
    assert out["straight_lateral_drift_m"] < 1e-6  # a symmetric robot drives straight


@pytest.mark.parametrize("r, track", [(0.0475, 0.3), (0.1, 0.5), (0.03, 0.2)])
def test_mjcf_puts_the_wheels_where_they_belong(r, track):
    robot = Robot(wheel_radius=r, track_width=track)
    plant = MujocoPlant(robot)
    model, data = plant.model, plant.batch.get_data(0)
    mujoco.mj_forward(model, data)
    chassis = body_id(model, CHASSIS)
    for wheel, side in zip(WHEELS, (1, -1), strict=True):
        b = body_id(model, wheel)
        assert model.body_parentid[b] == chassis
        np.testing.assert_allclose(model.body_pos[b], [0, side * track / 2, 0], atol=1e-12)
        tyre = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{wheel}_tyre"))
        assert model.geom_size[tyre][0] == pytest.approx(r)
        # Settled on the floor: the axle at height r (contacts sink well under a millimetre).
        assert data.xpos[b][2] == pytest.approx(r, abs=1e-3)
        assert data.xpos[b][1] == pytest.approx(side * track / 2, abs=1e-6)
    # Eq. (1) with this r and L: in-place turning and straight driving at the commanded rates.
    out = validate_against_kinematics(robot, speed=0.2, rate=1.0, duration=3.0)
    assert abs(out["turn_rate_error_pct"]) < 1.0
    assert abs(out["straight_speed_error_pct"]) < 1.0


def test_pose_is_the_simulated_body_not_the_kinematic_model():
    plant = MujocoPlant()
    commands = [(0.3, 0.5)] * 10
    poses = drive(plant, commands)
    qpos = plant.batch.qpos[0]
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, qpos[3:7])
    yaw = math.atan2(rotation[3], rotation[0])  # R[1, 0], R[0, 0] of the chassis' free joint
    np.testing.assert_allclose(plant.pose()[0, :2], qpos[:2], atol=1e-12)
    assert plant.pose()[0, 2] == pytest.approx(yaw, abs=1e-9)
    assert plant.pose()[0, 2] == pytest.approx(0.5, abs=0.05)  # 1 s at 0.5 rad/s
    assert isinstance(plant, Plant)
    np.testing.assert_array_equal(true_pose_of(plant), plant.pose())
    kinematic = KinematicPlant()
    kinematic.reset(np.zeros((1, 3)))
    for v, omega in commands:
        kinematic.step(np.array([v]), np.array([omega]), DT)
    gap = np.hypot(*(poses[-1, :2] - kinematic.pose()[0, :2]))
    assert 1e-3 < gap < 2e-2  # the servo transient, a few millimetres: not the ideal model


def test_wheel_slip_is_zero_for_rolling_motion():
    """wheel_slip of an exact eq. (2) step with the eq. (1) wheel turns vanishes."""
    robot = Robot()
    rng = np.random.default_rng(3)
    before = rng.uniform(-2, 2, (50, 3))
    v, omega = rng.uniform(-0.5, 0.5, 50), rng.uniform(-3, 3, 50)
    after = unicycle_step(before, v, omega, DT)
    turns = robot.wheel_speeds(v, omega) * DT
    np.testing.assert_allclose(wheel_slip(before, after, turns, robot, DT), 0, atol=1e-12)
    # A robot that did not move while its wheels turned slips at the full rim speed.
    still = wheel_slip(before, before, turns, robot, DT)
    np.testing.assert_allclose(still, robot.wheel_radius * turns / DT, atol=1e-12)


# --------------------------------------------------------------------------- scenarios


def test_scenario_registry_and_factory():
    assert list(PHYSICS_SCENARIOS) == ["nominal", "payload", "low_friction", "force_limit"]
    base = PhysicsParams()
    assert scenario_params("nominal") == base
    plants = {name: make_mujoco_plant(name) for name in PHYSICS_SCENARIOS}
    mass = {name: float(p.model.body_mass.sum()) for name, p in plants.items()}
    assert mass["nominal"] == pytest.approx(base.total_mass)
    assert mass["payload"] == pytest.approx(2 * base.total_mass)  # "doubled": twice the robot
    tyre = int(
        mujoco.mj_name2id(plants["nominal"].model, mujoco.mjtObj.mjOBJ_GEOM, "left_wheel_tyre")
    )
    assert plants["low_friction"].model.geom_friction[tyre][0] == pytest.approx(LOW_FRICTION)
    assert plants["nominal"].model.geom_friction[tyre][0] == pytest.approx(base.friction)
    limit = plants["force_limit"].model.actuator_forcerange[0]
    np.testing.assert_allclose(
        limit, [-1, 1] * np.array(FORCE_LIMIT_SCALE * base.servo_force_limit)
    )
    # Scenarios apply on top of the given base parameters.
    custom = replace(base, chassis_mass=4.0)
    assert make_mujoco_plant("low_friction", params=custom).params.chassis_mass == 4.0
    plant = make_mujoco_plant("nominal", robot=Robot(0.05, 0.4), odometry=True, n_robots=3)
    assert plant.pose().shape == (3, 3) and plant.odometry and plant.robot.track_width == 0.4
    with pytest.raises(ValueError, match="unknown physics scenario 'icy'; valid: nominal, "):
        make_mujoco_plant("icy")


def test_low_friction_slips_and_nominal_friction_does_not():
    """A step to 0.3 m/s from rest: the servos push 8.4 N per wheel, more than μ N at μ = 0.3."""
    slips = {}
    for name in ("nominal", "low_friction"):
        plant = make_mujoco_plant(name)
        plant.reset(np.zeros((1, 3)))
        worst = 0.0
        for _ in range(10):
            plant.step(np.array([0.3]), np.array([0.0]), DT)
            worst = max(worst, float(np.abs(plant.slip()).max()))
        slips[name] = worst
    assert slips["nominal"] < 0.005  # contact creep only, m/s
    assert slips["low_friction"] > 0.05  # the wheels spin up faster than the robot


def test_odometry_drifts_from_the_true_pose_under_slip():
    commands = [(0.5, 0.0)] * 5 + [(0.0, 3.0)] * 5 + [(0.4, -2.0)] * 5
    drift = {}
    for name in ("nominal", "low_friction"):
        plant = make_mujoco_plant(name, odometry=True)
        drive(plant, commands)
        np.testing.assert_array_equal(plant.pose(), plant.odometry_pose())
        gap = plant.pose() - plant.true_pose()
        drift[name] = (float(np.hypot(*gap[0, :2])), abs(float(gap[0, 2])))
    assert drift["nominal"][0] < 0.003 and drift["nominal"][1] < 0.01
    assert drift["low_friction"][0] > 0.02 and drift["low_friction"][1] > 0.05
    # Without the option the controller sees the body itself.
    plant = make_mujoco_plant("low_friction")
    drive(plant, commands)
    np.testing.assert_array_equal(plant.pose(), plant.true_pose())
    assert np.abs(plant.odometry_pose() - plant.true_pose()).max() > 0.02


def test_servo_force_limit_caps_the_wheel_acceleration():
    """Torque-limited rolling: α = 2 τ_max / (m r² + 2 · ½ m_w r²) (24 rad/s² at 0.08 N·m)."""
    plant = make_mujoco_plant("force_limit")
    p, r = plant.params, plant.robot.wheel_radius
    alpha = 2 * p.servo_force_limit / ((p.total_mass + p.wheel_mass) * r**2)
    plant.reset(np.zeros((1, 3)))
    means = []
    for _ in range(3):  # 0.3 m/s asks for 6.3 rad/s: the servos saturate for ~0.26 s
        plant.step(np.array([0.3]), np.array([0.0]), DT)
        means.append(plant.wheel_speeds()[0])
    means = np.array(means)
    # Mean speed over the first step of a constant acceleration from rest: α dt / 2.
    np.testing.assert_allclose(means[0], alpha * DT / 2, rtol=0.03)
    np.testing.assert_allclose(np.diff(means[:2], axis=0) / DT, alpha, rtol=0.03)
    nominal = make_mujoco_plant("nominal")
    nominal.reset(np.zeros((1, 3)))
    nominal.step(np.array([0.3]), np.array([0.0]), DT)
    assert nominal.wheel_speeds()[0, 0] > 3 * means[0, 0]  # five times the torque


# --------------------------------------------------------------------------- failures


def test_nan_command_raises_plant_failure():
    plant = MujocoPlant()
    plant.step(np.array([0.1]), np.array([0.0]), DT)
    with pytest.raises(PlantFailure, match=r"robot 0, t = 0.100 s: non-finite command V = nan"):
        plant.step(np.array([np.nan]), np.array([0.0]), DT)


def test_diverged_and_unstable_states_raise_plant_failure():
    plant = MujocoPlant()
    plant.batch.qvel[0, 0] = np.nan
    with pytest.raises(
        PlantFailure,
        match=r"robot 0, step ending at t = 0.100 s: the physics diverged .*"
        r"\(MuJoCo: Nan, Inf or huge value in QVEL at DOF 0\.",
    ):
        plant.step(np.array([0.1]), np.array([0.0]), DT)


def test_in_a_batch_a_failed_robot_stops_and_the_others_go_on():
    plant = MujocoPlant()
    plant.reset(np.zeros((3, 3)))
    plant.batch.qvel[1, 0] = 1e3  # 1 km/s: blown up, not a robot any more
    plant.step(np.full(3, 0.2), np.zeros(3), DT)
    plant.step(np.array([0.2, 0.2, np.nan]), np.zeros(3), DT)
    assert set(plant.failures) == {1, 2}
    assert "robot 1, step ending at t = 0.100 s: unstable step, chassis speed" in plant.failures[1]
    assert "robot 2, t = 0.100 s: non-finite command" in plant.failures[2]
    pose = plant.true_pose()
    assert np.isnan(pose[1:]).all() and pose[0, 0] > 0.02  # robot 0 drove on
    with pytest.raises(PlantFailure, match="robot 0"):  # the last one left fails: all failed
        plant.step(np.array([np.nan, 0.2, 0.2]), np.zeros(3), DT)


def test_a_mujoco_error_in_one_robot_fails_that_robot_only(monkeypatch: pytest.MonkeyPatch):
    """mujoco.batch raises SimulationError when MuJoCo errs in some simulations (they keep their
    state, the others ran): those robots fail, the others go on, as with a diverged robot."""
    from mujoco.batch import SimulationError

    plant = MujocoPlant()
    plant.reset(np.zeros((3, 3)))
    batch, step = plant.batch, plant.batch.step
    before = batch.state[1].copy()

    def erring(*args: object, **kwargs: object) -> None:
        step(*args, **kwargs)
        batch.state[1] = before  # as MuJoCo leaves a simulation that raised
        raise SimulationError(np.array([1]), "mj_stackAlloc: insufficient memory", 3)

    monkeypatch.setattr(batch, "step", erring)
    monkeypatch.setattr(batch, "error", lambda i: "mj_stackAlloc: insufficient memory")
    plant.step(np.full(3, 0.2), np.zeros(3), DT)
    assert set(plant.failures) == {1}
    assert "robot 1, t = 0.000 s: MuJoCo error: mj_stackAlloc" in plant.failures[1]
    pose = plant.true_pose()
    assert np.isnan(pose[1]).all() and np.isfinite(pose[[0, 2]]).all() and pose[0, 0] > 0.0


def test_control_period_must_be_a_multiple_of_the_timestep():
    plant = MujocoPlant()
    with pytest.raises(ValueError, match="whole multiple of the physics timestep"):
        plant.step(np.array([0.1]), np.array([0.0]), 0.0015)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("chassis_mass", -1.0, "chassis_mass: got -1.0; expected a number > 0"),
        ("friction", 0.0, "friction: got 0.0; expected a number > 0"),
        ("wheel_mass", math.nan, "wheel_mass: got nan; expected a finite number"),
        ("servo_gain", True, "servo_gain: got true; expected a number"),
        ("servo_force_limit", -0.1, "servo_force_limit: got -0.1; expected a number > 0"),
        ("payload_mass", -2.0, "payload_mass: got -2.0; expected a number >= 0"),
        ("caster_friction", -0.1, "caster_friction: got -0.1; expected a number >= 0"),
        ("chassis_size", (0.3, 0.2), "chassis_size: got (0.3, 0.2); expected 3 entries"),
        ("chassis_size", (0.3, 0.0, 0.1), "chassis_size[1]: got 0.0; expected a number > 0"),
        (
            "chassis_inertia",
            (0.1, 0.01, 0.01),
            "chassis_inertia: got (0.1, 0.01, 0.01); expected "
            "moments that satisfy the triangle inequality",
        ),
        ("chassis_inertia", (0.1, -0.1, 0.1), "chassis_inertia[1]: got -0.1; expected a number"),
        ("timestep", 0.05, "timestep: got 0.05; expected at most 0.01 s"),
        ("contact_timeconst", 0.001, "contact_timeconst: got 0.001; expected at least 2 timesteps"),
        ("chassis_offset", 0.05, "chassis_offset: got 0.05; expected strictly between the axle"),
    ],
)
def test_bad_params_raise_value_error_naming_the_field(field, value, message):
    with pytest.raises(ValueError) as info:
        PhysicsParams(**{field: value})
    assert describe(info.value).startswith(message)


def test_chassis_inertia_is_a_parameter_and_defaults_to_the_box():
    box = MujocoPlant().model
    chassis = body_id(box, CHASSIS)
    length, width, height = PhysicsParams().chassis_size
    m = PhysicsParams().chassis_mass / 12
    expected = m * np.array([width**2 + height**2, length**2 + height**2, length**2 + width**2])
    np.testing.assert_allclose(np.sort(box.body_inertia[chassis]), np.sort(expected), rtol=1e-6)
    given = (0.02, 0.03, 0.04)
    model = MujocoPlant(params=PhysicsParams(chassis_inertia=given)).model
    np.testing.assert_allclose(np.sort(model.body_inertia[chassis]), given, rtol=1e-6)
    # A heavier yaw inertia makes a step in turning rate slower to follow.
    lazy = PhysicsParams(chassis_inertia=(0.5, 0.5, 0.9), servo_force_limit=0.08)
    turns = [drive(MujocoPlant(params=p), [(0.0, 2.0)])[-1, 2] for p in (PhysicsParams(), lazy)]
    assert turns[1] < 0.8 * turns[0]
    assert "diaginertia" in build_mjcf(Robot(), PhysicsParams())


# --------------------------------------------------------------------------- batches, determinism


def test_a_batch_of_robots_moves_like_single_robots():
    rng = np.random.default_rng(7)
    starts = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 0.7], [-3.0, 0.5, -2.5]])
    commands = np.column_stack([rng.uniform(0, 0.4, 20), rng.uniform(-1.5, 1.5, 20)])
    scale = np.array([1.0, 0.5, -0.8])  # robot i gets its own commands (v |s_i|, ω s_i)
    batch = MujocoPlant()
    batch.reset(starts)
    for v, omega in commands:
        batch.step(v * np.abs(scale), omega * scale, DT)
    for i, start in enumerate(starts):
        alone = MujocoPlant()
        poses = drive(alone, [(v * abs(scale[i]), w * scale[i]) for v, w in commands], start)
        np.testing.assert_array_equal(batch.true_pose()[i], poses[-1])
        np.testing.assert_array_equal(batch.wheel_speeds()[i], alone.wheel_speeds()[0])
    assert np.ptp(batch.true_pose()[:, 2] - starts[:, 2]) > 0.5  # the robots did differ
    # Same commands, same run: the physics is deterministic.
    once = drive(MujocoPlant(), [(v, w) for v, w in commands])
    again = drive(MujocoPlant(), [(v, w) for v, w in commands])
    np.testing.assert_array_equal(again, once)


def one_mjdata_per_robot(
    plant: MujocoPlant, starts: np.ndarray, v: np.ndarray, omega: np.ndarray
) -> tuple[list[mujoco.MjData], np.ndarray, np.ndarray]:
    """The reference for the batch: the plant as it was before it stepped its robots in C.

    One MjData per robot, copied from the robot settled at rest and placed at its start
    (mj_forward); each control period its servo targets (eq. 1) are set and mj_step is called
    from Python, robot after robot. Returns the MjData after the K commands (v, ω) of shape
    (K, M), the true poses (K + 1, M, 3) from the free joint (math.atan2, unwrapped) and the
    wheel speeds (K, M, 2) as encoder increments over Δt.
    """
    model, robot = plant.model, plant.robot
    rest = mujoco.MjData(model)
    mujoco.mj_step(model, rest, nstep=round(SETTLE_TIME / plant.params.timestep))
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    q = int(model.jnt_qposadr[root])
    wheels = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, w) for w in WHEELS]
    encoder = model.jnt_qposadr[wheels]
    servo = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, w) for w in WHEELS]

    def yaw(quat: np.ndarray) -> float:
        w, x, y, z = quat
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def turned(theta: float, quat: np.ndarray) -> np.ndarray:
        out = np.empty(4)
        mujoco.mju_mulQuat(out, [math.cos(theta / 2), 0, 0, math.sin(theta / 2)], quat)
        return out

    tilt = turned(-yaw(rest.qpos[q + 3 : q + 7]), rest.qpos[q + 3 : q + 7])
    robots = []
    for x, y, theta in starts:
        data = copy.copy(rest)
        data.qpos[q : q + 2] = x, y
        data.qpos[q + 3 : q + 7] = turned(theta, tilt)
        data.qvel[:] = 0.0
        data.ctrl[:] = 0.0
        data.time = 0.0
        mujoco.mj_forward(model, data)
        robots.append(data)

    def measured(previous: np.ndarray) -> np.ndarray:
        pose = np.array([[*data.qpos[q : q + 2], yaw(data.qpos[q + 3 : q + 7])] for data in robots])
        pose[:, 2] = previous[:, 2] + wrap_angle(pose[:, 2] - previous[:, 2])
        return pose

    poses, speeds = [measured(np.asarray(starts))], []
    angles = np.array([data.qpos[encoder] for data in robots])
    n = plant.substeps(DT)
    for vk, wk in zip(v, omega, strict=True):
        targets = robot.wheel_speeds(*robot.saturate(vk, wk))
        for data, target in zip(robots, targets, strict=True):
            data.ctrl[servo] = target
            mujoco.mj_step(model, data, nstep=n)
        now = np.array([data.qpos[encoder] for data in robots])
        speeds.append((now - angles) / DT)
        angles = now
        poses.append(measured(poses[-1]))
    return robots, np.array(poses), np.array(speeds)


@pytest.mark.parametrize("scenario", ["nominal", "low_friction"])
@pytest.mark.parametrize("n_robots", [1, 5])
def test_the_batch_in_c_steps_bit_for_bit_as_one_mjdata_per_robot(scenario, n_robots):
    """The batch (mujoco.batch, on every core) against the per-robot loop it replaced: the
    state (mjSTATE_INTEGRATION: qpos, qvel, warm start, ...) goes in and out of the batch's rows
    unchanged, so poses and wheel speeds are equal to the last bit, each robot with its own
    start and commands (on low_friction the wheels slip)."""
    rng = np.random.default_rng(11)
    starts = np.column_stack(
        [rng.uniform(-3, 3, (n_robots, 2)), rng.uniform(-math.pi, math.pi, n_robots)]
    )
    steps = 12
    v = rng.uniform(-0.2, 0.6, (steps, n_robots))
    omega = rng.uniform(-3, 3, (steps, n_robots))
    plant = make_mujoco_plant(scenario)
    plant.reset(starts)
    poses, speeds = [plant.true_pose()], []
    for vk, wk in zip(v, omega, strict=True):
        plant.step(vk, wk, DT)
        poses.append(plant.true_pose())
        speeds.append(plant.wheel_speeds())
    robots, ref_poses, ref_speeds = one_mjdata_per_robot(plant, starts, v, omega)
    for i, data in enumerate(robots):
        np.testing.assert_array_equal(plant.batch.qpos[i], data.qpos)
        np.testing.assert_array_equal(plant.batch.qvel[i], data.qvel)
        np.testing.assert_array_equal(plant.batch.qacc_warmstart[i], data.qacc_warmstart)
        assert plant.batch.time[i] == data.time
    np.testing.assert_array_equal(np.array(poses), ref_poses)
    np.testing.assert_array_equal(np.array(speeds), ref_speeds)
    assert not plant.failures and np.abs(ref_speeds).max() > 5  # the robots did drive
    if n_robots > 1:
        assert np.ptp(ref_poses[-1, :, 2] - starts[:, 2]) > 0.5  # each its own way


def _step_the_inherited_plant(plant: MujocoPlant, tick) -> tuple[np.ndarray, np.ndarray, int]:
    """In a pool worker (forked): one more period of the parent's plant, then a fresh run."""
    plant.step(np.full(3, 0.2), np.array([0.0, 1.0, -1.0]), DT)
    after = plant.true_pose()
    threads = plant.batch.nthread
    plant.reset(np.zeros((3, 3)))
    plant.step(np.full(3, 0.2), np.zeros(3), DT)
    return after, plant.true_pose(), threads


def test_a_plant_inherited_by_forked_workers_goes_on_bit_for_bit():
    """A batch's threads do not survive a fork (using or dropping the copy would hang): each
    worker's copy of the plant goes on from the same state on one thread."""
    if available_cores() < 2:
        pytest.skip("one core: the plant's batch has no thread pool to lose in a fork")
    plant = MujocoPlant(n_robots=3)
    assert plant.batch.nthread == min(3, available_cores()) > 1
    plant.step(np.full(3, 0.2), np.zeros(3), DT)
    results = run_tasks([_step_the_inherited_plant] * 2, 2, shared=plant)
    plant.step(np.full(3, 0.2), np.array([0.0, 1.0, -1.0]), DT)
    fresh = MujocoPlant(n_robots=3)
    fresh.step(np.full(3, 0.2), np.zeros(3), DT)
    for after, again, threads in results:
        np.testing.assert_array_equal(after, plant.true_pose())
        np.testing.assert_array_equal(again, fresh.true_pose())
        assert threads == 1


def test_closed_loop_pid_tv_on_the_paper_path_within_ten_millimetres():
    """Target (3), one lap: the body tracks the paper's path with PID-TV, δ ≤ 10 mm."""
    config = Config()
    ref = config.reference(config.curve())
    run = simulate(make_controller("pid_tv", config), MujocoPlant(config.robot), ref, seed=0)
    assert summarize(run).max_position_error_m <= 0.010
    assert np.isfinite(run.wheel).all()
