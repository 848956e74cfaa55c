"""Print the MuJoCo plant's target numbers (docs/mujoco.md): validation, drift, closed loop, speed.

    .venv/bin/python benchmarks/mujoco_validation.py               # targets (1)-(4), ~15 s
    .venv/bin/python benchmarks/mujoco_validation.py --scenarios   # plus every scenario, ~40 s

Single-threaded: one robot on one core. Timings depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nnpid.config import Config
from nnpid.controllers.registry import controller_names, make_controller
from nnpid.metrics import summarize
from nnpid.plants.base import Plant
from nnpid.plants.kinematic import KinematicPlant
from nnpid.plants.mujoco import (
    PHYSICS_SCENARIOS,
    feedforward_drift,
    make_mujoco_plant,
    validate_against_kinematics,
)
from nnpid.sim import simulate


def closed_loop(name: str, plant: Plant, config: Config) -> tuple[float, float, float, float]:
    """(max δ whole run, max δ lap 2, rms δ lap 2) in mm and the wall time in s of one run."""
    ref = config.reference(config.curve()).laps(2)
    controller = make_controller(name, config)
    start = time.perf_counter()
    run = simulate(controller, plant, ref, robot=config.robot, seed=config.seed)
    wall = time.perf_counter() - start
    whole, last = summarize(run), summarize(run.select(run.lap == 1))
    mm = 1e3
    return (
        whole.max_position_error_m * mm,
        last.max_position_error_m * mm,
        last.rms_position_error_m * mm,
        wall,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", action="store_true", help="closed loop on every scenario")
    args = parser.parse_args()
    config = Config()
    lap = config.reference(config.curve())

    print("## (1) straight 0.3 m/s and turn in place 1 rad/s, 5 s, after 0.5 s")
    for key, value in validate_against_kinematics(config.robot).items():
        print(f"{key:40s} {value:+.4f}")

    print("\n## (2) feedforward only, paper path, nominal: MuJoCo vs kinematic")
    length = float(np.sum(lap.v[:-1]) * lap.dt)
    print(f"one lap: {lap.duration:.1f} s, {length:.2f} m")
    for label, ref, after in (
        ("1 lap", lap, 0.0),
        ("1 lap, from t = 1 s", lap, 1.0),
        ("2 laps", lap.laps(2), 0.0),
    ):
        out = feedforward_drift(ref, config.robot, start_after=after)
        print(f"{label:20s} " + ", ".join(f"{k} {v:.4f}" for k, v in out.items()))

    print("\n## (3) closed loop, paper path, 2 laps: max δ (whole run / lap 2), rms δ lap 2, mm")
    print("| controller | kinematic | MuJoCo nominal |")
    print("|---|---|---|")
    for name in controller_names():
        kin = closed_loop(name, KinematicPlant(config.robot), config)
        mj = closed_loop(name, make_mujoco_plant("nominal", config.robot), config)
        cells = [f"{a:.2f} / {b:.2f} / {c:.2f}" for a, b, c, _ in (kin, mj)]
        print(f"| {name} | {cells[0]} | {cells[1]} |")

    if args.scenarios:
        print("\n## closed loop on every scenario: max δ whole run / lap 2, mm")
        print("| controller | " + " | ".join(PHYSICS_SCENARIOS) + " |")
        print("|---" * (len(PHYSICS_SCENARIOS) + 1) + "|")
        for name in controller_names():
            cells = []
            for scenario in PHYSICS_SCENARIOS:
                a, b, _, _ = closed_loop(name, make_mujoco_plant(scenario, config.robot), config)
                cells.append(f"{a:.2f} / {b:.2f}")
            print(f"| {name} | " + " | ".join(cells) + " |")

    print("\n## (4) speed, one robot, one core")
    ref = lap.laps(2)
    simulated = ref.duration
    plant = make_mujoco_plant("nominal", config.robot)
    plant.reset(ref.pose[:1])
    start = time.perf_counter()
    for vk, wk in zip(ref.v[:-1], ref.omega[:-1], strict=True):
        plant.step(np.array([vk]), np.array([wk]), ref.dt)
    wall = time.perf_counter() - start
    print(f"plant only (feedforward): {simulated:.1f} s in {wall:.2f} s = {simulated / wall:.0f}x")
    for name in ("pid_tv", "nn_pid"):
        _, _, _, wall = closed_loop(name, make_mujoco_plant("nominal", config.robot), config)
        print(f"closed loop {name}: {simulated:.1f} s in {wall:.2f} s = {simulated / wall:.0f}x")


if __name__ == "__main__":
    main()
