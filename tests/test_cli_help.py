"""The command line as a user meets it: --version, python -m nnpid, help with an example per
subcommand, every choice listed, no option offered that the subcommand then refuses."""

from __future__ import annotations

import shlex
import subprocess
import sys
from importlib.metadata import version

import pytest

from nnpid import cli
from nnpid.plants.disturbances import DISTURBANCES
from nnpid.plants.mujoco import PHYSICS_SCENARIOS

SUBCOMMANDS = ("reproduce", "track", "bench", "train", "recording", "export", "doctor")


def _help(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    with pytest.raises(SystemExit) as info:
        cli.main([*args, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def test_python_m_nnpid_prints_the_version() -> None:
    proc = subprocess.run([sys.executable, "-m", "nnpid", "--version"], capture_output=True,
                          text=True, check=False)  # fmt: skip
    assert proc.returncode == 0 and proc.stdout == f"nnpid {version('nnpid')}\n"


def test_the_top_help_is_for_users_and_names_every_subcommand(capsys) -> None:
    text = _help(capsys)
    assert "No logic" not in text and "library calls" not in text
    assert all(name in text for name in SUBCOMMANDS) and "--version" in text


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_subcommand_has_an_example_that_parses(capsys, name: str) -> None:
    text = _help(capsys, name)
    assert "No logic" not in text
    examples = [line.strip() for line in text.splitlines() if line.startswith("  nnpid ")]
    assert examples and all(line.split()[1] == name for line in examples)
    for line in examples:
        cli._parser().parse_args(shlex.split(line)[1:])  # every example is a valid command


def test_scenario_values_are_listed_and_bench_does_not_offer_it(capsys) -> None:
    assert cli.PHYSICS_SCENARIO_NAMES == tuple(PHYSICS_SCENARIOS)
    for name in ("reproduce", "track"):
        text = " ".join(_help(capsys, name).split())  # argparse wraps lines
        assert all(s in text for s in (*DISTURBANCES, *PHYSICS_SCENARIOS)), name
    bench = _help(capsys, "bench")
    assert "--scenario" not in bench
    assert all(d in " ".join(bench.split()) for d in DISTURBANCES)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--suite", "huge"], "argument --suite: invalid choice: 'huge' (choose from 'standard')"),
        (["--scenario", "slip"], "unrecognized arguments: --scenario slip"),  # not offered
    ],
)
def test_bench_choices_are_checked_by_the_parser(tmp_path, capsys, args, message) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["bench", "--out", str(tmp_path / "out"), *args])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err == f"error: {message} (see 'nnpid --help')\n"
    assert not (tmp_path / "out").exists()
