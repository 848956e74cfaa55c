"""Everything `nnpid reproduce` / `nnpid track` write into their output folder.

The folder itself (a temporary sibling moved into place when complete) is `nnpid.outdir`'s.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from nnpid import paper as published
from nnpid.experiment import (
    DISCRIMINATING_DISTURBANCE,
    DISCRIMINATING_OFFSET,
    SEEDS,
    Evaluation,
    Reproduction,
)
from nnpid.parallel import Task, Tick, run_tasks
from nnpid.report.animation import animate, preferred_suffix
from nnpid.report.comparison import table3_beside_paper
from nnpid.report.document import write_report
from nnpid.report.figures import COSTLIEST_FIRST, FIGURES, write_figure
from nnpid.report.tables import (
    fixed,
    md_table,
    md_text,
    table3_markdown,
    write_table3_csv,
    write_timeseries_csv,
    write_trajectory_csv,
)
from nnpid.robot import Robot

ANIMATION_STRIDE = 4  # samples per frame: 0.4 s of a Δt = 0.1 s run per frame
ANIMATION_FPS = 25  # so the animation plays at 10× real time


def metrics_document(
    repro: Reproduction,
    baseline: Reproduction | None = None,
    provenance: dict[str, Any] | None = None,
    paper: bool = False,
) -> dict[str, Any]:
    """The content of metrics.json (plain floats, insertion-ordered: deterministic).

    baseline: the same experiment on the ideal kinematic plant (when `repro` ran on another, e.g.
    MuJoCo); its metrics are added as "baseline_runs" beside "runs". paper: add the paper's
    published numbers as "paper" (nnpid.paper). provenance: how the result was made
    (provenance.py), added last.
    """
    ref = repro.reference
    document = {
        "plant": repro.plant.label,
        "trajectory": {
            "n_points": ref.n_samples,
            "duration_s": ref.duration,
            "length_m": ref.length,
            "max_speed_mps": float(ref.v.max()),
            "closed": ref.closed,
            "direction_changes": [int(i) for i in ref.direction_changes()],
        },
        "runs": {name: ev.metrics.as_dict() for name, ev in repro.evaluations.items()},
        "nn": _nn(repro.evaluations),
        "discriminating": {
            "offset": {
                "lateral_m": DISCRIMINATING_OFFSET[0],
                "heading_rad": DISCRIMINATING_OFFSET[1],
            },
            "disturbance": DISCRIMINATING_DISTURBANCE,
            "runs": {name: ev.metrics.as_dict() for name, ev in repro.discriminating.items()},
            "nn": _nn(repro.discriminating),
        },
        "spreads": {
            scenario: {
                name: {
                    key: dict(zip(("min", "median", "max"), spread.stats(key), strict=True))
                    for key in spread.values
                }
                for name, spread in spreads.items()
            }
            for scenario, spreads in repro.spreads.items()
        },
        "seeds": list(SEEDS),
    }
    if paper:
        document["paper"] = published.NUMBERS
    if baseline is not None:
        document["baseline_plant"] = baseline.plant.label
        document["baseline_runs"] = {
            n: e.metrics.as_dict() for n, e in baseline.evaluations.items()
        }
    if provenance is not None:
        document["provenance"] = provenance
    return document


def _nn(evaluations: Mapping[str, Evaluation]) -> dict[str, Any]:
    return {name: ev.nn.as_dict() for name, ev in evaluations.items() if ev.nn is not None}


def _no_value_as_null(value: Any) -> Any:
    """`value` with every NaN (a statistic without a value, e.g. a cost that never settles
    over one of the seeds) as None: strict JSON. The runs themselves are finite (Diverged)."""
    if isinstance(value, dict):
        return {k: _no_value_as_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_no_value_as_null(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def write_outputs(
    repro: Reproduction,
    out: Path,
    baseline: Reproduction | None = None,
    jobs: int = 1,
    progress: Callable[[float, int], None] | None = None,
    provenance: dict[str, Any] | None = None,
    config_text: str | None = None,
    paper: bool | None = None,
    animate_robot: Robot | None = None,
    animated: Sequence[str] | None = None,
) -> None:
    """Write metrics.json, CSVs, Table 3, figures and the reports into the folder `out`.

    baseline: the same experiment on another plant, put side by side in metrics.json and the
    report (see :func:`metrics_document`). The figures, run CSVs and animations are drawn and
    written `jobs` at a time in worker processes (the files do not depend on `jobs`);
    progress(done, total) counts them. provenance and config_text (the effective configuration
    as TOML, written as config.toml) say how the result was made (provenance.py). paper: add
    the comparison with the paper (default: when the way-points are Table 2's). animate_robot:
    also write a top-view animation of every run (or of the runs named in `animated`) with this
    robot's footprint, embedded in the report.
    """
    paper = published.is_paper_path(repro.points) if paper is None else paper
    document = metrics_document(repro, baseline, provenance, paper)
    text = json.dumps(_no_value_as_null(document), indent=2, allow_nan=False)
    (out / "metrics.json").write_text(text + "\n")
    write_trajectory_csv(repro.reference, out / "trajectory.csv")
    write_table3_csv(repro, out / "table3.csv")
    table3 = table3_beside_paper(repro) if paper else table3_markdown(repro)
    (out / "table3.md").write_text(table3 + "\n")
    tasks = file_tasks(repro, out, paper)
    animations: dict[str, Path] = {}
    if animate_robot is not None:
        names = [n for n in repro.runs if animated is None or n in animated]
        animations = {name: out / f"animation_{name}{preferred_suffix()}" for name in names}
        tasks += [partial(_animation, p, n, animate_robot) for n, p in animations.items()]
    run_tasks(tasks, jobs, progress, shared=repro)
    figures = {stem: out / f"{stem}.png" for stem in FIGURES}
    notes = plant_comparison(repro, baseline) if baseline is not None else ""
    if config_text is not None:
        (out / "config.toml").write_text(config_text)
    if provenance is not None:
        notes += "\n\n" + provenance_markdown(provenance)
    write_report(repro, figures, out, notes, paper, animations)


def provenance_markdown(block: dict[str, Any]) -> str:
    """The report's provenance section: one line per entry of the block."""
    lines = ["## Provenance", ""]
    for key, value in block.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        lines.append(f"- {key}: `{value}`")
    return "\n".join(lines)


def file_tasks(repro: Reproduction, out: Path, paper: bool = False) -> list[Task[None]]:
    """One task per figure and per run CSV, the costliest (the figures, the costliest of them
    first) first."""
    tasks: list[Task[None]] = [partial(_figure, stem, out, paper) for stem in COSTLIEST_FIRST]
    names = [*repro.runs, *(n for n in repro.evaluations if n.endswith("_online_frozen"))]
    return tasks + [partial(_run_csv, name, out) for name in names]


def _figure(stem: str, out: Path, paper: bool, repro: Reproduction, _: Tick) -> None:
    write_figure(repro, stem, out / f"{stem}.png", paper)


def _run_csv(name: str, out: Path, repro: Reproduction, _: Tick) -> None:
    run = repro.runs[name] if name in repro.runs else repro.evaluations[name].run
    write_timeseries_csv(run, out / f"run_{name}.csv")


def _animation(path: Path, name: str, robot: Robot, repro: Reproduction, _: Tick) -> None:
    animate(repro.runs[name], path, robot=robot, path_xy=repro.reference.pose[:, :2],
            fps=ANIMATION_FPS, stride=ANIMATION_STRIDE)  # fmt: skip


def plant_comparison(repro: Reproduction, baseline: Reproduction) -> str:
    """A section with every evaluation's metrics on both plants, side by side."""
    a, b = baseline.plant.label, repro.plant.label
    columns = (("max δ (mm)", "max_position_error_m"), ("RMS δ (mm)", "rms_position_error_m"),
               (r"max \|e_θ\| (mrad)", "max_heading_error_rad"))  # fmt: skip
    header = ["evaluation", *(f"{label}, {plant}" for label, _ in columns for plant in (a, b))]
    rows = []
    for name, ev in repro.evaluations.items():
        if name in baseline.evaluations:
            ours, ideal = ev.metrics.as_dict(), baseline.evaluations[name].metrics.as_dict()
            rows.append([md_text(name), *(fixed(1e3 * m[key]) for _, key in columns
                                          for m in (ideal, ours))])  # fmt: skip
    lines = [f"## On both plants: {a} and {b}", "", md_table(header, "l" + "r" * 6, rows)]
    if repro.plant.kind == "mujoco":
        lines += [
            "",
            "The physics plant starts the robot from rest and its servos need a few periods to "
            "reach the first commanded speed, so the first lap's maximum falls in the first "
            "second; docs/mujoco.md explains the differences.",
        ]
    return "\n".join(lines)
