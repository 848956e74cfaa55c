"""The compiled closed loop: one robot's control steps, and the drivers over M robots.

Each law is written once here, as numba code on one robot's scalars: the PID-TV (eq. 12,
controllers/pid_tv.py), the NN-PID's perceptron forward pass (eq. 8) and its online step of
eq. (10) (controllers/nn_pid.py, controllers/mlp.py; also nn_frozen.py's trained network alone),
the feedforward, Kanayama's law (kanayama.py), regulated pure pursuit (pure_pursuit.py), and
the kinematic plant (eq. 2, exact) with the standard disturbances of plants/disturbances.py as
flags. The Python classes hold the parameters and the seeds; :mod:`nnpid.engine.loop` turns
them into these arrays, draws every random number in advance from the same generators (so the
draws are the classes' own), and calls :func:`advance_serial` or :func:`advance_parallel`
(robots over the cores, for large M). Robots are independent: robot i's steps are the same
whatever M.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

FEEDFORWARD, PID_TV, NN_PID, KANAYAMA, RPP, ADAPTIVE = 0, 1, 2, 3, 4, 5  # controller kinds
# NnPidConfig.mode; NETWORK: the network alone, integrating on its own clipping (NnFrozen)
ONLINE, TEACHER, FROZEN, NETWORK = 0, 1, 2, 3
PAPER, ROBOT, ROBOT_FF, MODEL = 0, 1, 2, 3  # NnPidConfig.inputs
BIPOLAR, LOGISTIC, LINEAR, TANH = 0, 1, 2, 3  # activations of controllers/mlp.py

# plant flags (int array `pf`)
P_NOISE, P_SLIP, P_WD, P_SUBSTEPS, P_LATENCY, P_MISMATCH = 0, 1, 2, 3, 4, 5
# plant floats (`pp`): robot r, L, wheel limit (0: none); wheel dynamics τ, max speed, max accel
P_R, P_L, P_WMAX, P_TAU, P_WSPEED, P_WACCEL = 0, 1, 2, 3, 4, 5
# PID-TV floats (`gp`): ζ, g, a_min, t_i (0: none), t_d, τ_d, u_max (2), i_max; Kanayama: K_x,
# K_y, K_θ
G_ZETA, G_G, G_AMIN, G_TI, G_TD, G_TAUD, G_UMAX, G_IMAX = 0, 1, 2, 3, 4, 5, 6, 8
# NN ints (`ni`): layers, mode, inputs, excitation samples, supervisor
N_LAYERS, N_MODE, N_INPUTS, N_EXC, N_TR = 0, 1, 2, 3, 4
# NN floats (`nf`): α, half-life (0: none), output scale (2), trust region (2), v_scale,
# omega_scale, excitation spread
F_LR, F_HALF, F_OUT, F_TR, F_VS, F_OS, F_SPREAD = 0, 1, 2, 4, 6, 7, 8
# RPP ints (`ni`, after the NN ones): velocity-scaled lookahead, regulated speed, search window
R_SCALED, R_REGULATED, R_WINDOW = 5, 6, 7
# RPP floats (`nf`): desired_linear_vel, lookahead_dist, its min, max, time, the regulated
# speed's min radius and min speed, along_track_gain, max_angular_vel, max_linear_accel
R_VMAX, R_LDIST, R_LMIN, R_LMAX, R_LTIME, R_RMIN, R_VMIN, R_KS, R_WMAX, R_ACCEL = range(10)
# adaptive NN-PID ints (`ni`): layers, error inputs, number of lookahead steps, the steps h
A_ERRORS, A_NLOOK, A_LOOK = 1, 2, 3
# its floats (`nf`): α and half-life as the NN-PID's (F_LR, F_HALF), output scale (2), trust
# region (2), v_scale, omega_scale, dv_scale, domega_scale, error_scale (3), μ, λ, error weights
# (3), c
A_OUT, A_TR, A_VS, A_OS, A_DVS, A_DOS, A_ES, A_MU, A_LAMBDA, A_W, A_C = (
    2, 4, 6, 7, 8, 9, 10, 13, 14, 15, 18,
)  # fmt: skip
# its state (`pid` columns after the PID-TV's 9): updates so far, whether a command is waiting
# to be learnt from, and that command's r (2), free components (2), error e_r (3), the steering
# T's k_y / k_θ and inputs x
S_COUNT, S_HAS, S_R, S_FREE, S_E, S_T, S_X = 9, 10, 11, 13, 15, 18, 19

# Every kernel is cached on disk (engine/cache.py). No fastmath: reassociated sums changed a
# runaway network's last bits enough to leave the oracle's 1e-10 (tests/test_engine.py).
_LOG2E = 1.4426950408889634
_LN2_HI, _LN2_LO = 6.93145751953125e-1, 1.42860682030941723212e-6
_U: Any = np.uint64  # indices that numba does not check for wrap-around (negative ones)


LANES = 4  # float64 lanes of an AVX2 register

# Vector column sums. The perceptron's layers (eq. 8) and their back-propagation (eq. 10) are
# sums of the form Σ_k u_k · x_k,c over the samples' columns c: numba compiles those as scalar
# code (LLVM does not vectorise a register accumulator carried across a loop). `column_sums`
# writes them as 4-wide vector instructions: for each group of four columns a vector
# accumulator, a multiply then an add per term, in the order of the terms — the very rounding of
# the scalar sum `t += u * x`, bit for bit (tests/test_simd.py). They live in this file because
# numba keys the kernels' cache by this file alone: code in another module would not be
# recompiled when it changed.


def _sums(groups: int) -> Any:
    """An intrinsic f(out, o, start, u, u0, us, x, x0, xs, count, accumulate): for g < `groups`,
        acc = start + Σ_{k < count} u[u0 + k·us] · x[x0 + k·xs + 4g : + 4],
    summed in the order of k, stored to out[o + 4g : + 4] (or added to it: `accumulate`).
    out, u and x are the addresses of float64 data (`array.ctypes.data`: plain integers, so
    that a call costs no reference counting); no index is checked."""

    def typer(typingctx: Any, out: Any, o: Any, start: Any, u: Any, u0: Any, us: Any, x: Any,
              x0: Any, xs: Any, count: Any, accumulate: Any) -> Any:  # fmt: skip
        signature = types.void(out, o, start, u, u0, us, x, x0, xs, count, accumulate)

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
            add = context.cast(builder, args[10], kinds[10], types.boolean)
            for g, acc in enumerate(accs):
                total, dst = builder.load(acc), at(out_p, o_, g)
                added = builder.fadd(builder.load(dst, align=8), total)
                builder.store(builder.select(add, added, total), dst, align=8)
            return context.get_dummy_value()

        return signature, codegen

    return intrinsic(typer)


_SUM4, _SUM8, _SUM12 = _sums(1), _sums(2), _sums(3)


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
        _SUM12(out, o + c, start, u, u0, us, x, x0 + c, xs, count, accumulate)
        c += twelve
    if c + eight <= n:
        _SUM8(out, o + c, start, u, u0, us, x, x0 + c, xs, count, accumulate)
        c += eight
    elif c + four <= n:
        _SUM4(out, o + c, start, u, u0, us, x, x0 + c, xs, count, accumulate)
        c += four
    return c


@numba.njit(cache=True, error_model="numpy", inline="always")
def _wrap(a: float) -> float:
    """errors.wrap_angle: a wrapped to [-π, π)."""
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return w - 2 * math.pi if w >= math.pi else w


@numba.njit(cache=True, error_model="numpy", inline="always")
def _clip(a: float, limit: float) -> float:
    return min(max(a, -limit), limit)


def _bit_cast(typingctx: Any, bits: Any) -> Any:
    """The float64 whose IEEE bits are the int64 `bits` (a bit cast, so a loop of it is SIMD)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


_float_of_bits: Any = intrinsic(_bit_cast)


_C = [1.0 / math.factorial(k) for k in range(14)]  # exp's Taylor coefficients
C0, C1, C2, C3, C4, C5, C6, C7, C8, C9, C10, C11, C12, C13 = _C


@numba.njit(cache=True, error_model="numpy", inline="always")
def _exp_neg(x: float) -> float:
    """exp(−x) for x >= 0 (NaN stays NaN) without a library call, so that a loop of them runs
    as SIMD: 2^−k · exp(r), |r| <= ln 2 / 2, exp(r) by its Taylor series to r¹³, the terms from
    r² on in Estrin's scheme (pairs, then pairs of pairs: a shorter chain of dependent
    operations than Horner's), the last two steps as Horner's; 2^−k written into the exponent
    bits; x above 708 taken as 708. Against np.exp over 3·10⁶ points of [0, 700]: relative
    error at most 2.2e-16 (Horner's alone: the same), a loop of tanh 1.4× as fast."""
    x = 708.0 if x > 708.0 else x
    k: float = np.floor(x * _LOG2E + 0.5)
    r = (k * _LN2_HI - x) + k * _LN2_LO
    r2 = r * r
    r4 = r2 * r2
    s0 = (C2 + C3 * r) + (C4 + C5 * r) * r2
    s1 = (C6 + C7 * r) + (C8 + C9 * r) * r2
    s2 = (C10 + C11 * r) + (C12 + C13 * r) * r2
    q = (s0 + s1 * r4) + s2 * (r4 * r4)  # Σ_{j >= 2} C_j r^(j - 2)
    p = C0 + r * (C1 + r * q)  # the last two steps as Horner's: one rounding at size 1
    k = k if k == k else 0.0  # NaN: p is NaN already; an integer conversion of NaN is undefined
    power: float = _float_of_bits((1023 - np.int64(k)) << 52)  # 2^−k
    return p * power


@numba.njit(cache=True, error_model="numpy", inline="always")
def _rate(nf: Any, n_k: Any) -> Any:
    """α of the n_k-th update: α τ / (τ + n_k) with a half-life τ (nf[F_HALF] > 0), else α."""
    tau = nf[F_HALF]
    return nf[F_LR] if tau <= 0 else nf[F_LR] * tau / (tau + n_k)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _slope(code: int, a: float) -> float:
    """f'(n) written in terms of the output a = f(n), as back-propagation uses it."""
    if code == BIPOLAR:
        return 0.5 * (1.0 - a * a)
    if code == LOGISTIC:
        return a * (1.0 - a)
    if code == TANH:
        return 1.0 - a * a
    return 1.0


@numba.njit(cache=True, error_model="numpy", inline="always")
def pid_law(
    gp: Any, v_d: Any, om_d: Any, e0: Any, e1: Any, e2: Any, d0: Any, d1: Any, d2: Any, i0: Any,
    i1: Any, i2: Any,
) -> Any:  # fmt: skip
    """The unclipped PID-TV output (u_1, u_2) (controllers/pid_tv.py `pid_law`)."""
    a = max(math.sqrt(om_d**2 + gp[G_G] * v_d**2), gp[G_AMIN])
    k = 2 * gp[G_ZETA] * a
    ky = gp[G_G] * v_d
    b0, b1, b2 = e0 + gp[G_TD] * d0, e1 + gp[G_TD] * d1, e2 + gp[G_TD] * d2
    if gp[G_TI] > 0:
        b0, b1, b2 = b0 + i0 / gp[G_TI], b1 + i1 / gp[G_TI], b2 + i2 / gp[G_TI]
    return -(k * b0), -(ky * b1 + k * b2)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _activate(code: int, a: Any, start: Any, stop: Any) -> None:
    """a[start:stop] = f(a[start:stop]) for the activation `code` (controllers/mlp.py); unsigned
    indices (no wrap-around of negative ones), so that the loop runs as SIMD."""
    if code == TANH or code == BIPOLAR:
        half = 1.0 if code == TANH else 0.5
        for c in range(_U(start), _U(stop)):
            n = a[c] * half
            e = _exp_neg(2.0 * abs(n))
            t = (1.0 - e) / (1.0 + e)
            a[c] = t if n >= 0 else -t
    elif code == LOGISTIC:
        for c in range(_U(start), _U(stop)):
            n = a[c]
            e = _exp_neg(abs(n))
            a[c] = (1.0 if n >= 0 else e) / (1.0 + e)


@numba.njit(cache=True, error_model="numpy")
def _forward(params: Any, sizes: Any, acts: Any, wo: Any, uo: Any, a: Any, nc_: Any) -> None:
    """Eq. (8) for the network `params` on the nc inputs (samples) in the columns of the
    activations a (flat: neuron r, sample c at r * nc + c; the inputs in rows :sizes[0]); each
    sum in the order of its terms, four columns to a vector (column_sums), the rest scalar;
    unsigned indices (no wrap-around of negative ones)."""
    nc, one = _U(nc_), _U(1)
    pa, pp = a.ctypes.data, params.ctypes.data
    for m in range(len(sizes) - 1):
        n_in, n_out, w = _U(sizes[m]), _U(sizes[m + 1]), _U(wo[m])
        b = w + n_in * n_out
        first, out = _U(uo[m]) * nc, _U(uo[m + 1]) * nc
        for i in range(n_out):
            bias, wi, row = params[b + i], w + i * n_in, out + i * nc
            c = column_sums(pa, row, bias, pp, wi, one, pa, first, nc, n_in, nc, False)
            while c < nc:
                t0 = bias
                for j in range(n_in):
                    t0 += params[wi + j] * a[first + j * nc + c]
                a[row + c] = t0
                c += one
        _activate(acts[m], a, out, out + n_out * nc)


@numba.njit(cache=True, error_model="numpy")
def _backward(
    params: Any, sizes: Any, acts: Any, wo: Any, uo: Any, a: Any, at: Any, nc_: Any, n_: Any,
    g: Any, grad: Any, s: Any, s_new: Any,
) -> None:  # fmt: skip
    """Adds eq. (10)'s ∂L/∂W, ∂L/∂b summed over the first n of the nc columns of a (flat as in
    :func:`_forward`; the others are padding) with ∂L/∂a_N = g (flat (2, nc)) to `grad` (zero
    on entry); at: (n, neurons) scratch for a transposed; s, s_new: (width, nc) scratch. Each
    sum in the order of its terms, four to a vector (column_sums), the rest scalar; unsigned
    indices."""
    nc, n, zero, one = _U(nc_), _U(n_), _U(0), _U(1)
    pp, pat, pg = params.ctypes.data, at.ctypes.data, grad.ctypes.data
    ps, psn = s.ctypes.data, s_new.ctypes.data
    last = len(sizes) - 1
    rows = _U(uo[last])
    for c in range(n):
        for r in range(rows):
            at[c * rows + r] = a[r * nc + c]
    out, code = rows * nc, acts[last - 1]
    for i in range(_U(2) * nc):
        s[i] = _slope(code, a[out + i]) * g[i]
    for m in range(last - 1, -1, -1):
        n_in, n_out, w, base = _U(sizes[m]), _U(sizes[m + 1]), _U(wo[m]), _U(uo[m])
        b = w + n_in * n_out
        for i in range(n_out):  # ∂L/∂W_ij = Σ_c s_ic a_jc, ∂L/∂b_i = Σ_c s_ic
            wi, si = w + i * n_in, i * nc
            j = column_sums(pg, wi, 0.0, ps, si, one, pat, base, rows, n, n_in, True)
            while j < n_in:
                t0 = 0.0
                for c in range(n):
                    t0 += s[si + c] * at[c * rows + base + j]
                grad[wi + j] += t0
                j += one
            t0 = 0.0
            for c in range(n):
                t0 += s[si + c]
            grad[b + i] += t0
        if m:  # the sensitivities of the layer below: Σ_i s_ic W_ij, times f'
            code, first = acts[m - 1], base * nc
            for j in range(n_in):
                c = column_sums(psn, j * nc, 0.0, pp, w + j, n_in, ps, zero, nc, n_out, nc, False)
                while c < nc:
                    t0 = 0.0
                    for i in range(n_out):
                        t0 += s[i * nc + c] * params[w + i * n_in + j]
                    s_new[j * nc + c] = t0
                    c += one
            for j in range(n_in * nc):
                s[j] = s_new[j] * _slope(code, a[first + j])


@numba.njit(cache=True, error_model="numpy", inline="always")
def _rpp(k: Any, x: Any, y: Any, th: Any, pose_d: Any, v_d: Any, s_d: Any, dt: Any, ri: Any,
         rf: Any, st: Any, tel: Any) -> tuple[float, float, bool]:  # fmt: skip
    """Regulated pure pursuit (controllers/pure_pursuit.py, steps 1-5 of its docstring) for one
    robot at step k from its measured pose: (V, Ω, whether the pose was not finite); st: its
    state (closest sample, last V, last Ω, whether it has commanded) in place, tel: ℓ, κ, e_s
    and the carrot (x, y) of this step."""
    n, window = pose_d.shape[0], ri[R_WINDOW]
    if st[3] == 0.0:  # before its first command the robot drives the feedforward
        st[1], st[2], st[3] = min(max(v_d[k], 0.0), rf[R_VMAX]), 0.0, 1.0
    index = int(st[0])
    valid = math.isfinite(x) and math.isfinite(y) and math.isfinite(th)
    if not valid:  # any finite stand-in
        x, y, th = pose_d[index, 0], pose_d[index, 1], pose_d[index, 2]
    else:  # the closest sample, searched forward from the last one
        best, nearest = index, math.inf
        for w in range(window):
            j = min(index + w, n - 1)
            dx, dy = pose_d[j, 0] - x, pose_d[j, 1] - y
            d2 = dx * dx + dy * dy
            if d2 < nearest:
                best, nearest = j, d2
        index = best
    last_v = st[1]
    if ri[R_SCALED]:
        lookahead = min(max(abs(last_v) * rf[R_LTIME], rf[R_LMIN]), rf[R_LMAX])
    else:
        lookahead = rf[R_LDIST]
    first = -1  # the carrot: the first window sample at distance >= ℓ, on the segment into it
    for w in range(window):
        j = min(index + w, n - 1)
        dx, dy = pose_d[j, 0] - x, pose_d[j, 1] - y
        if math.sqrt(dx * dx + dy * dy) >= lookahead:
            first = w
            break
    if first >= 0:
        j_in, j_out = min(index + max(first - 1, 0), n - 1), min(index + first, n - 1)
        sx, sy = pose_d[j_in, 0], pose_d[j_in, 1]
        ux, uy = pose_d[j_out, 0] - sx, pose_d[j_out, 1] - sy
    else:  # past the window's end: along its last sample's heading
        j_end = min(index + window - 1, n - 1)
        sx, sy = pose_d[j_end, 0], pose_d[j_end, 1]
        ux, uy = math.cos(pose_d[j_end, 2]), math.sin(pose_d[j_end, 2])
    ox, oy = sx - x, sy - y  # circle_exit
    qa = max(ux * ux + uy * uy, 1e-300)
    qb = ox * ux + oy * uy
    qc = (ox * ox + oy * oy) - lookahead * lookahead
    t = max((-qb + math.sqrt(max(qb * qb - qa * qc, 0.0))) / qa, 0.0)
    if first >= 0:
        t = min(t, 1.0) if first > 0 else 1.0
    cx, cy = sx + t * ux, sy + t * uy
    c, sn = math.cos(th), math.sin(th)
    rx, ry = cx - x, cy - y
    fx, fy = c * rx + sn * ry, -sn * rx + c * ry  # the carrot in the robot frame (eq. 4)
    dist2 = fx * fx + fy * fy
    kappa = 2 * fy / max(dist2, 1e-3) if dist2 > 1e-3 else 0.0
    nx, ny, nth = pose_d[index, 0], pose_d[index, 1], pose_d[index, 2]
    s_robot = s_d[index] + ((x - nx) * math.cos(nth) + (y - ny) * math.sin(nth))
    along = s_d[k] - s_robot
    v = min(max(v_d[k] + rf[R_KS] * along, 0.0), rf[R_VMAX])
    if ri[R_REGULATED]:  # the curvature heuristic
        raw = v
        radius = 1.0 / max(abs(kappa), 1e-12)
        scaled = raw * radius / rf[R_RMIN] if radius < rf[R_RMIN] else raw
        v = min(max(scaled, rf[R_VMIN]), raw)
    step = rf[R_ACCEL] * dt
    v = min(max(v, last_v - step), last_v + step)
    om = min(max(v * kappa, -rf[R_WMAX]), rf[R_WMAX])
    if not valid:  # hold the last command
        v, om = last_v, st[2]
    else:
        st[0] = index
    st[1], st[2] = v, om
    tel[0], tel[1], tel[2], tel[3], tel[4] = lookahead, kappa, along, cx, cy
    return v, om, not valid


@numba.njit(cache=True, error_model="numpy", inline="always")
def _adaptive(
    k: Any, e: Any, um0: Any, um1: Any, v_d: Any, om_d: Any, dt: Any, gp: Any, ni: Any, nf: Any,
    sizes: Any, acts: Any, wo: Any, uo: Any, a: Any, at: Any, g: Any, grad: Any, s: Any,
    s_new: Any, p: Any, st: Any,
) -> tuple[float, float, float, float, bool]:  # fmt: skip
    """The adaptive NN-PID (controllers/nn_adaptive.py) of one robot at step k, its error e_r
    `e` measured and its teacher's output (um0, um1) computed: first the gradient step on the
    previous command's loss (`command_gradient`, back-propagated by eq. 10), then the
    correction r = s_u N(x) (eq. 8) of this step's inputs x and the supervised command
    u = u_m + clip(r, -ε, ε). Returns (u, u_m + r, whether the supervisor clipped); st: the
    robot's state (S_*) in place, p: its weights."""
    n_in, e0, e1, e2 = sizes[0], e[0], e[1], e[2]
    if st[S_HAS]:  # learn from the last command, now that its error is measured
        ep0, ep1, t21 = st[S_E], st[S_E + 1], st[S_T]
        b01, b11, b21 = dt * -ep1, dt * ep0, dt * 1.0  # Δt B at e_prev (eqs. 5-6)
        j21 = (0.0 * b01 + t21 * b11) + 1.0 * b21  # (T Δt B)[2, 1], summed as einsum does
        z0, z1, z2 = e0, e1, (0.0 * e0 + t21 * e1) + 1.0 * e2  # z = T e
        w0, w1, w2 = nf[A_W] * z0, nf[A_W + 1] * z1, nf[A_W + 2] * z2
        robust = 1.0 / (1.0 + ((w0 * z0 + w1 * z1) + w2 * z2) / nf[A_C] ** 2)
        lam = nf[A_LAMBDA] * robust
        tr0 = lam * ((dt * w0 + 0.0 * w1) + 0.0 * w2)
        tr1 = lam * ((b01 * w0 + b11 * w1) + j21 * w2)
        r0, r1 = st[S_R], st[S_R + 1]
        keep0 = st[S_FREE] > 0 or np.sign(tr0) == np.sign(r0)  # anti-windup where clipped
        keep1 = st[S_FREE + 1] > 0 or np.sign(tr1) == np.sign(r1)
        gr0 = nf[A_MU] * r0 + (tr0 if keep0 else 0.0)
        gr1 = nf[A_MU] * r1 + (tr1 if keep1 else 0.0)
        norm = 0.0
        for j in range(n_in):
            a[j] = st[S_X + j]
            norm += st[S_X + j] ** 2
        _forward(p, sizes, acts, wo, uo, a, 1)  # the activations of that command
        g[0], g[1] = gr0 * nf[A_OUT], gr1 * nf[A_OUT + 1]  # r = s_u ⊙ a_N
        grad[:] = 0.0
        _backward(p, sizes, acts, wo, uo, a, at, 1, 1, g, grad, s, s_new)
        n_k = st[S_COUNT]
        step = _rate(nf, n_k) / (1.0 + norm)
        for j in range(_U(len(p))):
            p[j] -= step * grad[j]
        st[S_COUNT] = n_k + 1
    last = v_d.shape[0] - 1
    a[0], a[1] = v_d[k] / nf[A_VS], om_d[k] / nf[A_OS]  # the inputs x (features)
    for h in range(ni[A_NLOOK]):
        j = min(k + ni[A_LOOK + h], last)
        a[2 + 2 * h] = (v_d[j] - v_d[k]) / nf[A_DVS]
        a[3 + 2 * h] = (om_d[j] - om_d[k]) / nf[A_DOS]
    if ni[A_ERRORS]:
        base = 2 + 2 * ni[A_NLOOK]
        a[base], a[base + 1], a[base + 2] = e0 / nf[A_ES], e1 / nf[A_ES + 1], e2 / nf[A_ES + 2]
    for j in range(n_in):
        st[S_X + j] = a[j]
    _forward(p, sizes, acts, wo, uo, a, 1)
    out = uo[len(sizes) - 1]
    r0, r1 = a[out] * nf[A_OUT], a[out + 1] * nf[A_OUT + 1]
    eps0, eps1 = nf[A_TR], nf[A_TR + 1]
    ok0, ok1 = math.isfinite(r0), math.isfinite(r1)
    free0, free1 = ok0 and abs(r0) <= eps0, ok1 and abs(r1) <= eps1
    u0 = um0 + (_clip(r0, eps0) if ok0 else 0.0)
    u1 = um1 + (_clip(r1, eps1) if ok1 else 0.0)
    v, om = v_d[k], om_d[k]  # the steering T's k_y / k_θ (steering)
    scheduled = max(math.sqrt(om**2 + gp[G_G] * v**2), gp[G_AMIN])
    st[S_T] = (gp[G_G] * v) / (2 * gp[G_ZETA] * scheduled)
    st[S_R], st[S_R + 1] = (r0 if ok0 else 0.0), (r1 if ok1 else 0.0)
    st[S_FREE], st[S_FREE + 1] = (1.0 if free0 else 0.0), (1.0 if free1 else 0.0)
    st[S_E], st[S_E + 1], st[S_E + 2] = e0, e1, e2
    st[S_HAS] = 1.0
    return u0, u1, um0 + r0, um1 + r1, not (free0 and free1)


@numba.njit(cache=True, error_model="numpy")
def _robot(
    i: Any, k0: Any, k1: Any, pose_d: Any, v_d: Any, om_d: Any, s_d: Any, dt: Any, periods: Any,
    kind: Any, pf: Any, pp: Any, scales: Any, noise: Any, slip: Any, gp: Any, ni: Any, nf: Any,
    sizes: Any, acts: Any, in_off: Any, in_scale: Any, exc: Any, n_updates: Any, pose: Any,
    kin_w: Any, wd_w: Any, pid: Any, params: Any, pose_rec: Any, cmd_rec: Any, wheel_rec: Any,
    um_rec: Any, x_rec: Any, un_rec: Any, u_rec: Any, cost_rec: Any, clip_rec: Any, par_rec: Any,
    idx_rec: Any, rpp_rec: Any,
) -> None:  # fmt: skip
    """Steps k0 … k1 − 1 of robot i; its state (pose, wheels, PID states, weights) in place."""
    n_steps = pose_d.shape[0]
    record = um_rec.shape[1] > 0 or idx_rec.shape[1] > 0
    r, track = pp[P_R], pp[P_L]
    sr, sl = scales[i, 0], scales[i, 1]
    n_sub = pf[P_SUBSTEPS]
    # the network's scratch: activations (one row per neuron, one column per sample: the
    # visited state, the excited ones, the anchor of "model" inputs last)
    n_layers = ni[N_LAYERS]
    model = kind == NN_PID and ni[N_INPUTS] == MODEL
    n_exc = ni[N_EXC] if model and ni[N_MODE] < FROZEN else 0
    wo = np.zeros(max(n_layers, 1), np.int64)
    uo = np.zeros(n_layers + 1, np.int64)
    width = 2
    for m in range(n_layers):
        uo[m + 1] = uo[m] + sizes[m]
        width = max(width, sizes[m])
        if m + 1 < n_layers:
            wo[m + 1] = wo[m] + sizes[m] * sizes[m + 1] + sizes[m + 1]
    anchor = n_exc + 1
    n_real = n_exc + 1 + model
    # from one vector's worth of columns on, padded to whole vectors (column_sums)
    n_cols = n_real if n_real < LANES else (n_real + LANES - 1) // LANES * LANES
    a = np.zeros((uo[n_layers] + (sizes[n_layers] if n_layers else 0)) * n_cols)
    at = np.zeros(uo[n_layers] * n_cols)
    n_in = sizes[0] if n_layers else 0
    raw = np.zeros((n_exc + 1, max(n_in, 11)))
    labels = np.zeros((n_exc + 1, 2))
    grad = np.zeros(params.shape[1])
    g = np.zeros(2 * n_cols)
    s, s_new = np.zeros(width * n_cols), np.zeros(width * n_cols)
    p = params[i]
    tel = np.zeros(5)
    for k in range(k0, k1):
        x, y, th = pose[i, 0], pose[i, 1], pose[i, 2]
        pose_rec[i, k, 0], pose_rec[i, k, 1], pose_rec[i, k, 2] = x, y, th
        if pf[P_NOISE]:  # what the controller measures (OdometryNoise)
            x, y, th = x + noise[i, k, 0], y + noise[i, k, 1], th + noise[i, k, 2]
        vd, wd = v_d[k], om_d[k]
        v, om = vd, wd
        if kind == RPP:
            v, om, invalid = _rpp(k, x, y, th, pose_d, v_d, s_d, dt, ni, nf, pid[i], tel)
            if record:
                idx_rec[i, k], clip_rec[i, k] = int(pid[i, 0]), invalid
                for j in range(5):
                    rpp_rec[i, k, j] = tel[j]
        elif kind == KANAYAMA:  # Kanayama et al. (1990), controllers/kanayama.py
            ex, ey, eth = pose_d[k, 0] - x, pose_d[k, 1] - y, _wrap(pose_d[k, 2] - th)
            c, sn = math.cos(th), math.sin(th)
            e0, e1, e2 = c * ex + sn * ey, -sn * ex + c * ey, eth  # eq. (4)
            v = vd * math.cos(e2) + gp[0] * e0
            om = wd + vd * (gp[1] * e1 + gp[2] * math.sin(e2))
        elif kind != FEEDFORWARD:
            ex, ey, eth = pose_d[k, 0] - x, pose_d[k, 1] - y, _wrap(pose_d[k, 2] - th)
            c, sn = math.cos(th), math.sin(th)
            e0, e1, e2 = c * ex + sn * ey, -sn * ex + c * ey, eth  # eq. (4)
            # the PID-TV teacher: filtered rate, law, clip, conditional integration
            i0, i1, i2 = pid[i, 6], pid[i, 7], pid[i, 8]  # the integral before this step
            filt = dt / (gp[G_TAUD] + dt)
            for j, e in enumerate((e0, e1, e2)):
                rate = 0.0 if k == 0 else (e - pid[i, j]) / dt
                pid[i, j] = e
                pid[i, 3 + j] += filt * (rate - pid[i, 3 + j])
            raw0, raw1 = pid_law(
                gp, vd, wd, e0, e1, e2, pid[i, 3], pid[i, 4], pid[i, 5], i0, i1, i2
            )
            um0, um1 = _clip(raw0, gp[G_UMAX]), _clip(raw1, gp[G_UMAX + 1])
            own = kind == NN_PID and ni[N_MODE] == NETWORK  # integrates on its own clipping
            if gp[G_TI] > 0 and not own and um0 == raw0 and um1 == raw1:
                for j, e in enumerate((e0, e1, e2)):
                    pid[i, 6 + j] = _clip(pid[i, 6 + j] + e * dt, gp[G_IMAX])
            u0, u1 = um0, um1
            if record:
                um_rec[i, k, 0], um_rec[i, k, 1] = um0, um1
            if kind == NN_PID:
                inputs, mode = ni[N_INPUTS], ni[N_MODE]
                if inputs == MODEL:
                    feats = (e0, e1, e2, pid[i, 3], pid[i, 4], pid[i, 5], i0, i1, i2, vd, wd)
                    for j in range(11):
                        raw[0, j] = feats[j]
                else:
                    es = (ex, ey, eth) if inputs == PAPER else (e0, e1, e2)
                    for j in range(3):
                        raw[0, j] = es[j] / in_scale[j]
                    if inputs == ROBOT_FF:
                        raw[0, 3], raw[0, 4] = vd / nf[F_VS], wd / nf[F_OS]
                labels[0, 0], labels[0, 1] = um0, um1
                for b in range(1, n_exc + 1):  # excited states and the teacher's labels
                    for j in range(11):
                        raw[b, j] = raw[0, j]
                    for j in range(9):
                        raw[b, j] += exc[k - k0, i, b - 1, j] * nf[F_SPREAD] * in_scale[j]
                    for j in range(6, 9):
                        raw[b, j] = _clip(raw[b, j], gp[G_IMAX])
                    l0, l1 = pid_law(gp, vd, wd, raw[b, 0], raw[b, 1], raw[b, 2],
                                     raw[b, 3], raw[b, 4], raw[b, 5],
                                     raw[b, 6], raw[b, 7], raw[b, 8])  # fmt: skip
                    labels[b, 0] = _clip(l0, gp[G_UMAX])
                    labels[b, 1] = _clip(l1, gp[G_UMAX + 1])
                for b in range(n_exc + 1):  # the network's inputs, one column per sample
                    for j in range(n_in):
                        value = raw[b, j]
                        if inputs == MODEL:
                            value = (value - in_off[j]) / in_scale[j]
                        a[j * n_cols + b] = value
                if inputs == MODEL:  # the anchor x₀: zero error, rate and integral
                    for j in range(11):
                        value = (raw[0, j] if j >= 9 else 0.0) - in_off[j]
                        a[j * n_cols + anchor] = value / in_scale[j]
                _forward(p, sizes, acts, wo, uo, a, n_cols)
                out0, out1 = uo[n_layers] * n_cols, (uo[n_layers] + 1) * n_cols
                o0, o1 = a[out0], a[out1]
                if inputs == MODEL:
                    o0, o1 = o0 - a[out0 + anchor], o1 - a[out1 + anchor]
                un0, un1 = o0 * nf[F_OUT], o1 * nf[F_OUT + 1]
                if inputs == MODEL:
                    free0, free1 = un0, un1
                    un0, un1 = _clip(un0, gp[G_UMAX]), _clip(un1, gp[G_UMAX + 1])
                    if own and gp[G_TI] > 0 and un0 == free0 and un1 == free1:
                        for j, e in enumerate((e0, e1, e2)):
                            pid[i, 6 + j] = _clip(pid[i, 6 + j] + e * dt, gp[G_IMAX])
                clipped = False
                if mode == TEACHER:
                    u0, u1 = um0, um1
                elif mode == ONLINE and ni[N_TR]:
                    d0, d1 = un0 - um0, un1 - um1
                    ok0, ok1 = math.isfinite(d0), math.isfinite(d1)
                    clipped = (not ok0 or abs(d0) > nf[F_TR]) or (not ok1 or abs(d1) > nf[F_TR + 1])
                    u0 = um0 + (_clip(d0, nf[F_TR]) if ok0 else 0.0)
                    u1 = um1 + (_clip(d1, nf[F_TR + 1]) if ok1 else 0.0)
                else:
                    u0, u1 = un0, un1
                if mode < FROZEN:  # eq. (10) on E = ½‖u_m − u_n‖² (eq. 11), mean over samples
                    grad[:] = 0.0
                    back0, back1 = 0.0, 0.0
                    for b in range(n_exc + 1):
                        o0, o1 = a[out0 + b], a[out1 + b]
                        if inputs == MODEL:
                            o0, o1 = o0 - a[out0 + anchor], o1 - a[out1 + anchor]
                        g[b] = o0 - labels[b, 0] / nf[F_OUT]
                        g[n_cols + b] = o1 - labels[b, 1] / nf[F_OUT + 1]
                        back0, back1 = back0 - g[b], back1 - g[n_cols + b]
                    if inputs == MODEL:
                        g[anchor], g[n_cols + anchor] = back0, back1
                    _backward(p, sizes, acts, wo, uo, a, at, n_cols, n_real, g, grad, s, s_new)
                    scale = _rate(nf, n_updates + k) / (n_exc + 1)
                    for j in range(_U(len(p))):
                        p[j] -= scale * grad[j]
                if record:
                    cost_rec[i, k] = 0.5 * ((um0 - un0) ** 2 + (um1 - un1) ** 2)
                if record and par_rec.shape[1] > 0:  # a learning network's inputs
                    for j in range(n_in):
                        x_rec[i, k, j] = raw[0, j]
            elif kind == ADAPTIVE:
                u0, u1, un0, un1, clipped = _adaptive(
                    k, (e0, e1, e2), um0, um1, v_d, om_d, dt, gp, ni, nf, sizes, acts, wo, uo, a,
                    at, g, grad, s, s_new, p, pid[i],
                )  # fmt: skip
            if record and (kind == NN_PID or kind == ADAPTIVE):  # the network's telemetry
                un_rec[i, k, 0], un_rec[i, k, 1] = un0, un1
                u_rec[i, k, 0], u_rec[i, k, 1] = u0, u1
                clip_rec[i, k] = clipped
                if par_rec.shape[1] > 0:  # a learning network's weights after this step
                    row = par_rec[i, k]
                    for j in range(_U(len(p))):
                        row[j] = p[j]
            v, om = vd - u0, wd - u1
        cmd_rec[i, k, 0], cmd_rec[i, k, 1] = v, om
        if k == n_steps - 1:
            break
        # the plant (plants/disturbances.py, kinematic.py) from the outermost layer inwards
        lag = pf[P_LATENCY]
        if lag:
            v, om = (0.0, 0.0) if k < lag else (cmd_rec[i, k - lag, 0], cmd_rec[i, k - lag, 1])
        period = periods[k]
        if pf[P_WD]:  # WheelDynamics: first-order lag of each wheel, sub-steps of period / S
            h = period / n_sub
            half = 0.5 * track * om
            tl = _clip((v - half) / r, pp[P_WSPEED])
            tr = _clip((v + half) / r, pp[P_WSPEED])
            gain = -math.expm1(-h / pp[P_TAU])
            limit = pp[P_WACCEL] * h
            wl, wr = wd_w[i, 0], wd_w[i, 1]
            total_l, total_r = 0.0, 0.0
            for j in range(n_sub):
                al = wl + min(max((tl - wl) * gain, -limit), limit)
                ar = wr + min(max((tr - wr) * gain, -limit), limit)
                ml, mr = 0.5 * (wl + al), 0.5 * (wr + ar)
                total_l += ml
                total_r += mr
                wl, wr = al, ar
                _wheels_step(i, k * n_sub + j, 0.5 * r * (mr + ml), r * (mr - ml) / track, h,
                             pf, pp, sr, sl, slip, pose, kin_w)  # fmt: skip
            wd_w[i, 0], wd_w[i, 1] = wl, wr
            wheel_rec[i, k, 0], wheel_rec[i, k, 1] = total_l / n_sub, total_r / n_sub
        else:
            _wheels_step(i, k, v, om, period, pf, pp, sr, sl, slip, pose, kin_w)
            wl, wr = kin_w[i, 0], kin_w[i, 1]
            if pf[P_MISMATCH]:  # the nominal wheel speeds of the true motion
                vt, omt = 0.5 * r * (wr + wl), r * (wr - wl) / track
                vn, omn = vt * (1 / sr), (1 / sr) / (1 / sl) * omt
                wl, wr = (vn - 0.5 * track * omn) / r, (vn + 0.5 * track * omn) / r
            wheel_rec[i, k, 0], wheel_rec[i, k, 1] = wl, wr


@numba.njit(cache=True, error_model="numpy", inline="always")
def _wheels_step(
    i: Any, row: Any, v: Any, om: Any, h: Any, pf: Any, pp: Any, sr: Any, sl: Any, slip: Any,
    pose: Any, kin_w: Any,
) -> None:  # fmt: skip
    """WheelSlip, ParameterMismatch and the kinematic plant (saturation, eq. 2) for h s."""
    r, track = pp[P_R], pp[P_L]
    if pf[P_SLIP]:
        half = 0.5 * track * om
        wl = (v - half) / r * (1 - slip[i, row, 0])
        wr = (v + half) / r * (1 - slip[i, row, 1])
        v, om = 0.5 * r * (wr + wl), r * (wr - wl) / track
    if pf[P_MISMATCH]:
        v, om = sr * v, sr / sl * om
    half = 0.5 * track * om
    wl, wr = (v - half) / r, (v + half) / r
    if pp[P_WMAX] > 0:
        f = min(1.0, pp[P_WMAX] / max(max(abs(wl), abs(wr)), 1e-300))
        v, om = v * f, om * f
        half = 0.5 * track * om
        wl, wr = (v - half) / r, (v + half) / r
    kin_w[i, 0], kin_w[i, 1] = wl, wr
    half = 0.5 * om * h
    y = math.pi * (half / math.pi)
    chord = v * h * (1.0 if y == 0 else math.sin(y) / y)
    mid = pose[i, 2] + half
    pose[i, 0] += chord * math.cos(mid)
    pose[i, 1] += chord * math.sin(mid)
    pose[i, 2] += 2 * half


@numba.njit(cache=True, error_model="numpy", nogil=True)
def advance_serial(
    k0: Any, k1: Any, pose_d: Any, v_d: Any, om_d: Any, s_d: Any, dt: Any, periods: Any, kind: Any,
    pf: Any, pp: Any, scales: Any, noise: Any, slip: Any, gp: Any, ni: Any, nf: Any, sizes: Any,
    acts: Any, in_off: Any, in_scale: Any, exc: Any, n_updates: Any, pose: Any, kin_w: Any,
    wd_w: Any, pid: Any, params: Any, pose_rec: Any, cmd_rec: Any, wheel_rec: Any, um_rec: Any,
    x_rec: Any, un_rec: Any, u_rec: Any, cost_rec: Any, clip_rec: Any, par_rec: Any, idx_rec: Any,
    rpp_rec: Any,
) -> None:  # fmt: skip
    """Every robot through steps k0 … k1 − 1, one after the other."""
    for i in range(pose.shape[0]):
        _robot(
            i, k0, k1, pose_d, v_d, om_d, s_d, dt, periods, kind, pf, pp, scales, noise, slip, gp,
            ni, nf, sizes, acts, in_off, in_scale, exc, n_updates, pose, kin_w, wd_w, pid, params,
            pose_rec, cmd_rec, wheel_rec, um_rec, x_rec, un_rec, u_rec, cost_rec, clip_rec,
            par_rec, idx_rec, rpp_rec,
        )  # fmt: skip


@numba.njit(cache=True, error_model="numpy", parallel=True, nogil=True)
def advance_parallel(
    k0: Any, k1: Any, pose_d: Any, v_d: Any, om_d: Any, s_d: Any, dt: Any, periods: Any, kind: Any,
    pf: Any, pp: Any, scales: Any, noise: Any, slip: Any, gp: Any, ni: Any, nf: Any, sizes: Any,
    acts: Any, in_off: Any, in_scale: Any, exc: Any, n_updates: Any, pose: Any, kin_w: Any,
    wd_w: Any, pid: Any, params: Any, pose_rec: Any, cmd_rec: Any, wheel_rec: Any, um_rec: Any,
    x_rec: Any, un_rec: Any, u_rec: Any, cost_rec: Any, clip_rec: Any, par_rec: Any, idx_rec: Any,
    rpp_rec: Any,
) -> None:  # fmt: skip
    """:func:`advance_serial` with the robots spread over the cores."""
    for i in numba.prange(pose.shape[0]):
        _robot(
            i, k0, k1, pose_d, v_d, om_d, s_d, dt, periods, kind, pf, pp, scales, noise, slip, gp,
            ni, nf, sizes, acts, in_off, in_scale, exc, n_updates, pose, kin_w, wd_w, pid, params,
            pose_rec, cmd_rec, wheel_rec, um_rec, x_rec, un_rec, u_rec, cost_rec, clip_rec,
            par_rec, idx_rec, rpp_rec,
        )  # fmt: skip
