"""Figures 3-12 of the paper drawn from a :class:`~nnpid.experiment.Reproduction`.

Each ``figNN`` function returns a fresh :class:`matplotlib.figure.Figure` (no pyplot, no global
state). Figures 4-7 (training) use the full NN simulations in ``repro.runs`` so learning over
every lap is visible; Figures 8-12 use the reported evaluations (``repro.evaluations``), plotted
against the time into the reported lap. A figure whose data is missing is drawn as a labelled
placeholder so a report always has all eleven. Their titles carry no number: the report numbers
its figures in their captions (and gives the paper's number there when it compares with it).
:func:`write_figures` saves them as PNGs with no metadata, so the same data gives byte-identical
files.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib import rcParams
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.ticker import ScalarFormatter

from nnpid import paper as published
from nnpid.experiment import Evaluation, Reproduction
from nnpid.report.plotting import new_figure, save_png
from nnpid.report.tables import PARTS, primary_name
from nnpid.sim import Run
from nnpid.trajectory.points import RECORDING_POINTS

# NN simulations (all laps) used for the training figures, in order of preference.
NN_RUNS = ("nn_pid", "nn_pid_paper")
# Evaluations drawn faintly behind the primary one in Figure 9.
COMPARED = ("pid_tv", "kanayama", "nn_pid_paper")
COST_FLOOR = 1e-12  # Figure 4's log axis: E = 0 is drawn at this value
COINCIDENT_M = 1e-6  # points closer than this share one label (A1 = A14 of a closed path)
BOUND_SCALE = 10  # Figure 11: a paper bound this many times beyond the data is off scale
ZOOM_FACTOR = 6  # Figure 8's zoom shows ± this many times the largest error ...
ZOOM_MIN_HALF_WIDTH_M = 1e-3  # ... but at least ± 1 mm
# Distinct colours for the other controllers (blue: the primary one, orange: the desired path).
OTHER_COLORS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
                "tab:olive", "tab:cyan", "black", "gold", "lime", "navy")  # fmt: skip
MERGE_LABELS = 0.02  # direction-change numbers closer than this share of the time axis: one label
BAND = {"lw": 5.0, "alpha": 0.35, "solid_capstyle": "butt"}  # a desired signal: wide pale band
DESIRED, ACTUAL = "tab:red", "tab:blue"  # Figures 10-12: desired red, actual blue (paper §5.2)
SMALL = 7  # legend font size for many-line figures

Maker = Callable[[Reproduction], Figure]
LegendLoc = Literal["upper right", "outside"]
Signal = tuple[str, np.ndarray, str]  # (label, values, colour)


# --- helpers -------------------------------------------------------------------------------------


def _new(size: tuple[float, float] = (8.0, 4.5)) -> Figure:
    return new_figure(size)


def _axes(fig: Figure, nrows: int = 1, ncols: int = 1, sharex: bool = False) -> list[Axes]:
    grid = fig.subplots(nrows, ncols, squeeze=False, sharex=sharex)
    return [ax for row in grid for ax in row]


def _text(label: str) -> str:
    """A run name safe for matplotlib text (no accidental mathtext)."""
    return label.replace("$", r"\$")


def _finish(
    ax: Axes,
    xlabel: str,
    ylabel: str,
    legend_loc: LegendLoc | None = "upper right",
    handles: Sequence[Artist] = (),
) -> None:
    """Labels, grid and (unless legend_loc is None) a legend of `handles` (legend proxies drawn
    before the axes' labelled artists) and of the labelled artists."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.4)
    entries = [*handles, *ax.get_legend_handles_labels()[0]]
    if legend_loc is None or not entries:
        return
    if legend_loc == "outside":
        ax.legend(handles=entries, loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=SMALL)
    else:
        ax.legend(handles=entries, loc=legend_loc, fontsize=SMALL, ncol=2)


def _lines(ax: Axes, t: np.ndarray, columns: np.ndarray, lw: float) -> list[str]:
    """Each column of `columns` against `t` in the colour cycle, as one LineCollection with the
    look of plotted lines (one Line2D per column cost about 1 ms each to add and draw: 256 of them
    in Figure 7b); returns the lines' colours."""
    cycle = rcParams["axes.prop_cycle"].by_key()["color"]
    colors = [cycle[i % len(cycle)] for i in range(columns.shape[1])]
    segments = np.stack([np.broadcast_to(t[:, None], columns.shape), columns], axis=-1)
    capstyle, joinstyle = rcParams["lines.solid_capstyle"], rcParams["lines.solid_joinstyle"]
    lines = LineCollection(list(segments.transpose(1, 0, 2)), colors=colors, linewidths=lw,
                           capstyle=capstyle, joinstyle=joinstyle)  # fmt: skip
    ax.add_collection(lines)
    ax.autoscale()  # as plot does (matplotlib < 3.11's add_collection leaves the view alone)
    return colors


def _placeholder(title: str, message: str) -> Figure:
    fig = _new(size=(8.0, 3.0))
    ax = _axes(fig)[0]
    ax.set_axis_off()
    ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes)
    fig.suptitle(title)
    return fig


def _groups(xy: np.ndarray) -> list[tuple[np.ndarray, list[int]]]:
    """Points grouped by position: (position, indices) for each distinct location, in order."""
    groups: list[tuple[np.ndarray, list[int]]] = []
    for i, p in enumerate(xy):
        match = next((g for g in groups if np.hypot(*(p - g[0])) <= COINCIDENT_M), None)
        if match is None:
            groups.append((p, [i]))
        else:
            match[1].append(i)
    return groups


def _lap_starts(run: Run) -> np.ndarray:
    starts: np.ndarray = run.t[1:][np.diff(run.lap) != 0]
    return starts


def _mark_laps(ax: Axes, run: Run) -> None:
    for i, t in enumerate(_lap_starts(run)):
        ax.axvline(t, color="0.3", ls=":", lw=1.0, label="lap boundary" if i == 0 else None)


def _lap_time(run: Run) -> np.ndarray:
    """Time into the reported lap (s): the evaluation's first sample is t = 0."""
    elapsed: np.ndarray = run.t - run.t[0]
    return elapsed


def _mark_points(axes: Sequence[Axes], ev: Evaluation) -> None:
    """Vertical lines at the direction-change points of `ev`, numbered above the first axes
    (points closer than MERGE_LABELS of the time axis share one label, "1,2")."""
    times = ev.table3[:, 1] - ev.run.t[0]
    segments = [((t, 0.0), (t, 1.0)) for t in times]  # x in data, y in axes coordinates
    for ax in axes:  # one collection, not a Line2D per point; within the data: no autoscale
        marks = LineCollection(segments, colors="0.5", linestyles="--", linewidths=0.7,
                               transform=ax.get_xaxis_transform())  # fmt: skip
        ax.add_collection(marks, autolim=False)
    top = axes[0]
    span = max(float(np.ptp(_lap_time(ev.run))), 1e-9)
    groups: list[list[int]] = []
    for i, t in enumerate(times):
        if groups and t - times[groups[-1][0]] <= MERGE_LABELS * span:
            groups[-1].append(i)
        else:
            groups.append([i])
    for group in groups:
        text = ",".join(str(i + 1) for i in group)
        at = float(np.mean(times[group]))
        top.text(at, 1.01, text, transform=top.get_xaxis_transform(), ha="center", fontsize=8)


def _plain_numbers(ax: Axes) -> None:
    """Tick labels without an offset or a ×10ⁿ text above the axes (it would collide with the
    point numbers there): the signals are drawn in units that keep the numbers short."""
    formatter = ScalarFormatter(useOffset=False)
    formatter.set_powerlimits((-9, 9))
    ax.yaxis.set_major_formatter(formatter)


def _nn_run_name(repro: Reproduction) -> str | None:
    """The NN simulation whose parameter history Figures 5-7 show."""
    return next((n for n in NN_RUNS if n in repro.runs and "params" in repro.runs[n].extra), None)


# --- Figure 3 ------------------------------------------------------------------------------------


def _label_groups(ax: Axes, xy: np.ndarray, names: Sequence[str], **style: Any) -> None:
    """Annotate each distinct location once, joining the names of coincident points."""
    for position, members in _groups(xy):
        text = "/".join(names[i] for i in members)
        ax.annotate(text, tuple(position), textcoords="offset points", **style)


def fig03(repro: Reproduction, source: str = "way-points") -> Figure:
    """Figure 3: the desired trajectory ξ with its way-points A_i (`source`: what they are, e.g.
    "Table 2") and the Table 3 points."""
    ref = repro.reference
    fig = _new(size=(8.0, 5.0))
    ax = _axes(fig)[0]
    ax.plot(ref.pose[:, 0], ref.pose[:, 1], color=DESIRED, lw=2, label="desired trajectory ξ")
    points = np.asarray(repro.points, dtype=float)[:, :2]
    if len(points) > RECORDING_POINTS:  # a recording: its points, unlabelled
        ax.plot(points[:, 0], points[:, 1], "k.", ms=1, label=f"recorded points ({len(points)})")
    else:
        ax.plot(points[:, 0], points[:, 1], "ks", ms=5, label=f"interpolation points ({source})")
        _label_groups(ax, points, [f"A{i + 1}" for i in range(len(points))], xytext=(5, 5))
    idx = np.unique(np.concatenate([[0], ref.direction_changes(), [ref.n_samples - 1]]))
    marks = ref.pose[idx, :2]
    ax.plot(marks[:, 0], marks[:, 1], "o", color=ACTUAL, ms=6, label="direction changes")
    box = {"boxstyle": "circle,pad=0.2", "fc": "white", "ec": ACTUAL}
    names = [str(i + 1) for i in range(len(idx))]
    if len(marks) <= RECORDING_POINTS:
        _label_groups(ax, marks, names, xytext=(-14, -14), fontsize=8, color=ACTUAL, bbox=box)
    ax.set_aspect("equal", adjustable="datalim")
    _finish(ax, "x (m)", "y (m)", legend_loc=None)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=SMALL)
    n = len(points)
    what = f"{n} recorded points" if n > RECORDING_POINTS else f"A1–A{n}"
    fig.suptitle(f"Desired trajectory of the DDMR (NURBS through {what})")
    return fig


# --- Figures 4-7: training -----------------------------------------------------------------------


def fig04(repro: Reproduction) -> Figure:
    """Figure 4: the cost E = ½‖u_m − u_n‖² (eq. 11) of every NN run over time, log scale."""
    title = "Cost function E of the online training"
    names = [n for n in NN_RUNS if n in repro.runs and "cost" in repro.runs[n].extra]
    if not names:
        return _placeholder(title, "no NN-PID run in this reproduction")
    fig = _new()
    ax = _axes(fig)[0]
    for name in names:
        run = repro.runs[name]
        cost = np.maximum(np.asarray(run.extra["cost"], dtype=float), COST_FLOOR)
        ax.plot(run.t, cost, lw=0.8, label=_text(name))
    _mark_laps(ax, repro.runs[names[0]])
    ax.set_yscale("log")
    _finish(ax, "t (s)", f"E (clipped at {COST_FLOOR:g})")
    fig.suptitle(title)
    return fig


MAX_LEGEND = 16  # a larger network's parameters (e.g. a warm start's 11-32-32-2) get no legend


def _parameter_figure(repro: Reproduction, title: str, panels: Sequence[tuple[str, str]]) -> Figure:
    """Parameters whose names start with each prefix (e.g. 'b1['), one panel per prefix, from
    the initial weights on (drawn at t = −Δt, before the first update, so its jump shows)."""
    run_name = _nn_run_name(repro)
    names = repro.parameter_names
    if run_name is None or repro.runs[run_name].extra["params"].shape[1] != len(names):
        return _placeholder(title, "no NN-PID parameter history in this reproduction")
    run = repro.runs[run_name]
    t, values = run.t, run.extra["params"]
    initial = repro.initial_parameters.get(run_name)
    if initial is not None:
        t = np.concatenate([[run.t[0] - repro.reference.dt], run.t])
        values = np.vstack([initial, values])
    fig = _new(size=(8.0, 2.0 + 2.4 * len(panels)))
    axes = _axes(fig, len(panels), sharex=True)
    for ax, (prefix, panel_title) in zip(axes, panels, strict=True):
        cols = [i for i, n in enumerate(names) if n.startswith(prefix + "[")]
        colors = _lines(ax, t, values[:, cols], lw=0.9)
        _mark_laps(ax, run)
        ax.set_title(panel_title if len(cols) <= MAX_LEGEND else f"{panel_title} ({len(cols)})",
                     fontsize=10)  # fmt: skip
        legend: LegendLoc | None = "outside" if len(cols) <= MAX_LEGEND else None
        proxies = [Line2D([], [], color=color, lw=0.9, label=names[col])
                   for color, col in zip(colors, cols, strict=True)] if legend else []  # fmt: skip
        _plain_numbers(ax)
        _finish(ax, "t (s)" if ax is axes[-1] else "", "value (–)", legend, proxies)
    fig.suptitle(f"{title} ({_text(run_name)})")
    return fig


def fig05(repro: Reproduction) -> Figure:
    """Figure 5: biases b of (a) hidden layer 1, (b) hidden layer 2, (c) hidden layer 3."""
    panels = [
        ("b1", "(a) hidden layer 1: b1"),
        ("b2", "(b) hidden layer 2: b2"),
        ("b3", "(c) hidden layer 3 (output): b3"),
    ]
    return _parameter_figure(repro, "Bias vectors b updated online", panels)


def fig06(repro: Reproduction) -> Figure:
    """Figure 6: weights W of hidden layer 3 (the output layer) over time."""
    panels = [("W3", "hidden layer 3 (output): W3[neuron, input]")]
    return _parameter_figure(repro, "Weights W of hidden layer 3", panels)


def fig07a(repro: Reproduction) -> Figure:
    """Figure 7a: weights W of hidden layer 1 over time."""
    panels = [("W1", "hidden layer 1: W1[neuron, input]")]
    return _parameter_figure(repro, "Weights W of hidden layer 1", panels)


def fig07b(repro: Reproduction) -> Figure:
    """Figure 7b: weights W of hidden layer 2 over time."""
    panels = [("W2", "hidden layer 2: W2[neuron, input]")]
    return _parameter_figure(repro, "Weights W of hidden layer 2", panels)


# --- Figures 8-12: tracking ----------------------------------------------------------------------


def _draw_paths(
    ax: Axes,
    repro: Reproduction,
    primary: str | None,
    origin: np.ndarray | None = None,
    scale: float = 1.0,
) -> None:
    """The desired path (orange, as the paper) and every controller's last lap, each in its own
    colour, `primary` in bold blue.

    Positions are drawn as (xy - origin) * scale (the zoom panel uses millimetres).
    """
    shift = np.zeros(2) if origin is None else origin

    def draw(pose: np.ndarray, **style: Any) -> None:
        xy = (pose[:, :2] - shift) * scale
        ax.plot(xy[:, 0], xy[:, 1], **style)

    draw(repro.reference.pose, color="tab:orange", lw=3 if origin is None else 2, label="desired")
    others = [n for n in repro.evaluations if n != primary and not n.endswith(PARTS)]
    for i, name in enumerate(others):
        color = OTHER_COLORS[i % len(OTHER_COLORS)]
        draw(repro.evaluations[name].run.pose, color=color, lw=0.8, label=_text(name))
    if primary is not None:
        draw(
            repro.evaluations[primary].run.pose,
            color=ACTUAL,
            lw=1.6,
            zorder=3,
            label=_text(primary),
        )


def _zoom(ax: Axes, full: Axes, repro: Reproduction, name: str) -> None:
    """Zoom `ax` on the largest position error of evaluation `name`; box the zoom on `full`."""
    ev = repro.evaluations[name]
    delta = np.hypot(ev.run.e[:, 0], ev.run.e[:, 1])
    k = int(np.argmax(delta))
    desired, actual = ev.run.pose_d[k, :2], ev.run.pose[k, :2]
    half = max(ZOOM_FACTOR * delta[k], ZOOM_MIN_HALF_WIDTH_M)
    _draw_paths(ax, repro, name, origin=desired, scale=1e3)
    segment = (np.vstack([desired, actual]) - desired) * 1e3
    ax.plot(segment[:, 0], segment[:, 1], "k-", marker="o", ms=3, lw=1.2, zorder=4)
    label = f"max δ = {delta[k] * 1e3:.3g} mm,\n{_lap_time(ev.run)[k]:.1f} s into the lap"
    box = {"fc": "white", "ec": "0.7"}
    ax.text(0.03, 0.03, label, transform=ax.transAxes, fontsize=8, bbox=box)
    ax.set_xlim(-half * 1e3, half * 1e3)
    ax.set_ylim(-half * 1e3, half * 1e3)
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(
        f"zoom on the largest error of {_text(name)}\nat (x₀, y₀) = ({desired[0]:.3f} m, "
        f"{desired[1]:.3f} m)",
        fontsize=10,
    )
    _finish(ax, "x − x₀ (mm)", "y − y₀ (mm)", None)
    corner = (desired[0] - half, desired[1] - half)
    full.add_patch(Rectangle(corner, 2 * half, 2 * half, fill=False, ec="k", lw=1, zorder=5))


def fig08(repro: Reproduction) -> Figure:
    """Figure 8: the desired trajectory against the trajectory of every evaluated controller."""
    primary = primary_name(repro)
    fig = _new(size=(11.0, 5.5))
    axes = _axes(fig, 1, 2 if primary is not None else 1)
    _draw_paths(axes[0], repro, primary)
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].set_title("whole path", fontsize=10)
    _finish(axes[0], "x (m)", "y (m)", legend_loc=None)
    if primary is not None:
        _zoom(axes[1], axes[0], repro, primary)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=SMALL)
    fig.suptitle("Trajectory tracking of the DDMR: desired vs actual")
    return fig


def _same_laps(run: Run, like: Run) -> Run:
    """The samples of `run` in the laps `like` covers (all of `run` if it has none of them)."""
    mask = np.isin(run.lap, np.unique(like.lap))
    return run.select(mask) if mask.any() else run


def _draw_bound(ax: Axes, bound: float) -> None:
    """± the paper's bound; one more than ten times the data's range is noted, not drawn."""
    low, high = ax.get_ylim()
    visible = max(abs(low), abs(high)) * BOUND_SCALE >= bound
    for sign in (1, -1):
        label = f"paper bound ±{bound:g}" if sign > 0 else None
        ax.axhline(sign * bound, color="k", ls="-.", lw=0.8, label=label)
    if not visible:
        ax.set_ylim(low, high)
        ax.text(
            0.01,
            0.97,
            f"paper bound ±{bound:g} is off scale",
            transform=ax.transAxes,
            va="top",
            fontsize=SMALL,
        )


def _tracking_figure(
    repro: Reproduction,
    title: str,
    panels: Sequence[tuple[str, Callable[[Run], Sequence[Signal]]]],
    compared: Sequence[str] = (),
    bounds: Sequence[float] = (),
) -> Figure:
    """Panels of signals of the primary evaluation against the time into the reported lap.

    Each panel is (y label, signals) with signals(run) -> [(label, values, color)]; evaluations
    named in `compared` are drawn faintly behind over the same laps; bounds[i] adds ± the
    paper's bound to panel i.
    """
    name = primary_name(repro)
    if name is None:
        return _placeholder(title, "no evaluation in this reproduction")
    primary = repro.evaluations[name]
    fig = _new(size=(8.0, 1.5 + 2.3 * len(panels)))
    axes = _axes(fig, len(panels), sharex=True)
    faint = [
        (other, _same_laps(repro.evaluations[other].run, primary.run))
        for other in compared
        if other in repro.evaluations and other != name
    ]
    for i, (ax, (ylabel, signals)) in enumerate(zip(axes, panels, strict=True)):
        for j, (other, run) in enumerate(faint):
            color = OTHER_COLORS[j % len(OTHER_COLORS)]
            for label, values, _ in signals(run):
                line = f"{_text(other)}: {label}"
                ax.plot(_lap_time(run), values, color=color, lw=0.6, alpha=0.6, label=line)
        for label, values, color in signals(primary.run):
            style = BAND if color == DESIRED else {"lw": 1.0, "zorder": 3}
            ax.plot(_lap_time(primary.run), values, color=color, label=label, **style)
        if i < len(bounds):
            _draw_bound(ax, bounds[i])
        _plain_numbers(ax)
        _finish(ax, "time into the reported lap (s)" if ax is axes[-1] else "", ylabel)
    _mark_points(axes, primary)
    fig.suptitle(f"{title} ({_text(name)})")
    return fig


def fig09(repro: Reproduction) -> Figure:
    """Figure 9: position errors e_x, e_y (mm) and posture error e_θ (rad), eq. (3)."""
    panels = [
        ("$e_x$ (mm)", lambda r: [("$e_x$", r.e[:, 0] * 1e3, ACTUAL)]),
        ("$e_y$ (mm)", lambda r: [("$e_y$", r.e[:, 1] * 1e3, ACTUAL)]),
        (r"$e_\theta$ (rad)", lambda r: [(r"$e_\theta$", r.e[:, 2], ACTUAL)]),
    ]
    title = "Position and posture error of the DDMR"
    return _tracking_figure(repro, title, panels, compared=COMPARED)


def fig10(repro: Reproduction) -> Figure:
    """Figure 10: linear velocity V against V_d and angular velocity Ω against Ω_d."""
    panels = [
        ("V (m/s)", lambda r: [("$V_d$", r.v_d, DESIRED), ("$V$", r.v, ACTUAL)]),
        (
            r"$\Omega$ (rad/s)",
            lambda r: [(r"$\Omega_d$", r.omega_d, DESIRED), (r"$\Omega$", r.omega, ACTUAL)],
        ),
    ]
    return _tracking_figure(repro, "Linear and angular velocities of the DDMR", panels)


def fig11(repro: Reproduction, bounds: Sequence[float] = ()) -> Figure:
    """Figure 11: velocity errors V − V_d (mm/s) and Ω − Ω_d (mrad/s), with ± bounds[i] (SI:
    m/s, rad/s) on panel i (the paper's, in its comparison)."""
    panels = [
        ("$V - V_d$ (mm/s)", lambda r: [("$V - V_d$", 1e3 * (r.v - r.v_d), ACTUAL)]),
        (
            r"$\Omega - \Omega_d$ (mrad/s)",
            lambda r: [(r"$\Omega - \Omega_d$", 1e3 * (r.omega - r.omega_d), ACTUAL)],
        ),
    ]
    title = "Errors in linear and angular velocity"
    return _tracking_figure(repro, title, panels, bounds=[1e3 * b for b in bounds])


def fig12(repro: Reproduction) -> Figure:
    """Figure 12: desired (pale band) and realised (line) angular speeds of the left and right
    wheels, and realised − desired of both."""
    panels = [
        (
            r"$\omega_{left}$ (rad/s)",
            lambda r: [("desired", r.wheel_d[:, 0], DESIRED), ("actual", r.wheel[:, 0], ACTUAL)],
        ),
        (
            r"$\omega_{right}$ (rad/s)",
            lambda r: [("desired", r.wheel_d[:, 1], DESIRED), ("actual", r.wheel[:, 1], ACTUAL)],
        ),
        (
            "actual − desired (rad/s)",
            lambda r: [
                ("left", r.wheel[:, 0] - r.wheel_d[:, 0], "tab:green"),
                ("right", r.wheel[:, 1] - r.wheel_d[:, 1], "tab:purple"),
            ],
        ),
    ]
    return _tracking_figure(repro, "Angular velocities of the two wheels", panels)


# --- output --------------------------------------------------------------------------------------

FIGURES: dict[str, Maker] = {
    "fig03_desired_trajectory": fig03,
    "fig04_cost": fig04,
    "fig05_biases": fig05,
    "fig06_weights_layer3": fig06,
    "fig07a_weights_layer1": fig07a,
    "fig07b_weights_layer2": fig07b,
    "fig08_tracking": fig08,
    "fig09_errors": fig09,
    "fig10_velocities": fig10,
    "fig11_velocity_errors": fig11,
    "fig12_wheel_speeds": fig12,
}

# FIGURES' stems from the costliest to draw to the cheapest, as measured at bfc8bc8 (CPU seconds
# on `reproduce`'s data, benchmarks/bench_figures.py; later changes moved some): a pool handed
# them in this order ends sooner.
COSTLIEST_FIRST = (
    "fig05_biases",
    "fig09_errors",
    "fig12_wheel_speeds",
    "fig08_tracking",
    "fig11_velocity_errors",
    "fig10_velocities",
    "fig07b_weights_layer2",
    "fig07a_weights_layer1",
    "fig04_cost",
    "fig03_desired_trajectory",
    "fig06_weights_layer3",
)


# The same figures in the paper comparison: its Table 2 named, its bounds drawn.
PAPER_BOUNDS = (published.MAX_LINEAR_VELOCITY_ERROR_MPS, published.MAX_ANGULAR_VELOCITY_ERROR_RADPS)
PAPER_FIGURES: dict[str, Maker] = {
    "fig03_desired_trajectory": partial(fig03, source="Table 2"),
    "fig11_velocity_errors": partial(fig11, bounds=PAPER_BOUNDS),
}


def write_figure(repro: Reproduction, stem: str, path: Path, paper: bool = False) -> None:
    """Draw figure `stem` of FIGURES (of PAPER_FIGURES with `paper`) and save it as a PNG at
    `path` (no metadata)."""
    maker = PAPER_FIGURES.get(stem, FIGURES[stem]) if paper else FIGURES[stem]
    save_png(maker(repro), path)


def write_figures(repro: Reproduction, out_dir: Path, paper: bool = False) -> dict[str, Path]:
    """Write Figures 3-12 as ``<stem>.png`` into `out_dir`; returns {stem: path} in paper order."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    for stem in FIGURES:
        write_figure(repro, stem, out_dir / f"{stem}.png", paper)
        written[stem] = out_dir / f"{stem}.png"
    return written
