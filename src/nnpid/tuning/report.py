"""What `nnpid tune` writes: best.toml (the best gains, a fragment `--config` reads),
trials.csv (every finished trial), history.png and report.html (the optimisation history and the
best parameters beside the defaults and the ranges)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import tomli_w

from nnpid.report.html import write_html
from nnpid.report.plotting import new_figure, save_png
from nnpid.report.tables import fixed
from nnpid.tuning.space import Param, fragment
from nnpid.tuning.study import OBJECTIVE

if TYPE_CHECKING:
    from optuna.trial import FrozenTrial


def write_best(trial: FrozenTrial, params: tuple[Param, ...], header: str, path: Path) -> None:
    """best.toml: the trial's tuned values as TOML tables, after a comment saying what they are."""
    values = {p.name: float(trial.params[p.name]) for p in params}
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    path.write_text(comment + tomli_w.dumps(fragment(values)), encoding="utf-8")


def write_trials(trials: list[FrozenTrial], params: tuple[Param, ...], path: Path) -> None:
    """trials.csv: number, value (mm), failures, runs, then each parameter."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["trial", "value_mm", "failures", "runs", *(p.name for p in params)])
        for t in sorted(trials, key=lambda t: t.number):
            writer.writerow([t.number, format(t.value, ".10g"), t.user_attrs.get("failures"),
                             t.user_attrs.get("runs"),
                             *(format(t.params[p.name], ".10g") for p in params)])  # fmt: skip


def write_history(trials: list[FrozenTrial], default: float | None, path: Path) -> Path:
    """Each trial's value in order (feasible dots, trials with failures crosses), the best so
    far among the feasible ones, and the default's value."""
    ordered = sorted(trials, key=lambda t: t.number)
    number = np.array([t.number for t in ordered])
    value = np.array([t.value for t in ordered])
    ok = np.array([t.user_attrs.get("failures", 1) == 0 for t in ordered])
    fig = new_figure((7.0, 3.8))
    ax = fig.subplots()
    ax.plot(number[ok], value[ok], "o", ms=3.5, color="tab:blue", label="trial")
    if (~ok).any():
        ax.plot(number[~ok], value[~ok], "x", ms=4, color="tab:red", label="trial with failures")
    running = np.minimum.accumulate(np.where(ok, value, np.inf))
    shown = np.isfinite(running)
    ax.step(number[shown], running[shown], where="post", color="black", lw=1.5,
            label="best so far")  # fmt: skip
    if default is not None:
        ax.axhline(default, color="tab:gray", ls="--", lw=1, label="default")
    ax.set_xlabel("trial")
    ax.set_ylabel(OBJECTIVE)
    if len(value) and np.all(value[np.isfinite(value)] > 0):
        ax.set_yscale("log")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    ax.set_title("optimisation history")
    return save_png(fig, path)


def write_report(lines: list[str], best: FrozenTrial | None, default: FrozenTrial | None,
                 params: tuple[Param, ...], figure: Path, path: Path) -> Path:  # fmt: skip
    """report.html: the summary `lines`, the best parameters beside the defaults and ranges, and
    the history figure."""
    markdown = [*lines, "", "## Parameters", ""]
    markdown += ["| parameter | range (log-uniform) | default | best |", "|---|---|---|---|"]
    for p in params:
        d = _value(default, p.name)
        b = _value(best, p.name)
        markdown.append(f"| `{p.name}` | {p.low:g} … {p.high:g} | {d} | {b} |")
    markdown += ["", "## Optimisation history", "", f"![optimisation history]({figure.name})", ""]
    title = lines[0].lstrip("# ")
    return write_html("\n".join(markdown), title, {figure.name: figure}, path)


def _value(trial: FrozenTrial | None, name: str) -> str:
    if trial is None:
        return "–"
    value = float(trial.params[name])
    digits = max(0, 3 - int(math.floor(math.log10(abs(value)))) - 1) if value else 3
    return fixed(value, digits)


def summary(controller: str, best: FrozenTrial | None, default: FrozenTrial | None,
            trials: int, cells: list[str], runs: int, seed: int) -> list[str]:  # fmt: skip
    """The report's head and the command's summary line (the last)."""
    where = f"{', '.join(cells)}, {runs} runs per cell (bench seed {seed})"
    lines = [f"# nnpid tune: {controller}", "", f"{trials} finished trials on {where}.", ""]
    if best is None:
        lines.append(f"No trial ran without a failure: no best {controller} gains.")
        return lines
    value = float(best.value)  # type: ignore[arg-type]  # a finished trial has its value
    text = f"best {OBJECTIVE}: {value:.4g} (trial {best.number}, 0 failures)"
    if default is not None:
        base = float(default.value)  # type: ignore[arg-type]
        change = 100 * (value - base) / base
        text += f", default {default.value:.4g} ({change:+.1f} %)"
    lines.append(text)
    return lines
