"""names.py: the command line's light name lists are the heavy tables' keys."""

from __future__ import annotations

from nnpid import names
from nnpid.export.files import FORMATS, PRECISIONS
from nnpid.plants.disturbances import DISTURBANCES
from nnpid.plants.mujoco import PHYSICS_SCENARIOS
from nnpid.trajectory.paths import PATHS


def test_the_name_lists_are_the_tables_keys() -> None:
    assert names.PATH_NAMES == tuple(PATHS)
    assert names.PHYSICS_SCENARIO_NAMES == tuple(PHYSICS_SCENARIOS)
    assert names.EXPORT_PRECISIONS == tuple(PRECISIONS)
    assert names.DISTURBANCES is DISTURBANCES and names.EXPORT_FORMATS is FORMATS
