"""The fast batch engine for NN-PID: M robots, each with its own network learning online.

:func:`simulate_nn_pid` runs exactly the closed loop of :func:`nnpid.sim.simulate` with an
:class:`~nnpid.controllers.nn_pid.NnPid` (its PID-TV teacher included) on the
:class:`~nnpid.plants.kinematic.KinematicPlant`, compiled with numba. The robots are independent,
so the compiled kernel runs each robot's whole episode in one pass (robots spread over the
cores) and accumulates the metrics of :mod:`nnpid.metrics` per lap instead of recording every
signal. The numpy simulator stays the reference: tests hold the two equal to 1e-10.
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
    return config.activations == ("bipolar", "logistic", "linear") and len(config.hidden) == 2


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
        _INPUTS[g.inputs], _MODES[g.mode], g.update_before_act, g.learning_rate,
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


@numba.njit(cache=True, inline="always", error_model="numpy")
def _wrap(a: float) -> float:
    if -math.pi <= a < math.pi:
        return a
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return w - 2 * math.pi if w >= math.pi else w


@numba.njit(cache=True, inline="always", error_model="numpy")
def _expit(n: float) -> float:
    if n >= 0:
        return 1.0 / (1.0 + math.exp(-n))
    z = math.exp(n)
    return z / (1.0 + z)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _trust(deviation: float, eps: float) -> float:
    """The hand-over supervisor's clip; a non-finite network output falls back to the teacher."""
    return min(max(deviation, -eps), eps) if math.isfinite(deviation) else 0.0


@numba.njit(cache=True, inline="always", error_model="numpy")
def _bipolar(n: float) -> float:
    """f1 of Table 1, (1 - e^-n)/(1 + e^-n), with one exp (cheaper than tanh(n/2))."""
    z = math.exp(-abs(n))
    t = (1.0 - z) / (1.0 + z)
    return t if n >= 0 else -t


@numba.njit(cache=True, inline="always", error_model="numpy")
def _forward(w1, b1, w2, b2, w3, b3, x, a1, a2, out):
    """Eq. (8) for one network, into the preallocated a1, a2, out."""
    for i in range(a1.shape[0]):
        n = b1[i]
        for j in range(x.shape[0]):
            n += w1[i, j] * x[j]
        a1[i] = _bipolar(n)
    for i in range(a2.shape[0]):
        n = b2[i]
        for j in range(a1.shape[0]):
            n += w2[i, j] * a1[j]
        a2[i] = _expit(n)
    for i in range(out.shape[0]):
        n = b3[i]
        for j in range(a2.shape[0]):
            n += w3[i, j] * a2[j]
        out[i] = n


@numba.njit(cache=True, inline="always", error_model="numpy")
def _backprop(w1, b1, w2, b2, w3, b3, x, a1, a2, out, target, alpha, s, old, refresh):
    """One step of eq. (10) on E = ½‖target − out‖² (eq. 11), in place.

    `s` receives the sensitivities s_1, s_2, s_3 (eq. 10) back to back, `old` the activations
    the update uses. With `refresh`, the same pass over the weights also re-runs eq. (8) with the
    updated weights into a1, a2, out.
    """
    h1, h2 = a1.shape[0], a2.shape[0]
    for i in range(2):
        s[h1 + h2 + i] = -(target[i] - out[i])
    for i in range(h2):
        back = 0.0
        for j in range(2):
            back += w3[j, i] * s[h1 + h2 + j]
        s[h1 + i] = a2[i] * (1.0 - a2[i]) * back
    for i in range(h1):
        back = 0.0
        for j in range(h2):
            back += w2[j, i] * s[h1 + j]
        s[i] = 0.5 * (1.0 - a1[i] * a1[i]) * back
    old[:h1], old[h1:] = a1, a2
    for i in range(h1):
        b1[i] -= alpha * s[i]
        n = b1[i]
        for j in range(x.shape[0]):
            w1[i, j] -= alpha * s[i] * x[j]
            n += w1[i, j] * x[j]
        if refresh:
            a1[i] = _bipolar(n)
    for i in range(h2):
        b2[i] -= alpha * s[h1 + i]
        n = b2[i]
        for j in range(h1):
            w2[i, j] -= alpha * s[h1 + i] * old[j]
            n += w2[i, j] * a1[j]
        if refresh:
            a2[i] = _expit(n)
    for i in range(2):
        b3[i] -= alpha * s[h1 + h2 + i]
        n = b3[i]
        for j in range(h2):
            w3[i, j] -= alpha * s[h1 + h2 + i] * old[h1 + j]
            n += w3[i, j] * a2[j]
        if refresh:
            out[i] = n


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _kernel(
    start, pose_d, per_step, lap, dt,
    W1, B1, W2, B2, W3, B3,
    inputs, mode, update_first, alpha, in_scale, out_scale, has_tr, tr,
    t_i, t_d, tau_d, u_max, i_max,
    r, track, w_max,
    metrics, pose_rec, cmd_rec, cost_rec,
):  # fmt: skip
    n_robots, n_steps = start.shape[0], pose_d.shape[0]
    n_in, h1, h2 = W1.shape[2], W1.shape[1], W2.shape[1]
    record = pose_rec.shape[1] > 0
    learn = mode != 2
    inv_dt, filt = 1.0 / dt, dt / (tau_d + dt)
    inv_ti = 0.0 if t_i <= 0 else 1.0 / t_i
    for m in numba.prange(n_robots):
        w1, b1, w2, b2, w3, b3 = W1[m], B1[m], W2[m], B2[m], W3[m], B3[m]
        x = np.empty(n_in)
        a1, a2, out = np.empty(h1), np.empty(h2), np.empty(2)
        sens, old = np.empty(h1 + h2 + 2), np.empty(h1 + h2)
        target, u_m = np.empty(2), np.empty(2)
        prev, deriv, integ = np.zeros(3), np.zeros(3), np.zeros(3)
        e, e_r, blend = np.empty(3), np.empty(3), np.empty(3)
        acc = np.zeros(6)  # this lap's metrics so far
        px, py, pth = start[m, 0], start[m, 1], start[m, 2]
        c, s = math.cos(pth), math.sin(pth)  # kept in step with pth by the rotation below
        for k in range(n_steps):
            v_d, om_d, kx, ky, wdl, wdr = per_step[k, 0:6]
            e[0], e[1] = pose_d[k, 0] - px, pose_d[k, 1] - py
            e[2] = _wrap(pose_d[k, 2] - pth)
            e_r[0], e_r[1], e_r[2] = c * e[0] + s * e[1], -s * e[0] + c * e[1], e[2]
            # the PID-TV teacher (controllers/pid_tv.py)
            for i in range(3):
                rate = 0.0 if k == 0 else (e_r[i] - prev[i]) * inv_dt
                prev[i] = e_r[i]
                deriv[i] += filt * (rate - deriv[i])
                blend[i] = e_r[i] + t_d * deriv[i] + integ[i] * inv_ti
            raw0, raw1 = -(kx * blend[0]), -(ky * blend[1] + kx * blend[2])
            u_m[0] = min(max(raw0, -u_max[0]), u_max[0])
            u_m[1] = min(max(raw1, -u_max[1]), u_max[1])
            if t_i > 0 and u_m[0] == raw0 and u_m[1] == raw1:
                for i in range(3):
                    integ[i] = min(max(integ[i] + e_r[i] * dt, -i_max), i_max)
            # the network (controllers/nn_pid.py)
            src = e if inputs == 0 else e_r
            for i in range(3):
                x[i] = src[i] / in_scale[i]
            if inputs == 2:
                x[3], x[4] = per_step[k, 6], per_step[k, 7]
            _forward(w1, b1, w2, b2, w3, b3, x, a1, a2, out)
            cost = 0.0
            for i in range(2):
                cost += 0.5 * (u_m[i] - out[i] * out_scale[i]) ** 2
                target[i] = u_m[i] / out_scale[i]
            if learn:  # eq. (10) on this sample; u_n is then re-predicted or the one from before
                _backprop(
                    w1, b1, w2, b2, w3, b3, x, a1, a2, out, target, alpha, sens, old, update_first
                )
            u0, u1 = out[0] * out_scale[0], out[1] * out_scale[1]
            if mode == 1:
                u0, u1 = u_m[0], u_m[1]
            elif mode == 0 and has_tr:
                u0 = u_m[0] + _trust(u0 - u_m[0], tr[0])
                u1 = u_m[1] + _trust(u1 - u_m[1], tr[1])
            v_cmd, om_cmd = v_d - u0, om_d - u1
            # the plant (plants/kinematic.py, robot.py): saturation and the exact step of eq. (2)
            v, om = v_cmd, om_cmd
            wl, wr = (v - 0.5 * track * om) / r, (v + 0.5 * track * om) / r
            if w_max > 0:
                scale = min(1.0, w_max / max(abs(wl), abs(wr), 1e-300))
                v, om, wl, wr = v * scale, om * scale, wl * scale, wr * scale
            delta2 = e[0] * e[0] + e[1] * e[1]
            acc[0] = max(acc[0], delta2)
            acc[1] += delta2
            acc[2] = max(acc[2], abs(e[2]))
            acc[3] = max(acc[3], abs(v_cmd - v_d))
            acc[4] = max(acc[4], abs(om_cmd - om_d))
            acc[5] = max(acc[5], abs(wl - wdl), abs(wr - wdr))
            if k == n_steps - 1 or lap[k + 1] != lap[k]:
                metrics[m, lap[k]] = acc
                acc[:] = 0.0
            if record:
                pose_rec[m, k, 0], pose_rec[m, k, 1], pose_rec[m, k, 2] = px, py, pth
                cmd_rec[m, k, 0], cmd_rec[m, k, 1] = v_cmd, om_cmd
                cost_rec[m, k] = cost
            half = 0.5 * om * dt
            sh, ch = math.sin(half), math.cos(half)
            chord = v * dt * (1.0 if half == 0.0 else sh / half)
            c_mid, s_mid = c * ch - s * sh, s * ch + c * sh  # cos, sin of θ + half
            px += chord * c_mid
            py += chord * s_mid
            pth += 2 * half
            c, s = c_mid * ch - s_mid * sh, s_mid * ch + c_mid * sh  # cos, sin of θ + 2 half
