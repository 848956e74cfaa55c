"""Way-points: the paper's Table 2 and a strict reader for user CSV files (x, y in metres).

A list of more than :data:`RECORDING_POINTS` points is a *recording* (odometry, GNSS) unless
``[path] fit`` says otherwise: its consecutive duplicates (a robot standing still) are dropped
with a notice on stderr, and it is approximated to a tolerance (trajectory/approximation.py).
A shorter, hand-written list is interpolated exactly, and a duplicate in it is an error.
"""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path
from typing import Literal

import numpy as np

Fit = Literal["auto", "interpolate", "approximate"]
RECORDING_POINTS = 100  # fit = "auto": more points than this make a recording
log = logging.getLogger("nnpid")

# Table 2: interpolation points A1..A14 of the desired closed NURBS trajectory (A14 = A1).
PAPER_POINTS = np.array(
    [
        [0.0, 1.0], [0.0, 1.5], [0.5, 2.0], [1.5, 2.0], [2.5, 0.0], [3.5, 0.0], [4.0, 0.5],
        [4.0, 1.5], [3.5, 2.0], [1.5, 2.0], [1.5, 0.0], [0.5, 0.0], [0.0, 0.5], [0.0, 1.0],
    ]
)  # fmt: skip


def is_recording(count: int, fit: Fit) -> bool:
    """Whether `count` points under ``[path] fit`` are approximated (a recording)."""
    return fit == "approximate" or (fit == "auto" and count > RECORDING_POINTS)


def check_points(
    points: np.ndarray, degree: int, source: str, fit: Fit = "auto", lines: list[int] | None = None
) -> np.ndarray:
    """Validate way-points (N, 2): finite, enough of them, no consecutive duplicates (in a
    recording, see :func:`is_recording`, those are dropped with a notice instead). `lines`:
    the file line of each point, for the messages (default: "point k", counted from 1)."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"{source}: points must be pairs (x, y), got shape {points.shape}")
    label = "line" if lines else "point"
    numbers = lines if lines else list(range(1, len(points) + 1))
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise ValueError(
            f"{source}: {label} {numbers[bad[0]]} is not finite: {points[bad[0]].tolist()}"
        )
    same = np.flatnonzero(np.all(np.diff(points, axis=0) == 0, axis=1))
    if len(same) and is_recording(len(points), fit):
        log.warning(
            "note: %s: dropped %d consecutive duplicate point(s) of the recording (first: %s %d)",
            source, len(same), label, numbers[same[0] + 1],
        )  # fmt: skip
        points = np.delete(points, same + 1, axis=0)
    elif len(same):
        first, second = numbers[same[0]], numbers[same[0] + 1]
        raise ValueError(f"{source}: {label}s {first} and {second} are the same point")
    distinct = len(points) - (1 if len(points) > 1 and np.array_equal(points[0], points[-1]) else 0)
    if distinct < degree + 1:
        raise ValueError(
            f"{source}: {distinct} distinct points, a degree-{degree} curve needs {degree + 1}"
        )
    return points


def read_points(path: Path, degree: int = 3, fit: Fit = "auto") -> np.ndarray:
    """Read a CSV with a header naming columns x and y (metres); other columns are ignored.
    Blank lines are skipped; messages give the file's own line numbers."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read ({exc})") from None
    numbered = [
        (line, row)
        for line, row in enumerate(csv.reader(text.splitlines()), start=1)
        if any(cell.strip() for cell in row)
    ]
    if not numbered:
        raise ValueError(f"{path}: the file is empty")
    header = [cell.strip().lower() for cell in numbered[0][1]]
    missing = [name for name in ("x", "y") if name not in header]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {', '.join(missing)} (header: {numbered[0][1]})"
        )
    ix, iy = header.index("x"), header.index("y")
    points = []
    for line, row in numbered[1:]:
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
    lines = [line for line, _ in numbered[1:]]
    return check_points(np.array(points), degree, str(path), fit, lines)
