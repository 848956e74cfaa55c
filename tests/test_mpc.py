"""LTV-MPC: the discrete error model, the QP, closed-loop accuracy, limits, fallback, contract."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import osqp
import pytest
import scipy.linalg
from conftest import assert_batch_contract, circle_reference

from nnpid.controllers import mpc as mpc_module
from nnpid.controllers.base import Controller
from nnpid.controllers.mpc import (
    FALLBACK_HOLD,
    FALLBACK_NONE,
    FALLBACK_PID,
    FALLBACK_PLAN,
    LtvMpc,
    MpcParams,
    _Layout,
    error_model,
    reference_residual,
)
from nnpid.controllers.pid_tv import PidTv
from nnpid.errors import robot_frame_error
from nnpid.metrics import position_error, summarize
from nnpid.plants.disturbances import DISTURBANCES, make_plant
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import unicycle_step
from nnpid.sim import Run, simulate
from nnpid.trajectory.reference import Reference
from nnpid.validation import describe

DT = 0.1


def offset_start(ref: Reference, lateral: float, heading: float) -> np.ndarray:
    """The first desired pose moved `lateral` m to the left and turned by `heading` rad."""
    theta = ref.pose[0, 2]
    return ref.pose[0] + np.array([-lateral * np.sin(theta), lateral * np.cos(theta), heading])


def applied_steps(run: Run, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """|ΔV|, |ΔΩ| of the applied commands ((K,) or (M, K)); before the first one the robot drives
    the feedforward."""
    v0 = np.full(run.v.shape[:-1] + (1,), ref.v[0])
    omega0 = np.full(run.omega.shape[:-1] + (1,), ref.omega[0])
    dv = np.diff(np.concatenate([v0, run.v], axis=-1), axis=-1)
    dw = np.diff(np.concatenate([omega0, run.omega], axis=-1), axis=-1)
    return np.abs(dv), np.abs(dw)


@pytest.mark.parametrize(("v_d", "omega_d"), [(0.3, 0.5), (0.2, 0.0), (0.1, 1e-4), (-0.2, -2.0)])
def test_error_model_is_the_exact_zoh_discretisation(v_d: float, omega_d: float) -> None:
    """A = exp(A_c Δt), B = ∫ exp(A_c τ) dτ B_c of ė_x = Ω_d e_y + u_1, ė_y = -Ω_d e_x + V_d e_θ."""
    a, b = error_model(np.array([v_d]), np.array([omega_d]), DT)
    augmented = np.zeros((5, 5))
    augmented[:3, :3] = np.array([[0, omega_d, 0], [-omega_d, 0, v_d], [0, 0, 0]])
    augmented[0, 3] = augmented[2, 4] = 1.0
    exact = scipy.linalg.expm(augmented * DT)
    np.testing.assert_allclose(a[0], exact[:3, :3], atol=1e-15)
    np.testing.assert_allclose(b[0], exact[:3, 3:], atol=1e-15)


def test_error_model_predicts_the_plant_to_second_order() -> None:
    """The signs match eq. (5) and the plant: e_+ - (A e + B u + c) = O(|e|² + |u|²)."""
    rng = np.random.default_rng(3)
    pose_d = np.array([[0.3, -0.2, 0.4]])
    v_d, omega_d = np.array([0.25]), np.array([0.6])
    next_d = unicycle_step(pose_d, v_d, omega_d, DT)
    a, b = error_model(v_d, omega_d, DT)
    direction_e, direction_u = rng.standard_normal(3), rng.standard_normal(2)
    misfit = []
    for scale in (1e-2, 1e-3):
        e, u = scale * direction_e, scale * direction_u
        theta = pose_d[0, 2] - e[2]
        c, s = np.cos(theta), np.sin(theta)
        pose = pose_d[0] - np.array([c * e[0] - s * e[1], s * e[0] + c * e[1], e[2]])
        np.testing.assert_allclose(robot_frame_error(pose_d[0], pose), e, atol=1e-15)
        moved = unicycle_step(pose, v_d - u[0], omega_d - u[1], DT)
        actual = robot_frame_error(next_d[0], moved)
        misfit.append(np.abs(actual - (a[0] @ e + b[0] @ u)).max())
        assert misfit[-1] < 0.1 * (e @ e + u @ u)
    assert misfit[1] < misfit[0] / 50  # quadratic, not linear, in the size of (e, u)


def test_reference_residual_vanishes_on_a_circle_and_is_tiny_on_the_paper_path(
    paper_reference: Reference,
) -> None:
    for ref, bound in ((circle_reference(), 1e-15), (paper_reference, 1e-5)):
        c = reference_residual(ref.pose, ref.v[:-1], ref.omega[:-1], DT)
        assert np.abs(c).max() < bound


def test_constraint_matrix_layout() -> None:
    """The CSC values written by Ax updates land where the dense QP says they should."""
    params = MpcParams(horizon=3)
    layout = _Layout(params)
    rng = np.random.default_rng(0)
    a, b = error_model(rng.uniform(0.1, 0.3, 3), rng.uniform(-1, 1, 3), DT)
    dense = layout.matrix(layout.matrix_values(a, b)).toarray()
    expected = np.zeros((layout.n_rows, layout.n_x))
    expected[:3, :3] = np.eye(3)
    for j in range(3):
        rows = slice(3 + 3 * j, 6 + 3 * j)
        expected[rows, 3 * j : 3 * j + 3] = -a[j]
        expected[rows, 3 * j + 3 : 3 * j + 6] = np.eye(3)
        expected[rows, 12 + 2 * j : 14 + 2 * j] = -b[j]
        expected[12 + 2 * j : 14 + 2 * j, 12 + 2 * j : 14 + 2 * j] = np.eye(2)
        expected[18 + 2 * j : 20 + 2 * j, 12 + 2 * j : 14 + 2 * j] = np.eye(2)
        if j:
            expected[18 + 2 * j : 20 + 2 * j, 10 + 2 * j : 12 + 2 * j] = -np.eye(2)
    np.testing.assert_array_equal(dense, expected)
    hessian = layout.hessian().toarray()
    np.testing.assert_array_equal(hessian, np.triu(hessian))
    assert np.all(np.linalg.eigvalsh(hessian + np.triu(hessian, 1).T) >= -1e-12)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_converges_on_a_circle_from_an_offset(side: float) -> None:
    """From 0.1 m and 0.3 rad off: measured δ < 1 mm after 3.5 s, 3e-9 m after 15 s, 1e-12 m at
    the end (the circle's reference has no residual, so the error goes to round-off)."""
    ref = circle_reference()
    run = simulate(LtvMpc(), KinematicPlant(), ref,
                   initial_pose=offset_start(ref, 0.1 * side, 0.3 * side))  # fmt: skip
    delta = position_error(run)
    assert delta.max() < 0.13
    assert delta[run.t > 4].max() < 1e-3
    assert delta[run.t > 15].max() < 1e-8
    assert delta[-1] < 1e-10
    assert not run.extra["solver_failed"].any()


def test_converges_on_the_paper_path_from_an_offset(paper_reference: Reference) -> None:
    """Measured: max δ 117 mm (the start), below 1 mm after 3.7 s, 0.1 mm after 5.5 s, 0.012 mm
    at the end."""
    ref = paper_reference
    run = simulate(LtvMpc(), KinematicPlant(), ref, initial_pose=offset_start(ref, 0.1, 0.3))
    delta = position_error(run)
    assert delta.max() < 0.12
    assert delta[run.t > 4].max() < 1e-3
    assert delta[run.t > 6].max() < 1e-4
    assert delta[-1] < 2e-5


def test_beats_pid_tv_on_the_paper_path_from_its_start(paper_reference: Reference) -> None:
    """Started on the path: max δ 0.024 mm, against PID-TV's 0.086 mm."""
    mpc = summarize(simulate(LtvMpc(), KinematicPlant(), paper_reference))
    pid = summarize(simulate(PidTv(), KinematicPlant(), paper_reference))
    assert mpc.max_position_error_m < 3e-5 < pid.max_position_error_m
    assert mpc.max_heading_error_rad < 5e-4


# Large initial offsets (lateral m, heading rad, along-track m): together they drive V to both
# bounds, |Ω| to ω_max and both rates to their limits.
LARGE_OFFSETS = ((0.5, 1.0, 0.0), (-0.5, -1.0, 0.0), (0.5, 1.0, 0.5), (0.3, 1.0, -0.5))


def large_offset_starts(ref: Reference) -> np.ndarray:
    theta = ref.pose[0, 2]
    forward = np.array([np.cos(theta), np.sin(theta), 0.0])
    return np.stack([offset_start(ref, lat, head) + ahead * forward
                     for lat, head, ahead in LARGE_OFFSETS])  # fmt: skip


def assert_limits_hold(run: Run, ref: Reference, p: MpcParams) -> None:
    """V in [v_min, v_max], |Ω| <= ω_max, |ΔV| <= a_max Δt, |ΔΩ| <= α_max Δt, for every robot."""
    dv, dw = applied_steps(run, ref)
    assert np.all(np.isfinite(run.v)) and np.all(np.isfinite(run.omega))
    assert np.all((run.v >= p.v_min) & (run.v <= p.v_max))
    assert np.abs(run.omega).max() <= p.omega_max
    assert dv.max() <= p.accel_max * ref.dt + 1e-12
    assert dw.max() <= p.angular_accel_max * ref.dt + 1e-12


def test_limits_hold_everywhere_and_bind_from_a_large_offset(paper_reference: Reference) -> None:
    """The issue's test: the MPC respects its limits, and they are active (not vacuous)."""
    ref = paper_reference
    p = MpcParams()
    starts = large_offset_starts(ref)
    run = simulate(LtvMpc(p), KinematicPlant(), ref, initial_pose=starts, n_robots=len(starts))
    assert_limits_hold(run, ref, p)
    dv, dw = applied_steps(run, ref)
    tight = 1e-4  # OSQP meets a bound to ~eps; the projection then puts it on the bound
    assert np.any(run.v >= p.v_max - tight) and np.any(run.v <= p.v_min + tight)
    assert np.any(np.abs(run.omega) >= p.omega_max - tight)
    assert np.any(dv >= p.accel_max * DT - tight) and np.any(dw >= p.angular_accel_max * DT - tight)
    assert position_error(run)[:, run.t > 15].max() < 1e-4  # and it still converges
    assert not run.extra["solver_failed"].any()


@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_limits_hold_under_every_disturbance(paper_reference: Reference, disturbance: str) -> None:
    """Large offsets on top of each benchmark disturbance (make_plant): the limits still hold
    exactly, OSQP solves every step and the robots reach the path (measured worst δ after 30 s:
    28 mm, combined; 10 mm or less for each single disturbance)."""
    ref = paper_reference
    p = MpcParams()
    starts = large_offset_starts(ref)
    run = simulate(LtvMpc(p), make_plant(disturbance), ref, initial_pose=starts,
                   n_robots=len(starts), seed=7)  # fmt: skip
    assert_limits_hold(run, ref, p)
    assert not run.extra["solver_failed"].any()
    assert np.all(run.extra["fallback"] == FALLBACK_NONE)
    assert position_error(run)[:, run.t > 30].max() < 0.05


def fake_solve(mpc: LtvMpc, status: int, x: np.ndarray) -> None:
    """Every problem of `mpc` returns (status, 7 iterations) and x, y = 0 from now on."""
    assert mpc._problems
    n_x = mpc._layout.n_x

    def solve(*args: np.ndarray) -> tuple[int, int]:
        out = args[-1]
        out[:n_x], out[n_x:] = x, 0.0
        return int(status), 7

    for problem in mpc._problems:
        problem.solve = solve  # type: ignore[method-assign]


def test_a_failing_solver_falls_back_and_never_raises(paper_reference: Reference) -> None:
    """max_iter = 1 never solves: the fallback (PID-TV's P law, clipped) still tracks."""
    ref = paper_reference
    p = MpcParams(max_iter=1)
    run = simulate(LtvMpc(p), KinematicPlant(), ref, initial_pose=offset_start(ref, 0.1, 0.3))
    assert run.extra["solver_failed"].all()
    assert np.all(run.extra["fallback"] == FALLBACK_PID)  # no plan was ever solved to shift
    assert np.all(run.extra["solver_status"] == osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
    dv, dw = applied_steps(run, ref)
    assert np.all(np.isfinite(run.v)) and np.all(np.isfinite(run.omega))
    assert dv.max() <= p.accel_max * DT + 1e-12 and dw.max() <= p.angular_accel_max * DT + 1e-12
    assert position_error(run)[run.t > 30].max() < 1e-3


def test_a_failed_solve_applies_the_shifted_plan_then_the_p_law(paper_reference: Reference) -> None:
    """Failed solves use the last plan shifted by their age; after N - 1 of them, PID-TV's P law."""
    ref = paper_reference
    mpc = LtvMpc()
    mpc.reset(1)
    pose = offset_start(ref, 0.02, 0.05)[None, :]
    mpc.command(0, pose, ref)
    assert mpc.telemetry()["fallback"][0] == FALLBACK_NONE
    plan = mpc._plans[0].copy()
    fake_solve(mpc, osqp.SolverStatus.OSQP_MAX_ITER_REACHED, np.full(mpc._layout.n_x, np.nan))
    for k in range(1, mpc.params.horizon + 1):
        v, omega = mpc.command(k, pose, ref)
        telemetry = mpc.telemetry()
        assert telemetry["solver_failed"][0]
        if k < mpc.params.horizon:
            assert telemetry["fallback"][0] == FALLBACK_PLAN
            expected = np.array([ref.v[k] - plan[k, 0], ref.omega[k] - plan[k, 1]])
            clipped = mpc._clip(expected[None], mpc._last_cmd, ref.dt)[0]
            np.testing.assert_allclose([v[0], omega[0]], clipped)
        else:
            assert telemetry["fallback"][0] == FALLBACK_PID


def test_an_inaccurate_solution_is_used(paper_reference: Reference) -> None:
    """OSQP_SOLVED_INACCURATE (residuals within 10 eps at max_iter) is not a failure."""
    ref = paper_reference
    mpc = LtvMpc()
    mpc.reset(1)
    mpc.command(0, ref.pose[:1], ref)
    x = np.zeros(mpc._layout.n_x)
    x[mpc._layout.n_e : mpc._layout.n_e + 2] = [0.01, -0.02]
    fake_solve(mpc, osqp.SolverStatus.OSQP_SOLVED_INACCURATE, x)
    v, omega = mpc.command(1, ref.pose[1:2], ref)
    assert not mpc.telemetry()["solver_failed"][0]
    np.testing.assert_allclose([v[0], omega[0]], [ref.v[1] - 0.01, ref.omega[1] + 0.02])


@pytest.mark.parametrize("threads", [1, 2])
def test_an_osqp_error_is_caught(paper_reference: Reference, threads: int) -> None:
    """OSQP's extension raises ValueError (its error code); the robots fall back to their plans."""
    ref = paper_reference
    mpc = LtvMpc(threads=threads)
    mpc.reset(2)
    poses = np.stack([offset_start(ref, 0.02, 0.05), ref.pose[0]])
    mpc.command(0, poses, ref)
    assert len(mpc._problems) == threads
    for problem in mpc._problems:
        problem._solver = BrokenSolver(problem._solver)
    v, omega = mpc.command(1, poses, ref)
    telemetry = mpc.telemetry()
    assert telemetry["solver_failed"].all() and np.all(telemetry["fallback"] == FALLBACK_PLAN)
    assert np.all(telemetry["solver_status"] == 0) and np.all(telemetry["iterations"] == 0)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(omega))


class BrokenSolver:
    """OSQP's extension solver whose solve raises, as the extension does (its error code)."""

    def __init__(self, solver: object) -> None:
        self._solver = solver

    def __getattr__(self, name: str) -> object:
        return getattr(self._solver, name)

    def solve(self) -> None:
        raise ValueError(int(osqp.SolverError.OSQP_WORKSPACE_NOT_INIT_ERROR))


def test_a_non_finite_pose_holds_the_last_command(paper_reference: Reference) -> None:
    """A NaN measurement never reaches OSQP: that robot holds its command, the others solve."""
    ref = paper_reference
    mpc = LtvMpc()
    mpc.reset(2)
    poses = np.stack([ref.pose[0], ref.pose[0]])
    v0, omega0 = mpc.command(0, poses, ref)
    poses[1] = [np.nan, 0.0, np.inf]
    v1, omega1 = mpc.command(1, poses, ref)
    telemetry = mpc.telemetry()
    np.testing.assert_array_equal(telemetry["solver_failed"], [False, True])
    np.testing.assert_array_equal(telemetry["fallback"], [FALLBACK_NONE, FALLBACK_HOLD])
    assert (v1[1], omega1[1]) == (v0[1], omega0[1])
    poses[1] = ref.pose[2]
    mpc.command(2, poses, ref)  # recovers, from a cold start
    assert not mpc.telemetry()["solver_failed"].any()


@pytest.mark.parametrize(("threads", "problems"), [(1, 1), (2, 2), (5, 3)])
def test_sets_up_one_problem_per_thread_once(
    paper_reference: Reference, monkeypatch: pytest.MonkeyPatch, threads: int, problems: int
) -> None:
    """One OSQP problem per thread (at most one per robot), set up on the first step only."""
    calls = []
    setup = mpc_module._Problem.__init__

    def counting_setup(self: mpc_module._Problem, *args: object) -> None:
        calls.append(self)
        setup(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(mpc_module._Problem, "__init__", counting_setup)
    run = simulate(LtvMpc(threads=threads), KinematicPlant(), paper_reference, n_robots=3)
    assert len(calls) == problems
    for key in ("solver_failed", "fallback", "solver_status", "iterations", "solve_time_us"):
        assert run.extra[key].shape == (3, paper_reference.n_samples)
    assert np.all(run.extra["solve_time_us"] > 0) and np.all(run.extra["iterations"] > 0)


def test_threads_default_to_the_cores_and_to_one_in_a_pool_worker(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(mpc_module, "available_cores", lambda: 4)
    mpc = LtvMpc()
    for n_robots, threads in ((1, 1), (3, 3), (10, 4), (2, 2)):
        mpc.reset(n_robots)
        assert mpc._n_threads == threads
    assert mpc._pool is not None and mpc._pool_threads == 4  # grown for 4, kept
    monkeypatch.setattr(mpc_module, "in_worker", lambda: True)
    mpc.reset(10)
    assert mpc._n_threads == 1


@pytest.mark.parametrize("threads", [0, -1, 2.5, True, "2"])
def test_a_bad_thread_count_fails_at_construction(threads: object) -> None:
    with pytest.raises(ValueError, match=r"threads: got .*; expected an integer >= 1 or None"):
        LtvMpc(threads=threads)  # type: ignore[arg-type]


def _simulate_three(mpc: LtvMpc) -> None:
    simulate(mpc, KinematicPlant(), circle_reference(radius=0.8, laps=0.05), n_robots=3, seed=0)


def test_sigint_reaches_python_after_solves_in_threads() -> None:
    """OSQP's solve swaps in a SIGINT listener of its own; solves at once in threads left it
    installed (Ctrl-C then reached nothing). Python's handler is back after every step, a
    SIGINT during the solves is held back until they end, one OSQP caught is raised again."""
    import ctypes
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers are set in the main thread only")
    seen: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: seen.append(number))
    try:
        simulate(LtvMpc(threads=2), KinematicPlant(), circle_reference(radius=0.8, laps=0.2),
                 n_robots=8, seed=0)  # fmt: skip
        signal.raise_signal(signal.SIGINT)
        assert seen == [signal.SIGINT]
        libc = ctypes.CDLL(None)
        libc.signal.argtypes, libc.signal.restype = (ctypes.c_int, ctypes.c_void_p), ctypes.c_void_p
        with mpc_module._python_sigint(lambda: False):
            libc.signal(signal.SIGINT, 1)  # SIG_IGN in C, as a racing listener leaves it
        signal.raise_signal(signal.SIGINT)
        assert seen == [signal.SIGINT] * 2
        with mpc_module._python_sigint(lambda: True):  # OSQP caught one: raised again
            pass
        assert seen == [signal.SIGINT] * 3
        with mpc_module._python_sigint(lambda: False):  # one during the solves: held back...
            signal.raise_signal(signal.SIGINT)
            assert seen == [signal.SIGINT] * 3
        assert seen == [signal.SIGINT] * 4  # ... and delivered to Python's handler after them
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_forked_child_does_not_use_the_parents_thread_pool() -> None:
    """A pool's threads are not forked: the child of a process whose MPC ran on threads makes
    its own (it waited forever on the inherited pool)."""
    import multiprocessing

    mpc = LtvMpc(threads=2)
    _simulate_three(mpc)
    assert mpc._pool is not None
    ref = circle_reference(radius=0.8, laps=0.05)
    mpc.command(0, np.tile(ref.pose[0], (3, 1)), ref)  # forked mid-episode, too
    for target, args in ((_simulate_three, (mpc,)), (mpc.command, (1, ref.pose[[1] * 3], ref))):
        child = multiprocessing.get_context("fork").Process(target=target, args=args)
        child.start()
        child.join(60)
        if child.exitcode is None:
            child.kill()
        assert child.exitcode == 0


# Main's commands and OSQP iterations (recorded on 554d902, whose LtvMpc went through osqp.OSQP
# with one problem for the batch) for the same inputs: the paper path's first 150 samples,
# "nominal": one robot from 0.1 m, 0.3 rad off on the kinematic plant; "combined": the four
# large offsets under the combined disturbance, seed 7 (ρ adapts, every limit binds).
RECORDED = Path(__file__).parent / "data" / "mpc_commands.npz"


def recorded_cases(ref: Reference, threads: int | None) -> dict[str, Run]:
    first = slice(0, 150)
    short = replace(ref, t=ref.t[first], pose=ref.pose[first], v=ref.v[first],
                    omega=ref.omega[first], kappa=ref.kappa[first], s=ref.s[first],
                    lap=ref.lap[first])  # fmt: skip
    starts = large_offset_starts(short)
    return {
        "nominal": simulate(LtvMpc(threads=threads), KinematicPlant(), short,
                            initial_pose=offset_start(short, 0.1, 0.3)),
        "combined": simulate(LtvMpc(threads=threads), make_plant("combined"), short,
                             initial_pose=starts, n_robots=len(starts), seed=7),
    }  # fmt: skip


@pytest.mark.parametrize("threads", [1, 2, 4])
def test_commands_are_mains_whatever_the_threads(paper_reference: Reference, threads: int) -> None:
    """Bit-identical to the recorded commands and iteration counts (max 330 iterations: the
    warm starts, ρ's restoration and the q = 0 re-scaling are all exercised)."""
    recorded = np.load(RECORDED)
    for name, run in recorded_cases(paper_reference, threads).items():
        np.testing.assert_array_equal(run.v, recorded[f"{name}_v"], err_msg=name)
        np.testing.assert_array_equal(run.omega, recorded[f"{name}_omega"], err_msg=name)
        np.testing.assert_array_equal(
            run.extra["iterations"], recorded[f"{name}_iterations"], err_msg=name
        )
    assert recorded["combined_iterations"].max() > 300


def test_a_strided_warm_start_is_read_as_its_values(paper_reference: Reference) -> None:
    """osqp 1.1.3's extension misreads a strided array (a strided row of the batch's warm starts
    gave other iterations and commands); _Problem.solve hands it a contiguous copy."""
    ref = paper_reference
    mpc = LtvMpc(threads=1)
    mpc.reset(1)
    mpc.command(0, offset_start(ref, 0.1, 0.3)[None], ref)
    lay = mpc._layout
    start = mpc._warm_xy[0, lay.shift_xy]
    e, rate, grad = np.array([0.05, 0.02, 0.1]), np.array([[-0.1, -0.3], [0.1, 0.3]]), np.zeros(2)
    results = []
    for strided in (False, True):
        if strided:  # the same values, every other element of a wider array
            start = np.repeat(start, 2)[::2]
            assert not start.flags.c_contiguous
        problem = mpc_module._Problem(lay, *mpc._step_rows(1, ref))
        out = np.empty(lay.n_xy)
        results.append((problem.solve(e, rate[0], rate[1], grad, start, out), out))
    assert results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])


def test_osqp_is_imported_by_the_first_solve_not_by_the_module() -> None:
    """`import nnpid.workflows` (every track and bench) and building an LtvMpc leave OSQP out;
    the first command imports it (the check can fail)."""
    code = ("import json, sys, numpy as np; import nnpid.workflows; "
            "from nnpid.controllers.mpc import LtvMpc; from nnpid.config import Config; "
            "mpc = LtvMpc(); before = 'osqp' in sys.modules; config = Config(); "
            "ref = config.reference(config.curve()); mpc.command(0, ref.pose[:1], ref); "
            "print(json.dumps([before, 'osqp' in sys.modules]))")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120)  # fmt: skip
    assert json.loads(proc.stdout.splitlines()[-1]) == [False, True]


def test_the_shifted_warm_start_moves_each_stage_one_step() -> None:
    layout = _Layout(MpcParams(horizon=3))
    x = np.arange(layout.n_x, dtype=float)
    shifted = x[layout.shift_x]
    np.testing.assert_array_equal(shifted[:12], [3, 4, 5, 6, 7, 8, 9, 10, 11, 9, 10, 11])
    np.testing.assert_array_equal(shifted[12:], [14, 15, 16, 17, 16, 17])
    y = np.arange(layout.n_rows, dtype=float)[layout.shift_y]
    np.testing.assert_array_equal(y[12:18], [14, 15, 16, 17, 16, 17])
    np.testing.assert_array_equal(y[18:], [20, 21, 22, 23, 22, 23])


def test_contract_batch_deterministic_pure(paper_reference: Reference) -> None:
    ref = paper_reference
    controller = LtvMpc()
    assert isinstance(controller, Controller)
    starts = np.stack([offset_start(ref, 0.5, 1.0), offset_start(ref, -0.05, -0.2), ref.pose[0]])
    batch = assert_batch_contract(controller, ref, starts)
    # The robots share one OSQP problem; solves long enough to adapt ρ (every 50 iterations)
    # happen, and still each robot of the batch moves exactly as it does alone.
    assert batch.extra["iterations"].max() > 50


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("horizon", 0, "horizon: got 0; expected an integer >= 1"),
     ("horizon", 101, "horizon: got 101; expected an integer <= 100"),
     ("horizon", 7.5, "horizon: got 7.5; expected an integer"),
     ("q", (1.0, -1.0, 1.0), "q[1]: got -1.0; expected a number >= 0"),
     ("r", (0.0, 1.0), "r[0]: got 0.0; expected a number > 0"),
     ("r_delta", (1.0,), "r_delta: got (1.0,); expected 2 entries"),
     ("terminal_weight", 0.0, "terminal_weight: "), ("v_max", float("nan"), "v_max: got nan"),
     ("v_min", 0.6, "v_min: got 0.6; expected below v_max = 0.5"),
     ("omega_max", -1.0, "omega_max: "), ("accel_max", 0.0, "accel_max: "),
     ("angular_accel_max", float("inf"), "angular_accel_max: got inf; expected a finite number"),
     ("eps_abs", 0.0, "eps_abs: "), ("max_iter", 0, "max_iter: "), ("rho", 0.0, "rho: "),
     ("check_termination", 0, "check_termination: ")],
)  # fmt: skip
def test_bad_parameters_name_the_field(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError) as info:
        MpcParams(**{field: value})  # type: ignore[arg-type]
    assert describe(info.value).startswith(message)


def test_a_refused_osqp_update_makes_the_robot_fall_back(paper_reference: Reference) -> None:
    """OSQP's update calls return an exit flag instead of raising; a refused update would leave
    the last robot's data in the solver, so the robot falls back instead of using that solve."""
    mpc = LtvMpc(threads=1)
    mpc.reset(2)
    pose = paper_reference.pose[[0, 0]] + np.array([[0.05, 0.0, 0.0], [0.0, 0.05, 0.0]])
    mpc.command(0, pose, paper_reference)
    solver = mpc._problems[0]._solver
    real = solver.warm_start
    calls = iter([7, 0])  # robot 0's warm start refused (OSQP_DATA_VALIDATION_ERROR-like)

    class Refusing:
        def __getattr__(self, name: str) -> object:
            return getattr(solver, name)

        def warm_start(self, *args: object) -> int:
            real(*args)
            return next(calls)

    mpc._problems[0]._solver = Refusing()
    mpc.command(1, pose, paper_reference)
    fallback = mpc.telemetry()["fallback"]
    assert fallback[0] != FALLBACK_NONE and fallback[1] == FALLBACK_NONE
