"""Pure functions of a finished single-robot :class:`~nnpid.sim.Run` (never re-simulating).

Position error δ = sqrt(e_x² + e_y²) (Table 3), heading error |e_θ| (wrapped), velocity errors
|V - V_d| and |Ω - Ω_d| (Figure 11), wheel-speed error (Figure 12).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nnpid.sim import Run


@dataclass(frozen=True)
class Metrics:
    max_position_error_m: float
    rms_position_error_m: float
    max_heading_error_rad: float
    max_linear_velocity_error_mps: float
    max_angular_velocity_error_radps: float
    max_wheel_speed_error_radps: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def position_error(run: Run) -> np.ndarray:
    """δ_k = sqrt(e_x² + e_y²) in metres."""
    delta: np.ndarray = np.hypot(run.e[..., 0], run.e[..., 1])
    return delta


def core_metrics(run: Run) -> dict[str, np.ndarray]:
    """The fields of :class:`Metrics` for every robot of `run`: arrays of its leading shape
    (() for one robot, (M,) for a batch), the one definition the reports and the bench use."""
    delta = position_error(run)
    return {
        "max_position_error_m": delta.max(axis=-1),
        "rms_position_error_m": np.sqrt(np.mean(delta**2, axis=-1)),
        "max_heading_error_rad": np.abs(run.e[..., 2]).max(axis=-1),
        "max_linear_velocity_error_mps": np.abs(run.v - run.v_d).max(axis=-1),
        "max_angular_velocity_error_radps": np.abs(run.omega - run.omega_d).max(axis=-1),
        "max_wheel_speed_error_radps": np.abs(run.wheel - run.wheel_d).max(axis=(-2, -1)),
    }


def summarize(run: Run) -> Metrics:
    """The metrics of a single-robot run."""
    return Metrics(**{name: float(value) for name, value in core_metrics(run).items()})


def direction_change_table(run: Run, indices: np.ndarray) -> np.ndarray:
    """Table 3: rows (sample index, t, e_x, e_y, δ) with errors in millimetres.

    `indices` are the samples where the path changes turning direction; the first and last
    samples of the run are added as the table's first and last points, as in the paper.
    """
    idx = np.unique(np.concatenate([[0], np.asarray(indices, dtype=int), [len(run.t) - 1]]))
    ex, ey = run.e[idx, 0] * 1e3, run.e[idx, 1] * 1e3
    return np.column_stack([idx, run.t[idx], ex, ey, np.hypot(ex, ey)])


def settling_index(signal: np.ndarray, threshold: float) -> np.ndarray:
    """Per row of `signal` (..., K): the first sample after which |signal| stays below
    `threshold`, the last one above it plus one (0 if none is above; K if the last is)."""
    above = np.abs(signal) >= threshold
    k = above.shape[-1]
    last_above = np.where(above.any(axis=-1), k - 1 - np.argmax(above[..., ::-1], axis=-1), -1)
    start: np.ndarray = last_above + 1
    return start


def settling_time(t: np.ndarray, signal: np.ndarray, threshold: float) -> float | None:
    """First time after which |signal| stays below `threshold` (None if it never settles)."""
    start = int(settling_index(signal, threshold))
    return float(t[start]) if start < len(t) else None
