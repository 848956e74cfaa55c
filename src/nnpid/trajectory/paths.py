"""Named test paths of the benchmark suite (docs/benchmark.md), as way-points for `interpolate`.

Every path is a list of way-points in metres; closed ones repeat their first point at the end.
Random paths are drawn from an explicit seed and are star-shaped, smooth and closed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nnpid.trajectory.nurbs import Nurbs, interpolate
from nnpid.trajectory.points import PAPER_POINTS


def _closed(xy: np.ndarray) -> np.ndarray:
    return np.vstack([xy, xy[:1]])


def circle(radius: float = 1.0, n: int = 24) -> np.ndarray:
    """A counter-clockwise circle of `radius` through n points, starting at (radius, 0)."""
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return _closed(radius * np.column_stack([np.cos(phi), np.sin(phi)]))


def lemniscate(a: float = 1.5, n: int = 24) -> np.ndarray:
    """A figure-eight (lemniscate of Gerono): x = a sin t, y = a sin t cos t."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return _closed(a * np.column_stack([np.sin(t), np.sin(t) * np.cos(t)]))


def s_curve(length: float = 4.0, amplitude: float = 0.6, n: int = 13) -> np.ndarray:
    """An open S-curve: one full sine period over `length`, turning left then right."""
    x = np.linspace(0.0, length, n)
    return np.column_stack([x, amplitude * np.sin(2 * np.pi * x / length)])


def tight_turn(min_radius: float = 0.25, half_length: float = 1.0, n: int = 32) -> np.ndarray:
    """A closed, elongated ellipse whose interpolated curve turns no tighter than `min_radius`.

    An ellipse with semi-axes a and b has its smallest radius b²/a at the ends of the long axis.
    The cubic through n of its points turns a little tighter there (0.239 m for 0.25 m, n = 32),
    so b is corrected until the interpolated curve's smallest radius is `min_radius` to 0.1 %.
    """
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    b = np.sqrt(min_radius * half_length)
    while True:
        points = _closed(np.column_stack([half_length * np.cos(t), b * np.sin(t)]))
        radius = _min_radius(interpolate(points))
        if abs(radius / min_radius - 1) < 1e-3:
            return points
        b *= np.sqrt(min_radius / radius)


def _min_radius(curve: Nurbs, samples: int = 4000) -> float:
    u = np.linspace(*curve.domain, samples)
    return float(1.0 / np.abs(curve.curvature(u)).max())


def random_closed(seed: int, n: int = 7, min_radius: float = 0.3) -> np.ndarray:
    """A seeded, star-shaped, smooth closed path with no radius of curvature below `min_radius`.

    n points at random angles (gaps between 0.7 and 1.3 of the mean) and radii (1.2 m to 2 m);
    a draw whose interpolated curve turns tighter than `min_radius` is replaced by the next
    draw of the same generator, so the path depends on the seed only.
    """
    rng = np.random.default_rng(seed)
    while True:
        gaps = rng.uniform(0.7, 1.3, size=n)
        phi = np.cumsum(gaps) / gaps.sum() * 2 * np.pi
        radius = rng.uniform(1.2, 2.0, size=n)
        points = _closed(np.column_stack([radius * np.cos(phi), radius * np.sin(phi)]))
        if _min_radius(interpolate(points), 2000) >= min_radius:
            return points


PATHS: dict[str, Callable[[], np.ndarray]] = {
    "paper": lambda: PAPER_POINTS.copy(),
    "circle": circle,
    "lemniscate": lemniscate,
    "s_curve": s_curve,
    "tight_turn": tight_turn,
    **{f"random_{i}": (lambda i=i: random_closed(1000 + i)) for i in range(10)},  # type: ignore[misc]
}


def path_points(name: str) -> np.ndarray:
    """The way-points of the named path."""
    if name not in PATHS:
        raise ValueError(f"unknown path {name!r} (one of {', '.join(PATHS)})")
    return PATHS[name]()


def path_curve(name: str) -> Nurbs:
    return interpolate(path_points(name))
