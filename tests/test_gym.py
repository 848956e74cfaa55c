"""nnpid/Tracking-v0: Gymnasium's own checker, seeding, and the closed loop equal to simulate()."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from nnpid.config import Config
from nnpid.controllers.pid_tv import PidTv
from nnpid.gym import ENV_ID, TrackingEnv
from nnpid.sim import simulate


def rollout(env: TrackingEnv, policy, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(rewards, δ) of one episode."""
    obs, _ = env.reset(seed=seed)
    rewards, deltas = [], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(reward)
        deltas.append(info.get("delta_m", np.nan))
        if terminated or truncated:
            return np.array(rewards), np.array(deltas)


def pid_tv_policy(env: TrackingEnv):
    """The teacher as a policy of the observation alone: a = −u_m / u_max (eq. 12)."""
    pid = PidTv(env.config.pid_tv)
    pid.reset(1)
    return lambda obs: -pid.sample(obs[None, :3], obs[3], obs[4], env.reference.dt)[0] / env.scale


def test_gymnasiums_checker_passes() -> None:
    check_env(TrackingEnv(path="circle", disturbance="combined"), skip_render_check=True)


def test_registered_and_seeded() -> None:
    env = gymnasium.make(ENV_ID, path="circle", disturbance="combined").unwrapped
    assert isinstance(env, TrackingEnv)
    env.action_space.seed(3)
    actions = [env.action_space.sample() for _ in range(env.reference.n_samples)]
    replay = iter(actions)
    first = rollout(env, lambda obs: next(replay), seed=5)
    replay = iter(actions)
    again = rollout(env, lambda obs: next(replay), seed=5)
    np.testing.assert_array_equal(first[0], again[0])
    replay = iter(actions)
    other = rollout(env, lambda obs: next(replay), seed=6)  # other noise draws
    assert not np.array_equal(first[0], other[0])


def test_the_pid_tv_through_the_env_is_the_simulated_pid_tv() -> None:
    """On the noise-free plant the env's loop is simulate()'s, step for step (same δ)."""
    env = TrackingEnv(path="paper")
    _, deltas = rollout(env, pid_tv_policy(env), seed=0)
    run = simulate(PidTv(), Config().make_plant(), env.reference)
    np.testing.assert_allclose(deltas, np.hypot(*run.e[1:, :2].T), rtol=0, atol=1e-12)


def test_pid_tv_beats_the_feedforward_alone_from_an_offset() -> None:
    """The trivial baseline: a = 0 is the feedforward alone; from the offset start it never
    closes the 0.2 m gap, the PID-TV does."""
    env = TrackingEnv(path="circle", disturbance="offset")
    zero, _ = rollout(env, lambda obs: np.zeros(2), seed=1)
    pid, deltas = rollout(env, pid_tv_policy(env), seed=1)
    assert pid.sum() > 2 * zero.sum()  # rewards are negative: less error
    assert deltas[-1] < 0.02


def test_bad_arguments_name_the_field() -> None:
    with pytest.raises(ValueError, match="disturbance: unknown 'rain'"):
        TrackingEnv(disturbance="rain")
    with pytest.raises(ValueError, match="unknown path 'moon'"):
        TrackingEnv(path="moon")
