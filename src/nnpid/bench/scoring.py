"""Per-run scores of a batch Run (M robots): the core metrics plus the bench's own.

Core (:func:`nnpid.metrics.core_metrics`, per robot): max and RMS δ, max |e_θ|, max |V − V_d|,
max |Ω − Ω_d|, max wheel-speed error. Bench: settling time (δ below the suite's threshold for
good), RMS δ after settling, max δ over the final window (the last lap of a closed path, the
second half of an open one: the steady tracking quality, the same window for every controller),
control effort Σ|ΔV| and Σ|ΔΩ|, the fraction of samples whose commanded wheel speeds exceed the
suite's limit, and the failure flag with its reason.
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from nnpid.bench.suite import Suite
from nnpid.metrics import Metrics, core_metrics, settling_index
from nnpid.robot import Robot
from nnpid.sim import Run

METRICS = (
    *(f.name for f in fields(Metrics)),
    "settling_time_s",
    "rms_position_error_settled_m",
    "max_position_error_final_m",
    "control_effort_v_mps",
    "control_effort_omega_radps",
    "saturated_fraction",
)


def score(run: Run, robot: Robot, suite: Suite) -> tuple[dict[str, np.ndarray], list[str]]:
    """Each metric of METRICS as an (M,) array, and each robot's failure reason ('' if none).

    A run fails when δ ever exceeds suite.failure_threshold, any signal is not finite, or the
    controller reports a solver failure (telemetry ``solver_failed``; the bench simulates
    without telemetry, which only the Python path records then: runner.run_unit). A run that
    never settles has NaN settling time and NaN RMS δ after settling.
    """
    if run.n_robots == 1:
        run = _as_batch(run)
    with np.errstate(invalid="ignore", over="ignore"):
        delta = np.hypot(run.e[..., 0], run.e[..., 1])  # (M, K)
        wheel_cmd = robot.wheel_speeds(run.v, run.omega)  # (M, K, 2)
        k = delta.shape[1]
        start = settling_index(delta, suite.settle_threshold)
        settled = start < k
        after = np.arange(k)[None, :] >= start[:, None]
        nan = np.full(len(delta), np.nan)
        settled_sq = np.where(after, delta, 0.0) ** 2
        metrics = {
            **core_metrics(run),
            "settling_time_s": np.where(settled, run.t[np.minimum(start, k - 1)] - run.t[0], nan),
            "rms_position_error_settled_m": np.where(
                settled, np.sqrt(settled_sq.sum(axis=1) / np.maximum(k - start, 1)), nan
            ),
            "max_position_error_final_m": delta[:, final_window(run.lap)].max(axis=1),
            "control_effort_v_mps": np.abs(np.diff(run.v, axis=1)).sum(axis=1),
            "control_effort_omega_radps": np.abs(np.diff(run.omega, axis=1)).sum(axis=1),
            "saturated_fraction": (np.abs(wheel_cmd) > suite.wheel_speed_limit)
            .any(axis=2)
            .mean(axis=1),
        }
    finite = np.isfinite(run.pose).all(axis=(1, 2))
    finite &= np.isfinite(run.v).all(axis=1) & np.isfinite(run.omega).all(axis=1)
    flags = run.extra.get("solver_failed", np.zeros((len(delta), k), dtype=bool))
    solver_failed: np.ndarray = np.asarray(np.asarray(flags).reshape(len(delta), -1).any(axis=1))
    reasons = []
    for i in range(len(delta)):
        if not finite[i]:
            reasons.append("non-finite state or command")
        elif solver_failed[i]:
            reasons.append("solver failure")
        elif metrics["max_position_error_m"][i] > suite.failure_threshold:
            reasons.append(f"lost the path (max δ {metrics['max_position_error_m'][i]:.3g} m)")
        else:
            reasons.append("")
    return metrics, reasons


def final_window(lap: np.ndarray) -> np.ndarray:
    """The samples of the last lap (several laps), else of the second half of the run."""
    if lap.max() > lap.min():
        last_lap: np.ndarray = lap == lap.max()
        return last_lap
    return np.arange(len(lap)) >= len(lap) // 2


def _as_batch(run: Run) -> Run:
    """A single-robot Run with a leading robot axis of length 1."""
    per_robot = ("pose", "e", "e_r", "v", "omega", "wheel")
    changes: dict[str, object] = {n: getattr(run, n)[None] for n in per_robot}
    changes["extra"] = {key: value[None] for key, value in run.extra.items()}
    return replace(run, **changes)  # type: ignore[arg-type]
