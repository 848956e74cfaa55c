"""Way-points: the paper's Table 2 and a strict reader for user CSV files (x, y in metres)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

# Table 2: interpolation points A1..A14 of the desired closed NURBS trajectory (A14 = A1).
PAPER_POINTS = np.array(
    [
        [0.0, 1.0], [0.0, 1.5], [0.5, 2.0], [1.5, 2.0], [2.5, 0.0], [3.5, 0.0], [4.0, 0.5],
        [4.0, 1.5], [3.5, 2.0], [1.5, 2.0], [1.5, 0.0], [0.5, 0.0], [0.0, 0.5], [0.0, 1.0],
    ]
)  # fmt: skip


def check_points(points: np.ndarray, degree: int, source: str) -> np.ndarray:
    """Validate way-points (N, 2): finite, enough of them, no consecutive duplicates."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"{source}: points must be pairs (x, y), got shape {points.shape}")
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise ValueError(f"{source}: point {bad[0] + 1} is not finite: {points[bad[0]].tolist()}")
    same = np.flatnonzero(np.all(np.diff(points, axis=0) == 0, axis=1))
    if len(same):
        raise ValueError(f"{source}: points {same[0] + 1} and {same[0] + 2} are the same point")
    distinct = len(points) - (1 if len(points) > 1 and np.array_equal(points[0], points[-1]) else 0)
    if distinct < degree + 1:
        raise ValueError(
            f"{source}: {distinct} distinct points, a degree-{degree} curve needs {degree + 1}"
        )
    return points


def read_points(path: Path, degree: int = 3) -> np.ndarray:
    """Read a CSV with a header naming columns x and y (metres); other columns are ignored."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read ({exc})") from None
    rows = [row for row in csv.reader(text.splitlines()) if any(cell.strip() for cell in row)]
    if not rows:
        raise ValueError(f"{path}: the file is empty")
    header = [cell.strip().lower() for cell in rows[0]]
    missing = [name for name in ("x", "y") if name not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (header: {rows[0]})")
    ix, iy = header.index("x"), header.index("y")
    points = []
    for line, row in enumerate(rows[1:], start=2):
        pair = []
        for name, i in (("x", ix), ("y", iy)):
            cell = row[i].strip() if i < len(row) else ""
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(
                    f"{path}: line {line}, column {name}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise ValueError(f"{path}: line {line}, column {name}: {cell!r} is not finite")
            pair.append(value)
        points.append(pair)
    if not points:
        raise ValueError(f"{path}: no data rows under the header")
    return check_points(np.array(points), degree, str(path))
