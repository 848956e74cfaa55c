"""Instructions per control step of the exported C controller (issue 10 §1), with callgrind.

    python benchmarks/export_instructions.py [--model model.json | --sizes 11-6-2] [--steps 1000]

Compiles the generated C (gcc -std=c99 -O2) with a small driver that runs `--steps` steps of a
moving error through `nnpid_controller_step` (the frozen network + feedforward + wheel limit)
and `nnpid_teacher_step` (the PID-TV teacher), counts the instructions executed inside each with
valgrind's callgrind (--toggle-collect), and prints them per step, in double and in float.
Without --model, a random network of `--sizes` (default: the default architecture 11-32-32-2;
tanh hidden layers, linear output) is used: the count depends on the architecture, and a
little on the weights (the C's tanh skips its exp where |n| > 20; libm's tanh, used before,
took more or fewer instructions with its argument's size), so a trained model's figure is
measured with --model (docs/deploy.md). One LTV-MPC step is timed in Python (its
OSQP solve is compiled C but its instruction count through the interpreter is not comparable)
and reported as time per step beside the C controller's time per step on this machine.
Needs gcc and valgrind (Debian: apt install valgrind).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from nnpid.config import Config
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.mpc import LtvMpc
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.export.c_source import c_files
from nnpid.learning.model import Model, load_model
from nnpid.robot import Robot

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "nnpid_controller.h"
int main(int argc, char **argv) {
    int steps = argc > 1 ? atoi(argv[1]) : 1000, k;
    nnpid_controller_t a, b;
    double e[3], out[2], sum = 0;
    struct timespec t0, t1;
    nnpid_controller_init(&a);
    nnpid_controller_init(&b);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < steps; k++) {
        e[0] = 0.01 * sin(0.1 * k); e[1] = 0.02 * cos(0.07 * k); e[2] = 0.05 * sin(0.05 * k);
        nnpid_controller_step(&a, e, 0.3, 0.2 * sin(0.01 * k), out);
        sum += out[0] + out[1];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    for (k = 0; k < steps; k++) {
        e[0] = 0.01 * sin(0.1 * k); e[1] = 0.02 * cos(0.07 * k); e[2] = 0.05 * sin(0.05 * k);
        nnpid_teacher_step(&b, e, 0.3, 0.2 * sin(0.01 * k), out);
        sum += out[0] + out[1];
    }
    printf("%.17g %.3f\n", sum,
           ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / steps);
    return 0;
}
"""


def _random_model(sizes: tuple[int, ...]) -> Model:
    rng = np.random.default_rng(0)
    network = Mlp(sizes, ("tanh",) * (len(sizes) - 2) + ("linear",))
    weights, biases = network.init(rng, 1)
    return Model(network, tuple(w[0] for w in weights), tuple(b[0] for b in biases),
                 np.zeros(11), np.ones(11), np.array([0.3, 2.0]), PidTvGains())  # fmt: skip


def _instructions(binary: Path, steps: int, function: str, folder: Path) -> float:
    out = folder / f"callgrind.{function}"
    subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
         f"--toggle-collect={function}", str(binary), str(steps)],
        check=True, capture_output=True,
    )  # fmt: skip
    summary = re.search(r"^summary:\s+(\d+)", out.read_text(), re.MULTILINE)
    assert summary is not None, "callgrind wrote no summary"
    return int(summary.group(1)) / steps


def _c_counts(model: Model, real: str, steps: int, folder: Path) -> tuple[float, float, float]:
    for name, text in c_files(model, 0.1, Robot(max_wheel_speed=6.5), real).items():
        (folder / name).write_text(text)
    (folder / "driver.c").write_text(DRIVER)
    binary = folder / f"driver_{real}"
    subprocess.run(
        ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-D_POSIX_C_SOURCE=199309L",
         "-o", str(binary), str(folder / "driver.c"), str(folder / "nnpid_controller.c"), "-lm"],
        check=True,
    )  # fmt: skip
    nn = _instructions(binary, steps, "nnpid_controller_step", folder)
    teacher = _instructions(binary, steps, "nnpid_teacher_step", folder)
    ns = float(subprocess.run([str(binary), str(100 * steps)], check=True, capture_output=True,
                              text=True).stdout.split()[1])  # fmt: skip
    return nn, teacher, ns


def _mpc_seconds_per_step(steps: int) -> float:
    config = Config()
    ref = config.reference(config.curve(config.points()))
    mpc = LtvMpc(config.mpc)
    mpc.reset(1)
    pose = ref.pose[:1].copy()
    start = time.perf_counter()
    for k in range(min(steps, ref.n_samples)):
        mpc.command(k, pose, ref)
        pose = ref.pose[k : k + 1].copy()
    return (time.perf_counter() - start) / min(steps, ref.n_samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, help="model.json (default: a random network)")
    parser.add_argument("--sizes", default="11-32-32-2", help="the random network's layer sizes")
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    sizes = tuple(int(n) for n in args.sizes.split("-"))
    model = load_model(args.model) if args.model else _random_model(sizes)
    arch = "-".join(map(str, model.network.sizes))
    print(f"| C type | NN-PID step ({arch}) | PID-TV teacher step | NN-PID time/step |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for real in ("double", "float"):
            nn, teacher, ns = _c_counts(model, real, args.steps, Path(tmp))
            counts = f"{nn:,.0f} instructions | {teacher:,.0f} instructions"
            print(f"| {real} | {counts} | {ns:.0f} ns |")
    mpc = _mpc_seconds_per_step(200)
    print(f"\nLTV-MPC (Python + OSQP, one robot): {mpc * 1e6:,.0f} µs per step on this machine")


if __name__ == "__main__":
    main()
