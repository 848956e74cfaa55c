"""Table 3 and the metrics beside the paper's numbers (markdown), and CSV exports.

Every float written to a CSV uses ``repr`` (the shortest string that reads back to the same
float), so the files are exact and byte-for-byte deterministic.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from nnpid.errors import wrap_angle
from nnpid.experiment import (
    NOT_DISCRIMINATING,
    PAPER,
    PAPER_TABLE3,
    Evaluation,
    Reproduction,
    Spread,
)
from nnpid.sim import Run
from nnpid.trajectory.reference import Reference

# The evaluation the paper's headline numbers, Table 3 and Figures 8-12 are compared with, in
# order of preference: the trained lap of the paper as written, else our NN-PID.
PRIMARY = ("nn_pid_paper", "nn_pid")
# Evaluations exported to the Table 3 CSV (those present).
TABLE3_RUNS = ("nn_pid", "nn_pid_paper", "pid_tv")
TABLE3_COLUMNS = ("run", "point", "sample", "t_s", "e_x_mm", "e_y_mm", "delta_mm")
# Controller telemetry written to the time-series CSV: key of Run.extra -> column names.
EXTRA_COLUMNS = {
    "cost": ("cost",),
    "u_m": ("u_m_v_mps", "u_m_omega_radps"),
    "u_n": ("u_n_v_mps", "u_n_omega_radps"),
    "u": ("u_v_mps", "u_omega_radps"),
    "clipped": ("clipped",),
}
TIME_DECIMALS = 9  # t = k Δt is written rounded to 1 ns: 58.3, not 58.300000000000004
# A paper Table 3 row whose δ differs from sqrt(e_x² + e_y²) by more than this (mm) is flagged.
PAPER_DELTA_TOLERANCE_MM = 0.01
MISSING = "—"

Cell = str | int | float


def primary_name(repro: Reproduction) -> str | None:
    """The evaluation compared with the paper: nn_pid_paper, else nn_pid, else the first one."""
    for name in PRIMARY:
        if name in repro.evaluations:
            return name
    return next(iter(repro.evaluations), None)


def format_cell(value: object) -> str:
    """Exact, deterministic text of a CSV cell: bools as 0/1, ints as digits, floats by repr."""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        writer.writerows([format_cell(v) for v in row] for row in rows)
    return path


def _write_columns(path: Path, columns: Sequence[tuple[str, np.ndarray]]) -> Path:
    """One CSV row per sample from named 1-D arrays of equal length."""
    header = [name for name, _ in columns]
    arrays = [np.asarray(values) for _, values in columns]
    rows = zip(*(a.tolist() for a in arrays), strict=True)
    return _write_csv(path, header, rows)


# --- Table 3 -------------------------------------------------------------------------------------


def table3_rows(ev: Evaluation, name: str | None = None) -> list[dict[str, Cell]]:
    """Table 3 of one evaluation: point (1-based), sample, t (s), e_x, e_y, δ (mm).

    name: the run column (default ``ev.name``; pass the key in ``Reproduction.evaluations``,
    which tells NAME_first_lap from NAME).
    """
    return [
        {
            "run": ev.name if name is None else name,
            "point": i + 1,
            "sample": int(row[0]),
            "t_s": float(row[1]),
            "e_x_mm": float(row[2]),
            "e_y_mm": float(row[3]),
            "delta_mm": float(row[4]),
        }
        for i, row in enumerate(ev.table3)
    ]


def write_table3_csv(repro: Reproduction, path: Path) -> Path:
    """Table 3 (paper §5.2) as CSV, one block of rows per evaluation in :data:`TABLE3_RUNS`."""
    rows = [
        [row[c] for c in TABLE3_COLUMNS]
        for name in TABLE3_RUNS
        if name in repro.evaluations
        for row in table3_rows(repro.evaluations[name], name)
    ]
    return _write_csv(path, TABLE3_COLUMNS, rows)


def md_text(text: str) -> str:
    """Text safe inside a markdown pipe-table cell."""
    return text.replace("|", r"\|").replace("\n", " ")


def _fmt(value: float | None, spec: str) -> str:
    return MISSING if value is None else format(value, spec)


def md_table(header: Sequence[str], align: str, rows: Iterable[Sequence[str]]) -> str:
    """A pipe table; `align` has one letter per column: l(eft) or r(ight)."""
    rule = ["---:" if a == "r" else ":---" for a in align]
    lines = [header, rule, *rows]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def _paper_table3_cells(row: np.ndarray) -> list[str]:
    point, ex, ey, delta = row
    flag = " (sic)" if abs(np.hypot(ex, ey) - delta) > PAPER_DELTA_TOLERANCE_MM else ""
    return [f"{ex:.3f}", f"{ey:.3f}", f"{delta:.3f}{flag}"]


def _our_table3_cells(row: np.ndarray) -> list[str]:
    _, t, ex, ey, delta = row
    return [f"{t:.1f}", f"{ex:.3f}", f"{ey:.3f}", f"{delta:.3f}"]


def _table3_notes(name: str | None, ev: Evaluation | None) -> list[str]:
    ours = "no evaluation" if ev is None else f"{len(ev.table3)} points for `{name}`"
    notes = [
        f"Point counts may differ: the paper lists {len(PAPER_TABLE3)} points, ours has {ours} "
        "(first sample, every sign change of the path curvature κ, last sample).",
        "The paper's e_x, e_y are magnitudes; ours are signed, e = q_d − q_f (eq. 3).",
    ]
    sic = [
        f"{int(r[0])} (√({r[1]:.3f}² + {r[2]:.3f}²) = {np.hypot(r[1], r[2]):.3f})"
        for r in PAPER_TABLE3
        if abs(np.hypot(r[1], r[2]) - r[3]) > PAPER_DELTA_TOLERANCE_MM
    ]
    if sic:
        notes.append(
            "(sic): the paper's δ disagrees with its own e_x, e_y at point " + "; ".join(sic)
        )
    return notes


def table3_markdown(repro: Reproduction) -> str:
    """Table 3 (paper §5.2): ours for the primary evaluation beside the paper's, row by row."""
    name = primary_name(repro)
    ev = None if name is None else repro.evaluations[name]
    ours = [] if ev is None else [_our_table3_cells(r) for r in ev.table3]
    paper = [_paper_table3_cells(r) for r in PAPER_TABLE3]
    n = max(len(ours), len(paper))
    rows = [
        [str(i + 1)]
        + (paper[i] if i < len(paper) else [MISSING] * 3)
        + (ours[i] if i < len(ours) else [MISSING] * 4)
        for i in range(n)
    ]
    header = [
        "point",
        "paper e_x (mm)",
        "paper e_y (mm)",
        "paper δ (mm)",
        "ours t (s)",
        "ours e_x (mm)",
        "ours e_y (mm)",
        "ours δ (mm)",
    ]
    table = md_table(header, "l" + "r" * 7, rows)
    return table + "\n\n" + "\n".join(f"- {note}" for note in _table3_notes(name, ev))


# --- metrics -------------------------------------------------------------------------------------

METRICS_HEADER = (
    "run",
    "max δ (mm)",
    "RMS δ (mm)",
    r"max \|e_θ\| (rad)",
    r"max \|V − V_d\| (m/s)",
    r"max \|Ω − Ω_d\| (rad/s)",
    "max wheel error (rad/s)",
    "teacher share median / max",
    "prediction error median / max",
    "supervisor clipped",
)


def _metrics_cells(name: str, ev: Evaluation) -> list[str]:
    m, nn = ev.metrics, ev.nn
    cells = [
        md_text(name),
        f"{m.max_position_error_m * 1e3:.3f}",
        f"{m.rms_position_error_m * 1e3:.3f}",
        f"{m.max_heading_error_rad:.4g}",
        f"{m.max_linear_velocity_error_mps:.4g}",
        f"{m.max_angular_velocity_error_radps:.4g}",
        f"{m.max_wheel_speed_error_radps:.4g}",
    ]
    if nn is None:
        return cells + [MISSING] * 3
    clipped = nn.clipped_fraction
    return cells + [
        f"{nn.teacher_share_median:.3g} / {nn.teacher_share_max:.3g}",
        f"{nn.prediction_error_median:.3g} / {nn.prediction_error_max:.3g}",
        MISSING if clipped is None else f"{100 * clipped:.1f} %",
    ]


def _paper_metrics_cells() -> list[str]:
    return [
        "paper",
        f"{PAPER['max_position_error_m'] * 1e3:.1f}",
        MISSING,
        f"{PAPER['max_heading_error_rad']:.4g}",
        f"{PAPER['max_linear_velocity_error_mps']:.4g}",
        f"{PAPER['max_angular_velocity_error_radps']:.4g}",
        f"{PAPER['wheel_speed_error_radps']:.4g}",
        MISSING,
        MISSING,
        MISSING,
    ]


def metrics_markdown(evaluations: Mapping[str, Evaluation], paper: bool = True) -> str:
    """One row per evaluation (§5: δ, e_θ, Figure 11's δV, δΩ, Figure 12's wheel error, and what
    drove a network's robot), then the paper's row."""
    rows = [_metrics_cells(name, ev) for name, ev in evaluations.items()]
    if paper:
        rows.append(_paper_metrics_cells())
    return md_table(METRICS_HEADER, "l" + "r" * (len(METRICS_HEADER) - 1), rows)


def discrimination(evaluations: Mapping[str, Evaluation]) -> str:
    """Plain sentences on whether the scenario tells controllers apart (last laps compared):
    when every controller's max δ is within NOT_DISCRIMINATING× of feedforward alone, and when
    feedforward alone already meets the paper's 21.7 mm."""
    if "feedforward" not in evaluations:
        return ""
    ff = evaluations["feedforward"].metrics.max_position_error_m
    last = {
        n: ev.metrics.max_position_error_m
        for n, ev in evaluations.items()
        if not n.endswith(("_first_lap", "_online_frozen")) and not n.startswith("feedforward")
    }
    ratios = ", ".join(f"`{n}` {v / ff:.2g}×" for n, v in last.items())
    out = []
    k = NOT_DISCRIMINATING
    if last and all(ff / k <= v <= ff * k for v in last.values()):
        out.append(
            "**This scenario does not discriminate between controllers.** Every controller's "
            f"max δ on the last lap is within {k:g}× of feedforward alone (no feedback, "
            f"{ff * 1e3:.3f} mm): {ratios}."
        )
    else:
        out.append(f"Last-lap max δ against feedforward alone ({ff * 1e3:.3f} mm): {ratios}.")
    if ff <= PAPER["max_position_error_m"]:
        out.append(
            f"Feedforward alone stays within the paper's {PAPER['max_position_error_m'] * 1e3:.1f} "
            "mm here, so meeting the paper's bound in this scenario shows nothing about feedback."
        )
    return " ".join(out)


def spread_markdown(spreads: Mapping[str, Spread]) -> str:
    """min / median / max over the seeds of each evaluation's main metrics."""
    keys = [
        ("max δ (mm)", "max_position_error_m", 1e3, ".3f"),
        (r"max \|e_θ\| (rad)", "max_heading_error_rad", 1.0, ".4g"),
        (r"max \|V − V_d\| (m/s)", "max_linear_velocity_error_mps", 1.0, ".4g"),
        (r"max \|Ω − Ω_d\| (rad/s)", "max_angular_velocity_error_radps", 1.0, ".4g"),
        ("teacher share (median)", "teacher_share_median", 1.0, ".3g"),
        ("supervisor clipped", "clipped_fraction", 100.0, ".1f"),
    ]
    rows = []
    for name, spread in spreads.items():
        cells = [md_text(name)]
        for _, key, scale, spec in keys:
            if key not in spread.values or not np.isfinite(spread.values[key]).all():
                cells.append(MISSING)
                continue
            lo, mid, hi = (scale * v for v in spread.stats(key))
            cells.append(f"{lo:{spec}} / {mid:{spec}} / {hi:{spec}}")
        rows.append(cells)
    header = ["run (min / median / max)", *(label for label, *_ in keys)]
    return md_table(header, "l" + "r" * len(keys), rows)


# --- time series ---------------------------------------------------------------------------------


def timeseries_columns(run: Run) -> list[tuple[str, np.ndarray]]:
    """The named per-sample columns of a single-robot run (see :func:`write_timeseries_csv`)."""
    if run.pose.ndim != 2:
        raise ValueError(f"run {run.name!r} is a batch of {run.n_robots} robots; pick one")
    columns = [("t_s", np.round(run.t, TIME_DECIMALS)), ("lap", run.lap)]
    for suffix, pose in (("", run.pose), ("_d", run.pose_d)):
        columns += [(f"x{suffix}_m", pose[:, 0]), (f"y{suffix}_m", pose[:, 1]),
                    (f"theta{suffix}_rad", wrap_angle(pose[:, 2]))]  # fmt: skip
    columns.append(("theta_unwrapped_rad", run.pose[:, 2]))
    for suffix, err in (("", run.e), ("r", run.e_r)):
        columns += [(f"e_x{suffix}_m", err[:, 0]), (f"e_y{suffix}_m", err[:, 1]),
                    (f"e_theta{suffix}_rad", err[:, 2])]  # fmt: skip
    columns += [("v_mps", run.v), ("omega_radps", run.omega), ("v_d_mps", run.v_d),
                ("omega_d_radps", run.omega_d)]  # fmt: skip
    for suffix, wheel in (("", run.wheel), ("_d", run.wheel_d)):
        columns += [
            (f"wheel_{side}{suffix}_radps", wheel[:, i]) for i, side in enumerate(("left", "right"))
        ]
    for key, names in EXTRA_COLUMNS.items():
        if key in run.extra:
            values = np.asarray(run.extra[key]).reshape(len(run.t), -1)
            columns += [(name, values[:, i]) for i, name in enumerate(names)]
    return columns


def write_timeseries_csv(run: Run, path: Path) -> Path:
    """Every recorded signal of a single-robot run, one row per sample (Figures 8-12's data).

    Columns (SI units in their names; docs/outputs.md): t_s, lap, x_m, y_m, theta_rad, x_d_m,
    y_d_m, theta_d_rad (angles wrapped to [-π, π)), theta_unwrapped_rad (the robot's heading,
    continuous), e_x_m, e_y_m, e_theta_rad (eq. 3), e_xr_m, e_yr_m, e_thetar_rad (eq. 4), v_mps,
    omega_radps, v_d_mps, omega_d_radps, wheel_left_radps, wheel_right_radps,
    wheel_left_d_radps, wheel_right_d_radps, then for a network cost (E, eq. 11), u_m_*, u_n_*,
    u_* (the applied u = q̇_dR − q̇; _v_mps, _omega_radps) and clipped (0/1).
    """
    return _write_columns(path, timeseries_columns(run))


def write_trajectory_csv(reference: Reference, path: Path) -> Path:
    """The sampled desired trajectory (Figure 3) with its feedforward: eqs. (13)-(15)."""
    columns = [
        ("t_s", np.round(reference.t, TIME_DECIMALS)),
        ("x_d_m", reference.pose[:, 0]),
        ("y_d_m", reference.pose[:, 1]),
        ("theta_d_rad", wrap_angle(reference.pose[:, 2])),
        ("v_d_mps", reference.v),
        ("omega_d_radps", reference.omega),
        ("kappa_per_m", reference.kappa),
    ]
    return _write_columns(path, columns)
