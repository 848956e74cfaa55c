"""The experiment's episodes (experiment.py): every pass of an open path is a new episode."""

from __future__ import annotations

import numpy as np
import pytest

from nnpid.config import Config, PathConfig
from nnpid.experiment import _Scenario, _simulate, make_controller
from nnpid.trajectory.paths import s_curve


@pytest.mark.parametrize("name", ["feedforward", "pid_tv", "kanayama", "rpp", "mpc"])
def test_each_pass_of_an_open_path_drives_as_the_first(name: str) -> None:
    """Issue 11 §1: a controller without learned state drives the second pass of an open path
    exactly as the first (RPP kept its path index: 1856 mm against 4.1 mm on the S-curve)."""
    points = s_curve(length=1.5, n=6)
    config = Config(path=PathConfig(points=tuple(map(tuple, points.tolist()))))
    lap = config.reference(config.curve())
    assert not lap.closed
    run = _simulate(
        make_controller(name, config), config, lap, _Scenario(config.make_plant), lambda _: None
    )
    first, second = run.select(run.lap == 0), run.select(run.lap == 1)
    np.testing.assert_array_equal(second.pose, first.pose)
    np.testing.assert_array_equal(second.v, first.v)
    np.testing.assert_array_equal(second.omega, first.omega)
