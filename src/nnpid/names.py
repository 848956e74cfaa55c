"""The names the command line offers as choices, importable without numpy (``nnpid --help``).

Each list is the one its module uses (DISTURBANCES, EXPORT_FORMATS), or names the keys of a
table that needs heavy imports to build (PATH_NAMES: trajectory/paths.py's PATHS;
PHYSICS_SCENARIO_NAMES: plants/mujoco.py's PHYSICS_SCENARIOS; EXPORT_PRECISIONS:
export/files.py's PRECISIONS), checked equal by tests/test_names.py.
"""

from __future__ import annotations

DISTURBANCES: tuple[str, ...] = (
    "nominal",
    "offset",
    "odometry_noise",
    "mismatch",
    "wheel_dynamics",
    "latency",
    "slip",
    "jitter",
    "combined",
)
"""The kinematic plant's disturbances (plants/disturbances.py), the bench's disturbance axis."""

PHYSICS_SCENARIO_NAMES: tuple[str, ...] = ("nominal", "payload", "low_friction", "force_limit")
"""The MuJoCo plant's physics scenarios (plants/mujoco.py)."""

PATH_NAMES: tuple[str, ...] = (
    "paper",
    "circle",
    "lemniscate",
    "s_curve",
    "tight_turn",
    *(f"random_{i}" for i in range(10)),
)
"""The benchmark's named paths (trajectory/paths.py)."""

EXPORT_FORMATS: tuple[str, ...] = ("json", "onnx", "c")
"""What `nnpid export` writes (export/files.py)."""

EXPORT_PRECISIONS: tuple[str, ...] = ("double", "single")
"""The number types of an export (export/files.py)."""

EXECUTORS: tuple[str, ...] = ("local", "dask")
"""Where a bench's or a tune's units run (executors.py): local processes or Dask distributed."""

TUNABLE: tuple[str, ...] = ("pid_tv", "nn_pid")
"""The controllers `nnpid tune` has a search space for (tuning/space.py's SPACES)."""
