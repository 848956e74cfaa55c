"""The kernels' vector column sums equal the scalar sums they replace, bit for bit."""

from __future__ import annotations

import numba
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.engine.kernels import column_sums


@numba.njit  # not cached: numba would key the cache by this file alone
def _vector(out, o, start, u, u0, us, x, x0, xs, count, n, accumulate):
    return column_sums(out.ctypes.data, np.uint64(o), start, u.ctypes.data, np.uint64(u0),
                       np.uint64(us), x.ctypes.data, np.uint64(x0), np.uint64(xs),
                       np.uint64(count), np.uint64(n), accumulate)  # fmt: skip


def _scalar(out, o, start, u, u0, us, x, x0, xs, count, n, accumulate):
    """The sums of the kernels' scalar loops, in the same order (Python floats: IEEE doubles)."""
    done = n - n % 4
    for c in range(done):
        t = float(start)
        for k in range(count):
            t += float(u[u0 + k * us]) * float(x[x0 + k * xs + c])
        out[o + c] = out[o + c] + t if accumulate else t
    return done


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, 30), count=st.integers(0, 20), us=st.integers(1, 5), extra=st.integers(0, 7),
    o=st.integers(0, 9), u0=st.integers(0, 9), x0=st.integers(0, 9), start=st.floats(-2, 2),
    accumulate=st.booleans(), seed=st.integers(0, 2**32 - 1),
)  # fmt: skip
def test_vector_sums_equal_the_scalar_ones_bit_for_bit(
    n: int, count: int, us: int, extra: int, o: int, u0: int, x0: int, start: float,
    accumulate: bool, seed: int,
) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    xs = n + extra  # a row of x holds the n columns and more
    u = rng.normal(size=u0 + count * us + 1)
    x = rng.normal(size=x0 + count * xs + n + 1) * 10.0 ** rng.integers(-8, 8, size=1)
    out = rng.normal(size=o + n + 1)
    expected = out.copy()
    done = _vector(out, o, start, u, u0, us, x, x0, xs, count, n, accumulate)
    assert done == _scalar(expected, o, start, u, u0, us, x, x0, xs, count, n, accumulate)
    assert np.array_equal(out, expected)  # the columns done, and nothing else touched
