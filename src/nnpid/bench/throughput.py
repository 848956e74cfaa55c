"""How fast the engines are: robot-steps per second of NN-PID, batched and per robot.

The closed loop measured is the whole one of `nn_pid_paper`, the 3-4-4-2 network the compiled engine
implements (reference, PID-TV teacher, network forward pass and
online update, plant step) on the paper scenario's two laps. Wall-clock numbers, so they go to
bench.json and docs, never into a test.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

from nnpid.batch import simulate_nn_pid
from nnpid.config import Config
from nnpid.controllers.nn_pid import NnPid
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import simulate

BATCH_SIZES = (1, 100, 10_000)


def _best(repeats: int, job: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        job()
        best = min(best, time.perf_counter() - start)
    return best


def measure(config: Config, sizes: tuple[int, ...] = BATCH_SIZES, loop_robots: int = 5,
            seed: int = 0) -> dict[str, object]:  # fmt: skip
    """Throughput of the compiled batch engine at each M, and of a per-robot Python loop.

    The loop is the straightforward way: one numpy ``simulate`` per robot, robot after robot.
    Each figure is the best of a few repeats (the least disturbed by other work on the machine).
    """
    ref = config.reference(config.curve()).laps(config.laps)
    n = ref.n_samples
    simulate_nn_pid(config.nn_pid_paper, ref, robot=config.robot, n_robots=1, seed=seed)  # compile
    batch: dict[str, float] = {}
    two_laps = 0.0
    for m in sizes:
        repeats = 5 if m * n < 1_000_000 else 2
        job = partial(
            simulate_nn_pid, config.nn_pid_paper, ref, robot=config.robot, n_robots=m, seed=seed
        )
        seconds = _best(repeats, job)
        batch[str(m)] = m * n / seconds
        if m == 1:
            two_laps = seconds

    def loop() -> None:
        for i in range(loop_robots):
            simulate(NnPid(config.nn_pid_paper), KinematicPlant(config.robot), ref,
                     robot=config.robot, seed=seed + i)  # fmt: skip

    per_robot = loop_robots * n / _best(1, loop)
    return {
        "nn_pid_robot_steps_per_s": batch,
        "per_robot_loop_robot_steps_per_s": per_robot,
        "speedup_at_largest_batch": batch[str(max(sizes))] / per_robot,
        "paper_two_laps_one_robot_s": two_laps,
        "steps_per_run": n,
    }
