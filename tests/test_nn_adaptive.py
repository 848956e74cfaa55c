"""The adaptive NN-PID (controllers/nn_adaptive.py): its loss, its supervisor, its episodes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import physical
from hypothesis import given, settings
from hypothesis import strategies as st

from nnpid.config import Config, load_config
from nnpid.controllers.nn_adaptive import (
    NnAdaptive,
    NnAdaptiveConfig,
    command_gradient,
    command_jacobian,
    loss,
    steering,
)
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.errors import error_dynamics
from nnpid.plants.disturbances import make_plant
from nnpid.sim import simulate
from nnpid.trajectory.paths import circle
from nnpid.trajectory.reference import Reference

DT = 0.1


def _errors(rng: np.random.Generator, m: int) -> np.ndarray:
    return rng.normal(size=(m, 3)) * [0.02, 0.02, 0.1]


def _circle(laps: int = 2) -> Reference:
    config = Config()
    return config.reference(config.curve(circle(0.5, 16))).laps(laps)


def _head(ref: Reference, n: int) -> Reference:
    """The first n samples of `ref`."""
    names = ("t", "pose", "v", "omega", "kappa", "s", "lap")
    return replace(ref, closed=False, **{name: getattr(ref, name)[:n] for name in names})


def test_command_jacobian_is_the_euler_step_of_eq5() -> None:
    """Δt ∂f/∂u of eqs. (5)-(6) with V = V_d - u_1, Ω = Ω_d - u_2, by central differences."""
    rng = np.random.default_rng(0)
    e = _errors(rng, 4)
    v_d, omega_d, h = np.full(4, 0.3), np.full(4, 0.4), 1e-6
    jac = command_jacobian(e, DT)
    for j in range(2):
        du = np.zeros(2)
        du[j] = h
        ups = [
            error_dynamics(e, v_d, omega_d, v_d - s * du[0], omega_d - s * du[1]) for s in (1, -1)
        ]
        np.testing.assert_allclose(DT * (ups[0] - ups[1]) / (2 * h), jac[:, :, j], atol=1e-8)


def test_steering_is_the_teachers_heading_combination() -> None:
    gains = PidTvGains()
    k_x, k_y, k_theta = gains.scheduled(np.asarray(0.2), np.asarray(0.5))
    t = steering(gains, 0.2, 0.5)
    np.testing.assert_allclose(t @ [0.0, 1.0, 0.0], [0.0, 1.0, k_y / k_theta])
    np.testing.assert_allclose(t @ [1.0, 0.0, 1.0], [1.0, 0.0, 1.0])


def test_command_gradient_matches_finite_differences_of_the_loss() -> None:
    config = NnAdaptiveConfig(imitation=0.3, tracking=2.0, error_weights=(1e4, 3e3, 400.0))
    rng = np.random.default_rng(1)
    m = 5
    e_prev, e_zero = _errors(rng, m), _errors(rng, m)
    r = rng.normal(size=(m, 2)) * [0.01, 0.05]
    transform = steering(config.teacher_gains, 0.25, -0.3)
    moved = e_zero + np.einsum("mij,mj->mi", command_jacobian(e_prev, DT), r)
    free = np.ones((m, 2), dtype=bool)
    grad = command_gradient(config, r, free, e_prev, moved, transform, DT)
    h = 1e-7
    for j in range(2):
        dr = np.zeros(2)
        dr[j] = h
        up = loss(config, r + dr, e_prev, e_zero, transform, DT)
        down = loss(config, r - dr, e_prev, e_zero, transform, DT)
        np.testing.assert_allclose((up - down) / (2 * h), grad[:, j], rtol=1e-5, atol=1e-9)


def test_weight_gradients_match_finite_differences() -> None:
    """The chain ∂J/∂r -> eq. (10)'s back-propagation -> ∂J/∂W, ∂J/∂b, on a network with a
    hidden layer and fresh (nonzero) weights."""
    config = NnAdaptiveConfig(hidden=(4,), activations=("bipolar", "linear"), init="glorot",
                              lookahead=(1, 2), error_inputs=True, imitation=0.5)  # fmt: skip
    ctrl = NnAdaptive(config)
    m = 3
    ctrl.reset(m, seed=4)
    rng = np.random.default_rng(2)
    x = rng.normal(size=(m, config.n_inputs))
    e_prev, e_zero = _errors(rng, m), _errors(rng, m)
    transform = steering(config.teacher_gains, 0.3, 0.2)
    scale = np.asarray(config.output_scale)

    def total(weights: list[np.ndarray], biases: list[np.ndarray]) -> np.ndarray:
        r = ctrl.network.forward(weights, biases, x)[-1] * scale
        return loss(config, r, e_prev, e_zero, transform, DT)

    r = ctrl.network.forward(ctrl.weights_, ctrl.biases_, x)[-1] * scale
    moved = e_zero + np.einsum("mij,mj->mi", command_jacobian(e_prev, DT), r)
    grad_r = command_gradient(config, r, np.ones((m, 2), bool), e_prev, moved, transform, DT)
    grad_w, grad_b = ctrl.weight_gradients(x, grad_r)
    h = 1e-6
    for params, grads in ((ctrl.weights_, grad_w), (ctrl.biases_, grad_b)):
        for p, g in zip(params, grads, strict=True):
            for index in [
                (0,) + tuple(i // 2 for i in p.shape[1:]),
                (m - 1,) + (0,) * (p.ndim - 1),
            ]:
                old = p[index]
                p[index] = old + h
                up = total(ctrl.weights_, ctrl.biases_)[index[0]]
                p[index] = old - h
                down = total(ctrl.weights_, ctrl.biases_)[index[0]]
                p[index] = old
                assert (up - down) / (2 * h) == pytest.approx(g[index], rel=1e-4, abs=1e-9)


def test_anti_windup_keeps_only_inward_steps_where_clipped() -> None:
    config = NnAdaptiveConfig(imitation=0.0)
    e = np.array([[0.01, 0.0, 0.0], [0.01, 0.0, 0.0]])
    r = np.array([[-0.05, 0.0], [0.05, 0.0]])  # both beyond ε on u_1
    free = np.array([[False, True], [False, True]])
    grad = command_gradient(config, r, free, np.zeros((2, 3)), e, np.eye(3), DT)
    # e_x > 0 asks for smaller r_1: kept where r_1 > 0 (inwards), dropped where r_1 < 0
    assert grad[0, 0] == 0.0 and grad[1, 0] > 0.0


@settings(max_examples=5)
@given(
    eps_v=physical(0.001, 0.05),
    eps_w=physical(0.01, 0.5),
    seed=st.integers(0, 2**16),
    lateral=physical(-0.2, 0.2),
)
def test_the_supervisor_bounds_the_correction(eps_v: float, eps_w: float, seed: int,
                                              lateral: float) -> None:  # fmt: skip
    """|u - u_m| ≤ ε in each component at every step, even with a wild network (Glorot output
    layer, output scale 10× ε) and a strong learning rate."""
    config = NnAdaptiveConfig(trust_region=(eps_v, eps_w), init="glorot", learning_rate=50.0,
                              output_scale=(10 * eps_v, 10 * eps_w), hidden=(4,),
                              activations=("bipolar", "linear"))  # fmt: skip
    ref = _head(_circle(1), 60)
    ref = replace(ref, pose=ref.pose + [0.0, lateral, 0.0])
    run = simulate(NnAdaptive(config), make_plant("latency"), ref, n_robots=2, seed=seed)
    deviation = np.abs(run.extra["u"] - run.extra["u_m"])
    assert np.all(deviation <= np.array([eps_v, eps_w]) + 1e-12)
    assert np.isfinite(run.pose).all()


def test_reset_gives_identical_episodes_and_seeds_are_deterministic() -> None:
    ref = _head(_circle(1), 100)
    config = NnAdaptiveConfig(init="glorot", hidden=(4,), activations=("bipolar", "linear"))
    ctrl = NnAdaptive(config)
    runs = [simulate(ctrl, make_plant("slip"), ref, n_robots=2, seed=7) for _ in range(2)]
    other = simulate(NnAdaptive(config), make_plant("slip"), ref, n_robots=2, seed=7)
    for run in (runs[1], other):
        np.testing.assert_array_equal(run.pose, runs[0].pose)
        np.testing.assert_array_equal(run.extra["params"], runs[0].extra["params"])
    different = simulate(NnAdaptive(config), make_plant("slip"), ref, n_robots=2, seed=8)
    assert not np.array_equal(different.extra["params"], runs[0].extra["params"])


@pytest.mark.parametrize("disturbance", ["mismatch", "latency"])
def test_it_learns_what_the_teacher_cannot(disturbance: str) -> None:
    """On a small circle with a wrong wheel radius / track width, or one period of latency, the
    second lap's max δ is well below the PID-TV's (its teacher); without the tracking term
    (λ = 0) the network learns nothing and the robot drives as with its teacher alone (the
    PID-TV without its integral, whose place the learnt correction takes)."""
    ref = _circle(2)
    final = ref.lap == 1

    def final_max(controller: object) -> float:
        run = simulate(controller, make_plant(disturbance), ref, seed=0)  # type: ignore[arg-type]
        return float(np.hypot(run.e[final, 0], run.e[final, 1]).max())

    teacher = final_max(PidTv())
    assert final_max(NnAdaptive()) < 0.5 * teacher
    alone = final_max(PidTv(replace(PidTvGains(), t_i=None)))
    assert final_max(NnAdaptive(NnAdaptiveConfig(tracking=0.0))) == pytest.approx(alone, rel=1e-9)


def test_config_section_and_teacher(tmp_path: object) -> None:
    from pathlib import Path

    path = Path(str(tmp_path)) / "c.toml"
    path.write_text("[pid_tv]\nzeta = 0.7\n[nn_pid_adaptive]\ntracking = 2.0\nlookahead = [1, 2]\n")
    config = load_config(path)
    assert config.nn_pid_adaptive.tracking == 2.0 and config.nn_pid_adaptive.lookahead == (1, 2)
    assert config.taught("nn_pid_adaptive").teacher.zeta == 0.7  # the teacher is [pid_tv]
    assert config.taught("nn_pid_adaptive").teacher_gains.t_i is None  # no integral by default
    path.write_text("[nn_pid_adaptive]\ntrust_region = [0.0, 0.1]\n")
    with pytest.raises(
        ValueError,
        match=r"c.toml: \[nn_pid_adaptive\] trust_region\[0\]: got 0.0; expected a number > 0",
    ):
        load_config(path)
    path.write_text("[nn_pid_adaptive]\nlookahead = [0]\n")
    with pytest.raises(
        ValueError, match=r"\[nn_pid_adaptive\] lookahead\[0\]: got 0; expected an integer >= 1"
    ):
        load_config(path)
