"""Planar NURBS curves after Piegl & Tiller, "The NURBS Book" (2nd ed.).

A curve of degree p with control points P_0..P_n, weights w_0..w_n and knot vector
U = {u_0, ..., u_m}, m = n + p + 1, is (eq. 4.1)

    C(u) = sum_i N_{i,p}(u) w_i P_i / sum_i N_{i,p}(u) w_i,    u in [u_p, u_{m-p}].

Knot vectors need not be clamped, so periodic (closed, C^{p-1}) curves are ordinary
:class:`Nurbs` objects whose first p control points are repeated at the end.

Implemented algorithms: A2.1 (FindSpan), A2.3 (DersBasisFuns, which includes A2.2),
A3.2 (derivatives of the homogeneous B-spline curve), A4.2 (RatCurveDerivs), A9.1 (global
interpolation, with the knot averaging of eq. 9.8), a periodic variant of A9.1 for closed
point lists and A5.1 (single knot insertion) for re-basing even-degree periodic curves.
Curvature is the signed inverse of the radius of curvature of the paper's eq. (15).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve, solve_banded
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import spsolve

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["Nurbs", "interpolate"]

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(10)
_ARC_RTOL = 1e-13
# Rounding floor of one quadrature piece, in units of eps x (largest |control point|): the speed
# is a difference of control points ~ |P|/h, so its integral over a piece carries ~eps |P| of
# rounding whatever the piece's length (a path in map coordinates, 1e4 m from the origin).
_ARC_ROUNDING = 256.0 * float(np.finfo(float).eps)
_MAX_BISECTIONS = 30
_DOMAIN_RTOL = 1e-10
# Ends closer than this fraction of the control polygon's bounding-box diagonal coincide: the
# curve is closed (CLOSED_RTOL), two way-points are the same (SAME_POINT_RTOL).
CLOSED_RTOL = 1e-9
_SAME_POINT_RTOL = 1e-12
_DENSE_SOLVE_MAX = 200  # closed interpolation: dense LU up to this many points, sparse above
_CHUNK = 1 << 15  # parameters evaluated at once (bounds the memory of derivatives())


@dataclass(frozen=True, eq=False)
class Nurbs:
    """Planar NURBS curve of degree p (The NURBS Book, eq. 4.1).

    The arrays are copied to read-only float arrays on construction. Knot vectors may be
    clamped or unclamped; the curve is defined on ``domain = (knots[p], knots[-p-1])``.
    Equality and hashing are by identity (the fields are arrays).
    """

    degree: int
    control_points: FloatArray
    weights: FloatArray
    knots: FloatArray

    def __post_init__(self) -> None:
        p = self.degree
        if isinstance(p, bool) or not isinstance(p, int | np.integer) or p < 1:
            raise ValueError(f"degree must be an integer >= 1, got {p!r}")
        object.__setattr__(self, "degree", int(p))
        ctrl = _frozen_array(self.control_points, "control_points")
        if ctrl.ndim != 2 or ctrl.shape[1] != 2:
            raise ValueError(f"control_points must have shape (n+1, 2), got {ctrl.shape}")
        count = ctrl.shape[0]
        if count < p + 1:
            raise ValueError(
                f"control_points must hold at least degree+1 = {p + 1} points, got {count}"
            )
        weights = _frozen_array(self.weights, "weights")
        if weights.shape != (count,):
            raise ValueError(f"weights must have shape ({count},), got {weights.shape}")
        if np.any(weights <= 0):
            raise ValueError("weights must all be > 0")
        knots = _frozen_array(self.knots, "knots")
        if knots.shape != (count + p + 1,):
            raise ValueError(
                f"knots must have shape (n+degree+2,) = ({count + p + 1},), got {knots.shape}"
            )
        if np.any(np.diff(knots) < 0):
            raise ValueError("knots must be non-decreasing")
        if not knots[p] < knots[count]:
            raise ValueError("knots must give a non-empty domain: knots[p] < knots[-p-1]")
        object.__setattr__(self, "control_points", ctrl)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "knots", knots)

    @property
    def domain(self) -> tuple[float, float]:
        """Parameter interval [u_p, u_{m-p}] on which the curve is defined."""
        p = self.degree
        return float(self.knots[p]), float(self.knots[-p - 1])

    def point(self, u: npt.ArrayLike) -> FloatArray:
        """C(u), shape ``(*u.shape, 2)``; a scalar u gives shape ``(2,)``."""
        point: FloatArray = self.derivatives(u, order=0)[0]
        return point

    def derivatives(self, u: npt.ArrayLike, order: int = 2) -> FloatArray:
        """C(u) and its derivatives w.r.t. u up to `order`, shape ``(order+1, *u.shape, 2)``.

        A3.2 applied to the homogeneous curve C^w (basis-function derivatives by A2.3),
        followed by the rational quotient rule of A4.2 (eq. 4.8).
        """
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 0:
            raise ValueError(f"order must be an integer >= 0, got {order!r}")
        shape, flat = self._parameters(u)
        out = np.empty((int(order) + 1, flat.size, 2))
        for start in range(0, flat.size, _CHUNK):
            stop = start + _CHUNK
            out[:, start:stop] = self._derivatives(flat[start:stop], int(order))
        return out.reshape((order + 1, *shape, 2))

    def _derivatives(self, flat: FloatArray, order: int) -> FloatArray:
        p = self.degree
        spans = self._find_span(flat)
        ders = _basis_function_derivatives(self.knots, p, spans, flat, order)
        index = spans[:, None] - p + np.arange(p + 1)
        w = self.weights[index]
        weighted = self.control_points[index] * w[..., None]
        a_ders = np.einsum("dkj,kjc->dkc", ders, weighted)
        w_ders = np.einsum("dkj,kj->dk", ders, w)
        out: FloatArray = np.empty_like(a_ders)
        for k in range(order + 1):
            v = a_ders[k].copy()
            for i in range(1, k + 1):
                v -= comb(k, i) * w_ders[i][:, None] * out[k - i]
            out[k] = v / w_ders[0][:, None]
        return out

    @property
    def size(self) -> float:
        """Diagonal of the control polygon's bounding box, m (the scale of every tolerance)."""
        return float(np.linalg.norm(np.ptp(self.control_points, axis=0)))

    @property
    def closed(self) -> bool:
        """The ends meet: |C(b) - C(a)| <= CLOSED_RTOL x :attr:`size` (an absolute distance
        set by the path's own size, so neither its distance from the origin nor its scale
        decides)."""
        a, b = self.domain
        gap = float(np.linalg.norm(self.point(b) - self.point(a)))
        return gap <= CLOSED_RTOL * self.size

    def speed(self, u: npt.ArrayLike) -> FloatArray:
        """Parametric speed |C'(u)|, shape of u."""
        return np.asarray(np.linalg.norm(self.derivatives(u, order=1)[1], axis=-1))

    def curvature(self, u: npt.ArrayLike) -> FloatArray:
        """Signed curvature κ = (x'y'' - y'x'') / (x'^2 + y'^2)^{3/2}, shape of u.

        |κ| is the inverse of the radius of curvature of the paper's eq. (15); κ > 0 where the
        curve turns left (counter-clockwise). The curve must be regular (C'(u) != 0).
        """
        d = self.derivatives(u, order=2)
        d1, d2 = d[1], d[2]
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return np.asarray(cross / np.linalg.norm(d1, axis=-1) ** 3)

    def arc_length(self, u0: float | None = None, u1: float | None = None) -> float:
        """Arc length ∫_{u0}^{u1} |C'(u)| du (defaults: the whole domain).

        Gauss-Legendre quadrature on every knot span inside [u0, u1], bisected adaptively
        until the change is below ~1e-13 relative or the rounding floor of the coordinates
        (:data:`_ARC_ROUNDING` x the largest |control point|). Negative if u1 < u0.
        """
        a, b = self.domain
        lo = float(self._parameters(a if u0 is None else u0)[1][0])
        hi = float(self._parameters(b if u1 is None else u1)[1][0])
        sign = 1.0
        if hi < lo:
            lo, hi, sign = hi, lo, -1.0
        inner = self.knots[(self.knots > lo) & (self.knots < hi)]
        breaks = np.unique(np.concatenate([[lo], inner, [hi]]))
        return sign * float(np.sum(self._integrate_speed(breaks[:-1], breaks[1:])))

    def arc_length_table(self, u: npt.ArrayLike) -> FloatArray:
        """Cumulative arc length s(u) = ∫_{domain[0]}^{u} |C'| for every u, shape of u.

        The parameters (sorted or not) and the knots split the domain into pieces, each
        integrated as in :meth:`arc_length`, then summed cumulatively; so the table is
        monotone in u and ``arc_length_table(domain[1]) == arc_length()`` to rounding.
        """
        shape, flat = self._parameters(u)
        a, _ = self.domain
        inner = self.knots[(self.knots > a) & (self.knots < flat.max(initial=a))]
        breaks = np.unique(np.concatenate([[a], flat, inner]))
        cumulative = np.concatenate(
            [[0.0], np.cumsum(self._integrate_speed(breaks[:-1], breaks[1:]))]
        )
        return cumulative[np.searchsorted(breaks, flat)].reshape(shape)

    def _parameters(self, u: npt.ArrayLike) -> tuple[tuple[int, ...], FloatArray]:
        """Validate u against the domain; return its shape and a flat copy clipped to it."""
        arr = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError("u must be finite")
        a, b = self.domain
        tol = _DOMAIN_RTOL * (b - a)
        if np.any(arr < a - tol) or np.any(arr > b + tol):
            raise ValueError(f"u must lie in the domain [{a}, {b}]")
        return arr.shape, np.clip(arr.ravel(), a, b)

    def _find_span(self, u: FloatArray) -> IntArray:
        """A2.1 FindSpan, vectorised: i with u_i <= u < u_{i+1}; the domain end maps to the
        last non-empty span (also for unclamped knot vectors)."""
        n = len(self.control_points) - 1
        last = int(np.searchsorted(self.knots, self.knots[n + 1], side="left")) - 1
        spans = np.searchsorted(self.knots, u, side="right") - 1
        return np.minimum(spans, last).astype(np.intp)

    def _integrate_speed(self, lo: FloatArray, hi: FloatArray) -> FloatArray:
        """∫ |C'| over each [lo_i, hi_i]: 10-point Gauss-Legendre, bisected where the two
        halves disagree with the whole by more than the relative tolerance or the rounding
        floor, whichever is larger."""
        floor = _ARC_ROUNDING * float(np.max(np.abs(self.control_points)))
        total = np.zeros(lo.shape)
        owner = np.arange(lo.size)
        whole = self._gauss(lo, hi)
        for level in range(_MAX_BISECTIONS + 1):
            mid = 0.5 * (lo + hi)
            left, right = self._gauss(lo, mid), self._gauss(mid, hi)
            halves = left + right
            done = np.abs(halves - whole) <= np.maximum(_ARC_RTOL * np.abs(halves), floor)
            if level == _MAX_BISECTIONS:
                done[:] = True
            np.add.at(total, owner[done], halves[done])
            todo = ~done
            if not np.any(todo):
                break
            lo = np.concatenate([lo[todo], mid[todo]])
            hi = np.concatenate([mid[todo], hi[todo]])
            whole = np.concatenate([left[todo], right[todo]])
            owner = np.concatenate([owner[todo], owner[todo]])
        return total

    def _gauss(self, lo: FloatArray, hi: FloatArray) -> FloatArray:
        half = 0.5 * (hi - lo)
        nodes = (0.5 * (hi + lo))[:, None] + half[:, None] * _GAUSS_NODES
        d1 = self.derivatives(nodes, order=1)[1]
        return np.asarray(half * (np.linalg.norm(d1, axis=-1) @ _GAUSS_WEIGHTS))


def _frozen_array(value: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.array(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    arr.setflags(write=False)
    return arr


def _basis_function_derivatives(
    knots: FloatArray, p: int, spans: IntArray, u: FloatArray, order: int
) -> FloatArray:
    """A2.3 DersBasisFuns, vectorised over u: shape ``(order+1, len(u), p+1)``.

    Entry [k, :, j] is the k-th derivative of N_{span-p+j, p}; the zeroth row is A2.2
    (BasisFuns). Derivatives of order > p are zero.
    """
    size = u.shape[0]
    left = np.zeros((p + 1, size))
    right = np.zeros((p + 1, size))
    ndu = np.zeros((p + 1, p + 1, size))
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = u - knots[spans + 1 - j]
        right[j] = knots[spans + j] - u
        saved = np.zeros(size)
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    ders = np.zeros((order + 1, p + 1, size))
    ders[0] = ndu[:, p]
    top = min(order, p)
    for r in range(p + 1):
        a = np.zeros((2, p + 1, size))
        a[0, 0] = 1.0
        s1, s2 = 0, 1
        for k in range(1, top + 1):
            d = np.zeros(size)
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d += a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    factor = p
    for k in range(1, top + 1):
        ders[k] *= factor
        factor *= p - k
    return np.moveaxis(ders, 2, 1)


def interpolate(
    points: npt.ArrayLike,
    degree: int = 3,
    parametrization: Literal["chord", "centripetal"] = "chord",
    closed: bool | None = None,
) -> Nurbs:
    """Interpolating B-spline (all weights 1) through `points`, shape (N, 2).

    Open: A9.1 global interpolation — chord-length (eq. 9.5) or centripetal (eq. 9.6)
    parameters ū_k in [0, 1], knots by averaging (eq. 9.8) on a clamped knot vector, banded
    system solve; C(ū_k) = Q_k.

    Closed (``closed=None`` means: closed iff the first point equals the last; the repeated
    last point is dropped): a periodic C^{p-1} spline through the n distinct points Q_k at
    parameters ū_k measured along the closed polygon (closing chord included), ū_0 = 0,
    ū_n = 1. Periodic knots sit at the ū_k for odd p and at their midpoints for even p; the
    cyclic n x n collocation system gives the control points. It is returned as an unclamped
    :class:`Nurbs` with domain [0, 1] whose last p control points repeat the first p, so
    C(0) = C(1) = Q_0 with matching derivatives. For even p the knot u = 0 (and its period
    image u = 1) is inserted (A5.1) to make the domain start at Q_0.
    """
    if isinstance(degree, bool) or not isinstance(degree, int | np.integer) or degree < 1:
        raise ValueError(f"degree must be an integer >= 1, got {degree!r}")
    p = int(degree)
    if parametrization not in ("chord", "centripetal"):
        raise ValueError(
            f"parametrization must be 'chord' or 'centripetal', got {parametrization!r}"
        )
    q = np.array(points, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2) (2 columns), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("points must be finite (no NaN or inf)")
    if q.shape[0] == 0:
        raise ValueError(f"need at least degree+1 = {p + 1} points, got 0")
    same = _SAME_POINT_RTOL * float(np.linalg.norm(np.ptp(q, axis=0)))
    ends_meet = q.shape[0] > 1 and float(np.linalg.norm(q[0] - q[-1])) <= same
    is_closed = ends_meet if closed is None else bool(closed)
    if is_closed and ends_meet:
        q = q[:-1]
    polygon = np.vstack([q, q[:1]]) if is_closed else q
    chords = np.linalg.norm(np.diff(polygon, axis=0), axis=1)
    duplicates = np.flatnonzero(chords <= same)
    if len(duplicates):
        i = int(duplicates[0])
        j = (i + 1) % len(q)
        raise ValueError(f"consecutive duplicate points: points[{i}] and points[{j}] coincide")
    if len(q) < p + 1:
        kind = "distinct points for a closed curve" if is_closed else "points"
        raise ValueError(f"need at least degree+1 = {p + 1} {kind}, got {len(q)}")
    if parametrization == "centripetal":
        chords = np.sqrt(chords)
    params = np.concatenate([[0.0], np.cumsum(chords) / np.sum(chords)])
    params[-1] = 1.0
    if is_closed:
        return _interpolate_periodic(q, params, p)
    return _interpolate_open(q, params, p)


def _interpolate_open(q: FloatArray, params: FloatArray, p: int) -> Nurbs:
    """A9.1 with clamped averaged knots (eq. 9.8), solved as a banded system."""
    count = len(q)
    averaged = np.lib.stride_tricks.sliding_window_view(params[1:], p)[:-1].mean(axis=1)
    knots = np.concatenate([np.zeros(p + 1), averaged, np.ones(p + 1)])
    ctrl = np.zeros((count, 2))
    weights = np.ones(count)
    shell = Nurbs(p, ctrl, weights, knots)
    spans = shell._find_span(params)
    basis = _basis_function_derivatives(shell.knots, p, spans, params, 0)[0]
    rows = np.repeat(np.arange(count), p + 1)
    cols = (spans[:, None] - p + np.arange(p + 1)).ravel()
    upper = max(int(np.max(cols - rows)), 0)
    lower = max(int(np.max(rows - cols)), 0)
    banded = np.zeros((upper + lower + 1, count))
    banded[upper + rows - cols, cols] = basis.ravel()
    return Nurbs(p, solve_banded((lower, upper), banded, q), weights, knots)


def _interpolate_periodic(q: FloatArray, params: FloatArray, p: int) -> Nurbs:
    """Periodic A9.1: cyclic collocation system on a periodic knot sequence of period 1."""
    count = len(q)
    if p % 2:
        breaks = params[:-1]
    else:
        breaks = 0.5 * (params[:-1] + params[1:])
    matrix = periodic_collocation(breaks, params[:-1], p)
    if count <= _DENSE_SOLVE_MAX:  # LAPACK's dense LU, as before: the paper's path is unchanged
        ctrl = solve(matrix.toarray(), q)
    else:  # sparse LU of the cyclic band: linear in the point count
        ctrl = np.column_stack([spsolve(matrix, q[:, 0]), spsolve(matrix, q[:, 1])])
    if p % 2:
        return _periodic_curve(breaks, ctrl, p)
    return _periodic_curve(*_insert_periodic_zero(breaks, ctrl, p), p)


def periodic_collocation(breaks: FloatArray, sites: FloatArray, p: int) -> csc_matrix:
    """Sparse matrix N_j(site_k) of the periodic basis on `breaks` (period 1), shape
    (len(sites), len(breaks)); each row holds the p + 1 basis functions alive at its site."""
    count = len(breaks)
    curve = _periodic_curve(breaks, np.zeros((count, 2)), p)
    a, _ = curve.domain
    wrapped = a + np.mod(sites - a, 1.0)
    spans = curve._find_span(wrapped)
    basis = _basis_function_derivatives(curve.knots, p, spans, wrapped, 0)[0]
    cols = (spans[:, None] - p + np.arange(p + 1)) % count
    rows = np.repeat(np.arange(len(sites)), p + 1)
    return csc_matrix((basis.ravel(), (rows, cols.ravel())), shape=(len(sites), count))


def _periodic_knots(breaks: FloatArray, low: int, high: int) -> FloatArray:
    """t_k for k = low..high of the sequence with t_{k+n} = t_k + 1, t_0..t_{n-1} = breaks."""
    k = np.arange(low, high + 1)
    return breaks[k % len(breaks)] + np.floor_divide(k, len(breaks))


def _periodic_curve(breaks: FloatArray, ctrl: FloatArray, p: int) -> Nurbs:
    """Unclamped representation of a periodic spline: knots t_{-p}..t_{n+p}, control points
    P_0..P_{n-1}, P_0..P_{p-1} (P_j's basis function lives on [t_{j-p}, t_{j+1}])."""
    count = len(breaks)
    knots = _periodic_knots(breaks, -p, count + p)
    wrapped = ctrl[np.arange(count + p) % count]
    return Nurbs(p, wrapped, np.ones(count + p), knots)


def _insert_periodic_zero(
    breaks: FloatArray, ctrl: FloatArray, p: int
) -> tuple[FloatArray, FloatArray]:
    """A5.1 inserting u = 0 (with all its period images) into a periodic spline whose
    breaks satisfy t_{-1} < 0 < t_0; returns the n+1 breaks and control points with t'_0 = 0."""
    count = len(breaks)
    t = _periodic_knots(breaks, -p, p - 1)
    lower, upper = t[:p], t[p:]
    alpha = (0.0 - lower) / (upper - lower)
    previous = ctrl[(np.arange(p) - 1) % count]
    blended = alpha[:, None] * ctrl[:p] + (1.0 - alpha[:, None]) * previous
    new_ctrl = np.concatenate([blended, ctrl[p - 1 :]])
    return np.concatenate([[0.0], breaks]), new_ctrl
