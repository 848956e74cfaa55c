"""Everything `nnpid reproduce` / `nnpid track` write into their output folder.

The folder itself (a temporary sibling moved into place when complete) is `nnpid.outdir`'s.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from functools import partial
from pathlib import Path
from typing import Any

from nnpid.experiment import (
    DISCRIMINATING_DISTURBANCE,
    DISCRIMINATING_OFFSET,
    PAPER,
    SEEDS,
    Evaluation,
    Reproduction,
)
from nnpid.parallel import Task, Tick, run_tasks
from nnpid.report.figures import FIGURES, write_figure
from nnpid.report.html import write_report
from nnpid.report.tables import (
    table3_markdown,
    write_table3_csv,
    write_timeseries_csv,
    write_trajectory_csv,
)


def metrics_document(
    repro: Reproduction,
    baseline: Reproduction | None = None,
    provenance: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The content of metrics.json (plain floats, insertion-ordered: deterministic).

    baseline: the same experiment on the ideal kinematic plant (when `repro` ran on another, e.g.
    MuJoCo); its metrics are added as "baseline_runs" beside "runs". provenance: how the
    result was made (provenance.py), added last.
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
        "paper": PAPER,
    }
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
) -> None:
    """Write metrics.json, CSVs, Table 3, figures and the reports into the folder `out`.

    baseline: the same experiment on another plant, put side by side in metrics.json and the
    report (see :func:`metrics_document`). The figures and run CSVs are drawn and written `jobs`
    at a time in worker processes (the files do not depend on `jobs`); progress(done, total)
    counts them. provenance and config_text (the effective configuration as TOML, written as
    config.toml) say how the result was made (provenance.py).
    """
    document = metrics_document(repro, baseline, provenance)
    text = json.dumps(_no_value_as_null(document), indent=2, allow_nan=False)
    (out / "metrics.json").write_text(text + "\n")
    write_trajectory_csv(repro.reference, out / "trajectory.csv")
    write_table3_csv(repro, out / "table3.csv")
    (out / "table3.md").write_text(table3_markdown(repro) + "\n")
    run_tasks(file_tasks(repro, out), jobs, progress, shared=repro)
    figures = {stem: out / f"{stem}.png" for stem in FIGURES}
    notes = differences(repro)
    if baseline is not None:
        notes += "\n\n" + plant_comparison(repro, baseline)
    if config_text is not None:
        (out / "config.toml").write_text(config_text)
    if provenance is not None:
        notes += "\n\n" + provenance_markdown(provenance)
    write_report(repro, figures, out, notes)


def provenance_markdown(block: dict[str, Any]) -> str:
    """The report's provenance section: one line per entry of the block."""
    lines = ["## Provenance", ""]
    for key, value in block.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        lines.append(f"- {key}: `{value}`")
    return "\n".join(lines)


def file_tasks(repro: Reproduction, out: Path) -> list[Task[None]]:
    """One task per figure and per run CSV, the costliest (the figures) first."""
    tasks: list[Task[None]] = [partial(_figure, stem, out) for stem in FIGURES]
    names = [*repro.runs, *(n for n in repro.evaluations if n.endswith("_online_frozen"))]
    return tasks + [partial(_run_csv, name, out) for name in names]


def _figure(stem: str, out: Path, repro: Reproduction, _: Tick) -> None:
    write_figure(repro, stem, out / f"{stem}.png")


def _run_csv(name: str, out: Path, repro: Reproduction, _: Tick) -> None:
    run = repro.runs[name] if name in repro.runs else repro.evaluations[name].run
    write_timeseries_csv(run, out / f"run_{name}.csv")


def _mm(value: float) -> str:
    return f"{value * 1e3:.3f} mm"


def _ratio(a: Evaluation, b: Evaluation) -> str:
    return f"{a.metrics.max_position_error_m / b.metrics.max_position_error_m:.2f}"


def differences(repro: Reproduction) -> str:
    """The report's 'where and why we differ from the paper' section, from the measured numbers."""
    ev, ref = repro.evaluations, repro.reference
    lines = [
        "## Where and why nnpid differs from the paper",
        "",
        f"- **Sample count.** One lap has {ref.n_samples} samples ({ref.duration:.1f} s, "
        f"{ref.length:.3f} m) against the paper's {PAPER['n_points']}. We sample the NURBS at "
        "equal parameter steps, one per Δt = 0.1 s, and take the fewest steps for which eq. (13) "
        "keeps V_d <= 0.3 m/s; the paper does not say how its 892 points were placed. 892 points "
        "on this path would mean a mean speed of "
        f"{ref.length / (PAPER['n_points'] * ref.dt):.3f} m/s.",
    ]
    if "feedforward" in ev:
        ff = ev["feedforward"].metrics
        lines.append(
            "- **Feedforward.** By default our (V_d, Ω_d) are consistent with the exact "
            "zero-order-hold step of eq. (2) (docs/reference.md): feedforward alone, no "
            f"feedback, stays within {_mm(ff.max_position_error_m)} of the path on the ideal "
            "plant, so the ideal scenario cannot tell controllers apart."
        )
    if "feedforward_paper" in ev:
        ffp = ev["feedforward_paper"].metrics
        lines.append(
            "- **The paper's literal feedforward** (V_d = chord/Δt, eq. 13; Ω_d = V_d κ, "
            "eqs. 14–15) is not what the exact step needs: alone it drifts to "
            f"{_mm(ffp.max_position_error_m)}, and a robot that tracks the path exactly needs "
            "Ω − Ω_d of up to "
            f"{ffp.max_angular_velocity_error_radps:.2g} rad/s against it. `nn_pid_paper` is "
            "run on it."
        )
    if "pid_tv" in ev:
        lines.append(
            f"- **Sample controller.** Our PID-TV tracks with max δ = "
            f"{_mm(ev['pid_tv'].metrics.max_position_error_m)} on the last lap; [7]'s gains are "
            "not published, so ours are the scheduled law of docs/pid_tv.md."
        )
    for name in ("nn_pid", "nn_pid_paper"):
        if name not in ev:
            continue
        first, trained, frozen = ev[f"{name}_first_lap"], ev[name], ev[f"{name}_online_frozen"]
        line = (
            f"- **{name}.** First lap from fresh weights: max δ = "
            f"{_mm(first.metrics.max_position_error_m)}; last lap: "
            f"{_mm(trained.metrics.max_position_error_m)} (paper: 21.7 mm). With the weights "
            "frozen and no teacher, one more lap gives "
            f"{_mm(frozen.metrics.max_position_error_m)}."
        )
        if "pid_tv" in ev and name == "nn_pid":
            line += (
                " Same-window ratios to `pid_tv`: first lap "
                f"{_ratio(first, ev['pid_tv_first_lap'])}, "
                f"last lap {_ratio(trained, ev['pid_tv'])}."
            )
        if trained.nn is not None:
            line += (
                " The applied command is the network's prediction made before the step's "
                "update; it differs from the teacher's by a median "
                f"{trained.nn.teacher_share_median:.3g} of the teacher's norm on the last lap"
            )
            clipped = trained.nn.clipped_fraction
            line += (
                "."
                if clipped is None
                else f", the supervisor clipping {100 * clipped:.1f} % of its steps."
            )
        lines.append(line)
    spread = repro.spreads.get("ideal", {}).get("nn_pid_paper")
    if spread is not None:
        hi = spread.stats("max_position_error_m")[2]
        lo, mid, top = repro.spreads["ideal"]["nn_pid_paper_first_lap"].stats(
            "max_position_error_m"
        )
        lines.append(
            f"- **The paper's numbers.** Over seeds {SEEDS[0]}–{SEEDS[-1]} the trained lap of "
            f"`nn_pid_paper` reaches max δ ≤ {_mm(hi)} (paper: 21.7 mm); its first lap, from "
            f"fresh weights, {_mm(lo)} to {_mm(top)} (median {_mm(mid)}): "
            "an untrained 3-4-4-2 network fed the unscaled global error drives the robot until "
            "it has learned, and the paper does not say how its network was initialised."
        )
    return "\n".join(lines)


def plant_comparison(repro: Reproduction, baseline: Reproduction) -> str:
    """A section with every evaluation's metrics on both plants, side by side."""
    a, b = baseline.plant.label, repro.plant.label
    lines = [
        f"## On both plants: {a} and {b}",
        "",
        f"| evaluation | max δ (mm), {a} | max δ (mm), {b} | RMS δ (mm), {a} | RMS δ (mm), {b} "
        f"| max \\|e_θ\\| (rad), {a} | max \\|e_θ\\| (rad), {b} |",
        "| :--- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, ev in repro.evaluations.items():
        if name not in baseline.evaluations:
            continue
        m, k = ev.metrics, baseline.evaluations[name].metrics
        lines.append(
            f"| {name} | {k.max_position_error_m * 1e3:.3f} | {m.max_position_error_m * 1e3:.3f} "
            f"| {k.rms_position_error_m * 1e3:.3f} | {m.rms_position_error_m * 1e3:.3f} "
            f"| {k.max_heading_error_rad:.4g} | {m.max_heading_error_rad:.4g} |"
        )
    if repro.plant.kind == "mujoco":
        lines += [
            "",
            "The physics plant starts the robot from rest and its servos need a few periods to "
            "reach the first commanded speed, so the first lap's maximum falls in the first "
            "second; docs/mujoco.md explains the differences.",
        ]
    return "\n".join(lines)
