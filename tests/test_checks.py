"""nnpid.check_controller and nnpid.check_plant (checks.py): every registered controller and
plant keeps its contract, and each rule catches the controller or plant that breaks it."""

from __future__ import annotations

import numpy as np
import pytest

import nnpid
from nnpid.checks import ContractError
from nnpid.config import Config
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.pid_tv import PidTv
from nnpid.controllers.pure_pursuit import RegulatedPurePursuit
from nnpid.controllers.registry import REGISTRY, controller_names, make_controller
from nnpid.learning.model import INPUTS, Model
from nnpid.plants.disturbances import DISTURBANCES, make_plant
from nnpid.plants.kinematic import KinematicPlant
from nnpid.plants.mujoco import PHYSICS_SCENARIOS, make_mujoco_plant


@pytest.fixture(scope="module")
def model_config(tmp_path_factory: pytest.TempPathFactory) -> Config:
    """The defaults with a small random model.json (for nn_pid_frozen and nn_pid's warm start)."""
    rng = np.random.default_rng(0)
    network = Mlp((len(INPUTS), 5, 2), ("tanh", "linear"))
    weights, biases = network.init(rng, 1)
    model = Model(network=network, weights=tuple(w[0] for w in weights),
                  biases=tuple(b[0] for b in biases), input_offset=np.zeros(len(INPUTS)),
                  input_scale=np.ones(len(INPUTS)), output_scale=np.array([0.3, 2.0]),
                  teacher=Config().pid_tv)  # fmt: skip
    path = tmp_path_factory.mktemp("model") / "model.json"
    model.save(path)
    return Config(model=str(path))


@pytest.mark.parametrize("name", controller_names(with_model=True))
def test_every_controller_keeps_the_contract(name: str, model_config: Config) -> None:
    config = model_config if REGISTRY[name].needs_model else Config()
    nnpid.check_controller(make_controller(name, config))


def test_a_warm_started_nn_pid_keeps_the_contract(model_config: Config) -> None:
    nnpid.check_controller(make_controller("nn_pid", model_config))


@pytest.mark.parametrize("name", DISTURBANCES)
def test_every_kinematic_plant_keeps_the_contract(name: str) -> None:
    nnpid.check_plant(make_plant(name))


@pytest.mark.parametrize("scenario", PHYSICS_SCENARIOS)
def test_every_mujoco_plant_keeps_the_contract(scenario: str) -> None:
    nnpid.check_plant(make_mujoco_plant(scenario))


class _KeepsItsIndex(RegulatedPurePursuit):
    """The open-path bug of issue 11 as a reset: the path index survives into the next episode."""

    def reset(self, n_robots: int = 1, *, seed: int | None = None,
              keep_learned: bool = False) -> None:  # fmt: skip
        index = getattr(self, "_index", None)
        super().reset(n_robots, seed=seed)
        if index is not None and len(index) == n_robots:
            self._index = index


class _Unseeded(PidTv):
    def command(self, k, pose, ref):
        v, omega = super().command(k, pose, ref)
        return v + np.random.default_rng().normal(0, 1e-3, len(v)), omega


class _Mutating(PidTv):
    def command(self, k, pose, ref):
        pose[:, 2] += 0.0 if k == 0 else 1e-9
        return super().command(k, pose, ref)


class _Scalar(PidTv):
    def command(self, k, pose, ref):
        v, omega = super().command(k, pose, ref)
        return v, omega[0]


class _IntegerPlant(KinematicPlant):
    def wheel_speeds(self) -> np.ndarray:
        return super().wheel_speeds().astype(int)


class _SharedPose(KinematicPlant):
    def pose(self) -> np.ndarray:
        return self._pose


class _Remembers(KinematicPlant):
    """Keeps a heading drift from one episode into the next."""

    drift = 0.0

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
        super().step(v, omega + self.drift, dt)
        self.drift += 1e-3


@pytest.mark.parametrize(
    ("controller", "message"),
    [
        (_KeepsItsIndex(), "'rpp': two episodes under seed 0 differ"),
        (_Unseeded(), "'pid_tv': two episodes under seed 0 differ"),
        (_Mutating(), "'pid_tv': command changed the pose it was given at sample 1"),
        (_Scalar(), r"'pid_tv': Ω at sample 0: must be a numpy array, got float64"),
    ],
)
def test_check_controller_names_the_broken_rule(controller, message: str) -> None:
    with pytest.raises(ContractError, match=message):
        nnpid.check_controller(controller)


@pytest.mark.parametrize(
    ("plant", "message"),
    [
        (_IntegerPlant(), r"_IntegerPlant: wheel_speeds\(\) after step 0: must have a floating"),
        (_SharedPose(), r"_SharedPose: pose\(\) must return a copy"),
        (_Remembers(), "_Remembers: two episodes under seed 0 differ"),
    ],
)
def test_check_plant_names_the_broken_rule(plant, message: str) -> None:
    with pytest.raises(ContractError, match=message):
        nnpid.check_plant(plant)
