"""metrics.py on hand-made signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from nnpid.metrics import settling_time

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
