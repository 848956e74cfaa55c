"""The trivial baseline every report and bench runs beside the controllers: feedforward alone
(V_d, Ω_d, no feedback), and when a measurement cannot tell the controllers apart from it."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

BASELINE = "feedforward"
NOT_DISCRIMINATING = 2.0  # every controller within this factor of feedforward: says nothing


def with_baseline(controllers: Sequence[str]) -> tuple[str, ...]:
    """`controllers` and, after them, the trivial baseline feedforward (unless named): what every
    report and bench runs, so that a reader sees what feedback adds."""
    return (*controllers, BASELINE) if BASELINE not in controllers else tuple(controllers)


def not_discriminating(feedforward: float, others: Iterable[float]) -> bool:
    """Whether the controllers' errors `others` (at least one) are all within
    NOT_DISCRIMINATING× of feedforward alone's, `feedforward` (either side): then what is
    measured does not tell the controllers apart. An error that is not finite and positive (a
    run that failed or was not scored, or exactly 0) is no evidence either way: then False."""
    values = [feedforward, *others]
    k = NOT_DISCRIMINATING
    if len(values) < 2 or not all(math.isfinite(v) and v > 0 for v in values):
        return False
    return all(feedforward / k <= v <= feedforward * k for v in values[1:])
