"""Tests for nnpid.sim: the closed loop, its recorded signals, batching, Run.select, concat_runs.

The recorded robot-frame errors are checked against integrating eq. (5) with solve_ivp, the
robot and desired motions against their closed forms, and a batch against single runs.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import Kanayama
from nnpid.controllers.pid_tv import PidTv
from nnpid.metrics import summarize
from nnpid.plants.base import robot_of
from nnpid.plants.disturbances import make_plant
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot
from nnpid.sim import Run, concat_runs, simulate
from nnpid.trajectory.nurbs import interpolate
from nnpid.trajectory.points import PAPER_POINTS
from nnpid.trajectory.reference import Reference, from_samples
from nnpid.trajectory.timing import paper_timing

DT = 0.1


def circle_reference(
    radius: float = 1.0, steps: int = 200, laps: int = 1, sign: float = 1.0
) -> Reference:
    """Exact circle about the origin sampled uniformly from its closed form (one sample per Δt)."""
    omega = sign * 2 * math.pi / (steps * DT)
    k = np.arange(steps * laps + 1)
    phi = -0.3 + omega * DT * k
    xy = radius * np.column_stack([np.cos(phi), np.sin(phi)])
    theta = phi + sign * math.pi / 2
    kappa = np.full(len(k), sign / radius)
    s = radius * abs(omega) * DT * k
    return from_samples(xy, theta, kappa, s, DT, closed=True)


def offset_pose(pose: np.ndarray, lateral: float, heading: float) -> np.ndarray:
    """`pose` moved `lateral` metres to its left and turned by `heading` radians."""
    x, y, th = pose
    return np.array([x - lateral * math.sin(th), y + lateral * math.cos(th), th + heading])


def eq5(_t: float, e: np.ndarray, v_d: float, omega_d: float, v: float, omega: float):
    """Eq. (5) written out here (independently of nnpid.errors)."""
    return [
        v_d * math.cos(e[2]) - v + omega * e[1],
        v_d * math.sin(e[2]) - omega * e[0],
        omega_d - omega,
    ]


@pytest.fixture(scope="module")
def paper_ref() -> Reference:
    return paper_timing(interpolate(PAPER_POINTS, 3), DT, 0.3)


@pytest.fixture(scope="module")
def circle_two_laps() -> Reference:
    return circle_reference(laps=2)


# --------------------------------------------------------------------------- eq. (5) in the loop


@pytest.mark.parametrize("controller", [PidTv, Kanayama])
def test_eq5_recorded_errors_agree_with_integrating_error_dynamics(controller):
    ref = circle_reference(steps=200)
    start = offset_pose(ref.pose[0], 0.1, 0.3)
    run = simulate(controller(), KinematicPlant(), ref, initial_pose=start)
    worst = 0.0
    for k in range(ref.n_samples - 1):
        args = (run.v_d[k], run.omega_d[k], run.v[k], run.omega[k])
        sol = solve_ivp(
            eq5, (0.0, DT), run.e_r[k], args=args, method="DOP853", rtol=1e-12, atol=1e-14
        )
        worst = max(worst, float(np.abs(sol.y[:, -1] - run.e_r[k + 1]).max()))
    assert worst < 1e-8


def test_eq3_eq4_recorded_errors_match_their_definitions(circle_two_laps):
    ref = circle_two_laps
    run = simulate(PidTv(), KinematicPlant(), ref, initial_pose=offset_pose(ref.pose[0], 0.1, 0.3))
    d = ref.pose - run.pose
    d[:, 2] = np.angle(np.exp(1j * d[:, 2]))
    np.testing.assert_allclose(run.e, d, atol=1e-12)
    c, s = np.cos(run.pose[:, 2]), np.sin(run.pose[:, 2])
    e_r = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    np.testing.assert_allclose(run.e_r, e_r, atol=1e-12)


def test_recorded_poses_follow_exact_arcs_of_the_recorded_commands(circle_two_laps):
    ref = circle_two_laps
    run = simulate(
        Kanayama(), KinematicPlant(), ref, initial_pose=offset_pose(ref.pose[0], 0.1, 0.3)
    )
    for k in range(ref.n_samples - 1):
        x, y, th = run.pose[k]
        v, w = run.v[k], run.omega[k]
        th1 = th + w * DT
        expected = [
            x + v / w * (math.sin(th1) - math.sin(th)),
            y - v / w * (math.cos(th1) - math.cos(th)),
            th1,
        ]
        np.testing.assert_allclose(run.pose[k + 1], expected, atol=1e-12)


def test_recorded_wheel_speeds_are_eq1_of_the_commands(circle_two_laps):
    ref = circle_two_laps
    robot = Robot()
    run = simulate(PidTv(), KinematicPlant(robot), ref, robot=robot)
    r, track = robot.wheel_radius, robot.track_width
    left = (run.v - 0.5 * track * run.omega) / r
    right = (run.v + 0.5 * track * run.omega) / r
    np.testing.assert_allclose(run.wheel, np.column_stack([left, right]), atol=1e-12)
    left_d = (ref.v - 0.5 * track * ref.omega) / r
    right_d = (ref.v + 0.5 * track * ref.omega) / r
    np.testing.assert_allclose(run.wheel_d, np.column_stack([left_d, right_d]), atol=1e-12)


def test_saturating_plant_records_realised_wheel_speeds_within_limit(circle_two_laps):
    ref = circle_two_laps
    robot = Robot(max_wheel_speed=6.0)
    start = offset_pose(ref.pose[0], 0.1, 0.3)
    run = simulate(PidTv(), KinematicPlant(robot), ref, robot=robot, initial_pose=start)
    assert np.abs(run.wheel).max() <= 6.0 * (1 + 1e-12)
    assert np.abs(robot.wheel_speeds(run.v, run.omega)).max() > 6.0  # saturation was active


# --------------------------------------------------------------------------- on the path


def test_feedforward_on_exact_circle_gives_zero_error_and_zero_correction(circle_two_laps):
    ref = circle_two_laps
    for controller in (PidTv(), Kanayama()):
        run = simulate(controller, KinematicPlant(), ref)
        assert np.abs(run.e_r).max() < 1e-12
        np.testing.assert_allclose(run.v, ref.v, atol=1e-10)
        np.testing.assert_allclose(run.omega, ref.omega, atol=1e-10)


def test_pid_tv_starting_on_paper_path_stays_within_0_2_mm(paper_ref):
    ref = paper_ref.laps(2)
    run = simulate(PidTv(), KinematicPlant(), ref)
    position = np.hypot(run.e[:, 0], run.e[:, 1])
    assert position.max() < 2e-4
    assert np.abs(run.e[:, 2]).max() < 2e-3
    assert position[0] == 0.0


def test_kanayama_starting_on_paper_path_stays_within_0_2_mm(paper_ref):
    run = simulate(Kanayama(), KinematicPlant(), paper_ref)
    assert np.hypot(run.e[:, 0], run.e[:, 1]).max() < 2e-4


# --------------------------------------------------------------------------- convergence


def window_maxima(norms: np.ndarray, width: int) -> np.ndarray:
    count = len(norms) // width
    return norms[: count * width].reshape(count, width).max(axis=1)


@pytest.mark.parametrize(
    ("controller", "settle_s", "final"),
    [(PidTv, 20.0, 1e-3), (Kanayama, 10.0, 1e-6)],
)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_controllers_converge_from_offset_on_circle(controller, settle_s, final, sign):
    ref = circle_reference(steps=200, laps=2, sign=sign)  # 40 s at V = 0.31 m/s, R = 1 m
    start = offset_pose(ref.pose[0], 0.1, 0.3)
    run = simulate(controller(), KinematicPlant(), ref, initial_pose=start)
    norm = np.linalg.norm(run.e_r, axis=1)
    assert norm[0] == pytest.approx(math.hypot(0.1, 0.3), rel=1e-12)
    settled = run.t >= settle_s
    assert norm[settled].max() < final
    # monotone-ish envelope: the peak error in each 2 s window never exceeds the previous one's
    peaks = window_maxima(norm, 20)
    assert np.all(peaks[1:] <= peaks[:-1] * 1.05 + 1e-12)
    assert peaks[-1] < 0.01 * peaks[0]


# --------------------------------------------------------------------------- batches


@pytest.mark.parametrize("controller", [PidTv, Kanayama])
def test_batch_of_three_equals_three_single_runs(circle_two_laps, controller):
    ref = circle_two_laps
    starts = np.array(
        [
            offset_pose(ref.pose[0], 0.1, 0.3),
            offset_pose(ref.pose[0], -0.05, -0.2),
            ref.pose[0],
        ]
    )
    batch = simulate(controller(), KinematicPlant(), ref, initial_pose=starts, n_robots=3)
    k = ref.n_samples
    assert batch.n_robots == 3
    assert batch.pose.shape == (3, k, 3)
    assert batch.e.shape == batch.e_r.shape == (3, k, 3)
    assert batch.v.shape == batch.omega.shape == (3, k)
    assert batch.wheel.shape == (3, k, 2)
    assert batch.t.shape == batch.v_d.shape == (k,)
    assert batch.pose_d.shape == (k, 3)
    for i in range(3):
        single = simulate(controller(), KinematicPlant(), ref, initial_pose=starts[i])
        one = batch.robot(i)
        assert one.n_robots == 1
        for name in ("pose", "e", "e_r", "v", "omega", "wheel"):
            np.testing.assert_allclose(getattr(one, name), getattr(single, name), atol=1e-12)
        for key in single.extra:
            np.testing.assert_allclose(one.extra[key], single.extra[key], atol=1e-12)


def test_batch_default_start_is_first_desired_pose(circle_two_laps):
    batch = simulate(Kanayama(), KinematicPlant(), circle_two_laps, n_robots=2)
    np.testing.assert_array_equal(batch.pose[:, 0], np.tile(circle_two_laps.pose[0], (2, 1)))


def test_single_run_has_no_other_robot(circle_two_laps):
    run = simulate(Kanayama(), KinematicPlant(), circle_two_laps)
    assert run.robot(0) is run
    with pytest.raises(IndexError):
        run.robot(1)


# --------------------------------------------------------------------------- Run.select, concat


def check_shapes(run: Run, k: int, m: int | None) -> None:
    lead = (k,) if m is None else (m, k)
    assert run.t.shape == run.lap.shape == run.v_d.shape == run.omega_d.shape == (k,)
    assert run.kappa.shape == (k,)
    assert run.pose_d.shape == (k, 3)
    assert run.wheel_d.shape == (k, 2)
    assert run.pose.shape == run.e.shape == run.e_r.shape == (*lead, 3)
    assert run.v.shape == run.omega.shape == lead
    assert run.wheel.shape == (*lead, 2)
    for value in run.extra.values():
        assert value.shape[: len(lead)] == lead


def test_run_select_single_robot_by_lap(circle_two_laps):
    ref = circle_two_laps
    run = simulate(PidTv(), KinematicPlant(), ref, initial_pose=offset_pose(ref.pose[0], 0.1, 0.3))
    check_shapes(run, ref.n_samples, None)
    assert run.extra["u_m"].shape == (ref.n_samples, 2)
    mask = run.lap == 1
    second = run.select(mask, name="lap 2")
    check_shapes(second, int(mask.sum()), None)
    assert second.name == "lap 2"
    assert np.all(second.lap == 1)
    np.testing.assert_array_equal(second.pose, run.pose[mask])
    np.testing.assert_array_equal(second.t, run.t[mask])
    np.testing.assert_array_equal(second.extra["u_m"], run.extra["u_m"][mask])
    assert run.select(mask).name == run.name


def test_run_select_batch_keeps_robot_axis(circle_two_laps):
    ref = circle_two_laps
    starts = np.array([offset_pose(ref.pose[0], 0.1, 0.3), ref.pose[0]])
    batch = simulate(PidTv(), KinematicPlant(), ref, initial_pose=starts, n_robots=2)
    check_shapes(batch, ref.n_samples, 2)
    mask = ref.t >= 10.0
    late = batch.select(mask)
    check_shapes(late, int(mask.sum()), 2)
    np.testing.assert_array_equal(late.pose, batch.pose[:, mask])
    np.testing.assert_array_equal(late.extra["u_m"], batch.extra["u_m"][:, mask])
    np.testing.assert_array_equal(late.robot(0).e_r, batch.robot(0).e_r[mask])


def test_concat_runs_joins_single_runs_end_to_end(circle_two_laps):
    ref = circle_two_laps
    first = simulate(
        PidTv(), KinematicPlant(), ref, initial_pose=offset_pose(ref.pose[0], 0.1, 0.3)
    )
    second = simulate(PidTv(), KinematicPlant(), ref)
    joined = concat_runs([first, second])
    k = ref.n_samples
    check_shapes(joined, 2 * k, None)
    np.testing.assert_array_equal(joined.pose[:k], first.pose)
    np.testing.assert_array_equal(joined.pose[k:], second.pose)
    np.testing.assert_array_equal(joined.extra["u_m"][k:], second.extra["u_m"])
    assert joined.name == first.name
    # selecting the first half back gives the first run
    back = joined.select(np.arange(2 * k) < k)
    np.testing.assert_array_equal(back.e_r, first.e_r)
    np.testing.assert_array_equal(back.v, first.v)


def test_a_run_with_mismatched_shapes_is_refused_naming_the_field(circle) -> None:
    """Issue 11 §3: a Run with 5 poses and 7 commands is not accepted."""
    run = simulate(Feedforward(), KinematicPlant(), circle)
    with pytest.raises(ValueError, match=r"Run 'feedforward': v has shape \(7,\), expected"):
        replace(run, v=np.zeros(7))
    with pytest.raises(ValueError, match=r"extra\['cost'\] has shape \(3,\), expected"):
        replace(run, extra={"cost": np.zeros(3)})
    batch = simulate(Feedforward(), KinematicPlant(), circle, n_robots=2)
    with pytest.raises(ValueError, match=r"wheel has shape"):
        replace(batch, wheel=batch.wheel[0])
    assert replace(batch, extra={"cost": np.zeros((2, len(circle.t)))}).n_robots == 2


class _StopsRobotOne:
    """A batch plant that stops robot 1 at its first step and goes on with the others (a
    FailingPlant, plants/base.py), like the MuJoCo plant on an unphysical state."""

    def __init__(self) -> None:
        self.inner = KinematicPlant()

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        self.inner.reset(pose, seed=seed)
        self.failures: dict[int, str] = {}

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        self.inner.step(v, omega, dt)
        self.failures.setdefault(1, "robot 1 stopped")

    def pose(self) -> np.ndarray:
        return self.inner.pose()

    def wheel_speeds(self) -> np.ndarray:
        return self.inner.wheel_speeds()


def test_a_plants_stopped_robots_are_the_runs_failures(circle) -> None:
    """Issue 11 §3: the failures reach the Run, not the reader through the plant."""
    run = simulate(Feedforward(), _StopsRobotOne(), circle, n_robots=3)
    assert run.failures == {1: "robot 1 stopped"}
    assert run.robot(1).failures == {0: "robot 1 stopped"}
    assert run.robot(0).failures == {} == run.robot(2).failures
    assert run.select(circle.lap == 0).failures == run.failures
    assert simulate(Feedforward(), KinematicPlant(), circle, n_robots=3).failures == {}
    with pytest.raises(ValueError, match=r"failures names robot 3, not one of the run's 3"):
        replace(run, failures={3: "no such robot"})
    one = run.robot(1)
    assert concat_runs([run.robot(0), one]).failures == {0: "robot 1 stopped"}


def test_to_pandas_without_pandas_says_how_to_install_it(circle, monkeypatch) -> None:
    run = simulate(Feedforward(), KinematicPlant(), circle)
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ImportError, match=r"^Run.to_pandas needs pandas: pip install pandas$"):
        run.to_pandas()


def test_to_pandas_has_the_csv_columns(circle, tmp_path) -> None:
    pandas = pytest.importorskip("pandas")
    run = simulate(PidTv(), KinematicPlant(), circle)
    frame = run.to_pandas()
    from_csv = pandas.read_csv(run.to_csv(tmp_path / "run.csv"))
    assert list(frame.columns) == list(from_csv.columns)
    np.testing.assert_allclose(frame.to_numpy(), from_csv.to_numpy(), rtol=1e-15)


def test_a_batch_is_exported_one_robot_at_a_time(circle, tmp_path) -> None:
    batch = simulate(Feedforward(), KinematicPlant(), circle, n_robots=2)
    with pytest.raises(ValueError, match="is a batch of 2 robots; pick one"):
        batch.to_csv(tmp_path / "run.csv")
    assert not (tmp_path / "run.csv").exists()
    assert batch.robot(1).to_csv(tmp_path / "run.csv").exists()


def test_the_robot_is_the_plants_by_default(circle) -> None:
    """Issue 11 §3: without robot=, simulate records wheel speeds with the plant's robot (eq. 1),
    so perfect tracking by a robot of other r and L records no wheel-speed error (with the
    paper's Robot(), used before: 0.57 rad/s here)."""
    robot = Robot(wheel_radius=0.05, track_width=0.4)
    run = simulate(Feedforward(), KinematicPlant(robot), circle)
    np.testing.assert_allclose(run.wheel_d, robot.wheel_speeds(circle.v, circle.omega))
    assert summarize(run).max_wheel_speed_error_radps < 1e-9
    other = simulate(Feedforward(), KinematicPlant(robot), circle, robot=Robot())
    assert summarize(other).max_wheel_speed_error_radps > 0.1  # an explicit robot is still taken


def test_a_mismatched_plants_robot_is_the_nominal_one(circle) -> None:
    """The mismatch disturbance drives a true robot of other r and L than the controller's
    nominal one; the robot simulate takes from it is the nominal one, so that runs given the
    nominal robot (the bench's, the experiment's) are unchanged, signal for signal."""
    nominal = Robot(wheel_radius=0.05)
    plant = make_plant("mismatch", nominal)
    assert robot_of(plant) == nominal
    given = simulate(PidTv(), plant, circle, robot=nominal, n_robots=2, seed=3)
    taken = simulate(PidTv(), make_plant("mismatch", nominal), circle, n_robots=2, seed=3)
    for f in ("pose", "v", "omega", "wheel", "wheel_d"):
        np.testing.assert_array_equal(getattr(taken, f), getattr(given, f), err_msg=f)


def test_without_telemetry_the_compiled_path_records_the_same_run_and_no_telemetry() -> None:
    """simulate(telemetry=False) (the bench's): the same closed loop, Run.extra left empty."""
    from conftest import circle_reference

    from nnpid.controllers.nn_pid import NnPid, online_variant

    ref = circle_reference(radius=0.8, laps=0.1)
    runs = [simulate(NnPid(online_variant()), make_plant("combined"), ref, n_robots=3, seed=2,
                     telemetry=telemetry) for telemetry in (True, False)]  # fmt: skip
    assert set(runs[0].extra) >= {"u_m", "u_n", "params"} and runs[1].extra == {}
    for field in ("pose", "v", "omega", "wheel", "e"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))
