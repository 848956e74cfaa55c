"""Three policies through nnpid/Tracking-v0 (src/nnpid/gym.py); nothing is trained.

    python examples/gym_policies.py [--path circle] [--disturbance combined] [--episodes 3]

- zero: a = 0, the feedforward alone (the trivial baseline);
- random: uniform actions from the action space (seeded);
- pid_tv: the paper's teacher acting on the observation alone, a = −u_m / u_max (eq. 12).
Prints each policy's mean return, final δ and how many episodes lost the path (δ > 0.5 m ends
an episode), over seeds 0, 1, ...
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import gymnasium
import numpy as np

import nnpid.gym  # noqa: F401  (registers nnpid/Tracking-v0)
from nnpid.controllers.pid_tv import PidTv
from nnpid.gym import ENV_ID, TrackingEnv

Policy = Callable[[np.ndarray], np.ndarray]


def policies(env: TrackingEnv) -> dict[str, Callable[[], Policy]]:
    """Each policy as a factory: a fresh one (fresh PID states) per episode."""

    def pid_tv() -> Policy:
        pid = PidTv(env.config.pid_tv)
        pid.reset(1)
        dt = env.reference.dt
        return lambda obs: -pid.sample(obs[None, :3], obs[3], obs[4], dt)[0] / env.scale

    return {
        "zero": lambda: lambda obs: np.zeros(2),
        "random": lambda: lambda obs: env.action_space.sample(),
        "pid_tv": pid_tv,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--path", default="circle")
    parser.add_argument("--disturbance", default="combined")
    parser.add_argument("--episodes", type=int, default=3)
    args = parser.parse_args()
    env = gymnasium.make(ENV_ID, path=args.path, disturbance=args.disturbance)
    inner = env.unwrapped
    assert isinstance(inner, TrackingEnv)
    inner.action_space.seed(0)
    print(f"{args.path}/{args.disturbance}: {inner.reference.n_samples} steps per episode")
    for name, make in policies(inner).items():
        returns, finals, failed = [], [], 0
        for seed in range(args.episodes):
            policy = make()
            obs, _ = env.reset(seed=seed)
            total, done, info = 0.0, False, {}
            while not done:
                obs, reward, terminated, truncated, info = env.step(policy(obs))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
            failed += bool(terminated)
            finals.append(info.get("delta_m", np.nan))
        print(
            f"{name:>7}: mean return {np.mean(returns):9.3f}, final δ "
            f"{1e3 * np.mean(finals):8.1f} mm, {failed}/{args.episodes} lost the path"
        )


if __name__ == "__main__":
    main()
