"""The fast batch engine for NN-PID: M robots, each with its own network learning online.

:func:`simulate_nn_pid` runs exactly the closed loop of :func:`nnpid.sim.simulate` with an
:class:`~nnpid.controllers.nn_pid.NnPid` (its PID-TV teacher included) on the
:class:`~nnpid.plants.kinematic.KinematicPlant`, compiled with numba. The robots are independent,
so the compiled kernel runs whole episodes of LANES robots at a time, every operation written
lane by lane so that the compiler turns it into SIMD instructions across robots (the
activations' exponential included: no library call), blocks spread over the cores, and
accumulates the metrics of :mod:`nnpid.metrics` per lap instead of recording every signal.
The numpy simulator stays the reference: tests hold the two equal to 1e-10.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

from nnpid.controllers.nn_pid import NnPid, NnPidConfig
from nnpid.metrics import Metrics
from nnpid.robot import Robot
from nnpid.trajectory.reference import Reference

METRICS = tuple(f.name for f in fields(Metrics))  # accumulated per lap, in this order
_INPUTS = {"paper": 0, "robot": 1, "robot_ff": 2}
_MODES = {"online": 0, "teacher": 1, "frozen": 2}


@dataclass(frozen=True)
class BatchResult:
    """Per-robot, per-lap metrics (M, laps, 6) in the order of METRICS, and optional signals."""

    metrics: np.ndarray
    final_weights: list[np.ndarray]
    final_biases: list[np.ndarray]
    pose: np.ndarray | None = None  # (M, K, 3) when recorded
    command: np.ndarray | None = None  # (M, K, 2): V, Ω
    cost: np.ndarray | None = None  # (M, K)

    def lap(self, i: int) -> dict[str, np.ndarray]:
        """Each metric of lap i as an (M,) array."""
        return {name: self.metrics[:, i, j] for j, name in enumerate(METRICS)}


def supported(config: NnPidConfig) -> bool:
    """Whether the compiled kernel implements this configuration (Table 1's 2-hidden-layer net)."""
    return (
        config.activations == ("bipolar", "logistic", "linear") and len(config.hidden) == 2
        and config.inputs != "model"
    )  # fmt: skip


def simulate_nn_pid(
    config: NnPidConfig,
    ref: Reference,
    *,
    robot: Robot | None = None,
    n_robots: int = 1,
    seed: int | None = None,
    initial_pose: np.ndarray | None = None,
    record: bool = False,
) -> BatchResult:
    """NN-PID on the kinematic plant for `n_robots` robots; the networks start as NnPid.reset.

    Same seed, same initial weights and the same closed loop as
    ``simulate(NnPid(config), KinematicPlant(robot), ref, n_robots=..., seed=...)``.
    """
    if not supported(config):
        raise ValueError(
            "the batch engine needs activations bipolar, logistic, linear and 2 hidden layers"
        )
    robot = robot or Robot()
    nn = NnPid(config)
    nn.reset(n_robots, seed=seed)
    weights = [np.ascontiguousarray(w) for w in nn.weights_]
    biases = [np.ascontiguousarray(b) for b in nn.biases_]
    start = ref.pose[0] if initial_pose is None else np.asarray(initial_pose, dtype=float)
    start = np.array(np.broadcast_to(start, (n_robots, 3)), dtype=float, order="C")
    n_laps = int(ref.lap.max()) + 1
    k_rec = ref.n_samples if record else 0
    out = np.zeros((n_robots, n_laps, len(METRICS)))
    pose_rec = np.zeros((n_robots, k_rec, 3))
    cmd_rec = np.zeros((n_robots, k_rec, 2))
    cost_rec = np.zeros((n_robots, k_rec))
    t, g = config.teacher, config
    # what depends on the step only, not on the robot: the teacher's scheduled gains (k_θ = k_x),
    # the feedforward wheel speeds and the feed-forward network inputs
    kx, ky, _ = t.scheduled(ref.v, ref.omega)
    per_step = np.column_stack(
        [ref.v, ref.omega, kx, ky, robot.wheel_speeds(ref.v, ref.omega),
         ref.v / g.v_scale, ref.omega / g.omega_scale]
    )  # fmt: skip
    _kernel(
        start, ref.pose, per_step, ref.lap.astype(np.int64), ref.dt,
        weights[0], biases[0], weights[1], biases[1], weights[2], biases[2],
        _INPUTS[g.inputs], _MODES[g.mode], g.learning_rate, g.learning_rate_halflife or 0.0,
        np.asarray(g.input_scale, float), np.asarray(g.output_scale, float),
        g.trust_region is not None, np.asarray(g.trust_region or (0.0, 0.0), float),
        0.0 if t.t_i is None else t.t_i, t.t_d, t.tau_d, np.asarray(t.u_max, float), t.i_max,
        robot.wheel_radius, robot.track_width, robot.max_wheel_speed or 0.0,
        out, pose_rec, cmd_rec, cost_rec,
    )  # fmt: skip
    for lap in range(n_laps):
        counts = np.count_nonzero(ref.lap == lap)
        out[:, lap, 1] = np.sqrt(out[:, lap, 1] / counts)
    out[:, :, 0] = np.sqrt(out[:, :, 0])
    if not record:
        return BatchResult(out, weights, biases)
    return BatchResult(out, weights, biases, pose_rec, cmd_rec, cost_rec)


LANES = 64  # robots advanced together, so that the compiler vectorises across them
_LOG2E = 1.4426950408889634
_LN2_HI, _LN2_LO = 6.93145751953125e-1, 1.42860682030941723212e-6


@numba.njit(cache=True, inline="always", error_model="numpy")
def _wrap(a: float) -> float:
    if -math.pi <= a < math.pi:
        return a
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return w - 2 * math.pi if w >= math.pi else w


@numba.njit(cache=True, inline="always", error_model="numpy")
def _max(a: float, b: float) -> float:
    """max(a, b) that keeps a NaN from either side, as numpy's max does."""
    return a if a >= b or a != a else b


@numba.njit(cache=True, inline="always", error_model="numpy")
def _exp_neg(a, out, bits, scale):
    """out = exp(−a) lane by lane, a >= 0 (NaN stays NaN), with no library call, so that the
    compiler vectorises it: 2^−k · exp(r), |r| <= ln 2 / 2, exp(r) by its Taylor series to r¹³
    (relative error < 3e-16), 2^−k written into the exponent bits (`scale` views `bits`)."""
    for lane in range(LANES):
        x = 708.0 if a[lane] > 708.0 else a[lane]
        k = math.floor(x * _LOG2E + 0.5)
        r = (k * _LN2_HI - x) + k * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        bits[lane] = (1023 - np.int64(k)) << 52
        out[lane] = p * scale[lane]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _bipolar(n, out, tmp, bits, scale):
    """f1 of Table 1, (1 − e^−n)/(1 + e^−n), lane by lane, with one exponential."""
    for lane in range(LANES):
        tmp[lane] = abs(n[lane])
    _exp_neg(tmp, tmp, bits, scale)
    for lane in range(LANES):
        t = (1.0 - tmp[lane]) / (1.0 + tmp[lane])
        out[lane] = t if n[lane] >= 0 else -t


@numba.njit(cache=True, inline="always", error_model="numpy")
def _logistic(n, out, tmp, bits, scale):
    """f2 of Table 1, 1/(1 + e^−n), lane by lane, with one exponential of −|n|."""
    for lane in range(LANES):
        tmp[lane] = abs(n[lane])
    _exp_neg(tmp, tmp, bits, scale)
    for lane in range(LANES):
        out[lane] = (1.0 if n[lane] >= 0 else tmp[lane]) / (1.0 + tmp[lane])


@numba.njit(cache=True, inline="always", error_model="numpy")
def _forward(w1, b1, w2, b2, w3, b3, x, a1, a2, out, n, tmp, bits, scale):
    """Eq. (8) for the LANES networks of a block, into the preallocated a1, a2, out."""
    for i in range(a1.shape[0]):
        n[:] = b1[i]
        for j in range(x.shape[0]):
            for lane in range(LANES):
                n[lane] += w1[i, j, lane] * x[j, lane]
        _bipolar(n, a1[i], tmp, bits, scale)
    for i in range(a2.shape[0]):
        n[:] = b2[i]
        for j in range(a1.shape[0]):
            for lane in range(LANES):
                n[lane] += w2[i, j, lane] * a1[j, lane]
        _logistic(n, a2[i], tmp, bits, scale)
    for i in range(out.shape[0]):
        for lane in range(LANES):
            n[lane] = b3[i, lane]
        for j in range(a2.shape[0]):
            for lane in range(LANES):
                n[lane] += w3[i, j, lane] * a2[j, lane]
        out[i] = n


@numba.njit(cache=True, inline="always", error_model="numpy")
def _backprop(w1, b1, w2, b2, w3, b3, x, a1, a2, out, target, alpha, s1, s2, s3):
    """One step of eq. (10) on E = ½‖target − out‖² (eq. 11), in place, for each lane.

    a1, a2, out are the activations of the forward pass (eq. 8) that made the prediction;
    s1, s2, s3 receive the sensitivities of eq. (10).
    """
    h1, h2 = a1.shape[0], a2.shape[0]
    for i in range(2):
        for lane in range(LANES):
            s3[i, lane] = -(target[i, lane] - out[i, lane])
    for i in range(h2):
        for lane in range(LANES):
            back = 0.0
            for j in range(2):
                back += w3[j, i, lane] * s3[j, lane]
            s2[i, lane] = a2[i, lane] * (1.0 - a2[i, lane]) * back
    for i in range(h1):
        for lane in range(LANES):
            back = 0.0
            for j in range(h2):
                back += w2[j, i, lane] * s2[j, lane]
            s1[i, lane] = 0.5 * (1.0 - a1[i, lane] * a1[i, lane]) * back
    for i in range(h1):
        for lane in range(LANES):
            b1[i, lane] -= alpha * s1[i, lane]
        for j in range(x.shape[0]):
            for lane in range(LANES):
                w1[i, j, lane] -= alpha * s1[i, lane] * x[j, lane]
    for i in range(h2):
        for lane in range(LANES):
            b2[i, lane] -= alpha * s2[i, lane]
        for j in range(h1):
            for lane in range(LANES):
                w2[i, j, lane] -= alpha * s2[i, lane] * a1[j, lane]
    for i in range(2):
        for lane in range(LANES):
            b3[i, lane] -= alpha * s3[i, lane]
        for j in range(h2):
            for lane in range(LANES):
                w3[i, j, lane] -= alpha * s3[i, lane] * a2[j, lane]


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _kernel(
    start, pose_d, per_step, lap, dt,
    W1, B1, W2, B2, W3, B3,
    inputs, mode, alpha, halflife, in_scale, out_scale, has_tr, tr,
    t_i, t_d, tau_d, u_max, i_max,
    r, track, w_max,
    metrics, pose_rec, cmd_rec, cost_rec,
):  # fmt: skip
    """The closed loop of every robot, LANES robots at a time (a block); blocks over the cores.

    The lanes of a block are independent robots; a block's last lanes beyond the batch repeat
    its last robot and are never written back.
    """
    n_robots, n_steps = start.shape[0], pose_d.shape[0]
    n_in, h1, h2 = W1.shape[2], W1.shape[1], W2.shape[1]
    record = pose_rec.shape[1] > 0
    learn = mode != 2
    inv_dt, filt = 1.0 / dt, dt / (tau_d + dt)
    inv_ti = 0.0 if t_i <= 0 else 1.0 / t_i
    for block in numba.prange((n_robots + LANES - 1) // LANES):
        rob = np.empty(LANES, np.int64)
        for lane in range(LANES):
            rob[lane] = min(block * LANES + lane, n_robots - 1)
        real = min(LANES, n_robots - block * LANES)
        w1, b1 = np.empty((h1, n_in, LANES)), np.empty((h1, LANES))
        w2, b2 = np.empty((h2, h1, LANES)), np.empty((h2, LANES))
        w3, b3 = np.empty((2, h2, LANES)), np.empty((2, LANES))
        for lane in range(LANES):
            m = rob[lane]
            w1[:, :, lane], b1[:, lane] = W1[m], B1[m]
            w2[:, :, lane], b2[:, lane] = W2[m], B2[m]
            w3[:, :, lane], b3[:, lane] = W3[m], B3[m]
        x = np.zeros((n_in, LANES))
        a1, a2, out = np.empty((h1, LANES)), np.empty((h2, LANES)), np.empty((2, LANES))
        s1, s2, s3 = np.empty((h1, LANES)), np.empty((h2, LANES)), np.empty((2, LANES))
        n, tmp = np.empty(LANES), np.empty(LANES)
        bits = np.empty(LANES, np.int64)
        scale = bits.view(np.float64)
        target, u_m = np.empty((2, LANES)), np.empty((2, LANES))
        prev, deriv, integ = np.zeros((3, LANES)), np.zeros((3, LANES)), np.zeros((3, LANES))
        e, e_r = np.empty((3, LANES)), np.empty((3, LANES))
        acc = np.zeros((6, LANES))  # this lap's metrics so far
        px, py, pth = np.empty(LANES), np.empty(LANES), np.empty(LANES)
        c, s = np.empty(LANES), np.empty(LANES)
        v_cmd, om_cmd, v, om = np.empty(LANES), np.empty(LANES), np.empty(LANES), np.empty(LANES)
        wl, wr, cost = np.empty(LANES), np.empty(LANES), np.empty(LANES)
        sh, ch = np.empty(LANES), np.empty(LANES)
        for lane in range(LANES):
            px[lane], py[lane], pth[lane] = start[rob[lane]]
            c[lane], s[lane] = math.cos(pth[lane]), math.sin(pth[lane])  # kept with pth below
        for k in range(n_steps):
            v_d, om_d, kx, ky, wdl, wdr = per_step[k, 0:6]
            for lane in range(LANES):
                e[0, lane], e[1, lane] = pose_d[k, 0] - px[lane], pose_d[k, 1] - py[lane]
                e[2, lane] = _wrap(pose_d[k, 2] - pth[lane])
            for lane in range(LANES):
                e_r[0, lane] = c[lane] * e[0, lane] + s[lane] * e[1, lane]
                e_r[1, lane] = -s[lane] * e[0, lane] + c[lane] * e[1, lane]
                e_r[2, lane] = e[2, lane]
            # the PID-TV teacher (controllers/pid_tv.py)
            for i in range(3):
                for lane in range(LANES):
                    rate = 0.0 if k == 0 else (e_r[i, lane] - prev[i, lane]) * inv_dt
                    prev[i, lane] = e_r[i, lane]
                    deriv[i, lane] += filt * (rate - deriv[i, lane])
            for lane in range(LANES):
                bl0 = e_r[0, lane] + t_d * deriv[0, lane] + integ[0, lane] * inv_ti
                bl1 = e_r[1, lane] + t_d * deriv[1, lane] + integ[1, lane] * inv_ti
                bl2 = e_r[2, lane] + t_d * deriv[2, lane] + integ[2, lane] * inv_ti
                raw0, raw1 = -(kx * bl0), -(ky * bl1 + kx * bl2)
                u_m[0, lane] = min(max(raw0, -u_max[0]), u_max[0])
                u_m[1, lane] = min(max(raw1, -u_max[1]), u_max[1])
                if t_i > 0:
                    free = u_m[0, lane] == raw0 and u_m[1, lane] == raw1
                    for i in range(3):
                        grown = min(max(integ[i, lane] + e_r[i, lane] * dt, -i_max), i_max)
                        integ[i, lane] = grown if free else integ[i, lane]
            # the network (controllers/nn_pid.py)
            for i in range(3):
                for lane in range(LANES):
                    x[i, lane] = (e[i, lane] if inputs == 0 else e_r[i, lane]) / in_scale[i]
            if inputs == 2:
                x[3, :], x[4, :] = per_step[k, 6], per_step[k, 7]
            _forward(w1, b1, w2, b2, w3, b3, x, a1, a2, out, n, tmp, bits, scale)
            for lane in range(LANES):
                cost[lane] = 0.0
                for i in range(2):
                    cost[lane] += 0.5 * (u_m[i, lane] - out[i, lane] * out_scale[i]) ** 2
                    target[i, lane] = u_m[i, lane] / out_scale[i]
            for lane in range(LANES):
                u0, u1 = out[0, lane] * out_scale[0], out[1, lane] * out_scale[1]
                if mode == 1:
                    u0, u1 = u_m[0, lane], u_m[1, lane]
                elif mode == 0 and has_tr:
                    d0, d1 = u0 - u_m[0, lane], u1 - u_m[1, lane]
                    d0 = min(max(d0, -tr[0]), tr[0]) if math.isfinite(d0) else 0.0
                    d1 = min(max(d1, -tr[1]), tr[1]) if math.isfinite(d1) else 0.0
                    u0, u1 = u_m[0, lane] + d0, u_m[1, lane] + d1
                v_cmd[lane], om_cmd[lane] = v_d - u0, om_d - u1
                # the plant (plants/kinematic.py, robot.py): saturation, then eq. (2) exactly
                vl, oml = v_cmd[lane], om_cmd[lane]
                wl_, wr_ = (vl - 0.5 * track * oml) / r, (vl + 0.5 * track * oml) / r
                if w_max > 0:
                    f = min(1.0, w_max / max(abs(wl_), abs(wr_), 1e-300))
                    vl, oml, wl_, wr_ = vl * f, oml * f, wl_ * f, wr_ * f
                v[lane], om[lane], wl[lane], wr[lane] = vl, oml, wl_, wr_
                delta2 = e[0, lane] * e[0, lane] + e[1, lane] * e[1, lane]
                acc[0, lane] = _max(acc[0, lane], delta2)
                acc[1, lane] += delta2
                acc[2, lane] = _max(acc[2, lane], abs(e[2, lane]))
                acc[3, lane] = _max(acc[3, lane], abs(v_cmd[lane] - v_d))
                acc[4, lane] = _max(acc[4, lane], abs(om_cmd[lane] - om_d))
                acc[5, lane] = _max(_max(acc[5, lane], abs(wl_ - wdl)), abs(wr_ - wdr))
            if learn:  # eq. (10) on this sample, after the prediction has driven
                alpha_k = alpha if halflife <= 0 else alpha * halflife / (halflife + k)
                _backprop(w1, b1, w2, b2, w3, b3, x, a1, a2, out, target, alpha_k, s1, s2, s3)
            if k == n_steps - 1 or lap[k + 1] != lap[k]:
                for lane in range(real):
                    metrics[rob[lane], lap[k]] = acc[:, lane]
                acc[:] = 0.0
            if record:
                for lane in range(real):
                    m = rob[lane]
                    pose_rec[m, k, 0], pose_rec[m, k, 1], pose_rec[m, k, 2] = (
                        px[lane],
                        py[lane],
                        pth[lane],
                    )
                    cmd_rec[m, k, 0], cmd_rec[m, k, 1] = v_cmd[lane], om_cmd[lane]
                    cost_rec[m, k] = cost[lane]
            for lane in range(LANES):
                half = 0.5 * om[lane] * dt
                sh[lane], ch[lane] = math.sin(half), math.cos(half)
            for lane in range(LANES):
                half = 0.5 * om[lane] * dt
                chord = v[lane] * dt * (1.0 if half == 0.0 else sh[lane] / half)
                c_mid = c[lane] * ch[lane] - s[lane] * sh[lane]  # cos(θ + half)
                s_mid = s[lane] * ch[lane] + c[lane] * sh[lane]  # sin(θ + half)
                px[lane] += chord * c_mid
                py[lane] += chord * s_mid
                pth[lane] += 2 * half
                c[lane] = c_mid * ch[lane] - s_mid * sh[lane]  # cos(θ + 2 half)
                s[lane] = s_mid * ch[lane] + c_mid * sh[lane]
        for lane in range(real):
            m = rob[lane]
            W1[m], B1[m] = w1[:, :, lane], b1[:, lane]
            W2[m], B2[m] = w2[:, :, lane], b2[:, lane]
            W3[m], B3[m] = w3[:, :, lane], b3[:, lane]
