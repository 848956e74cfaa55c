"""The built-in controllers' factories: each builds one registered controller from a Config.

controllers/registry.py names them by "module:attribute", so that listing the controllers (the
command line's help) imports none of them; this module is imported on the first build.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from nnpid.controllers.base import Controller
from nnpid.controllers.feedforward import Feedforward
from nnpid.controllers.kanayama import Kanayama
from nnpid.controllers.mpc import LtvMpc
from nnpid.controllers.nn_adaptive import NnAdaptive
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.nn_pid import NnPid, warm_config
from nnpid.controllers.pid_tv import PidTv
from nnpid.controllers.pure_pursuit import RegulatedPurePursuit
from nnpid.failures import BadInput
from nnpid.learning.model import load_model

if TYPE_CHECKING:
    from nnpid.config import Config


def feedforward(config: Config) -> Controller:
    return Feedforward()


def pid_tv(config: Config) -> Controller:
    return PidTv(config.pid_tv)


def kanayama(config: Config) -> Controller:
    return Kanayama(config.kanayama)


def nn_pid(config: Config) -> Controller:
    if config.model is None:
        return NnPid(config.taught("nn_pid"), name="nn_pid")
    model = load_model(Path(config.model))  # warm start from the trained network
    return NnPid(warm_config(config.taught("nn_pid"), model), name="nn_pid", model=model)


def nn_pid_paper(config: Config) -> Controller:
    return NnPid(config.taught("nn_pid_paper"), name="nn_pid_paper")


def rpp(config: Config) -> Controller:
    return RegulatedPurePursuit(config.rpp)


def mpc(config: Config) -> Controller:
    return LtvMpc(config.mpc)


def nn_pid_adaptive(config: Config) -> Controller:
    return NnAdaptive(config.taught("nn_pid_adaptive"), name="nn_pid_adaptive")


def nn_pid_frozen(config: Config) -> Controller:
    if config.model is None:
        raise BadInput("nn_pid_frozen needs a trained model (--model FILE from nnpid train)")
    return NnFrozen(load_model(Path(config.model)), name="nn_pid_frozen")
