"""Contract checkers for controllers and plants, in the style of Gymnasium's `check_env`.

    import nnpid
    nnpid.check_controller(MyController())
    nnpid.check_plant(MyPlant())

Each drives short episodes of M = 2 robots on standard states (a circle arc at 0.3 m/s, one
robot on the path and one 0.05 m and 0.1 rad off it) on the ideal kinematic plant (eq. 2) or
with standard commands, and raises ContractError naming the object and the first broken rule:
shapes and dtypes, finite outputs, no mutation of what it is given, the same episode under the
same seed, and a reset that forgets the episode before (two consecutive episodes identical,
with a different episode between them). The contracts are controllers/base.py and
plants/base.py.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nnpid.controllers.base import Controller
from nnpid.plants.base import Plant, true_pose_source
from nnpid.plants.kinematic import KinematicPlant
from nnpid.trajectory.reference import Reference, from_samples

N_ROBOTS = 2
STEPS = 12  # control periods of a standard episode
DT = 0.1  # s, the paper's control period
SPEED = 0.3  # m/s, the paper's V_dmax
RADIUS = 1.0  # m, of the standard circle arc
OFFSET = np.array([[0.0, 0.0, 0.0], [0.0, 0.05, 0.1]])  # robot i's start off the path (m, rad)
OTHER = np.array([[0.0, -0.1, -0.2], [0.0, 0.1, 0.2]])  # the starts of the episode between


class ContractError(AssertionError):
    """A controller or plant breaks its contract (controllers/base.py, plants/base.py)."""


def standard_reference(steps: int = STEPS) -> Reference:
    """A counter-clockwise arc of RADIUS at SPEED sampled every DT (closed form, open path)."""
    phi = np.arange(steps + 1) * SPEED * DT / RADIUS
    xy = RADIUS * np.column_stack([np.cos(phi), np.sin(phi)])
    kappa = np.full(steps + 1, 1 / RADIUS)
    return from_samples(xy, phi + np.pi / 2, kappa, RADIUS * phi, DT, closed=False)


def _fail(what: str, message: str) -> None:
    raise ContractError(f"{what}: {message}")


def _check_array(
    what: str, value: object, shape: tuple[int, ...], dtype: type = np.floating, finite: bool = True
) -> np.ndarray:
    """`value` as an array of `shape` and `dtype`, finite if `finite` (ContractError if not)."""
    if not isinstance(value, np.ndarray):
        _fail(what, f"must be a numpy array, got {type(value).__name__}")
    array = np.asarray(value)
    if array.shape != shape:
        _fail(what, f"must have shape {shape}, got {array.shape}")
    if not np.issubdtype(array.dtype, dtype):
        _fail(what, f"must have a {dtype.__name__} dtype, got {array.dtype}")
    if finite and not np.all(np.isfinite(array)):
        _fail(what, f"must be finite on the standard states, got {array.tolist()}")
    return array


def _same(what: str, first: dict[str, np.ndarray], second: dict[str, np.ndarray]) -> None:
    for key in first:
        if not np.array_equal(first[key], second[key], equal_nan=True):
            _fail(what, f"{key} differs")


def _controller_episode(
    controller: Controller, ref: Reference, starts: np.ndarray, seed: int
) -> dict[str, np.ndarray]:
    """One checked episode on the kinematic plant: commands (K, 2, M), poses (K, M, 3)."""
    name = f"controller {getattr(controller, 'name', type(controller).__name__)!r}"
    m = len(starts)
    snapshot = {key: getattr(ref, key).copy() for key in ("t", "pose", "v", "omega", "kappa", "s")}
    controller.reset(m, seed=seed)
    plant = KinematicPlant()
    plant.reset(starts)
    commands, poses = [], []
    for k in range(ref.n_samples):
        pose = plant.pose()
        given = pose.copy()
        out = controller.command(k, pose, ref)
        if not (isinstance(out, tuple) and len(out) == 2):
            _fail(name, f"command must return a pair (V, Ω), got {type(out).__name__}")
        v = _check_array(f"{name}: V at sample {k}", out[0], (m,))
        omega = _check_array(f"{name}: Ω at sample {k}", out[1], (m,))
        if not np.array_equal(pose, given):
            _fail(name, f"command changed the pose it was given at sample {k}")
        signals = controller.telemetry()
        if not isinstance(signals, dict):
            _fail(name, f"telemetry must return a dict, got {type(signals).__name__}")
        for key, value in signals.items():
            array = np.asarray(value)
            if array.ndim == 0 or array.shape[0] != m:
                _fail(
                    name,
                    f"telemetry {key!r} must have a leading axis of {m} robots, "
                    f"got shape {array.shape}",
                )
        commands.append(np.stack([v, omega]))
        poses.append(pose)
        plant.step(v, omega, ref.dt)
    for key, before in snapshot.items():
        if not np.array_equal(getattr(ref, key), before):
            _fail(name, f"command changed the reference's {key}")
    return {"command": np.array(commands), "pose": np.array(poses)}


def check_controller(controller: Controller, *, seed: int = 0, steps: int = STEPS) -> None:
    """Raise ContractError unless `controller` keeps the contract of controllers/base.py.

    On `steps` control periods of the standard arc for N_ROBOTS robots: it is a Controller
    (name, reset, command, telemetry); command returns two float arrays (M,), finite; telemetry
    arrays have a leading axis M; neither the pose nor the reference handed in is changed; two
    episodes under the same seed give the same commands, also with another episode (other
    starts, another seed) between them: `reset` starts a new episode. (Telemetry is not
    compared: it may hold wall-clock timings, as the MPC's solve times.)
    """
    what = f"controller {getattr(controller, 'name', type(controller).__name__)!r}"
    if not isinstance(controller, Controller):
        _fail(what, "needs a str `name` and the methods reset, command and telemetry")
    if not isinstance(controller.name, str):
        _fail(what, f"name must be a str, got {type(controller.name).__name__}")
    ref = standard_reference(steps)
    starts = ref.pose[0] + OFFSET
    first = _controller_episode(controller, ref, starts, seed)
    again = _controller_episode(controller, ref, starts, seed)
    _same(f"{what}: two episodes under seed {seed} differ (not deterministic)", first, again)
    _controller_episode(controller, ref, ref.pose[0] + OTHER, seed + 1)
    after = _controller_episode(controller, ref, starts, seed)
    _same(f"{what}: an episode after reset depends on the episode before", first, after)


def _plant_episode(
    plant: Plant, starts: np.ndarray, commands: np.ndarray, seed: int
) -> dict[str, np.ndarray]:
    """One checked episode: the commands (K, 2, M) applied in turn from `starts` (M, 3)."""
    name = f"plant {type(plant).__name__}"
    m = len(starts)
    given = starts.copy()
    plant.reset(starts, seed=seed)
    if not np.array_equal(starts, given):
        _fail(name, "reset changed the pose it was given")
    truth: Callable[[], np.ndarray] = true_pose_source(plant)
    poses, measured, wheels = [], [], []
    for k, (v, omega) in enumerate(commands):
        v_in, omega_in = v.copy(), omega.copy()
        plant.step(v, omega, DT)
        if not (np.array_equal(v, v_in) and np.array_equal(omega, omega_in)):
            _fail(name, f"step changed the commands it was given at step {k}")
        pose = _check_array(f"{name}: pose() after step {k}", plant.pose(), (m, 3))
        pose[:] = np.nan
        if not np.all(np.isfinite(plant.pose())):
            _fail(name, "pose() must return a copy: changing it changed the plant")
        poses.append(_check_array(f"{name}: true pose after step {k}", truth(), (m, 3)))
        measured.append(plant.pose())
        wheels.append(
            _check_array(f"{name}: wheel_speeds() after step {k}", plant.wheel_speeds(), (m, 2))
        )
    return {"true pose": np.array(poses), "pose": np.array(measured), "wheels": np.array(wheels)}


def check_plant(plant: Plant, *, seed: int = 0, steps: int = STEPS) -> None:
    """Raise ContractError unless `plant` keeps the contract of plants/base.py.

    For N_ROBOTS robots and `steps` standard commands (V up to SPEED, Ω both ways): it is a
    Plant (reset, step, pose, wheel_speeds); poses (M, 3) and wheel speeds (M, 2) are finite
    float arrays; pose() is a copy; the pose and commands handed in are not changed; two
    episodes under the same seed are identical, also with another episode between them.
    """
    what = f"plant {type(plant).__name__}"
    if not isinstance(plant, Plant):
        _fail(what, "needs the methods reset, step, pose and wheel_speeds")
    ref = standard_reference(steps)
    k = np.arange(steps)[:, None]
    v = np.broadcast_to(SPEED * np.minimum(1.0, (k + 1) / 4), (steps, N_ROBOTS))
    omega = np.broadcast_to(np.sin(k / 3) * [[1.0, -0.5]], (steps, N_ROBOTS))
    commands = np.stack([v, omega], axis=1).copy()
    starts = ref.pose[0] + OFFSET
    first = _plant_episode(plant, starts, commands, seed)
    again = _plant_episode(plant, starts, commands, seed)
    _same(f"{what}: two episodes under seed {seed} differ (not deterministic)", first, again)
    _plant_episode(plant, ref.pose[0] + OTHER, commands[:, :, ::-1] * 0.5, seed + 1)
    after = _plant_episode(plant, starts, commands, seed)
    _same(f"{what}: an episode after reset depends on the episode before", first, after)
