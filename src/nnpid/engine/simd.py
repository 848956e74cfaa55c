"""Sums of 4, 8 or 12 neighbouring columns at once, as 4-wide vectors (AVX2 on x86-64).

The perceptron's layers (eq. 8) and their back-propagation (eq. 10) are, in the kernels, sums
of the form Σ_k u_k · x_k,c over the samples' columns c: numba compiles those as scalar code
(LLVM does not vectorise a register accumulator carried across a loop), a quarter of what the
machine can do. :func:`column_sums` writes them as vector instructions: for each group of four
columns a vector accumulator, a multiply then an add per term, in the order of the terms — the
very rounding of the scalar sum `t += u * x`, so the results are bit for bit the same.

numba's cache (engine/cache.py) is keyed by kernels.py alone: after editing this file, touch
kernels.py (or clear the cache) so that the kernels are compiled again.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

LANES = 4  # float64 lanes of an AVX2 register
_U: Any = np.uint64


def _sums(groups: int, accumulate: bool) -> Any:
    """An intrinsic f(out, o, start, u, u0, us, x, x0, xs, count): for g < `groups`,
        acc = start + Σ_{k < count} u[u0 + k·us] · x[x0 + k·xs + 4g : + 4],
    summed in the order of k, stored to out[o + 4g : + 4] (or added to it: `accumulate`).
    out, u and x are the addresses of float64 data (`array.ctypes.data`: plain integers, so
    that a call costs no reference counting); no index is checked."""

    def typer(typingctx: Any, out: Any, o: Any, start: Any, u: Any, u0: Any, us: Any, x: Any,
              x0: Any, xs: Any, count: Any) -> Any:  # fmt: skip
        signature = types.void(out, o, start, u, u0, us, x, x0, xs, count)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            kinds = sig.args
            double = ir.DoubleType().as_pointer()
            out_p, u_p, x_p = (builder.inttoptr(context.cast(builder, args[i], kinds[i],
                                                             types.int64), double)
                               for i in (0, 3, 6))  # fmt: skip
            o_, u0_, us_, x0_, xs_, n_ = (context.cast(builder, args[i], kinds[i], types.int64)
                                          for i in (1, 4, 5, 7, 8, 9))  # fmt: skip
            vector = ir.VectorType(ir.DoubleType(), LANES)
            i64, i32 = ir.IntType(64), ir.IntType(32)

            def splat(value: Any) -> Any:
                first = builder.insert_element(ir.Constant(vector, ir.Undefined), value,
                                               ir.Constant(i32, 0))  # fmt: skip
                return builder.shuffle_vector(
                    first,
                    ir.Constant(vector, ir.Undefined),
                    ir.Constant(ir.VectorType(i32, LANES), [0] * LANES),
                )

            def at(base: Any, index: Any, group: int) -> Any:
                element = builder.gep(base, [builder.add(index, ir.Constant(i64, LANES * group))])
                return builder.bitcast(element, vector.as_pointer())

            start_ = splat(context.cast(builder, args[2], kinds[2], types.float64))
            once: Any = cgutils.alloca_once_value  # in the entry block: kept in registers
            accs = [once(builder, start_) for _ in range(groups)]
            with cgutils.for_range(builder, n_) as loop:
                k = loop.index
                weight = builder.load(builder.gep(u_p, [builder.add(u0_, builder.mul(k, us_))]))
                weight = splat(weight)
                row = builder.add(x0_, builder.mul(k, xs_))
                for g, acc in enumerate(accs):
                    term = builder.fmul(weight, builder.load(at(x_p, row, g), align=8))
                    builder.store(builder.fadd(builder.load(acc), term), acc)
            for g, acc in enumerate(accs):
                total, dst = builder.load(acc), at(out_p, o_, g)
                if accumulate:
                    total = builder.fadd(builder.load(dst, align=8), total)
                builder.store(total, dst, align=8)
            return context.get_dummy_value()

        return signature, codegen

    return intrinsic(typer)


_SET4, _SET8, _SET12 = _sums(1, False), _sums(2, False), _sums(3, False)
_ADD4, _ADD8, _ADD12 = _sums(1, True), _sums(2, True), _sums(3, True)


@numba.njit(cache=True, error_model="numpy", inline="always")
def column_sums(
    out: Any, o: Any, start: Any, u: Any, u0: Any, us: Any, x: Any, x0: Any, xs: Any, count: Any,
    n: Any, accumulate: Any,
) -> Any:  # fmt: skip
    """For every column c < n − n % 4 (the rest is the caller's):
        out[o + c] (+)= start + Σ_{k < count} u[u0 + k·us] · x[x0 + k·xs + c],
    twelve columns at a time, then eight or four; `accumulate` adds to out instead of storing.
    out, u, x: addresses (`array.ctypes.data`); the offsets and counts unsigned (uint64).
    Returns the number of columns done (uint64)."""
    c, four, eight, twelve = _U(0), _U(4), _U(8), _U(12)
    while c + twelve <= n:
        if accumulate:
            _ADD12(out, o + c, start, u, u0, us, x, x0 + c, xs, count)
        else:
            _SET12(out, o + c, start, u, u0, us, x, x0 + c, xs, count)
        c += twelve
    if c + eight <= n:
        if accumulate:
            _ADD8(out, o + c, start, u, u0, us, x, x0 + c, xs, count)
        else:
            _SET8(out, o + c, start, u, u0, us, x, x0 + c, xs, count)
        c += eight
    elif c + four <= n:
        if accumulate:
            _ADD4(out, o + c, start, u, u0, us, x, x0 + c, xs, count)
        else:
            _SET4(out, o + c, start, u, u0, us, x, x0 + c, xs, count)
        c += four
    return c
