"""How fast the engine is: NN-PID robot-steps per second, batched and through `simulate`.

The closed loop measured is the whole one of `nn_pid_paper` (3-4-4-2; reference, PID-TV teacher,
network forward pass and online update, plant step) on the paper scenario's two laps, in the
compiled engine (nnpid.engine) with telemetry off at each M, and one robot through the public
`simulate` (every signal recorded). Wall-clock numbers, so they go to bench.json and docs, never
into a test; measured only with `nnpid bench --throughput`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

from nnpid.config import Config
from nnpid.controllers.nn_pid import NnPid, NnPidConfig
from nnpid.engine import loop
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot
from nnpid.sim import simulate
from nnpid.trajectory.reference import Reference

BATCH_SIZES = (1, 100, 10_000)


def _best(repeats: int, job: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        job()
        best = min(best, time.perf_counter() - start)
    return best


def engine_run(config: NnPidConfig, ref: Reference, robot: Robot, n_robots: int,
               seed: int = 0) -> None:  # fmt: skip
    """One batch of NN-PID on the kinematic plant in the engine, recording no telemetry."""
    controller = NnPid(config)
    controller.reset(n_robots, seed=seed)
    plant = KinematicPlant(robot)
    plant.reset(ref.pose[[0] * n_robots], seed=seed)
    compiled, found = loop.compile_controller(controller, n_robots), loop.compile_plant(plant)
    assert compiled is not None and found is not None  # NnPid on KinematicPlant always is
    loop.run(compiled, found, ref.pose, ref.v, ref.omega, ref.dt, ref.s, telemetry=False)


def measure(config: Config, sizes: tuple[int, ...] = BATCH_SIZES, seed: int = 0
            ) -> dict[str, object]:  # fmt: skip
    """Throughput of the engine at each M, and µs per robot-step of one robot through simulate.

    Each figure is the best of a few repeats (the least disturbed by other work on the machine).
    """
    ref = config.reference(config.curve()).laps(config.laps)
    n = ref.n_samples
    engine_run(config.taught("nn_pid_paper"), ref, config.robot, 1, seed)  # compile or load
    batch: dict[str, float] = {}
    two_laps = 0.0
    for m in sizes:
        seconds = _best(
            5 if m * n < 1_000_000 else 2,
            partial(engine_run, config.taught("nn_pid_paper"), ref, config.robot, m, seed),
        )
        batch[str(m)] = m * n / seconds
        if m == 1:
            two_laps = seconds

    def one() -> None:
        simulate(NnPid(config.taught("nn_pid_paper")), KinematicPlant(config.robot), ref,
                 robot=config.robot, seed=seed)  # fmt: skip

    return {
        "nn_pid_robot_steps_per_s": batch,
        "simulate_one_robot_us_per_step": _best(3, one) / n * 1e6,
        "paper_two_laps_one_robot_s": two_laps,
        "steps_per_run": n,
    }
