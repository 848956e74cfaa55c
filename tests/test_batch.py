"""The compiled batch engine equals the numpy simulator (the reference) to 1e-10."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nnpid.batch import LANES, METRICS, _exp_neg, simulate_nn_pid, supported
from nnpid.controllers.nn_pid import NnPid, NnPidConfig, paper_variant
from nnpid.metrics import summarize
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot
from nnpid.sim import simulate

CONFIGS = {
    "default": NnPidConfig(),
    "paper": paper_variant(),
    "robot_ff": NnPidConfig(inputs="robot_ff"),
    "decaying_rate_zero_output": NnPidConfig(
        learning_rate=1.0, learning_rate_halflife=50.0, init="zero_output"
    ),
    "teacher": NnPidConfig(mode="teacher"),
    "frozen": NnPidConfig(mode="frozen"),
    "no_supervisor_no_integral": replace(
        NnPidConfig(trust_region=None), teacher=replace(NnPidConfig().teacher, t_i=None)
    ),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_batch_engine_equals_the_numpy_simulator(name: str, paper_reference) -> None:
    config = CONFIGS[name]
    ref = paper_reference.laps(2)
    robot = Robot(max_wheel_speed=6.5)  # the limit binds in turns: saturation is exercised too
    rng = np.random.default_rng(0)
    start = ref.pose[0] + rng.normal(scale=[0.03, 0.03, 0.1], size=(3, 3))
    fast = simulate_nn_pid(config, ref, robot=robot, n_robots=3, seed=5, initial_pose=start,
                           record=True)  # fmt: skip
    slow = simulate(NnPid(config), KinematicPlant(robot), ref, robot=robot, n_robots=3, seed=5,
                    initial_pose=start)  # fmt: skip
    np.testing.assert_allclose(fast.pose, slow.pose, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.command[..., 0], slow.v, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.command[..., 1], slow.omega, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.cost, slow.extra["cost"], rtol=0, atol=1e-10)
    for i in range(3):
        for lap in (0, 1):
            expected = summarize(slow.robot(i).select(slow.lap == lap)).as_dict()
            got = fast.lap(lap)
            for key in METRICS:
                assert got[key][i] == pytest.approx(expected[key], rel=1e-9, abs=1e-12), key
    params = np.concatenate([np.concatenate([w.reshape(3, -1), b], axis=1)
                             for w, b in zip(fast.final_weights, fast.final_biases, strict=True)],
                            axis=1)  # fmt: skip
    np.testing.assert_allclose(params, slow.extra["params"][:, -1], rtol=0, atol=1e-10)


def test_robots_are_independent_of_the_batch_size(paper_reference) -> None:
    """Batches of one and of 50 run; the same seed gives the same batch, another robot differs.

    (Robot i's initial weights come from one generator for the whole batch, so robot 0 of a
    batch of 50 does not start like a robot alone: docs/benchmark.md.)"""
    alone = simulate_nn_pid(NnPidConfig(), paper_reference, n_robots=1, seed=3)
    many = simulate_nn_pid(NnPidConfig(), paper_reference, n_robots=50, seed=3)
    assert many.metrics.shape == (50, 1, len(METRICS))
    assert np.all(np.isfinite(many.metrics))
    assert len(np.unique(many.metrics[:, 0, 3])) > 1  # different networks behave differently
    np.testing.assert_array_equal(simulate_nn_pid(NnPidConfig(), paper_reference, n_robots=50,
                                                  seed=3).metrics, many.metrics)  # fmt: skip
    assert alone.metrics.shape == (1, 1, len(METRICS))


def test_unsupported_networks_are_refused(paper_reference) -> None:
    config = NnPidConfig(activations=("tanh", "logistic", "linear"))
    assert not supported(config)
    with pytest.raises(ValueError, match="batch engine"):
        simulate_nn_pid(config, paper_reference)


def test_a_diverging_network_gives_nan_metrics_as_the_numpy_simulator(paper_reference) -> None:
    """Without the supervisor a huge learning rate blows up: NaN must reach every metric."""
    config = NnPidConfig(trust_region=None, learning_rate=1e3, output_scale=(10.0, 10.0))
    ref = paper_reference.laps(2)
    fast = simulate_nn_pid(config, ref, robot=Robot(max_wheel_speed=6.5), n_robots=3, seed=5)
    with np.errstate(all="ignore"):
        slow = simulate(NnPid(config), KinematicPlant(Robot(max_wheel_speed=6.5)), ref,
                        robot=Robot(max_wheel_speed=6.5), n_robots=3, seed=5)  # fmt: skip
        expected = [[summarize(slow.robot(i).select(slow.lap == lap)).as_dict() for lap in (0, 1)]
                    for i in range(3)]  # fmt: skip
    assert np.isnan(fast.metrics).any()
    for i in range(3):
        for lap in (0, 1):
            for j, key in enumerate(METRICS):
                assert fast.metrics[i, lap, j] == pytest.approx(
                    expected[i][lap][key], rel=1e-6, nan_ok=True
                ), (i, lap, key)


def test_every_block_of_lanes_equals_the_numpy_simulator(paper_reference) -> None:
    """A batch spanning two blocks of LANES robots, the second one partly padding."""
    n = LANES + 3
    rng = np.random.default_rng(1)
    start = paper_reference.pose[0] + rng.normal(scale=[0.02, 0.02, 0.05], size=(n, 3))
    fast = simulate_nn_pid(NnPidConfig(), paper_reference, n_robots=n, seed=2,
                           initial_pose=start, record=True)  # fmt: skip
    slow = simulate(NnPid(NnPidConfig()), KinematicPlant(), paper_reference, n_robots=n, seed=2,
                    initial_pose=start)  # fmt: skip
    np.testing.assert_allclose(fast.pose, slow.pose, rtol=0, atol=1e-10)


def test_the_inlined_exponential_matches_numpy() -> None:
    """exp(−a) without a library call: relative error < 1e-15 on [0, 708], NaN stays NaN."""
    a = np.concatenate([np.linspace(0.0, 708.0, 200_000), np.geomspace(1e-300, 1.0, 1000)])
    a = np.concatenate([a, np.zeros(-len(a) % LANES)])
    out = np.empty_like(a)
    bits = np.empty(LANES, np.int64)
    for i in range(0, len(a), LANES):
        _exp_neg(a[i : i + LANES], out[i : i + LANES], bits, bits.view(np.float64))
    np.testing.assert_allclose(out, np.exp(-a), rtol=1e-15, atol=0)
    special = np.full(LANES, np.nan)
    special[1], special[2] = 800.0, np.inf
    _exp_neg(special.copy(), special, bits, bits.view(np.float64))
    assert np.isnan(special[0]) and 0 <= special[1] < 1e-300 and 0 <= special[2] < 1e-300
