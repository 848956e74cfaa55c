"""metrics.py on hand-made signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nnpid.metrics import settling_index, settling_time

T = 0.5 * np.arange(10)  # 0, 0.5, ..., 4.5 s


@pytest.mark.parametrize(
    ("signal", "expected"),
    [
        # dips below 1 at t = 1.5 s and comes back at 2.5 s: settled only after its last
        # excursion, from t = 3.0 s, not at the first dip
        ([5, 4, 3, 0.5, 0.2, 2, 0.1, 0.1, 0.1, 0.1], 3.0),
        ([-5, -4, 0.5, -2, 0.5, 0.1, -0.1, 0.0, 0.1, 0.0], 2.0),  # |signal|: -2 is above
        ([5, 1, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5], 1.0),  # equal to the threshold: above
        ([0.5] * 10, 0.0),  # below from the start
        ([5, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 2], None),  # above at the end: never
    ],
)
def test_settling_time_is_when_the_signal_stays_below_for_good(
    signal: list[float], expected: float | None
) -> None:
    assert settling_time(T, np.array(signal, dtype=float), 1.0) == expected


def test_settling_time_is_read_on_the_given_clock() -> None:
    signal = np.array([5, 4, 3, 0.5, 0.2, 2, 0.1, 0.1, 0.1, 0.1])
    assert settling_time(T + 100.0, signal, 1.0) == 103.0
    assert settling_time(T, signal, 10.0) == 0.0 and settling_time(T, signal, 0.05) is None


@given(arrays(np.float64, st.tuples(st.integers(1, 4), st.integers(1, 12)),
              elements=st.sampled_from([0.0, 0.5, -0.5, 1.0, -2.0, 3.0, np.nan])))  # fmt: skip
def test_settling_index_of_each_row_is_one_after_its_last_sample_above(signal: np.ndarray) -> None:
    """The batched index (the bench's settling time, and the cost's) row by row: NaN is not
    above the threshold, |signal| equal to it is."""
    for row, start in zip(signal, settling_index(signal, 1.0), strict=True):
        above = [k for k, value in enumerate(row) if abs(value) >= 1.0]
        assert start == (above[-1] + 1 if above else 0)
