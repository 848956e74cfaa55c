"""Tables of a run (markdown) and its CSV exports.

Markdown tables show every number in fixed point, one format per column (SI milli-units where the
values are small: mm, mrad, mm/s, mrad/s), never "-0.000". Every float written to a CSV uses
``repr`` (the shortest string that reads back to the same float), so the files are exact and
byte-for-byte deterministic.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from nnpid.baseline import BASELINE, NOT_DISCRIMINATING, not_discriminating
from nnpid.errors import wrap_angle
from nnpid.experiment import Evaluation, Reproduction, Spread
from nnpid.sim import Run
from nnpid.trajectory.reference import Reference

# The evaluation Table 3 and Figures 8-12 show, in order of preference: the trained lap of the
# paper as written, else our NN-PID, else the first controller's last lap.
PRIMARY = ("nn_pid_paper", "nn_pid")
# Evaluations exported to the Table 3 CSV (those present; else the primary one).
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
MISSING = "—"
PARTS = ("_first_lap", "_online_frozen")  # suffixes of the evaluations that are not a last lap

Cell = str | int | float


def primary_name(repro: Reproduction) -> str | None:
    """The evaluation reported in detail: nn_pid_paper, else nn_pid, else the first last lap."""
    for name in PRIMARY:
        if name in repro.evaluations:
            return name
    last = [n for n in repro.evaluations if not n.endswith(PARTS)]
    return next(iter(last or repro.evaluations), None)


def fixed(value: float | None, decimals: int = 3) -> str:
    """`value` in fixed point with `decimals` places: "—" for None or NaN, "∞" for infinity and
    never a negative zero ("-0.000" is "0.000")."""
    if value is None or math.isnan(value):
        return MISSING
    if math.isinf(value):
        return "∞" if value > 0 else "−∞"
    text = f"{value:.{decimals}f}"
    return f"{0.0:.{decimals}f}" if float(text) == 0 else text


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


def _column_cells(values: np.ndarray) -> list[str] | None:
    """format_cell of every value of a bool, integer or float array, a column at a time (None
    for any other dtype): a CSV cell of these never needs quoting."""
    kind = values.dtype.kind
    if kind == "b":
        return ["1" if v else "0" for v in values.tolist()]
    if kind in "iu":
        return list(map(str, values.tolist()))
    if kind == "f":
        return list(map(repr, values.tolist()))  # float.__repr__, as format_cell
    return None


def _write_columns(path: Path, columns: Sequence[tuple[str, np.ndarray]]) -> Path:
    """One CSV row per sample from named 1-D arrays of equal length; the same bytes as
    _write_csv of the rows, written a column at a time."""
    header = [name for name, _ in columns]
    arrays = [np.asarray(values) for _, values in columns]
    cells = [c for c in map(_column_cells, arrays) if c is not None]
    if len(cells) < len(arrays):
        return _write_csv(path, header, zip(*(a.tolist() for a in arrays), strict=True))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        csv.writer(f, lineterminator="\n").writerow(header)
        f.writelines(",".join(row) + "\n" for row in zip(*cells, strict=True))
    return path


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
    """Table 3 (paper §5.2: the error at the direction changes) as CSV, one block of rows per
    evaluation of :data:`TABLE3_RUNS` present, else of the primary one."""
    names = [n for n in TABLE3_RUNS if n in repro.evaluations]
    primary = primary_name(repro)
    if not names and primary is not None:
        names = [primary]
    rows = [
        [row[c] for c in TABLE3_COLUMNS]
        for name in names
        for row in table3_rows(repro.evaluations[name], name)
    ]
    return _write_csv(path, TABLE3_COLUMNS, rows)


def md_text(text: str) -> str:
    """Text safe inside a markdown pipe-table cell."""
    return text.replace("|", r"\|").replace("\n", " ")


def md_table(header: Sequence[str], align: str, rows: Iterable[Sequence[str]]) -> str:
    """A pipe table; `align` has one letter per column: l(eft) or r(ight)."""
    rule = ["---:" if a == "r" else ":---" for a in align]
    lines = [header, rule, *rows]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def table3_cells(row: np.ndarray) -> list[str]:
    """t (s), e_x, e_y, δ (mm) of one row of an evaluation's Table 3."""
    _, t, ex, ey, delta = row
    return [fixed(t, 1), fixed(ex), fixed(ey), fixed(delta)]


def table3_markdown(repro: Reproduction) -> str:
    """The position error at the path's direction changes (Table 3 of the paper's §5.2) of the
    primary evaluation: the first sample, every sign change of the curvature κ, the last."""
    name = primary_name(repro)
    if name is None:
        return "No evaluation."
    ev = repro.evaluations[name]
    rows = [[str(i + 1), *table3_cells(r)] for i, r in enumerate(ev.table3)]
    header = ["point", "t (s)", "e_x (mm)", "e_y (mm)", "δ (mm)"]
    note = (
        f"{len(ev.table3)} points of `{name}`: the first sample, every sign change of the path "
        "curvature κ, the last sample; e = q_d − q_f (eq. 3), signed."
    )
    return md_table(header, "lrrrr", rows) + "\n\n" + note


# --- metrics -------------------------------------------------------------------------------------

# (header, Metrics field, scale, decimals): every column in fixed point, in SI milli-units.
METRICS_COLUMNS = (
    ("max δ (mm)", "max_position_error_m", 1e3, 3),
    ("RMS δ (mm)", "rms_position_error_m", 1e3, 3),
    (r"max \|e_θ\| (mrad)", "max_heading_error_rad", 1e3, 3),
    (r"max \|V − V_d\| (mm/s)", "max_linear_velocity_error_mps", 1e3, 3),
    (r"max \|Ω − Ω_d\| (mrad/s)", "max_angular_velocity_error_radps", 1e3, 3),
    ("max wheel error (mrad/s)", "max_wheel_speed_error_radps", 1e3, 1),
)
NN_HEADER = (
    "teacher share median / max",
    "prediction error ×10³ median / max",
    "supervisor clipped (%)",
)
METRICS_HEADER = ("run", *(label for label, *_ in METRICS_COLUMNS), *NN_HEADER)


def _metrics_cells(name: str, ev: Evaluation) -> list[str]:
    values = ev.metrics.as_dict()
    cells = [md_text(name)]
    cells += [fixed(values[key] * scale, d) for _, key, scale, d in METRICS_COLUMNS]
    nn = ev.nn
    if nn is None:
        return cells + [MISSING] * len(NN_HEADER)
    clipped = nn.clipped_fraction
    return cells + [
        f"{fixed(nn.teacher_share_median)} / {fixed(nn.teacher_share_max)}",
        f"{fixed(1e3 * nn.prediction_error_median)} / {fixed(1e3 * nn.prediction_error_max)}",
        MISSING if clipped is None else fixed(100 * clipped, 1),
    ]


def metrics_markdown(
    evaluations: Mapping[str, Evaluation], extra_rows: Sequence[Sequence[str]] = ()
) -> str:
    """One row per evaluation (§5: δ, e_θ, Figure 11's δV, δΩ, Figure 12's wheel error, and what
    drove a network's robot), then `extra_rows` (e.g. the paper's, report/comparison.py)."""
    rows = [_metrics_cells(name, ev) for name, ev in evaluations.items()]
    return md_table(METRICS_HEADER, "l" + "r" * (len(METRICS_HEADER) - 1), [*rows, *extra_rows])


def last_laps(evaluations: Mapping[str, Evaluation]) -> dict[str, float]:
    """Max δ (m) of every controller's last lap but feedforward's."""
    return {
        n: ev.metrics.max_position_error_m
        for n, ev in evaluations.items()
        if not n.endswith(PARTS) and not n.startswith("feedforward")
    }


def discrimination(evaluations: Mapping[str, Evaluation]) -> str:
    """Plain sentences on whether the scenario tells controllers apart (last laps compared):
    when every controller's max δ is within NOT_DISCRIMINATING× of feedforward alone ("" without
    feedforward or without another controller)."""
    if BASELINE not in evaluations:
        return ""
    ff = evaluations[BASELINE].metrics.max_position_error_m
    return against_feedforward(ff, last_laps(evaluations), "scenario", "max δ on the last lap",
                               "Last-lap max δ")  # fmt: skip


def against_feedforward(ff: float, others: Mapping[str, float], where: str, what: str,
                        label: str) -> str:  # fmt: skip
    """Plain sentences comparing the controllers' errors `others` (name -> m) with feedforward
    alone's `ff` (m): that this `where` does not discriminate between controllers when they are
    all within NOT_DISCRIMINATING× of it (baseline.not_discriminating), else the ratios.
    `what` names the error inside a sentence, `label` at its start ("" without `others`)."""
    if not others:
        return ""

    def ratio(v: float) -> str:  # a failed or unscored run (∞, NaN) has no ratio
        return f"{v / ff:.2g}×" if 0 < ff < math.inf and math.isfinite(v) else MISSING

    ratios = ", ".join(f"`{n}` {ratio(v)}" for n, v in others.items())
    if not_discriminating(ff, others.values()):
        return (
            f"**This {where} does not discriminate between controllers.** Every controller's "
            f"{what} is within {NOT_DISCRIMINATING:g}× of feedforward alone (no feedback, "
            f"{fixed(ff * 1e3)} mm): {ratios}."
        )
    return f"{label} against feedforward alone ({fixed(ff * 1e3)} mm): {ratios}."


SPREAD_COLUMNS = (
    *METRICS_COLUMNS[:1],
    *METRICS_COLUMNS[2:5],
    ("teacher share (median)", "teacher_share_median", 1.0, 3),
    ("supervisor clipped (%)", "clipped_fraction", 100.0, 1),
)


def spread_markdown(spreads: Mapping[str, Spread]) -> str:
    """min / median / max over the seeds of each evaluation's main metrics."""
    rows = []
    for name, spread in spreads.items():
        cells = [md_text(name)]
        for _, key, scale, decimals in SPREAD_COLUMNS:
            if key not in spread.values or not np.isfinite(spread.values[key]).all():
                cells.append(MISSING)
                continue
            cells.append(" / ".join(fixed(scale * v, decimals) for v in spread.stats(key)))
        rows.append(cells)
    header = ["run (min / median / max)", *(label for label, *_ in SPREAD_COLUMNS)]
    return md_table(header, "l" + "r" * len(SPREAD_COLUMNS), rows)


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
