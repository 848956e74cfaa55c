"""Issue 8 §2's targets for the default `nn_pid`, measured over seeds 0–9 (min / median / max).

    python benchmarks/nn_pid_targets.py [--config FILE.toml] [--seeds 10]

For the paper path and the bench's lemniscate, s_curve and tight_turn (the standard suite's two
laps of a closed path, one pass of an open one), robot i of one batch with network seed i:
- on-path start, ideal kinematic plant: first-lap max δ (target ≤ 21.7 mm);
- the discriminating start (0.1 m, 0.2 rad off the path, the suite's `combined` disturbance):
  first-lap max δ against `pid_tv`'s on the same disturbance draws (target ≤ 1.2×);
and, for each, what drove the robot: the teacher share ‖u − u_m‖/‖u_m‖ (median over the lap's
steps; the table gives its median and max over seeds), the share of steps the supervisor
clipped, and the network's prediction error ‖u_n − u_m‖ before each update (median over steps).
Then what lasts: after those online laps the network is frozen (no teacher, no supervisor, no
update) and drives one more lap from the same start on the same disturbance: its max δ over
the lap and over the lap's second half (after the start's transient), beside pid_tv's and
feedforward's first lap over the same windows. Feedforward alone is the trivial baseline.
Prints a markdown report.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from nnpid.config import Config, load_config
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.nn_pid import NnPid, seeded_weights
from nnpid.controllers.pid_tv import PidTv
from nnpid.experiment import DISCRIMINATING_DISTURBANCE, DISCRIMINATING_OFFSET, nn_stats
from nnpid.metrics import position_error
from nnpid.plants.disturbances import make_plant
from nnpid.sim import Run, simulate
from nnpid.trajectory.paths import path_points
from nnpid.trajectory.points import PAPER_POINTS

PATHS = ("paper", "lemniscate", "s_curve", "tight_turn")
LAPS = 2


def _first_lap_max(run: Run, tail: bool = False) -> np.ndarray:
    """(M,) first-lap max δ of a batch run (with `tail`, over the lap's second half only)."""
    lap = run.lap == 0
    if tail:
        lap &= run.t >= run.t[lap][-1] / 2
    return np.nan_to_num(np.max(position_error(run)[:, lap], axis=1), nan=np.inf)


def _three(values: np.ndarray, scale: float = 1.0, spec: str = ".3g") -> str:
    lo, mid, hi = (scale * float(f(values)) for f in (np.min, np.median, np.max))
    return f"{lo:{spec}} / {mid:{spec}} / {hi:{spec}}"


def measure(config: Config, path: str, n_seeds: int) -> dict[str, np.ndarray]:
    points = PAPER_POINTS if path == "paper" else path_points(path)
    lap = config.reference(config.curve(points))
    ref = lap.laps(LAPS) if lap.closed else lap
    seeds = list(range(n_seeds))
    base = NnPid(config.nn_pid)
    initial = seeded_weights(base.network, seeds, config.nn_pid.init)
    out: dict[str, np.ndarray] = {}
    for scenario in ("on_path", "discriminating"):
        on_path = scenario == "on_path"
        disturbance = "nominal" if on_path else DISCRIMINATING_DISTURBANCE
        offset = None if on_path else DISCRIMINATING_OFFSET
        plant = partial(make_plant, disturbance, config.robot, offset)
        controllers = {
            "nn_pid": NnPid(config.nn_pid, initial=initial),
            "pid_tv": PidTv(config.pid_tv),
            "feedforward": Feedforward(),
        }
        runs = {  # a fresh plant per run: the same draws for every controller (paired)
            name: simulate(
                controller,
                plant(),
                ref,
                robot=config.robot,
                n_robots=n_seeds,
                seed=config.seed,
            )  # fmt: skip
            for name, controller in controllers.items()
        }
        alone = controllers["nn_pid"].with_config(mode="frozen", trust_region=None)
        with np.errstate(all="ignore"):  # a frozen network that diverges is reported, not raised
            runs["frozen"] = simulate(alone, plant(), lap, robot=config.robot, n_robots=n_seeds,
                                      seed=config.seed, keep_learned=True)  # fmt: skip
        for name, run in runs.items():
            out[f"{scenario}/{name}"] = _first_lap_max(run)
            out[f"{scenario}/{name}_tail"] = _first_lap_max(run, tail=True)
        nn = runs["nn_pid"]
        supervised = config.nn_pid.trust_region is not None
        stats = [nn_stats(nn.robot(i).select(nn.lap == 0), nn.robot(i), config.cost_threshold,
                          supervised) for i in range(n_seeds)]  # fmt: skip
        out[f"{scenario}/share"] = np.array([s.teacher_share_median for s in stats])
        out[f"{scenario}/share_max"] = np.array([s.teacher_share_max for s in stats])
        out[f"{scenario}/clipped"] = np.array([s.clipped_fraction or 0.0 for s in stats])
        out[f"{scenario}/error"] = np.array([s.prediction_error_median for s in stats])
    return out


def report(config: Config, n_seeds: int) -> str:
    rows_on, rows_off = [], []
    measured = {path: measure(config, path, n_seeds) for path in PATHS}
    for path, m in measured.items():
        on, off = m["on_path/nn_pid"], m["discriminating/nn_pid"]
        ratio = off / m["discriminating/pid_tv"]
        rows_on.append(
            f"| {path} | {_three(on, 1e3)} | {'yes' if on.max() <= 0.0217 else 'no'} "
            f"| {_three(m['on_path/pid_tv'], 1e3)} | {_three(m['on_path/feedforward'], 1e3)} "
            f"| {_three(m['on_path/share'])} | {_three(m['on_path/clipped'], 100, '.1f')} "
            f"| {_three(m['on_path/error'])} |"
        )
        rows_off.append(
            f"| {path} | {_three(off, 1e3)} | {_three(m['discriminating/pid_tv'], 1e3)} "
            f"| {_three(ratio)} | {'yes' if ratio.max() <= 1.2 else 'no'} "
            f"| {_three(m['discriminating/feedforward'], 1e3)} "
            f"| {_three(m['discriminating/share'])} "
            f"| {_three(m['discriminating/clipped'], 100, '.1f')} "
            f"| {_three(m['discriminating/error'])} |"
        )
    rows_frozen = []
    for path, m in measured.items():
        for scenario, label in (("on_path", "on the path, ideal"),
                                ("discriminating", "0.1 m / 0.2 rad off, combined")):  # fmt: skip
            f, tail = m[f"{scenario}/frozen"], m[f"{scenario}/frozen_tail"]
            rows_frozen.append(
                f"| {path} | {label} | {_three(f, 1e3)} | {_three(tail, 1e3)} "
                f"| {_three(m[f'{scenario}/pid_tv_tail'], 1e3)} "
                f"| {_three(m[f'{scenario}/feedforward_tail'], 1e3)} "
                f"| {'yes' if np.isfinite(f).all() and f.max() < 1.0 else 'no'} |"
            )
    head = ("teacher share (median over steps) | supervisor clipped (%) "
            "| prediction error ‖u_n − u_m‖ (median over steps) |")  # fmt: skip
    lines = [
        f"## First lap of `nn_pid` from fresh weights, seeds 0–{n_seeds - 1} (min / median / max)",
        "",
        "### Starting on the path, ideal kinematic plant (target: max δ ≤ 21.7 mm)",
        "",
        f"| path | max δ (mm) | ≤ 21.7 mm | pid_tv max δ (mm) | feedforward max δ (mm) | {head}",
        "| :--- | ---: | :--- | ---: | ---: | ---: | ---: | ---: |",
        *rows_on,
        "",
        f"### Starting {DISCRIMINATING_OFFSET[0]} m, {DISCRIMINATING_OFFSET[1]} rad off the path, "
        f"`{DISCRIMINATING_DISTURBANCE}` disturbance (target: ≤ 1.2× pid_tv, same draws)",
        "",
        f"| path | max δ (mm) | pid_tv max δ (mm) | ratio | ≤ 1.2× | feedforward max δ (mm) "
        f"| {head}",
        "| :--- | ---: | ---: | ---: | :--- | ---: | ---: | ---: | ---: |",
        *rows_off,
        "",
        "### What lasts: the network frozen after those laps drives one more lap from the same "
        "start (no teacher, no supervisor)",
        "",
        "| path | scenario | frozen max δ (mm) | frozen max δ, 2nd half of the lap (mm) "
        "| pid_tv, 2nd half of lap 1 (mm) | feedforward, 2nd half (mm) | tracks (max δ < 1 m) |",
        "| :--- | :--- | ---: | ---: | ---: | ---: | :--- |",
        *rows_frozen,
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path)
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    config = replace(load_config(args.config), seed=0)
    print(report(config, args.seeds))


if __name__ == "__main__":
    main()
