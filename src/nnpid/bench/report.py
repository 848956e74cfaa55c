"""What `nnpid bench` writes: results.csv, summary.md, box plots, report.html and bench.json.

results.csv, summary.md and report.html (summary.md with the box plots embedded, its tables
sortable) depend on the results only (byte-identical for the same arguments); timings go to
bench.json alone.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nnpid.baseline import BASELINE, NOT_DISCRIMINATING, not_discriminating
from nnpid.bench.scoring import METRICS
from nnpid.report.html import write_html
from nnpid.report.plotting import new_figure, save_png
from nnpid.report.tables import against_feedforward, fixed

KEYS = ("suite", "suite_version", "scenario", "path", "disturbance", "controller", "seed")
COLUMNS = (*KEYS, *METRICS, "failed", "failure_reason")
TARGET = ("paper", "combined")  # the target scenario: paper path, all disturbances
TARGET_RATIO = 1.2  # NN-PID's p95 max δ within this factor of PID-TV's


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return format(value, ".10g")
    return str(value)


def write_results(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """One row per run; a run that failed before scoring has empty metric cells."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(COLUMNS)
        for row in rows:
            writer.writerow([_cell(row[c]) if c in row else "" for c in COLUMNS])


def _values(rows: Sequence[dict[str, Any]], metric: str) -> np.ndarray:
    """A metric over runs; NaN where a run has no value (failed before scoring, never settled)."""
    return np.array([row.get(metric, np.nan) for row in rows], dtype=float)


def _stat(values: np.ndarray, q: float) -> float:
    """Percentile q, with runs that have no value (NaN: never settled) counted as +inf.

    The inverted-CDF percentile (no interpolation) is a value some run actually had, and stays
    defined when runs are infinite.
    """
    return float(np.percentile(np.where(np.isnan(values), np.inf, values), q,
                               method="inverted_cdf"))  # fmt: skip


def _mm(x: float) -> str:
    return fixed(x * 1e3)


def _group(
    rows: Sequence[dict[str, Any]],
) -> dict[tuple[str, str], dict[str, list[dict[str, Any]]]]:
    groups: dict[tuple[str, str], dict[str, list[dict[str, Any]]]] = {}
    for row in rows:
        scenario = groups.setdefault((row["path"], row["disturbance"]), {})
        scenario.setdefault(row["controller"], []).append(row)
    return groups


LEADERBOARD = (
    "controller", "runs", "failures", "max δ p50 [mm]", "max δ p95 [mm]",
    "final-lap max δ p50 [mm]", "final-lap max δ p95 [mm]", "RMS δ p50 [mm]", "RMS δ p95 [mm]",
    "max eθ p50 [mrad]", "max eθ p95 [mrad]", "settling p50 [s]", "ΣΔV p50 [m/s]",
    "saturated p50 [%]",
)  # fmt: skip


def _leaderboard(by_controller: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Rows sorted by failures, then by p95 of the final lap's max δ (steady tracking)."""
    stats = []
    for name, rows in by_controller.items():
        s = {
            "name": name,
            "runs": len(rows),
            "failures": sum(r["failed"] for r in rows),
            **{f"{m}@{q}": _stat(_values(rows, m), q) for m in METRICS for q in (50, 95)},
        }
        stats.append(s)
    stats.sort(key=lambda s: (s["failures"], s["max_position_error_final_m@95"]))
    lines = ["| " + " | ".join(LEADERBOARD) + " |", "|" + "---|" * len(LEADERBOARD)]
    for s in stats:
        lines.append(
            f"| {s['name']} | {s['runs']} | {s['failures']} "
            f"| {_mm(s['max_position_error_m@50'])} | {_mm(s['max_position_error_m@95'])} "
            f"| {_mm(s['max_position_error_final_m@50'])} "
            f"| {_mm(s['max_position_error_final_m@95'])} "
            f"| {_mm(s['rms_position_error_m@50'])} | {_mm(s['rms_position_error_m@95'])} "
            f"| {_mm(s['max_heading_error_rad@50'])} | {_mm(s['max_heading_error_rad@95'])} "
            f"| {fixed(s['settling_time_s@50'], 1)} | {fixed(s['control_effort_v_mps@50'])} "
            f"| {fixed(100 * s['saturated_fraction@50'], 1)} |"
        )
    return lines


def _target(groups: dict[tuple[str, str], dict[str, list[dict[str, Any]]]]) -> list[str]:
    cell = groups.get(TARGET)
    if cell is None or "nn_pid" not in cell or "pid_tv" not in cell:
        return ["The target scenario (paper/combined with nn_pid and pid_tv) was not run."]
    nn, pid = cell["nn_pid"], cell["pid_tv"]
    lines = [f"Scenario paper/combined, {len(nn)} seeded runs per controller (paired draws):", ""]
    failures = sum(r["failed"] for r in nn)
    verdict = "met" if failures == 0 else "MISSED"
    lines.append(f"- nn_pid failures: {failures} of {len(nn)} (target 0: {verdict})")
    for metric, label in (
        ("max_position_error_m", "whole run (includes the 0.2 m initial offset)"),
        ("max_position_error_final_m", "final lap (after one lap of learning and settling)"),
    ):
        a, b = _stat(_values(nn, metric), 95), _stat(_values(pid, metric), 95)
        ratio = a / b if 0 < b < np.inf else float("inf")
        verdict = "met" if ratio <= TARGET_RATIO else "MISSED"
        if not np.isfinite(b):
            verdict = "undefined: pid_tv has no value"
        lines.append(
            f"- p95 max δ, {label}: nn_pid {_mm(a)} mm, pid_tv {_mm(b)} mm, ratio {ratio:.3f} "
            f"(target ≤ {TARGET_RATIO}: {verdict})"
        )
    return lines


def _wins(groups: dict[tuple[str, str], dict[str, list[dict[str, Any]]]]) -> list[str]:
    """For each controller: scenarios it wins (fewest failures, best p95 final max δ) and loses."""
    wins: dict[str, list[str]] = {}
    losses: dict[str, list[str]] = {}
    fails: dict[str, int] = {}
    for (path, dist), cell in groups.items():
        ranked = sorted(
            cell,
            key=lambda c: (
                sum(r["failed"] for r in cell[c]),
                _stat(_values(cell[c], "max_position_error_final_m"), 95),
            ),
        )
        wins.setdefault(ranked[0], []).append(f"{path}/{dist}")
        if len(ranked) > 1:
            losses.setdefault(ranked[-1], []).append(f"{path}/{dist}")
        for c in cell:
            fails[c] = fails.get(c, 0) + sum(r["failed"] for r in cell[c])
    lines = [
        "| controller | scenarios won | scenarios lost (ranked last) | failed runs |",
        "|---|---|---|---|",
    ]
    for c in sorted(fails):
        won, lost = wins.get(c, []), losses.get(c, [])
        lines.append(f"| {c} | {len(won)}: {_few(won)} | {len(lost)}: {_few(lost)} | {fails[c]} |")
    return lines


FINAL = "max_position_error_final_m"  # what a cell's controllers are compared by (p95)
Compared = tuple[float, dict[str, float]]  # feedforward's p95, every other controller's


def _compared(cell: dict[str, list[dict[str, Any]]]) -> Compared | None:
    """Feedforward alone's p95 of the final lap's max δ and each other controller's (None
    without feedforward or without another controller)."""
    if BASELINE not in cell or len(cell) < 2:
        return None
    others = {c: _stat(_values(rows, FINAL), 95) for c, rows in cell.items() if c != BASELINE}
    return _stat(_values(cell[BASELINE], FINAL), 95), others


def _against_feedforward(compared: Compared) -> str:
    """A cell's sentences on whether it tells controllers apart (tables.against_feedforward)."""
    return against_feedforward(*compared, "cell", "p95 final-lap max δ", "p95 final-lap max δ")


def _baseline(groups: dict[tuple[str, str], dict[str, list[dict[str, Any]]]]) -> list[str]:
    """What feedforward is there for, and the cells that do not discriminate, named."""
    cells = {f"{p}/{d}": _compared(cell) for (p, d), cell in groups.items()}
    compared = {name: c for name, c in cells.items() if c is not None}
    if not compared:
        return [f"No cell has `{BASELINE}` and another controller to compare it with."]
    same = [name for name, (ff, others) in compared.items()
            if not_discriminating(ff, others.values())]  # fmt: skip
    lines = [
        f"Feedforward alone (`{BASELINE}`: V_d, Ω_d, no feedback) runs in every cell, so that "
        "each leaderboard shows what feedback adds. A cell where every controller's p95 "
        f"final-lap max δ is within {NOT_DISCRIMINATING:g}× of feedforward's does not "
        "discriminate between controllers.",
        "",
    ]
    if same:
        lines.append(f"**{len(same)} of {len(compared)} cells do not discriminate between "
                     f"controllers:** {_few(same, 20)}.")  # fmt: skip
    else:
        lines.append(f"All {len(compared)} cells discriminate between controllers.")
    return lines


def _few(names: list[str], limit: int = 6) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", … (+{len(names) - limit})" if len(names) > limit else "")


def write_summary(rows: Sequence[dict[str, Any]], header: dict[str, Any], path: Path) -> None:
    groups = _group(rows)
    lines = [
        f"# nnpid bench: suite {header['suite']} v{header['version']}",
        "",
        f"{header['runs']} seeded runs per cell (seed {header['seed']}); {len(rows)} runs in all. "
        "Leaderboards are sorted by failures, then by the 95th percentile of max δ over the "
        "final lap (the second half of an open path). Settling: δ below "
        f"{header['settle_threshold']} m for good. A run fails when δ "
        f"exceeds {header['failure_threshold']} m, a signal is not finite or a solver fails. "
        "Percentiles count a run without a value (never settled, or failed before it could be "
        "scored) as ∞; a run that lost the path keeps its (large) values. Why the controllers win "
        "and lose "
        "where they do: docs/benchmark.md.",
        "",
        "## Target",
        "",
        *_target(groups),
        "",
        "## Against feedforward alone",
        "",
        *_baseline(groups),
        "",
        "## Where each controller wins and loses",
        "",
        *_wins(groups),
        "",
    ]
    reasons = sorted({(r["controller"], r["failure_reason"]) for r in rows if r["failed"]})
    if reasons:
        lines += ["## Failure reasons", ""]
        lines += [f"- {c}: {reason}" for c, reason in reasons[:50]] + [""]
    lines += ["## Leaderboards", ""]
    for (p, d), cell in groups.items():
        lines += [f"### {p}/{d}", "", *_leaderboard(cell), ""]
        compared = _compared(cell)
        if compared is not None:
            lines += [_against_feedforward(compared), ""]
    path.write_text("\n".join(lines))


BOX_COLUMNS = 2  # panels per row: a box plot stays wide enough to read on a page
BOX_SIZE = (6.0, 3.6)  # inches per panel


def write_box_plots(
    rows: Sequence[dict[str, Any]], folder: Path, wrote: Callable[[], None] | None = None
) -> list[Path]:
    """A figure per disturbance: a panel per path, a box of final-lap max δ per controller;
    wrote() after each."""
    groups = _group(rows)
    paths = list(dict.fromkeys(p for p, _ in groups))
    written = []
    for dist in dict.fromkeys(d for _, d in groups):
        cols = min(BOX_COLUMNS, len(paths))
        n_rows = -(-len(paths) // cols)
        fig = new_figure((BOX_SIZE[0] * cols, BOX_SIZE[1] * n_rows + 0.6), dpi=100)
        axes = fig.subplots(n_rows, cols, squeeze=False)
        for ax, p in zip(axes.flat, paths, strict=False):
            cell = groups.get((p, dist), {})
            names = list(cell)
            data = [_finite(_values(cell[c], "max_position_error_final_m")) * 1e3 for c in names]
            ax.boxplot(data, showfliers=True)
            ax.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=9)
            if any(np.isfinite(d).any() and (d > 0).any() for d in data):
                ax.set_yscale("log")  # else every run failed: an empty panel
            ax.set_title(p, fontsize=11)
            ax.set_ylabel("final-lap max δ [mm]", fontsize=9)
            ax.grid(True, axis="y", alpha=0.4)
        for ax in list(axes.flat)[len(paths) :]:
            ax.set_visible(False)
        fig.suptitle(f"disturbance: {dist}")
        written.append(save_png(fig, folder / f"box_{dist}.png"))
        if wrote is not None:
            wrote()
    return written


def write_report(summary: Path, figures: Sequence[Path], path: Path, notes: str = "") -> Path:
    """report.html: summary.md with the box plots after it, embedded, then `notes` (markdown:
    the provenance); tables sortable."""
    folder = path.parent
    names = [f.relative_to(folder).as_posix() for f in figures]
    boxes = "\n\n".join(f"![box plots, {f.stem}]({n})" for f, n in zip(figures, names, strict=True))
    markdown = summary.read_text() + "\n## Box plots\n\n" + boxes + "\n"
    if notes:
        markdown += "\n" + notes + "\n"
    title = markdown.splitlines()[0].lstrip("# ")
    return write_html(markdown, title, dict(zip(names, figures, strict=True)), path)


def _finite(values: np.ndarray) -> np.ndarray:
    """Values a box plot can show (failed or never-settled runs are in the table, not here)."""
    kept = values[np.isfinite(values)]
    return kept if len(kept) else np.array([np.nan])


def write_bench_json(document: dict[str, Any], path: Path) -> None:
    path.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")
