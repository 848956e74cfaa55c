"""How fast the compiled engine is (issue 9 §2), side by side with the numpy oracle.

    nice -n 10 python benchmarks/bench_engine.py [--sizes 1 10 100 1000 10000] [--budget 60]
        [--before OLD_KERNELS.py]

On the paper path (two laps, 1 167 samples) and the ideal kinematic plant, prints
1. NN-PID closed-loop robot-steps/s at each M (engine, telemetry off: what a batch costs),
   for the default `nn_pid` and for `nn_pid_paper` (3-4-4-2); a size whose estimated time
   exceeds --budget seconds is skipped (said so);
2. µs per robot-step through the public `simulate` (M = 1, everything recorded), engine and
   numpy oracle (the Python loop, forced by a subclass the engine does not compile), per
   controller;
3. one robot's two paper laps in the engine (ms);
4. the machine's peak FLOP/s estimate and the share of it each NN-PID figure reaches.
--before FILE (an earlier commit's kernels, `git show REV:src/nnpid/engine/kernels.py > FILE`;
its drivers must take the same arguments) measures that engine beside this one in 1., size by
size, interleaved: both see the same load.
CPU-time figures by default (--clock cpu: the machine is shared, so wall time mostly measures
the others' load), best of a few repeats; the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from earlier import load_module  # benchmarks/earlier.py, beside this script

from nnpid.config import Config
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import Kanayama
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.mpc import LtvMpc
from nnpid.controllers.nn_adaptive import NnAdaptive
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.nn_pid import NnPid, NnPidConfig
from nnpid.controllers.pid_tv import PidTv
from nnpid.controllers.pure_pursuit import RegulatedPurePursuit
from nnpid.engine import loop
from nnpid.learning.model import INPUTS, Model
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import simulate


class _OracleNn(NnPid):
    """The numpy oracle: a subclass runs simulate's Python path."""


class _OraclePid(PidTv):
    pass


class _OracleFf(Feedforward):
    pass


class _OracleKanayama(Kanayama):
    pass


class _OracleRpp(RegulatedPurePursuit):
    pass


class _OracleFrozen(NnFrozen):
    pass


class _OracleAdaptive(NnAdaptive):
    pass


def _model(config: Config) -> Model:
    """A stand-in for a model of `nnpid train`: 11-16-16-2 (the default trains 11-32-32-2)."""
    network = Mlp((len(INPUTS), 16, 16, 2), ("tanh", "tanh", "linear"))
    weights, biases = network.init(np.random.default_rng(0), 1)
    return Model(network=network, weights=tuple(w[0] for w in weights),
                 biases=tuple(b[0] for b in biases), input_offset=np.zeros(len(INPUTS)),
                 input_scale=np.asarray(config.nn_pid.feature_scale),
                 output_scale=np.array([0.3, 2.0]), teacher=config.pid_tv)  # fmt: skip


CLOCK = time.process_time  # CPU seconds of this process (all its threads): --clock wall changes
DRIVERS = (loop.K.advance_serial, loop.K.advance_parallel)  # this version's


def _load(path: str) -> tuple[Any, Any]:
    """The serial and parallel drivers of the kernels module in `path` (--before)."""
    module = load_module(path, "kernels_before")
    return module.advance_serial, module.advance_parallel


def _use(drivers: tuple[Any, Any]) -> None:
    """engine/loop.py runs these drivers from now on."""
    loop.K.advance_serial, loop.K.advance_parallel = drivers


def best(repeats: int, job: Callable[[], object]) -> float:
    times = []
    for _ in range(repeats):
        start = CLOCK()
        job()
        times.append(CLOCK() - start)
    return min(times)


def flops_per_step(config: NnPidConfig) -> int:
    """Floating-point operations of one NN-PID robot-step, counted from the loop's arithmetic:
    per sample a forward pass (2 per weight), a backward pass (2 per weight for ∂W, 2 per
    weight of the layers above the first for the sensitivities), the update (2 per parameter),
    plus ~100 for the teacher, error, plant and the excited labels (activations not counted)."""
    sizes = config.network.sizes
    weights = sum(i * o for i, o in zip(sizes[:-1], sizes[1:], strict=True))
    first = sizes[0] * sizes[1]
    params = config.network.n_parameters()
    samples = 1 + (config.excitation_samples if config.inputs == "model" else 0)
    passes = samples + (config.inputs == "model")  # the anchor N(x₀)
    return passes * (2 * weights + 2 * weights + 2 * (weights - first)) + 2 * params + 100


def peak_flops() -> tuple[float, str]:
    """cores × clock × double-precision FLOPs per cycle (SIMD width × 2 for FMA × 2 FMA ports)."""
    info = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    flags = re.search(r"Flags:\s*(.*)", info)
    names = set(flags.group(1).split()) if flags else set()
    lanes = 8 if "avx512f" in names else 4 if "avx2" in names else 2
    fma = 2 if "fma" in names else 1
    mhz = re.search(r"CPU max MHz:\s*([\d.]+)", info) or re.search(r"@\s*([\d.]+)GHz", info)
    ghz = float(mhz.group(1)) / (1000 if "MHz" in mhz.re.pattern else 1) if mhz else 2.0
    cores = os.cpu_count() or 1
    peak = cores * ghz * 1e9 * lanes * fma * 2
    how = f"{cores} cores × {ghz:.2f} GHz × {lanes} lanes × {fma} (FMA) × 2 ports"
    return peak, how


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100, 1000, 10000])
    parser.add_argument("--budget", type=float, default=60.0)
    parser.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        default="cpu",
        help="cpu: process CPU time (a shared machine's load does not count; "
        "for M >= 256 it is the sum over both cores), wall: elapsed time",
    )
    parser.add_argument("--before", metavar="FILE", help="an earlier kernels.py, measured beside")
    args = parser.parse_args()
    versions = {"this": DRIVERS} | ({"before": _load(args.before)} if args.before else {})
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    print(f"clock: {args.clock}")
    config = Config()
    ref = config.reference(config.curve()).laps(2)
    n = ref.n_samples
    print(f"load average before: {os.getloadavg()}")
    peak, how = peak_flops()
    print(f"peak estimate: {peak:.3g} FLOP/s ({how})")
    for name, nn_config in (("nn_pid", config.nn_pid), ("nn_pid_paper", config.nn_pid_paper)):
        flops = flops_per_step(nn_config)
        print(f"\n{name}: ~{flops} FLOP per robot-step, so at most {peak / flops:.3g} "
              "robot-steps/s at peak")  # fmt: skip
        per_step = None
        for m in args.sizes:
            if per_step is not None and per_step * m * n > args.budget:
                print(f"  M = {m:>6}: skipped (about {per_step * m * n:.0f} s > --budget)")
                continue

            def job(m: int = m, nn_config: NnPidConfig = nn_config) -> None:
                controller = NnPid(nn_config)
                controller.reset(m, seed=0)
                plant = KinematicPlant(config.robot)
                plant.reset(ref.pose[[0] * m], seed=0)
                compiled = loop.compile_controller(controller, m)
                found = loop.compile_plant(plant)
                assert compiled is not None and found is not None
                loop.run(
                    compiled, found, ref.pose, ref.v, ref.omega, ref.dt, ref.s, telemetry=False
                )

            for label, drivers in versions.items():
                _use(drivers)
                job()  # compile or load
                seconds = best(2 if m * n < 2e6 else 1, job)
                per_step = seconds / (m * n) if label == "this" else per_step
                rate = m * n / seconds
                tag = f" [{label}]" if len(versions) > 1 else ""
                share = 100 * rate * flops / peak
                print(f"  M = {m:>6}{tag}: {rate:.3g} robot-steps/s ({share:.1f} % of peak), "
                      f"{seconds * 1e3:.2f} ms")  # fmt: skip
                if m == 1:
                    print(f"  M = 1, two paper laps{tag}: {seconds * 1e3:.3f} ms")
            _use(DRIVERS)
    print("\nµs per robot-step through simulate, M = 1 (engine | numpy oracle)")
    model = _model(config)
    cases = [
        ("feedforward", Feedforward, _OracleFf),
        ("pid_tv", lambda: PidTv(config.pid_tv), lambda: _OraclePid(config.pid_tv)),
        ("kanayama", lambda: Kanayama(config.kanayama),
         lambda: _OracleKanayama(config.kanayama)),
        ("rpp", lambda: RegulatedPurePursuit(config.rpp), lambda: _OracleRpp(config.rpp)),
        ("nn_pid_frozen", lambda: NnFrozen(model), lambda: _OracleFrozen(model)),
        ("nn_pid_paper", lambda: NnPid(config.nn_pid_paper),
         lambda: _OracleNn(config.nn_pid_paper)),
        ("nn_pid", lambda: NnPid(config.nn_pid), lambda: _OracleNn(config.nn_pid)),
        (
            "nn_pid_adaptive",
            lambda: NnAdaptive(config.nn_pid_adaptive),
            lambda: _OracleAdaptive(config.nn_pid_adaptive),
        ),
    ]  # fmt: skip
    for name, fast, slow in cases:
        times = []
        for make, repeats in ((fast, 5), (slow, 1)):
            simulate(make(), KinematicPlant(config.robot), ref, robot=config.robot, seed=0)
            seconds = best(repeats, lambda make=make: simulate(
                make(), KinematicPlant(config.robot), ref, robot=config.robot, seed=0))  # fmt: skip
            times.append(seconds / n * 1e6)
        print(
            f"  {name:>15}: {times[0]:8.2f} µs | {times[1]:8.2f} µs  ({times[1] / times[0]:.0f}×)"
        )
    first = slice(0, 200)
    short = replace(ref, t=ref.t[first], pose=ref.pose[first], v=ref.v[first],
                    omega=ref.omega[first], kappa=ref.kappa[first], s=ref.s[first],
                    lap=ref.lap[first])  # fmt: skip
    print(
        "\nLTV-MPC (the Python path only; one OSQP solve per robot and step, default threads; "
        "benchmarks/bench_mpc.py has more), first 200 samples, µs per robot-step"
    )
    for m in (1, 10):

        def mpc(m: int = m) -> None:
            simulate(LtvMpc(config.mpc), KinematicPlant(config.robot), short, robot=config.robot,
                     n_robots=m, seed=0)  # fmt: skip

        mpc()
        print(f"  M = {m:>3}: {best(1, mpc) / (m * short.n_samples) * 1e6:8.1f} µs")
    print(f"\nload average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
