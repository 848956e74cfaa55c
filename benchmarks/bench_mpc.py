"""What the LTV-MPC costs per robot-step (issue 9 §1), at M = 1, 10 and 100 robots.

    nice -n 19 python benchmarks/bench_mpc.py [--sizes 1 10 100] [--samples 200] [--repeats 2]

On the paper path's first --samples samples, for the nominal kinematic plant (every robot starts
on the path) and the `combined` disturbance (make_plant, seed 0: offset start, noise, lag, ...),
prints the µs per robot-step of `LtvMpc.command` — CPU time of this process (all its threads)
and wall time, best of --repeats — and the mean OSQP iterations per solve, with one thread and
with the default (the available cores; a batch of M robots uses at most M), side by side and
interleaved. Only command() is timed (the plant's step is not). The load average is printed
before and after: the machine is shared, so wall time mostly measures the others' load.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from nnpid.config import Config
from nnpid.controllers.mpc import LtvMpc
from nnpid.parallel import available_cores
from nnpid.plants.disturbances import make_plant
from nnpid.sim import simulate
from nnpid.trajectory.reference import Reference


class _Timed(LtvMpc):
    """LtvMpc with its command() timed (CPU and wall seconds summed over the run)."""

    cpu = 0.0
    wall = 0.0

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        cpu, wall = time.process_time(), time.perf_counter()
        result = super().command(k, pose, ref)
        self.cpu += time.process_time() - cpu
        self.wall += time.perf_counter() - wall
        return result


def measure(config: Config, ref: Reference, plant: str, m: int, repeats: int) -> str:
    """One line: best CPU and wall µs per robot-step with 1 thread and with the default, and
    the mean iterations per solve."""
    counts = sorted({1, min(m, available_cores())})
    cpus: dict[int, list[float]] = {t: [] for t in counts}
    walls: dict[int, list[float]] = {t: [] for t in counts}
    for _ in range(repeats):
        for threads in counts:
            controller = _Timed(config.mpc, threads=threads)
            run = simulate(controller, make_plant(plant, config.robot), ref, robot=config.robot,
                           n_robots=m, seed=0)  # fmt: skip
            cpus[threads].append(controller.cpu / (m * ref.n_samples) * 1e6)
            walls[threads].append(controller.wall / (m * ref.n_samples) * 1e6)
    cells = [f"{t} thread{'s' * (t > 1)}: {min(cpus[t]):6.1f} µs CPU {min(walls[t]):6.1f} wall"
             for t in counts]  # fmt: skip
    iterations = float(np.mean(run.extra["iterations"]))
    return f"  {plant:>8}  M = {m:>3}: {' | '.join(cells)}  ({iterations:.1f} iterations per solve)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100])
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    config = Config()
    ref = config.reference(config.curve()).laps(2)
    first = slice(0, args.samples)
    ref = replace(ref, t=ref.t[first], pose=ref.pose[first], v=ref.v[first],
                  omega=ref.omega[first], kappa=ref.kappa[first], s=ref.s[first],
                  lap=ref.lap[first])  # fmt: skip
    simulate(LtvMpc(config.mpc), make_plant("nominal"), ref)  # imports OSQP: not timed below
    print(f"load average before: {os.getloadavg()}")
    print(f"LTV-MPC command(), paper path, first {ref.n_samples} samples, µs per robot-step")
    for plant in ("nominal", "combined"):
        for m in args.sizes:
            print(measure(config, ref, plant, m, args.repeats), flush=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
