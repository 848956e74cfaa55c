"""Paths of awkward shape (issue 7 §4): cusps, collinear closed paths, overshooting hairpins."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from conftest import physical
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nnpid.cli import main
from nnpid.config import Config, PathConfig
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import Kanayama, KanayamaGains
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.metrics import direction_change_table, summarize
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot
from nnpid.sim import simulate
from nnpid.trajectory.nurbs import interpolate
from nnpid.trajectory.points import PAPER_POINTS
from nnpid.trajectory.timing import paper_timing, profile_timing

COLLINEAR_CLOSED = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [0, 0]], dtype=float)
REVERSING_OPEN = np.array([[0, 0], [2, 0], [1, 0], [3, 0]], dtype=float)
HAIRPIN = np.array([[0, 0], [1.9, 0], [2, 0.02], [1.9, 0.04], [0, 0.04]])  # within 2 m


@pytest.mark.parametrize("points", [COLLINEAR_CLOSED, REVERSING_OPEN], ids=["closed", "open"])
@pytest.mark.parametrize("timing", [paper_timing, profile_timing])
def test_a_path_that_reverses_on_itself_is_refused_naming_where(points, timing) -> None:
    """No kappa = NaN and no 180° heading jump in one step: a ValueError naming the spot, the
    first turning point of x(u) (y = 0 throughout) to within one step of 0.03 m."""
    curve = interpolate(points)
    u = np.linspace(*curve.domain, 100_001)
    dx = curve.derivatives(u, order=1)[1][:, 0]
    turn = curve.point(u[np.flatnonzero(np.sign(dx[1:]) != np.sign(dx[:-1]))[0]])[0]
    with pytest.raises(ValueError, match=r"reverses on itself \(a cusp\) at \((\S+), 0\) m") as e:
        timing(curve)
    assert float(str(e.value).split("at (")[1].split(",")[0]) == pytest.approx(turn, abs=0.031)


def test_a_cusp_is_one_line_naming_the_file(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "line.csv"
    csv.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in COLLINEAR_CLOSED))
    assert main(["track", "--points", str(csv), "--controller", "pid_tv", "--out",
                 str(tmp_path / "o")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith(f"error: {csv}: the path reverses on itself") and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_every_reference_heading_turns_less_than_a_quarter_turn_a_step() -> None:
    """The paper's path passes the cusp check with a wide margin (max turn a step << 90°)."""
    ref = paper_timing(interpolate(PAPER_POINTS))
    assert np.max(np.abs(np.diff(ref.pose[:, 2]))) < 0.2 and np.all(np.isfinite(ref.kappa))


def test_an_overshooting_chord_length_hairpin_gets_a_note(caplog) -> None:
    """A hairpin drawn within 2 m: the chord-length curve is 22.6 m, centripetal 4.01 m."""
    assert interpolate(HAIRPIN).arc_length() == pytest.approx(22.57, abs=0.01)
    assert interpolate(HAIRPIN, parametrization="centripetal").arc_length() < 4.02
    with caplog.at_level(logging.INFO, logger="nnpid"):
        Config().curve(HAIRPIN, warn=True)
        Config().curve(PAPER_POINTS, warn=True)
        Config(path=PathConfig(parametrization="centripetal")).curve(HAIRPIN, warn=True)
    notes = [r.getMessage() for r in caplog.records]
    assert notes == [
        "note: path.parametrization = 'chord': the curve is 22.6 m long, 5.64x its way-points' "
        "polygon (4 m): it overshoots between unevenly spaced points; 'centripetal' gives 4.01 m"
    ]


def _path(points: list[tuple[float, float]]) -> np.ndarray:
    pts = np.array(points)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assume(np.all(gaps > 0.05))  # way-points a robot can tell apart
    return pts


WAYPOINTS = st.lists(st.tuples(physical(-3, 3), physical(-3, 3)), min_size=4, max_size=7)


@settings(max_examples=15)
@given(
    points=WAYPOINTS, a_max=physical(0.01, 5.0), dt=st.sampled_from([0.05, 0.1, 0.2]),
    omega_max=st.none() | physical(0.2, 3.0), wheel=st.none() | physical(2.0, 20.0),
)  # fmt: skip
def test_the_profile_law_never_exceeds_its_own_limits(points, a_max, dt, omega_max, wheel):
    """V_d <= v_max, |Ω_d| <= Ω_max, |wheel| <= the wheel limit on every step of any path (the
    feedforward of a step is its chord over sinc(Δθ/2), above the profile's speed where the
    curvature changes within the step: it once gave 0.469 m/s for 0.3)."""
    robot = Robot(max_wheel_speed=wheel)
    try:
        curve = interpolate(_path(points))
    except ValueError:  # e.g. a closed list of 3 distinct points
        assume(False)
    try:
        ref = profile_timing(curve, dt, 0.3, a_max, omega_max, robot, resolution=0.01)
    except ValueError as exc:  # a cusp is refused (test above)
        assume("reverses on itself" not in str(exc))
        raise
    assert np.max(ref.v) <= 0.3 * (1 + 1e-12)
    if omega_max is not None:
        assert np.max(np.abs(ref.omega)) <= omega_max * (1 + 1e-12)
    if wheel is not None:
        assert np.max(np.abs(robot.wheel_speeds(ref.v, ref.omega))) <= wheel * (1 + 1e-12)


def test_the_profile_law_on_the_papers_path_with_a_small_a_max() -> None:
    ref = profile_timing(interpolate(PAPER_POINTS), 0.1, 0.3, 0.005)
    assert 0.29 < np.max(ref.v) <= 0.3 and ref.closed


@settings(max_examples=5)
@given(
    angle=physical(-np.pi, np.pi), shift=st.tuples(physical(-1e4, 1e4), physical(-1e4, 1e4)),
    start=st.tuples(physical(-0.1, 0.1), physical(-0.1, 0.1), physical(-0.3, 0.3)),
)  # fmt: skip
def test_every_metric_is_invariant_under_moving_and_rotating_path_and_robot(angle, shift, start):
    """Path and robot moved and rotated together (up to 10 km, map coordinates): the same
    metrics and Table-3 errors for every controller, to rounding."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    results = []
    for r, t in ((np.eye(2), np.zeros(2)), (rot, np.array(shift))):
        ref = paper_timing(interpolate(PAPER_POINTS[:8] @ r.T + t))
        pose0 = ref.pose[0] + np.array([*(r @ start[:2]), start[2]])
        row = []
        for controller in (Feedforward(), PidTv(PidTvGains()), Kanayama(KanayamaGains())):
            run = simulate(controller, KinematicPlant(), ref, initial_pose=pose0)
            table = direction_change_table(run, ref.direction_changes())
            row.append((summarize(run).as_dict(), table[:, 4]))
        results.append(row)
    for (here, table_here), (there, table_there) in zip(*results, strict=True):
        for key in here:
            assert there[key] == pytest.approx(here[key], rel=1e-6, abs=1e-9), key
        np.testing.assert_allclose(table_there, table_here, rtol=1e-6, atol=1e-6)  # mm


def test_a_path_that_stops_is_one_line_without_a_warning(tmp_path: Path, capsys) -> None:
    """A symmetric out-and-back closed path has C' = 0 at its ends: κ is 0/0 there. One line
    saying so; no numpy RuntimeWarning first (pytest turns warnings into errors)."""
    csv = tmp_path / "back.csv"
    csv.write_text("x,y\n0,0\n1,0\n2,0\n1,0\n0,0\n")
    assert main(["track", "--points", str(csv), "--controller", "pid_tv", "--out",
                 str(tmp_path / "o")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the curve stops there (C' = 0, no heading)" in err, err
