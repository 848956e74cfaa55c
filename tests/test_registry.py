"""The controller registry (controllers/registry.py): one line adds a controller everywhere,
and its TOML section; Config keeps a user's teacher setting or refuses it, never replaces it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydantic.dataclasses import dataclass

import nnpid
from nnpid.cli import main
from nnpid.config import Config, load_config
from nnpid.controllers import registry
from nnpid.controllers.nn_pid import NnPidConfig
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.controllers.registry import REGISTRY, ControllerSpec, controller_names, make_controller
from nnpid.errors import robot_frame_error
from nnpid.trajectory.reference import Reference
from nnpid.validation import STRICT, Positive


# --- the worked example of docs/architecture.md: a new controller in one file ---------------
@dataclass(frozen=True, config=STRICT)
class HeadingPParams:
    """gain: k in 1/s of Ω = Ω_d + k (e_θ + e_y)."""

    gain: Positive = 2.0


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
    with pytest.raises(ValueError, match=r"c\.toml: \[heading_p\] gain: got -1\.0; expected a"):
        load_config(toml)
    toml.write_text("[heading_p]\ngian = 1.0\n")
    with pytest.raises(ValueError, match=r"c\.toml: \[heading_p\] gian: unknown key; did you mean"):
        load_config(toml)
    with pytest.raises(ValueError, match="gain"):  # from Python too
        HeadingPParams(gain=0.0)


def test_without_the_registry_line_the_section_is_unknown(tmp_path: Path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text("[heading_p]\ngain = 3.0\n")
    with pytest.raises(ValueError, match="heading_p: unknown key; expected one of budget"):
        load_config(toml)


def test_an_unknown_controller_names_every_registered_one() -> None:
    with pytest.raises(ValueError, match="unknown controller 'pid' \\(one of feedforward, pid_tv"):
        make_controller("pid", Config())
    assert registry.model_controllers() == ("nn_pid_frozen",)


def test_the_teacher_is_pid_tv_and_another_one_is_refused_not_replaced() -> None:
    gains = replace(PidTvGains(), zeta=0.7)
    config = Config(pid_tv=gains)
    assert config.nn_pid.teacher is None  # what was set: nothing; [pid_tv] teaches
    assert config.taught("nn_pid").teacher == config.taught("nn_pid_adaptive").teacher == gains
    assert make_controller("nn_pid", config).config.teacher == gains
    assert make_controller("nn_pid_adaptive", config).teacher.gains.zeta == 0.7
    assert replace(config, seed=3).taught("nn_pid").teacher == gains
    same = Config(pid_tv=gains, nn_pid=replace(NnPidConfig(), teacher=gains))
    assert same.nn_pid.teacher == gains
    # the default gains named explicitly are a setting too: refused, not replaced by [pid_tv]
    for teacher in (PidTvGains(), replace(gains, g=20.0)):
        with pytest.raises(ValueError, match=r"nn_pid\.teacher: got gains other than pid_tv"):
            Config(pid_tv=gains, nn_pid=replace(NnPidConfig(), teacher=teacher))


PATH_CSV = "x,y\n0,0\n1,1\n2,0\n3,1\n"
# A bad controller or plant name or parameter on its way from the command line to the registry
# and the factories: (arguments after the subcommand's own, TOML, what stderr names).
BAD_NAMES = {
    "controller": (["track", "--controller", "lqr"], "", "--controller: unknown lqr (one of"),
    "scenario": (["track", "--controller", "pid_tv", "--scenario", "bogus"], "",
                 "--plant/--scenario: plant.scenario: unknown 'bogus' for the kinematic plant"),
    "toml_scenario": (["track", "--controller", "pid_tv"], "[plant]\nscenario = 'bogus'\n",
                      "c.toml or --plant/--scenario: plant.scenario: unknown 'bogus'"),
    "parameter": (["track", "--controller", "mpc"], "[mpc]\nhorizon = 0\n",
                  "c.toml: [mpc] horizon: got 0; expected an integer >= 1"),
    "no_model": (["track", "--controller", "nn_pid_frozen"], "",
                 "error: nn_pid_frozen needs a trained model (--model FILE from nnpid train)"),
    "bench_no_model": (["bench", "--controllers", "pid_tv,nn_pid_frozen"], "",
                       "--controllers: nn_pid_frozen needs a trained model (--model FILE"),
    "bench_controller": (["bench", "--controllers", "lqr"], "", "--controllers: unknown lqr"),
    "empty_entry": (["track", "--controller", "pid_tv,,kanayama"], "",
                    "--controller: empty name in 'pid_tv,,kanayama'"),
    "repeated_entry": (["bench", "--controllers", "pid_tv,pid_tv"], "",
                       "--controllers: pid_tv named twice in 'pid_tv,pid_tv'"),
    "empty_disturbances": (["bench", "--controllers", "pid_tv", "--disturbances", ""], "",
                           "--disturbances: empty name in ''"),
    "bench_disturbance": (["bench", "--controllers", "pid_tv", "--disturbances", "bogus"], "",
                          "--disturbances: unknown bogus (one of nominal, offset"),
}  # fmt: skip


@pytest.mark.parametrize("case", BAD_NAMES)
def test_a_bad_name_or_parameter_from_the_command_line_is_one_line_exit_2(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args, toml, message = BAD_NAMES[case]
    (tmp_path / "p.csv").write_text(PATH_CSV)
    extra = ["--points", str(tmp_path / "p.csv")] if args[0] == "track" else ["--paths", "circle"]
    if toml:
        (tmp_path / "c.toml").write_text(toml)
        extra += ["--config", str(tmp_path / "c.toml")]
    assert main([*args, *extra, "--out", str(tmp_path / "o"), "--quiet", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()
