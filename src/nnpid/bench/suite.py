"""Named, versioned scenario suites and the units of work they split into.

A suite crosses paths, disturbances and controllers; each (path, disturbance, controller) is a
cell, run for seeds 0 … N−1. Runs are simulated CHUNK at a time as one M-robot batch. A chunk's
batch seed depends on (seed, path, disturbance, chunk index) only, never on the controller, so
every controller meets exactly the same disturbance draws (a paired comparison), and on nothing
about how or in which order the bench is run, so results are byte-identical however it is
split over processes or interrupted.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from nnpid.controllers.registry import controller_names
from nnpid.names import DISTURBANCES, PATH_NAMES

if TYPE_CHECKING:  # the suites are importable without numpy (the command line's help)
    import numpy as np

    from nnpid.config import Config
    from nnpid.trajectory.reference import Reference


@dataclass(frozen=True)
class Suite:
    """What a bench runs and how it scores (docs/benchmark.md gives the reasons for each value).

    laps: laps per run on a closed path (an open path is driven once). chunk: runs per batch.
    settle_threshold: δ in m below which a run counts as settled for good (from the offset).
    failure_threshold: δ in m above which a run has failed (lost the path).
    wheel_speed_limit: |ω_wheel| in rad/s above which a command counts as saturated (the
    wheel_dynamics disturbance's saturation).
    """

    name: str
    version: int
    paths: tuple[str, ...]
    disturbances: tuple[str, ...]
    controllers: tuple[str, ...]
    runs: int = 10
    laps: int = 2
    chunk: int = 100
    settle_threshold: float = 0.05
    failure_threshold: float = 0.5
    wheel_speed_limit: float = 10.0


STANDARD = Suite(
    name="standard",
    version=2,
    paths=PATH_NAMES,
    disturbances=DISTURBANCES,
    controllers=controller_names(),
)
SUITES = {STANDARD.name: STANDARD}


_SAFE = re.compile(r"[A-Za-z0-9_.-]{1,64}")  # path names used as they are in unit file names


@dataclass(frozen=True)
class Unit:
    """One batch: seeds [first, first + count) of one cell, simulated together."""

    path: str
    disturbance: str
    controller: str
    chunk: int
    first: int
    count: int

    @property
    def key(self) -> str:
        """A short file-name-safe identifier, unique within a bench."""
        path = self.path if _SAFE.fullmatch(self.path) else f"p{zlib.crc32(self.path.encode()):08x}"
        return f"{path}__{self.disturbance}__{self.controller}__{self.chunk:05d}"


def units(suite: Suite, runs: int, paths: tuple[str, ...], disturbances: tuple[str, ...],
          controllers: tuple[str, ...]) -> list[Unit]:  # fmt: skip
    """Every unit of a bench, scenario by scenario, in the order results.csv lists them."""
    out = []
    for path in paths:
        for disturbance in disturbances:
            for controller in controllers:
                for chunk, first in enumerate(range(0, runs, suite.chunk)):
                    count = min(suite.chunk, runs - first)
                    out.append(Unit(path, disturbance, controller, chunk, first, count))
    return out


def batch_seed(seed: int, path: str, disturbance: str, chunk: int) -> int:
    """The seed of one chunk's batch: the same for every controller (paired runs)."""
    import numpy as np

    key = [seed, zlib.crc32(path.encode()), zlib.crc32(disturbance.encode()), chunk]
    return int(np.random.SeedSequence(key).generate_state(1, np.uint64)[0] >> 1)


def reference(config: Config, points: np.ndarray, laps: int, runs: int | None = None,
              what: str = "") -> Reference:  # fmt: skip
    """The reference of one run: `laps` laps of a closed path, one pass of an open one; with
    `runs` (robot runs on it), refused before it is sampled if over the work budget."""
    work = None if runs is None else runs * laps
    lap = config.reference(config.curve(points), work, what)
    return lap.laps(laps) if lap.closed else lap
