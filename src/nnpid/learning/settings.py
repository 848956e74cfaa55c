"""The [train] section: how `nnpid train` builds its data set and fits the network."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field
from pydantic.dataclasses import dataclass

from nnpid.controllers.mlp import check_layers
from nnpid.names import DISTURBANCES
from nnpid.trajectory.paths import PATHS
from nnpid.validation import STRICT, Count, Fraction, NonNegative, NonNegativeInt, Positive

TRAIN_PATH_SEED = 2000  # random_closed seeds of the training-only paths (the suite's: 1000-1009)


@dataclass(frozen=True, config=STRICT)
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
    random_paths: NonNegativeInt = 2
    robots: Count = 12
    laps: Count = 1
    offset_fraction: Fraction = 0.5
    max_offset: tuple[NonNegative, NonNegative, NonNegative] = (0.25, 0.1, 0.4)
    command_noise: tuple[NonNegative, NonNegative] = (0.02, 0.1)
    dagger_rounds: NonNegativeInt = 2
    stride: Count = 2
    hidden: Annotated[tuple[Count, ...], Field(min_length=1)] = (32, 32)
    activations: tuple[str, ...] = ("tanh", "tanh", "linear")
    batch_size: Count = 512
    learning_rate: Positive = 0.003
    epochs: Count = 30
    patience: Count = 6
    recorded_epochs: Count = 400
    recorded_patience: Count = 30
    validation_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.2
    relative_floor: Positive = 0.05

    def __post_init__(self) -> None:
        for key, names, valid in (("paths", self.paths, PATHS),
                                  ("disturbances", self.disturbances, DISTURBANCES)):  # fmt: skip
            unknown = [name for name in names if name not in valid]
            if unknown or not names:
                raise ValueError(f"{key}: got {list(names)}; expected names from "
                                 f"{', '.join(valid)}")  # fmt: skip
        check_layers(self.hidden, self.activations)
