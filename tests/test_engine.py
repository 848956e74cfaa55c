"""The compiled engine (nnpid.engine) equals the numpy oracle, the Python loop, to 1e-10.

The oracle is simulate's Python path: the controllers' own `command` and the plants' own `step`
(numpy). A subclass of a built-in controller is not compiled, so `Oracle(...)` forces that path
with the very same law.
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
import pytest
from conftest import circle_reference

from nnpid.config import Config
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import Kanayama
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.nn_adaptive import NnAdaptive, NnAdaptiveConfig
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.nn_pid import NnPid, NnPidConfig, online_variant, paper_variant
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.controllers.pure_pursuit import RegulatedPurePursuit, RppParams
from nnpid.engine import cache, loop
from nnpid.engine import kernels as K
from nnpid.learning.model import INPUTS, Model
from nnpid.parallel import run_tasks
from nnpid.plants.disturbances import (
    DISTURBANCES,
    InitialOffset,
    Latency,
    OdometryNoise,
    ParameterMismatch,
    make_plant,
)
from nnpid.plants.kinematic import KinematicPlant
from nnpid.robot import Robot
from nnpid.sim import Run, simulate

REF = circle_reference(radius=0.8, laps=0.4)  # 168 samples: a short, turning reference
ROBOT = Robot(max_wheel_speed=6.5)  # the limit binds: saturation is exercised too


class OracleFf(Feedforward):
    pass


class OraclePid(PidTv):
    pass


class OracleNn(NnPid):
    pass


class OracleKanayama(Kanayama):
    pass


class OracleFrozen(NnFrozen):
    pass


class OracleRpp(RegulatedPurePursuit):
    pass


class OracleAdaptive(NnAdaptive):
    pass


def _model() -> Model:
    """A trained network's stand-in: random weights, biases and normalisation, two layers."""
    rng = np.random.default_rng(5)
    network = Mlp((len(INPUTS), 6, 5, 2), ("tanh", "logistic", "linear"))
    weights, biases = network.init(rng, 1)
    return Model(network=network, weights=tuple(w[0] for w in weights),
                 biases=tuple(rng.normal(scale=0.3, size=b[0].shape) for b in biases),
                 input_offset=rng.normal(scale=0.1, size=len(INPUTS)),
                 input_scale=rng.uniform(0.02, 0.2, size=len(INPUTS)),
                 output_scale=np.array([0.3, 2.0]), teacher=Config().pid_tv)  # fmt: skip


MODEL = _model()


NN_CONFIGS = {
    "nn_pid": online_variant(),
    "nn_pid_paper": paper_variant(),
    "robot": NnPidConfig(),
    "robot_ff": NnPidConfig(inputs="robot_ff"),
    "decaying_rate_zero_output": NnPidConfig(
        learning_rate=1.0, learning_rate_halflife=50.0, init="zero_output"
    ),
    "teacher": NnPidConfig(mode="teacher"),
    "frozen_model": online_variant(mode="frozen"),
    "model_no_excitation": online_variant(excitation_samples=0, trust_region=None),
    "no_integral": replace(NnPidConfig(trust_region=None), teacher=PidTvGains(t_i=None)),
}

ADAPTIVE_CONFIGS = {  # the default: one linear layer on the feedforward and one lookahead step
    "adaptive": NnAdaptiveConfig(),
    "adaptive_deep": NnAdaptiveConfig(  # tanh hidden layers, errors in, three lookahead steps,
        hidden=(5, 4),
        activations=("tanh", "logistic", "linear"),
        lookahead=(1, 3, 8),
        error_inputs=True,
        init="glorot",
        teacher_integral=True,
        learning_rate_halflife=None,
        trust_region=(0.005, 0.02),  # a narrow trust region: the supervisor clips
    ),  # fmt: skip
}


def _pair(name: str) -> tuple[object, object]:
    if name == "feedforward":
        return Feedforward(), OracleFf()
    if name == "pid_tv":
        return PidTv(), OraclePid()
    if name == "kanayama":
        return Kanayama(), OracleKanayama()
    if name == "nn_pid_frozen":
        return NnFrozen(MODEL), OracleFrozen(MODEL)
    if name == "rpp":
        return RegulatedPurePursuit(), OracleRpp()
    if name in ADAPTIVE_CONFIGS:
        return NnAdaptive(ADAPTIVE_CONFIGS[name]), OracleAdaptive(ADAPTIVE_CONFIGS[name])
    if name == "rpp_fixed":  # a fixed lookahead, no regulation, a window the path outruns
        params = RppParams(
            use_velocity_scaled_lookahead_dist=False,
            use_regulated_linear_velocity_scaling=False,
            search_window=4,
        )
        return RegulatedPurePursuit(params), OracleRpp(params)
    return NnPid(NN_CONFIGS[name]), OracleNn(NN_CONFIGS[name])


def _assert_equal(fast: Run, slow: Run, params: float = 1e-10) -> None:
    """Equal to 1e-10, absolute or relative (a network whose training runs away reaches
    weights of 10³ and costs of 10⁷, where the last bits are 1e-12 of that); the network's
    weights (`params`) to `params`."""
    assert set(fast.extra) == set(slow.extra)
    for field in ("pose", "e", "e_r", "v", "omega", "wheel"):
        np.testing.assert_allclose(
            getattr(fast, field), getattr(slow, field), rtol=1e-10, atol=1e-10
        )
    for key, value in slow.extra.items():
        assert fast.extra[key].shape == value.shape and fast.extra[key].dtype == value.dtype
        tol = params if key == "params" else 1e-10
        np.testing.assert_allclose(fast.extra[key], value, rtol=tol, atol=tol)


def _both(name: str, disturbance: str, n_robots: int, seed: int = 7) -> tuple[Run, Run]:
    fast, slow = _pair(name)
    plant = make_plant(disturbance, ROBOT)  # the fast side really runs compiled:
    plant.reset(np.tile(REF.pose[0], (n_robots, 1)), seed=seed)
    fast.reset(n_robots, seed=seed)  # type: ignore[attr-defined]
    assert loop.compile_plant(plant) is not None
    assert loop.compile_controller(fast, n_robots) is not None
    runs = [
        simulate(
            c,
            make_plant(disturbance, ROBOT),
            REF,
            robot=ROBOT,
            n_robots=n_robots,  # type: ignore[arg-type]
            seed=seed,
        )  # fmt: skip
        for c in (fast, slow)
    ]
    return runs[0], runs[1]


@pytest.mark.parametrize("disturbance", DISTURBANCES)
@pytest.mark.parametrize(
    "name",
    ["feedforward", "pid_tv", "kanayama", "rpp", "nn_pid", "nn_pid_paper", "nn_pid_frozen",
     "adaptive"],
)  # fmt: skip
def test_engine_equals_the_oracle_for_every_disturbance(name: str, disturbance: str) -> None:
    _assert_equal(*_both(name, disturbance, 3))


RUNAWAY = {"robot", "robot_ff", "teacher", "no_integral"}
"""The configurations that train NnPidConfig()'s robot-input networks (unscaled targets, weights
growing to about 8): the two paths round the first steps differently (1e-17), and the training
amplifies that, four to five times every four steps, until the weights settle (about step 45).
Measured on an AMD EPYC (AVX2, FMA), the weights' largest difference: robot_ff 3.2e-10, teacher
9.6e-11, no_integral 4.9e-11, robot 3.8e-11 (absolute), at or near the 1e-10 bound, while the
closed loop (poses, commands, costs) stays within 3e-12 and the other configurations' weights
within 3e-12: so these four compare their weights to 1e-8, everything else to 1e-10."""


@pytest.mark.parametrize(
    "name", sorted(set(NN_CONFIGS) - {"nn_pid", "nn_pid_paper"}) + ["adaptive_deep"]
)
def test_engine_equals_the_oracle_for_every_network_configuration(name: str) -> None:
    """On the ideal plant, every network configuration (RUNAWAY: the weights to 1e-8)."""
    _assert_equal(*_both(name, "nominal", 2), params=1e-8 if name in RUNAWAY else 1e-10)


@pytest.mark.parametrize("n_robots", [1, 63, 64, 65])
@pytest.mark.parametrize(
    "name", ["pid_tv", "kanayama", "rpp", "nn_pid_paper", "nn_pid_frozen", "adaptive"]
)
def test_engine_equals_the_oracle_at_every_batch_size(name: str, n_robots: int) -> None:
    _assert_equal(*_both(name, "combined", n_robots))


@pytest.mark.parametrize("n_robots", [1, 63, 64, 65])
def test_the_default_network_equals_the_oracle_at_every_batch_size(n_robots: int) -> None:
    ref = circle_reference(radius=0.8, laps=0.1)
    runs = [simulate(c, make_plant("combined"), ref, n_robots=n_robots, seed=3)  # type: ignore[arg-type]
            for c in (NnPid(online_variant()), OracleNn(online_variant()))]  # fmt: skip
    _assert_equal(*runs)


def test_the_parallel_driver_equals_the_serial_one(monkeypatch: pytest.MonkeyPatch) -> None:
    serial = _both("nn_pid_paper", "combined", 5)[0]
    monkeypatch.setattr(loop, "PARALLEL_FROM", 2)
    parallel = simulate(NnPid(paper_variant()), make_plant("combined", ROBOT), REF, robot=ROBOT,
                        n_robots=5, seed=7)  # fmt: skip
    for field in ("pose", "v", "omega", "wheel"):
        np.testing.assert_array_equal(getattr(parallel, field), getattr(serial, field))


def test_threads_run_the_parallel_kernel_one_at_a_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernels release the GIL; two threads launching the parallel one at once would break
    numba's workqueue layer, so it runs under a lock (the serial one does not need it)."""
    kernel, held = K.advance_parallel, []

    def checked(*args: object) -> None:
        held.append(loop._PARALLEL.locked())
        kernel(*args)

    monkeypatch.setattr(loop, "PARALLEL_FROM", 2)
    monkeypatch.setattr(K, "advance_parallel", checked)
    monkeypatch.setattr(loop, "announce", lambda dispatcher: None)  # a plain function here
    poses: list[np.ndarray] = []
    threads = [threading.Thread(target=lambda: poses.append(_paper_network_pose(None, None)))
               for _ in range(2)]  # fmt: skip
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert held and all(held) and not loop._PARALLEL.locked()
    np.testing.assert_array_equal(poses[0], poses[1])


def _paper_network_pose(shared: object, tick: object) -> np.ndarray:
    """A task: the poses of 5 robots of the paper's network on the combined disturbance."""
    run = simulate(NnPid(paper_variant()), make_plant("combined", ROBOT), REF, robot=ROBOT,
                   n_robots=5, seed=7)  # fmt: skip
    return run.pose


def test_workers_forked_after_the_parallel_kernel_ran_keep_to_the_serial_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """numba's GNU OpenMP layer is not fork-safe: a worker forked from a process that ran the
    parallel kernel is terminated when it runs that kernel itself (the pool then breaks). The
    workers run the serial kernel, with the same results."""
    monkeypatch.setattr(loop, "PARALLEL_FROM", 2)  # 5 robots take the parallel kernel here...
    here = _paper_network_pose(None, None)
    there = run_tasks([_paper_network_pose] * 2, jobs=2)  # ... and would in the forked workers
    for pose in there:
        np.testing.assert_array_equal(pose, here)


def test_learned_state_and_plant_state_are_the_oracles_after_a_run() -> None:
    """keep_learned goes on from the compiled episode's weights, update count and generator;
    the plant is left where the Python loop leaves it."""
    (fast, slow), plants = [NnPid(online_variant()), OracleNn(online_variant())], []
    for controller in (fast, slow):
        plant = make_plant("combined")
        simulate(controller, plant, REF, n_robots=2, seed=1)
        plants.append(plant)
        simulate(controller, make_plant("combined"), REF, n_robots=2, seed=2, keep_learned=True)
    assert fast.n_updates_ == slow.n_updates_ == 2 * REF.n_samples
    for a, b in zip(fast.weights_, slow.weights_, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    assert fast.rng_.bit_generator.state == slow.rng_.bit_generator.state
    np.testing.assert_allclose(plants[0].true_pose(), plants[1].true_pose(), atol=1e-10)
    np.testing.assert_allclose(plants[0].pose(), plants[1].pose(), atol=1e-10)
    np.testing.assert_allclose(plants[0].wheel_speeds(), plants[1].wheel_speeds(), atol=1e-10)


def test_the_adaptive_networks_learned_state_is_the_oracles_after_a_run() -> None:
    """The adaptive NN-PID's weights, update count and last command awaiting its error (what
    keep_learned goes on from) equal the Python loop's, and so does a second episode."""
    fast, slow = _pair("adaptive_deep")
    for controller in (fast, slow):
        simulate(controller, make_plant("combined"), REF, n_robots=2, seed=1)  # type: ignore[arg-type]
        simulate(controller, make_plant("combined"), REF, n_robots=2, seed=2, keep_learned=True)  # type: ignore[arg-type]
    assert isinstance(fast, NnAdaptive) and isinstance(slow, NnAdaptive)
    assert fast.n_updates_ == slow.n_updates_ == 2 * (REF.n_samples - 1)
    for a, b in zip([*fast.weights_, *fast.biases_], [*slow.weights_, *slow.biases_], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    assert fast._last is not None and slow._last is not None
    for a, b in zip(fast._last, slow._last, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    for key, value in slow.telemetry().items():
        np.testing.assert_allclose(fast.telemetry()[key], value, rtol=1e-10, atol=1e-10)


def test_the_same_seed_gives_the_same_run_bit_for_bit() -> None:
    first, again = (_both("nn_pid", "combined", 2, seed=11)[0] for _ in range(2))
    for field in ("pose", "v", "omega", "wheel"):
        np.testing.assert_array_equal(getattr(first, field), getattr(again, field))


class Heading:
    """A pure-Python user controller (not compiled): feedforward plus heading feedback."""

    name = "heading"

    def reset(self, n_robots: int = 1, *, seed: int | None = None,
              keep_learned: bool = False) -> None:  # fmt: skip
        """Stateless."""

    def command(self, k: int, pose: np.ndarray, ref) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
        return np.full(len(pose), ref.v[k]), ref.omega[k] + 0.0 * pose[:, 2]

    def telemetry(self) -> dict[str, np.ndarray]:
        return {}


def test_a_pure_python_controller_runs_on_the_python_path_with_the_same_results() -> None:
    assert loop.compile_controller(Heading(), 1) is None
    user = simulate(Heading(), make_plant("combined"), REF, n_robots=2, seed=4)  # type: ignore[arg-type]
    built_in = simulate(Feedforward(), make_plant("combined"), REF, n_robots=2, seed=4)
    for field in ("pose", "e", "e_r", "v", "omega", "wheel", "t", "lap"):
        np.testing.assert_allclose(getattr(user, field), getattr(built_in, field), atol=1e-12)


def test_plants_the_kernels_do_not_implement_run_on_the_python_path() -> None:
    inner_first = Latency(OdometryNoise(KinematicPlant()))  # not in COMBINED_ORDER's nesting
    assert loop.compile_plant(inner_first) is None
    twice = InitialOffset(InitialOffset(KinematicPlant()))
    assert loop.compile_plant(twice) is None
    mismatch = ParameterMismatch(KinematicPlant())
    mismatch.reset(REF.pose[:1], seed=0)
    assert loop.compile_plant(mismatch) is not None
    run = simulate(PidTv(), inner_first, REF, seed=0)
    assert np.all(np.isfinite(run.pose))


def test_a_cold_cache_is_announced_once_on_stderr(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def fresh_kernel() -> None: ...

    class Fresh:
        signatures: list[object] = []
        py_func = staticmethod(fresh_kernel)

    fresh = Fresh()
    monkeypatch.setattr(cache, "_index", lambda d: (cache.Path("/somewhere"), False))
    monkeypatch.setattr(cache, "_announced", set())
    cache.announce(fresh)
    cache.announce(fresh)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "compiling" in err and "/somewhere" in err


def test_cache_status_names_the_folder_and_each_entry_point() -> None:
    status = cache.cache_status()
    assert set(status.warm) == {"advance_serial", "advance_parallel"}
    assert status.path.name == "__pycache__" or status.path.exists()


def test_config_default_controllers_are_compiled() -> None:
    config = Config()
    for controller in (NnPid(config.nn_pid), NnPid(config.nn_pid_paper), PidTv(config.pid_tv)):
        controller.reset(1, seed=0)
        assert loop.compile_controller(controller, 1) is not None


def test_nnpid_doctor_prints_the_cache_folder_and_each_entry_point(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from nnpid.cli import main

    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("engine cache: ") and "advance_serial: " in out


def test_a_frozen_models_states_are_the_oracles_after_a_run() -> None:
    """nn_pid_frozen's filtered rate, integral (grown on its own clipping) and last command."""
    fast, slow = NnFrozen(MODEL), OracleFrozen(MODEL)
    for controller in (fast, slow):
        simulate(controller, make_plant("combined"), REF, n_robots=2, seed=1)
    for name in ("integral", "derivative", "_previous"):
        np.testing.assert_allclose(getattr(fast.states, name), getattr(slow.states, name),
                                   rtol=0, atol=1e-10)  # fmt: skip
    np.testing.assert_allclose(fast.telemetry()["u_n"], slow.telemetry()["u_n"], atol=1e-10)
    assert np.any(fast.states.integral != 0)


def test_rpp_without_its_options_equals_the_oracle_and_so_does_its_state_after_a_run() -> None:
    """A fixed lookahead, no curvature heuristic, a 4-sample window (the carrot past the
    window's end); the closest sample, last command and telemetry left as the Python class's."""
    _assert_equal(*_both("rpp_fixed", "combined", 3))
    fast, slow = RegulatedPurePursuit(), OracleRpp()
    for controller in (fast, slow):
        simulate(controller, make_plant("combined"), REF, n_robots=2, seed=1)
    np.testing.assert_array_equal(fast._index, slow._index)
    for name in ("_last_v", "_last_omega"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-10)
    assert set(fast.telemetry()) == set(slow.telemetry())
    for key, value in slow.telemetry().items():
        np.testing.assert_allclose(fast.telemetry()[key], value, rtol=0, atol=1e-10)


def test_a_frozen_model_records_no_weights_per_step() -> None:
    """Its weights never change: a copy of them at every step (M, K, P) was allocated, filled
    and thrown away (1.4 GB per bench batch of 100 robots with the default model)."""
    import tracemalloc

    m, k, p = 4, REF.n_samples, MODEL.network.n_parameters()
    controller = NnFrozen(MODEL)
    simulate(controller, KinematicPlant(), REF, n_robots=m, seed=1)  # compiled, warm
    tracemalloc.start()
    try:
        simulate(controller, KinematicPlant(), REF, n_robots=m, seed=1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < m * k * p * 8  # below one (M, K, P) float array


def test_warming_the_engine_reports_each_entry_point_as_it_is_compiled(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import nnpid.sim
    from nnpid.engine import cache

    sizes: list[int] = []
    monkeypatch.setattr(nnpid.sim, "simulate", lambda *a, n_robots, **k: sizes.append(n_robots))
    calls: list[tuple[int, int]] = []
    assert (
        cache.warm(lambda i, n: calls.append((i, n))).warm.keys()
        == cache.cache_status().warm.keys()
    )
    assert sizes == [1, loop.PARALLEL_FROM] and calls == [(1, 2), (2, 2)]
