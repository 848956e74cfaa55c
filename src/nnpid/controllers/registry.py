"""Every controller by name: how to build it from a Config, and the TOML section it reads.

The CLI (--controller), the experiment, the bench and the tests all take their controllers from
REGISTRY. Adding a controller is one file (its class and its parameters' frozen dataclass) and
one line here; docs/architecture.md walks through an example.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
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
from nnpid.learning.model import load_model

if TYPE_CHECKING:
    from nnpid.config import Config


@dataclass(frozen=True)
class ControllerSpec:
    """build: the controller configured from a Config. section: the TOML table (and Config
    attribute) holding its parameters, None if it has none. params: the frozen dataclass of a
    section that Config has no attribute for (a new controller's; read by `Config.section`).
    needs_model: it runs only with a trained model (Config.model, --model)."""

    build: Callable[[Config], Controller]
    section: str | None = None
    params: type | None = None
    needs_model: bool = False


def _nn_pid(config: Config) -> Controller:
    if config.model is None:
        return NnPid(config.nn_pid, name="nn_pid")
    model = load_model(Path(config.model))  # warm start from the trained network
    return NnPid(warm_config(config.nn_pid, model), name="nn_pid", model=model)


def _nn_pid_frozen(config: Config) -> Controller:
    if config.model is None:
        raise ValueError("nn_pid_frozen needs a trained model (--model FILE from nnpid train)")
    return NnFrozen(load_model(Path(config.model)), name="nn_pid_frozen")


REGISTRY: dict[str, ControllerSpec] = {
    "feedforward": ControllerSpec(lambda c: Feedforward()),
    "pid_tv": ControllerSpec(lambda c: PidTv(c.pid_tv), "pid_tv"),
    "kanayama": ControllerSpec(lambda c: Kanayama(c.kanayama), "kanayama"),
    "nn_pid": ControllerSpec(_nn_pid, "nn_pid"),
    "nn_pid_paper": ControllerSpec(
        lambda c: NnPid(c.nn_pid_paper, name="nn_pid_paper"), "nn_pid_paper"
    ),  # fmt: skip
    "rpp": ControllerSpec(lambda c: RegulatedPurePursuit(c.rpp), "rpp"),
    "mpc": ControllerSpec(lambda c: LtvMpc(c.mpc), "mpc"),
    "nn_pid_adaptive": ControllerSpec(
        lambda c: NnAdaptive(c.nn_pid_adaptive, name="nn_pid_adaptive"), "nn_pid_adaptive"
    ),
    "nn_pid_frozen": ControllerSpec(_nn_pid_frozen, needs_model=True),
}


def controller_names(with_model: bool = False) -> tuple[str, ...]:
    """The registered names, in registry order; those that need a model only `with_model`."""
    return tuple(name for name, spec in REGISTRY.items() if with_model or not spec.needs_model)


def model_controllers() -> tuple[str, ...]:
    """The registered controllers that run only with a trained model (Config.model, --model)."""
    return tuple(name for name, spec in REGISTRY.items() if spec.needs_model)


def make_controller(name: str, config: Config) -> Controller:
    """The controller called `name`, configured from `config` (ValueError for an unknown name)."""
    spec = REGISTRY.get(name)
    if spec is None:
        known = ", ".join(controller_names(with_model=True))
        raise ValueError(f"unknown controller {name!r} (one of {known})")
    return spec.build(config)


def extra_sections() -> dict[str, type]:
    """Sections of registered controllers that Config has no attribute for: name -> dataclass."""
    from nnpid.config import Config

    fields = set(Config.__dataclass_fields__)
    return {
        spec.section: spec.params
        for spec in REGISTRY.values()
        if spec.section is not None and spec.params is not None and spec.section not in fields
    }
