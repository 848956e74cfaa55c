"""The controller contract (every controller), PID-TV's pole placement and NN-PID's modes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import circle_reference

from nnpid.config import Config
from nnpid.controllers.base import Controller
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import KanayamaGains
from nnpid.controllers.nn_pid import NnPid, NnPidConfig, paper_variant
from nnpid.controllers.pid_tv import PidTv, PidTvGains, pid_law
from nnpid.controllers.registry import controller_names, make_controller
from nnpid.errors import global_error, to_robot_frame
from nnpid.experiment import teacher_share
from nnpid.metrics import position_error, summarize
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import Run, simulate

# "The network drove" (issue 8: no test may pass with the teacher driving). The median teacher
# share ‖u − u_m‖ / ‖u_m‖ (experiment.teacher_share) is exactly 0 when the teacher's command is
# applied (mode "teacher"), and a supervisor that clips (nearly) every step is caught by the
# clipped fraction. Measured on the paper path from fresh weights, seeds 0-3 (on path): median
# share 0.076-0.081 for "robot" inputs (NnPidConfig()), 0.74-0.97 for the default nn_pid
# (Config().nn_pid); the supervisor clipped 0 % of the steps; teacher mode: 0 and 0 %.
ROBOT_INPUTS_SHARE = 0.03  # 2.5x below the smallest measured (0.076)
DEFAULT_SHARE = 0.25  # 3x below the smallest measured (0.74)
ON_PATH_CLIPPED = 0.05  # measured 0


def assert_the_network_drove(run: Run, min_share: float, max_clipped: float) -> None:
    share = float(np.nanmedian(teacher_share(run)))
    clipped = float(np.mean(run.extra["clipped"]))
    assert share > min_share, f"median teacher share {share:.3g}: the teacher drove"
    assert clipped < max_clipped, f"the supervisor clipped {clipped:.1%} of the steps"
    # a network stuck at zero output has share 1 too: then the feedforward alone drove
    assert np.abs(run.extra["u_n"]).max() > 1e-7, "the network commanded nothing"


@pytest.fixture(params=[*controller_names(), "nn_pid_teacher"])
def controller(request: pytest.FixtureRequest) -> Controller:
    """Every registered controller (the defaults), and NN-PID in teacher mode."""
    if request.param == "nn_pid_teacher":
        return NnPid(NnPidConfig(mode="teacher"))
    return make_controller(request.param, Config())


def test_contract_finite_bounded_deterministic_and_pure(
    controller: Controller, paper_reference
) -> None:
    assert isinstance(controller, Controller)
    ref = paper_reference
    start = np.array([[ref.pose[0, 0], ref.pose[0, 1] + 0.05, ref.pose[0, 2] + 0.2]])
    runs = []
    for _ in range(2):
        pose_d_before = ref.pose.copy()
        run = simulate(controller, KinematicPlant(), ref, initial_pose=start, seed=11)
        np.testing.assert_array_equal(ref.pose, pose_d_before)  # the reference is not mutated
        runs.append(run)
    a, b = runs
    assert np.all(np.isfinite(a.v)) and np.all(np.isfinite(a.omega))
    assert np.abs(a.v).max() < 1.0 and np.abs(a.omega).max() < 5.0
    np.testing.assert_array_equal(a.v, b.v)  # same seed, same rollout
    np.testing.assert_array_equal(a.pose, b.pose)
    pose = start.copy()
    controller.reset(1, seed=0)
    controller.command(0, pose, ref)
    np.testing.assert_array_equal(pose, start)  # the pose handed in is not mutated


@pytest.mark.parametrize(("v_d", "omega_d"), [(0.3, 0.0), (0.2, 0.5), (0.1, -2.0), (-0.2, 0.3)])
def test_pid_tv_places_the_linearised_poles(v_d: float, omega_d: float) -> None:
    """Frozen-time closed loop of the linearised eq. (5) with u = -K_P e_r (docs/pid_tv.md)."""
    gains = PidTvGains(zeta=0.7)
    kx, ky, kth = gains.scheduled(np.array(v_d), np.array(omega_d))
    a_matrix = np.array([[-kx, omega_d, 0.0], [-omega_d, 0.0, v_d], [0.0, -ky, -kth]])
    a = max(np.hypot(omega_d, np.sqrt(gains.g) * abs(v_d)), gains.a_min)
    expected = np.roots(np.polymul([1, 2 * gains.zeta * a], [1, 2 * gains.zeta * a, a * a]))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(a_matrix)),
                               np.sort_complex(expected), rtol=1e-9, atol=1e-12)  # fmt: skip


def test_pid_tv_zero_error_gives_zero_correction() -> None:
    pid = PidTv()
    pid.reset(2)
    u = pid.sample(np.zeros((2, 3)), 0.3, 0.2, 0.1)
    np.testing.assert_array_equal(u, 0.0)


def test_pid_tv_anti_windup_stops_integration_while_saturated() -> None:
    pid = PidTv(PidTvGains(u_max=(0.01, 0.01)))
    pid.reset(1)
    for _ in range(50):
        u = pid.sample(np.array([[0.5, 0.5, 0.5]]), 0.3, 0.0, 0.1)
    np.testing.assert_allclose(np.abs(u), 0.01)
    np.testing.assert_array_equal(pid.states.integral, 0.0)


def test_pid_tv_integral_removes_a_constant_velocity_bias(circle) -> None:
    """A plant that always drives 5 % slow: the integral term removes the along-track offset."""

    class SlowPlant(KinematicPlant):
        def step(self, v, omega, dt):
            super().step(0.95 * v, omega, dt)

    with_i = summarize(simulate(PidTv(), SlowPlant(), circle).select(circle.t > 15))
    without_i = summarize(
        simulate(PidTv(PidTvGains(t_i=None)), SlowPlant(), circle).select(circle.t > 15)
    )
    assert with_i.max_position_error_m < 0.5 * without_i.max_position_error_m


@pytest.mark.parametrize(
    "make", [lambda: PidTvGains(zeta=0), lambda: PidTvGains(g=-1.0), lambda: PidTvGains(t_i=0.0),
             lambda: KanayamaGains(k_y=0), lambda: NnPidConfig(learning_rate=0),
             lambda: NnPidConfig(inputs="pixels"), lambda: NnPidConfig(trust_region=(0.1, -1))],
)  # fmt: skip
def test_bad_gains_fail_at_construction(make) -> None:
    with pytest.raises(ValueError):
        make()


def test_nn_pid_teacher_mode_drives_exactly_like_pid_tv(paper_reference) -> None:
    start = paper_reference.pose[0] + np.array([0.0, 0.05, 0.1])
    teacher = simulate(NnPid(NnPidConfig(mode="teacher")), KinematicPlant(), paper_reference,
                       initial_pose=start, seed=1)  # fmt: skip
    pid = simulate(PidTv(), KinematicPlant(), paper_reference, initial_pose=start)
    np.testing.assert_array_equal(teacher.v, pid.v)
    np.testing.assert_array_equal(teacher.omega, pid.omega)
    assert teacher.extra["cost"][-1] < teacher.extra["cost"][0]  # it learned meanwhile


def test_nn_pid_frozen_mode_never_changes_weights(paper_reference) -> None:
    nn = NnPid(NnPidConfig(mode="frozen"))
    run = simulate(nn, KinematicPlant(), paper_reference, seed=4)
    params = run.extra["params"]
    np.testing.assert_array_equal(params, np.broadcast_to(params[0], params.shape))
    assert nn.n_updates_ == 0


def test_nn_pid_online_updates_every_step_and_learns(paper_reference) -> None:
    nn = NnPid()
    run = simulate(nn, KinematicPlant(), paper_reference.laps(2), seed=0)
    assert nn.n_updates_ == paper_reference.laps(2).n_samples  # one eq. (10) step per sample
    cost = run.extra["cost"]
    assert cost[run.lap == 1].mean() < 1e-3 * cost[:20].mean()
    assert_the_network_drove(run, ROBOT_INPUTS_SHARE, ON_PATH_CLIPPED)  # measured 0.078, 0 %


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize(
    ("config", "min_share"),
    [(Config().nn_pid, DEFAULT_SHARE), (NnPidConfig(), ROBOT_INPUTS_SHARE)],
    ids=["default_nn_pid", "robot_inputs"],
)
def test_fresh_default_network_never_loses_the_path(
    seed: int, config: NnPidConfig, min_share: float, paper_reference
) -> None:
    """From fresh weights, its own predictions driving, lap 1 stays within 21.7 mm (paper's δ)."""
    run = simulate(NnPid(config), KinematicPlant(), paper_reference, seed=seed)
    assert summarize(run).max_position_error_m <= 0.0217
    assert_the_network_drove(run, min_share, ON_PATH_CLIPPED)


@pytest.mark.parametrize(
    "config",
    [Config().nn_pid, replace(Config().nn_pid, trust_region=None), NnPidConfig(trust_region=None),
     paper_variant()],
    ids=["default_nn_pid", "default_nn_pid_unsupervised", "robot_inputs", "nn_pid_paper"],
)  # fmt: skip
def test_applied_command_is_the_prediction_made_before_the_update(
    config: NnPidConfig, paper_reference
) -> None:
    """The command of step k is u_n(x_k) of the weights before step k's eq. (10) update: replaying
    the recorded weights of step k-1 on step k's input gives exactly the applied command, and it
    differs from the teacher's u_m (so the teacher is not what drives). With the supervisor (the
    default nn_pid as configured), a clipped step applies u_m + clip(u_n - u_m, ±ε) of that same
    prediction (step 1 here), and on the path it lets the network drive: it clips under 5 % of
    the steps (measured 0 %) and the median teacher share is above 0.25 (measured 0.74 with seed
    3; 0 when the teacher drives)."""
    nn = NnPid(config)
    start = paper_reference.pose[0] + np.array([0.0, 0.03, 0.05])
    run = simulate(nn, KinematicPlant(), paper_reference, seed=3, initial_pose=start)
    u_applied = np.column_stack([run.v_d - run.v, run.omega_d - run.omega])
    if config.trust_region is not None:
        on_path = simulate(NnPid(config), KinematicPlant(), paper_reference, seed=3)
        assert_the_network_drove(on_path, DEFAULT_SHARE, ON_PATH_CLIPPED)
    replay = NnPid(config)
    replay.reset(1, seed=3)
    sizes = replay.network.sizes
    for k in (1, 10, 100):
        params = run.extra["params"][k - 1]  # after the update of step k-1
        offset = 0
        for m, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            replay.weights_[m][0] = params[offset : offset + fan_in * fan_out].reshape(fan_out, -1)
            offset += fan_in * fan_out
            replay.biases_[m][0] = params[offset : offset + fan_out]
            offset += fan_out
        if config.inputs != "model":  # the recorded input is the error's, as features() says
            e = global_error(paper_reference.pose[k], run.pose[k][None])
            x = replay.features(e, to_robot_frame(e, run.pose[k][None, 2]),
                                paper_reference.v[k], paper_reference.omega[k])  # fmt: skip
            np.testing.assert_array_equal(x[0], run.extra["x"][k])
        expected = replay.predict(run.extra["x"][k][None])[0]
        if run.extra["clipped"][k]:  # the supervisor bounds the same prediction
            eps = np.asarray(config.trust_region)
            u_m = run.extra["u_m"][k]
            expected = u_m + np.clip(expected - u_m, -eps, eps)
        np.testing.assert_allclose(expected, u_applied[k], rtol=0, atol=1e-12)
        assert np.abs(u_applied[k] - run.extra["u_m"][k]).max() > 1e-6


def test_default_nn_pid_learns_online_what_lasts_frozen(circle) -> None:
    """Issue 8 §2: from fresh weights, two online laps from 0.1 m / 0.2 rad off the path, then
    the network frozen (no teacher, no supervisor) drives a lap from the same start: it brings
    the robot back to the path as the teacher does, where feedforward alone stays ~0.1 m off."""
    start = circle.pose[0] + np.array([0.0, 0.1, 0.2])
    nn = NnPid(Config().nn_pid)
    online = simulate(nn, KinematicPlant(), circle_reference(laps=2.0), seed=0,
                      initial_pose=start)  # fmt: skip
    # the network drove the online laps (teacher mode also learns, so the frozen lap alone
    # would pass with the teacher driving): measured median share 0.99, clipped 3.1 % (the
    # supervisor bounds the first steps from 0.1 m off)
    assert_the_network_drove(online, DEFAULT_SHARE, max_clipped=0.25)
    alone = nn.with_config(mode="frozen", trust_region=None)
    frozen = simulate(alone, KinematicPlant(), circle, initial_pose=start, keep_learned=True)
    pid = simulate(PidTv(), KinematicPlant(), circle, initial_pose=start)
    ff = simulate(Feedforward(), KinematicPlant(), circle, initial_pose=start)
    tail = circle.t >= circle.t[-1] / 2
    frozen_tail = position_error(frozen)[tail].max()
    assert frozen_tail < 2 * position_error(pid)[tail].max() + 1e-3
    assert frozen_tail < 0.1 * position_error(ff)[tail].max()
    assert alone.n_updates_ == nn.n_updates_  # frozen: no update happened


def test_excited_states_are_labelled_by_the_teachers_law() -> None:
    """Each excited state's label is the PID-TV law (eq. 12, clipped) at that state; integrals
    stay within the clamp; the draw is seeded."""
    nn = NnPid(Config().nn_pid)
    nn.reset(2, seed=4)
    x = np.array([[0.01, -0.02, 0.05, 0.0, 0.1, -0.1, 0.01, 0.0, 0.049, 0.3, 0.5]] * 2)
    xs, labels = nn.excited(x, 0.3, 0.5)
    gains = nn.config.teacher_gains
    assert xs.shape == (2, nn.config.excitation_samples, 11) and labels.shape[-1] == 2
    np.testing.assert_array_equal(xs[..., 9:], np.broadcast_to(x[:, None, 9:], xs[..., 9:].shape))
    assert np.abs(xs[..., 6:9]).max() <= gains.i_max
    flat = xs.reshape(-1, 11)
    law = pid_law(gains, flat[:, :3], flat[:, 3:6], flat[:, 6:9], 0.3, 0.5)
    u_max = np.asarray(gains.u_max)
    np.testing.assert_array_equal(labels.reshape(-1, 2), np.clip(law, -u_max, u_max))
    again = NnPid(Config().nn_pid)
    again.reset(2, seed=4)
    np.testing.assert_array_equal(again.excited(x, 0.3, 0.5)[0], xs)


def test_clip_counter_counts_only_clipped_steps(paper_reference) -> None:
    """`clipped` is true exactly where |u_n - u_m| > ε in a component."""
    run = simulate(NnPid(), KinematicPlant(), paper_reference, seed=1,
                   initial_pose=paper_reference.pose[0] + np.array([0.0, 0.1, 0.2]))  # fmt: skip
    eps = np.asarray(NnPidConfig().trust_region)
    expected = np.any(np.abs(run.extra["u_n"] - run.extra["u_m"]) > eps, axis=1)
    np.testing.assert_array_equal(run.extra["clipped"], expected)
    assert 0 < expected.sum() < len(expected)


def test_warm_start_starts_every_robot_from_the_given_weights(paper_reference) -> None:
    source = NnPid()
    source.reset(1, seed=7)
    single = ([w[0] for w in source.weights_], [b[0] for b in source.biases_])
    warm = NnPid(initial=single)
    warm.reset(3, seed=123)  # the seed does not matter with a warm start
    for w, w0 in zip(warm.weights_, source.weights_, strict=True):
        np.testing.assert_array_equal(w, np.repeat(w0, 3, axis=0))
    with pytest.raises(ValueError, match="layer 1"):
        NnPid(initial=([np.zeros((4, 5)), *single[0][1:]], single[1]))


def test_supervisor_bounds_a_bad_network(paper_reference) -> None:
    """An absurdly wrong network (huge output bias) stays within ε of the teacher's command."""
    nn = NnPid(NnPidConfig(learning_rate=1e-9))
    nn.reset(1, seed=0)
    nn.biases_[-1][:] = 100.0
    run = simulate(nn, KinematicPlant(), paper_reference, keep_learned=True)
    u_applied = np.column_stack([run.v_d - run.v, run.omega_d - run.omega])
    eps = np.asarray(nn.config.trust_region)
    assert np.all(np.abs(u_applied - run.extra["u_m"]) <= eps + 1e-12)
    assert run.extra["clipped"].all()
    assert summarize(run).max_position_error_m < 0.1


def test_supervisor_falls_back_to_the_teacher_when_the_network_diverges(paper_reference) -> None:
    nn = NnPid(NnPidConfig(mode="online"))
    nn.reset(1, seed=0)
    for w in nn.weights_:
        w[:] = np.inf  # a diverged network: every output is non-finite
    with np.errstate(invalid="ignore", over="ignore"):
        run = simulate(nn, KinematicPlant(), paper_reference, keep_learned=True)
    pid = simulate(PidTv(), KinematicPlant(), paper_reference)
    assert run.extra["clipped"].all()
    np.testing.assert_array_equal(run.v, pid.v)
    np.testing.assert_array_equal(run.omega, pid.omega)


def test_keep_learned_starts_a_new_episode_with_what_the_network_learned(circle) -> None:
    """reset(keep_learned=True): the teacher starts afresh, the network does not (base.py)."""
    nn = NnPid()
    simulate(nn, KinematicPlant(), circle, seed=3, initial_pose=circle.pose[0] + [0, 0.05, 0.1])
    weights, updates = [w.copy() for w in nn.weights_], nn.n_updates_
    nn.reset(1, seed=4, keep_learned=True)
    assert nn.n_updates_ == updates == circle.n_samples
    for w, learned in zip(nn.weights_, weights, strict=True):
        np.testing.assert_array_equal(w, learned)
    np.testing.assert_array_equal(nn.teacher.states.integral, 0.0)
    with pytest.raises(ValueError, match="the networks are for 1 robots, not 2"):
        nn.reset(2, keep_learned=True)
    nn.reset(1, seed=3)
    assert nn.n_updates_ == 0 and not np.array_equal(nn.weights_[0], weights[0])
