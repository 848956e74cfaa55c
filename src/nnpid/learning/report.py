"""report.html of `nnpid train`: learning curves, the learned map beside the teacher's, R².

Figures use matplotlib's object API on the Agg canvas and are embedded as base64 PNG, so the
HTML file stands alone.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from nnpid.controllers.pid_tv import pid_law
from nnpid.learning.dataset import DataSet
from nnpid.learning.model import INPUTS, Model
from nnpid.learning.train import History

# Slices of the map: (label, swept input, its range, output index, V_d, Ω_d).
SLICES = (
    ("u₁ against e_x", 0, 0.2, 0),
    ("u₂ against e_y", 1, 0.3, 1),
    ("u₂ against e_θ", 2, 0.5, 1),
)
FEEDFORWARD = ((0.3, 0.0), (0.15, 0.6))


def _png(fig: Figure) -> str:
    buffer = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buffer, format="png", dpi=100)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def learning_curves(history: History) -> Figure:
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot()
    epochs = np.arange(1, len(history.train_loss) + 1)
    ax.semilogy(epochs, history.train_loss, label="training")
    ax.semilogy(epochs, history.validation_loss, label="validation (held-out trajectories)")
    rounds = np.asarray(history.round)
    for start in np.flatnonzero(np.diff(rounds)) + 1.5:
        ax.axvline(start, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("epoch (dashed: a DAgger round adds data)")
    ax.set_ylabel("weighted loss")
    ax.legend()
    return fig


def map_slices(model: Model) -> Figure:
    """The network's u beside the teacher's along one error input, the others zero."""
    fig = Figure(figsize=(10, 3.4), layout="constrained")
    for i, (title, column, extent, out) in enumerate(SLICES):
        ax = fig.add_subplot(1, len(SLICES), i + 1)
        sweep = np.linspace(-extent, extent, 201)
        for v_d, omega_d in FEEDFORWARD:
            raw = np.zeros((len(sweep), len(INPUTS)))
            raw[:, column] = sweep
            raw[:, 9], raw[:, 10] = v_d, omega_d
            u_max = np.asarray(model.teacher.u_max)
            teacher = np.clip(pid_law(model.teacher, raw[:, :3], raw[:, 3:6], raw[:, 6:9],
                                      v_d, omega_d), -u_max, u_max)  # fmt: skip
            net = np.clip(model.predict(raw), -u_max, u_max)
            line = ax.plot(sweep, teacher[:, out], lw=3, alpha=0.4,
                           label=f"teacher, V_d={v_d}, Ω_d={omega_d}")  # fmt: skip
            ax.plot(sweep, net[:, out], color=line[0].get_color(), lw=1, label="network")
        ax.set_title(title)
        ax.set_xlabel(INPUTS[column] + (" [rad]" if column == 2 else " [m]"))
        ax.set_ylabel("u₁ [m/s]" if out == 0 else "u₂ [rad/s]")
    fig.axes[0].legend(fontsize=7)
    return fig


def parity(model: Model, valid: DataSet) -> Figure:
    fig = Figure(figsize=(7, 3.4), layout="constrained")
    u_n = model.predict(valid.x)
    for out, unit in enumerate(("m/s", "rad/s")):
        ax = fig.add_subplot(1, 2, out + 1)
        ax.plot(valid.u_m[:, out], u_n[:, out], ".", ms=1, alpha=0.3)
        lim = np.abs(valid.u_m[:, out]).max()
        ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.5)
        ax.set_xlabel(f"teacher u_{out + 1} [{unit}]")
        ax.set_ylabel(f"network u_{out + 1} [{unit}]")
    fig.suptitle("held-out states")
    return fig


def write_report(model: Model, history: History, valid: DataSet, path: Path) -> None:
    doc = model.document()
    validation = doc["validation"]
    figures = {
        "Learning curves": learning_curves(history),
        "The learned map beside the teacher's (other inputs zero)": map_slices(model),
        "Network against teacher on held-out trajectories": parity(model, valid),
    }
    r2 = ", ".join(f"{n}: {v:.5f}" for n, v in zip(("u₁", "u₂"), validation["r2"], strict=True))
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>nnpid train</title>",
        "<style>body{font-family:sans-serif;max-width:1050px;margin:auto}"
        "pre{background:#f4f4f4;padding:8px;overflow:auto}</style></head><body>",
        "<h1>nnpid train</h1>",
        f"<p>Network {' - '.join(map(str, model.network.sizes))} "
        f"({', '.join(model.network.activations)}), imitating the PID-TV. "
        f"Held-out R² against the teacher: {r2}. Validation loss {validation['loss']:.3g}. "
        f"{len(history.train_loss)} epochs in {len(history.samples)} rounds "
        f"(data set sizes per round: {history.samples}); wall time {history.seconds:.1f} s.</p>",
    ]
    for title, fig in figures.items():
        parts.append(f"<h2>{html.escape(title)}</h2><img src='data:image/png;base64,{_png(fig)}'>")
    parts.append(
        "<h2>Data set</h2><pre>" + html.escape(json.dumps(doc["dataset"], indent=1)) + "</pre>"
    )
    settings = html.escape(json.dumps(doc["training"], indent=1))
    parts.append(f"<h2>Training settings</h2><pre>{settings}</pre></body></html>")
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
