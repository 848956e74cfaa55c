"""The closed loop at the control period, with zero-order hold, recording every signal -> Run.

The loop is vectorised over M robots in lock-step; a single robot is the M = 1 case.
At each sample k the controller sees the plant's (measured) pose and the reference sample k and
returns (V_k, Ω_k), which the plant holds for Δt. The Run records the true pose, so errors are
scored without measurement noise. Arrays of a :class:`Run` have one row per sample.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nnpid.controllers.base import Controller
from nnpid.errors import global_error, to_robot_frame
from nnpid.plants.base import Plant, failures_of, robot_of, true_pose_source
from nnpid.robot import Robot
from nnpid.trajectory.reference import Reference

if TYPE_CHECKING:
    import pandas


@dataclass(frozen=True)
class Run:
    """Every recorded signal of one simulation. Leading axes: (M, K) for a batch, (K,) for one.

    pose, pose_d: actual and desired (x, y, θ); e, e_r: error in the global (eq. 3) and robot
    (eq. 4) frames; v, omega: commanded; v_d, omega_d: feedforward; wheel_d: wheel speeds of the
    feedforward; wheel: realised wheel speeds; extra: controller telemetry (NN cost, weights, ...);
    failures: the robots the plant stopped (index in the batch -> why; plants/base.py), their
    poses NaN from then on.
    """

    name: str
    t: np.ndarray
    lap: np.ndarray
    pose: np.ndarray
    pose_d: np.ndarray
    e: np.ndarray
    e_r: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    v_d: np.ndarray
    omega_d: np.ndarray
    wheel: np.ndarray
    wheel_d: np.ndarray
    kappa: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    failures: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Every array has K = len(t) samples, with (M,) in front of the per-robot ones (pose,
        e, e_r, v, omega, wheel, extra) for a batch, and failures names robots of the run:
        ValueError naming the first field that has not."""
        k = len(self.t)
        lead = np.shape(self.pose)[:-2]
        expected = {"t": (k,), "lap": (k,), "pose_d": (k, 3), "v_d": (k,), "omega_d": (k,),
                    "wheel_d": (k, 2), "kappa": (k,), "pose": (*lead, k, 3), "e": (*lead, k, 3),
                    "e_r": (*lead, k, 3), "v": (*lead, k), "omega": (*lead, k),
                    "wheel": (*lead, k, 2)}  # fmt: skip
        if np.ndim(self.t) != 1 or len(lead) > 1:
            raise ValueError(
                f"Run {self.name!r}: t must have shape (K,) and pose (K, 3) or (M, K, 3), got "
                f"{np.shape(self.t)} and {np.shape(self.pose)}"
            )
        for name, shape in expected.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"Run {self.name!r}: {name} has shape {got}, expected {shape}")
        for key, value in self.extra.items():
            got = np.shape(value)
            if got[: len(lead) + 1] != (*lead, k):
                raise ValueError(
                    f"Run {self.name!r}: extra[{key!r}] has shape {got}, expected "
                    f"{(*lead, k)} in front"
                )
        robots = range(lead[0] if lead else 1)
        for i in self.failures:
            if i not in robots:
                raise ValueError(f"Run {self.name!r}: failures names robot {i!r}, not one of "
                                 f"the run's {len(robots)}")  # fmt: skip

    @property
    def n_robots(self) -> int:
        return 1 if self.pose.ndim == 2 else self.pose.shape[0]

    def robot(self, i: int) -> Run:
        """The single-robot Run of robot i of a batch."""
        if self.pose.ndim == 2:
            if i != 0:
                raise IndexError(f"a single-robot run has no robot {i}")
            return self
        per_robot = {"pose", "e", "e_r", "v", "omega", "wheel"}
        changes: dict[str, object] = {n: getattr(self, n)[i] for n in per_robot}
        changes["extra"] = {k: v[i] for k, v in self.extra.items()}
        changes["failures"] = {0: self.failures[i]} if i in self.failures else {}
        return replace(self, **changes)  # type: ignore[arg-type]

    def select(self, mask: np.ndarray, name: str | None = None) -> Run:
        """The samples where `mask` (over K) is true, e.g. ``run.select(run.lap == 1)``."""
        axis_k = self.pose.ndim - 2  # 0 for one robot, 1 for a batch
        changes: dict[str, object] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("t", "lap", "pose_d", "v_d", "omega_d", "wheel_d", "kappa"):
                changes[f.name] = value[mask]
            elif f.name in ("pose", "e", "e_r", "v", "omega", "wheel"):
                changes[f.name] = np.compress(mask, value, axis=axis_k)
        changes["extra"] = {k: np.compress(mask, v, axis=axis_k) for k, v in self.extra.items()}
        changes["name"] = name or self.name
        return replace(self, **changes)  # type: ignore[arg-type]

    def to_csv(self, path: Path) -> Path:
        """Write this single-robot run as `path`: the CSV `nnpid reproduce` and `nnpid track`
        write as run_NAME.csv, by the same writer (report.tables.write_timeseries_csv; the
        columns are docs/outputs.md's). A batch: ValueError (pick one with :meth:`robot`)."""
        from nnpid.report.tables import write_timeseries_csv

        return write_timeseries_csv(self, Path(path))

    def to_pandas(self) -> pandas.DataFrame:
        """This single-robot run as a pandas DataFrame, one row per sample, with the columns of
        :meth:`to_csv` (unrounded but for t_s). pandas is not a dependency of nnpid: ImportError
        saying how to install it when it is missing."""
        try:
            import pandas
        except ImportError:
            raise ImportError("Run.to_pandas needs pandas: pip install pandas") from None
        from nnpid.report.tables import timeseries_columns

        return pandas.DataFrame(dict(timeseries_columns(self)))


class Diverged(RuntimeError):
    """A run's poses or commands became non-finite (e.g. a network whose training diverged)."""


def check_finite(run: Run) -> Run:
    """`run` itself if every pose and command is finite; else Diverged, naming the first time."""
    finite = np.isfinite(run.pose).all(axis=-1) & np.isfinite(run.v) & np.isfinite(run.omega)
    bad = np.flatnonzero(~finite.reshape(-1, len(run.t)).all(axis=0))
    if len(bad):
        raise Diverged(
            f"{run.name}: non-finite pose or command from t = {run.t[bad[0]]:.1f} s "
            "(the controller diverged)"
        )
    return run


Progress = Callable[[int], None]


def simulate(
    controller: Controller,
    plant: Plant,
    ref: Reference,
    *,
    robot: Robot | None = None,
    initial_pose: np.ndarray | None = None,
    n_robots: int = 1,
    seed: int | None = None,
    keep_learned: bool = False,
    name: str | None = None,
    progress: Progress | None = None,
    telemetry: bool = True,
) -> Run:
    """Run the closed loop over every sample of `ref` for `n_robots` robots.

    robot: the robot of eq. (1) for the recorded wheel speeds (wheel_d, and the last sample's
    wheel); default the plant's (plants/base.py robot_of: for a disturbed plant its nominal robot).
    initial_pose: (3,) or (M, 3); default the first desired pose (the robot starts on the path).
    The run is a new episode of the controller (controllers/base.py): reset for n_robots with
    `seed`; keep_learned: a learning controller continues from what it has learned so far.
    telemetry=False lets the compiled path skip the controller's telemetry (Run.extra empty: a
    learning network's weights at every step are 4.6 MB per robot-episode of the paper's path);
    the Python path records it anyway (a solver's failure flags are in it).
    Returns a Run with (K, ...) arrays when n_robots == 1, (M, K, ...) otherwise.
    """
    robot = robot_of(plant) if robot is None else robot
    start = ref.pose[0] if initial_pose is None else np.asarray(initial_pose, dtype=float)
    start = np.broadcast_to(start, (n_robots, 3)).copy()
    controller.reset(n_robots, seed=seed, keep_learned=keep_learned)
    plant.reset(start, seed=seed)
    from nnpid.engine import loop  # numba: imported on the first simulation, not with nnpid

    compiled = loop.compile_controller(controller, n_robots)
    compiled_plant = loop.compile_plant(plant) if compiled is not None else None
    if compiled is not None and compiled_plant is not None:
        # the compiled path: the built-in laws and plants (engine/loop.py says which)
        signals = loop.run(compiled, compiled_plant, ref.pose, ref.v, ref.omega, ref.dt, ref.s,
                           telemetry=telemetry)  # fmt: skip
        pose, cmd, wheel, extra = signals.pose, signals.command, signals.wheel, signals.extra
        if progress is not None:
            for k in range(ref.n_samples):
                progress(k)
    else:
        # the Python path: any other controller or plant, one command() and step() per sample
        pose, cmd, wheel, extra = _python_loop(controller, plant, ref, progress)
    v, omega = cmd[..., 0], cmd[..., 1]
    wheel[:, -1] = robot.wheel_speeds(*robot.saturate(v[:, -1], omega[:, -1]))
    e = global_error(ref.pose[None], pose)
    run = Run(
        name=name or controller.name,
        t=ref.t,
        lap=ref.lap,
        pose=pose,
        pose_d=ref.pose,
        e=e,
        e_r=to_robot_frame(e, pose[..., 2]),
        v=v,
        omega=omega,
        v_d=ref.v,
        omega_d=ref.omega,
        wheel=wheel,
        wheel_d=robot.wheel_speeds(ref.v, ref.omega),
        kappa=ref.kappa,
        extra=extra,
        failures=failures_of(plant),
    )
    return run.robot(0) if n_robots == 1 else run


def _python_loop(
    controller: Controller, plant: Plant, ref: Reference, progress: Progress | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The closed loop in Python, for a reset controller and plant: the true poses (M, K, 3),
    commands (M, K, 2), wheel speeds (M, K, 2) of steps 0 … K − 2, and the telemetry."""
    n = ref.n_samples
    n_robots = len(plant.pose())
    pose = np.empty((n, n_robots, 3))
    cmd = np.empty((n, n_robots, 2))
    wheel = np.zeros((n, n_robots, 2))
    extra: dict[str, list[np.ndarray]] = {}
    true_pose = true_pose_source(plant)
    for k in range(n):
        pose[k] = true_pose()
        v, omega = controller.command(k, plant.pose(), ref)
        cmd[k, :, 0], cmd[k, :, 1] = v, omega
        for key, value in controller.telemetry().items():
            extra.setdefault(key, []).append(np.array(value, copy=True))
        if k < n - 1:
            plant.step(v, omega, ref.dt)
            wheel[k] = plant.wheel_speeds()
        if progress is not None:
            progress(k)
    telemetry = {key: np.swapaxes(np.stack(vals), 0, 1) for key, vals in extra.items()}
    return np.swapaxes(pose, 0, 1), np.swapaxes(cmd, 0, 1), np.swapaxes(wheel, 0, 1), telemetry


def concat_runs(runs: list[Run]) -> Run:
    """Join single-robot runs one after the other (e.g. several passes of an open path)."""
    first = runs[0]
    changes: dict[str, object] = {
        f.name: np.concatenate([getattr(r, f.name) for r in runs])
        for f in fields(first)
        if f.name not in ("name", "extra", "failures")
    }
    changes["extra"] = {k: np.concatenate([r.extra[k] for r in runs]) for k in first.extra}
    changes["failures"] = next(({0: r.failures[0]} for r in runs if r.failures), {})
    return replace(first, **changes)  # type: ignore[arg-type]
