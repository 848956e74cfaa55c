"""The work budget (issue 7 §3, budget.py): what sets the size of the work is checked first."""

from __future__ import annotations

from pathlib import Path

import pytest

import nnpid.bench.runner
import nnpid.experiment
from nnpid.budget import BUDGET
from nnpid.cli import main
from nnpid.config import Config, TimingConfig
from nnpid.experiment import CONTROLLERS, robot_laps
from nnpid.trajectory.points import PAPER_POINTS

CSV = "x,y\n0,0\n1,1\n2,0\n3,1\n"  # an open path of 3.5 m


def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("a simulation started")


@pytest.mark.parametrize(
    ("command", "toml", "named"),
    [
        ("reproduce", "[timing]\ndt = 0.0001\n", "timing.dt = 0.0001 s"),
        ("reproduce", "laps = 100000\n", "laps = 100000"),
        ("track", '[timing]\nlaw = "profile"\na_max = 1e-9\n', "a_max"),
        ("track", "[timing]\nv_max = 1e-7\n", "v_max"),
        ("bench", "", "bench --runs 1000"),
        ("bench", "[timing]\ndt = 1e-5\n", "timing.dt = 1e-05 s"),
    ],
)
def test_work_over_the_budget_is_refused_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    command: str, toml: str, named: str,
) -> None:  # fmt: skip
    """One line naming the field, the robot-steps and how to ask anyway; nothing simulated."""
    monkeypatch.setattr(nnpid.experiment, "simulate", _no_work)
    monkeypatch.setattr(nnpid.bench.runner, "simulate", _no_work)
    (tmp_path / "c.toml").write_text(toml)
    (tmp_path / "p.csv").write_text(CSV)
    args = [command, "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")]
    if command == "track":
        args += ["--points", str(tmp_path / "p.csv"), "--controller", "pid_tv"]
    if command == "bench":
        args += ["--runs", "1000" if not toml else "1", "--no-throughput"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert named in err and "robot-steps" in err and "set budget = " in err, err
    assert not (tmp_path / "o").exists()


def test_the_budget_key_asks_for_more_and_is_validated(tmp_path: Path) -> None:
    """The refusal's suggested budget lets the same work through; a bad budget is refused."""
    curve = Config().curve(PAPER_POINTS)
    small = Config(timing=TimingConfig(dt=0.01), budget=1e6)
    with pytest.raises(ValueError, match=r"set budget = (\S+) ") as info:
        small.reference(curve, 1000, "a test")
    asked = float(str(info.value).split("set budget = ")[1].split()[0])
    assert asked > 1e6
    ref = Config(timing=TimingConfig(dt=0.01), budget=asked).reference(curve, 1000)
    assert 1e6 < ref.n_samples * 1000 <= asked
    (tmp_path / "c.toml").write_text("budget = -1\n")
    assert main(["reproduce", "--config", str(tmp_path / "c.toml"), "--out",
                 str(tmp_path / "o")]) == 2  # fmt: skip


def test_the_defaults_are_well_within_the_budget() -> None:
    """The paper's reproduce (all controllers) takes under 1 % of the default budget."""
    config = Config()
    steps = (
        robot_laps(config, CONTROLLERS + ("rpp", "mpc"))
        * config.reference(config.curve()).n_samples
    )
    assert 5e4 < steps < 0.01 * BUDGET
