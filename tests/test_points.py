"""Way-point CSV reader: every malformed input gets a clear ValueError naming file and problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.trajectory.points import PAPER_POINTS, check_points, read_points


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
        ("x,y\n0,0\n1,1\n1,1\n3,1\n", "points 2 and 3 are the same point"),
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
