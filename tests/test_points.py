"""Way-point CSV reader: every malformed input gets a clear ValueError naming file and problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.trajectory.points import (
    PAPER_POINTS,
    RECORDING_POINTS,
    check_points,
    is_recording,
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


@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=4, max_size=30,
                unique=True))  # fmt: skip
@settings(max_examples=40, deadline=None)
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
