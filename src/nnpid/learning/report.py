"""report.html of `nnpid train`: learning curves, the learned map beside the teacher's, R².

Written as markdown and rendered by report/html.py into the reports' one template; the figures
(report/plotting.py's object API) are embedded as PNG data, so the page stands alone.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from nnpid.controllers.pid_tv import pid_law
from nnpid.learning.dataset import DataSet
from nnpid.learning.model import INPUTS, Model
from nnpid.learning.train import History
from nnpid.report.html import write_html
from nnpid.report.plotting import new_figure, png_bytes

# Slices of the map: (label, swept input, its range, output index, V_d, Ω_d).
SLICES = (
    ("u₁ against e_x", 0, 0.2, 0),
    ("u₂ against e_y", 1, 0.3, 1),
    ("u₂ against e_θ", 2, 0.5, 1),
)
FEEDFORWARD = ((0.3, 0.0), (0.15, 0.6))
DPI = 100


def learning_curves(history: History) -> Figure:
    fig = new_figure((7, 3.5), dpi=DPI)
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
    fig = new_figure((10, 3.4), dpi=DPI)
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
    fig = new_figure((7, 3.4), dpi=DPI)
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
    """`path` (report.html): the network, its held-out R², the three figures, the data set and
    the training settings."""
    doc = model.document()
    validation = doc["validation"]
    figures = {
        "Learning curves": learning_curves(history),
        "The learned map beside the teacher's (other inputs zero)": map_slices(model),
        "Network against teacher on held-out trajectories": parity(model, valid),
    }
    r2 = ", ".join(f"{n}: {v:.5f}" for n, v in zip(("u₁", "u₂"), validation["r2"], strict=True))
    parts = [
        "# nnpid train",
        f"Network {' - '.join(map(str, model.network.sizes))} "
        f"({', '.join(model.network.activations)}), imitating the PID-TV. "
        f"Held-out R² against the teacher: {r2}. Validation loss {validation['loss']:.3g}. "
        f"{len(history.train_loss)} epochs in {len(history.samples)} rounds "
        f"(data set sizes per round: {history.samples}); wall time {history.seconds:.1f} s.",
    ]
    media: dict[str, Path | bytes] = {}
    for i, (title, fig) in enumerate(figures.items()):
        media[f"figure{i}.png"] = png_bytes(fig)
        parts += [f"## {title}", f"![{title}](figure{i}.png)"]
    for title, key in (("Data set", "dataset"), ("Training settings", "training")):
        parts += [f"## {title}", "```json\n" + json.dumps(doc[key], indent=1) + "\n```"]
    write_html("\n\n".join(parts) + "\n", "nnpid train", media, path)
