"""The paper's experiment (§4-5) as a library call: path, timing, every controller, every lap.

from nnpid.config import Config, PlantConfig
from nnpid.experiment import reproduce
result = reproduce(Config())
result.metrics["nn_pid"].max_position_error_m
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np

from nnpid.config import Config, PlantConfig
from nnpid.controllers.base import Controller
from nnpid.controllers.kanayama import Kanayama
from nnpid.controllers.mlp import parameter_names
from nnpid.controllers.mpc import LtvMpc
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.nn_pid import NnPid
from nnpid.controllers.pid_tv import PidTv
from nnpid.controllers.pure_pursuit import RegulatedPurePursuit
from nnpid.learning.model import load_model
from nnpid.metrics import Metrics, direction_change_table, settling_time, summarize
from nnpid.sim import Run, concat_runs, simulate
from nnpid.trajectory.reference import Reference

# The paper's published figures (abstract, §5, Table 3), shown beside ours in every report.
PAPER = {
    "n_points": 892,
    "max_position_error_m": 0.0217,
    "max_heading_error_rad": 0.021,
    "max_linear_velocity_error_mps": 0.004,
    "max_angular_velocity_error_radps": 0.0007,
    "wheel_speed_error_radps": 0.07,
}
# Table 3 of the paper: point, e_x, e_y, δ in millimetres.
PAPER_TABLE3 = np.array(
    [
        [1, 0.000, 0.000, 0.000],
        [2, 12.737, 1.657, 12.844],
        [3, 8.318, 20.048, 21.705],
        [4, 1.330, 4.247, 13.963],
        [5, 1.855, 16.706, 16.809],
        [6, 11.184, 4.347, 11.999],
        [7, 6.616, 17.117, 18.351],
        [8, 11.337, 7.216, 13.439],
        [9, 0.203, 19.624, 19.626],
    ]
)


@dataclass(frozen=True)
class Evaluation:
    """One reported result: a named slice of a run (e.g. the second lap of NN-PID)."""

    name: str
    run: Run
    metrics: Metrics
    table3: np.ndarray  # rows (index, t, e_x mm, e_y mm, δ mm), see metrics.direction_change_table
    cost_settling_s: float | None  # when the NN cost E settles (None: not an NN or never)
    supervised_fraction: float | None  # share of steps the hand-over supervisor clipped


@dataclass(frozen=True)
class Reproduction:
    """Everything `nnpid reproduce` reports. `runs` hold the full simulations (all laps)."""

    points: np.ndarray  # the interpolation points (Table 2)
    reference: Reference  # one lap
    runs: dict[str, Run]
    evaluations: dict[str, Evaluation]
    parameter_names: list[str]
    plant: PlantConfig = field(default_factory=PlantConfig)  # the plant the runs were driven on
    wall_s: dict[str, float] = field(default_factory=dict)  # wall time of each controller's runs

    def real_time_factor(self, name: str) -> float:
        """Simulated seconds per wall-clock second of controller `name`'s closed loop."""
        run = self.runs[name]
        return (run.t[-1] - run.t[0] + self.reference.dt) / self.wall_s[name]


def evaluate(name: str, run: Run, changes: np.ndarray, cost_threshold: float) -> Evaluation:
    """Metrics, Table 3 and NN statistics of `run`, already sliced to what is reported.

    `changes` are the direction-change sample indices counted from the start of `run`.
    """
    cost = run.extra.get("cost")
    supervised = run.extra.get("supervised")
    return Evaluation(
        name=name,
        run=run,
        metrics=summarize(run),
        table3=direction_change_table(run, changes[changes < len(run.t)]),
        cost_settling_s=None if cost is None else settling_time(run.t, cost, cost_threshold),
        supervised_fraction=None if supervised is None else float(np.mean(supervised)),
    )


Progress = Callable[[str, int, int], None]


# The controllers of the paper's experiment, and the stronger modern trackers to compare with.
CONTROLLERS = ("pid_tv", "kanayama", "nn_pid", "nn_pid_paper")
BASELINES = ("rpp", "mpc")
ALL_CONTROLLERS = CONTROLLERS + BASELINES
FROZEN = "nn_pid_frozen"  # the network of `nnpid train` driving alone; needs config.model


def make_controller(name: str, config: Config) -> Controller:
    """The controller called `name`, configured from `config`."""
    if name == "pid_tv":
        return PidTv(config.pid_tv)
    if name == "kanayama":
        return Kanayama(config.kanayama)
    if name == "nn_pid":
        return NnPid(config.nn_pid, name="nn_pid")
    if name == "nn_pid_paper":
        return NnPid(config.nn_pid_paper, name="nn_pid_paper")
    if name == FROZEN:
        if config.model is None:
            raise ValueError(f"{FROZEN} needs a trained model (--model FILE from nnpid train)")
        return NnFrozen(load_model(Path(config.model)), name=FROZEN)
    if name == "rpp":
        return RegulatedPurePursuit(config.rpp)
    if name == "mpc":
        return LtvMpc(config.mpc)
    raise ValueError(f"unknown controller {name!r} (one of {', '.join(ALL_CONTROLLERS)})")


def run_experiment(
    config: Config,
    controllers: tuple[str, ...] = CONTROLLERS,
    points: np.ndarray | None = None,
    progress: Progress | None = None,
) -> Reproduction:
    """Track the configured path with each controller on the configured plant (config.plant).

    A closed path is driven `config.laps` laps in a row; an open path is driven `config.laps`
    times from its start. Non-learning controllers are reported over the whole run. A network
    is reported as NAME_first_lap (the first lap, from fresh weights), NAME (the last lap, after
    online training, as in the paper) and NAME_frozen (one more lap from the start with the
    learned weights frozen, no teacher and no supervisor: what the network alone has learned).
    """
    pts = config.points() if points is None else points
    for name in controllers:
        make_controller(name, config)  # unknown names fail before any work is done
    lap = config.reference(config.curve(pts))
    ref = lap.laps(config.laps) if lap.closed else lap
    changes = lap.direction_changes()
    runs: dict[str, Run] = {}
    evaluations: dict[str, Evaluation] = {}
    wall_s: dict[str, float] = {}
    for name in controllers:
        controller = make_controller(name, config)
        total = ref.n_samples * (1 if lap.closed else config.laps)
        tick = None if progress is None else (lambda k, n=name, m=total: progress(n, k, m))
        start = time.perf_counter()
        run = _simulate(controller, config, ref, lap, tick)
        wall_s[name] = time.perf_counter() - start
        runs[name] = run
        if not isinstance(controller, NnPid):
            evaluations[name] = evaluate(name, run, changes, config.cost_threshold)
            continue
        frozen = controller.with_config(mode="frozen", trust_region=None)
        frozen_run = simulate(
            frozen, config.make_plant(), lap, robot=config.robot, seed=config.seed,
            reset=False, name=f"{name}_frozen",
        )  # fmt: skip
        parts = {
            f"{name}_first_lap": run.select(run.lap == 0),
            name: run.select(run.lap == config.laps - 1),
            f"{name}_frozen": frozen_run,
        }
        for label, part in parts.items():
            evaluations[label] = evaluate(label, part, changes, config.cost_threshold)
    names = parameter_names(config.nn_pid.network.sizes)
    return Reproduction(pts, lap, runs, evaluations, names, config.plant, wall_s)


def _simulate(
    controller: Controller,
    config: Config,
    ref: Reference,
    lap: Reference,
    tick: Callable[[int], None] | None,
) -> Run:
    """All laps in one closed loop; an open path restarts the robot (not the learning) each pass."""
    plant = config.make_plant()
    if lap.closed:
        return simulate(controller, plant, ref, robot=config.robot, seed=config.seed, progress=tick)
    passes = []
    for i in range(config.laps):
        if i and isinstance(controller, NnPid):
            controller.restart()
        offset = i * lap.n_samples
        step_tick = None if tick is None else partial(_shifted, tick, offset)
        run = simulate(
            controller, plant, lap, robot=config.robot, seed=config.seed, reset=(i == 0),
            progress=step_tick,
        )  # fmt: skip
        passes.append(replace(run, t=run.t + i * (lap.duration + lap.dt), lap=run.lap + i))
    return concat_runs(passes)


def _shifted(tick: Callable[[int], None], offset: int, k: int) -> None:
    tick(k + offset)
