"""The report of a run as markdown (``report.md``; report/html.py renders it as HTML).

Generic for any path: every caption and sentence is generated from the run (its Δt, its
way-points, its speeds). The paper comparison (report/comparison.py) is one section, added only
when asked for (`reproduce`, or a path equal to Table 2's).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from nnpid.experiment import DISCRIMINATING_DISTURBANCE, DISCRIMINATING_OFFSET, Reproduction
from nnpid.report.comparison import paper_section
from nnpid.report.figures import COMPARED
from nnpid.report.html import write_html
from nnpid.report.tables import (
    MISSING,
    discrimination,
    fixed,
    metrics_markdown,
    primary_name,
    spread_markdown,
    table3_markdown,
)
from nnpid.trajectory.points import RECORDING_POINTS

PAPER_TITLE = (
    "nnpid — reproduction of “Design of neural network-PID controller for trajectory "
    "tracking of differential drive mobile robot”"
)
# stem -> the paper's figure caption (shown with ours in the paper comparison only)
PAPER_CAPTIONS = {
    "fig03_desired_trajectory": "Figure 3. The desired trajectory of DDMR",
    "fig04_cost": "Figure 4. The cost function value",
    "fig05_biases": "Figure 5. Update bias vector b in real-time of NN with: (a) hidden layer 1, "
    "(b) hidden layer 2 and (c) hidden layer 3",
    "fig06_weights_layer3": "Figure 6. Update weight W in real-time of hidden layer 3",
    "fig07a_weights_layer1": "Figure 7a. Update weights W in real-time with: hidden layer 1",
    "fig07b_weights_layer2": "Figure 7b. Update weights W in real-time with: hidden layer 2",
    "fig08_tracking": "Figure 8. The moving trajectory tracking of the DDMR",
    "fig09_errors": "Figure 9. Position and posture error of DDMR",
    "fig10_velocities": "Figure 10. The linear and angular velocities of the DDMR",
    "fig11_velocity_errors": "Figure 11. The errors in linear and angular velocity",
    "fig12_wheel_speeds": "Figure 12. The angular velocities of differential wheels",
}


def title(repro: Reproduction, paper: bool) -> str:
    """The report's title: the paper's for its experiment, else the path's."""
    if paper:
        return PAPER_TITLE
    n, kind = len(repro.points), "closed" if repro.reference.closed else "open"
    return f"nnpid — tracking a {kind} path through {n} way-points"


def _points_text(repro: Reproduction) -> str:
    n = len(repro.points)
    if n > RECORDING_POINTS:
        return f"a NURBS fitted to {n} recorded points"
    return f"a NURBS through the {n} way-points A1–A{n}"


def setup(repro: Reproduction) -> str:
    """What was run: the path, its timing as sampled, the plant and the evaluations."""
    ref = repro.reference
    runs = ", ".join(f"`{n}`" for n in repro.evaluations) or MISSING
    kind = "closed" if ref.closed else "open"
    return (
        f"Path: {_points_text(repro)}, {kind}, {ref.length:.3f} m. One lap has {ref.n_samples} "
        f"samples at Δt = {ref.dt:g} s ({ref.duration:.1f} s); the desired speed V_d reaches "
        f"{float(ref.v.max()):.3f} m/s and |Ω_d| {float(np.abs(ref.omega).max()):.3f} rad/s. "
        f"Plant: {repro.plant.label}. Evaluations: {runs}."
    )


def _ideal_note(repro: Reproduction) -> str:
    note = (
        f"Seed of the networks: one run each, on the {repro.plant.label} plant, the robot "
        "starting on the path. NAME_first_lap is lap 1, NAME the last lap (the same window for "
        "every controller), NAME_online_frozen one more lap of the learned network alone. Teacher "
        "share: ‖u − u_m‖/‖u_m‖ of the applied command against the teacher's for the same state "
        "(0 means the teacher's command was applied); prediction error: ‖u_n − u_m‖ before the "
        "step's update (m/s and rad/s); clipped: steps on which the supervisor changed the "
        "network's command."
    )
    if "feedforward_paper" in repro.evaluations:
        note += (
            " `feedforward_paper` is feedforward alone on the paper's literal (V_d, Ω_d), the "
            "trivial baseline of `nn_pid_paper`."
        )
    return note


def _discriminating(repro: Reproduction) -> list[str]:
    if not repro.discriminating:
        return []
    lateral, heading = DISCRIMINATING_OFFSET
    return [
        "## Discriminating scenario: metrics of every evaluation",
        f"The same path and robot, starting {lateral:g} m and {heading:g} rad off the path, on "
        f"the kinematic plant with the standard suite's `{DISCRIMINATING_DISTURBANCE}` "
        "disturbance (mismatch, slip, wheel dynamics, jitter, latency, odometry noise).",
        metrics_markdown(repro.discriminating),
        discrimination(repro.discriminating),
    ]


def _spreads(repro: Reproduction) -> list[str]:
    out = []
    for scenario, spreads in repro.spreads.items():
        if spreads:
            seeds = next(iter(spreads.values())).seeds
            out += [
                f"## Over seeds {seeds[0]}–{seeds[-1]}: {scenario} scenario",
                "Robot i of one batch has network seed i; the disturbance draws of the batch "
                "come from the first seed. The single-seed rows above are the first robot.",
                spread_markdown(spreads),
            ]
    return out


def _mm(value: float) -> str:
    return f"{fixed(value * 1e3)} mm"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if b > 0 else MISSING


def findings(repro: Reproduction) -> str:
    """What the runs show, from the measured numbers (feedforward, the networks' laps)."""
    ev = repro.evaluations
    lines = []
    if "feedforward" in ev:
        ff = ev["feedforward"].metrics
        lines.append(
            "- **Feedforward.** By default (V_d, Ω_d) are consistent with the exact "
            "zero-order-hold step of eq. (2) (docs/reference.md): feedforward alone, no "
            f"feedback, stays within {_mm(ff.max_position_error_m)} of the path on this plant."
        )
    for name in (n for n in ev if f"{n}_online_frozen" in ev and f"{n}_first_lap" in ev):
        first, trained, frozen = ev[f"{name}_first_lap"], ev[name], ev[f"{name}_online_frozen"]
        line = (
            f"- **{name}.** First lap from fresh weights: max δ = "
            f"{_mm(first.metrics.max_position_error_m)}; last lap: "
            f"{_mm(trained.metrics.max_position_error_m)}. With the weights frozen and no "
            f"teacher, one more lap gives {_mm(frozen.metrics.max_position_error_m)}."
        )
        if "pid_tv" in ev and name == "nn_pid":
            delta = {n: e.metrics.max_position_error_m for n, e in ev.items()}
            line += (
                " Same-window ratios to `pid_tv`: first lap "
                f"{_ratio(delta[f'{name}_first_lap'], delta['pid_tv_first_lap'])}, last lap "
                f"{_ratio(delta[name], delta['pid_tv'])}."
            )
        if trained.nn is not None:
            clipped = trained.nn.clipped_fraction
            line += (
                " The applied command is the network's prediction made before the step's "
                "update; it differs from the teacher's by a median "
                f"{fixed(trained.nn.teacher_share_median)} of the teacher's norm on the last lap"
            )
            if clipped is not None:
                line += f", the supervisor clipping {fixed(100 * clipped, 1)} % of its steps"
            line += "."
        lines.append(line)
    return "\n".join(["## What the runs show", "", *lines]) if lines else ""


# --- figures -------------------------------------------------------------------------------------


def _laps(repro: Reproduction) -> str:
    laps = max((int(r.lap.max()) + 1 for r in repro.runs.values()), default=1)
    return f"{laps} lap{'s' if laps > 1 else ''}" if repro.reference.closed else "every pass"


def captions(repro: Reproduction, paper: bool) -> dict[str, str]:
    """stem -> what our figure shows, from the run."""
    primary = primary_name(repro) or MISSING
    n_marks = len(repro.reference.direction_changes()) + 2
    network = next((n for n in ("nn_pid", "nn_pid_paper") if n in repro.runs), None)
    params = f"of `{network}` over {_laps(repro)}" if network else "(no network run)"
    history = (
        ", from the initial weights (drawn at t = −Δt) on, so the first update shows"
        if network in repro.initial_parameters
        else ""
    )
    delta = MISSING
    if primary in repro.evaluations:
        delta = _mm(repro.evaluations[primary].metrics.max_position_error_m)
    bounds = " with the paper's bounds dash-dotted" if paper else ""
    faint = [n for n in COMPARED if n in repro.evaluations and n != primary]  # as fig09 draws
    return {
        "fig03_desired_trajectory": f"the desired path, {_points_text(repro)}, with its {n_marks} "
        "points of the direction-change table (start, direction changes, end) numbered",
        "fig04_cost": "E = ½‖u_m − u_n‖² (eq. 11) of every network's run over "
        f"{_laps(repro)}, log scale, laps marked",
        "fig05_biases": f"the biases b1, b2, b3 {params}{history}",
        "fig06_weights_layer3": f"every entry of W3 (output layer) {params}{history}",
        "fig07a_weights_layer1": f"every entry of W1 {params}{history}",
        "fig07b_weights_layer2": f"every entry of W2 {params}{history}",
        "fig08_tracking": f"the desired path against every controller's last lap, `{primary}` in "
        "bold, "
        f"with a zoom on its largest position error ({delta})",
        "fig09_errors": f"the position errors e_x, e_y (mm) and the posture error e_θ (rad) of "
        f"`{primary}` over the reported lap"
        + (f", {', '.join(f'`{n}`' for n in faint)} faint" if faint else "")
        + ", direction-change points dashed",
        "fig10_velocities": f"the commanded V, Ω of `{primary}` (dark line) against the "
        "feedforward V_d, Ω_d (wide pale band) over the reported lap",
        "fig11_velocity_errors": f"V − V_d (mm/s) and Ω − Ω_d (mrad/s) of `{primary}` over the "
        "reported lap" + bounds,
        "fig12_wheel_speeds": f"the realised wheel speeds of `{primary}` (dark line) against the "
        "desired ones (wide pale band), with their difference below",
    }


def _relative(path: Path, out_dir: Path) -> str:
    """`path` relative to the report folder, with forward slashes."""
    return Path(os.path.relpath(Path(path).resolve(), Path(out_dir).resolve())).as_posix()


def figures_section(
    repro: Reproduction, figures: Mapping[str, Path], out_dir: Path, paper: bool
) -> str:
    """Each figure as an image (alt: what it shows) followed by its numbered caption."""
    texts = captions(repro, paper)
    blocks = []
    for i, stem in enumerate(figures, 1):
        text = texts.get(stem, stem)
        caption = f"**Figure {i}.** {text[0].upper()}{text[1:]}."
        if paper and stem in PAPER_CAPTIONS:
            caption += f" The paper's: *{PAPER_CAPTIONS[stem]}*."
        blocks.append(f"![{text}]({_relative(figures[stem], out_dir)})\n\n{caption}")
    return "\n\n".join(blocks)


def animations_section(animations: Mapping[str, Path], out_dir: Path) -> str:
    """Each animation embedded like an image, with the run it shows."""
    blocks = [
        f"![top view of the run of {name}]({_relative(path, out_dir)})\n\nThe run of `{name}`, "
        "seen from above."
        for name, path in animations.items()
    ]
    return "\n\n".join(["## Animations", *blocks]) if blocks else ""


def report_markdown(
    repro: Reproduction,
    figures: Mapping[str, Path],
    out_dir: Path,
    notes: str = "",
    paper: bool = False,
    animations: Mapping[str, Path] | None = None,
) -> str:
    """The report as markdown; figures and animations are referenced relative to `out_dir`.

    paper: add the comparison with the paper (report/comparison.py). notes: markdown appended as
    given (e.g. the plant comparison and the provenance, with their own headings).
    """
    sections = [
        f"# {title(repro, paper)}",
        setup(repro),
        "## Ideal scenario: metrics of every evaluation",
        _ideal_note(repro),
        metrics_markdown(repro.evaluations),
        discrimination(repro.evaluations),
        *_discriminating(repro),
        *_spreads(repro),
        "## Position error at the direction changes",
        table3_markdown(repro),
        findings(repro),
        paper_section(repro) if paper else "",
        "## Figures",
        figures_section(repro, figures, out_dir, paper),
        animations_section(animations or {}, out_dir),
        notes.strip(),
    ]
    return "\n\n".join(s for s in sections if s) + "\n"


def write_report(
    repro: Reproduction,
    figures: Mapping[str, Path],
    out_dir: Path,
    notes: str = "",
    paper: bool = False,
    animations: Mapping[str, Path] | None = None,
) -> tuple[Path, Path]:
    """Write ``report.md`` and the self-contained ``report.html`` into `out_dir`; both paths.

    figures: {stem: png path} as written by :func:`nnpid.report.figures.write_figures`;
    animations: {run name: .gif/.mp4 path}. See :func:`report_markdown` for the rest.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    markdown = report_markdown(repro, figures, out_dir, notes, paper, animations)
    files = [*figures.values(), *(animations or {}).values()]
    media = {_relative(path, out_dir): path for path in files}
    md_path = out_dir / "report.md"
    md_path.write_text(markdown, encoding="utf-8")
    return md_path, write_html(markdown, title(repro, paper), media, out_dir / "report.html")
