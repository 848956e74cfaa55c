"""A recording: the pose a robot had, the commands it was given and the reference it followed.

This is the paper's "manual control signals" (§3) as data: the label of eq. (12),
u_m = (V_d - V, Ω_d - Ω), comes from the recorded commands instead of a teacher running live.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nnpid.sim import Run

MIN_SAMPLES = 10  # fewer samples than this is not a recording worth learning from

# Field names of the scalar signals (pose and pose_d are split into x, y, theta components so
# that a reader can name the column or topic behind every number).
SIGNALS = ("t", "x", "y", "theta", "v", "omega", "x_d", "y_d", "theta_d", "v_d", "omega_d")


class RecordingError(ValueError):
    """A recording's signal `signal` (one of :data:`SIGNALS`) is unusable; readers re-raise it
    naming the column or topic the signal came from."""

    def __init__(self, signal: str, problem: str) -> None:
        super().__init__(f"recording.{signal}: {problem}")
        self.signal = signal
        self.problem = problem


@dataclass(frozen=True)
class Recording:
    """K samples of one robot, SI units, REP-103 frames (x forward, y left, θ counter-clockwise).

    t: time stamps in s, strictly increasing. pose: (K, 3) x, y in m and θ in rad of the robot
    (base_link in odom). v, omega: the commanded V in m/s and Ω in rad/s, held from t_k to
    t_k+1. pose_d: (K, 3) desired pose; v_d, omega_d: the feedforward of the reference.
    """

    t: np.ndarray
    pose: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    pose_d: np.ndarray
    v_d: np.ndarray
    omega_d: np.ndarray

    def __post_init__(self) -> None:
        columns = self.columns()
        n = len(self.t)
        for name, values in columns.items():
            if values.ndim != 1:
                raise RecordingError(
                    name, f"must be a sequence of numbers, got shape {values.shape}"
                )
            if len(values) != n:
                raise RecordingError(name, f"has {len(values)} samples, t has {n}")
        for name, values in columns.items():
            bad = np.flatnonzero(~np.isfinite(values))
            if len(bad):
                raise RecordingError(name, f"{values[bad[0]]} at sample {bad[0]} (t = "
                                     f"{self.t[bad[0]]:.9g} s)")  # fmt: skip
        check_stamps("t", self.t)

    def columns(self) -> dict[str, np.ndarray]:
        """Every signal of :data:`SIGNALS` as a 1-D float array (views, no copies)."""
        pose, pose_d = np.asarray(self.pose, dtype=float), np.asarray(self.pose_d, dtype=float)
        for name, value in (("pose", pose), ("pose_d", pose_d)):
            if value.ndim != 2 or value.shape[1] != 3:
                raise RecordingError(name, f"must have shape (K, 3), got {value.shape}")
        parts = {"x": pose[:, 0], "y": pose[:, 1], "theta": pose[:, 2],
                 "x_d": pose_d[:, 0], "y_d": pose_d[:, 1], "theta_d": pose_d[:, 2]}  # fmt: skip
        return {
            name: parts[name] if name in parts else np.asarray(getattr(self, name), dtype=float)
            for name in SIGNALS
        }

    @property
    def n_samples(self) -> int:
        return len(self.t)

    @staticmethod
    def from_columns(columns: dict[str, np.ndarray]) -> Recording:
        """A recording from the signals of :data:`SIGNALS`; headings are unwrapped."""
        c = {name: np.asarray(columns[name], dtype=float) for name in SIGNALS}
        lengths = {len(values) for values in c.values()}
        if len(lengths) > 1:  # name the first signal whose length differs from t's
            odd = next(name for name in SIGNALS if len(c[name]) != len(c["t"]))
            raise RecordingError(odd, f"has {len(c[odd])} samples, t has {len(c['t'])}")
        return Recording(
            t=c["t"],
            pose=np.column_stack([c["x"], c["y"], _unwrap(c["theta"])]),
            v=c["v"],
            omega=c["omega"],
            pose_d=np.column_stack([c["x_d"], c["y_d"], _unwrap(c["theta_d"])]),
            v_d=c["v_d"],
            omega_d=c["omega_d"],
        )


def check_stamps(signal: str, t: np.ndarray) -> None:
    """Time stamps must be finite, strictly increasing and at least MIN_SAMPLES of them."""
    if len(t) < MIN_SAMPLES:
        raise RecordingError(signal, f"too short: {len(t)} samples, at least {MIN_SAMPLES} needed")
    bad = np.flatnonzero(~np.isfinite(t))
    if len(bad):
        raise RecordingError(signal, f"time stamp {t[bad[0]]} at sample {bad[0]}")
    step = np.diff(t)
    if np.any(step <= 0):
        k = int(np.flatnonzero(step <= 0)[0])
        kind = "repeated" if step[k] == 0 else "not increasing (unsorted)"
        raise RecordingError(
            signal, f"time stamps {kind}: {t[k]:.9g} s at sample {k}, {t[k + 1]:.9g} s at {k + 1}"
        )


def _unwrap(theta: np.ndarray) -> np.ndarray:
    """Headings made continuous (a NaN stays where it is, for the validation to report)."""
    if not np.all(np.isfinite(theta)):
        return theta
    return np.unwrap(theta)


def from_run(run: Run) -> Recording:
    """The recording of a single-robot :class:`~nnpid.sim.Run` (its true pose and commands)."""
    if run.n_robots != 1:
        raise ValueError(f"a recording holds one robot; run {run.name!r} has {run.n_robots}")
    return Recording(
        t=run.t, pose=run.pose, v=run.v, omega=run.omega,
        pose_d=run.pose_d, v_d=run.v_d, omega_d=run.omega_d,
    )  # fmt: skip


def describe(rec: Recording) -> str:
    """One line: samples, duration, period and the recorded tracking error δ (eq. 3)."""
    delta = np.hypot(*(rec.pose_d[:, :2] - rec.pose[:, :2]).T)
    return (
        f"{rec.n_samples} samples over {rec.t[-1] - rec.t[0]:.6g} s (median Δt "
        f"{np.median(np.diff(rec.t)):.6g} s); max δ {delta.max() * 1e3:.4g} mm, "
        f"RMS δ {np.sqrt(np.mean(delta**2)) * 1e3:.4g} mm; max |V| {np.abs(rec.v).max():.4g} m/s, "
        f"max |Ω| {np.abs(rec.omega).max():.4g} rad/s"
    )
