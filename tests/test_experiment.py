"""The experiment's episodes (experiment.py): every pass of an open path is a new episode."""

from __future__ import annotations

import numpy as np
import pytest

from nnpid import experiment
from nnpid.config import Config, PathConfig
from nnpid.controllers.nn_pid import NnPid
from nnpid.experiment import (
    _episode,
    _laps,
    _Scenario,
    _simulate,
    controller_config,
    make_controller,
    run_experiment,
)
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
    own = controller_config("nn_pid_paper", config).reference(config.curve())  # its own lap
    online = _episode("nn_pid_paper", config, own, _Scenario(config.make_plant), _ignore)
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


def test_every_controller_gets_its_own_lap_sampled_once() -> None:
    """run_experiment samples each distinct [reference] once: nn_pid_paper (and
    feedforward_paper) on the paper's literal feedforward, the others on the configured one."""
    config = Config()
    curve = config.curve()
    lap, laps = _laps(config, curve, ["pid_tv", "nn_pid_paper", "feedforward_paper", "nn_pid"])
    assert laps["pid_tv"] is lap and laps["nn_pid"] is lap
    assert laps["nn_pid_paper"] is laps["feedforward_paper"] and laps["nn_pid_paper"] is not lap
    literal = controller_config("nn_pid_paper", config).reference(curve)
    np.testing.assert_array_equal(laps["nn_pid_paper"].v, literal.v)
    np.testing.assert_array_equal(laps["nn_pid_paper"].omega, literal.omega)
    assert not np.array_equal(literal.omega, lap.omega)  # the check can fail: they differ


def test_results_do_not_depend_on_the_order_tasks_are_run_in(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With jobs > 1 the costliest tasks are handed out first (the Python path's MPC before the
    compiled PID-TV); the results come back in run_experiment's order, equal to running them in
    order in one process. (The tasks run here in the order handed out, without a pool.)"""
    points = s_curve(length=1.0, n=5)
    config = Config(path=PathConfig(points=tuple(map(tuple, points.tolist()))))
    one = run_experiment(config, ("pid_tv", "mpc"), jobs=1)
    handed: list[str] = []

    def in_order(tasks: list, jobs: int, progress: object = None) -> list:
        handed.extend(task.args[0].args[0] for task in tasks)  # _timed(partial(run, name, ...))
        return [task(None, lambda _: None) for task in tasks]

    monkeypatch.setattr(experiment, "run_tasks", in_order)
    two = run_experiment(config, ("pid_tv", "mpc"), jobs=2)
    # then the spreads (10 robots) before the episodes; feedforward is the baseline every run has
    assert handed[:2] == ["mpc", "mpc"] and handed[2:] == ["pid_tv", "feedforward"] * 2
    assert list(one.evaluations) == list(two.evaluations) and list(one.runs) == list(two.runs)
    for ours, theirs in ((one.evaluations, two.evaluations),
                         (one.discriminating, two.discriminating)):  # fmt: skip
        assert list(ours) == list(theirs)
        for name, ev in ours.items():
            np.testing.assert_array_equal(ev.run.pose, theirs[name].run.pose, err_msg=name)
            np.testing.assert_array_equal(ev.run.omega, theirs[name].run.omega, err_msg=name)
