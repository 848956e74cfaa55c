"""The experiment's episodes (experiment.py): every pass of an open path is a new episode."""

from __future__ import annotations

import numpy as np
import pytest

from nnpid.config import Config, PathConfig
from nnpid.controllers.nn_pid import NnPid
from nnpid.experiment import _episode, _Scenario, _simulate, make_controller
from nnpid.sim import simulate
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


def test_a_network_episode_records_its_weights_before_the_first_update() -> None:
    """Issue 10: Figures 5-7 draw the first update's jump from the weights the episode started
    with: those of the same network with its updates off (its first recorded parameters)."""
    points = s_curve(length=1.5, n=6)
    config = Config(path=PathConfig(points=tuple(map(tuple, points.tolist()))))
    lap = config.reference(config.curve())
    online = _episode("nn_pid_paper", config, points, _Scenario(config.make_plant), _ignore)
    controller = make_controller("nn_pid_paper", config)
    assert isinstance(controller, NnPid)
    controller.reset(1, seed=config.seed)
    frozen = controller.with_config(mode="frozen")  # simulate resets it: fresh seeded weights
    run = simulate(frozen, config.make_plant(), lap, robot=config.robot, seed=config.seed)
    assert online.initial_parameters is not None and online.run is not None
    np.testing.assert_array_equal(online.initial_parameters, run.extra["params"][0])
    first_update = online.run.extra["params"][0] - online.initial_parameters
    assert np.max(np.abs(first_update)) > 0  # the jump Figures 5-7 now show


def _ignore(_: float) -> None:
    pass
