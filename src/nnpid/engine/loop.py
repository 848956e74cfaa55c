"""The compiled path of :func:`nnpid.sim.simulate`: what it supports, and how it runs.

:func:`compile_plant` and :func:`compile_controller` read a plant and a controller (already
reset for the episode) into the kernels' arrays, or return None for anything the kernels do not
implement; then :func:`run` advances every robot through the reference and returns the signals
simulate records. Every random number is drawn here, before the kernel runs, from the very
generators the Python classes hold after their reset (so both paths draw the same numbers), and
the controller's learned state (weights, update count, teacher states) is written back after.

Supported: the controllers :class:`Feedforward`, :class:`PidTv`, :class:`Kanayama`,
:class:`NnPid` (any configuration: every mode, input kind, activation, depth, warm start and
excitation), :class:`NnFrozen` (a trained model driving alone), :class:`NnAdaptive` (any
configuration) and :class:`RegulatedPurePursuit`, exactly those classes; the
:class:`KinematicPlant` inside any of the standard disturbances of plants/disturbances.py, each
at most once and nested in the order of ``COMBINED_ORDER``.
"""

from __future__ import annotations

import threading
from collections import deque
from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import Kanayama
from nnpid.controllers.mlp import flatten
from nnpid.controllers.nn_adaptive import NnAdaptive
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.nn_pid import NnPid
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.controllers.pure_pursuit import RegulatedPurePursuit
from nnpid.engine import kernels as K
from nnpid.engine.cache import announce
from nnpid.learning.model import INPUTS
from nnpid.parallel import in_worker
from nnpid.plants.base import Plant
from nnpid.plants.disturbances import (
    COMBINED_ORDER,
    InitialOffset,
    Jitter,
    Latency,
    OdometryNoise,
    ParameterMismatch,
    WheelDynamics,
    WheelSlip,
    jittered_periods,
)
from nnpid.plants.kinematic import KinematicPlant

_LAYERS: dict[type, str] = {
    ParameterMismatch: "mismatch", WheelSlip: "slip", WheelDynamics: "wheel_dynamics",
    Jitter: "jitter", Latency: "latency", InitialOffset: "offset",
    OdometryNoise: "odometry_noise",
}  # fmt: skip
_ACTIVATIONS = {"bipolar": K.BIPOLAR, "logistic": K.LOGISTIC, "linear": K.LINEAR,
                "tanh": K.TANH}  # fmt: skip
_INPUTS = {"paper": K.PAPER, "robot": K.ROBOT, "robot_ff": K.ROBOT_FF, "model": K.MODEL}
_MODES = {"online": K.ONLINE, "teacher": K.TEACHER, "frozen": K.FROZEN}
PARALLEL_FROM = 256  # robots from which the kernel spreads them over the cores
# ... except in a worker process of nnpid.parallel: each has its core already, and a worker forked
# from a process that ran the parallel kernel must not run it (numba's GNU OpenMP layer is not
# fork-safe: it terminates such a child, or with a Python SIGTERM handler skips the loop).
_EXCITATION_NUMBERS = 4_000_000  # pre-drawn excitation normals per kernel call, at most
_PARALLEL = threading.Lock()  # one parallel kernel at a time in a process (see `run`)


@dataclass
class CompiledPlant:
    """A reset plant as the kernels' arrays: flags, floats, per-robot scales, the start pose
    (an offset applied) and the random draws of the whole episode."""

    layers: list[Plant]
    core: KinematicPlant
    flags: np.ndarray
    floats: np.ndarray
    scales: np.ndarray
    start: np.ndarray


def _layers(plant: Plant) -> tuple[list[Plant], KinematicPlant] | None:
    """The wrappers from the outermost in and the kinematic plant at the core, or None."""
    layers = []
    while type(plant) in _LAYERS:
        layers.append(plant)
        plant = plant.inner  # type: ignore[attr-defined]
    names = [_LAYERS[type(layer)] for layer in reversed(layers)]
    order = [n for n in COMBINED_ORDER if n in names]
    if type(plant) is not KinematicPlant or names != order:
        return None
    return layers, plant


def compile_plant(plant: Plant) -> CompiledPlant | None:
    """`plant` (already reset) as the kernels' arrays, or None if they do not implement it."""
    found = _layers(plant)
    if found is None:
        return None
    layers, core = found
    robot = core.robot
    start = core._pose.copy()  # where the layers' reset put the robots (InitialOffset)
    flags = np.zeros(6, np.int64)
    floats = np.zeros(6)
    floats[K.P_R], floats[K.P_L] = robot.wheel_radius, robot.track_width
    floats[K.P_WMAX] = robot.max_wheel_speed or 0.0
    scales = np.ones((len(start), 2))
    for layer in layers:
        if isinstance(layer, OdometryNoise):
            flags[K.P_NOISE] = 1
        elif isinstance(layer, WheelSlip):
            flags[K.P_SLIP] = 1
        elif isinstance(layer, WheelDynamics):
            flags[K.P_WD], flags[K.P_SUBSTEPS] = 1, layer.substeps
            floats[K.P_TAU], floats[K.P_WSPEED] = layer.tau, layer.max_speed
            floats[K.P_WACCEL] = layer.max_accel
        elif isinstance(layer, Latency):
            flags[K.P_LATENCY] = layer.steps
        elif isinstance(layer, ParameterMismatch):
            flags[K.P_MISMATCH] = 1
            scales = np.ascontiguousarray(layer.scales, dtype=float)
    return CompiledPlant(layers, core, flags, floats, scales, start)


def _draws(plant: CompiledPlant, n_steps: int, dt: float) -> tuple[np.ndarray, ...]:
    """The episode's random numbers, drawn from the layers' own generators: the measurement
    noise (M, K, 3), the slip fractions (M, rows, 2) and the control periods (K − 1,)."""
    m = len(plant.start)
    noise, slip = np.zeros((m, 0, 3)), np.zeros((m, 0, 2))
    periods = np.full(max(n_steps - 1, 0), dt)
    substeps = plant.flags[K.P_SUBSTEPS] if plant.flags[K.P_WD] else 1
    for layer in plant.layers:
        if isinstance(layer, OdometryNoise):
            scale = np.array([layer.sigma_xy, layer.sigma_xy, layer.sigma_theta])
            rest = scale * layer._streams.take(n_steps - 1)
            noise = np.concatenate([layer._noise[:, None], rest], axis=1)
        elif isinstance(layer, WheelSlip):
            slip = layer.max_slip * layer._streams.take((n_steps - 1) * substeps)
        elif isinstance(layer, Jitter):
            periods = jittered_periods(dt, layer.sigma, layer._rng, n_steps - 1)
    return np.ascontiguousarray(noise), np.ascontiguousarray(slip), periods


Compiled = Feedforward | PidTv | Kanayama | NnPid | NnFrozen | NnAdaptive | RegulatedPurePursuit


@dataclass
class CompiledController:
    """A reset controller as the kernels' arrays (the NN ones empty for the others)."""

    controller: Compiled
    kind: int
    gains: np.ndarray
    ints: np.ndarray
    floats: np.ndarray
    sizes: np.ndarray
    activations: np.ndarray
    offset: np.ndarray
    scale: np.ndarray
    params: np.ndarray


def _gains(g: PidTvGains) -> np.ndarray:
    return np.array([g.zeta, g.g, g.a_min, g.t_i or 0.0, g.t_d, g.tau_d, *g.u_max, g.i_max])


COMPILED = (Feedforward, PidTv, Kanayama, NnPid, NnFrozen, NnAdaptive, RegulatedPurePursuit)


def compiles(controller: object) -> bool:
    """Whether the kernels implement `controller`'s class (exactly: not a subclass)."""
    return type(controller) in COMPILED


def compile_controller(controller: object, n_robots: int) -> CompiledController | None:
    """`controller` (already reset) as the kernels' arrays, or None if they do not implement
    it (any other class, a subclass included, runs on simulate's Python path)."""
    empty, none = np.zeros(1), np.zeros(1, np.int64)
    if not compiles(controller):
        return None
    if type(controller) is Feedforward:
        return CompiledController(controller, K.FEEDFORWARD, np.zeros(9), np.zeros(5, np.int64),
                                  np.zeros(9), none, none, empty, empty,
                                  np.zeros((n_robots, 0)))  # fmt: skip
    if type(controller) is PidTv:
        return CompiledController(controller, K.PID_TV, _gains(controller.gains),
                                  np.zeros(5, np.int64), np.zeros(9), none, none, empty, empty,
                                  np.zeros((n_robots, 0)))  # fmt: skip
    if type(controller) is Kanayama:
        g = controller.gains
        gains = np.array([g.k_x, g.k_y, g.k_theta, *np.zeros(6)])
        return CompiledController(controller, K.KANAYAMA, gains, np.zeros(5, np.int64),
                                  np.zeros(9), none, none, empty, empty,
                                  np.zeros((n_robots, 0)))  # fmt: skip
    if type(controller) is NnFrozen:
        return _frozen(controller, n_robots)
    if type(controller) is RegulatedPurePursuit:
        return _rpp(controller, n_robots)
    if type(controller) is NnAdaptive:
        return _adaptive(controller, n_robots)
    assert isinstance(controller, NnPid)
    c = controller.config
    ints = np.array([len(c.hidden) + 1, _MODES[c.mode], _INPUTS[c.inputs],
                     c.excitation_samples, c.trust_region is not None], np.int64)  # fmt: skip
    floats = np.array([c.learning_rate, c.learning_rate_halflife or 0.0, *c.output_scale,
                       *(c.trust_region or (0.0, 0.0)), c.v_scale, c.omega_scale,
                       c.excitation_spread])  # fmt: skip
    if c.inputs == "model":
        offset = np.asarray(controller.input_offset, dtype=float)
        scale = np.asarray(controller.input_scale, dtype=float)
    else:
        offset, scale = np.zeros(len(INPUTS)), np.asarray(c.input_scale, dtype=float)
    parts = []
    for w, b in zip(controller.weights_, controller.biases_, strict=True):
        parts += [w.reshape(n_robots, -1), b]
    return CompiledController(
        controller, K.NN_PID, _gains(c.teacher_gains), ints, floats,
        np.asarray(controller.network.sizes, np.int64),
        np.array([_ACTIVATIONS[a] for a in c.activations], np.int64),
        np.ascontiguousarray(offset), np.ascontiguousarray(scale),
        np.ascontiguousarray(np.concatenate(parts, axis=1)),
    )  # fmt: skip


def _frozen(controller: NnFrozen, n_robots: int) -> CompiledController:
    """A trained model driving alone (nn_frozen.py): a frozen network on "model" inputs whose
    teacher states integrate on the network's own clipping (mode NETWORK)."""
    model = controller.model
    network = model.network
    ints = np.array([len(network.sizes) - 1, K.NETWORK, K.MODEL, 0, 0], np.int64)
    floats = np.array([0.0, 0.0, *model.output_scale, 0.0, 0.0, 1.0, 1.0, 0.0])
    params = flatten([w[None] for w in model.weights], [b[None] for b in model.biases])
    return CompiledController(
        controller, K.NN_PID, _gains(model.teacher), ints, floats,
        np.asarray(network.sizes, np.int64),
        np.array([_ACTIVATIONS[a] for a in network.activations], np.int64),
        np.ascontiguousarray(model.input_offset, dtype=float),
        np.ascontiguousarray(model.input_scale, dtype=float),
        np.ascontiguousarray(np.repeat(params, n_robots, axis=0), dtype=float),
    )  # fmt: skip


def _adaptive(controller: NnAdaptive, n_robots: int) -> CompiledController:
    """The adaptive NN-PID: its layers, switches and lookahead steps as ints, its scales and
    loss weights as floats (kernels.A_*)."""
    c = controller.config
    ints = np.array([len(c.hidden) + 1, c.error_inputs, len(c.lookahead), *c.lookahead], np.int64)
    floats = np.array([c.learning_rate, c.learning_rate_halflife or 0.0, *c.output_scale,
                       *c.trust_region, c.v_scale, c.omega_scale, c.dv_scale, c.domega_scale,
                       *c.error_scale, c.imitation, c.tracking, *c.error_weights,
                       c.robust_scale])  # fmt: skip
    return CompiledController(
        controller, K.ADAPTIVE, _gains(c.teacher_gains), ints, floats,
        np.asarray(controller.network.sizes, np.int64),
        np.array([_ACTIVATIONS[a] for a in c.activations], np.int64), np.zeros(1), np.zeros(1),
        np.ascontiguousarray(flatten(controller.weights_, controller.biases_)),
    )  # fmt: skip


def _rpp(controller: RegulatedPurePursuit, n_robots: int) -> CompiledController:
    """Regulated pure pursuit: its switches and search window as ints, the rest as floats."""
    p = controller.params
    switches = (p.use_velocity_scaled_lookahead_dist, p.use_regulated_linear_velocity_scaling)
    ints = np.array([0, 0, 0, 0, 0, *switches, p.search_window], np.int64)
    floats = np.array([p.desired_linear_vel, p.lookahead_dist, p.min_lookahead_dist,
                       p.max_lookahead_dist, p.lookahead_time,
                       p.regulated_linear_scaling_min_radius,
                       p.regulated_linear_scaling_min_speed, p.along_track_gain,
                       p.max_angular_vel, p.max_linear_accel])  # fmt: skip
    empty, none = np.zeros(1), np.zeros(1, np.int64)
    return CompiledController(controller, K.RPP, np.zeros(9), ints, floats, none, none, empty,
                              empty, np.zeros((n_robots, 0)))  # fmt: skip


@dataclass(frozen=True)
class Signals:
    """What one compiled run records, robots first: pose (M, K, 3), command (M, K, 2), wheel
    (M, K, 2) for steps 0 … K − 2, and the controller's telemetry (M, K, ...) by name."""

    pose: np.ndarray
    command: np.ndarray
    wheel: np.ndarray
    extra: dict[str, np.ndarray]


def run(
    controller: CompiledController,
    plant: CompiledPlant,
    pose_d: np.ndarray,
    v_d: np.ndarray,
    omega_d: np.ndarray,
    dt: float,
    s_d: np.ndarray,
    *,
    telemetry: bool = True,
) -> Signals:
    """Every robot through every sample of the reference, in the compiled kernels.

    s_d: the reference's arc length (Reference.s; RPP needs it). telemetry=False records pose,
    commands and wheels only (a large batch's memory).
    """
    m, n = len(plant.start), len(pose_d)
    pose_d, v_d, omega_d, s_d = (np.ascontiguousarray(a, dtype=float)
                                 for a in (pose_d, v_d, omega_d, s_d))  # fmt: skip
    noise, slip, periods = _draws(plant, n, dt)
    nn = controller.kind in (K.NN_PID, K.ADAPTIVE)
    kt = n if telemetry and controller.kind in (K.PID_TV, K.NN_PID, K.RPP, K.ADAPTIVE) else 0
    kn = kt if nn else 0
    # a frozen network's weights never change; the adaptive one records no inputs
    kp = kn if isinstance(controller.controller, NnPid | NnAdaptive) else 0
    kr = kt if controller.kind == K.RPP else 0
    nn_pid = controller.kind == K.NN_PID
    n_in = int(controller.sizes[0]) if nn_pid else 0
    ints = controller.ints
    learns = nn_pid and ints[K.N_INPUTS] == K.MODEL and ints[K.N_MODE] < K.FROZEN
    n_exc = int(ints[K.N_EXC]) if learns else 0
    ctl = controller.controller
    pose = np.ascontiguousarray(plant.start, dtype=float)
    rec = {
        "pose": np.zeros((m, n, 3)), "cmd": np.zeros((m, n, 2)), "wheel": np.zeros((m, n, 2)),
        "u_m": np.zeros((m, kt, 2)), "x": np.zeros((m, kp, n_in)), "u_n": np.zeros((m, kn, 2)),
        "u": np.zeros((m, kn, 2)), "cost": np.zeros((m, kn)),
        "clipped": np.zeros((m, kn or kr), dtype=np.bool_),
        "params": np.zeros((m, kp, controller.params.shape[1])),
        "index": np.zeros((m, kr), np.int64), "rpp": np.zeros((m, kr, 5)),
    }  # fmt: skip
    state = (pose, np.zeros((m, 2)), np.zeros((m, 2)), _controller_state(ctl, m), controller.params)
    n_updates = ctl.n_updates_ if isinstance(ctl, NnPid) else 0
    chunk = n if n_exc == 0 else max(1, _EXCITATION_NUMBERS // (m * n_exc * 9))
    parallel = m >= PARALLEL_FROM and not in_worker()
    advance = K.advance_parallel if parallel else K.advance_serial
    announce(advance)
    # The kernels release the GIL (progress bars redraw meanwhile), so two threads could launch
    # the parallel one at once, which numba's workqueue threading layer does not survive.
    with _PARALLEL if parallel else nullcontext():
        for k0 in range(0, n, chunk):
            k1 = min(n, k0 + chunk)
            if n_exc:
                exc = ctl.rng_.standard_normal((k1 - k0, m, n_exc, 9))  # type: ignore[union-attr]
            else:
                exc = np.zeros((0, m, 1, 9))
            advance(
                k0, k1, pose_d, v_d, omega_d, s_d, dt, periods, controller.kind, plant.flags,
                plant.floats, plant.scales, noise, slip, controller.gains, controller.ints,
                controller.floats, controller.sizes, controller.activations, controller.offset,
                controller.scale, exc, n_updates, *state, rec["pose"], rec["cmd"], rec["wheel"],
                rec["u_m"], rec["x"], rec["u_n"], rec["u"], rec["cost"], rec["clipped"],
                rec["params"], rec["index"], rec["rpp"],
            )  # fmt: skip
    extra = _telemetry(controller, rec) if telemetry else {}
    _write_back(controller, state[3], n, extra)
    _plant_back(plant, state, rec["cmd"], rec["wheel"], noise)
    return Signals(rec["pose"], rec["cmd"], rec["wheel"], extra)


def _controller_state(ctl: object, m: int) -> np.ndarray:
    """The kernels' per-robot controller state (M, 9): the PID-TV states (previous error, rate,
    integral; zero after a reset) or RPP's closest sample, last V, last Ω, whether commanded;
    the adaptive NN-PID's own after those (kernels.S_*). Every episode starts reset (sim.py)."""
    if isinstance(ctl, NnAdaptive):  # reset: no command awaits its error yet
        state = np.zeros((m, K.S_X + ctl.network.sizes[0]))
        state[:, K.S_COUNT] = ctl.n_updates_
        return state
    state = np.zeros((m, 9))
    if isinstance(ctl, RegulatedPurePursuit):
        state[:, 0] = ctl._index
        if ctl._last_v is not None:
            state[:, 1], state[:, 2], state[:, 3] = ctl._last_v, ctl._last_omega, 1.0
    return state


def _telemetry(controller: CompiledController, rec: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The controller's telemetry (M, K, ...) by name, as its Python class names it."""
    ctl = controller.controller
    if controller.kind in (K.FEEDFORWARD, K.KANAYAMA):
        return {}
    if controller.kind == K.PID_TV:
        return {"u_m": rec["u_m"]}
    if isinstance(ctl, NnFrozen):
        return {"u_n": rec["u"]}
    if isinstance(ctl, NnAdaptive):
        return {k: rec[k] for k in ("u_m", "u_n", "u", "clipped", "params")}
    if isinstance(ctl, RegulatedPurePursuit):
        tel = rec["rpp"]
        return {"index": rec["index"], "lookahead": tel[..., 0], "curvature": tel[..., 1],
                "along_track_error": tel[..., 2], "carrot": tel[..., 3:5],
                "pose_invalid": rec["clipped"]}  # fmt: skip
    return {k: rec[k] for k in ("cost", "x", "u_m", "u_n", "u", "clipped", "params")}


def _plant_back(plant: CompiledPlant, state: tuple[np.ndarray, ...], cmd: np.ndarray,
                wheel: np.ndarray, noise: np.ndarray) -> None:  # fmt: skip
    """The plant's state after the episode into its Python objects, as the Python loop leaves
    them: the pose and wheels, each layer's wheels, measurement and command queue."""
    pose, kin_w, wd_w = state[0], state[1], state[2]
    for layer in plant.layers:
        if isinstance(layer, WheelDynamics):
            layer._wheels = wd_w.copy()
            layer._mean = wheel[:, -2].copy() if wheel.shape[1] > 1 else layer._mean
        elif isinstance(layer, OdometryNoise):
            layer._noise = noise[:, -1].copy()
        elif isinstance(layer, Latency):
            n, rest = cmd.shape[1], np.zeros(len(cmd))
            layer._queue = deque(
                (cmd[:, k, 0].copy(), cmd[:, k, 1].copy()) if k >= 0 else (rest, rest)
                for k in range(n - 1 - layer.steps, n - 1)
            )
    plant.core._pose, plant.core._wheels = pose.copy(), kin_w.copy()


def _write_back(
    controller: CompiledController, pid: np.ndarray, n_steps: int, extra: dict[str, np.ndarray]
) -> None:
    """The learned state after the episode into the Python controller (keep_learned goes on
    from it): the weights and update count of a network, the teacher's states (a frozen
    model's own states, RPP's closest sample and last command), the last step's telemetry."""
    ctl = controller.controller
    if isinstance(ctl, Feedforward | Kanayama):
        return
    if isinstance(ctl, RegulatedPurePursuit):
        ctl._index = pid[:, 0].astype(int)
        ctl._last_v, ctl._last_omega = pid[:, 1].copy(), pid[:, 2].copy()
        if extra:
            ctl._telemetry = {k: v[:, -1].copy() for k, v in extra.items()}
        return
    states = ctl.teacher.states if isinstance(ctl, NnPid | NnAdaptive) else ctl.states
    states.integral = pid[:, 6:9].copy()
    states.derivative = pid[:, 3:6].copy()
    states._previous = pid[:, 0:3].copy()
    if isinstance(ctl, NnFrozen):
        if extra:
            ctl._u = extra["u_n"][:, -1].copy()
        return
    if isinstance(ctl, NnAdaptive):
        _adaptive_back(ctl, pid, extra)
    elif not isinstance(ctl, NnPid):
        return
    column = 0
    for w, b in zip(ctl.weights_, ctl.biases_, strict=True):
        w[...] = controller.params[:, column : column + w[0].size].reshape(w.shape)
        column += w[0].size
        b[...] = controller.params[:, column : column + b.shape[1]]
        column += b.shape[1]
    if isinstance(ctl, NnPid) and ctl.config.mode != "frozen":
        ctl.n_updates_ += n_steps


def _adaptive_back(ctl: NnAdaptive, state: np.ndarray, extra: dict[str, np.ndarray]) -> None:
    """The adaptive NN-PID's update count, last command awaiting its error and telemetry."""
    ctl.n_updates_ = int(state[0, K.S_COUNT])
    if state[0, K.S_HAS]:
        transform = np.eye(3)
        transform[2, 1] = state[0, K.S_T]
        ctl._last = (state[:, K.S_X :].copy(), state[:, K.S_R : K.S_R + 2].copy(),
                     state[:, K.S_FREE : K.S_FREE + 2] > 0, state[:, K.S_E : K.S_E + 3].copy(),
                     transform)  # fmt: skip
    if extra:
        ctl._telemetry = {k: v[:, -1].copy() for k, v in extra.items()}
