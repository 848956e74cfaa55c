"""Way-point CSV reader: every malformed input gets a clear ValueError naming file and problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import physical
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.trajectory.points import (
    PAPER_POINTS,
    RECORDING_POINTS,
    check_points,
    is_recording,
    read_csv_path,
    read_points,
)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "path.csv"
    path.write_text(text)
    return path


def test_table2_is_closed_with_14_points() -> None:
    assert PAPER_POINTS.shape == (14, 2)
    np.testing.assert_array_equal(PAPER_POINTS[0], PAPER_POINTS[-1])
    np.testing.assert_array_equal(PAPER_POINTS[4], [2.5, 0.0])


def test_reads_columns_by_name_in_any_order(tmp_path: Path) -> None:
    path = _write(tmp_path, "label,y,x\na,0,0\nb,1,1\nc,0,2\nd,1,3\n")
    np.testing.assert_array_equal(read_points(path), [[0, 0], [1, 1], [2, 0], [3, 1]])


@given(st.lists(st.tuples(physical(-1e3, 1e3), physical(-1e3, 1e3)), min_size=4, max_size=30,
                unique=True))  # fmt: skip
@settings(max_examples=40)
def test_round_trip_of_any_finite_points(tmp_path_factory, pairs) -> None:
    pts = np.array(pairs)
    if np.any(np.all(np.diff(pts, axis=0) == 0, axis=1)):
        return
    path = tmp_path_factory.mktemp("pts") / "p.csv"
    path.write_text("x,y\n" + "".join(f"{x!r},{y!r}\n" for x, y in pairs))
    np.testing.assert_array_equal(read_points(path), pts)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("x,y\n", "no data rows"),
        ("a,b\n0,0\n1,1\n", "missing column"),
        ("x\n0\n1\n", "missing column.*y"),
        ("x,y\n0,0\n1,abc\n2,0\n3,1\n", "line 3, column y: 'abc' is not a number"),
        ("x,y\n0,0\n1,nan\n2,0\n3,1\n", "line 3, column y.*not finite"),
        ("x,y\n0,0\ninf,1\n2,0\n3,1\n", "line 3, column x.*not finite"),
        ("x,y\n0,0\n1,1\n1,1\n3,1\n", "lines 3 and 4 are the same point"),
        ("x,y\n0,0\n1,1\n2,0\n", "3 distinct points, a degree-3 curve needs 4"),
        ("x,y\n0,0\n1,1\n", "needs 4"),
        ("x,y\n0,0\n1,\n2,0\n3,1\n", "line 3, column y: '' is not a number"),
    ],
)
def test_bad_csv_is_rejected_with_file_and_problem(tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=match) as info:
        read_points(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        read_points(tmp_path / "nope.csv")


def test_closed_list_counts_distinct_points() -> None:
    square = [[0, 0], [1, 0], [1, 1], [0, 0]]
    with pytest.raises(ValueError, match="3 distinct points"):
        check_points(np.array(square, float), 3, "path.points")


def test_line_numbers_count_blank_lines(tmp_path: Path) -> None:
    """Issue 7: the message named line 3 for a bad value on line 6 of a file with blank lines."""
    path = _write(tmp_path, "x,y\n\n0,0\n\n1,1\nabc,0\n3,1\n")
    with pytest.raises(ValueError, match="line 6, column x: 'abc'"):
        read_points(path)
    path = _write(tmp_path, "x,y\n0,0\n\n\n1,1\n1,1\n3,1\n2,2\n")
    with pytest.raises(ValueError, match="lines 5 and 6 are the same point"):
        read_points(path)


def _recording(count: int) -> np.ndarray:
    s = np.linspace(0.0, 10.0, count)
    return np.column_stack([s, np.sin(s)])


def test_recording_drops_consecutive_duplicates_with_a_notice(tmp_path: Path, caplog) -> None:
    pts = _recording(RECORDING_POINTS + 50)
    stopped = np.insert(pts, 60, np.repeat(pts[59:60], 5, axis=0), axis=0)  # a 5-sample stop
    path = tmp_path / "rec.csv"
    path.write_text("x,y\n" + "".join(f"{x!r},{y!r}\n" for x, y in stopped.tolist()))
    with caplog.at_level("WARNING", logger="nnpid"):
        read = read_points(path)
    np.testing.assert_array_equal(read, pts)
    assert "dropped 5 consecutive duplicate point(s)" in caplog.text
    assert "line 62" in caplog.text  # the first dropped one: header + 60 points + 1
    with pytest.raises(ValueError, match="are the same point"):
        read_points(path, fit="interpolate")  # the user asked for exact interpolation


def test_short_path_with_duplicates_is_still_an_error() -> None:
    pts = np.array([[0, 0], [1, 1], [1, 1], [2, 0], [3, 1]], float)
    with pytest.raises(ValueError, match="path.points: points 2 and 3 are the same point"):
        check_points(pts, 3, "path.points")
    assert len(check_points(pts, 3, "path.points", fit="approximate")) == 4


def test_recording_threshold() -> None:
    assert not is_recording(RECORDING_POINTS, "auto")
    assert is_recording(RECORDING_POINTS + 1, "auto")
    assert not is_recording(10**6, "interpolate")
    assert is_recording(5, "approximate")


# The CSV parser over the spellings a user's file may have: robot-sized coordinates (no
# subnormals, |x| <= 50 m), any separator, plain/unit/ROS-style column names in any order and
# case, an extra column, and an optional strictly increasing t column (steps 1 ms .. 10 s).
COORDINATE = physical(-50, 50)
NAMES = {
    "plain": ("x", "y", "t"),
    "units": ("x_m", "y_m", "t_s"),
    "ros": ("pose.position.x", "pose.position.y", "t"),
    "odometry": ("pose.pose.position.x", "pose.pose.position.y", "t"),
    "plotjuggler": ("/odom/pose/pose/position/x", "/odom/pose/pose/position/y", "t"),
}


@st.composite
def csv_files(draw: st.DrawFn) -> tuple[str, np.ndarray, np.ndarray | None]:
    n = draw(st.integers(4, 30))
    points = np.array(draw(st.lists(st.tuples(COORDINATE, COORDINATE), min_size=n, max_size=n)))
    timed = draw(st.booleans())
    steps = draw(st.lists(physical(1e-3, 10.0), min_size=n - 1, max_size=n - 1))
    times = np.cumsum([draw(physical(-100.0, 100.0)), *steps]) if timed else None
    x, y, t = NAMES[draw(st.sampled_from(sorted(NAMES)))]
    columns = {x: points[:, 0], y: points[:, 1], "note": np.arange(n)}
    if times is not None:
        columns[t] = times
    order = draw(st.permutations(list(columns)))
    upper = draw(st.booleans())
    sep = draw(st.sampled_from([",", ";", "\t"]))
    rows = [sep.join(name.upper() if upper else name for name in order)]
    rows += [sep.join(repr(columns[name][k].item()) for name in order) for k in range(n)]
    return "\n".join(rows) + "\n", points, times


@given(csv_files())
@settings(max_examples=60, deadline=None)
def test_csv_parser_reads_every_spelling_back_exactly(tmp_path_factory, case) -> None:
    text, points, times = case
    path = tmp_path_factory.mktemp("csv") / "p.csv"
    path.write_text(text)
    read = read_csv_path(path)
    np.testing.assert_array_equal(read.points, points)
    if times is None:
        assert read.times is None
    else:
        np.testing.assert_array_equal(read.times, times)
    assert read.lines == list(range(2, len(points) + 2))


@given(st.lists(physical(0.0, 10.0), min_size=5, max_size=20))
@settings(max_examples=30, deadline=None)
def test_times_that_do_not_increase_are_refused_naming_the_line(tmp_path_factory, t) -> None:
    path = tmp_path_factory.mktemp("csv") / "p.csv"
    path.write_text("t;x;y\n" + "".join(f"{v!r};{k};0\n" for k, v in enumerate(t)))
    later = np.flatnonzero(np.diff(t) <= 0)
    if not len(later):
        assert read_csv_path(path).times is not None
        return
    with pytest.raises(ValueError, match=f"line {later[0] + 3}, column t: .* is not after"):
        read_csv_path(path)


def test_a_timed_path_keeps_its_stops_and_read_points_drops_them(tmp_path: Path) -> None:
    path = _write(tmp_path, "t\tx\ty\n0\t0\t0\n1\t1\t1\n2\t1\t1\n3\t2\t0\n4\t3\t1\n")
    read = read_csv_path(path)
    np.testing.assert_array_equal(read.times, [0, 1, 2, 3, 4])
    assert len(read.points) == 5
    np.testing.assert_array_equal(read_points(path), [[0, 0], [1, 1], [2, 0], [3, 1]])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,t_s,x,y\n0,0,0,0\n", "columns t, t_s: choose one"),
        ("x,x_m,y\n0,0,0\n", "columns x, x_m: choose one"),
        ("a.pose.position.x,b.pose.position.x,y\n0,0,0\n", "columns a.pose.*choose one"),
        ("x;y;t\n0;0;0\n1;1;nan\n", "line 3, column t: 'nan' is not finite"),
        ("pose.position.x,pose.position.z\n0,0\n", "missing column.*y"),
    ],
)
def test_bad_column_choices_name_the_file(tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=match) as info:
        read_csv_path(path)
    assert str(info.value).startswith(str(path))
