"""The benchmark's named paths: the geometry each one promises."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.trajectory.nurbs import interpolate
from nnpid.trajectory.paths import PATHS, circle, path_curve, path_points, random_closed


def _curvature(name_or_points: str | np.ndarray, samples: int = 20001) -> np.ndarray:
    curve = (
        path_curve(name_or_points)
        if isinstance(name_or_points, str)
        else interpolate(name_or_points)
    )
    return curve.curvature(np.linspace(*curve.domain, samples))


def test_the_standard_paths_are_all_there() -> None:
    expected = {"paper", "circle", "lemniscate", "s_curve", "tight_turn"}
    assert expected | {f"random_{i}" for i in range(10)} == set(PATHS)


def test_circle_has_curvature_one_over_its_radius() -> None:
    """The cubic through 24 points of the circle bends within 0.6 % of 1/R."""
    np.testing.assert_allclose(_curvature(circle(radius=1.0)), 1.0, rtol=6e-3)


def test_tight_turn_turns_no_tighter_than_a_quarter_metre() -> None:
    assert 1 / np.abs(_curvature("tight_turn")).max() == pytest.approx(0.25, rel=1e-3)


def test_lemniscate_turns_both_ways_and_s_curve_is_open() -> None:
    kappa = _curvature("lemniscate")
    assert kappa.max() > 0 > kappa.min()
    points = path_points("s_curve")
    assert not np.allclose(points[0], points[-1])
    assert all(np.allclose(path_points(n)[0], path_points(n)[-1]) for n in PATHS if n != "s_curve")


@settings(max_examples=15)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_random_paths_are_closed_smooth_and_depend_on_the_seed_only(seed: int) -> None:
    points = random_closed(seed)
    np.testing.assert_array_equal(points, random_closed(seed))
    np.testing.assert_array_equal(points[0], points[-1])
    assert 1 / np.abs(_curvature(points, 4000)).max() >= 0.3 * (1 - 1e-3)


def test_unknown_path_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown path 'moon'"):
        path_points("moon")
