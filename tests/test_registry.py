"""The controller registry (controllers/registry.py): one line adds a controller everywhere,
and its TOML section; Config keeps a user's teacher setting or refuses it, never replaces it."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

import nnpid
from nnpid.config import Config, load_config
from nnpid.controllers import registry
from nnpid.controllers.nn_pid import NnPidConfig
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.controllers.registry import REGISTRY, ControllerSpec, controller_names, make_controller
from nnpid.errors import robot_frame_error
from nnpid.trajectory.reference import Reference


# --- the worked example of docs/architecture.md: a new controller in one file ---------------
@dataclass(frozen=True)
class HeadingPParams:
    """gain: k in 1/s of Ω = Ω_d + k (e_θ + e_y)."""

    gain: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"heading_p.gain must be positive, got {self.gain!r}")


class HeadingP:
    """Feedforward speed, heading and lateral error fed back to the turn rate."""

    name = "heading_p"

    def __init__(self, params: HeadingPParams) -> None:
        self.params = params

    def reset(self, n_robots: int = 1, *, seed: int | None = None,
              keep_learned: bool = False) -> None:  # fmt: skip
        """Stateless: nothing to clear."""

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        e = robot_frame_error(ref.pose[k], pose)
        omega = ref.omega[k] + self.params.gain * (e[:, 2] + e[:, 1])
        return np.full(len(pose), ref.v[k]), omega

    def telemetry(self) -> dict[str, np.ndarray]:
        return {}


def build_heading_p(config: Config) -> HeadingP:
    """The example's factory: its registry line names it by "module:attribute"."""
    return HeadingP(config.section("heading_p"))


@pytest.fixture
def with_heading_p(monkeypatch: pytest.MonkeyPatch) -> None:
    """The one registry line of the example."""
    spec = ControllerSpec(f"{__name__}:build_heading_p", "heading_p", f"{__name__}:HeadingPParams")
    monkeypatch.setitem(REGISTRY, "heading_p", spec)


def test_one_registry_line_adds_a_controller_with_its_section(with_heading_p, tmp_path: Path):
    assert "heading_p" in controller_names()
    toml = tmp_path / "c.toml"
    toml.write_text("[heading_p]\ngain = 3.0\n")
    config = load_config(toml)
    controller = make_controller("heading_p", config)
    assert isinstance(controller, HeadingP) and controller.params == HeadingPParams(3.0)
    assert make_controller("heading_p", Config()).params == HeadingPParams()  # its defaults
    nnpid.check_controller(controller)
    toml.write_text("[heading_p]\ngain = -1.0\n")
    with pytest.raises(ValueError, match=r"c\.toml: heading_p\.gain must be positive, got -1\.0"):
        load_config(toml)
    toml.write_text("[heading_p]\ngian = 1.0\n")
    with pytest.raises(ValueError, match=r"c\.toml: unknown key 'heading_p\.gian'"):
        load_config(toml)


def test_without_the_registry_line_the_section_is_unknown(tmp_path: Path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text("[heading_p]\ngain = 3.0\n")
    with pytest.raises(ValueError, match="unknown key 'heading_p'"):
        load_config(toml)


def test_an_unknown_controller_names_every_registered_one() -> None:
    with pytest.raises(ValueError, match="unknown controller 'pid' \\(one of feedforward, pid_tv"):
        make_controller("pid", Config())
    assert registry.model_controllers() == ("nn_pid_frozen",)


def test_the_teacher_is_pid_tv_and_another_one_is_refused_not_replaced() -> None:
    gains = replace(PidTvGains(), zeta=0.7)
    config = Config(pid_tv=gains)
    assert config.nn_pid.teacher == config.nn_pid_adaptive.teacher == gains
    assert replace(config, seed=3).nn_pid.teacher == gains
    same = Config(pid_tv=gains, nn_pid=replace(NnPidConfig(), teacher=gains))
    assert same.nn_pid.teacher == gains
    with pytest.raises(ValueError, match=r"nn_pid\.teacher: a network's teacher is pid_tv"):
        Config(nn_pid=replace(NnPidConfig(), teacher=gains))
