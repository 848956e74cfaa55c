"""The [train] section: how `nnpid train` builds its data set and fits the network."""

from __future__ import annotations

import math
from dataclasses import dataclass

from nnpid.controllers.mlp import ACTIVATIONS
from nnpid.plants.disturbances import DISTURBANCES
from nnpid.trajectory.paths import PATHS

TRAIN_PATH_SEED = 2000  # random_closed seeds of the training-only paths (the suite's: 1000-1009)


@dataclass(frozen=True)
class TrainSettings:
    """Defaults: docs/training.md.

    Data set. paths, disturbances: each pair is one rollout of `robots` robots over `laps`
    laps (one pass of an open path) on the kinematic plant with that disturbance.
    offset_fraction: share of robots starting off the path, uniformly within
    max_offset = (lateral m, along-track m, heading rad). command_noise: standard deviation
    (m/s, rad/s) of Gaussian noise added to the driven command of every other robot.
    random_paths: n more closed random paths (trajectory/paths.py `random_closed`, seeds
    TRAIN_PATH_SEED + i), not in the bench suite, so that every suite path but `paths` stays
    unseen. dagger_rounds: rounds after the first (teacher-driven) one in which the current network
    drives and the teacher labels. stride: keep every stride-th sample of a rollout.
    Fit. hidden, activations: the network between its 11 inputs and 2 outputs.
    Adam (learning_rate, β = 0.9, 0.999), mini-batches of batch_size, at most `epochs`
    epochs per round, stopped after `patience` epochs without a better validation loss (the
    best weights are kept). recorded_epochs, recorded_patience: the same two for a data set of
    recordings (`--from`): ~6 000 recorded pairs make ~12 Adam steps an epoch against ~155 for
    a simulated round, so the fit needs more epochs to converge (docs/recording.md).
    validation_fraction: share of robot trajectories held out.
    relative_floor: the loss weights each sample by 1 / (‖u_m / u_max‖ + floor)², so small
    corrections near the path are fitted to the same relative accuracy as large ones.
    """

    paths: tuple[str, ...] = (
        "paper", "circle", "lemniscate", "s_curve", "random_0", "random_1", "random_2",
    )  # fmt: skip
    disturbances: tuple[str, ...] = (
        "nominal", "mismatch", "latency", "slip", "combined", "offset",
    )  # fmt: skip
    random_paths: int = 2
    robots: int = 12
    laps: int = 1
    offset_fraction: float = 0.5
    max_offset: tuple[float, float, float] = (0.25, 0.1, 0.4)
    command_noise: tuple[float, float] = (0.02, 0.1)
    dagger_rounds: int = 2
    stride: int = 2
    hidden: tuple[int, ...] = (32, 32)
    activations: tuple[str, ...] = ("tanh", "tanh", "linear")
    batch_size: int = 512
    learning_rate: float = 0.003
    epochs: int = 30
    patience: int = 6
    recorded_epochs: int = 400
    recorded_patience: int = 30
    validation_fraction: float = 0.2
    relative_floor: float = 0.05

    def __post_init__(self) -> None:
        unknown = [p for p in self.paths if p not in PATHS]
        if unknown or not self.paths:
            raise ValueError(
                f"train.paths: unknown {unknown or 'empty list'} (one of {', '.join(PATHS)})"
            )
        unknown = [d for d in self.disturbances if d not in DISTURBANCES]
        if unknown or not self.disturbances:
            raise ValueError(
                f"train.disturbances: unknown {unknown or 'empty list'} "
                f"(one of {', '.join(DISTURBANCES)})"
            )
        for name in ("robots", "laps", "stride", "batch_size", "epochs", "patience",
                     "recorded_epochs", "recorded_patience"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        if self.random_paths < 0:
            raise ValueError(f"train.random_paths must be >= 0, got {self.random_paths}")
        if self.dagger_rounds < 0:
            raise ValueError(f"train.dagger_rounds must be >= 0, got {self.dagger_rounds}")
        if not 0 <= self.offset_fraction <= 1:
            raise ValueError(f"train.offset_fraction must be in [0, 1], got {self.offset_fraction}")
        if not 0 < self.validation_fraction < 1:
            raise ValueError(
                f"train.validation_fraction must be in (0, 1), got {self.validation_fraction}"
            )
        for name in ("max_offset", "command_noise"):
            if not all(math.isfinite(x) and x >= 0 for x in getattr(self, name)):
                raise ValueError(f"train.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("learning_rate", "relative_floor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"train.{name} must be positive, got {value!r}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"train.hidden must be positive layer sizes, got {self.hidden}")
        if len(self.activations) != len(self.hidden) + 1:
            raise ValueError(f"train.activations needs {len(self.hidden) + 1} names")
        for name in self.activations:
            if name not in ACTIVATIONS:
                raise ValueError(
                    f"train.activations: unknown {name!r} (one of {sorted(ACTIVATIONS)})"
                )
