"""The DDMR in MuJoCo: a physics plant with the contract of :mod:`nnpid.plants.base`.

Each control period the commands (V, Ω) become wheel speeds by eq. (1) (after the robot's
wheel-speed saturation, as in the kinematic plant), are set as the velocity servos' targets and
held while the physics advances dt / timestep steps. The pose handed to the controller is the
chassis' free joint (x, y and the yaw of its quaternion, unwrapped), never the kinematic model;
with ``odometry=True`` it is dead reckoning from the wheel encoders instead (as on a real
robot): the exact step of eq. (2) with the wheel speeds of eq. (1) measured as encoder
increments over the period. true_pose() is always the free joint, for scoring.

The M robots are one ``mujoco.batch.Batch`` of one MjModel: each robot's state is a row
(mjSTATE_INTEGRATION: time, qpos, qvel, warm start, controls, ...), and each control period the
robots still running advance their dt / timestep steps together in C, on the cores this process
may use (nnpid.parallel.available_cores(); one in a pool worker). Robots never meet, so there is
nothing to exclude between them: robot i of a batch moves to the bit as a single robot would,
and as when each robot was an MjData stepped from Python in turn (tested).

    from nnpid.plants.mujoco import make_mujoco_plant
    plant = make_mujoco_plant("low_friction", robot, odometry=True)   # PHYSICS_SCENARIOS

docs/mujoco.md describes the model, the scenarios and the validation against the kinematic
plant.
"""

from __future__ import annotations

import ctypes
import math
import os
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace

import mujoco
import numpy as np
from mujoco.batch import Batch, SimulationError

from nnpid.errors import wrap_angle
from nnpid.parallel import available_cores, in_worker
from nnpid.plants.base import Plant, PlantFailure, true_pose_of
from nnpid.plants.kinematic import KinematicPlant
from nnpid.plants.mjcf import ROOT_JOINT, WHEELS, PhysicsParams, build_mjcf
from nnpid.robot import Robot, unicycle_step
from nnpid.trajectory.reference import Reference

SETTLE_TIME = 0.3  # s of physics at rest when the plant is built; every reset starts from it
MAX_SPEED = 20.0  # m/s: a chassis faster than this has left the physics behind
MAX_SPIN = 500.0  # rad/s: the same for any angular velocity, chassis or wheel
MAX_TILT = 0.5  # rad (29°) of roll or pitch: the chassis has tipped over
MAX_LIFT = 0.02  # m the axle may rise above or sink below its nominal height r
_DT_TOLERANCE = 1e-6  # relative: dt must be this close to a whole number of physics steps
_BAD_STATE = np.array(
    [
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    ],
    dtype=int,
)


_PLANTS: weakref.WeakSet[MujocoPlant] = weakref.WeakSet()  # every plant of this process


def _after_fork_in_child() -> None:
    """Move the plants of a forked child off their parent's thread pools (os.register_at_fork).

    A batch's threads do not survive a fork, and stepping or destroying the child's copy of a
    batch that has them hangs. Each such plant goes on, bit for bit, on a new one-thread batch
    holding the same state; the copy is leaked on purpose (its destructor must never run).
    """
    for plant in list(_PLANTS):
        old = plant.batch
        if old.nthread > 1:
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(old))
            plant._use(Batch(plant.model, old.nsim, 1))
            plant.batch.state[:] = old.state
            plant.batch.warning[:] = old.warning


os.register_at_fork(after_in_child=_after_fork_in_child)


@contextmanager
def _quiet() -> Iterator[None]:
    """Keep MuJoCo's warnings from being printed and written to MUJOCO_LOG.TXT.

    Each robot's warning counters (``Batch.warning``) say what it raised. The handler is
    process-wide in MuJoCo, so the previous one is restored on the way out.
    """
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _yaw(quat: np.ndarray) -> np.ndarray:
    """Yaw of unit quaternions (..., 4) as (w, x, y, z): the z angle of the z-y-x Euler angles."""
    w, x, y, z = quat.T
    yaw: np.ndarray = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return yaw


def _yaw_quat(theta: float) -> np.ndarray:
    return np.array([math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def wheel_slip(
    before: np.ndarray, after: np.ndarray, turns: np.ndarray, robot: Robot, dt: float
) -> np.ndarray:
    """Mean longitudinal slip of each wheel over one step, (M, 2) as (left, right) in m/s.

    Rim travel r Δφ (encoder increment Δφ) minus the ground travel of the wheel's centre along
    the heading, over dt. The ground travel is exact for a constant-curvature step: with
    Δp the chassis displacement and h = Δθ/2, the centre of the wheel at y = ±L/2 moves
    (Δp·f(θ + h) ∓ L sin h) / sinc h with f(φ) = (cos φ, sin φ), which is (V ∓ Ω L/2) dt for
    rolling, eqs. (1)-(2).
    """
    half = 0.5 * (after[:, 2] - before[:, 2])
    mid = before[:, 2] + half
    delta = after[:, :2] - before[:, :2]
    along = delta[:, 0] * np.cos(mid) + delta[:, 1] * np.sin(mid)
    side = np.array([1.0, -1.0])
    arc = (along[:, None] - side * robot.track_width * np.sin(half)[:, None]) / np.sinc(
        half / np.pi
    )[:, None]
    slip: np.ndarray = (robot.wheel_radius * turns - arc) / dt
    return slip


class MujocoPlant:
    """M differential-drive robots simulated by MuJoCo (see the module docstring).

    robot: the geometry (r, L and the optional wheel-speed limit) the MJCF is built from.
    params: the physical parameters (:class:`~nnpid.plants.mjcf.PhysicsParams`).
    odometry: if True, pose() is dead reckoning from the wheel encoders; else the free joint.
    n_robots: how many robots the plant holds until the first reset (reset(pose) decides M).

    true_pose() is always the free joint; wheel_speeds() are the encoder increments of the last
    step over dt (the mean realised speeds); slip() is :func:`wheel_slip` of the last step.
    After a PlantFailure the state is undefined until the next reset().
    """

    def __init__(
        self,
        robot: Robot | None = None,
        params: PhysicsParams | None = None,
        odometry: bool = False,
        n_robots: int = 1,
    ) -> None:
        if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 1:
            raise ValueError(f"n_robots must be an integer >= 1, got {n_robots!r}")
        self.robot = robot or Robot()
        self.params = params or PhysicsParams()
        self.odometry = odometry
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(self.robot, self.params))
        # A diverged state must stay diverged (and be reported), not be reset silently.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        root = self._id(mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
        self._root = int(self.model.jnt_qposadr[root])
        self._root_dof = int(self.model.jnt_dofadr[root])
        joints = [self._id(mujoco.mjtObj.mjOBJ_JOINT, w) for w in WHEELS]
        self._encoder = self.model.jnt_qposadr[joints].copy()
        self._servo = np.array([self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, w) for w in WHEELS])
        self._use(Batch(self.model, 1, 1))
        with _quiet():
            self._batch.step(nstep=max(1, round(SETTLE_TIME / self.params.timestep)))
        reasons = self._step_failures(np.ones(1, dtype=bool))
        if reasons:
            raise PlantFailure(f"MuJoCo plant, settling at rest, {reasons[0]}")
        self._rest = self._batch.state[0].copy()  # the robot at the origin, contacts established
        rest_quat = self._qpos[0, self._root + 3 : self._root + 7]
        self._tilt = _quat_mul(_yaw_quat(-float(_yaw(rest_quat))), rest_quat)
        self.reset(np.zeros((n_robots, 3)))
        _PLANTS.add(self)

    @property
    def batch(self) -> Batch:
        """The M robots' MuJoCo state (``batch.qpos[i]`` is robot i's; ``batch.get_data(i)``
        its MjData, for inspection or rendering; stepping is the plant's). It runs on a copy of
        ``model`` made at reset(); a failed robot's state is NaN."""
        return self._batch

    def _id(self, kind: mujoco.mjtObj, name: str) -> int:
        return int(mujoco.mj_name2id(self.model, kind, name))

    def _use(self, batch: Batch) -> None:
        """Hold the robots in `batch`, with views of its state rows bound once."""
        self._batch = batch
        self._qpos, self._qvel, self._ctrl, self._time = (
            batch.qpos,
            batch.qvel,
            batch.ctrl,
            batch.time,
        )

    def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
        """Place M robots at `pose` (M, 3), at rest on the floor (settled as in __init__).

        Each robot starts from the settled robot's state moved to (x, y, θ) exactly, at rest, at
        t = 0. The physics is deterministic, so `seed` is unused: the same commands give the
        same run. The robots are stepped in C on the cores this process may use (one in a pool
        worker).
        """
        pose = np.array(pose, dtype=float).reshape(-1, 3)
        if not np.isfinite(pose).all():
            raise ValueError(f"initial pose must be finite, got {pose.tolist()}")
        m = len(pose)
        self._use(Batch(self.model, m, 1 if in_worker() else min(m, available_cores())))
        self._batch.state[:] = self._rest
        q = self._root
        self._qpos[:, q : q + 2] = pose[:, :2]
        self._qpos[:, q + 3 : q + 7] = [_quat_mul(_yaw_quat(t), self._tilt) for t in pose[:, 2]]
        self._qvel[:] = 0.0
        self._ctrl[:] = 0.0
        self._time[:] = 0.0
        self.failures: dict[int, str] = {}
        self._live = np.ones(m, dtype=bool)
        self._true = self._measured(pose)
        self._odom = self._true.copy()
        self._angles = self._qpos[:, self._encoder]
        self._wheels = np.zeros((m, 2))
        self._slip = np.zeros((m, 2))

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        """Hold the wheel-speed targets of eq. (1) for dt (a whole number of physics steps).

        The robots still running advance together, in C on the batch's threads. A robot fails
        on a non-finite command or state, or an unphysical one (the chassis too fast, spinning,
        tipped over or off the floor). A single robot raises PlantFailure. In a batch the failed
        robot stops, its pose becomes NaN and ``failures[i]`` says why, while the others go on;
        PlantFailure is raised when every robot has failed. ValueError if dt is not a whole
        multiple of the physics timestep.
        """
        m = len(self._live)
        v = np.broadcast_to(np.asarray(v, dtype=float), (m,))
        omega = np.broadcast_to(np.asarray(omega, dtype=float), (m,))
        n = self.substeps(dt)
        for i in np.flatnonzero(self._live & ~(np.isfinite(v) & np.isfinite(omega))).tolist():
            t = self._time[i]
            self._fail(i, f"t = {t:.3f} s: non-finite command V = {v[i]}, Ω = {omega[i]}")
        self._ctrl[:, self._servo] = self.robot.wheel_speeds(*self.robot.saturate(v, omega))
        stepped = self._live.copy()
        with _quiet():
            try:
                self._batch.step(None if stepped.all() else stepped, nstep=n)
            except SimulationError as error:  # those robots kept their state, the others ran
                for i in error.ids.tolist():
                    stepped[i] = False
                    t = self._time[i]
                    self._fail(i, f"t = {t:.3f} s: MuJoCo error: {self._batch.error(i)}")
        for robot, reason in self._step_failures(stepped).items():
            self._fail(robot, reason)
        before = self._true
        angles = self._qpos[:, self._encoder]
        turns = angles - self._angles
        self._angles = angles
        self._wheels = turns / dt
        self._true = self._measured(before)
        self._slip = wheel_slip(before, self._true, turns, self.robot, dt)
        self._odom = unicycle_step(self._odom, *self.robot.body_velocity(self._wheels), dt)

    def _fail(self, i: int, reason: str) -> None:
        """Stop robot i (its state becomes NaN); raise PlantFailure for a single robot or when
        none is left."""
        self.failures[i] = f"MuJoCo plant, robot {i}, {reason}"
        self._live[i] = False
        self._batch.state[i] = np.nan
        if not self._live.any():
            raise PlantFailure(self.failures[min(self.failures)])

    def substeps(self, dt: float) -> int:
        """Physics steps per control period `dt`; ValueError unless dt is a whole multiple."""
        ts = self.params.timestep
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"the control period must be positive, got {dt!r}")
        n = round(dt / ts)
        if n < 1 or abs(n * ts - dt) > _DT_TOLERANCE * dt:
            raise ValueError(
                f"the control period {dt!r} s must be a whole multiple of the physics timestep "
                f"{ts!r} s"
            )
        return n

    def _step_failures(self, stepped: np.ndarray) -> dict[int, str]:
        """Why each robot of the `stepped` mask was left non-finite or unphysical by the step
        just taken: robot -> reason, for those it was."""
        qpos, qvel, warning = self._qpos, self._qvel, self._batch.warning
        counts = warning[:, _BAD_STATE, 1]  # (M, 4): how often each was raised
        d, q = self._root_dof, self._root
        with np.errstate(all="ignore"):  # a diverged state's inf and NaN are its failure
            diverged = counts.any(axis=1) | ~np.isfinite(qpos.sum(axis=1) + qvel.sum(axis=1))
            speed = np.linalg.norm(qvel[:, d : d + 3], axis=1)
            spin = np.abs(qvel[:, d + 3 :]).max(axis=1)
            x, y = qpos[:, q + 4], qpos[:, q + 5]
            tilt = np.arccos(np.maximum(-1.0, 1.0 - 2.0 * (x * x + y * y)))  # body z vs vertical
            lift = qpos[:, q + 2] - self.robot.wheel_radius
            bad = diverged | (speed > MAX_SPEED) | (spin > MAX_SPIN) | (tilt > MAX_TILT)
            bad |= np.abs(lift) > MAX_LIFT
        reasons = {}
        for i in np.flatnonzero(bad & stepped).tolist():
            if diverged[i]:
                reason = "the physics diverged (NaN or huge state); try a smaller timestep"
            elif speed[i] > MAX_SPEED:
                reason = f"unstable step, chassis speed {speed[i]:.3g} m/s"
            elif spin[i] > MAX_SPIN:
                reason = f"unstable step, angular speed {spin[i]:.3g} rad/s"
            elif tilt[i] > MAX_TILT:
                reason = f"the chassis tipped over ({math.degrees(tilt[i]):.0f}° of roll/pitch)"
            else:
                reason = (
                    f"the chassis left the floor plane (axle {lift[i] * 1e3:+.0f} mm off height r)"
                )
            detail = ""
            if counts[i].any():  # the one raised most often: first, as a bad state persists
                kind = int(_BAD_STATE[np.argmax(counts[i])])
                detail = f" (MuJoCo: {mujoco.mju_warningText(kind, int(warning[i, kind, 0]))})"
            reasons[i] = f"step ending at t = {self._time[i]:.3f} s: {reason}{detail}"
        return reasons

    def _measured(self, previous: np.ndarray) -> np.ndarray:
        """The free joints' (x, y, yaw), yaw unwrapped against the previous pose."""
        q = self._root
        pose = np.empty((len(self._qpos), 3))
        pose[:, :2] = self._qpos[:, q : q + 2]
        pose[:, 2] = _yaw(self._qpos[:, q + 3 : q + 7])
        pose[:, 2] = previous[:, 2] + wrap_angle(pose[:, 2] - previous[:, 2])
        return pose

    def pose(self) -> np.ndarray:
        """The pose (M, 3) the controller sees: odometry() if ``odometry``, else true_pose()."""
        return (self._odom if self.odometry else self._true).copy()

    def true_pose(self) -> np.ndarray:
        """The simulated chassis pose (M, 3) from the free joint, θ unwrapped."""
        return self._true.copy()

    def odometry_pose(self) -> np.ndarray:
        """Dead reckoning (M, 3) from the wheel encoders since reset (kept in either mode)."""
        return self._odom.copy()

    def reset_odometry(self) -> None:
        """Re-start the dead reckoning from the current true pose (a re-localisation)."""
        self._odom = self._true.copy()

    def wheel_speeds(self) -> np.ndarray:
        """Mean wheel speeds (M, 2) in rad/s over the last step: encoder increments over dt."""
        return self._wheels.copy()

    def slip(self) -> np.ndarray:
        """Mean longitudinal wheel slip (M, 2) in m/s over the last step (:func:`wheel_slip`)."""
        return self._slip.copy()


# --------------------------------------------------------------------------- scenarios

Scenario = Callable[[PhysicsParams], PhysicsParams]

FORCE_LIMIT_SCALE = 0.2  # the force_limit scenario's motors: a fifth of the nominal torque
LOW_FRICTION = 0.3  # μ of the low_friction scenario (a dusty or polished floor)


def _payload(p: PhysicsParams) -> PhysicsParams:
    return replace(p, payload_mass=p.payload_mass + p.total_mass)


PHYSICS_SCENARIOS: dict[str, Scenario] = {
    "nominal": lambda p: p,
    "payload": _payload,
    "low_friction": lambda p: replace(p, friction=LOW_FRICTION),
    "force_limit": lambda p: replace(p, servo_force_limit=FORCE_LIMIT_SCALE * p.servo_force_limit),
}
"""Scenario name -> the change it makes to base parameters (docs/mujoco.md):

- nominal: the base parameters unchanged.
- payload: a payload as heavy as the whole robot, doubling its total mass.
- low_friction: wheel-floor friction μ = 0.3; the wheels slip when the servos push hard.
- force_limit: servo torque limit FORCE_LIMIT_SCALE (1/5) of the base, capping acceleration.
"""


def scenario_params(scenario: str = "nominal", base: PhysicsParams | None = None) -> PhysicsParams:
    """The parameters of `scenario` (a key of PHYSICS_SCENARIOS) applied to `base` (default:
    PhysicsParams()). Raises ValueError for an unknown name."""
    if scenario not in PHYSICS_SCENARIOS:
        valid = ", ".join(PHYSICS_SCENARIOS)
        raise ValueError(f"unknown physics scenario {scenario!r}; valid: {valid}")
    return PHYSICS_SCENARIOS[scenario](base or PhysicsParams())


def make_mujoco_plant(
    scenario: str = "nominal",
    robot: Robot | None = None,
    params: PhysicsParams | None = None,
    odometry: bool = False,
    n_robots: int = 1,
) -> MujocoPlant:
    """A fresh MuJoCo plant of `scenario` (PHYSICS_SCENARIOS) built on `params` for `robot`.

    params are the base parameters the scenario changes (default: PhysicsParams(), e.g. from a
    config's [physics] section); odometry and n_robots as in :class:`MujocoPlant`.
    Raises ValueError for an unknown scenario or parameters that do not fit.
    """
    return MujocoPlant(robot, scenario_params(scenario, params), odometry, n_robots)


# --------------------------------------------------------------------------- validation


def _drive(plant: Plant, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Poses (K + 1, 3) of one robot reset at the origin and fed the K commands (v_k, ω_k)."""
    plant.reset(np.zeros((1, 3)))
    poses = [true_pose_of(plant)[0]]
    for vk, wk in zip(v, omega, strict=True):
        plant.step(np.array([vk]), np.array([wk]), dt)
        poses.append(true_pose_of(plant)[0])
    return np.array(poses)


def validate_against_kinematics(
    robot: Robot | None = None,
    params: PhysicsParams | None = None,
    *,
    speed: float = 0.3,
    rate: float = 1.0,
    duration: float = 5.0,
    transient: float = 0.5,
    dt: float = 0.1,
) -> dict[str, float]:
    """Straight at `speed` m/s and in place at `rate` rad/s for `duration` s, MuJoCo vs eq. (2).

    Speed and yaw rate are measured from the true poses between `transient` s (after the servo
    transient) and `duration`, and compared with the commanded ones, which the kinematic plant
    realises exactly. Returns the signed relative errors of MuJoCo in percent
    (``straight_speed_error_pct``, ``turn_rate_error_pct``), the drift off the straight line
    (``straight_lateral_drift_m``), and, transient included, the final position difference
    from the kinematic plant on the straight run (``straight_final_position_difference_m``)
    and the final heading difference on the turn (``turn_final_heading_difference_rad``).
    """
    robot = robot or Robot()
    steps, skip = round(duration / dt), round(transient / dt)
    span = (steps - skip) * dt
    out: dict[str, float] = {}
    for name, v, omega in (("straight", speed, 0.0), ("turn", 0.0, rate)):
        commands = np.full(steps, v), np.full(steps, omega)
        physics = _drive(MujocoPlant(robot, params), *commands, dt)
        kinematic = _drive(KinematicPlant(robot), *commands, dt)
        if name == "straight":
            measured = float(np.hypot(*(physics[-1, :2] - physics[skip, :2]))) / span
            out["straight_speed_error_pct"] = 100 * (measured / v - 1)
            out["straight_lateral_drift_m"] = float(np.abs(physics[:, 1]).max())
            gap = float(np.hypot(*(physics[-1, :2] - kinematic[-1, :2])))
            out["straight_final_position_difference_m"] = gap
        else:
            measured = float(physics[-1, 2] - physics[skip, 2]) / span
            out["turn_rate_error_pct"] = 100 * (measured / omega - 1)
            out["turn_final_heading_difference_rad"] = float(physics[-1, 2] - kinematic[-1, 2])
    return out


def feedforward_drift(
    ref: Reference,
    robot: Robot | None = None,
    params: PhysicsParams | None = None,
    *,
    start_after: float = 0.0,
) -> dict[str, float]:
    """The reference's feedforward (V_d, Ω_d) fed open loop to the MuJoCo and kinematic plants.

    Both start at the reference's first pose; with `start_after` > 0 s the kinematic plant and
    the odometry are re-started from the MuJoCo robot's true pose at that time, so that only the
    drift accumulated afterwards counts (e.g. 1 s: without the start-up transient). Returns, in
    metres and radians, between the two plants' true poses from then on:
    ``final_position_difference_m``, ``max_position_difference_m``,
    ``final_heading_difference_rad``, and the split of the final position difference into
    ``servo_part_m`` (the MuJoCo wheel encoders' dead reckoning vs the kinematic plant: the wheels
    did not turn exactly as commanded) and ``ground_part_m`` (the true pose vs that dead
    reckoning: the wheels did not roll exactly as they turned — creep and slip at the contacts).
    """
    robot = robot or Robot()
    physics = MujocoPlant(robot, params)
    kinematic = KinematicPlant(robot)
    start = ref.pose[:1]
    physics.reset(start)
    kinematic.reset(start)
    first = round(start_after / ref.dt)
    if not 0 <= first < len(ref.t) - 1:
        raise ValueError(f"start_after must be in [0, {ref.duration}) s, got {start_after!r}")
    gaps = []
    for k, (vk, wk) in enumerate(zip(ref.v[:-1], ref.omega[:-1], strict=True)):
        if k == first:
            kinematic.reset(physics.true_pose())
            physics.reset_odometry()
            gaps.append(0.0)
        v, w = np.array([vk]), np.array([wk])
        physics.step(v, w, ref.dt)
        kinematic.step(v, w, ref.dt)
        if k >= first:
            gaps.append(float(np.hypot(*(physics.true_pose() - kinematic.pose())[0, :2])))
    true, odom, kin = physics.true_pose()[0], physics.odometry_pose()[0], kinematic.pose()[0]
    return {
        "final_position_difference_m": gaps[-1],
        "max_position_difference_m": max(gaps),
        "final_heading_difference_rad": float(true[2] - kin[2]),
        "servo_part_m": float(np.hypot(*(odom[:2] - kin[:2]))),
        "ground_part_m": float(np.hypot(*(true[:2] - odom[:2]))),
    }
