"""How fast the MuJoCo plant steps a batch of M robots (issue 9 §2), beside the per-robot loop.

    nice -n 19 .venv/bin/python benchmarks/bench_mujoco.py [--sizes 1 10 100] [--steps 50]
        [--before OLD.py]   # e.g. git show 554d902:src/nnpid/plants/mujoco.py > OLD.py

Every robot of a batch of M follows the paper path's feedforward (V_d, Ω_d) open loop from the
path's start for --steps control periods (Δt = 0.1 s: 100 physics steps of 1 ms each), stepped
three ways:

- ``per-robot``: one MjData per robot, its servo targets set and ``mj_step`` called from Python
  robot after robot: the physics of the plant before it stepped its batch in C (the reference);
- ``plant, 1 core``: ``MujocoPlant.step`` with this process held to one core;
- ``plant, N cores``: ``MujocoPlant.step`` on every core this process may use;

then the closed loop (``simulate`` with PID-TV) on the plant with every core, and with --before
the ``MujocoPlant.step`` of that file (the plant module of an earlier commit). Prints robot
control steps per second and the real-time factor (simulated robot-seconds per wall second),
both from wall time, beside the process' CPU time (all threads): the fastest of --repeats runs,
the paths interleaved so that each sees the same load, with the load average before and after.
Wall time is what threads shorten, so on a shared machine the figures move with the others'
load; CPU time is the work done (the same physics on every path).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import replace

import mujoco
import numpy as np
from earlier import load_module  # benchmarks/earlier.py, beside this script

from nnpid.config import Config
from nnpid.controllers.registry import make_controller
from nnpid.plants.mjcf import WHEELS
from nnpid.plants.mujoco import SETTLE_TIME, MujocoPlant
from nnpid.sim import simulate
from nnpid.trajectory.reference import Reference


def per_robot(plant: MujocoPlant, ref: Reference, m: int) -> None:
    """The reference loop: M MjData settled at rest, each stepped from Python in turn."""
    model, robot = plant.model, plant.robot
    servo = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, w) for w in WHEELS]
    rest = mujoco.MjData(model)
    mujoco.mj_step(model, rest, nstep=round(SETTLE_TIME / plant.params.timestep))
    data = [mujoco.MjData(model) for _ in range(m)]
    for d in data:
        mujoco.mj_copyData(d, model, rest)
    n = plant.substeps(ref.dt)
    for v, omega in zip(ref.v[:-1], ref.omega[:-1], strict=True):
        targets = robot.wheel_speeds(*robot.saturate(np.array([v]), np.array([omega])))[0]
        for d in data:
            d.ctrl[servo] = targets
            mujoco.mj_step(model, d, nstep=n)


def earlier_plant(path: str) -> MujocoPlant:
    """The MujocoPlant of the plant module in the file `path` (an earlier commit's)."""
    module = load_module(path, "earlier_mujoco_plant")
    plant: MujocoPlant = module.MujocoPlant(Config().robot)
    return plant


def plant_only(plant: MujocoPlant, ref: Reference, m: int) -> None:
    """MujocoPlant.step for the M robots, reset at the path's start."""
    plant.reset(ref.pose[[0] * m])
    for v, omega in zip(ref.v[:-1], ref.omega[:-1], strict=True):
        plant.step(np.full(m, v), np.full(m, omega), ref.dt)


def closed_loop(plant: MujocoPlant, ref: Reference, m: int) -> None:
    """simulate with PID-TV for the M robots."""
    simulate(make_controller("pid_tv", Config()), plant, ref, n_robots=m, seed=0)


@contextmanager
def one_core() -> Iterator[None]:
    """Hold this process to one of its cores (available_cores() is then 1) for a while."""
    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cores)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, cores)


def timed(single: bool, job: Callable[[], None]) -> tuple[float, float]:
    """(wall, CPU) seconds of one run of job, on one core if `single`."""
    with one_core() if single else nullcontext():
        wall, cpu = time.perf_counter(), time.process_time()
        job()
        return time.perf_counter() - wall, time.process_time() - cpu


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100])
    parser.add_argument("--steps", type=int, default=50, help="control periods per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--before", help="an earlier commit's src/nnpid/plants/mujoco.py")
    args = parser.parse_args()
    config = Config()
    lap = config.reference(config.curve())
    k = args.steps + 1
    ref = replace(lap, t=lap.t[:k], pose=lap.pose[:k], v=lap.v[:k], omega=lap.omega[:k],
                  kappa=lap.kappa[:k], s=lap.s[:k], lap=lap.lap[:k])  # fmt: skip
    plant = MujocoPlant(config.robot)
    before = None if args.before is None else earlier_plant(args.before)
    cores = len(os.sched_getaffinity(0))
    print(f"{args.steps} control periods of {ref.dt} s, {plant.substeps(ref.dt)} physics steps "
          f"each; {cores} cores; best of {args.repeats}")  # fmt: skip
    print(f"load average before: {load()}")
    print(f"{'M':>4} {'path':<16} {'steps/s':>9} {'RTF':>7} {'wall s':>8} {'CPU s':>7}")
    for m in args.sizes:
        cases: list[tuple[str, Callable[[], None], bool]] = [
            ("per-robot", lambda m=m: per_robot(plant, ref, m), False),
            ("plant, 1 core", lambda m=m: plant_only(plant, ref, m), True),
            (f"plant, {cores} cores", lambda m=m: plant_only(plant, ref, m), False),
            (f"closed, {cores} cores", lambda m=m: closed_loop(plant, ref, m), False),
        ]
        if before is not None:
            cases.insert(1, ("plant --before", lambda m=m: plant_only(before, ref, m), False))
        runs: list[list[tuple[float, float]]] = [[] for _ in cases]
        for _ in range(args.repeats):  # interleaved, so that every path sees the same load
            for times, (_, job, single) in zip(runs, cases, strict=True):
                times.append(timed(single, job))
        for times, (name, _, _) in zip(runs, cases, strict=True):
            wall, cpu = min(times)
            steps = m * args.steps
            print(f"{m:>4} {name:<16} {steps / wall:>9.0f} {steps * ref.dt / wall:>6.0f}x "
                  f"{wall:>8.3f} {cpu:>7.3f}")  # fmt: skip
    print(f"load average after: {load()}")


if __name__ == "__main__":
    main()
