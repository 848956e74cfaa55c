"""The training data set: (network input, teacher output u_m) over excited states.

Each rollout drives M robots around one path on the kinematic plant with one disturbance
(plants/disturbances.py), half of them from a random offset, every other robot with Gaussian
command noise. In the first round the teacher (PID-TV) drives; in each DAgger round the current
network drives (controllers/nn_frozen.py) and the teacher labels every state the network
visits (Ross et al., 2011), so the data covers the states the network itself gets into.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from nnpid.config import Config
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.pid_tv import PidTv
from nnpid.errors import robot_frame_error
from nnpid.learning.model import Model, features
from nnpid.learning.settings import TRAIN_PATH_SEED, TrainSettings
from nnpid.parallel import Tick, run_tasks
from nnpid.plants.disturbances import make_plant
from nnpid.sim import simulate
from nnpid.trajectory.nurbs import interpolate
from nnpid.trajectory.paths import path_points, random_closed
from nnpid.trajectory.reference import Reference

MAX_LABELLED_ERROR = 1.0  # m: states further than this from the path are not labelled


class Labelled:
    """Drives with the teacher or a network and records the teacher's label at every state.

    Telemetry: "x", the raw network input (the teacher's own rate and integral states), and
    "u_m", the teacher's output for it (eq. 12).
    """

    name = "labelled"

    def __init__(self, config: Config, driver: Model | None, noise: tuple[float, float]) -> None:
        self.teacher = PidTv(config.pid_tv)
        self.driver = None if driver is None else NnFrozen(driver)
        self.noise = np.asarray(noise)
        self._telemetry: dict[str, np.ndarray] = {}

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        self.teacher.reset(n_robots)
        if self.driver is not None:
            self.driver.reset(n_robots)
        self.rng = np.random.default_rng(seed)
        self.noisy = (np.arange(n_robots) % 2 == 1)[:, None]

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        e_r = robot_frame_error(ref.pose[k], pose)
        integral = self.teacher.states.integral  # before this step's integration
        u_m = self.teacher.sample(e_r, ref.v[k], ref.omega[k], ref.dt)
        x = features(e_r, self.teacher.states.derivative, integral, ref.v[k], ref.omega[k])
        self._telemetry = {"x": x, "u_m": u_m}
        if self.driver is None:
            v, omega = ref.v[k] - u_m[:, 0], ref.omega[k] - u_m[:, 1]
        else:
            v, omega = self.driver.command(k, pose, ref)
        kick = self.rng.normal(size=(len(pose), 2)) * self.noise * self.noisy
        return v + kick[:, 0], omega + kick[:, 1]

    def telemetry(self) -> dict[str, np.ndarray]:
        return self._telemetry


@dataclass(frozen=True)
class DataSet:
    """Inputs x (N, 11), labels u_m (N, 2) and the trajectory each sample came from (N,)."""

    x: np.ndarray
    u_m: np.ndarray
    group: np.ndarray

    def __len__(self) -> int:
        return len(self.x)

    def join(self, other: DataSet) -> DataSet:
        offset = self.group.max() + 1 if len(self) else 0
        return DataSet(
            np.vstack([self.x, other.x]),
            np.vstack([self.u_m, other.u_m]),
            np.concatenate([self.group, other.group + offset]),
        )


def start_poses(ref: Reference, settings: TrainSettings, rng: np.random.Generator) -> np.ndarray:
    """Start poses (M, 3): the first desired pose, offset for a share of the robots."""
    m = settings.robots
    lateral, along, heading = (
        rng.uniform(-1, 1, size=(3, m)) * np.array(settings.max_offset)[:, None]
    )
    off = np.arange(m) < round(settings.offset_fraction * m)
    x, y, theta = ref.pose[0]
    c, s = np.cos(theta), np.sin(theta)
    pose = np.tile(ref.pose[0], (m, 1))
    pose[:, 0] += np.where(off, c * along - s * lateral, 0.0)
    pose[:, 1] += np.where(off, s * along + c * lateral, 0.0)
    pose[:, 2] += np.where(off, heading, 0.0)
    return pose


def rollouts(
    config: Config, settings: TrainSettings, seed: int, driver: Model | None = None,
    progress: Callable[[str, float, int], None] | None = None, round_: int = 0, jobs: int = 1,
) -> DataSet:  # fmt: skip
    """One round of the data set: every (path, disturbance) rollout, labelled by the teacher.

    The rollouts run over `jobs` worker processes (parallel.py); each is seeded by its own
    child of `seed`, so the data set does not depend on `jobs`. progress: called as rollouts
    finish with (f"rollouts {round_}", done, total).
    """
    extra = [random_closed(TRAIN_PATH_SEED + i) for i in range(settings.random_paths)]
    refs = [_reference(config, settings, points)
            for points in [path_points(p) for p in settings.paths] + extra]  # fmt: skip
    pairs = [(p, d) for p in range(len(refs)) for d in settings.disturbances]
    children = np.random.SeedSequence(seed).spawn(len(pairs))
    tasks = [partial(_rollout, path=p, disturbance=d, seed=child)
             for (p, d), child in zip(pairs, children, strict=True)]  # fmt: skip
    report = None if progress is None else partial(progress, f"rollouts {round_}")
    results = run_tasks(tasks, jobs, report, (config, settings, driver, refs))
    xs, us, groups = [], [], []
    for i, (x, u, robot) in enumerate(results):
        xs.append(x)
        us.append(u)
        groups.append(i * settings.robots + robot)
    return DataSet(np.vstack(xs), np.vstack(us), np.concatenate(groups))


def _reference(config: Config, settings: TrainSettings, points: np.ndarray) -> Reference:
    """The reference of one training path: `laps` laps of a closed one, an open one once."""
    lap = config.reference(interpolate(points, config.path.degree, config.path.parametrization))
    return lap.laps(settings.laps) if lap.closed and settings.laps > 1 else lap


def _rollout(
    shared: tuple[Config, TrainSettings, Model | None, list[Reference]], tick: Tick, *,
    path: int, disturbance: str, seed: np.random.SeedSequence,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """One (path, disturbance) rollout of `robots` robots: the kept inputs, labels and the robot
    (0 … robots - 1) of each sample."""
    config, settings, driver, refs = shared
    ref = refs[path]
    rng = np.random.default_rng(seed)
    run_seed = int(rng.integers(2**62))
    with np.errstate(all="ignore"):
        run = simulate(
            Labelled(config, driver, settings.command_noise),
            make_plant(disturbance, config.robot), ref, robot=config.robot,
            initial_pose=start_poses(ref, settings, rng), n_robots=settings.robots,
            seed=run_seed,
        )  # fmt: skip
    x = run.extra["x"][:, :: settings.stride]
    u = run.extra["u_m"][:, :: settings.stride]
    delta = np.hypot(x[..., 0], x[..., 1])
    keep = np.isfinite(x).all(axis=2) & np.isfinite(u).all(axis=2)
    keep &= delta < MAX_LABELLED_ERROR
    robot = np.broadcast_to(np.arange(settings.robots)[:, None], keep.shape)
    return x[keep], u[keep], robot[keep]
