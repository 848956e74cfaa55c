"""Every controller by name: how to build it from a Config, and the TOML section it reads.

The CLI (--controller), the experiment, the bench and the tests all take their controllers from
REGISTRY. Adding a controller is one file (its class, its parameters' frozen dataclass and a
factory) and one line here; docs/architecture.md walks through an example. A factory is named
by "module:attribute" (like a Gymnasium entry point) and imported only when a controller is
built, so that listing the names (``nnpid --help``) imports no controller, numpy included.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module
from typing import TYPE_CHECKING, Any

from nnpid.failures import BadInput

if TYPE_CHECKING:
    from nnpid.config import Config
    from nnpid.controllers.base import Controller


def load(target: str) -> Any:
    """The attribute named by "module:attribute", its module imported now."""
    module, _, attribute = target.partition(":")
    return getattr(import_module(module), attribute)


@dataclass(frozen=True)
class ControllerSpec:
    """factory: "module:attribute" of a callable (Config) -> Controller. section: the TOML table
    (and Config attribute) holding its parameters, None if it has none. params: "module:attribute"
    of the frozen dataclass of a section that Config has no attribute for (a new controller's;
    read by `Config.section`). needs_model: it runs only with a trained model (Config.model,
    --model)."""

    factory: str
    section: str | None = None
    params: str | None = None
    needs_model: bool = False

    def build(self, config: Config) -> Controller:
        """The controller configured from `config` (its module imported now)."""
        built: Controller = load(self.factory)(config)
        return built


def _builtin(name: str, section: str | None = None, needs_model: bool = False) -> ControllerSpec:
    return ControllerSpec(f"nnpid.controllers.factories:{name}", section, needs_model=needs_model)


REGISTRY: dict[str, ControllerSpec] = {
    "feedforward": _builtin("feedforward"),
    "pid_tv": _builtin("pid_tv", "pid_tv"),
    "kanayama": _builtin("kanayama", "kanayama"),
    "nn_pid": _builtin("nn_pid", "nn_pid"),
    "nn_pid_paper": _builtin("nn_pid_paper", "nn_pid_paper"),
    "rpp": _builtin("rpp", "rpp"),
    "mpc": _builtin("mpc", "mpc"),
    "nn_pid_adaptive": _builtin("nn_pid_adaptive", "nn_pid_adaptive"),
    "nn_pid_frozen": _builtin("nn_pid_frozen", needs_model=True),
}


def controller_names(with_model: bool = False) -> tuple[str, ...]:
    """The registered names, in registry order; those that need a model only `with_model`."""
    return tuple(name for name, spec in REGISTRY.items() if with_model or not spec.needs_model)


def model_controllers() -> tuple[str, ...]:
    """The registered controllers that run only with a trained model (Config.model, --model)."""
    return tuple(name for name, spec in REGISTRY.items() if spec.needs_model)


def make_controller(name: str, config: Config) -> Controller:
    """The controller called `name`, configured from `config` (BadInput for an unknown name)."""
    spec = REGISTRY.get(name)
    if spec is None:
        known = ", ".join(controller_names(with_model=True))
        raise BadInput(f"unknown controller {name!r} (one of {known})")
    return spec.build(config)


def extra_sections() -> dict[str, type]:
    """Sections of registered controllers that Config has no attribute for: name -> dataclass."""
    from nnpid.config import Config

    fields = set(Config.__dataclass_fields__)
    return {
        spec.section: load(spec.params)
        for spec in REGISTRY.values()
        if spec.section is not None and spec.params is not None and spec.section not in fields
    }
