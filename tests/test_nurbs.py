"""Tests for nnpid.trajectory.nurbs: evaluation, derivatives, curvature, arc length, fitting."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pytest
from conftest import physical
from geomdl import NURBS
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nnpid.trajectory.nurbs import Nurbs, interpolate

# Table 2 of the paper: a closed list of via points (the last repeats the first).
TABLE2 = np.array(
    [
        (0, 1),
        (0, 1.5),
        (0.5, 2),
        (1.5, 2),
        (2.5, 0),
        (3.5, 0),
        (4, 0.5),
        (4, 1.5),
        (3.5, 2),
        (1.5, 2),
        (1.5, 0),
        (0.5, 0),
        (0, 0.5),
        (0, 1),
    ],
    dtype=float,
)

Kind = Literal["chord", "centripetal"]

CIRCLE_KNOTS = [0, 0, 0, 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1, 1, 1]


def chord_parameters(points: np.ndarray, kind: str = "chord") -> np.ndarray:
    """ū_k along the polyline through `points` (for a closed list, points[-1] == points[0])."""
    chords = np.hypot(*np.diff(points, axis=0).T)
    if kind == "centripetal":
        chords = np.sqrt(chords)
    return np.concatenate([[0.0], np.cumsum(chords)]) / chords.sum()


def circle(radius: float, clockwise: bool = False) -> Nurbs:
    """The NURBS Book's nine-point rational quadratic circle (Fig. 7.16)."""
    square = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0)]
    ctrl = radius * np.array(square, dtype=float)
    if clockwise:
        ctrl[:, 1] *= -1
    weights = np.array([1.0, math.sqrt(0.5)] * 4 + [1.0])
    return Nurbs(2, ctrl, weights, np.array(CIRCLE_KNOTS, dtype=float))


def random_rational_curve(seed: int, degree: int = 3, count: int = 8) -> Nurbs:
    rng = np.random.default_rng(seed)
    spans = np.cumsum(rng.uniform(0.5, 1.5, count - degree))
    interior = spans[:-1] / spans[-1]  # knot spans of comparable length
    knots = np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])
    return Nurbs(degree, rng.normal(size=(count, 2)), rng.uniform(0.5, 2.0, count), knots)


def geomdl_curve(curve: Nurbs) -> NURBS.Curve:
    reference = NURBS.Curve()
    reference.degree = curve.degree
    reference.ctrlpts = curve.control_points.tolist()
    reference.weights = curve.weights.tolist()
    reference.knotvector = curve.knots.tolist()
    return reference


# --------------------------------------------------------------------------- closed (periodic)


@pytest.mark.parametrize("kind", ["chord", "centripetal"])
@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_table2_closed_interpolates_every_point(degree: int, kind: Kind) -> None:
    curve = interpolate(TABLE2, degree=degree, parametrization=kind)
    assert curve.domain == (0.0, 1.0)
    np.testing.assert_allclose(
        curve.point(chord_parameters(TABLE2, kind)), TABLE2, rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(curve.point(curve.domain), TABLE2[[0, -1]], rtol=0, atol=1e-9)
    assert np.all(curve.weights == 1.0)


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_table2_closed_is_c_p_minus_1_across_the_closure(degree: int) -> None:
    curve = interpolate(TABLE2, degree=degree)
    a, b = curve.domain
    start, end = curve.derivatives(a, order=degree - 1), curve.derivatives(b, order=degree - 1)
    for k in range(degree):
        scale = max(1.0, float(np.abs(start[k]).max()))
        np.testing.assert_allclose(end[k], start[k], rtol=0, atol=1e-9 * scale, err_msg=f"C{k}")


def test_table2_cubic_closure_derivatives_are_nontrivial() -> None:
    # The C1/C2 comparison above must not pass because the derivatives vanish at the seam.
    d = interpolate(TABLE2).derivatives(0.0, order=2)
    assert np.linalg.norm(d[1]) > 1.0
    assert np.linalg.norm(d[2]) > 1.0


def test_closed_flag_without_repeated_point_gives_same_curve() -> None:
    auto = interpolate(TABLE2)
    explicit = interpolate(TABLE2[:-1], closed=True)
    np.testing.assert_array_equal(explicit.knots, auto.knots)
    np.testing.assert_allclose(explicit.control_points, auto.control_points, atol=1e-12)


def test_closed_curve_wraps_its_control_points() -> None:
    curve = interpolate(TABLE2, degree=3)
    p = curve.degree
    np.testing.assert_array_equal(curve.control_points[-p:], curve.control_points[:p])
    assert len(curve.control_points) == len(TABLE2) - 1 + p


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_table2_open_when_closed_is_false(degree: int) -> None:
    curve = interpolate(TABLE2, degree=degree, closed=False)
    p = curve.degree
    np.testing.assert_array_equal(curve.knots[: p + 1], 0.0)
    np.testing.assert_array_equal(curve.knots[-p - 1 :], 1.0)
    np.testing.assert_allclose(curve.point(chord_parameters(TABLE2)), TABLE2, rtol=0, atol=1e-9)
    if degree > 1:  # the polyline's first and last legs of Table 2 happen to be parallel
        d = curve.derivatives(np.array(curve.domain), order=1)
        assert not np.allclose(d[1][0], d[1][1], atol=1e-3)  # an open fit has a seam corner


@settings(max_examples=40)
@given(
    degree=st.integers(1, 4),
    raw=st.lists(st.tuples(physical(-5, 5), physical(-5, 5)), min_size=5, max_size=10),
)
def test_closed_property_interpolates_and_closes(
    degree: int, raw: list[tuple[float, float]]
) -> None:
    points = np.array(raw)
    closing = np.vstack([points, points[:1]])
    assume(np.min(np.hypot(*np.diff(closing, axis=0).T)) >= 1e-3)
    curve = interpolate(points, degree=degree, closed=True)
    assert curve.domain == (0.0, 1.0)
    np.testing.assert_allclose(curve.point(chord_parameters(closing)), closing, rtol=0, atol=1e-9)
    start, end = curve.derivatives(0.0, degree - 1), curve.derivatives(1.0, degree - 1)
    for k in range(degree):
        tol = 1e-9 * max(1.0, float(np.abs(start[k]).max()))
        np.testing.assert_allclose(end[k], start[k], rtol=0, atol=tol, err_msg=f"C{k}")


# --------------------------------------------------------------------------- open (A9.1)


@st.composite
def open_polylines(draw: st.DrawFn) -> tuple[int, np.ndarray]:
    degree = draw(st.integers(1, 3))  # higher degrees get ill-conditioned on such data
    count = draw(st.integers(degree + 1, 12))
    start = draw(st.tuples(physical(-10, 10), physical(-10, 10)))
    lengths = draw(st.lists(physical(1e-3, 3.0), min_size=count - 1, max_size=count - 1))
    angles = draw(st.lists(physical(0.0, 2 * math.pi), min_size=count - 1, max_size=count - 1))
    steps = np.c_[np.cos(angles), np.sin(angles)] * np.array(lengths)[:, None]
    return degree, np.vstack([start, np.asarray(start) + np.cumsum(steps, axis=0)])


@pytest.mark.parametrize("kind", ["chord", "centripetal"])
@settings(max_examples=60)
@given(case=open_polylines())
def test_open_interpolation_passes_through_points(kind: Kind, case: tuple[int, np.ndarray]) -> None:
    degree, points = case
    curve = interpolate(points, degree=degree, parametrization=kind, closed=False)
    assert curve.domain == (0.0, 1.0)
    np.testing.assert_allclose(
        curve.point(chord_parameters(points, kind)), points, rtol=0, atol=1e-9
    )


def test_open_knots_are_averaged() -> None:
    # Eq. 9.8 for p = 3: u_{j+3} = (ū_j + ū_{j+1} + ū_{j+2}) / 3.
    params = chord_parameters(TABLE2)
    curve = interpolate(TABLE2, closed=False)
    expected = [np.mean(params[j : j + 3]) for j in range(1, len(TABLE2) - 3)]
    np.testing.assert_allclose(curve.knots[4:-4], expected, rtol=0, atol=1e-15)


def test_degree_one_interpolation_is_the_polyline() -> None:
    curve = interpolate(TABLE2, degree=1, closed=False)
    polygon_length = float(np.sum(np.hypot(*np.diff(TABLE2, axis=0).T)))
    assert curve.arc_length() == pytest.approx(polygon_length, rel=1e-13)
    np.testing.assert_allclose(
        curve.point(0.5 * (curve.knots[1:-2] + curve.knots[2:-1])),
        0.5 * (TABLE2[:-1] + TABLE2[1:]),
        atol=1e-12,
    )


# --------------------------------------------------------------------------- circle, curvature


@pytest.mark.parametrize("radius", [0.5, 1.0, 3.0])
def test_exact_circle(radius: float) -> None:
    curve = circle(radius)
    u = np.concatenate([np.linspace(0.0, 1.0, 401), CIRCLE_KNOTS])
    np.testing.assert_allclose(np.hypot(*curve.point(u).T), radius, rtol=0, atol=1e-9)
    np.testing.assert_allclose(curve.curvature(u), 1.0 / radius, rtol=0, atol=1e-9)
    assert curve.arc_length() == pytest.approx(2 * math.pi * radius, rel=0, abs=1e-9)
    assert curve.arc_length(0.0, 0.25) == pytest.approx(0.5 * math.pi * radius, abs=1e-12)


def test_clockwise_circle_has_negative_curvature() -> None:
    u = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(circle(2.0, clockwise=True).curvature(u), -0.5, atol=1e-9)


def test_interpolated_circle() -> None:
    # The periodic cubic spline overshoots the curvature at the nodes by ≈ h²/12, h = 2π/N,
    # so N = 64 (h²/12 ≈ 8e-4) is needed for 1e-3; N = 40 would give ≈ 2e-3.
    theta = np.linspace(0.0, 2 * math.pi, 65)
    points = np.c_[np.cos(theta), np.sin(theta)]
    points[-1] = points[0]
    curve = interpolate(points)
    u = np.linspace(0.0, 1.0, 2001)
    np.testing.assert_allclose(curve.curvature(u), 1.0, rtol=0, atol=1e-3)
    assert curve.arc_length() == pytest.approx(2 * math.pi, abs=1e-4)
    np.testing.assert_allclose(np.hypot(*curve.point(u).T), 1.0, atol=1e-5)


def test_curvature_sign_follows_turning_direction() -> None:
    left_turn = interpolate([(0, 0), (1, 0), (2, 1), (2, 2)])
    assert np.all(left_turn.curvature(np.linspace(0.2, 0.8, 7)) > 0)
    right_turn = interpolate([(0, 0), (1, 0), (2, -1), (2, -2)])
    assert np.all(right_turn.curvature(np.linspace(0.2, 0.8, 7)) < 0)


# --------------------------------------------------------------------------- vs geomdl


def compare_with_geomdl(curve: Nurbs, samples: int = 41) -> None:
    """geomdl normalises the knot vector to [0, 1]; map parameters and derivatives."""
    reference = geomdl_curve(curve)
    k0, k1 = float(curve.knots[0]), float(curve.knots[-1])
    u = np.linspace(*curve.domain, samples)
    mine = curve.derivatives(u, order=1)
    for i, ui in enumerate(u):
        t = (ui - k0) / (k1 - k0)
        np.testing.assert_allclose(mine[0, i], reference.evaluate_single(t), rtol=0, atol=1e-9)
        d1 = np.asarray(reference.derivatives(t, order=1)[1]) / (k1 - k0)
        np.testing.assert_allclose(mine[1, i], d1, rtol=1e-9, atol=1e-9)


def test_open_interpolation_matches_geomdl() -> None:
    compare_with_geomdl(interpolate(TABLE2, closed=False))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rational_curve_matches_geomdl(seed: int) -> None:
    curve = random_rational_curve(seed)
    assert not np.allclose(curve.weights, 1.0)
    compare_with_geomdl(curve)


@pytest.mark.parametrize("degree", [2, 3])
def test_periodic_curve_matches_geomdl(degree: int) -> None:
    compare_with_geomdl(interpolate(TABLE2, degree=degree))


# --------------------------------------------------------------------------- derivatives


@pytest.mark.parametrize(
    "curve",
    [interpolate(TABLE2), interpolate(TABLE2, closed=False), random_rational_curve(3), circle(2)],
    ids=["periodic", "open", "rational", "circle"],
)
def test_second_derivative_matches_finite_differences(curve: Nurbs) -> None:
    # Central differences of C' (and of C for C'), away from knots, where the circle's double
    # knots make C'' jump (it is only C1 in u there, although geometrically round).
    h = 1e-5
    a, b = curve.domain
    u = np.linspace(a, b, 203)[1:-1]
    u = u[np.min(np.abs(u[:, None] - curve.knots), axis=1) > 2 * h]
    d = curve.derivatives(u, order=2)
    fd2 = (curve.derivatives(u + h, 1)[1] - curve.derivatives(u - h, 1)[1]) / (2 * h)
    np.testing.assert_allclose(d[2], fd2, rtol=1e-5, atol=1e-7 * float(np.abs(d[2]).max()))
    fd1 = (curve.point(u + h) - curve.point(u - h)) / (2 * h)
    np.testing.assert_allclose(d[1], fd1, rtol=1e-5, atol=1e-7 * float(np.abs(d[1]).max()))


def test_derivatives_above_the_degree_vanish_for_polynomial_curves() -> None:
    curve = interpolate(TABLE2, closed=False)
    d = curve.derivatives(np.linspace(0, 1, 23), order=5)
    assert d.shape == (6, 23, 2)
    third = float(np.abs(d[3]).max())
    assert third > 1.0
    np.testing.assert_allclose(d[4:], 0.0, atol=1e-10 * third)  # rounding of the A4.2 terms


def test_shapes() -> None:
    curve = interpolate(TABLE2)
    assert curve.point(0.3).shape == (2,)
    assert curve.point(np.zeros((4, 5))).shape == (4, 5, 2)
    assert curve.derivatives(0.3).shape == (3, 2)
    assert curve.derivatives([0.1, 0.2], order=1).shape == (2, 2, 2)
    assert curve.curvature(np.zeros((3, 2))).shape == (3, 2)
    assert np.ndim(curve.curvature(0.5)) == 0
    assert curve.speed([0.1, 0.2, 0.3]).shape == (3,)
    assert curve.arc_length_table(np.zeros((2, 3))).shape == (2, 3)


def test_speed_is_the_norm_of_the_first_derivative() -> None:
    curve = random_rational_curve(4)
    u = np.linspace(0, 1, 33)
    np.testing.assert_allclose(curve.speed(u), np.hypot(*curve.derivatives(u, 1)[1].T))


# --------------------------------------------------------------------------- arc length


def polyline_length(curve: Nurbs, segments: int) -> float:
    pts = curve.point(np.linspace(*curve.domain, segments + 1))
    return float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))


@pytest.mark.parametrize(
    "curve",
    [interpolate(TABLE2), interpolate(TABLE2, closed=False), random_rational_curve(5)],
    ids=["periodic", "open", "rational"],
)
def test_arc_length_against_richardson_extrapolated_polyline(curve: Nurbs) -> None:
    # Inscribed polylines converge as L - c h²; Richardson removes the h² term.
    coarse, fine = polyline_length(curve, 20_000), polyline_length(curve, 40_000)
    assert curve.arc_length() == pytest.approx((4 * fine - coarse) / 3, rel=1e-10)


def test_arc_length_table() -> None:
    curve = interpolate(TABLE2)
    a, b = curve.domain
    u = np.linspace(a, b, 1001)
    s = curve.arc_length_table(u)
    assert s[0] == 0.0
    assert np.all(np.diff(s) > 0)
    assert s[-1] == pytest.approx(curve.arc_length(), rel=1e-12)
    assert s[500] == pytest.approx(curve.arc_length(a, u[500]), rel=1e-12)
    coarse = curve.arc_length_table(u[::100])
    np.testing.assert_allclose(coarse, s[::100], rtol=1e-12, atol=1e-12)


def test_arc_length_table_accepts_unsorted_parameters() -> None:
    curve = random_rational_curve(6)
    u = np.array([0.9, 0.1, 0.5, 0.1])
    np.testing.assert_allclose(
        curve.arc_length_table(u), [curve.arc_length(0.0, x) for x in u], rtol=1e-12
    )


def test_arc_length_is_additive_and_signed() -> None:
    curve = random_rational_curve(7)
    whole = curve.arc_length()
    assert curve.arc_length(0.0, 0.37) + curve.arc_length(0.37, 1.0) == pytest.approx(
        whole, rel=1e-13
    )
    assert curve.arc_length(0.8, 0.2) == pytest.approx(-curve.arc_length(0.2, 0.8), rel=1e-14)
    assert curve.arc_length(0.4, 0.4) == 0.0


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("points", "kwargs", "match"),
    [
        (np.zeros(6), {}, r"shape \(N, 2\)"),
        (np.zeros((5, 3)), {}, "2 columns"),
        ([(0, 0), (1, np.nan), (2, 0), (3, 1)], {}, "finite"),
        ([(0, 0), (1, np.inf), (2, 0), (3, 1)], {}, "finite"),
        ([(0, 0), (1, 0), (2, 1)], {}, "at least degree\\+1 = 4 points"),
        ([(0, 0), (1, 0), (1, 1), (0, 0)], {}, "4 distinct points"),
        ([(0, 0), (1, 0), (1, 1)], {"closed": True}, "4 distinct points"),
        ([(0, 0), (1, 0), (2, 1), (2, 1), (3, 0)], {}, r"points\[2\] and points\[3\]"),
        ([(0, 0), (1, 0), (2, 1), (3, 0), (3, 0)], {"closed": False}, r"points\[3\]"),
        ([(0, 0), (1, 0), (1, 1), (0, 1), (0, 0), (0, 0)], {}, "consecutive duplicate"),
        ([(0, 0), (1, 0), (2, 1)], {"degree": 0}, "degree"),
        ([(0, 0), (1, 0), (2, 1)], {"degree": 1.5}, "degree"),
        ([(0, 0), (1, 0), (2, 1), (3, 0)], {"parametrization": "uniform"}, "parametrization"),
    ],
)
def test_interpolate_validation(points: object, kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        interpolate(points, **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_smallest_closed_lists_are_accepted(degree: int) -> None:
    square = [(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)][: degree + 1] + [(0, 0)]
    curve = interpolate(square, degree=degree)
    np.testing.assert_allclose(
        curve.point(chord_parameters(np.array(square, dtype=float))), square, atol=1e-12
    )


def _circle_fields() -> dict[str, object]:
    c = circle(1.0)
    return {
        "degree": c.degree,
        "control_points": c.control_points,
        "weights": c.weights,
        "knots": c.knots,
    }


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("degree", 0, "degree"),
        ("degree", 2.0, "degree"),
        ("control_points", np.zeros((9, 3)), "control_points"),
        ("control_points", np.full((9, 2), np.nan), "control_points"),
        ("weights", np.ones(8), "weights"),
        ("weights", np.r_[np.ones(8), -1.0], "weights"),
        ("weights", np.r_[np.ones(8), 0.0], "weights"),
        ("knots", np.linspace(0, 1, 11), "knots"),
        ("knots", np.array(CIRCLE_KNOTS[::-1], dtype=float), "knots"),
        ("knots", np.r_[np.zeros(11), np.inf], "knots"),
        ("knots", np.zeros(12), "knots"),
    ],
)
def test_nurbs_validation(field: str, value: object, match: str) -> None:
    fields = _circle_fields() | {field: value}
    with pytest.raises(ValueError, match=match):
        Nurbs(**fields)  # type: ignore[arg-type]


def test_nurbs_copies_and_freezes_arrays() -> None:
    ctrl = circle(1.0).control_points.copy()
    curve = Nurbs(2, ctrl, np.ones(9), np.array(CIRCLE_KNOTS, dtype=float))
    ctrl[0] = 99.0
    assert curve.control_points[0, 0] == 1.0
    with pytest.raises(ValueError):
        curve.control_points[0, 0] = 5.0


def test_parameters_outside_the_domain_are_rejected() -> None:
    curve = interpolate(TABLE2)
    with pytest.raises(ValueError, match="domain"):
        curve.point(1.01)
    with pytest.raises(ValueError, match="domain"):
        curve.arc_length_table([-0.5, 0.5])
    with pytest.raises(ValueError, match="finite"):
        curve.point(np.nan)
    with pytest.raises(ValueError, match="order"):
        curve.derivatives(0.5, order=-1)


@pytest.mark.parametrize("offset", [1e4, 1e5, -3e5])
def test_arc_length_in_map_coordinates_finishes_and_matches(offset: float) -> None:
    """Issue 7: Table 2 shifted 1e4 m never finished (an absolute tolerance below rounding)."""
    near = interpolate(TABLE2).arc_length()
    far = interpolate(TABLE2 + [offset, -0.5 * offset])
    assert far.arc_length() == pytest.approx(near, rel=1e-9)
    u = np.linspace(*far.domain, 7)
    np.testing.assert_allclose(far.arc_length_table(u), interpolate(TABLE2).arc_length_table(u),
                               rtol=1e-9, atol=1e-9)  # fmt: skip


def test_closed_is_decided_relative_to_the_path_size() -> None:
    """Issue 7: an open path far from the origin, or a 1e-9 m path, counted as closed."""
    open_far = TABLE2[:-1] + 1e5
    open_far[-1] = open_far[0] + [0.0, 1e-3]  # ends 1 mm apart: open
    assert not interpolate(open_far, closed=False).closed
    assert interpolate(TABLE2 + 1e5).closed
    tiny = interpolate(TABLE2[:-1] * 1e-9, closed=False)
    assert not tiny.closed
    assert interpolate(TABLE2 * 1e-9).closed


def test_large_closed_interpolation_is_sparse_and_exact() -> None:
    """Above the dense-solve size the cyclic system is solved sparsely; C(ū_k) = Q_k still."""
    t = np.linspace(0.0, 2 * np.pi, 3001)
    pts = np.column_stack([3 * np.cos(t), 2 * np.sin(t) + 0.1 * np.sin(9 * t)])
    pts[-1] = pts[0]
    curve = interpolate(pts)
    chords = np.hypot(*np.diff(pts, axis=0).T)
    params = np.concatenate([[0.0], np.cumsum(chords)])[:-1] / chords.sum()
    np.testing.assert_allclose(curve.point(params), pts[:-1], atol=1e-9)


def test_derivatives_of_many_parameters_equal_those_in_small_batches() -> None:
    curve = interpolate(TABLE2)
    u = np.linspace(*curve.domain, 70001)
    np.testing.assert_array_equal(curve.derivatives(u)[:, ::997], curve.derivatives(u[::997]))
