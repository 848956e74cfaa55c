"""Regulated Pure Pursuit: Nav2's geometry and speed heuristics, timing, limits and the contract."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_batch_contract, circle_reference

from nnpid.controllers.base import Controller
from nnpid.controllers.pure_pursuit import (
    RegulatedPurePursuit,
    RppParams,
    arc_curvature,
    regulated_speed,
)
from nnpid.metrics import position_error, summarize
from nnpid.plants.disturbances import DISTURBANCES, make_plant
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import simulate
from nnpid.trajectory.paths import path_curve
from nnpid.trajectory.reference import Reference, from_samples
from nnpid.trajectory.timing import paper_timing
from nnpid.validation import describe

DT = 0.1


def line_reference(speed: float, n: int) -> Reference:
    s = np.arange(n + 1) * speed * DT
    return from_samples(np.column_stack([s, 0 * s]), 0 * s, 0 * s, s, DT, closed=False)


def offset_start(ref: Reference, lateral: float, heading: float) -> np.ndarray:
    """The first desired pose moved `lateral` m to the left and turned by `heading` rad."""
    theta = ref.pose[0, 2]
    return ref.pose[0] + np.array([-lateral * np.sin(theta), lateral * np.cos(theta), heading])


def test_regulated_speed_is_nav2_curvature_heuristic() -> None:
    raw = np.full(5, 0.3)
    kappa = np.array([0.0, 1.0, 2.0, 4.0, 100.0])  # radii inf, 1, 0.5, 0.25, 0.01
    v = regulated_speed(raw, kappa, min_radius=0.5, min_speed=0.05)
    np.testing.assert_allclose(v, [0.3, 0.3, 0.3, 0.3 * 0.25 / 0.5, 0.05])
    slow = regulated_speed(np.array([0.02]), np.array([100.0]), 0.5, 0.05)
    np.testing.assert_allclose(slow, 0.02)  # the floor never raises the speed above raw


def test_arc_curvature_through_a_carrot_on_a_circle() -> None:
    radius, phi = 0.8, np.array([0.1, 0.4, -0.3])
    carrot = np.column_stack([radius * np.sin(phi), radius * (1 - np.cos(phi))])
    np.testing.assert_allclose(arc_curvature(carrot), np.full(3, 1 / radius))
    np.testing.assert_array_equal(arc_curvature(np.array([[0.5, 0.0], [0.01, 0.01]])), 0.0)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_converges_on_a_circle_from_an_offset(side: float) -> None:
    """From 0.1 m and 0.3 rad off: measured δ 0.104 mm after 15 s (pure pursuit's steady offset
    inside an arc, here for ℓ = ℓ_min = 0.25 m), 3.0 mm at the end."""
    ref = circle_reference()
    run = simulate(RegulatedPurePursuit(), KinematicPlant(), ref,
                   initial_pose=offset_start(ref, 0.1 * side, 0.3 * side))  # fmt: skip
    delta = position_error(run)
    assert delta.max() < 0.15
    assert delta[(run.t > 15) & (run.t < run.t[-1] - 1.0)].max() < 1.2e-4
    assert delta[-1] < 4e-3  # the path's end: the carrot runs onto the extended tangent


def test_converges_on_the_paper_path_from_an_offset(paper_reference: Reference) -> None:
    """Measured: max δ 109 mm (the start), 12.7 mm after 20 s (the corners), 8.6 mm at the end."""
    ref = paper_reference
    run = simulate(RegulatedPurePursuit(), KinematicPlant(), ref,
                   initial_pose=offset_start(ref, 0.1, 0.3))  # fmt: skip
    delta = position_error(run)
    assert delta.max() < 0.12
    assert delta[run.t > 20].max() < 0.015
    assert delta[-1] < 0.01


def test_keeps_close_to_the_paper_path_from_its_start(paper_reference: Reference) -> None:
    """Started on the path: max δ 12.7 mm (pure pursuit cuts the corners by its lookahead; with
    ℓ_min = 0.15 m it is 3.2 mm, at the price of the overshoot tested below)."""
    run = simulate(RegulatedPurePursuit(), KinematicPlant(), paper_reference)
    assert summarize(run).max_position_error_m < 0.015
    short = simulate(RegulatedPurePursuit(RppParams(min_lookahead_dist=0.15)), KinematicPlant(),
                     paper_reference)  # fmt: skip
    assert summarize(short).max_position_error_m < 4e-3
    np.testing.assert_array_equal(run.extra["index"], np.arange(paper_reference.n_samples))


def test_carrot_is_on_the_lookahead_circle(paper_reference: Reference) -> None:
    ref = paper_reference
    run = simulate(RegulatedPurePursuit(), KinematicPlant(), ref,
                   initial_pose=offset_start(ref, 0.05, 0.1))  # fmt: skip
    p = RppParams()
    expected = np.clip(np.append(ref.v[0], run.v[:-1]) * p.lookahead_time, p.min_lookahead_dist,
                       p.max_lookahead_dist)  # fmt: skip
    np.testing.assert_allclose(run.extra["lookahead"], expected)
    dist = np.linalg.norm(run.extra["carrot"] - run.pose[:, :2], axis=1)
    np.testing.assert_allclose(dist, run.extra["lookahead"], rtol=1e-9)


def test_acceleration_limit_holds_and_binds(paper_reference: Reference) -> None:
    """0.3 m behind on the path: the catch-up is limited to a_max Δt per step."""
    ref = paper_reference
    start = ref.pose[0] - 0.3 * np.array([np.cos(ref.pose[0, 2]), np.sin(ref.pose[0, 2]), 0.0])
    p = RppParams()
    run = simulate(RegulatedPurePursuit(p), KinematicPlant(), ref, initial_pose=start)
    dv = np.abs(np.diff(np.append(ref.v[0], run.v)))  # before its first command: V = V_d,0
    assert dv.max() <= p.max_linear_accel * DT + 1e-12
    assert np.sum(dv > p.max_linear_accel * DT - 1e-9) >= 2  # the limit was active
    assert (
        np.all((run.v >= 0) & (run.v <= p.desired_linear_vel))
        and np.abs(run.omega).max() <= p.max_angular_vel
    )


def test_along_track_term_keeps_the_timing(paper_reference: Reference) -> None:
    """Without it (k_s = 0, Nav2's speed law on V_d) a robot 0.3 m behind stays behind."""
    ref = paper_reference
    start = ref.pose[0] - 0.3 * np.array([np.cos(ref.pose[0, 2]), np.sin(ref.pose[0, 2]), 0.0])
    timed = simulate(RegulatedPurePursuit(), KinematicPlant(), ref, initial_pose=start)
    untimed = simulate(RegulatedPurePursuit(RppParams(along_track_gain=0.0)), KinematicPlant(),
                       ref, initial_pose=start)  # fmt: skip
    assert position_error(timed)[ref.t > 10].max() < 0.015
    assert position_error(untimed)[ref.t > 10].min() > 0.25
    assert untimed.extra["along_track_error"][-1] > 0.25


def test_slower_on_tight_curvature_than_on_a_straight() -> None:
    """With Nav2's r_min = 0.9 m, a 0.4 m circle is driven at v_max 0.4/0.9, a line at V_d."""
    p = RppParams(regulated_linear_scaling_min_radius=0.9)
    circle = circle_reference(radius=0.4, laps=2)
    line = line_reference(0.3, circle.n_samples - 1)
    on_circle = simulate(RegulatedPurePursuit(p), KinematicPlant(), circle)
    on_line = simulate(RegulatedPurePursuit(p), KinematicPlant(), line)
    settled = circle.t > 5
    np.testing.assert_allclose(on_circle.v[settled], p.desired_linear_vel * 0.4 / 0.9, rtol=0.02)
    np.testing.assert_allclose(on_line.v, 0.3)
    np.testing.assert_allclose(on_circle.extra["curvature"][settled], 1 / 0.4, rtol=0.02)


def test_without_the_curvature_heuristic_the_tight_circle_keeps_its_speed() -> None:
    """use_regulated_linear_velocity_scaling = false (Nav2's switch): the same 0.4 m circle at
    the speed the time-keeping law asks (V_d = 0.3 m/s, the robot on time), not 0.5 x 0.4/0.9."""
    p = RppParams(regulated_linear_scaling_min_radius=0.9,
                  use_regulated_linear_velocity_scaling=False)  # fmt: skip
    circle = circle_reference(radius=0.4, laps=2)
    run = simulate(RegulatedPurePursuit(p), KinematicPlant(), circle)
    np.testing.assert_allclose(run.v[circle.t > 5], 0.3, rtol=0.02)


def test_a_fixed_lookahead_when_not_velocity_scaled(paper_reference: Reference) -> None:
    """use_velocity_scaled_lookahead_dist = false (Nav2's default): ℓ = lookahead_dist always,
    and the carrot is on that circle."""
    p = RppParams(use_velocity_scaled_lookahead_dist=False, lookahead_dist=0.4)
    ref = paper_reference
    run = simulate(RegulatedPurePursuit(p), KinematicPlant(), ref,
                   initial_pose=offset_start(ref, 0.05, 0.1))  # fmt: skip
    np.testing.assert_array_equal(run.extra["lookahead"], 0.4)
    dist = np.linalg.norm(run.extra["carrot"] - run.pose[:, :2], axis=1)
    np.testing.assert_allclose(dist, 0.4, rtol=1e-9)


def test_window_search_follows_laps(paper_reference: Reference) -> None:
    """On two laps of a closed path the closest sample advances into lap 2, never back."""
    ref = paper_reference.laps(2)
    run = simulate(RegulatedPurePursuit(), KinematicPlant(), ref,
                   initial_pose=offset_start(ref, 0.05, 0.1))  # fmt: skip
    index = run.extra["index"]
    assert np.all(np.diff(index) >= 0) and index[-1] >= ref.n_samples - 3


def test_contract_batch_deterministic_pure(paper_reference: Reference) -> None:
    ref = paper_reference
    controller = RegulatedPurePursuit()
    assert isinstance(controller, Controller)
    starts = np.stack([offset_start(ref, 0.1, 0.3), offset_start(ref, -0.05, -0.2), ref.pose[0]])
    assert_batch_contract(controller, ref, starts)


def test_lookahead_above_the_offset_avoids_the_overshoot() -> None:
    """Under the combined disturbance (0.2 m, 0.3 rad start, lag, latency, ...) on a circle: with
    ℓ_min = 0.25 m > 0.2 m the robot never gets further from the path than it started (measured
    219 mm); with 0.15 m the carrot is the closest sample, the robot turns square onto the path
    and overshoots to 581 mm. Both settle in lap 2 (measured 17 mm)."""
    ref = paper_timing(path_curve("circle"), 0.1, 0.3).laps(2)
    for min_lookahead, bound in ((0.25, 0.23), (0.15, None)):
        params = RppParams(min_lookahead_dist=min_lookahead)
        run = simulate(RegulatedPurePursuit(params), make_plant("combined"), ref, n_robots=4,
                       seed=3)  # fmt: skip
        delta = position_error(run)
        if bound is None:
            assert delta.max() > 0.4
        else:
            assert delta.max() < bound
        assert delta[:, ref.lap == 1].max() < 0.025


@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_limits_hold_and_it_tracks_under_every_disturbance(
    paper_reference: Reference, disturbance: str
) -> None:
    """Each benchmark disturbance on two laps of the paper path: V in [0, v_max], |Ω| <= ω_max,
    |ΔV| <= a_max Δt, and lap 2 within 25 mm (measured worst of 100 combined runs: 21.8 mm)."""
    ref = paper_reference.laps(2)
    p = RppParams()
    run = simulate(RegulatedPurePursuit(p), make_plant(disturbance), ref, n_robots=3, seed=11)
    dv = np.abs(np.diff(np.concatenate([np.full((3, 1), ref.v[0]), run.v], axis=1), axis=1))
    assert np.all(np.isfinite(run.v)) and np.all(np.isfinite(run.omega))
    assert (
        np.all((run.v >= 0) & (run.v <= p.desired_linear_vel))
        and np.abs(run.omega).max() <= p.max_angular_vel
    )
    assert dv.max() <= p.max_linear_accel * ref.dt + 1e-12
    assert position_error(run)[:, ref.lap == 1].max() < 0.025
    assert not run.extra["pose_invalid"].any()


def test_a_non_finite_pose_holds_the_last_command(paper_reference: Reference) -> None:
    ref = paper_reference
    rpp = RegulatedPurePursuit()
    rpp.reset(2)
    poses = np.stack([ref.pose[0], ref.pose[0]])
    rpp.command(0, poses, ref)
    v0, omega0 = rpp.command(1, poses, ref)
    index = rpp.telemetry()["index"].copy()
    poses[1] = [np.nan, 1.0, np.inf]
    v1, omega1 = rpp.command(2, poses, ref)
    telemetry = rpp.telemetry()
    np.testing.assert_array_equal(telemetry["pose_invalid"], [False, True])
    assert (v1[1], omega1[1]) == (v0[1], omega0[1])
    assert telemetry["index"][1] == index[1]
    poses[1] = ref.pose[3]
    v3, omega3 = rpp.command(3, poses, ref)
    assert np.all(np.isfinite(v3)) and np.all(np.isfinite(omega3))
    assert not rpp.telemetry()["pose_invalid"].any()


@pytest.mark.parametrize(
    ("field", "value"),
    [("lookahead_time", 0.0), ("min_lookahead_dist", -0.1), ("max_lookahead_dist", 0.1),
     ("lookahead_dist", 0.0), ("regulated_linear_scaling_min_radius", float("nan")),
     ("regulated_linear_scaling_min_speed", -0.01), ("along_track_gain", -1.0),
     ("desired_linear_vel", 0.0), ("max_angular_vel", float("inf")), ("max_linear_accel", 0.0),
     ("search_window", 1)],
)  # fmt: skip
def test_bad_parameters_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError) as info:
        RppParams(**{field: value})  # type: ignore[arg-type]
    assert describe(info.value).startswith(f"{field}: got ")
