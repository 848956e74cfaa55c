"""The report's paper comparison: nnpid beside the paper's published numbers (nnpid.paper).

A section that only `reproduce`, or a run on a path equal to Table 2's, adds to the report
(:func:`paper_section`); every number of the paper it shows comes from :mod:`nnpid.paper`, every
number of ours from the run.
"""

from __future__ import annotations

import numpy as np

from nnpid import paper
from nnpid.experiment import SEEDS, Evaluation, Reproduction, Spread
from nnpid.metrics import Metrics
from nnpid.report.tables import MISSING, fixed, md_table, primary_name, table3_cells

# A paper Table 3 row whose δ differs from sqrt(e_x² + e_y²) by more than this (mm) is flagged.
PAPER_DELTA_TOLERANCE_MM = 0.01
# (label, the paper's value, our Metrics field, scale to the label's unit)
HEADLINE = (
    ("max position error δ (mm)", paper.MAX_POSITION_ERROR_M, "max_position_error_m", 1e3),
    (r"max heading error \|e_θ\| (mrad)", paper.MAX_HEADING_ERROR_RAD, "max_heading_error_rad",
     1e3),
    (r"max linear velocity error \|V − V_d\| (mm/s)", paper.MAX_LINEAR_VELOCITY_ERROR_MPS,
     "max_linear_velocity_error_mps", 1e3),
    (r"max angular velocity error \|Ω − Ω_d\| (mrad/s)", paper.MAX_ANGULAR_VELOCITY_ERROR_RADPS,
     "max_angular_velocity_error_radps", 1e3),
    ("wheel speed error (mrad/s)", paper.WHEEL_SPEED_ERROR_RADPS, "max_wheel_speed_error_radps",
     1e3),
)  # fmt: skip


def _headline_rows(ours: Metrics | None, spread: Spread | None, n_samples: int) -> list[list[str]]:
    """Quantity, paper, ours (this seed), min / median / max over the seeds, and whether the
    worst seed is within the paper's bound (by how much it misses)."""
    rows = []
    for label, bound, key, scale in HEADLINE:
        value = MISSING if ours is None else fixed(getattr(ours, key) * scale)
        if spread is None:
            rows.append([label, fixed(bound * scale), value, MISSING, MISSING])
            continue
        lo, mid, hi = (scale * v for v in spread.stats(key))
        within = "yes" if hi <= bound * scale else f"no ({hi / (bound * scale):.2g}× the paper's)"
        stats = f"{fixed(lo)} / {fixed(mid)} / {fixed(hi)}"
        rows.append([label, fixed(bound * scale), value, stats, within])
    rows.append(["reference points (one lap)", str(paper.N_POINTS), str(n_samples), MISSING,
                 MISSING])  # fmt: skip
    return rows


def headline(repro: Reproduction) -> str:
    """The paper's headline numbers beside ours for the primary evaluation."""
    name = primary_name(repro)
    ours = None if name is None else repro.evaluations[name].metrics
    spread = repro.spreads.get("ideal", {}).get(name or "")
    rows = _headline_rows(ours, spread, repro.reference.n_samples)
    n = len(spread.seeds) if spread else 0
    header = ["quantity", "paper", "nnpid (this seed)", f"min / median / max over {n} seeds",
              "worst seed within paper's"]  # fmt: skip
    table = md_table(header, "lrrrl", rows)
    which = "no evaluation" if name is None else f"the last (trained) lap of `{name}`"
    note = (
        f"Ours: maxima over {which}. The paper states δV and δΩ at the direction-change points "
        "and δ, e_θ as overall bounds (§5.2)."
    )
    if name == "nn_pid_paper":
        note += (
            " `nn_pid_paper` is the paper as written: global-frame error e (eq. 3) in, unscaled; "
            "the prediction made before the step's update drives; one eq. (10) step per sample; "
            "no supervisor; the paper's literal feedforward (V_d of eq. 13, Ω_d = V_d κ of eqs. "
            "14–15), against which its velocity errors are measured."
        )
    return table + "\n\n" + note


def _paper_table3_cells(row: np.ndarray) -> list[str]:
    _, ex, ey, delta = row
    flag = " (sic)" if abs(np.hypot(ex, ey) - delta) > PAPER_DELTA_TOLERANCE_MM else ""
    return [fixed(ex), fixed(ey), fixed(delta) + flag]


def _table3_notes(name: str | None, ev: Evaluation | None) -> list[str]:
    ours = "no evaluation" if ev is None else f"{len(ev.table3)} points for `{name}`"
    notes = [
        f"Point counts may differ: the paper lists {len(paper.TABLE3)} points, ours has {ours} "
        "(first sample, every sign change of the path curvature κ, last sample).",
        "The paper's e_x, e_y are magnitudes; ours are signed, e = q_d − q_f (eq. 3).",
    ]
    sic = [
        f"{int(r[0])} (√({r[1]:.3f}² + {r[2]:.3f}²) = {np.hypot(r[1], r[2]):.3f})"
        for r in paper.TABLE3
        if abs(np.hypot(r[1], r[2]) - r[3]) > PAPER_DELTA_TOLERANCE_MM
    ]
    if sic:
        notes.append(
            "(sic): the paper's δ disagrees with its own e_x, e_y at point " + "; ".join(sic)
        )
    return notes


def table3_beside_paper(repro: Reproduction) -> str:
    """Table 3 (paper §5.2): ours for the primary evaluation beside the paper's, row by row."""
    name = primary_name(repro)
    ev = None if name is None else repro.evaluations[name]
    ours = [] if ev is None else [table3_cells(r) for r in ev.table3]
    theirs = [_paper_table3_cells(r) for r in paper.TABLE3]
    n = max(len(ours), len(theirs))
    rows = [
        [str(i + 1)]
        + (theirs[i] if i < len(theirs) else [MISSING] * 3)
        + (ours[i] if i < len(ours) else [MISSING] * 4)
        for i in range(n)
    ]
    header = ["point", "paper e_x (mm)", "paper e_y (mm)", "paper δ (mm)", "ours t (s)",
              "ours e_x (mm)", "ours e_y (mm)", "ours δ (mm)"]  # fmt: skip
    table = md_table(header, "l" + "r" * 7, rows)
    return table + "\n\n" + "\n".join(f"- {note}" for note in _table3_notes(name, ev))


def _mm(value: float) -> str:
    return f"{fixed(value * 1e3)} mm"


def differences(repro: Reproduction) -> str:
    """Where and why nnpid differs from the paper, from the measured numbers."""
    ev, ref = repro.evaluations, repro.reference
    bound = _mm(paper.MAX_POSITION_ERROR_M)
    lines = [
        "### Where and why nnpid differs from the paper",
        "",
        f"- **Sample count.** One lap has {ref.n_samples} samples ({ref.duration:.1f} s, "
        f"{ref.length:.3f} m at Δt = {ref.dt:g} s, V_d up to {float(ref.v.max()):.3f} m/s) "
        f"against the paper's {paper.N_POINTS} (Δt = {paper.DT_S:g} s, V_d ≤ "
        f"{paper.V_MAX_MPS:g} m/s). The paper does not say how its {paper.N_POINTS} points were "
        f"placed; {paper.N_POINTS} points on this path would mean a mean speed of "
        f"{ref.length / (paper.N_POINTS * paper.DT_S):.3f} m/s.",
    ]
    if "feedforward" in ev and ev["feedforward"].metrics.max_position_error_m <= (
        paper.MAX_POSITION_ERROR_M
    ):
        lines.append(
            f"- **The ideal scenario.** Feedforward alone stays within the paper's {bound} "
            f"({_mm(ev['feedforward'].metrics.max_position_error_m)}), so meeting the paper's "
            "bound there shows nothing about feedback."
        )
    if "feedforward_paper" in ev:
        ffp = ev["feedforward_paper"].metrics
        literal = ref.with_paper_feedforward()  # what the exact feedforward (ref's) differs by
        gap_v, gap_omega = (float(np.abs(a - b).max()) for a, b in
                            ((ref.v, literal.v), (ref.omega, literal.omega)))  # fmt: skip
        needs = (
            f", and a robot that tracks the path exactly needs V − V_d of up to "
            f"{fixed(gap_v * 1e3)} mm/s and Ω − Ω_d of up to {fixed(gap_omega * 1e3)} mrad/s "
            "against it"
            if gap_omega > 0  # 0: the configured reference is the literal one already
            else ""
        )
        lines.append(
            "- **The paper's literal feedforward** (V_d = chord/Δt, eq. 13; Ω_d = V_d κ, "
            "eqs. 14–15) is not what the exact step needs: alone it drifts to "
            f"{_mm(ffp.max_position_error_m)}{needs}. `nn_pid_paper` is run on it."
        )
    if "pid_tv" in ev:
        lines.append(
            f"- **Sample controller.** Our PID-TV tracks with max δ = "
            f"{_mm(ev['pid_tv'].metrics.max_position_error_m)} on the last lap; [7]'s gains are "
            "not published, so ours are the scheduled law of docs/pid_tv.md."
        )
    for name in ("nn_pid", "nn_pid_paper"):
        if name in ev:
            lines.append(
                f"- **{name}.** Last lap: {_mm(ev[name].metrics.max_position_error_m)} "
                f"(paper: {bound})."
            )
    spread = repro.spreads.get("ideal", {}).get("nn_pid_paper")
    first = repro.spreads.get("ideal", {}).get("nn_pid_paper_first_lap")
    if spread is not None and first is not None:
        hi = spread.stats("max_position_error_m")[2]
        lo, mid, top = first.stats("max_position_error_m")
        lines.append(
            f"- **The paper's numbers.** Over seeds {SEEDS[0]}–{SEEDS[-1]} the trained lap of "
            f"`nn_pid_paper` reaches max δ ≤ {_mm(hi)} (paper: {bound}); its first lap, from "
            f"fresh weights, {_mm(lo)} to {_mm(top)} (median {_mm(mid)}): "
            "an untrained 3-4-4-2 network fed the unscaled global error drives the robot until "
            "it has learned, and the paper does not say how its network was initialised."
        )
    return "\n".join(lines)


def paper_section(repro: Reproduction) -> str:
    """The whole comparison with the paper, as one markdown section."""
    return "\n\n".join(
        [
            "## The paper's experiment: nnpid beside the paper",
            headline(repro),
            "### Table 3 — position error at the direction changes, beside the paper's",
            table3_beside_paper(repro),
            differences(repro),
        ]
    )
