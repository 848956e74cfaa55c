"""Recorded paths: a B-spline that stays within a tolerance of the recording (The NURBS Book,
§9.4.1, least-squares curve approximation), instead of interpolating every recorded point.

A recording (odometry or GNSS at tens of Hz) has thousands of points, noise and stops;
interpolating it (A9.1) threads the curve through every wobble and every stop. Here:

1. Thinning: a point closer than tolerance/2 to the last kept one is skipped (the jitter of a
   standing robot collapses to one point). The last point is always kept.
2. Chord-length parameters ū_k (eq. 9.5) of the kept points; a closed recording (first point
   = last) is measured around the closed polygon and fitted by a periodic spline.
3. Least squares on uniform knots in ū (eq. 9.63-9.67: the open curve's end points are the
   recording's end points), with a second-difference penalty of relative weight
   :data:`SMOOTHING` that only matters where a knot span holds no point.
4. The number of knot spans starts at 8 and doubles until the root-mean-square distance
   |Q_k - C(ū_k)| over the kept points is at most the tolerance (the criterion of a smoothing
   spline, sum of squares <= N tol²; |Q_k - C(ū_k)| bounds the distance of Q_k to the curve).
   Noise below the tolerance is smoothed away, not followed.

Every step is linear in the number of points (a few passes, banded sparse solves).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csc_matrix, diags
from scipy.sparse.linalg import spsolve

from nnpid.trajectory.nurbs import (
    FloatArray,
    Nurbs,
    _basis_function_derivatives,
    _periodic_curve,
    periodic_collocation,
)

__all__ = ["approximate", "thin"]

SMOOTHING = 1e-8  # weight of the penalty sum |P_{j-1} - 2 P_j + P_{j+1}|², relative to the data
_FIRST_SPANS = 8


def thin(points: FloatArray, spacing: float) -> FloatArray:
    """Points at least `spacing` apart along the recording (the first and last always kept)."""
    keep = [0]
    last = points[0]
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.all(step >= spacing):
        return points
    for i in range(1, len(points) - 1):
        if np.hypot(*(points[i] - last)) >= spacing:
            keep.append(i)
            last = points[i]
    keep.append(len(points) - 1)
    thinned: FloatArray = points[np.array(keep)]
    return thinned


def approximate(points: FloatArray, tolerance: float, degree: int = 3) -> Nurbs:
    """A degree-p B-spline within `tolerance` (m, RMS) of the recorded points (module doc).

    Closed iff the first and last points coincide (then the fit is periodic). Raises
    ValueError if even one control point per kept point cannot meet the tolerance.
    """
    q = np.asarray(points, dtype=float)
    p = int(degree)
    closed = len(q) > 2 and bool(np.array_equal(q[0], q[-1]))
    q = thin(q, 0.5 * tolerance)
    if closed:
        q = q[:-1] if np.array_equal(q[0], q[-1]) else q
    polygon = np.vstack([q, q[:1]]) if closed else q
    chords = np.linalg.norm(np.diff(polygon, axis=0), axis=1)
    params = np.concatenate([[0.0], np.cumsum(chords) / np.sum(chords)])
    sites = params[:-1] if closed else params
    most = len(q) if closed else len(q) - p
    if most < (p + 1 if closed else 1):
        raise ValueError(
            f"a recording needs more than {p + 1} points {tolerance / 2:g} m apart; got {len(q)}"
        )
    spans = min(_FIRST_SPANS, most)
    while True:
        curve = _fit_periodic(q, sites, spans, p) if closed else _fit_open(q, sites, spans, p)
        deviation = float(np.sqrt(np.mean(np.sum((curve.point(sites) - q) ** 2, axis=1))))
        if deviation <= tolerance:
            return curve
        if spans >= most:
            raise ValueError(
                f"the recording cannot be approximated within {tolerance:g} m "
                f"(best: {deviation:.3g} m RMS)"
            )
        spans = min(2 * spans, most)


def _penalised_solve(
    basis: csc_matrix, rhs: FloatArray, penalty: csc_matrix, offset: FloatArray | None = None
) -> FloatArray:
    """argmin_P |B P - rhs|² + λ |D P + offset|², λ = SMOOTHING x (mean diagonal of BᵀB)."""
    normal = (basis.T @ basis).tocsc()
    weight = SMOOTHING * float(normal.diagonal().mean())
    system = (normal + weight * (penalty.T @ penalty)).tocsc()
    right = basis.T @ rhs
    if offset is not None:
        right = right - weight * (penalty.T @ offset)
    return np.column_stack([spsolve(system, right[:, 0]), spsolve(system, right[:, 1])])


def _second_differences(count: int, periodic: bool) -> csc_matrix:
    if periodic:
        rows = np.repeat(np.arange(count), 3)
        cols = (np.arange(count)[:, None] + np.arange(-1, 2)) % count
        values = np.tile([1.0, -2.0, 1.0], count)
        return csc_matrix((values, (rows, cols.ravel())), shape=(count, count))
    return csc_matrix(diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(count - 2, count)))


def _fit_open(q: FloatArray, sites: FloatArray, spans: int, p: int) -> Nurbs:
    """Clamped uniform knots; P_0 = Q_0 and P_n = Q_m fixed, the rest by least squares."""
    count = spans + p
    knots = np.concatenate([np.zeros(p), np.linspace(0.0, 1.0, spans + 1), np.ones(p)])
    shell = Nurbs(p, np.zeros((count, 2)), np.ones(count), knots)
    spans_of = shell._find_span(sites)
    basis = _basis_function_derivatives(shell.knots, p, spans_of, sites, 0)[0]
    rows = np.repeat(np.arange(len(sites)), p + 1)
    cols = (spans_of[:, None] - p + np.arange(p + 1)).ravel()
    full = csc_matrix((basis.ravel(), (rows, cols)), shape=(len(sites), count))
    ends = np.vstack([q[0], q[-1]])
    penalty = _second_differences(count, periodic=False)
    middle = _penalised_solve(
        full[:, 1:-1], q - full[:, [0, count - 1]] @ ends, penalty[:, 1:-1],
        penalty[:, [0, count - 1]] @ ends,
    )  # fmt: skip
    return Nurbs(p, np.vstack([q[0], middle, q[-1]]), np.ones(count), knots)


def _fit_periodic(q: FloatArray, sites: FloatArray, spans: int, p: int) -> Nurbs:
    """Periodic uniform knots k/spans; every control point by least squares."""
    breaks = np.arange(spans) / spans
    basis = periodic_collocation(breaks, sites, p)
    ctrl = _penalised_solve(basis, q, _second_differences(spans, periodic=True))
    return _periodic_curve(breaks, ctrl, p)
