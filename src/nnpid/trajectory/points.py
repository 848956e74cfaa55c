"""Way-points: the paper's Table 2 and a strict reader for user CSV files (x, y in metres).

A list of more than :data:`RECORDING_POINTS` points is a *recording* (odometry, GNSS) unless
``[path] fit`` says otherwise: its consecutive duplicates (a robot standing still) are dropped
with a notice on stderr, and it is approximated to a tolerance (trajectory/approximation.py).
A shorter, hand-written list is interpolated exactly, and a duplicate in it is an error.

A file with a time column (`t` or `t_s`, seconds) is a *timed* path (:class:`Waypoints` with
`times`): the reference passes each point at its time (trajectory/timing.py,
:func:`~nnpid.trajectory.timing.recorded_timing`), and a repeated point is a stop, not an error.
"""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import dataclass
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


@dataclass(frozen=True)
class Waypoints:
    """Points (N, 2) in metres as read, and for a timed path their times (N,) in seconds,
    strictly increasing (None: untimed). A timed path keeps its repeated points (stops).
    lines: the file line of each point, for messages (None: count points from 1)."""

    points: np.ndarray
    times: np.ndarray | None = None
    lines: list[int] | None = None


def drop_stops(points: np.ndarray) -> np.ndarray:
    """The points without consecutive repeats (a timed path's stops): the curve's way-points."""
    same = np.all(np.diff(points, axis=0) == 0, axis=1)
    kept: np.ndarray = points[np.append(True, ~same)]
    return kept


X_NAMES = ("x", "x_m")  # exact column names; else a name ending in ".position.x" (ROS-style)
Y_NAMES = ("y", "y_m")
T_NAMES = ("t", "t_s")
_ROS_SUFFIX = ("pose.position.", "pose/position/")


def _column(header: list[str], exact: tuple[str, ...], axis: str | None) -> int | None:
    """The index of the column named one of `exact`, else (axis given) the one ROS-style name
    ending in pose.position.AXIS (pose.pose.position.x of an Odometry, field.pose.position.x,
    /odom/pose/pose/position/x); None if there is none, ValueError if the choice is ambiguous."""
    for names in (exact, tuple(s + axis for s in _ROS_SUFFIX) if axis else ()):
        found = [i for i, name in enumerate(header) if name in names or (
            axis is not None and names is not exact and name.endswith(names))]  # fmt: skip
        if len(found) > 1:
            raise ValueError(f"columns {', '.join(header[i] for i in found)}: choose one (rename "
                             "the others)")  # fmt: skip
        if found:
            return found[0]
    return None


def read_csv_path(path: Path) -> Waypoints:
    """Read a CSV whose header names x and y (or x_m, y_m, or ROS-style pose.position.x and
    pose.position.y) and optionally t (or t_s, seconds: a timed path); other columns are
    ignored, names in any case and order, separated by commas, semicolons or tabs (chosen from
    the header line). Blank lines are skipped; messages give the file's own line numbers."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read ({exc})") from None
    lines = text.splitlines()
    first = next((line for line in lines if line.strip()), None)
    if first is None:
        raise ValueError(f"{path}: the file is empty")
    delimiter = next((d for d in ",;\t" if d in first), ",")
    numbered = [
        (line, row)
        for line, row in enumerate(csv.reader(lines, delimiter=delimiter), start=1)
        if any(cell.strip() for cell in row)
    ]
    header = [cell.strip().lower() for cell in numbered[0][1]]
    try:
        where = {"x": _column(header, X_NAMES, "x"), "y": _column(header, Y_NAMES, "y"),
                 "t": _column(header, T_NAMES, None)}  # fmt: skip
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    missing = [name for name in ("x", "y") if where[name] is None]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {', '.join(missing)} (header: {numbered[0][1]}; "
            "x,y or pose.position.x,pose.position.y)"
        )
    columns = {name: i for name, i in where.items() if i is not None}
    values: dict[str, list[float]] = {name: [] for name in columns}
    for line, row in numbered[1:]:
        for name, i in columns.items():
            cell = row[i].strip() if i < len(row) else ""
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(
                    f"{path}: line {line}, column {header[i]}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise ValueError(f"{path}: line {line}, column {header[i]}: {cell!r} is not finite")
            values[name].append(value)
    if not values["x"]:
        raise ValueError(f"{path}: no data rows under the header")
    lines_of = [line for line, _ in numbered[1:]]
    points = np.column_stack([values["x"], values["y"]])
    if "t" not in values:
        return Waypoints(points, None, lines_of)
    times = np.array(values["t"])
    later = np.flatnonzero(np.diff(times) <= 0)
    if len(later):
        k = int(later[0])
        name, (before, after) = header[columns["t"]], values["t"][k : k + 2]
        raise ValueError(
            f"{path}: line {lines_of[k + 1]}, column {name}: {after!r} s is not after "
            f"{before!r} s (line {lines_of[k]}): times must increase"
        )
    return Waypoints(points, times, lines_of)


def read_points(path: Path, degree: int = 3, fit: Fit = "auto") -> np.ndarray:
    """The checked way-points of the CSV `path` (:func:`read_csv_path`; a time column is not
    used here: a timed path's stops are dropped)."""
    read = read_csv_path(path)
    if read.times is not None:
        return check_points(drop_stops(read.points), degree, str(path), fit)
    return check_points(read.points, degree, str(path), fit, read.lines)
