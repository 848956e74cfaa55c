"""Recorded paths approximated to a tolerance (The NURBS Book §9.4.1), not interpolated."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import physical
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.config import Config, PathConfig
from nnpid.trajectory.approximation import approximate, thin
from nnpid.trajectory.nurbs import interpolate
from nnpid.validation import describe


def ellipse(count: int, closed: bool, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    t = np.linspace(0.0, 2 * np.pi if closed else 1.5 * np.pi, count)
    xy = np.column_stack([3 * np.cos(t), 2 * np.sin(t)])
    xy += np.random.default_rng(seed).normal(0.0, noise, xy.shape)
    if closed:
        xy[-1] = xy[0]
    return xy


def distance_to_ellipse(xy: np.ndarray) -> np.ndarray:
    """Distance of each point to the ellipse x = 3 cos t, y = 2 sin t (dense sampling)."""
    t = np.linspace(0.0, 2 * np.pi, 6001)
    curve = np.column_stack([3 * np.cos(t), 2 * np.sin(t)])
    out = np.empty(len(xy))
    for i in range(0, len(xy), 200):
        block = xy[i : i + 200]
        out[i : i + 200] = np.min(np.linalg.norm(block[:, None] - curve[None], axis=2), axis=1)
    return out


@pytest.mark.parametrize("closed", [False, True])
@given(seed=st.integers(0, 2**32 - 1), noise=physical(0.0, 0.004))
@settings(max_examples=4)
def test_noisy_recording_is_fitted_within_tolerance_near_the_true_path(closed, seed, noise):
    rec = ellipse(1500, closed, noise, seed)
    tol = 0.01
    curve = approximate(rec, tol)
    u = np.linspace(*curve.domain, 801)
    off = distance_to_ellipse(curve.point(u))  # from the noiseless path
    assert np.sqrt(np.mean(off**2)) < tol  # the tolerance is an RMS bound ...
    assert np.max(off) < 2 * tol  # ... and the worst point stays within twice it
    assert len(curve.control_points) < len(rec) / 20  # an approximation, not an interpolation
    assert curve.closed == closed
    if not closed:  # eq. (9.63): the open fit keeps the recording's end points
        np.testing.assert_array_equal(curve.point(curve.domain[0]), rec[0])
        np.testing.assert_array_equal(curve.point(curve.domain[1]), rec[-1])


def test_closed_fit_is_c2_across_the_seam():
    curve = approximate(ellipse(2000, True), 0.005)
    a, b = curve.domain
    d = curve.derivatives(np.array([a, b]), order=2)
    np.testing.assert_allclose(d[:, 0], d[:, 1], atol=1e-9)


def test_a_stop_with_jitter_collapses_and_leaves_no_cusp():
    """50 Hz at 0.3 m/s with a 20 s stop: 1000 jittering samples on one spot."""
    rng = np.random.default_rng(1)
    go = np.column_stack([np.linspace(0, 5, 834), np.zeros(834)])
    stop = go[-1] + rng.normal(0.0, 0.001, (1000, 2))
    on = np.column_stack([5 + np.linspace(0, 5, 834)[1:], np.linspace(0, 2, 834)[1:]])
    rec = np.vstack([go, stop, on])
    assert len(thin(rec, 0.005)) <= len(go) + len(on) + 1  # the stop collapses to one point
    curve = approximate(rec, 0.01)
    u = np.linspace(*curve.domain, 20001)
    theta = np.unwrap(np.arctan2(*curve.derivatives(u, order=1)[1][:, ::-1].T))
    assert np.max(np.abs(np.diff(theta))) < 0.05  # no heading jump (a cusp turns by π)


def test_tolerance_below_reach_is_refused_naming_the_key():
    config = Config(path=PathConfig(fit="approximate", tolerance=1e-9))
    with pytest.raises(ValueError, match="path.tolerance: the recording cannot be approximated"):
        config.curve(ellipse(300, False, noise=0.01))


def test_config_decides_recording_and_keeps_the_paper_interpolating():
    paper = Config().curve()
    exact = interpolate(Config().points())
    np.testing.assert_array_equal(paper.control_points, exact.control_points)
    rec = ellipse(500, True)
    assert len(Config().curve(rec).control_points) < 100
    assert len(Config(path=PathConfig(fit="interpolate")).curve(rec).control_points) > 400


@pytest.mark.parametrize("field", ["fit", "tolerance"])
def test_bad_path_fit_keys_name_the_field(field):
    value = {"fit": "spline", "tolerance": -1.0}[field]
    with pytest.raises(ValueError) as info:
        PathConfig(**{field: value})  # type: ignore[arg-type]
    assert describe(info.value).startswith(f"{field}: got ")
