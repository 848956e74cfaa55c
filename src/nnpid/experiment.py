"""The paper's experiment (§4-5) as a library call: path, timing, every controller, every lap.

from nnpid.config import Config, PlantConfig
from nnpid.experiment import reproduce
result = reproduce(Config())
result.metrics["nn_pid"].max_position_error_m

Two scenarios are run. "ideal" is the paper's: the robot starts on the path, on the configured
plant (the ideal kinematic one by default). "discriminating" is the same path and robot starting
0.1 m and 0.2 rad off the path, on the kinematic plant with the standard suite's combined
disturbance: a scenario where feedforward alone fails, so it tells controllers apart.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from nnpid.baseline import with_baseline
from nnpid.config import Config, PlantConfig, ReferenceConfig
from nnpid.controllers.base import Controller
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.mlp import flatten, parameter_names
from nnpid.controllers.nn_pid import NnPid, seeded_weights
from nnpid.controllers.registry import make_controller
from nnpid.metrics import Metrics, direction_change_table, settling_time, summarize
from nnpid.parallel import Task, Tick, run_tasks
from nnpid.plants.base import Plant
from nnpid.plants.disturbances import make_plant
from nnpid.sim import Run, check_finite, concat_runs, simulate
from nnpid.trajectory.nurbs import Nurbs
from nnpid.trajectory.reference import Reference

# The discriminating start: (lateral m, heading rad) off the path's first pose.
DISCRIMINATING_OFFSET = (0.1, 0.2)
DISCRIMINATING_DISTURBANCE = "combined"
SEEDS = tuple(range(10))  # the seeds every spread is taken over, counted from config.seed


@dataclass(frozen=True)
class NnStats:
    """What drove the robot, per run of a network (None where there is no such thing).

    teacher_share: ‖u − u_m‖ / ‖u_m‖ of the applied command u against the teacher's u_m for the
        same state (0: the teacher's command was applied), median and max over the steps where
        u_m ≠ 0. prediction_error: ‖u_n − u_m‖ of the network's prediction before its update.
    clipped_fraction: share of steps the supervisor changed the command (None: no supervisor).
    cost_settling_s: time from the start of the whole run after which E stays below the
        threshold (None: it never settles).
    """

    teacher_share_median: float
    teacher_share_max: float
    prediction_error_median: float
    prediction_error_max: float
    clipped_fraction: float | None
    cost_settling_s: float | None

    def as_dict(self) -> dict[str, float | None]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Evaluation:
    """One reported result: a named slice of a run (e.g. the second lap of NN-PID)."""

    name: str
    run: Run
    metrics: Metrics
    table3: np.ndarray  # rows (index, t, e_x mm, e_y mm, δ mm), see metrics.direction_change_table
    nn: NnStats | None = None


@dataclass(frozen=True)
class Spread:
    """Metrics of one evaluation over seeds: name -> one value per seed (SEEDS order)."""

    seeds: tuple[int, ...]
    values: dict[str, np.ndarray]

    def stats(self, key: str) -> tuple[float, float, float]:
        """(min, median, max) of metric `key` over the seeds."""
        v = self.values[key]
        return float(np.min(v)), float(np.median(v)), float(np.max(v))


@dataclass(frozen=True)
class Reproduction:
    """Everything `nnpid reproduce` reports. `runs` hold the full simulations (all laps).

    evaluations: the ideal scenario, one seed; discriminating: the discriminating scenario, one
    seed; spreads[scenario][evaluation]: metrics over SEEDS.
    """

    points: np.ndarray  # the interpolation points (Table 2)
    reference: Reference  # one lap
    runs: dict[str, Run]
    evaluations: dict[str, Evaluation]
    parameter_names: list[str]
    plant: PlantConfig = field(default_factory=PlantConfig)  # the plant the runs were driven on
    wall_s: dict[str, float] = field(default_factory=dict)  # wall time of each controller's runs
    discriminating: dict[str, Evaluation] = field(default_factory=dict)
    spreads: dict[str, dict[str, Spread]] = field(default_factory=dict)
    # a network's parameters before its first update (flatten's order), by run name: the first
    # update's jump, which runs[name].extra["params"] (recorded after each update) does not show
    initial_parameters: dict[str, np.ndarray] = field(default_factory=dict)

    def real_time_factor(self, name: str) -> float:
        """Simulated seconds per wall-clock second of controller `name`'s closed loop."""
        run = self.runs[name]
        factor: float = (run.t[-1] - run.t[0] + self.reference.dt) / self.wall_s[name]
        return factor


def teacher_share(run: Run) -> np.ndarray:
    """‖u − u_m‖ / ‖u_m‖ per step (NaN where u_m = 0) of a network's run."""
    u, u_m = run.extra["u"], run.extra["u_m"]
    norm = np.linalg.norm(u_m, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 0, np.linalg.norm(u - u_m, axis=-1) / norm, np.nan)


def nn_stats(part: Run, whole: Run, cost_threshold: float, supervised: bool) -> NnStats:
    """NnStats of the slice `part` of a network's single-robot run `whole`."""
    share = teacher_share(part)
    error = np.linalg.norm(part.extra["u_n"] - part.extra["u_m"], axis=-1)
    finite = share[np.isfinite(share)]
    return NnStats(
        teacher_share_median=float(np.median(finite)) if len(finite) else float("nan"),
        teacher_share_max=float(np.max(finite)) if len(finite) else float("nan"),
        prediction_error_median=float(np.median(error)),
        prediction_error_max=float(np.max(error)),
        clipped_fraction=float(np.mean(part.extra["clipped"])) if supervised else None,
        cost_settling_s=settling_time(whole.t - whole.t[0], whole.extra["cost"], cost_threshold),
    )


def evaluate(name: str, run: Run, changes: np.ndarray, nn: NnStats | None = None) -> Evaluation:
    """Metrics and Table 3 of `run`, already sliced to what is reported.

    `changes` are the direction-change sample indices counted from the start of `run`.
    """
    table3 = direction_change_table(run, changes[changes < len(run.t)])
    return Evaluation(name=name, run=run, metrics=summarize(run), table3=table3, nn=nn)


Progress = Callable[[str, float, int], None]


# The controllers of the paper's experiment (with the trivial baseline); every controller is in
# controllers/registry.py.
CONTROLLERS = ("feedforward", "pid_tv", "kanayama", "nn_pid", "nn_pid_paper")
# Controllers too slow to run SEEDS robots at once in the discriminating scenario (one run each).
SINGLE_CONTROLLERS = ("mpc",)
PAPER_REFERENCE = "nn_pid_paper"  # the controller run on the paper's literal feedforward


def controller_config(name: str, config: Config) -> Config:
    """The config `name` runs with: nn_pid_paper on the paper's literal feedforward (eqs. 13-15)."""
    if name == PAPER_REFERENCE or name == "feedforward_paper":
        return replace(config, reference_config=ReferenceConfig(feedforward="paper"))
    return config


@dataclass(frozen=True)
class _Scenario:
    """How to build a fresh plant (an initial offset is one of its disturbance layers)."""

    make_plant: Callable[[], Plant]


def _discriminating(config: Config) -> _Scenario:
    return _Scenario(
        partial(make_plant, DISCRIMINATING_DISTURBANCE, config.robot, DISCRIMINATING_OFFSET)
    )


def run_experiment(
    config: Config,
    controllers: tuple[str, ...] = CONTROLLERS,
    points: np.ndarray | None = None,
    progress: Progress | None = None,
    discriminating: bool = True,
    jobs: int = 1,
) -> Reproduction:
    """Track the configured path with each controller, in the ideal and discriminating scenarios.

    A closed path is driven `config.laps` laps in a row; an open path is driven `config.laps`
    times from its start. Every controller is reported as NAME_first_lap (the first lap; for a
    network, from fresh weights) and NAME (the last lap: the same window for every controller,
    after online training for a network, as in the paper). A network is also reported as
    NAME_online_frozen: one more lap from the start with the weights learned online frozen, no
    teacher and no supervisor: what the network alone has learned (not to be confused with
    nn_pid_frozen, the network of `nnpid train`). Feedforward alone, the trivial baseline, is
    run and reported after `controllers` when they do not name it (with_baseline); with
    nn_pid_paper, "feedforward_paper" (the paper's literal feedforward alone) is reported too.
    Spreads over SEEDS (robot i of a batch has network seed config.seed + i) are run for the
    networks in the ideal scenario and for every controller but SINGLE_CONTROLLERS in the
    discriminating one, whose single-seed evaluations are robot 0 of those batches.
    A run whose poses or commands become non-finite raises Diverged: it has failed.
    Every run and batch is a task of its own, run `jobs` at a time in worker processes
    (parallel.py); the results are the same for any `jobs`. progress(label, done, total) is told
    how many of the `total` tasks are done (a float: running tasks count by their fraction).
    """
    pts = config.points() if points is None else points
    for name in controllers:
        make_controller(name, config)  # unknown names fail before any work is done
    names = _reported(controllers)
    curve = config.curve(pts)
    lap, laps = _laps(config, curve, names)
    changes = lap.direction_changes()
    tasks: list[Task[_Outcome]] = []
    costs: list[float] = []

    def add(run: Callable[..., _Outcome], name: str, scenario: _Scenario, **kw: bool) -> None:
        tasks.append(partial(_timed, partial(run, name, config, laps[name], scenario, **kw)))
        costs.append(_cost(name, config, laps[name], len(SEEDS) if run is _spread else 1))

    ideal = _Scenario(config.make_plant)
    for name in names:
        add(_episode, name, ideal)
    # spreads run 10 robots at once: on the kinematic plants only (MuJoCo would take minutes)
    networks = [name for name in names if isinstance(_controller(name, config), NnPid)]
    spread_names = networks if config.plant.kind == "kinematic" else []
    for name in spread_names:
        add(_spread, name, ideal)
    hard_names = [name for name in names if name != "feedforward_paper"] if discriminating else []
    scenario = _discriminating(config)
    for name in hard_names:
        add(_episode if name in SINGLE_CONTROLLERS else _spread, name, scenario, frozen=False)
    tick = None if progress is None else partial(progress, "simulating")
    results = iter(_costliest_first(tasks, costs, jobs, tick))
    runs: dict[str, Run] = {}
    evaluations: dict[str, Evaluation] = {}
    wall_s: dict[str, float] = {}
    initial: dict[str, np.ndarray] = {}
    for name, outcome in zip(names, results, strict=False):
        assert outcome.run is not None  # an episode's
        runs[name], wall_s[name] = outcome.run, outcome.seconds
        evaluations |= outcome.evaluations(changes)
        if outcome.initial_parameters is not None:
            initial[name] = outcome.initial_parameters
    spreads: dict[str, dict[str, Spread]] = {}
    if spread_names:
        spreads["ideal"] = {k: v for _ in spread_names for k, v in next(results).spreads.items()}
    hard: dict[str, Evaluation] = {}
    if discriminating:
        spreads["discriminating"] = {}
        for outcome in results:
            spreads["discriminating"] |= outcome.spreads
            hard |= outcome.evaluations(changes)
    nn = make_controller("nn_pid", config)
    params = parameter_names(nn.network.sizes if isinstance(nn, NnPid) else ())
    return Reproduction(
        pts, lap, runs, evaluations, params, config.plant, wall_s, hard, spreads, initial
    )


PYTHON_PATH_COST = 100  # a robot-step on simulate's Python path, in compiled robot-steps


def _cost(name: str, config: Config, lap: Reference, robots: int) -> float:
    """A task's estimated work: its robot-steps, those of simulate's Python path weighted."""
    from nnpid.engine.loop import compiles  # numba: only once there is work

    own = controller_config(name, config)
    fast = config.plant.kind == "kinematic" and compiles(_controller(name, own))
    return robots * lap.n_samples * own.laps * (1 if fast else PYTHON_PATH_COST)


def _costliest_first(
    tasks: list[Task[_Outcome]],
    costs: list[float],
    jobs: int,
    progress: Callable[[float, int], None] | None,
) -> list[_Outcome]:
    """run_tasks' results in the order of `tasks`; in worker processes, the costliest are
    submitted first, so that the workers finish together rather than one of them on a long
    task the others wait for (the results do not depend on the order)."""
    if jobs <= 1:
        return run_tasks(tasks, jobs, progress)
    order = sorted(range(len(tasks)), key=lambda i: -costs[i])
    done = run_tasks([tasks[i] for i in order], jobs, progress)
    results = list(done)
    for i, outcome in zip(order, done, strict=True):
        results[i] = outcome
    return results


def _laps(config: Config, curve: Nurbs, names: list[str]) -> tuple[Reference, dict[str, Reference]]:
    """The configured lap of `curve`, and each controller's on its own [reference]
    (controller_config): each distinct one sampled once (a tenth of a second each; once per
    task, reproduce's 19 tasks spent 2 s of CPU on it)."""
    sampled = {config.reference_config: config.reference(curve)}
    laps = {}
    for name in names:
        own = controller_config(name, config)
        if own.reference_config not in sampled:
            sampled[own.reference_config] = own.reference(curve)
        laps[name] = sampled[own.reference_config]
    return sampled[config.reference_config], laps


def _reported(controllers: tuple[str, ...]) -> list[str]:
    """The controllers run: `controllers` with the baseline (with_baseline), and
    feedforward_paper after feedforward when nn_pid_paper runs."""
    names = list(with_baseline(controllers))
    if PAPER_REFERENCE in names and "feedforward" in names:
        names.insert(names.index("feedforward") + 1, "feedforward_paper")
    return names


def robot_laps(config: Config, controllers: tuple[str, ...], discriminating: bool = True) -> int:
    """How many robot-laps run_experiment simulates (an open path's pass counts as a lap): its
    work in robot-steps is this times a lap's samples (the work budget, budget.py)."""
    laps, total = config.laps, 0
    for name in _reported(controllers):
        network = isinstance(_controller(name, config), NnPid)
        total += laps + network  # the episode, and a network's lap with its weights frozen
        if network and config.plant.kind == "kinematic":
            total += len(SEEDS) * laps  # the ideal spread
        if discriminating and name != "feedforward_paper":
            total += laps if name in SINGLE_CONTROLLERS else len(SEEDS) * laps
    return total


Parts = list[tuple[str, tuple[Run, NnStats | None]]]
TICK_EVERY = 50  # control steps between a task's progress reports


@dataclass(frozen=True)
class _Outcome:
    """One task of run_experiment: its reported slices with their NN statistics, the whole run
    of an episode, the spreads of a batch, and its wall-clock time."""

    parts: Parts
    run: Run | None = None
    spreads: dict[str, Spread] = field(default_factory=dict)
    seconds: float = 0.0
    initial_parameters: np.ndarray | None = None  # a network's, before its first update

    def evaluations(self, changes: np.ndarray) -> dict[str, Evaluation]:
        return {label: evaluate(label, part, changes, nn) for label, (part, nn) in self.parts}


def _timed(task: Callable[[Tick], _Outcome], _: None, tick: Tick) -> _Outcome:
    start = time.perf_counter()
    outcome = task(tick)
    return replace(outcome, seconds=time.perf_counter() - start)


def _steps(tick: Tick, offset: int, total: int) -> Callable[[int], None]:
    """A simulation's step callback reporting (offset + k + 1) / total of a task to `tick`."""

    def step(k: int) -> None:
        if k % TICK_EVERY == 0:
            tick((offset + k + 1) / total)

    return step


def _controller(name: str, config: Config, n_robots: int = 1) -> Controller:
    base = "feedforward" if name == "feedforward_paper" else name
    controller = make_controller(base, config)
    if isinstance(controller, NnPid) and controller.initial is None and n_robots > 1:
        seeds = [config.seed + s for s in SEEDS[:n_robots]]
        initial = seeded_weights(controller.network, seeds, controller.config.init)
        controller = NnPid(controller.config, controller.name, initial=initial)
    if isinstance(controller, Feedforward):
        controller.name = name
    return controller


def _episode(
    name: str,
    config: Config,
    lap: Reference,
    scenario: _Scenario,
    tick: Tick,
    frozen: bool = True,
) -> _Outcome:
    """One controller's run over every lap of `lap` (its own, _laps), and its reported slices
    with their NN statistics (and, with `frozen`, a network's lap with its learned weights
    frozen)."""
    own = controller_config(name, config)
    controller = _controller(name, own)
    initial = None
    if isinstance(controller, NnPid):  # the weights simulate's reset gives it (same seed)
        controller.reset(1, seed=own.seed)
        initial = flatten(controller.weights_, controller.biases_)[0]
    total = lap.n_samples * (own.laps + (frozen and isinstance(controller, NnPid)))
    steps = partial(_steps, tick, total=total)
    run = check_finite(_simulate(controller, own, lap, scenario, steps))
    first, last = run.select(run.lap == 0), run.select(run.lap == own.laps - 1)
    if not isinstance(controller, NnPid):
        return _Outcome([(f"{name}_first_lap", (first, None)), (name, (last, None))], run)
    supervised = controller.config.trust_region is not None and controller.config.mode == "online"
    threshold = own.cost_threshold
    parts: Parts = [
        (f"{name}_first_lap", (first, nn_stats(first, run, threshold, supervised))),
        (name, (last, nn_stats(last, run, threshold, supervised))),
    ]
    if frozen:
        alone = controller.with_config(mode="frozen", trust_region=None)
        frozen_run = check_finite(simulate(
            alone, scenario.make_plant(), lap, robot=own.robot, seed=own.seed, keep_learned=True,
            name=f"{name}_online_frozen", progress=_steps(tick, own.laps * lap.n_samples, total),
        ))  # fmt: skip
        parts.append(
            (
                f"{name}_online_frozen",
                (frozen_run, nn_stats(frozen_run, frozen_run, threshold, False)),
            )
        )
    return _Outcome(parts, run, initial_parameters=initial)


def _spread(
    name: str,
    config: Config,
    lap: Reference,
    scenario: _Scenario,
    tick: Tick,
    frozen: bool = False,
) -> _Outcome:
    """NAME_first_lap and NAME over SEEDS as one batch on `lap`: robot 0's slices (with their
    NN statistics) and every metric's spread. (`frozen` is _episode's; a spread has no frozen
    lap.)"""
    own = controller_config(name, config)
    ref = lap.laps(own.laps) if lap.closed else lap
    controller = _controller(name, own, len(SEEDS))
    batch = simulate(controller, scenario.make_plant(), ref, robot=own.robot,
                     n_robots=len(SEEDS), seed=own.seed,
                     progress=_steps(tick, 0, ref.n_samples))  # fmt: skip
    labels = ((f"{name}_first_lap", 0), (name, own.laps - 1 if lap.closed else 0))
    values: dict[str, dict[str, list[float]]] = {label: {} for label, _ in labels}
    network = isinstance(controller, NnPid)
    supervised = isinstance(controller, NnPid) and controller.config.trust_region is not None
    parts: Parts = []
    for i in range(len(SEEDS)):
        whole = batch.robot(i)
        for label, lap_index in labels:
            part = whole.select(whole.lap == lap_index, name=label)
            stats = nn_stats(part, whole, own.cost_threshold, supervised) if network else None
            if i == 0:
                parts.append((label, (part, stats)))
            row = summarize(part).as_dict()
            if stats is not None:
                row |= {k: float("nan") if v is None else v for k, v in stats.as_dict().items()}
            for key, value in row.items():
                values[label].setdefault(key, []).append(float(value))
    seeds = tuple(own.seed + s for s in SEEDS)
    spreads = {
        label: Spread(seeds, {k: np.array(v) for k, v in per.items()})
        for label, per in values.items()
    }
    return _Outcome(parts, spreads=spreads)


def _simulate(
    controller: Controller,
    config: Config,
    lap: Reference,
    scenario: _Scenario,
    steps: Callable[[int], Callable[[int], None]],
) -> Run:
    """All laps in one closed loop; each pass of an open path is a new episode from its start
    (a network keeps what it has learned). steps(offset) is the step callback of a simulation
    starting `offset` steps into the task."""
    plant = scenario.make_plant()
    if lap.closed:
        ref = lap.laps(config.laps)
        return simulate(
            controller, plant, ref, robot=config.robot, seed=config.seed, progress=steps(0)
        )
    passes = []
    for i in range(config.laps):
        run = simulate(
            controller, plant, lap, robot=config.robot, seed=config.seed, keep_learned=i > 0,
            progress=steps(i * lap.n_samples),
        )  # fmt: skip
        passes.append(replace(run, t=run.t + i * (lap.duration + lap.dt), lap=run.lap + i))
    return concat_runs(passes)
